"""`gcs sweep`: fly one avoidance scenario many times over randomised starts, obstacle placements
and winds, in parallel on Dask, and print the success rate and the clearance distribution.

    gcs sweep --scenario S.toml --runs N [--json] [--scheduler ADDR] [--workers W]
              [--duration S] [--gain NAME=VALUE ...] [--report-dir DIR]

Each run is `flighttest.flight_harness.fly_in_process`: the SITL `Simulation` (6-DOF, the scenario's
gusts), its MAVLink layer and the daemon's `Pipeline` with the scenario's behaviour, talking
MAVLink bytes in one process, the forward camera rendered and delayed by [link]
video_delay_s. (Not a SITL subprocess plus a UDP daemon: 100 of those do not fit on two
cores; the in-process run is the same code path minus the sockets.)

Randomisation of run i (numpy Generator seeded with (base seed, i)): start moved up to
``start_jitter_m`` sideways and along, heading +-``heading_jitter_deg``; every obstacle moved
up to ``obstacle_jitter_m`` in north and east; wind speed uniform in [0, ``max_wind_mps``]
from a uniform direction, the scenario's gust level kept; the scenario's seed replaced (so
gusts and pixel noise differ).

Success of a run: no collision, and every waypoint the mission is due to reach within the
flown duration reached (due: along-path distance from the start / airspeed + ``due_margin_s``
<= duration; with the scenario's own duration that is the whole mission).

Dask: by default a LocalCluster of single-threaded worker processes on 127.0.0.1 (no
dashboard), one per core unless ``--workers``; ``--scheduler tcp://host:port`` submits to an
existing cluster; ``--workers 0`` runs in this process.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
import math
import os
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from flighttest.scenario import FlightScenario as Scenario
from gcs.behaviours import create_behaviour
from gcs.config_schema import GcsConfig
from gcs.exit_status import EXIT_FAILED, EXIT_OK, BadInput
from gcs.progress import progress_bar
from sitl.scenario import WindConfig


@dataclass(frozen=True)
class SweepOptions:
    """How runs are randomised and judged (module docstring)."""

    runs: int = 10
    duration_s: float | None = None
    start_jitter_m: float = 15.0
    heading_jitter_deg: float = 8.0
    obstacle_jitter_m: float = 8.0
    max_wind_mps: float = 5.0
    due_margin_s: float = 6.0
    gains: Mapping[str, float] = dataclasses.field(default_factory=dict)
    base_seed: int = 0

    def __post_init__(self) -> None:
        if self.runs < 1:
            raise ValueError(f"--runs must be >= 1, got {self.runs}")
        if self.duration_s is not None and not (math.isfinite(self.duration_s)
                                                and self.duration_s > 0.0):
            raise ValueError(f"--duration must be > 0, got {self.duration_s}")
        for name in ("start_jitter_m", "heading_jitter_deg", "obstacle_jitter_m",
                     "max_wind_mps", "due_margin_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {value}")


def randomised_scenario(scenario: Scenario, index: int, options: SweepOptions) -> Scenario:
    """Run `index`'s variant of `scenario` (module docstring); deterministic in the index."""
    rng = np.random.default_rng([options.base_seed, index])
    ac = scenario.aircraft
    heading = math.radians(ac.heading_deg)
    along, side = rng.uniform(-1.0, 1.0, 2) * options.start_jitter_m
    aircraft = dataclasses.replace(
        ac, north_m=ac.north_m + along * math.cos(heading) - side * math.sin(heading),
        east_m=ac.east_m + along * math.sin(heading) + side * math.cos(heading),
        heading_deg=ac.heading_deg + float(rng.uniform(-1.0, 1.0)) * options.heading_jitter_deg)
    obstacles = [dataclasses.replace(
        o, north_m=o.north_m + float(rng.uniform(-1.0, 1.0)) * options.obstacle_jitter_m,
        east_m=o.east_m + float(rng.uniform(-1.0, 1.0)) * options.obstacle_jitter_m)
        for o in scenario.obstacles]
    wind = WindConfig(speed_mps=float(rng.uniform(0.0, options.max_wind_mps)),
                      from_deg=float(rng.uniform(0.0, 360.0)), gusts=scenario.wind.gusts)
    gcs = scenario.gcs if scenario.gcs is not None else GcsConfig()
    if options.gains:
        gcs = dataclasses.replace(gcs, gains={**gcs.gains, **options.gains})
    return dataclasses.replace(scenario, aircraft=aircraft, obstacles=obstacles, wind=wind,
                               gcs=gcs, seed=int(rng.integers(0, 2**31)),
                               name=f"{scenario.name}-{index:03d}")


