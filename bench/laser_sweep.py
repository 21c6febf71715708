"""Sweep of the "scanning" behaviour over random cities: is there a collision in any run where
Theorem 2.2.1's bounds hold?

    .venv/bin/python bench/laser_sweep.py [--scenario examples/city_laser.toml] [--runs 100]
                                          [--workers 2] [--json]

Each run is behaviour-in-the-loop, in one process (`flighttest.laser_flight.fly_laser_behaviour`):
the SITL `Simulation` of the scenario (kinematic model), a `sitl.laser.LaserRangefinder` on
the true pose, and the ground station's `ScanningBehaviour` fed each reading as
`DistanceObservation` with the telemetry the vehicle would send; every mission the behaviour
queues is converted with the vehicle's own wire conversion (`sitl.mavlink_mission`) and
applied `--upload-delay` seconds of sim time later, each in turn, none dropped
(``serial_uploads=False``), standing in for the mission protocol (the MAVLink bytes
themselves are what `gcs fly` and tests/gcs/test_laser_avoidance.py exercise). Collisions are
judged on the true geometry with the sphere of half the wing span, as `sitl run` does.

Run i: city seed base + i, start moved up to 20 m east or west; designs cycle through
(psi_m, n, L) = (50 deg, 2, 150 m) twice (bounds hold), (40 deg, 2, 150 m) (angle bound fails)
and (50 deg, 2, 100 m) (range bound fails), flown with require_detection_guarantee = 0.

The behaviour is given the run's scenario as its map (`use_prior_map`), so its detection
guarantee also checks the vertical assumption (no obstacle top in the band around the flight
level, guidance.scanning_paths.VerticalClearance) against the city flown. Each run is classified by
the guarantee in force: "held", or the failing conditions ("angle", "range", "vertical",
joined by "+"), and a run outside the guarantee keeps its reason in `guarantee_reasons`.
The scenario's [city] no_roof_from_m / no_roof_to_m generate cities that meet the vertical
assumption.

A collision is also classified: "beam" when the obstacle hit reaches above the flight level
(the laser could see it: inside the theorem's 2-D model) or "roof" when its top lies below
it (the horizontal beam passes over it).

"progress" is the fraction of the start-to-goal distance covered by the end of the run, and
"reached_goal" counts runs that end within 2R of the goal. Each orbit takes 2 pi R / V = 14.5 s
of the scenario's 110 s, so most runs are still on their way when they end; a run that orbits
on because no free escape exists is safe but does not arrive.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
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
from gcs.behaviours.scanning_behaviour import ScanningBehaviour  # noqa: E402
from gcs.config_schema import GcsConfig  # noqa: E402
from gcs.progress import tracked  # noqa: E402
from sitl.world import Box, Cylinder  # noqa: E402

DESIGNS = ((50.0, 2, 150.0), (50.0, 2, 150.0), (40.0, 2, 150.0), (50.0, 2, 100.0))


def run_variant(scenario: Scenario, index: int, base_seed: int) -> Scenario:
    """Run `index`'s city, start and design (module docstring)."""
    rng = np.random.default_rng([base_seed, index])
    psi, n, laser_m = DESIGNS[index % len(DESIGNS)]
    city = dataclasses.replace(scenario.city, seed=base_seed + index)
    aircraft = dataclasses.replace(scenario.aircraft,
                                   east_m=scenario.aircraft.east_m + rng.uniform(-20.0, 20.0))
    waypoints = [dataclasses.replace(w, east_m=aircraft.east_m) for w in scenario.waypoints]
    assert scenario.laser is not None and scenario.gcs is not None
    laser = dataclasses.replace(scenario.laser, range_m=laser_m)
    gains = {**scenario.gcs.gains, "max_deviation_deg": psi, "circles_ahead": float(n),
             "laser_range_m": laser_m, "require_detection_guarantee": 0.0}
    gcs = dataclasses.replace(scenario.gcs, gains=gains)
    return dataclasses.replace(scenario, city=city, aircraft=aircraft, waypoints=waypoints,
                               laser=laser, gcs=gcs, seed=base_seed + index)






