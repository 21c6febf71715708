"""Speed of the laser-era planners (seed ch. 2, A.4.2) on a seed-style random city.

1. Reactive planner (2.1.2): a 3 Hz forward laser (sitl.laser) on an aircraft weaving along a
   scanning path at 40 m towards a random city (sitl.city); every return is located, stored,
   and the planner re-run on all stored points. Time per return (percentiles), plan count.
2. Scanning paths (2.2): generation time for random 8-waypoint routes (percentiles, and per
   circle).
3. Dubins RRT* and RRT (A.4.2) from the city's south-west corner to its north-east corner:
   time to a first path, and for RRT* time to a path within 10 % of the best it finds in the
   budget, over several seeds (medians).

Prints one line per figure and, with --json, one JSON object on the last line.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from guidance.dubins import Pose
from guidance.laser_reactive import (
    LaserReturn,
    LaserSensorSpec,
    ObstacleMemory,
    ReactiveConfig,
    plan_reactive,
)
from guidance.obstacle_map import ObstacleMap, Rect
from guidance.rrt import DubinsRRT, RRTConfig
from guidance.scanning_paths import ScanSpec, scan_bounds, scanning_path
from sitl.city import CitySpec, generate_city
from sitl.laser import LaserSpec, measure_range
from sitl.world import World

SPEED_MPS = 13.0
ALTITUDE_M = 40.0


def _pct(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values), q))


def bench_reactive(seed: int) -> dict[str, float]:
    city = CitySpec(street_width_m=20.0, building_width_m=20.0, mean_height_m=60.0,
                    height_std_m=10.0, blocks_north=4, blocks_east=4, origin_north_m=250.0,
                    origin_east_m=-90.0, seed=seed)
    world = World(obstacles=generate_city(city))
    laser = LaserSpec(range_m=150.0, noise_m=0.1, rate_hz=3.0)
    sensor = LaserSensorSpec(max_range_m=laser.range_m, ground_down_m=0.0)
    cfg = ReactiveConfig(turn_radius_m=30.0, z_l_m=90.0, z_w_m=35.0)
    memory = ObstacleMemory(sensor, capacity=256)
    rng = np.random.default_rng(seed)
    w1, w2 = np.array([0.0, 0.0]), np.array([900.0, 0.0])
    # The aircraft weaves along a scanning path so the forward beam sweeps the city; the run
    # stops before the (open-loop) path would come within 20 m of a building.
    r, psi = 30.0, math.radians(60.0)
    spec = ScanSpec(r, psi, 2, max(laser.range_m, scan_bounds(r, psi, 2, 1.0).min_laser_range_m))
    path = scanning_path(np.vstack([w1, w2]), spec)
    times: list[float] = []
    plans = 0
    for k in range(int(path.length_m / SPEED_MPS * laser.rate_hz)):
        n, e, h = path.poses_at_distances(np.array([k * SPEED_MPS / laser.rate_hz]))[0]
        pos = np.array([n, e, -ALTITUDE_M])
        if world.clearance_m(pos[None, :])[0] < 20.0:
            break
        reading = measure_range(world, laser, pos, 0.0, 0.0, float(h), rng)
        rng_m = laser.range_m if reading.range_m is None else reading.range_m
        t0 = time.perf_counter()
        memory.add(LaserReturn(rng_m, float(n), float(e), -ALTITUDE_M, 0.0, 0.0, float(h)))
        plan = plan_reactive(pos[:2], float(h), w1, w2, memory.points_ne(), cfg)
        times.append(time.perf_counter() - t0)
        plans += plan is not None
    return {
        "reactive_returns": float(len(times)),
        "reactive_points_stored": float(len(memory)),
        "reactive_ms_per_return_p50": 1e3 * _pct(times, 50),
        "reactive_ms_per_return_p95": 1e3 * _pct(times, 95),
        "reactive_ms_per_return_max": 1e3 * max(times),
        "reactive_returns_with_plan": float(plans),
    }


def bench_scanning(seed: int, routes: int) -> dict[str, float]:
    r, psi, n = 30.0, math.radians(60.0), 2
    spec = ScanSpec(r, psi, n, scan_bounds(r, psi, n, 1.0).min_laser_range_m)
    rng = np.random.default_rng(seed)
    times, per_circle = [], []
    for _ in range(routes):
        wps = np.cumsum(rng.uniform(-400.0, 400.0, (8, 2)), axis=0)
        t0 = time.perf_counter()
        path = scanning_path(wps, spec)
        dt = time.perf_counter() - t0
        times.append(dt)
        per_circle.append(dt / len(path.arcs))
    return {
        "scan_ms_per_route_p50": 1e3 * _pct(times, 50),
        "scan_ms_per_route_p95": 1e3 * _pct(times, 95),
        "scan_us_per_circle_p50": 1e6 * _pct(per_circle, 50),
    }


def _city_map() -> ObstacleMap:
    spec = CitySpec(street_width_m=60.0, building_width_m=40.0, blocks_north=5,
                    blocks_east=5, seed=1)
    rects = tuple(Rect(b.north_m, b.east_m, b.length_m, b.width_m, b.yaw_rad)
                  for b in generate_city(spec))
    return ObstacleMap(rects, (-80.0, 5 * spec.pitch_m + 20.0, -80.0, 5 * spec.pitch_m + 20.0))


def _run_rrt(obstacle_map: ObstacleMap, rewire: bool, seed: int, iterations: int
             ) -> tuple[list[tuple[float, float]], float]:
    cfg = RRTConfig(turn_radius_m=20.0, margin_m=5.0, step_m=50.0, rewire=rewire)
    start = Pose(-50.0, -50.0, math.radians(45.0))
    goal = Pose(500.0, 500.0, math.radians(45.0))
    t0 = time.perf_counter()
    planner = DubinsRRT(obstacle_map, start, goal, cfg, np.random.default_rng(seed))
    history: list[tuple[float, float]] = []
    seen = 0
    for _ in range(iterations):
        planner.step(1)
        if len(planner.cost_history) > seen:
            seen = len(planner.cost_history)
            history.append((time.perf_counter() - t0, planner.cost_history[-1][1]))
    return history, time.perf_counter() - t0


def bench_rrt(seeds: int, iterations: int) -> dict[str, float]:
    obstacle_map = _city_map()
    star_first, star_within, star_total, star_best, rrt_first, rrt_cost = [], [], [], [], [], []
    for seed in range(seeds):
        hist, total = _run_rrt(obstacle_map, True, seed, iterations)
        if hist:
            best = hist[-1][1]
            star_first.append(hist[0][0])
            star_within.append(next(t for t, c in hist if c <= 1.1 * best))
            star_best.append(best)
        star_total.append(total)
        hist, _ = _run_rrt(obstacle_map, False, seed, iterations)
        if hist:
            rrt_first.append(hist[0][0])
            rrt_cost.append(hist[0][1])
    out = {
        "rrt_seeds": float(seeds),
        "rrt_iterations": float(iterations),
        "rrtstar_found_fraction": len(star_first) / seeds,
        "rrtstar_s_per_1000_iterations": 1000.0 * float(np.median(star_total)) / iterations,
        "rrt_found_fraction": len(rrt_first) / seeds,
    }
    if star_first:
        out["rrtstar_s_to_first_path_p50"] = float(np.median(star_first))
        out["rrtstar_s_to_within_10pct_of_best_p50"] = float(np.median(star_within))
        out["rrtstar_best_length_m_p50"] = float(np.median(star_best))
    if rrt_first:
        out["rrt_s_to_first_path_p50"] = float(np.median(rrt_first))
        out["rrt_first_length_m_p50"] = float(np.median(rrt_cost))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object last")
    parser.add_argument("--seeds", type=int, default=5, help="RRT runs per planner")
    parser.add_argument("--iterations", type=int, default=1500, help="RRT iterations per run")
    args = parser.parse_args()
    figures: dict[str, float] = {}
    figures.update(bench_reactive(seed=0))
    figures.update(bench_scanning(seed=0, routes=50))
    figures.update(bench_rrt(args.seeds, args.iterations))
    for key, value in figures.items():
        print(f"{key}: {value:.4g}")
    if args.json:
        print(json.dumps(figures))


if __name__ == "__main__":
    main()