def waypoints_due(scenario: Scenario, duration_s: float, margin_s: float) -> int:
    """How many waypoints the mission reaches within duration_s, flown at its airspeed."""
    n, e = scenario.aircraft.north_m, scenario.aircraft.east_m
    distance, due = 0.0, 0
    for wp in scenario.waypoints:
        distance += math.hypot(wp.north_m - n, wp.east_m - e)
        n, e = wp.north_m, wp.east_m
        if distance / scenario.aircraft.airspeed_mps + margin_s <= duration_s:
            due += 1
    return due


def run_one(task: tuple[Scenario, float | None, float]) -> dict[str, Any]:
    """One sweep run (a Dask task): the flight's figures and its success."""
    from flighttest.flight_harness import fly_in_process

    scenario, duration_s, margin_s = task
    duration = scenario.duration_s if duration_s is None else duration_s
    try:
        result = fly_in_process(scenario, duration_s=duration, plots=False)
    except ValueError as exc:
        return {"name": scenario.name, "error": str(exc), "success": False}
    rep = result.report
    due = waypoints_due(scenario, duration, margin_s)
    return {
        "name": scenario.name, "collided": rep["collided"],
        "min_clearance_m": rep["min_clearance_m"],
        "waypoints_reached": rep["waypoints_reached"], "waypoints_due": due,
        "success": (not rep["collided"]) and rep["waypoints_reached"] >= due,
        "avoidance_events": len(rep["avoidance_events"]),
        "range_rmse_m": rep["range_rmse_m"], "bearing_rmse_rad": rep["bearing_rmse_rad"],
        "setpoint_rate_hz": rep["setpoint_rate_hz"],
        "loop_latency_ms_p99": rep["loop_latency_ms_p99"], "wall_time_s": rep["wall_time_s"],
    }


def map_tasks(func: Callable[[Any], Any], items: Sequence[Any], *, scheduler: str | None,
              workers: int, on_result: Callable[[int, Any], None] | None = None) -> list[Any]:
    """[func(item) for item in items] on Dask: a local process cluster, an existing
    scheduler, or (workers 0) in this process. on_result(index, result) is called as each
    task finishes (in completion order), so a long campaign leaves its results behind."""
    if workers < 0:
        raise ValueError(f"--workers must be >= 0, got {workers}")
    if scheduler is None and workers == 0:
        out = []
        for i, item in enumerate(items):
            out.append(func(item))
            if on_result is not None:
                on_result(i, out[-1])
        return out
    distributed: Any = importlib.import_module("dask.distributed")

    def gather(client: Any) -> list[Any]:
        futures = client.map(func, list(items), pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        results: list[Any] = [None] * len(futures)
        for future in distributed.as_completed(futures):
            i = index[future.key]
            results[i] = future.result()
            if on_result is not None:
                on_result(i, results[i])
        return results

    if scheduler is not None:
        with distributed.Client(scheduler) as client:
            return gather(client)
    with (distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   host="127.0.0.1", dashboard_address=None) as cluster,
          distributed.Client(cluster) as client):
        return gather(client)


