"""Stall prevention sweep on the 6-DOF Aerosonde: every accepted cruise airspeed (AIRSPEED_MIN
..AIRSPEED_MAX) against GUIDED bank demands up to and past the limit and the autopilot's own
loiter; prints the worst angle of attack (as a fraction of the stall angle), the lowest
airspeed against the stall speed, the largest bank and the largest altitude loss.

    python bench/stall_sweep.py [--json] [--step 1] [--duration 20]
"""

from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np

from sitl.airframe import Airframe
from sitl.inner_loops import InnerLoopDesign
from sitl.mission import Mission, NavWaypoint
from sitl.parameters import ParameterTable
from sitl.simulation import Simulation
from sitl.sixdof import SixDofBatch
from sitl.stall import default_airspeed_min_mps, max_lift_coefficient, stall_speed_mps


def fly(cruise_mps: float, mode: str, roll_deg: float, pitch_deg: float,
        duration_s: float) -> dict[str, float]:
    """Worst figures of one flight; GUIDED setpoints stop 3 s before the end (GUIDED loiter)."""
    airframe = Airframe.aerosonde()
    params = ParameterTable({"AIRSPEED_CRUISE": cruise_mps},
                            stall_speed_mps=stall_speed_mps(airframe),
                            airspeed_min_default_mps=default_airspeed_min_mps(airframe))
    body = SixDofBatch(1, altitude_m=150.0, airspeed_mps=cruise_mps,
                       design=InnerLoopDesign(roll_limit_rad=math.radians(80.0),
                                              pitch_limit_rad=math.radians(45.0)))
    sim = Simulation(body, Mission((NavWaypoint(0.0, 300.0, 150.0),), "loiter"), params=params,
                     energy_throttle=True)
    sim.set_mode(mode)
    alpha, airspeed, roll, loss = [], [], [], []
    while sim.time_s < duration_s:
        if mode == "GUIDED" and sim.time_s < duration_s - 3.0:
            sim.set_attitude_target(math.radians(roll_deg), math.radians(pitch_deg))
        sim.step()
        s = sim.state
        alpha.append(float(s.alpha_rad[0]))
        airspeed.append(float(s.airspeed_mps[0]))
        roll.append(abs(math.degrees(float(s.roll_rad[0]))))
        loss.append(150.0 + float(s.down_m[0]))
    return {"max_alpha_rad": max(alpha), "min_airspeed_mps": min(airspeed),
            "max_roll_deg": max(roll), "altitude_loss_m": max(loss)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--step", type=float, default=1.0)
    parser.add_argument("--duration", type=float, default=20.0)
    args = parser.parse_args(argv)
    airframe = Airframe.aerosonde()
    v_stall = stall_speed_mps(airframe)
    alpha_stall, _ = max_lift_coefficient(airframe)
    v_min = default_airspeed_min_mps(airframe)
    cases = [("LOITER", 0.0, 0.0)] + [("GUIDED", r, p) for r in (25.0, 45.0, 60.0, -80.0)
                                      for p in (0.0, 5.0)]
    rows = []
    for cruise in np.arange(v_min, 30.0 + 1e-9, args.step):
        for mode, roll, pitch in cases:
            r = fly(float(cruise), mode, roll, pitch, args.duration)
            rows.append({"cruise_mps": float(cruise), "mode": mode, "roll_deg": roll,
                         "pitch_deg": pitch, **r})
            if not args.json:
                print(f"{cruise:5.1f} m/s {mode:6s} roll {roll:+5.0f} pitch {pitch:3.0f}: "
                      f"alpha {r['max_alpha_rad'] / alpha_stall:5.2f} of stall, min Va "
                      f"{r['min_airspeed_mps']:5.1f}, bank {r['max_roll_deg']:5.1f}, "
                      f"lost {r['altitude_loss_m']:5.1f} m", flush=True)
    figures = {
        "stall_speed_mps": v_stall, "airspeed_min_mps": v_min, "cases": len(rows),
        "worst_alpha_fraction_of_stall": max(r["max_alpha_rad"] for r in rows) / alpha_stall,
        "min_airspeed_mps": min(r["min_airspeed_mps"] for r in rows),
        "max_roll_deg": max(r["max_roll_deg"] for r in rows),
        "max_altitude_loss_m": max(r["altitude_loss_m"] for r in rows),
    }
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    sys.exit(main())
