"""The GUIDED step script on the 6-DOF Aerosonde, flown in-process on the sim clock: roll and
pitch steps as SET_ATTITUDE_TARGET would give them (thrust ignored, type_mask 196), measured
with the step-response behaviour's own figures (rise 10-90 %, overshoot), and the altitude
change over the script. ArduPlane 4.7-dev measured 0.28 s rise, ~20 % overshoot and +15 m.

    python bench/roll_steps.py [--json] [--airspeed 25]
"""

from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np

from gcs.behaviours.step_response import step_metrics
from sitl.airframe import Airframe
from sitl.inner_loops import InnerLoopDesign
from sitl.mission import Mission, NavWaypoint
from sitl.parameters import ParameterTable
from sitl.simulation import Simulation
from sitl.sixdof import SixDofBatch
from sitl.stall import default_airspeed_min_mps, stall_speed_mps

STEPS: tuple[tuple[float, float, float], ...] = (
    (20.0, 0.0, 5.0), (-20.0, 0.0, 5.0), (0.0, 5.0, 4.0), (0.0, 0.0, 3.0))
"""(roll deg, pitch deg, hold s): examples/step_response.toml's script, 17 s."""


def fly(airspeed_mps: float, arduplane: bool = True, setpoint_rate_hz: float = 25.0
        ) -> dict[str, float]:
    airframe = Airframe.aerosonde()
    params = ParameterTable({"AIRSPEED_CRUISE": airspeed_mps, "PTCH_LIM_MAX_DEG": 15.0,
                             "PTCH_LIM_MIN_DEG": -15.0},
                            stall_speed_mps=stall_speed_mps(airframe),
                            airspeed_min_default_mps=default_airspeed_min_mps(airframe))
    body = SixDofBatch(1, altitude_m=100.0, airspeed_mps=airspeed_mps,
                       design=InnerLoopDesign(roll_limit_rad=math.radians(80.0),
                                              pitch_limit_rad=math.radians(45.0)))
    sim = Simulation(body, Mission((NavWaypoint(5000.0, 0.0, 100.0),), "loiter"),
                     params=params, arduplane_roll_response=arduplane,
                     energy_throttle=True)
    sim.run_until(2.0)
    sim.set_mode("GUIDED")
    start_alt = sim.position.altitude_m
    times, rolls = [], []
    t0 = sim.time_s
    bounds = []
    period = 1.0 / setpoint_rate_hz
    for roll_deg, pitch_deg, hold_s in STEPS:
        begin = sim.time_s
        next_send = begin
        while sim.time_s < begin + hold_s - 1e-9:
            if sim.time_s >= next_send - 1e-9:
                sim.set_attitude_target(math.radians(roll_deg), math.radians(pitch_deg))
                next_send += period
            sim.step()
            times.append(sim.time_s)
            rolls.append(float(sim.state.roll_rad[0]))
        bounds.append((begin, sim.time_s, roll_deg))
    t, y = np.array(times), np.array(rolls)
    figures: dict[str, float] = {}
    previous = 0.0
    for k, (begin, end, roll_deg) in enumerate(bounds[:2]):
        m = step_metrics(t, y, index=k, axis="roll", start_time_s=begin, end_time_s=end,
                         initial_rad=math.radians(previous), target_rad=math.radians(roll_deg))
        figures[f"roll_step_{k}_rise_s"] = float("nan") if m.rise_time_s is None else m.rise_time_s
        figures[f"roll_step_{k}_overshoot_pct"] = m.overshoot_pct
        previous = roll_deg
    figures["altitude_change_m"] = sim.position.altitude_m - start_alt
    figures["script_s"] = sim.time_s - t0
    figures["min_airspeed_mps"] = float(min(sim.state.airspeed_mps))
    return figures


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--airspeed", type=float, default=25.0)
    args = parser.parse_args(argv)
    figures = {f"{key}_arduplane_response": value
               for key, value in fly(args.airspeed).items()}
    figures.update({f"{key}_fast_response": value
                    for key, value in fly(args.airspeed, arduplane=False).items()})
    if not args.json:
        for key, value in figures.items():
            print(f"{key:28s} {value:8.3f}")
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    sys.exit(main())