def summarise(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Success rate, collisions and the clearance distribution of a sweep."""
    clearances = np.array([r["min_clearance_m"] for r in results
                           if r.get("min_clearance_m") is not None], dtype=float)

    def pct(values: np.ndarray, q: float) -> float | None:
        return float(np.percentile(values, q)) if values.size else None

    def mean_of(key: str) -> float | None:
        vals = [r[key] for r in results if r.get(key) is not None]
        return float(np.mean(vals)) if vals else None

    successes = sum(1 for r in results if r.get("success"))
    return {
        "runs": len(results), "successes": successes,
        "success_rate": successes / len(results) if results else None,
        "collisions": sum(1 for r in results if r.get("collided")),
        "errors": sum(1 for r in results if "error" in r),
        "min_clearance_m": {"min": pct(clearances, 0), "p5": pct(clearances, 5),
                            "p50": pct(clearances, 50), "p95": pct(clearances, 95),
                            "max": pct(clearances, 100)},
        "range_rmse_m_mean": mean_of("range_rmse_m"),
        "bearing_rmse_rad_mean": mean_of("bearing_rmse_rad"),
        "loop_latency_ms_p99_mean": mean_of("loop_latency_ms_p99"),
        "wall_time_s_mean": mean_of("wall_time_s"),
    }


def sweep(scenario: Scenario, options: SweepOptions, *, scheduler: str | None = None,
          workers: int = 2, runs_file: Path | None = None, quiet: bool = True
          ) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Fly the sweep; (summary, per-run results). With runs_file, every finished run is
    appended to it as one JSON line at once (``summarise`` of a partial file is valid).
    Not `quiet`: a progress bar on a terminal (gcs.progress)."""
    tasks = [(randomised_scenario(scenario, i, options), options.duration_s,
              options.due_margin_s) for i in range(options.runs)]

    with progress_bar(options.runs, f"sweep {scenario.name}", quiet) as bar:
        def record(index: int, result: Any) -> None:
            bar.update(1)
            if runs_file is not None:
                with runs_file.open("a", encoding="utf-8") as fh:
                    fh.write(json.dumps({"index": index, **result}) + "\n")

        results = map_tasks(run_one, tasks, scheduler=scheduler, workers=workers,
                            on_result=record)
    return summarise(results), results


def parse_gain(text: str) -> tuple[str, float]:
    """NAME=VALUE of ``--gain`` (ValueError naming the problem)."""
    name, sep, value = text.partition("=")
    if not sep or not name.strip():
        raise ValueError(f"--gain expects NAME=VALUE, got {text!r}")
    try:
        number = float(value)
    except ValueError:
        raise ValueError(f"--gain {name}: expected a number, got {value!r}") from None
    if not math.isfinite(number):
        raise ValueError(f"--gain {name}: must be finite, got {value!r}")
    return name.strip(), number


def handle_sweep(args: argparse.Namespace, scenario: Scenario) -> int:
    """`gcs sweep` of an avoidance scenario (module docstring); the exit status. BadInput on
    bad gains, a bad [gcs] table or a scenario without a front camera."""
    try:
        gains = dict(parse_gain(g) for g in args.gain)
        options = SweepOptions(runs=args.runs, duration_s=args.duration, gains=gains,
                               max_wind_mps=args.max_wind, base_seed=args.seed)
        # Bad gains and a bad [gcs] table fail here, before any worker starts.
        create_behaviour(randomised_scenario(scenario, 0, options).gcs or GcsConfig())
        if scenario.camera is None or not scenario.camera.front.enabled:
            raise ValueError(f"{args.scenario}: no enabled [camera.front]")
    except ValueError as exc:
        raise BadInput(str(exc)) from None
    workers = args.workers if args.workers is not None else max(1, os.cpu_count() or 1)
    runs_file = None
    if args.report_dir is not None:
        args.report_dir.mkdir(parents=True, exist_ok=True)
        runs_file = args.report_dir / "runs.jsonl"
        runs_file.unlink(missing_ok=True)
    summary, results = sweep(scenario, options, scheduler=args.scheduler, workers=workers,
                             runs_file=runs_file, quiet=args.json)
    summary = {"scenario": scenario.name, "duration_s": args.duration or scenario.duration_s,
               "gains_override": gains, **summary}
    if args.report_dir is not None:
        args.report_dir.mkdir(parents=True, exist_ok=True)
        (args.report_dir / "sweep.json").write_text(
            json.dumps({"summary": summary, "runs": results}, indent=2) + "\n", encoding="utf-8")
    c = summary["min_clearance_m"]

    def fmt(v: float | None) -> str:
        return "-" if v is None else f"{v:.1f}"

    print(f"sweep {scenario.name}: {summary['successes']}/{summary['runs']} succeeded "
          f"({100.0 * (summary['success_rate'] or 0.0):.1f} %), {summary['collisions']} "
          f"collisions, {summary['errors']} errors")
    print(f"min clearance (m): min {fmt(c['min'])}, p5 {fmt(c['p5'])}, p50 {fmt(c['p50'])}, "
          f"p95 {fmt(c['p95'])}, max {fmt(c['max'])}")
    if args.json:
        print(json.dumps(summary))
    sys.stdout.flush()
    return EXIT_OK if summary["errors"] == 0 else EXIT_FAILED
