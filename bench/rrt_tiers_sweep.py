"""Sweep of the "rrt" behaviour's planning tiers (seed Fig 3.1) over pop-up placements: is there
a collision, and how often do the tiers hand over?

    .venv/bin/python bench/rrt_tiers_sweep.py [--scenario examples/rrt_city.toml]
                                              [--workers 1] [--json]

Each run flies the scenario in one process (`flighttest.laser_flight.fly_laser_behaviour`: the SITL
`Simulation`, the forward laser, `RRTBehaviour` fed `DistanceObservation`s, one mission upload
at a time, applied a delay after it is taken) with its two [[obstacles]] moved: the known 70 m
block (entry 0, in the map) and the hidden 50 m building (entry 1, not in the map, the pop-up).
The placements (PLACEMENTS) move the block along the path (220-310 m north: the nearer to the
building, the later the building is seen), the building along the path (370-450 m) and across
it (-30 to +30 m east), and two combinations. Figures: collisions, the least clearance (sphere
of half the wing span) at p5 / p50 / min, the plans each tier made, the hand-overs between
tiers (a plan by a tier other than the one that acted before it), the failed local plans, the
first threat's tier, and the wall time.

Every placement is flown under two upload models (UPLOADS): "fixed_1s", every mission on board
1 s after it is taken, and "per_item", 0.5 s + 0.15 s per item, what rrt_city's uploads took
in `gcs fly` at speedup 2.5 (2-4 s for the 10-20 item detours). A collision with an obstacle
the beam never returned from is counted apart (`collisions_unseen`): a single forward beam
cannot see an obstacle whose corner lies beside its line within the airframe's reach, and no
tier fed by it can answer that.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from flighttest.laser_flight import fly_laser_behaviour  # noqa: E402
from flighttest.prior_map import prior_map  # noqa: E402
from flighttest.scenario import FlightScenario as Scenario  # noqa: E402
from flighttest.scenario import load_flight_scenario as load_scenario  # noqa: E402
from gcs.behaviours import create_behaviour  # noqa: E402
from gcs.behaviours.rrt_behaviour import RRTBehaviour  # noqa: E402
from gcs.config_schema import GcsConfig  # noqa: E402
from gcs.progress import tracked  # noqa: E402

# (block north_m, building north_m, building east offset from the block's east_m)
PLACEMENTS = (
    (220.0, 410.0, 0.0), (250.0, 410.0, 0.0), (280.0, 410.0, 0.0), (310.0, 410.0, 0.0),
    (250.0, 370.0, 0.0), (250.0, 450.0, 0.0),
    (250.0, 410.0, -30.0), (250.0, 410.0, -15.0), (250.0, 410.0, 15.0), (250.0, 410.0, 30.0),
    (280.0, 410.0, -15.0), (280.0, 410.0, 15.0),
)


def placed(scenario: Scenario, block_north_m: float, building_north_m: float,
           building_east_offset_m: float) -> Scenario:
    """The scenario with its block and hidden building moved."""
    if len(scenario.obstacles) < 2:
        raise ValueError("the sweep needs the known block and the hidden building "
                         "as the first two [[obstacles]]")
    block, building, *others = scenario.obstacles
    block = dataclasses.replace(block, north_m=block_north_m)
    building = dataclasses.replace(building, north_m=building_north_m,
                                   east_m=block.east_m + building_east_offset_m)
    return dataclasses.replace(scenario, obstacles=[block, building, *others])


# name -> (seconds per upload, seconds per mission item)
UPLOADS = {"fixed_1s": (1.0, 0.0), "per_item": (0.5, 0.15)}


def fly_one(task: tuple[Scenario, tuple[float, float, float], str]) -> dict[str, Any]:
    """One placement under one upload model: collision, clearance and the tiers' figures."""
    scenario, placement, upload = task
    upload_delay_s, per_item_s = UPLOADS[upload]
    assert scenario.gcs is not None
    behaviour = create_behaviour(GcsConfig(behaviour="rrt", gains=scenario.gcs.gains))
    assert isinstance(behaviour, RRTBehaviour)
    behaviour.use_prior_map(prior_map(scenario))
    flight = fly_laser_behaviour(scenario, behaviour, upload_delay_s,
                                 upload_s_per_item=per_item_s)
    fields = behaviour.report()["report_fields"]
    assert isinstance(fields, dict)
    first = fields["first_threat"]
    return {"placement": placement, "upload": upload, "collided": flight.collided,
            "hit_unseen": flight.hit_unseen,
            "min_clearance_m": flight.min_clearance_m, "flown_s": flight.flown_s,
            "tier_plans": fields["tier_decisions"], "handovers": fields["tier_handovers"],
            "local_failed": sum(1 for e in behaviour.events if e["kind"] == "local_failed"),
            "first_threat_tier": None if first is None else first["tier"],
            "first_threat_ttc_s": None if first is None else first["time_to_collision_s"]}


