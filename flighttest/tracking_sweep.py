"""`gcs sweep` of a target-tracking scenario: in-view fraction and orbit eccentricity against
Vw / Va over wind speeds and directions.

`gcs sweep` (flighttest.sweep) hands a scenario whose ``[gcs] behaviour = "track_target"`` to
`handle_tracking_sweep`; the flags keep their meaning where they have one:

    gcs sweep --scenario examples/track_wind.toml --runs 4 --max-wind 7.5 --duration 120

* wind speeds: 0 and three even steps up to ``--max-wind`` (m/s); wind directions (FROM):
  ``--runs`` evenly spaced from North (calm air is flown once, its direction is moot);
* each run is `flighttest.flight_harness.fly_in_process` (the SITL, its MAVLink layer and the
  daemon's pipeline in one process, the side camera rendered and delayed), mapped over Dask
  by `flighttest.task_map.map_tasks`, the scenario's gusts kept and its seed varied per run;
* each run's design check uses its own wind (``design_wind_mps`` = the run's speed): a wind not
  below the airspeed is refused at configuration and shows as ``refused`` with the reason,
  which is the behaviour's stated answer to it.

Printed: one line per run (Vw / Va, direction, in-view fraction, eccentricity, the eta = 0
theory Vw / Va, mean range), a line per wind speed with the means, and with ``--json`` the
figures as one JSON object on the last line.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
from typing import Any

import numpy as np

from flighttest.scenario import FlightScenario as Scenario
from flighttest.sweep import parse_gain
from flighttest.task_map import map_tasks
from gcs.behaviours import create_behaviour
from gcs.config_schema import GcsConfig
from gcs.exit_status import EXIT_FAILED, EXIT_OK, BadInput
from sitl.scenario import WindConfig

SPEED_STEPS = 4


def wind_grid(max_wind_mps: float, directions: int) -> list[tuple[float, float]]:
    """(speed_mps, from_deg) of every run: calm once, then each speed step at each direction."""
    if not (math.isfinite(max_wind_mps) and max_wind_mps >= 0.0):
        raise ValueError(f"--max-wind must be finite and >= 0, got {max_wind_mps}")
    if directions < 1:
        raise ValueError(f"--runs (wind directions) must be >= 1, got {directions}")
    speeds = [max_wind_mps * k / (SPEED_STEPS - 1) for k in range(1, SPEED_STEPS)]
    grid = [(0.0, 0.0)]
    grid.extend((s, 360.0 * j / directions) for s in speeds if s > 0.0
                for j in range(directions))
    return grid


def tracking_variant(scenario: Scenario, index: int, speed_mps: float, from_deg: float,
                     gains_override: dict[str, float] | None = None) -> Scenario:
    """Run `index` of the sweep: the scenario in that wind, its design checked for it, with
    ``--gain`` overrides."""
    gcs = scenario.gcs if scenario.gcs is not None else GcsConfig()
    gains = {**gcs.gains, **(gains_override or {}), "design_wind_mps": speed_mps}
    wind = WindConfig(speed_mps=speed_mps, from_deg=from_deg, gusts=scenario.wind.gusts)
    return dataclasses.replace(scenario, wind=wind,
                               gcs=dataclasses.replace(gcs, gains=gains),
                               seed=scenario.seed + 1000 * (index + 1),
                               name=f"{scenario.name}-{index:03d}")


def run_tracking(task: tuple[Scenario, float | None]) -> dict[str, Any]:
    """One sweep run (a Dask task): the tracking figures of the flight, or why it was refused."""
    from flighttest.flight_harness import fly_in_process

    scenario, duration_s = task
    va = scenario.aircraft.airspeed_mps
    out: dict[str, Any] = {"name": scenario.name, "wind_mps": scenario.wind.speed_mps,
                           "wind_from_deg": scenario.wind.from_deg,
                           "vw_over_va": scenario.wind.speed_mps / va}
    try:
        result = fly_in_process(scenario, duration_s=duration_s, plots=False)
    except ValueError as exc:
        return {**out, "refused": str(exc)}
    brep = result.report["behaviour_report"]
    fields = brep.get("report_fields", {})
    return {**out, **fields, "losses": brep.get("losses"),
            "wall_time_s": result.report["wall_time_s"]}


def summarise_tracking(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per wind speed: mean in-view fraction and eccentricity over the directions flown."""
    rows = []
    for ratio in sorted({r["vw_over_va"] for r in runs}):
        group = [r for r in runs if r["vw_over_va"] == ratio]
        flown = [r for r in group if "refused" not in r]

        def mean(key: str, runs_: list[dict[str, Any]] = flown) -> float | None:
            vals = [r[key] for r in runs_ if r.get(key) is not None]
            return float(np.mean(vals)) if vals else None

        rows.append({"vw_over_va": ratio, "runs": len(group), "refused": len(group) - len(flown),
                     "in_view_mean": mean("target_in_fov_fraction"),
                     "in_view_min": (min(r["target_in_fov_fraction"] for r in flown
                                         if r.get("target_in_fov_fraction") is not None)
                                     if any(r.get("target_in_fov_fraction") is not None
                                            for r in flown) else None),
                     "eccentricity_mean": mean("orbit_eccentricity"),
                     "orbit_mean_range_m": mean("orbit_mean_range_m")})
    return rows


