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

Runs go to Dask (flighttest/task_map.py: a local process cluster, or --scheduler) through
the safety benches' front end (flighttest.safety_bench: a progress bar on stderr when stdout
is a terminal, none with --json). Printed per example: success rate,
contacts, the clearance distribution (min, p1, p5, p50) and the worst runs (name, seed,
clearance, causes), and the same counts over the runs whose wind lies inside the turn
envelope of the behaviour's radius (flighttest.laser_variants.turn_envelope_wind_mps); with
--json one JSON object on the last line.
"""

from __future__ import annotations

import json
import subprocess
import sys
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
from flighttest.safety_bench import (  # noqa: E402
    append_json_line,
    fly_example,
    parse_safety_args,
    print_example,
    safety_parser,
)
from flighttest.scenario import load_flight_scenario  # noqa: E402


def bench_example(name: str, runs: int, seed: int, workers: int, scheduler: str | None,
                  runs_file: Path | None, quiet: bool) -> dict[str, Any]:
    """The figures of one example's `runs` randomised flights."""
    scenario = load_flight_scenario(ROOT / "examples" / f"{name}.toml")
    tasks = [randomised_laser_scenario(name, scenario, i, seed) for i in range(runs)]

    def finished(index: int, result: dict[str, Any]) -> None:
        if runs_file is not None:
            append_json_line(runs_file, result)

    results, wall_s = fly_example(name, fly_variant, tasks, scheduler=scheduler,
                                  workers=workers, quiet=quiet, on_run=finished)
    return {"example": name, "base_seed": seed, **summarise_laser(results), "wall_s": wall_s}


def _commit() -> str:
    done = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                          capture_output=True, text=True, check=False)
    return done.stdout.strip() or "unknown"


def main(argv: list[str] | None = None) -> int:
    parser = safety_parser(__doc__.split("\n\n")[0], "laser", LASER_EXAMPLES, 100)
    parser.add_argument("--runs-file", type=Path, default=None,
                        help="append each finished run here as one JSON line")
    args, names = parse_safety_args(parser, "laser", LASER_EXAMPLES, argv)
    if args.runs_file is not None:
        args.runs_file.parent.mkdir(parents=True, exist_ok=True)
        args.runs_file.unlink(missing_ok=True)
    figures = []
    for name in names:
        f = bench_example(name, args.runs, args.seed, args.workers, args.scheduler,
                          args.runs_file, quiet=args.json)
        figures.append(f)
        envelope = f["in_turn_envelope"]
        print_example(name, f, f"; goal reached {f['goal_reached_when_due']}/{f['goal_due']} "
                      f"where due; within the turn envelope's wind: {envelope['successes']}/"
                      f"{envelope['runs']} succeeded, {envelope['contacts']} contacts")
    if args.json:
        print(json.dumps({"examples": figures, "commit": _commit(),
                          "date": datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
