"""Orbit shapes of the side-camera tracking law in the seed's scenarios (seed 4.5-4.6).

Flies the law of `guidance.target_tracking` on the seed's kinematics (eq 4.1-4.5, first-order
roll, 5 m/s from the North) and prints, per scenario, the eccentricity of the last two orbits
(conic fit), the seed's figure for it, the eta = 0 theory Vw / Va, the largest bearing and
vertical offset seen and the share of steps whose roll was clipped. The seed gives no altitude
for its simulations; 100 m is used (``--altitude-m``).

    .venv/bin/python bench/target_tracking.py [--json] [--altitude-m 100] [--duration-s 240]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math

import numpy as np

from guidance.target_tracking import NuRule, TrackingGains, TrackingLimits
from guidance.tracking_design import minimum_standoff_m
from guidance.tracking_kinematics import WindNE
from guidance.tracking_simulation import (
    ClosedLoopCase,
    conic_eccentricity,
    last_orbit_slice,
    simulate_tracking,
)
from vision.camera import CameraSpec

AIRSPEED = 13.0
CAMERA = CameraSpec(azimuth_rad=0.5 * math.pi, depression_rad=math.radians(30.0))

# (name, wind speed m/s, k1, eta_bar deg, phi_bar deg, seed eccentricity or None)
SCENARIOS = [
    ("sim eta_bar 0 phi_bar 20", 5.0, 3.0, 0.0, 20.0, 0.42),
    ("sim eta_bar 30 phi_bar 20", 5.0, 3.0, 30.0, 20.0, 0.33),
    ("sim eta_bar 0 phi_bar 30", 5.0, 3.0, 0.0, 30.0, None),
    ("sim eta_bar 30 phi_bar 30", 5.0, 3.0, 30.0, 30.0, None),
    ("flight eta_bar 10 phi_bar 15", 2.0, 3.0, 10.0, 15.0, 0.17),
]


def run(altitude_m: float, duration_s: float, rule: NuRule) -> list[dict[str, object]]:
    """Fly every scenario with the given nu rule; one row of figures per scenario."""
    rows: list[dict[str, object]] = []
    for name, wind_speed, k1, eta_bar_deg, phi_bar_deg, seed_ecc in SCENARIOS:
        limits = TrackingLimits.from_camera(
            CAMERA, math.radians(eta_bar_deg), math.radians(phi_bar_deg), altitude_m)
        gains = TrackingGains(k1_per_s=k1, theta=0.5, rule=rule)
        standoff = minimum_standoff_m(gains, limits, AIRSPEED, wind_speed,
                                      steady_orbit_only=True)
        if standoff is None:
            rows.append({"scenario": name, "rule": rule.value, "feasible": False})
            continue
        gains = dataclasses.replace(gains, standoff_m=1.2 * standoff)
        start = 1.2 * standoff * (AIRSPEED + wind_speed) / (AIRSPEED - wind_speed)
        result = simulate_tracking(ClosedLoopCase(
            gains, limits, AIRSPEED, WindNE.from_meteorological(wind_speed, 0.0), start, 0.0,
            0.0, duration_s))
        orbit = last_orbit_slice(result, 2)
        rows.append({
            "scenario": name,
            "rule": rule.value,
            "feasible": True,
            "eccentricity": round(conic_eccentricity(result.north_m[orbit], result.east_m[orbit]),
                                  4),
            "seed_eccentricity": seed_ecc,
            "theory_eta0": round(wind_speed / AIRSPEED, 4),
            "standoff_m": round(gains.standoff_m, 1),
            "range_m": [round(float(result.range_m[orbit].min()), 1),
                        round(float(result.range_m[orbit].max()), 1)],
            "max_bearing_deg": round(math.degrees(float(np.max(np.abs(result.bearing_rad)))), 2),
            "max_vertical_offset_deg": round(
                math.degrees(float(np.max(np.abs(result.vertical_offset_rad)))), 2),
            "vertical_half_fov_deg": round(math.degrees(0.5 * CAMERA.vfov_rad), 2),
            "roll_limited_share": round(result.roll_limited_steps / len(result.time_s), 4),
        })
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object last")
    parser.add_argument("--altitude-m", type=float, default=100.0)
    parser.add_argument("--duration-s", type=float, default=240.0)
    args = parser.parse_args()
    rows = []
    for rule in (NuRule.CONTINUOUS, NuRule.DISCRETE):
        rows.extend(run(args.altitude_m, args.duration_s, rule))
    for row in rows:
        print("  ".join(f"{key}={value}" for key, value in row.items()))
    if args.json:
        print(json.dumps({"altitude_m": args.altitude_m, "airspeed_mps": AIRSPEED,
                          "scenarios": rows}))


if __name__ == "__main__":
    main()
