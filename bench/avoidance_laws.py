"""Closed-loop figures of the reactive avoidance laws (seed chapter 3).

1. Single obstacle, Theorem 3.2.1: orbit radius vs R sqrt(1 + tan^2 eta_d) over a grid of
   radii and eta_d (relative error percentiles).
2. Supervisor Monte Carlo: random obstacle offset, radius and detection dropout rate on a
   straight mission leg; collision-free rate, surface clearance percentiles, hand-back
   reasons.
3. Two obstacles, Theorem 3.3.1: random starts between two posts; final |rho_d| / |rho_d0|,
   final cross-track from the bisector, fraction of steps with the acos clamp active.

Prints one line per figure and, with --json, one JSON object on the last line.
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from guidance.messages import EdgeEstimate, PassSide
from guidance.single_obstacle import (
    GRAVITY_MPS2,
    AvoidanceMode,
    ObstacleSighting,
    SingleObstacleGains,
    SingleObstacleSupervisor,
    SupervisorConfig,
    SupervisorInput,
    SupervisorState,
    limit_cycle_radius_m,
    single_obstacle_roll,
)
from guidance.two_obstacles import TwoObstacleGains, two_obstacle_command

V = 13.0


def _step(x: np.ndarray, roll: float, dt: float) -> np.ndarray:
    return x + dt * np.array(
        [V * math.cos(x[2]), V * math.sin(x[2]), GRAVITY_MPS2 / V * math.tan(roll)]
    )


def orbit_errors() -> list[float]:
    errors = []
    for radius in (10.0, 25.0, 50.0):
        for eta_d_deg in (15.0, 25.0, 35.0):
            gains = SingleObstacleGains(
                k_per_s=0.8,
                edge_bearing_rad=math.radians(eta_d_deg),
                half_fov_rad=math.radians(40.0),
                roll_limit_rad=math.radians(75.0),
            )
            x = np.array([-4.0 * radius, 0.3 * radius, 0.0])
            dt = 0.01
            rhos = []
            for i in range(int(120.0 / dt)):
                rho = math.hypot(x[0], x[1])
                eta = math.atan2(-x[1], -x[0]) - x[2]
                eta = (eta + math.pi) % (2 * math.pi) - math.pi
                half = math.asin(min(radius / rho, 1.0))
                edge = EdgeEstimate(math.sqrt(max(rho**2 - radius**2, 0.0)), eta - half)
                x = _step(x, single_obstacle_roll(edge, V, PassSide.LEFT, gains), dt)
                if i * dt > 90.0:
                    rhos.append(math.hypot(x[0], x[1]))
            expected = limit_cycle_radius_m(radius, gains.edge_bearing_rad)
            errors.append(float(np.max(np.abs(np.array(rhos) / expected - 1.0))))
    return errors


def supervisor_monte_carlo(runs: int, rng: np.random.Generator) -> dict[str, float]:
    fov = math.radians(30.0)
    config = SupervisorConfig(
        gains=SingleObstacleGains(half_fov_rad=fov, edge_bearing_rad=math.radians(22.0))
    )
    sup = SingleObstacleSupervisor(config)
    clearances, passed, lost = [], 0, 0
    for _ in range(runs):
        radius = float(rng.uniform(5.0, 20.0))
        centre = (150.0, float(rng.uniform(-radius, radius)))
        dropout = float(rng.uniform(0.0, 0.6))
        x, state, dt = np.array([0.0, 0.0, 0.0]), SupervisorState(), 0.05
        clearance = math.inf
        for i in range(int(30.0 / dt)):
            course = -math.atan2(0.005 * x[1], 1.0)
            dn, de = centre[0] - x[0], centre[1] - x[1]
            rho = math.hypot(dn, de)
            eta = (math.atan2(de, dn) - x[2] + math.pi) % (2 * math.pi) - math.pi
            half = math.asin(min(radius / rho, 1.0))
            lo, hi = eta - half, eta + half
            sighting = None
            if not (hi < -fov or lo > fov) and rng.uniform() >= dropout:
                sighting = ObstacleSighting(
                    math.sqrt(max(rho**2 - radius**2, 1e-6)),
                    max(lo, -fov),
                    min(hi, fov),
                    left_clipped=lo < -fov,
                    right_clipped=hi > fov,
                )
            before = state.mode
            state, out = sup.step(
                state, SupervisorInput(i * dt, x[0], x[1], x[2], V, course, sighting)
            )
            if before is not AvoidanceMode.MISSION and out.mode is AvoidanceMode.MISSION:
                passed += out.reason == "passed the obstacle"
                lost += out.reason != "passed the obstacle"
            if out.setpoint is None:
                err = (course - x[2] + math.pi) % (2 * math.pi) - math.pi
                roll = max(-0.6, min(0.6, 1.5 * err))
            else:
                roll = out.setpoint.roll_rad
            x = _step(x, roll, dt)
            clearance = min(clearance, math.hypot(x[0] - centre[0], x[1] - centre[1]) - radius)
        clearances.append(clearance)
    c = np.array(clearances)
    return {
        "supervisor_runs": float(runs),
        "supervisor_collision_free_rate": float(np.mean(c > 0.0)),
        "supervisor_clearance_p5_m": float(np.percentile(c, 5)),
        "supervisor_clearance_p50_m": float(np.percentile(c, 50)),
        "supervisor_handback_passed": float(passed),
        "supervisor_handback_lost": float(lost),
    }


def two_obstacle_monte_carlo(runs: int, rng: np.random.Generator) -> dict[str, float]:
    gains = TwoObstacleGains(k1_per_s=0.02, k2_per_s=0.6, roll_limit_rad=math.radians(45.0))
    posts = ((100.0, -20.0), (100.0, 20.0))
    ratios, cross, clamped_frac = [], [], []
    for _ in range(runs):
        x = np.array([0.0, float(rng.uniform(-12.0, 12.0)), float(rng.uniform(-0.2, 0.2))])
        dt = 0.02
        clamped = 0
        rho_d0 = None
        steps = int(7.0 / dt)
        for _ in range(steps):
            edges = []
            for pn, pe in posts:
                dn, de = pn - x[0], pe - x[1]
                eta = (math.atan2(de, dn) - x[2] + math.pi) % (2 * math.pi) - math.pi
                edges.append(EdgeEstimate(math.hypot(dn, de), eta))
            cmd = two_obstacle_command(edges[0], edges[1], gains)
            rho_d0 = cmd.range_difference_m if rho_d0 is None else rho_d0
            clamped += cmd.acos_clamped
            x = _step(x, cmd.roll_rad, dt)
        ratios.append(abs(cmd.range_difference_m) / max(abs(rho_d0 or 0.0), 1e-9))
        cross.append(abs(x[1]))
        clamped_frac.append(clamped / steps)
    return {
        "two_obstacle_runs": float(runs),
        "two_obstacle_rho_d_ratio_p50": float(np.percentile(ratios, 50)),
        "two_obstacle_rho_d_ratio_p95": float(np.percentile(ratios, 95)),
        "two_obstacle_cross_track_p50_m": float(np.percentile(cross, 50)),
        "two_obstacle_cross_track_p95_m": float(np.percentile(cross, 95)),
        "two_obstacle_acos_clamped_step_fraction": float(np.mean(clamped_frac)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object last")
    parser.add_argument("--runs", type=int, default=100, help="Monte Carlo runs per study")
    parser.add_argument("--seed", type=int, default=7)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    errors = orbit_errors()
    figures = {
        "orbit_radius_rel_error_max": max(errors),
        "orbit_radius_rel_error_p50": float(np.percentile(errors, 50)),
    }
    figures |= supervisor_monte_carlo(args.runs, rng)
    figures |= two_obstacle_monte_carlo(args.runs, rng)
    for key, value in figures.items():
        print(f"{key:45s} {value:.4g}")
    if args.json:
        print(json.dumps(figures))


if __name__ == "__main__":
    main()