def summarise(results: list[dict[str, Any]]) -> dict[str, Any]:
    """The sweep's figures (module docstring)."""
    clear = np.array([r["min_clearance_m"] for r in results])
    plans = {t: int(sum(r["tier_plans"][t] for r in results))
             for t in ("reactive", "local", "global")}
    firsts = [r["first_threat_tier"] for r in results]
    return {
        "runs": len(results),
        "collisions": sum(1 for r in results if r["collided"]),
        "collisions_unseen": sum(1 for r in results if r["hit_unseen"]),
        "collisions_seen": sum(1 for r in results if r["collided"] and not r["hit_unseen"]),
        "collided_runs": [[*r["placement"], r["upload"]] for r in results if r["collided"]],
        "clearance_m_min": float(clear.min()),
        "clearance_m_p5": float(np.percentile(clear, 5)),
        "clearance_m_p50": float(np.percentile(clear, 50)),
        "plans_by_tier": plans,
        "handovers_mean": float(np.mean([r["handovers"] for r in results])),
        "handovers_max": int(max(r["handovers"] for r in results)),
        "local_failed_total": int(sum(r["local_failed"] for r in results)),
        "first_threat_tiers": {str(k): firsts.count(k) for k in sorted(set(firsts), key=str)},
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--scenario", type=Path, default=ROOT / "examples/rrt_city.toml")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    if args.workers < 0:
        parser.error("--workers must be >= 0")
    scenario = load_scenario(args.scenario)
    tasks = [(placed(scenario, *p), p, u) for u in UPLOADS for p in PLACEMENTS]
    t0 = time.perf_counter()
    if args.workers <= 1:
        results = list(tracked(map(fly_one, tasks), len(tasks), "rrt tiers", args.json))
    else:
        with ProcessPoolExecutor(args.workers) as pool:
            results = list(tracked(pool.map(fly_one, tasks), len(tasks), "rrt tiers",
                                   args.json))
    figures = summarise(results)
    for u in UPLOADS:
        part = summarise([r for r in results if r["upload"] == u])
        figures[u] = {k: part[k] for k in ("collisions", "collisions_unseen", "collisions_seen",
                                           "clearance_m_p5", "clearance_m_p50",
                                           "handovers_mean", "handovers_max", "plans_by_tier")}
    figures["wall_s"] = time.perf_counter() - t0
    for r in results:
        ttc = r["first_threat_ttc_s"]
        print(f"{r['upload']}: block {r['placement'][0]:.0f} m, building {r['placement'][1]:.0f} m "
              f"{r['placement'][2]:+.0f} m east: collided {r['collided']} (unseen "
              f"{r['hit_unseen']}), clearance "
              f"{r['min_clearance_m']:.1f} m, plans {r['tier_plans']}, hand-overs "
              f"{r['handovers']}, first threat {r['first_threat_tier']} at TTC "
              f"{'-' if ttc is None else f'{ttc:.1f}'} s")
    for k, v in figures.items():
        print(f"{k}: {v}")
    if args.json:
        print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
