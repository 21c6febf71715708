"""Safety of the laser examples under variation (issue 16): success rate and clearance.

    .venv/bin/python bench/laser_safety.py [--examples building,city_laser,rrt_city]
        [--runs 100] [--workers 2] [--scheduler tcp://host:8786] [--seed 0]
        [--runs-file FILE] [--json]

Per example, `--runs` randomised flights (flighttest.laser_variants.randomised_laser_scenario:
building or city moved, start +-20 m and +-30 deg, goal moved, wind 0-8 m/s from anywhere
with gusts, laser noise 0.05-0.5 m and 0-10 % readings lost, upload delay 0.5-2 s plus up to
0.15 s per item), each flown in one process by `flighttest.laser_flight.fly_laser_behaviour`
(kinematic SITL, the ground station's laser behaviour, the daemon's one upload at a time)
and judged by `flighttest.laser_variants.fly_variant`: no contact of the wing-span sphere,
clearance >= half the behaviour's clearance margin, finite uploads, the goal reached where
it is due.

Runs go to Dask (flighttest/task_map.py: a local process cluster, or --scheduler); a tqdm
bar on stderr shows progress, silent with --json. Printed per example: success rate,
contacts, the clearance distribution (min, p1, p5, p50) and the worst runs (name, seed,
clearance, causes), and the same counts over the runs whose wind lies inside the turn
envelope of the behaviour's radius (flighttest.laser_variants.turn_envelope_wind_mps); with
--json one JSON object on the last line.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from flighttest.laser_variants import (  # noqa: E402
    LASER_EXAMPLES,
    fly_variant,
    randomised_laser_scenario,
    summarise_laser,
)
from flighttest.scenario import load_flight_scenario  # noqa: E402
from flighttest.task_map import map_tasks  # noqa: E402


def bench_example(name: str, runs: int, seed: int, workers: int, scheduler: str | None,
                  runs_file: Path | None, quiet: bool) -> dict[str, Any]:
    """The figures of one example's `runs` randomised flights."""
    from tqdm import tqdm

    scenario = load_flight_scenario(ROOT / "examples" / f"{name}.toml")
    tasks = [randomised_laser_scenario(name, scenario, i, seed) for i in range(runs)]
    bar = tqdm(total=runs, desc=name, disable=quiet, file=sys.stderr)

    def finished(index: int, result: dict[str, Any]) -> None:
        bar.update(1)
        if runs_file is not None:  # a campaign cut short still leaves its runs
            with runs_file.open("a", encoding="utf-8") as fh:
                fh.write(json.dumps(result) + "\n")

    t0 = time.perf_counter()
    try:
        results = map_tasks(fly_variant, tasks, scheduler=scheduler, workers=workers,
                            on_result=finished)
    finally:
        bar.close()
    return {"example": name, "base_seed": seed, **summarise_laser(results),
            "wall_s": time.perf_counter() - t0}


def _commit() -> str:
    done = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                          capture_output=True, text=True, check=False)
    return done.stdout.strip() or "unknown"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--examples", default=",".join(LASER_EXAMPLES),
                        help="comma-separated laser example names")
    parser.add_argument("--runs", type=int, default=100, help="flights per example")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--scheduler", default=None)
    parser.add_argument("--seed", type=int, default=0, help="base seed of the randomisation")
    parser.add_argument("--runs-file", type=Path, default=None,
                        help="append each finished run here as one JSON line")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    names = [n.strip() for n in args.examples.split(",") if n.strip()]
    unknown = [n for n in names if n not in LASER_EXAMPLES]
    if unknown or not names or args.runs < 1 or args.workers < 0:
        parser.error(f"--examples must name laser examples {LASER_EXAMPLES}, --runs must be "
                     f">= 1 and --workers >= 0 (got {unknown}, {args.runs}, {args.workers})")
    if args.runs_file is not None:
        args.runs_file.parent.mkdir(parents=True, exist_ok=True)
        args.runs_file.unlink(missing_ok=True)
    figures = []
    for name in names:
        f = bench_example(name, args.runs, args.seed, args.workers, args.scheduler,
                          args.runs_file, quiet=args.json)
        figures.append(f)
        c = f["clearance_m"]

        def fmt(v: float | None) -> str:
            return "-" if v is None else f"{v:.2f}"

        print(f"{name}: {f['successes']}/{f['runs']} succeeded "
              f"({100.0 * (f['success_rate'] or 0.0):.1f} %), {f['contacts']} contacts; "
              f"clearance (m) min {fmt(c['min'])} p1 {fmt(c['p1'])} p5 {fmt(c['p5'])} "
              f"p50 {fmt(c['p50'])} (required {fmt(f['required_clearance_m'])}); goal reached "
              f"{f['goal_reached_when_due']}/{f['goal_due']} where due; within the turn "
              f"envelope's wind: {f['in_turn_envelope']['successes']}/"
              f"{f['in_turn_envelope']['runs']} succeeded, "
              f"{f['in_turn_envelope']['contacts']} contacts")
        for w in f["worst_runs"]:
            print(f"  worst {w['name']} (seed {w['seed']}): {fmt(w['min_clearance_m'])} m "
                  f"{'; '.join(w['failures']) or 'success'}")
        sys.stdout.flush()
    if args.json:
        print(json.dumps({"examples": figures, "commit": _commit(),
                          "date": datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
