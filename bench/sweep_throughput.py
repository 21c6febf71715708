"""Sweep throughput: simulated seconds flown per wall second by `gcs sweep`'s machinery.

Flies `--runs` randomised runs of a scenario (default examples/single_obstacles.toml, the
scenario's full duration) exactly as `gcs sweep` does (`flighttest.sweep.randomised_scenario`,
`run_one` on `map_tasks`: a Dask LocalCluster of `--workers` single-threaded processes, or
`--scheduler ADDR`) and prints:

  sim_s_per_wall_s          runs x duration / wall time of the whole sweep, cluster start
                            and stop included (what a user waits for)
  sim_s_per_wall_s_flights  the same over the span from the first task's start to the last
                            one's end as the tasks report it (without the cluster's start-up)
  flight_wall_s_median      median wall time of one flight (its own clock, in its worker)
  flight_cpu_s_median       median CPU time of one flight in its worker process
  sim_s_per_cpu_s_x_workers duration / flight_cpu_s_median x workers: the throughput the
                            workers give with a core each to themselves (what the wall
                            figures approach on an idle machine; immune to other load)
  flights_per_hour          at sim_s_per_wall_s
  success_rate              of the runs (a sanity check that the flights are real)

The machine may be shared: the figures are what it gave this time; run it side by side with
other figures when comparing. Progress lines go to stderr unless `--json`, which prints
the figures as one JSON object on the last line.

    .venv/bin/python bench/sweep_throughput.py [--runs 8] [--workers 2] [--json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path
from typing import Any

from flighttest.scenario import load_flight_scenario as load_scenario
from flighttest.sweep import SweepOptions, randomised_scenario, run_one, summarise
from flighttest.task_map import map_tasks

ROOT = Path(__file__).resolve().parents[1]


def timed_run(task: tuple[Any, float | None, float]) -> dict[str, Any]:
    """`flighttest.sweep.run_one` with the worker's wall-clock start and end (time.time)."""
    start, cpu = time.time(), time.process_time()
    result = run_one(task)
    return {**result, "_start_unix_s": start, "_end_unix_s": time.time(),
            "_cpu_s": time.process_time() - cpu}


def measure(scenario_path: Path, runs: int, workers: int, duration_s: float | None,
            scheduler: str | None, quiet: bool) -> dict[str, Any]:
    scenario = load_scenario(scenario_path)
    options = SweepOptions(runs=runs, duration_s=duration_s)
    duration = scenario.duration_s if duration_s is None else duration_s
    tasks = [(randomised_scenario(scenario, i, options), options, None) for i in range(runs)]

    def progress(index: int, result: dict[str, Any]) -> None:
        if not quiet:
            print(f"run {index}: success {result.get('success')} wall "
                  f"{result.get('wall_time_s', float('nan')):.1f} s", file=sys.stderr)

    wall0 = time.perf_counter()
    results = map_tasks(timed_run, tasks, scheduler=scheduler, workers=workers,
                        on_result=progress)
    wall = time.perf_counter() - wall0
    flights_span = (max(r["_end_unix_s"] for r in results)
                    - min(r["_start_unix_s"] for r in results))
    simulated = runs * duration
    summary = summarise([{k: v for k, v in r.items() if not k.startswith("_")}
                         for r in results])
    rate = simulated / wall
    return {
        "scenario": scenario.name, "runs": runs, "workers": workers,
        "duration_s": duration, "wall_s": wall,
        "sim_s_per_wall_s": rate,
        "sim_s_per_wall_s_flights": simulated / flights_span,
        "flight_wall_s_median": statistics.median(r["wall_time_s"] for r in results
                                                  if "wall_time_s" in r),
        "flight_cpu_s_median": statistics.median(r["_cpu_s"] for r in results),
        "sim_s_per_cpu_s_x_workers": max(workers, 1) * duration / statistics.median(
            r["_cpu_s"] for r in results),
        "flights_per_hour": 3600.0 * rate / duration,
        "success_rate": summary["success_rate"], "errors": summary["errors"],
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path, default=ROOT / "examples/single_obstacles.toml")
    parser.add_argument("--runs", type=int, default=8)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--duration", type=float, default=None,
                        help="seconds flown per run (default: the scenario's)")
    parser.add_argument("--scheduler", default=None, help="existing Dask scheduler address")
    parser.add_argument("--json", action="store_true", help="print one JSON object last")
    args = parser.parse_args(argv)
    if args.runs < 1 or args.workers < 0:
        parser.error("--runs must be >= 1 and --workers >= 0")
    figures = measure(args.scenario, args.runs, args.workers, args.duration, args.scheduler,
                      quiet=args.json)
    figures = {k: round(v, 3) if isinstance(v, float) else v for k, v in figures.items()}
    for key, value in figures.items():
        print(f"{key:28s} {value}")
    if args.json:
        print(json.dumps(figures))
    return 0 if figures["errors"] == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