def fly_one(task: tuple[Scenario, float]) -> dict[str, Any]:
    """One run: the figures of the module docstring."""
    scenario, upload_delay_s = task
    assert scenario.gcs is not None and scenario.laser is not None
    behaviour = create_behaviour(GcsConfig(behaviour="scanning", gains=scenario.gcs.gains))
    assert isinstance(behaviour, ScanningBehaviour)
    behaviour.use_prior_map(prior_map(scenario))
    flight = fly_laser_behaviour(scenario, behaviour, upload_delay_s=upload_delay_s,
                                 track_every=1, serial_uploads=False)
    hit = "" if flight.hit_obstacle is None else _classify(
        scenario.world().obstacles[flight.hit_obstacle], scenario.aircraft.altitude_m)
    collided, min_clearance = flight.collided, flight.min_clearance_m
    _, north, east, _ = flight.track[-1]
    g = behaviour.guarantee
    goal = scenario.waypoints[-1]
    to_goal = math.hypot(float(north) - goal.north_m, float(east) - goal.east_m)
    start = scenario.aircraft
    from_start = math.hypot(start.north_m - goal.north_m, start.east_m - goal.east_m)
    return {"seed": scenario.seed, "collided": collided, "hit": hit,
            "min_clearance_m": min_clearance, "guarantee_holds": bool(g["holds"]),
            "guarantee_class": _guarantee_class(g), "failures": g["failures"],
            "reached_goal": to_goal < 2.0 * behaviour.spec.turn_radius_m,
            "progress": 1.0 - to_goal / max(from_start, 1e-9),
            "orbits": behaviour.orbits,
            "escapes": behaviour.escapes, "laser_returns": behaviour.counters["laser_returns"]}


def _guarantee_class(g: dict[str, Any]) -> str:
    if g["holds"]:
        return "held"
    vertical = g.get("vertical")
    parts = [name for name, ok in (("angle", g["angle_bound_ok"]), ("range", g["range_bound_ok"]),
                                   ("vertical", vertical is None
                                    or vertical["verified"] is not False)) if not ok]
    return "+".join(parts)


def _classify(obstacle: Any, altitude_m: float) -> str:
    """"beam" when the obstacle hit reaches above the flight level, else "roof"."""
    if isinstance(obstacle, Box | Cylinder):
        return "beam" if obstacle.base_m + obstacle.height_m > altitude_m else "roof"
    return "beam"


def summarise(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Collision counts split by whether the guarantee held, and clearance percentiles."""
    held = [r for r in results if r["guarantee_holds"]]
    not_held = [r for r in results if not r["guarantee_holds"]]

    def count(rs: list[dict[str, Any]], kind: str | None = None) -> int:
        return sum(1 for r in rs if r["collided"] and (kind is None or r["hit"] == kind))

    clear = np.array([r["min_clearance_m"] for r in held if not r["collided"]])
    return {
        "runs": len(results),
        "runs_guarantee_held": len(held),
        "collisions_guarantee_held": count(held),
        "collisions_guarantee_held_beam": count(held, "beam"),
        "collisions_guarantee_held_roof": count(held, "roof"),
        "runs_guarantee_failed": len(not_held),
        "collisions_guarantee_failed": count(not_held),
        "clearance_m_p5_guarantee_held": float(np.percentile(clear, 5)) if clear.size else None,
        "clearance_m_p50_guarantee_held": float(np.percentile(clear, 50)) if clear.size else None,
        "orbits_mean": float(np.mean([r["orbits"] for r in results])),
        "escapes_mean": float(np.mean([r["escapes"] for r in results])),
        "reached_goal_guarantee_held": sum(1 for r in held if r["reached_goal"]),
        "progress_mean_guarantee_held": float(np.mean([r["progress"] for r in held]))
        if held else None,
        "guarantee_classes": {c: sum(1 for r in results if r["guarantee_class"] == c)
                              for c in sorted({r["guarantee_class"] for r in results})},
        "guarantee_reasons": sorted({f for r in not_held for f in r["failures"]}),
        "detection_guarantee": "Theorem 2.2.1 with the even-n angle bound of "
                               "guidance.scanning_paths.scan_bounds (n = 2, psi_m = 50 deg > "
                               "45 deg, L = 150 m >= 126.2 m), in the flight plane, given no "
                               "obstacle top in the behaviour's vertical band (checked "
                               "against each run's city); escapes only onto circles whole-free "
                               "of returns",
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path, default=ROOT / "examples/city_laser.toml")
    parser.add_argument("--runs", type=int, default=100)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--upload-delay", type=float, default=1.0,
                        help="sim seconds from plan to mission applied")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    if args.runs < 1 or args.workers < 0 or not args.upload_delay >= 0.0:
        parser.error("--runs must be >= 1, --workers >= 0, --upload-delay >= 0")
    scenario = load_scenario(args.scenario)
    tasks = [(run_variant(scenario, i, args.seed), args.upload_delay) for i in range(args.runs)]
    t0 = time.perf_counter()
    if args.workers == 0:
        results = list(tracked(map(fly_one, tasks), len(tasks), "laser sweep", args.json))
    else:
        with ProcessPoolExecutor(args.workers) as pool:
            results = list(tracked(pool.map(fly_one, tasks), len(tasks), "laser sweep",
                                   args.json))
    figures = summarise(results)
    figures["wall_s"] = time.perf_counter() - t0
    figures["failed_seeds_guarantee_held"] = [r["seed"] for r in results
                                              if r["guarantee_holds"] and r["collided"]]
    for k, v in figures.items():
        print(f"{k}: {v}")
    if args.json:
        print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
