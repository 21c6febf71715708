"""Stall prevention: the Aerosonde's stall speed from its own lift model, AIRSPEED_MIN above it,
cruise requests below it refused (scenario, `sitl run`, PARAM_SET), and a sweep of cruise speeds
and bank demands on the 6-DOF model in which nothing stalls or departs."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl.airframe import Airframe
from sitl.autopilot import STALL_PREVENTION_MIN_ROLL_RAD, stall_roll_limit_rad
from sitl.inner_loops import InnerLoopDesign
from sitl.mission import Mission, NavWaypoint
from sitl.modes import FlightMode
from sitl.parameters import ParameterTable
from sitl.scenario import ScenarioError, parse_scenario
from sitl.simulation import Simulation
from sitl.sixdof import SixDofBatch
from sitl.stall import (
    STALL_MARGIN,
    default_airspeed_min_mps,
    max_lift_coefficient,
    stall_speed_mps,
    trimmed_lift_coefficient,
)
from sitl.trim import trim
from tests.sitl.mavlink_harness import REPO, make_in_process, of_type, scenario_text

AEROSONDE = Airframe.aerosonde()
V_STALL = stall_speed_mps(AEROSONDE)
V_MIN = default_airspeed_min_mps(AEROSONDE)


def test_stall_speed_carries_the_weight_at_the_maximum_lift_coefficient() -> None:
    alpha_max, cl_max = max_lift_coefficient(AEROSONDE)
    lift = 0.5 * AEROSONDE.air_density_kgpm3 * V_STALL**2 * AEROSONDE.wing_area_m2 * cl_max
    assert lift == pytest.approx(AEROSONDE.mass_kg * AEROSONDE.gravity_mps2, rel=1e-12)
    around = np.linspace(alpha_max - 0.05, alpha_max + 0.05, 201)
    assert trimmed_lift_coefficient(around, AEROSONDE).max() <= cl_max + 1e-9
    assert stall_speed_mps(AEROSONDE, 2.0) == pytest.approx(math.sqrt(2.0) * V_STALL)
    assert pytest.approx(14.68, abs=0.01) == V_STALL


def test_the_6dof_trims_just_above_the_stall_speed_and_not_well_below_it() -> None:
    near = trim(AEROSONDE, 1.02 * V_STALL)
    alpha_max, _ = max_lift_coefficient(AEROSONDE)
    assert near.alpha_rad < alpha_max
    with pytest.raises(ValueError):
        trim(AEROSONDE, 0.95 * V_STALL)


def test_default_airspeed_min_is_the_margin_above_stall_in_whole_metres_per_second() -> None:
    assert V_MIN == 18.0
    assert STALL_MARGIN * V_STALL <= V_MIN < STALL_MARGIN * V_STALL + 1.0
    scenario = parse_scenario(scenario_text("6dof", airspeed_mps=22.0))
    assert scenario.parameter_table()["AIRSPEED_MIN"] == V_MIN
    # The kinematic model cannot stall: its default stays ArduPlane's 9 m/s.
    assert parse_scenario(scenario_text("kinematic")).parameter_table()["AIRSPEED_MIN"] == 9.0


@pytest.mark.parametrize("airspeed_mps", [16.0, 17.0])
def test_a_scenario_cruise_below_airspeed_min_is_refused_naming_the_stall_speed(
        airspeed_mps: float) -> None:
    with pytest.raises(ScenarioError, match=r"stalls at 14\.7 m/s"):
        parse_scenario(scenario_text("6dof", airspeed_mps=airspeed_mps))


def test_an_airspeed_min_below_the_stall_speed_is_refused() -> None:
    text = scenario_text("6dof").replace("[parameters]", "[parameters]\nAIRSPEED_MIN = 14.0")
    with pytest.raises(ScenarioError, match=r"below the airframe's stall speed 14\.7 m/s"):
        parse_scenario(text)


def test_sitl_run_exits_2_with_the_stall_message(tmp_path: Path) -> None:
    path = tmp_path / "slow.toml"
    path.write_text(scenario_text("6dof", duration_s=5.0, airspeed_mps=16.0))
    done = subprocess.run([sys.executable, "-m", "sitl", "run", "--scenario", str(path),
                           "--report-dir", str(tmp_path / "out")], capture_output=True,
                          text=True, cwd=REPO, timeout=60)
    assert done.returncode == 2
    assert "stalls at 14.7 m/s" in done.stderr
    assert "Traceback" not in done.stderr


def test_param_set_of_a_cruise_below_airspeed_min_is_refused_and_the_old_value_echoed() -> None:
    v = make_in_process("6dof")
    got = v.exchange(mav.MAVLink_param_set_message(1, 1, b"AIRSPEED_CRUISE", 16.0, 9))
    assert of_type(got, "PARAM_VALUE")[-1].param_value == 20.0
    assert v.sim.params["AIRSPEED_CRUISE"] == 20.0
    text = "".join(m.text for m in of_type(got, "STATUSTEXT"))
    assert "AIRSPEED_MIN 18" in text and "14.7 m/s" in text
    # DO_CHANGE_SPEED goes through the same check.
    got = v.exchange(mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_DO_CHANGE_SPEED, 0,
                                                      0, 16.0, -1, 0, 0, 0, 0))
    assert v.sim.params["AIRSPEED_CRUISE"] == 20.0


@pytest.mark.parametrize("ratio", [1.05, 1.2, 1.5, 2.0])
def test_stall_roll_limit_keeps_the_load_factor_within_the_speed_ratio_squared(
        ratio: float) -> None:
    limit = stall_roll_limit_rad(math.radians(80.0), ratio * 18.0, 18.0)
    expected = max(math.acos(1.0 / ratio**2), STALL_PREVENTION_MIN_ROLL_RAD)
    assert limit == pytest.approx(expected)
    if limit > STALL_PREVENTION_MIN_ROLL_RAD:
        assert 1.0 / math.cos(limit) == pytest.approx(ratio**2)
    assert stall_roll_limit_rad(math.radians(20.0), ratio * 18.0, 18.0) == math.radians(20.0)
    assert stall_roll_limit_rad(math.radians(80.0), 15.0, 18.0) == STALL_PREVENTION_MIN_ROLL_RAD


def _fly(cruise_mps: float, mode: str, roll_deg: float, pitch_deg: float,
         duration_s: float = 14.0) -> dict[str, float]:
    """A 6-DOF Aerosonde at `cruise_mps` in `mode`; GUIDED holds (roll, pitch) setpoints for
    all but the last 3 s, after which they time out and GUIDED loiters."""
    params = ParameterTable({"AIRSPEED_CRUISE": cruise_mps}, stall_speed_mps=V_STALL,
                            airspeed_min_default_mps=V_MIN)
    body = SixDofBatch(1, altitude_m=150.0, airspeed_mps=cruise_mps,
                       design=InnerLoopDesign(roll_limit_rad=math.radians(80.0),
                                              pitch_limit_rad=math.radians(45.0)))
    sim = Simulation(body, Mission((NavWaypoint(0.0, 300.0, 150.0),), "loiter"), params=params,
                     energy_throttle=True)
    sim.set_mode(mode)
    worst = {"min_airspeed_mps": math.inf, "max_alpha_rad": -math.inf, "max_roll_deg": 0.0,
             "max_pitch_deg": 0.0, "altitude_loss_m": 0.0}
    while sim.time_s < duration_s:
        if mode == "GUIDED" and sim.time_s < duration_s - 3.0:
            sim.set_attitude_target(math.radians(roll_deg), math.radians(pitch_deg))
        sim.step()
        s = sim.state
        worst["min_airspeed_mps"] = min(worst["min_airspeed_mps"], float(s.airspeed_mps[0]))
        worst["max_alpha_rad"] = max(worst["max_alpha_rad"], float(s.alpha_rad[0]))
        worst["max_roll_deg"] = max(worst["max_roll_deg"], abs(math.degrees(s.roll_rad[0])))
        worst["max_pitch_deg"] = max(worst["max_pitch_deg"], abs(math.degrees(s.pitch_rad[0])))
        worst["altitude_loss_m"] = max(worst["altitude_loss_m"], 150.0 + float(s.down_m[0]))
    return worst


@pytest.mark.parametrize("cruise_mps", [18.0, 21.0, 25.0, 30.0])
@pytest.mark.parametrize("mode, roll_deg, pitch_deg",
                         [("LOITER", 0.0, 0.0), ("GUIDED", 45.0, 0.0), ("GUIDED", -80.0, 5.0)])
def test_no_accepted_cruise_and_bank_demand_loses_control(
        cruise_mps: float, mode: str, roll_deg: float, pitch_deg: float) -> None:
    worst = _fly(cruise_mps, mode, roll_deg, pitch_deg)
    alpha_max, _ = max_lift_coefficient(AEROSONDE)
    assert worst["max_alpha_rad"] < 0.85 * alpha_max, worst
    assert worst["min_airspeed_mps"] > V_STALL, worst
    assert worst["max_roll_deg"] <= 45.0 + 1.0, worst  # ROLL_LIMIT_DEG, its default
    assert worst["max_pitch_deg"] < 30.0, worst
    assert worst["altitude_loss_m"] < 60.0, worst


@pytest.mark.parametrize("mode", ["AUTO", "LOITER", "RTL", "GUIDED"])
def test_the_flown_bank_stays_within_roll_limit_deg_in_every_mode(mode: str) -> None:
    # Issue 21: the GUIDED loiter after the setpoints stopped banked 47.9 deg against 45.
    # 30 m/s needs 49 deg on the 80 m loiter circle, so every mode sits on the limit; GUIDED
    # first holds -80 deg setpoints, then (3 s after the last) loiters at the guided point.
    params = ParameterTable({"AIRSPEED_CRUISE": 30.0}, stall_speed_mps=V_STALL,
                            airspeed_min_default_mps=V_MIN)
    body = SixDofBatch(1, altitude_m=150.0, airspeed_mps=30.0,
                       design=InnerLoopDesign(roll_limit_rad=math.radians(80.0),
                                              pitch_limit_rad=math.radians(45.0)))
    square = tuple(NavWaypoint(n, e, 150.0) for n, e in
                   ((150.0, 0.0), (150.0, 150.0), (0.0, 150.0), (0.0, 0.0)))
    sim = Simulation(body, Mission(square, "loop"), params=params, energy_throttle=True)
    sim.set_mode(mode)
    worst = 0.0
    while sim.time_s < 20.0:
        if mode == "GUIDED" and sim.time_s < 6.0:
            sim.set_attitude_target(math.radians(-80.0), 0.0)
        sim.step()
        worst = max(worst, abs(math.degrees(float(sim.state.roll_rad[0]))))
    assert sim.mode == FlightMode[mode]
    assert 40.0 < worst <= 45.0


def test_the_outer_loop_gains_follow_a_parameter_set_and_are_reused_until_one() -> None:
    from sitl.modes import Navigator
    from sitl.path_manager import Point3

    params = ParameterTable()
    home = Point3(0.0, 0.0, 50.0)
    nav = Navigator(params, Mission((NavWaypoint(500.0, 0.0, 50.0),)), home, home)
    first = nav.parameter_gains()
    assert nav.parameter_gains() is first
    params.set("ROLL_LIMIT_DEG", 30.0)
    moved = nav.parameter_gains()
    assert moved.roll_limit_rad == pytest.approx(math.radians(30.0))
    assert moved.course_kp == first.course_kp and nav.parameter_gains() is moved
    with pytest.raises(ValueError):
        params.set("ROLL_LIMIT_DEG", float("nan"))
    assert nav.parameter_gains() is moved
