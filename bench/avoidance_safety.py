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
above the floor, every waypoint due is reached (the time the detours cost allowed:
`flighttest.detour_time`), no NaN is sent, the estimate does not
diverge.

Runs go to Dask (flighttest/task_map.py: a local process cluster, or --scheduler) through
the safety benches' front end (flighttest.safety_bench: a progress bar on stderr when stdout
is a terminal, none with --json). Printed per example: success rate,
contacts (clearance 0), the clearance distribution (min, p1, p5, p50), the estimator's RMSE
and NEES, and the worst runs (name, clearance, causes); with --json one JSON object on the
last line. Camera examples only: the laser examples fly another harness (gcs.laser_flight,
bench/laser_sweep.py).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from flighttest.safety_bench import (  # noqa: E402
    append_json_line,
    fly_example,
    parse_safety_args,
    print_example,
    safety_parser,
)
from flighttest.scenario import load_flight_scenario  # noqa: E402
from flighttest.sweep import (  # noqa: E402
    SweepOptions,
    prune_report_dirs,
    randomised_scenario,
    run_one,
    summarise,
)

CAMERA_EXAMPLES = ("single_obstacles", "two_obstacles", "underpass")


def bench_example(name: str, runs: int, seed: int, workers: int, scheduler: str | None,
                  report_dir: Path | None, quiet: bool) -> dict[str, Any]:
    """The figures of one example's `runs` randomised flights."""
    scenario = load_flight_scenario(ROOT / "examples" / f"{name}.toml")
    options = SweepOptions(runs=runs, base_seed=seed)
    root = None if report_dir is None else str(report_dir / name)
    tasks = [(randomised_scenario(scenario, i, options), options, root) for i in range(runs)]
    stream = None if report_dir is None else report_dir / f"{name}.runs.jsonl"
    if stream is not None:
        stream.parent.mkdir(parents=True, exist_ok=True)
        stream.unlink(missing_ok=True)

    def finished(index: int, result: dict[str, Any]) -> None:
        if stream is not None:
            append_json_line(stream, {"index": index, **result})

    results, wall_s = fly_example(name, run_one, tasks, scheduler=scheduler, workers=workers,
                                  quiet=quiet, on_run=finished)
    if report_dir is not None:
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
        "wall_s": wall_s,
    }


def main(argv: list[str] | None = None) -> int:
    parser = safety_parser(__doc__.split("\n\n")[0], "camera", CAMERA_EXAMPLES, 1000)
    parser.add_argument("--report-dir", type=Path, default=None,
                        help="<example>.runs.jsonl as runs finish, and the failed and the 5 "
                        "lowest-clearance runs' folders here")
    args, names = parse_safety_args(parser, "camera", CAMERA_EXAMPLES, argv)
    figures = []
    for name in names:
        figures.append(bench_example(name, args.runs, args.seed, args.workers, args.scheduler,
                                     args.report_dir, quiet=args.json))
        print_example(name, figures[-1])
    if args.json:
        print(json.dumps({"examples": figures}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
