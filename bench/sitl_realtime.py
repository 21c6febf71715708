"""How fast the SITL flies, and how well, per shipped example scenario.

For each scenario: real-time factor at speedup 0 (simulated s / wall s, in-process, no truth
log), per-step wall time percentiles, waypoints reached and the worst closest approach to a
mission item. `--json` prints the figures as one JSON object on the last line.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from sitl.scenario import load_scenario
from sitl.simulation import Simulation

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ("square", "square_wind", "kinematic_square", "orbit")


def measure(name: str, duration_s: float | None) -> dict[str, float | int | str]:
    scenario = load_scenario(ROOT / "examples" / f"{name}.toml")
    sim = Simulation.from_scenario(scenario)
    end_s = scenario.duration_s if duration_s is None else min(duration_s, scenario.duration_s)
    steps = round(end_s / sim.control_period_s)
    per_step = np.empty(steps)
    start = time.perf_counter()
    for k in range(steps):
        t0 = time.perf_counter()
        sim.step()
        per_step[k] = time.perf_counter() - t0
    wall_s = time.perf_counter() - start
    closest = [d for d in sim.closest_approach_m() if np.isfinite(d)]
    return {
        "scenario": name,
        "model": scenario.aircraft.model,
        "simulated_s": sim.time_s,
        "real_time_factor": sim.time_s / wall_s,
        "step_us_p50": float(np.percentile(per_step, 50) * 1e6),
        "step_us_p95": float(np.percentile(per_step, 95) * 1e6),
        "waypoints_reached": sim.waypoints_reached,
        "worst_closest_approach_m": max(closest),
        "max_cross_track_m": sim.max_cross_track_m,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--json", action="store_true", help="last line: one JSON object")
    parser.add_argument("--duration-s", type=float, default=None,
                        help="fly at most this long per scenario (default: its duration_s)")
    args = parser.parse_args()
    results = [measure(name, args.duration_s) for name in SCENARIOS]
    for r in results:
        print(f"{r['scenario']:>17} ({r['model']:>9}): x{r['real_time_factor']:6.1f} real time, "
              f"step p50 {r['step_us_p50']:6.0f} us p95 {r['step_us_p95']:6.0f} us, "
              f"{r['waypoints_reached']} items reached, worst closest approach "
              f"{r['worst_closest_approach_m']:.1f} m, max cross-track "
              f"{r['max_cross_track_m']:.1f} m")
    if args.json:
        print(json.dumps({r["scenario"]: r for r in results}))


if __name__ == "__main__":
    main()