def _fmt(value: float | None, spec: str = ".3f") -> str:
    return "-" if value is None else format(value, spec)


def handle_tracking_sweep(args: argparse.Namespace, scenario: Scenario) -> int:
    """`gcs sweep` for a track_target scenario (module docstring); the exit status."""
    from gcs.progress import progress_bar

    try:
        grid = wind_grid(5.0 if args.max_wind is None else args.max_wind, args.runs)
        gains = dict(parse_gain(g) for g in args.gain)
        tasks = [(tracking_variant(scenario, i, s, d, gains), args.duration)
                 for i, (s, d) in enumerate(grid)]
        # Bad gains fail here, before any worker starts (the calm run's design is checked).
        create_behaviour(tasks[0][0].gcs or GcsConfig())
    except ValueError as exc:
        raise BadInput(str(exc)) from None
    workers = args.workers if args.workers is not None else max(1, os.cpu_count() or 1)
    with progress_bar(len(tasks), f"sweep {scenario.name}", args.json) as bar:
        runs = map_tasks(run_tracking, tasks, scheduler=args.scheduler, workers=workers,
                         on_result=lambda _i, _r: bar.update(1))
    table = summarise_tracking(runs)
    print(f"sweep {scenario.name}: {len(runs)} runs, Va = {scenario.aircraft.airspeed_mps:g} "
          f"m/s, duration {args.duration or scenario.duration_s:g} s")
    print("  Vw/Va  from_deg  in_view  eccentricity  (eta=0 theory)  mean_range_m")
    for r in runs:
        if "refused" in r:
            print(f"  {r['vw_over_va']:.3f}  {r['wind_from_deg']:7.1f}  refused: "
                  f"{r['refused'][:120]}")
            continue
        print(f"  {r['vw_over_va']:.3f}  {r['wind_from_deg']:7.1f}  "
              f"{_fmt(r.get('target_in_fov_fraction'), '.4f')}  "
              f"{_fmt(r.get('orbit_eccentricity')):>12}  {r['vw_over_va']:14.3f}  "
              f"{_fmt(r.get('orbit_mean_range_m'), '.1f'):>12}")
    for row in table:
        print(f"Vw/Va {row['vw_over_va']:.3f}: in view mean {_fmt(row['in_view_mean'], '.4f')}"
              f" (min {_fmt(row['in_view_min'], '.4f')}), eccentricity mean "
              f"{_fmt(row['eccentricity_mean'])}, {row['refused']} refused")
    summary = {"scenario": scenario.name, "airspeed_mps": scenario.aircraft.airspeed_mps,
               "by_wind": table, "runs": runs}
    if args.report_dir is not None:
        args.report_dir.mkdir(parents=True, exist_ok=True)
        (args.report_dir / "sweep.json").write_text(json.dumps(summary, indent=2) + "\n",
                                                    encoding="utf-8")
    if args.json:
        print(json.dumps(summary))
    sys.stdout.flush()
    return EXIT_OK if runs else EXIT_FAILED
