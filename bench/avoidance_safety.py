"""Safety of the vision avoidance under variation (issue 16): success rate and clearance.

    .venv/bin/python bench/avoidance_safety.py [--examples single_obstacles,two_obstacles,...]
        [--runs 1000] [--workers 2] [--scheduler tcp://host:8786] [--seed 0]
        [--report-dir DIR] [--json]

Per example, `--runs` randomised flights of `gcs sweep` (flighttest.sweep.randomised_scenario: posts
0-12 m off their leg either side, some 100-300 m after a corner, a second post in view in a
quarter of the runs, start heading +-30 deg, wind 0-8 m/s from anywhere with light or
moderate gusts, airspeed from AIRSPEED_MIN + 2 m/s to 28 m/s, video delay 0.1-0.4 s with
0.05 s jitter and 5 % frame drop), each flown by `flighttest.flight_harness.fly_in_process`
(6-DOF SITL, MAVLink bytes, the daemon's Pipeline) and judged by
`flighttest.flight_harness.failure_causes`: the wing-span sphere keeps the example's required
clearance (half its safety margin unless its [success] says otherwise), the altitude stays
above the floor, every waypoint due is reached, no NaN is sent, the estimate does not
diverge.

Runs go to Dask (flighttest/task_map.py: a local process cluster, or --scheduler); a tqdm
bar on stderr shows progress, silent with --json. Printed per example: success rate,
contacts (clearance 0), the clearance distribution (min, p1, p5, p50), the estimator's RMSE
and NEES, and the worst runs (name, clearance, causes); with --json one JSON object on the
last line. Camera examples only: the laser examples fly another harness (gcs.laser_flight,
bench/laser_sweep.py).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from flighttest.scenario import load_flight_scenario as load_scenario  # noqa: E402
from flighttest.sweep import SweepOptions, randomised_scenario, run_one, summarise  # noqa: E402
from flighttest.task_map import map_tasks  # noqa: E402

CAMERA_EXAMPLES = ("single_obstacles", "two_obstacles", "underpass")


def bench_example(name: str, runs: int, seed: int, workers: int, scheduler: str | None,
                  report_dir: Path | None, quiet: bool) -> dict[str, Any]:
    """The figures of one example's `runs` randomised flights."""
    from tqdm import tqdm

    scenario = load_scenario(ROOT / "examples" / f"{name}.toml")
    options = SweepOptions(runs=runs, base_seed=seed)
    root = None if report_dir is None else str(report_dir / name)
    tasks = [(randomised_scenario(scenario, i, options), options, root) for i in range(runs)]
    bar = tqdm(total=runs, desc=name, disable=quiet, file=sys.stderr)
    stream = None if report_dir is None else report_dir / f"{name}.runs.jsonl"
    if stream is not None:
        stream.parent.mkdir(parents=True, exist_ok=True)
        stream.unlink(missing_ok=True)

    def finished(index: int, result: dict[str, Any]) -> None:
        bar.update(1)
        if stream is not None:  # a campaign cut short still leaves its runs
            with stream.open("a", encoding="utf-8") as fh:
                fh.write(json.dumps({"index": index, **result}) + "\n")

    t0 = time.perf_counter()
    try:
        results = map_tasks(run_one, tasks, scheduler=scheduler, workers=workers,
                            on_result=finished)
    finally:
        bar.close()
    if report_dir is not None:
        from flighttest.sweep import prune_report_dirs

        prune_report_dirs(results)
    summary = summarise(results)
    c = summary["min_clearance_m"]
    return {
        "example": name, "runs": runs, "base_seed": seed,
        "success_rate": summary["success_rate"], "successes": summary["successes"],
        "contacts": sum(1 for r in results if r.get("collided")
                        or (r.get("min_clearance_m") is not None and r["min_clearance_m"] <= 0.0)),
        "errors": summary["errors"],
        "clearance_m": {k: c[k] for k in ("min", "p1", "p5", "p50")},
        "required_clearance_m": results[0].get("required_clearance_m") if results else None,
        "min_altitude_m": min((r["min_altitude_m"] for r in results
                               if r.get("min_altitude_m") is not None), default=None),
        "range_rmse_m_mean": summary["range_rmse_m_mean"],
        "range_rmse_m_max": summary["range_rmse_m_max"],
        "nees_mean_mean": summary["nees_mean_mean"],
        "worst_runs": summary["worst_runs"],
        "failed_runs": summary["failed_runs"],
        "wall_s": time.perf_counter() - t0,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--examples", default=",".join(CAMERA_EXAMPLES),
                        help="comma-separated example names (camera examples)")
    parser.add_argument("--runs", type=int, default=1000, help="flights per example")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--scheduler", default=None)
    parser.add_argument("--seed", type=int, default=0, help="base seed of the randomisation")
    parser.add_argument("--report-dir", type=Path, default=None,
                        help="<example>.runs.jsonl as runs finish, and the failed and the 5 "
                        "lowest-clearance runs' folders here")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    names = [n.strip() for n in args.examples.split(",") if n.strip()]
    unknown = [n for n in names if n not in CAMERA_EXAMPLES]
    if unknown or args.runs < 1:
        parser.error(f"--examples must name camera examples {CAMERA_EXAMPLES} and --runs "
                     f"must be >= 1 (got {unknown}, {args.runs})")
    figures = []
    for name in names:
        f = bench_example(name, args.runs, args.seed, args.workers, args.scheduler,
                          args.report_dir, quiet=args.json)
        figures.append(f)
        c = f["clearance_m"]

        def fmt(v: float | None) -> str:
            return "-" if v is None else f"{v:.2f}"

        print(f"{name}: {f['successes']}/{f['runs']} succeeded "
              f"({100.0 * (f['success_rate'] or 0.0):.1f} %), {f['contacts']} contacts; "
              f"clearance (m) min {fmt(c['min'])} p1 {fmt(c['p1'])} p5 {fmt(c['p5'])} "
              f"p50 {fmt(c['p50'])} (required {fmt(f['required_clearance_m'])})")
        for w in f["worst_runs"]:
            print(f"  worst {w['name']}: {fmt(w['min_clearance_m'])} m "
                  f"{'; '.join(w['failures']) or 'success'}")
        sys.stdout.flush()
    if args.json:
        print(json.dumps({"examples": figures}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
