"""The command-line front end of the safety benches (bench/avoidance_safety.py for the camera
examples, bench/laser_safety.py for the laser examples): their common arguments and the check
of the examples named, one example's randomised runs mapped over Dask
(flighttest/task_map.py) behind a progress bar (gcs.progress), and the per-example summary
printed (success rate, contacts, the clearance percentiles, the worst runs).

What a bench flies and how it sums an example up stay in the bench: `fly_example` takes the
flight function and its tasks, `print_example` the figures the bench made of the results.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from flighttest.task_map import ResultSink, map_tasks
from gcs.progress import progress_bar


def safety_parser(description: str, kind: str, examples: Sequence[str],
                  default_runs: int) -> argparse.ArgumentParser:
    """The arguments every safety bench takes: --examples (default: all `examples`), --runs,
    --workers, --scheduler, --seed and --json; a bench adds its own after these."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--examples", default=",".join(examples),
                        help=f"comma-separated {kind} example names")
    parser.add_argument("--runs", type=int, default=default_runs, help="flights per example")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--scheduler", default=None)
    parser.add_argument("--seed", type=int, default=0, help="base seed of the randomisation")
    parser.add_argument("--json", action="store_true")
    return parser


def parse_safety_args(parser: argparse.ArgumentParser, kind: str, examples: Sequence[str],
                      argv: list[str] | None = None) -> tuple[argparse.Namespace, list[str]]:
    """The parsed arguments and the example names asked for; a usage error (exit status 2)
    unless every name is one of `examples`, at least one is named, --runs >= 1 and
    --workers >= 0."""
    args = parser.parse_args(argv)
    names = [n.strip() for n in args.examples.split(",") if n.strip()]
    unknown = [n for n in names if n not in examples]
    if unknown or not names or args.runs < 1 or args.workers < 0:
        parser.error(f"--examples must name {kind} examples {tuple(examples)}, --runs must be "
                     f">= 1 and --workers >= 0 (got {unknown}, {args.runs}, {args.workers})")
    return args, names


def append_json_line(path: Path, record: dict[str, Any]) -> None:
    """`record` as one JSON line at the end of `path` (a campaign cut short keeps its runs)."""
    with path.open("a", encoding="utf-8") as fh:
        fh.write(json.dumps(record) + "\n")


def fly_example(name: str, func: Callable[[Any], dict[str, Any]], tasks: Sequence[Any], *,
                scheduler: str | None, workers: int, quiet: bool,
                on_run: ResultSink | None = None) -> tuple[list[dict[str, Any]], float]:
    """[func(task) for task in tasks] on Dask (`map_tasks`) behind a progress bar named
    `name` (none with `quiet`), on_run(index, result) as each run finishes; and the wall
    time (s) the runs took."""
    t0 = time.perf_counter()
    with progress_bar(len(tasks), name, quiet) as bar:
        def finished(index: int, result: Any) -> None:
            bar.update(1)
            if on_run is not None:
                on_run(index, result)

        results = map_tasks(func, tasks, scheduler=scheduler, workers=workers,
                            on_result=finished)
    return results, time.perf_counter() - t0


def _m(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}"


def print_example(name: str, figures: dict[str, Any], more: str = "") -> None:
    """One example's summary on stdout: successes, contacts, the clearance percentiles (min,
    p1, p5, p50) against the required clearance, then `more`, then a line per worst run (its
    name, its seed when it has one, its clearance and why it failed)."""
    c = figures["clearance_m"]
    print(f"{name}: {figures['successes']}/{figures['runs']} succeeded "
          f"({100.0 * (figures['success_rate'] or 0.0):.1f} %), {figures['contacts']} "
          f"contacts; clearance (m) min {_m(c['min'])} p1 {_m(c['p1'])} p5 {_m(c['p5'])} "
          f"p50 {_m(c['p50'])} (required {_m(figures['required_clearance_m'])}){more}")
    for w in figures["worst_runs"]:
        seed = f" (seed {w['seed']})" if "seed" in w else ""
        print(f"  worst {w['name']}{seed}: {_m(w['min_clearance_m'])} m "
              f"{'; '.join(w['failures']) or 'success'}")
    sys.stdout.flush()
