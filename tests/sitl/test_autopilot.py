"""Outer loops (course -> roll, altitude -> pitch, airspeed) and the parameter table:
limits, anti-windup, closed-loop convergence on the kinematic model, and that every
parameter refuses bad values and changes how the aircraft flies."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sitl.aircraft import StabilisedCommand
from sitl.autopilot import OuterLoopGains, OuterLoopInput, OuterLoops
from sitl.kinematic import KinematicBatch, KinematicParams
from sitl.mission import Mission, NavLand, NavWaypoint
from sitl.parameters import PARAMETER_SPECS, ParameterTable
from sitl.scenario import parse_scenario
from sitl.simulation import Simulation
from sitl.takeoff_landing import NavTakeoff
from sitl.wind_sources import SteadyWind
from tests.sitl.mavlink_harness import scenario_text

GAINS = OuterLoopGains.from_parameters(ParameterTable())


def test_roll_follows_the_shorter_way_round_and_is_clamped() -> None:
    loops = OuterLoops()
    right = loops.roll(GAINS, math.radians(10.0), 0.0, 0.0, 0.02)
    assert 0.0 < right < GAINS.roll_limit_rad
    # 350 deg -> 10 deg is a 20 deg turn to the right, not 340 to the left.
    assert loops.roll(GAINS, math.radians(10.0), math.radians(350.0), 0.0, 0.02) > 0.0
    assert OuterLoops().roll(GAINS, math.pi - 0.01, 0.0, 0.0, 0.02) == pytest.approx(
        GAINS.roll_limit_rad)
    assert OuterLoops().roll(GAINS, -(math.pi - 0.01), 0.0, 0.0, 0.02) == pytest.approx(
        -GAINS.roll_limit_rad)


def test_pitch_is_clamped_to_the_pitch_limits() -> None:
    assert OuterLoops().pitch(GAINS, 1000.0, 0.0, 0.0, 0.02) == pytest.approx(GAINS.pitch_max_rad)
    assert OuterLoops().pitch(GAINS, -1000.0, 0.0, 0.0, 0.02) == pytest.approx(
        GAINS.pitch_min_rad)


def test_integrators_do_not_wind_up_while_saturated() -> None:
    loops = OuterLoops()
    for _ in range(5000):
        loops.roll(GAINS, math.pi - 0.1, 0.0, 0.0, 0.02)
        loops.pitch(GAINS, 500.0, 0.0, 0.0, 0.02)
    assert loops.course_integral_rad_s == 0.0
    assert loops.altitude_integral_m_s == 0.0


@settings(max_examples=100, deadline=None)
@given(course=st.floats(-10.0, 10.0), cmd=st.floats(-10.0, 10.0), alt=st.floats(0.0, 500.0),
       alt_cmd=st.floats(0.0, 500.0), climb=st.floats(-20.0, 20.0),
       airspeed=st.floats(0.0, 60.0))
def test_commands_always_lie_within_the_limits(course: float, cmd: float, alt: float,
                                               alt_cmd: float, climb: float,
                                               airspeed: float) -> None:
    out = OuterLoops().command(GAINS, OuterLoopInput(course, alt, climb), cmd, alt_cmd,
                               airspeed, 0.3, 0.02)
    assert abs(out.roll_rad) <= GAINS.roll_limit_rad
    assert GAINS.pitch_min_rad <= out.pitch_rad <= GAINS.pitch_max_rad
    assert GAINS.airspeed_min_mps <= out.airspeed_mps <= GAINS.airspeed_max_mps


def test_bad_loop_inputs_are_refused() -> None:
    sample = OuterLoopInput(0.0, 100.0, 0.0)
    with pytest.raises(ValueError, match="dt_s"):
        OuterLoops().command(GAINS, sample, 0.0, 100.0, 13.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="altitude_cmd_m"):
        OuterLoops().command(GAINS, sample, 0.0, math.nan, 13.0, 0.0, 0.02)
    with pytest.raises(ValueError, match="finite"):
        OuterLoopInput(math.inf, 0.0, 0.0)


def test_closed_loops_settle_on_the_commanded_course_and_altitude_in_wind() -> None:
    """Kinematic aircraft (seed eq 4.1-4.5 + pitch), 4 m/s crosswind: the ground course and
    the altitude reach their commands and the integrators remove the steady error."""
    params = KinematicParams(roll_limit_rad=math.radians(80.0),
                             pitch_limit_rad=math.radians(45.0), airspeed_min_mps=5.0,
                             airspeed_max_mps=40.0)
    body = KinematicBatch(1, altitude_m=100.0, airspeed_mps=13.0, params=params)
    loops = OuterLoops()
    wind = np.array([[0.0, 4.0, 0.0]])
    for _ in range(3000):  # 60 s
        s = body.state
        out = loops.command(GAINS, OuterLoopInput(float(s.course_rad[0]),
                                                  float(s.altitude_m[0]),
                                                  float(s.climb_rate_mps[0])),
                            math.radians(-120.0), 130.0, 15.0, 0.0, 0.02)
        body.step(StabilisedCommand(np.array([out.roll_rad]), np.array([out.pitch_rad]),
                                    np.array([out.airspeed_mps])), wind, 0.02)
    s = body.state
    assert math.degrees(s.course_rad[0]) == pytest.approx(-120.0, abs=0.5)
    assert s.altitude_m[0] == pytest.approx(130.0, abs=0.5)
    assert s.airspeed_mps[0] == pytest.approx(15.0, abs=0.1)


# ------------------------------------------------------------------ parameter table


def test_every_parameter_has_an_arduplane_style_name_and_a_valid_default() -> None:
    table = ParameterTable()
    assert set(table) == {spec.name for spec in PARAMETER_SPECS}
    for required in ("ROLL_LIMIT_DEG", "PTCH_LIM_MAX_DEG", "PTCH_LIM_MIN_DEG", "AIRSPEED_CRUISE",
                     "WP_RADIUS", "WP_LOITER_RAD", "RTL_ALTITUDE", "TKOFF_ALT"):
        assert required in table
    assert "GUID_TIMEOUT" not in table and "ALT_HOLD_RTL" not in table  # not ArduPlane's


@pytest.mark.parametrize("name,value,reason", [
    ("ROLL_LIMIT_DEG", math.nan, "not a finite number"),
    ("ROLL_LIMIT_DEG", math.inf, "not a finite number"),
    ("ROLL_LIMIT_DEG", 95.0, "outside"),
    ("PTCH_LIM_MIN_DEG", 5.0, "outside"),
    ("AIRSPEED_CRUISE", 35.0, "AIRSPEED_MAX"),
    ("AIRSPEED_MIN", 20.0, "AIRSPEED_MIN <= AIRSPEED_CRUISE"),
    ("WP_LOITER_RAD", 0.5, "at least 1 m"),
    ("RTL_ALTITUDE", -0.5, "RTL_ALTITUDE is -1"),
    ("WP_RADIUS", "10", "expected a number"),
    ("WP_RADIUS", True, "expected a number"),
    ("NO_SUCH_PARAM", 1.0, "unknown parameter"),
])
def test_set_refuses_bad_values_with_a_reason_and_changes_nothing(name: str, value: object,
                                                                  reason: str) -> None:
    table = ParameterTable()
    before = table.as_dict()
    assert reason in (table.check(name, value) or "")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=reason.replace("(", r"\(")):
        table.set(name, value)  # type: ignore[arg-type]
    assert table.as_dict() == before


@settings(max_examples=100, deadline=None)
@given(index=st.integers(0, len(PARAMETER_SPECS) - 1), fraction=st.floats(0.0, 1.0))
def test_set_accepts_in_range_values_unless_a_relation_breaks(index: int, fraction: float
                                                             ) -> None:
    spec = PARAMETER_SPECS[index]
    value = spec.minimum + fraction * (spec.maximum - spec.minimum)
    table = ParameterTable()
    reason = table.check(spec.name, value)
    if reason is None:
        table.set(spec.name, value)
        assert table[spec.name] == value
    else:
        assert spec.name in reason


def test_update_applies_related_parameters_together() -> None:
    table = ParameterTable()
    table.update({"AIRSPEED_MIN": 18.0, "AIRSPEED_MAX": 32.0, "AIRSPEED_CRUISE": 25.0})
    assert (table["AIRSPEED_MIN"], table["AIRSPEED_CRUISE"]) == (18.0, 25.0)


# Values that differ from the defaults; the guided-tour flight below exercises them all.
CHANGED = {
    "ROLL_LIMIT_DEG": 25.0, "PTCH_LIM_MAX_DEG": 8.0, "PTCH_LIM_MIN_DEG": -8.0,
    "AIRSPEED_CRUISE": 16.0, "AIRSPEED_MIN": 11.0, "AIRSPEED_MAX": 20.0, "WP_RADIUS": 20.0,
    "WP_LOITER_RAD": -60.0, "RTL_ALTITUDE": 40.0, "TKOFF_ALT": 90.0, "CRS_KP": 0.8,
    "CRS_KI": 1.0, "ALT_KP": 0.01, "ALT_KI": 0.03, "ALT_KD": 0.2, "VF_CHI_INF_DEG": 2.0,
    "VF_K_LINE": 0.5, "VF_K_ORBIT": 8.0,
}


def _tour(overrides: dict[str, float]) -> np.ndarray:
    """AUTO over two legs (climbing), then GUIDED with a clamped setpoint that times out,
    then RTL, then TAKEOFF; returns the track (north, east, altitude) sampled every step."""
    params = KinematicParams(roll_limit_rad=math.radians(80.0),
                             pitch_limit_rad=math.radians(45.0), airspeed_min_mps=5.0,
                             airspeed_max_mps=40.0)
    body = KinematicBatch(1, altitude_m=80.0, airspeed_mps=13.0, params=params)
    mission = Mission((NavWaypoint(150.0, 30.0, 110.0), NavWaypoint(150.0, 250.0, 70.0)))
    table = ParameterTable()
    table.update(overrides)
    sim = Simulation(body, mission, params=table, wind=SteadyWind(1.0, -2.0),
                     control_period_s=0.05)
    track: list[tuple[float, float, float]] = []
    sim.add_step_hook(lambda t, s: track.append((s.north_m[0], s.east_m[0], s.altitude_m[0])))
    sim.run_until(25.0)
    sim.set_mode("GUIDED")
    sim.set_attitude_target(math.radians(70.0), math.radians(30.0), thrust=0.5)
    sim.run_until(30.0)
    sim.set_attitude_target(math.radians(-70.0), math.radians(-30.0))
    sim.run_until(45.0)
    sim.set_mode("RTL")
    sim.run_until(60.0)
    sim.set_mode("TAKEOFF")
    sim.run_until(75.0)
    return np.array(track)


# The landing's parameters, each changing a 6-DOF NAV_LAND (`_landing_tour`).
LANDING_CHANGED = {
    "LAND_FLARE_ALT": 8.0, "LAND_FLARE_SEC": 6.0, "LAND_PITCH_DEG": 15.0,
    "LAND_DISARMDELAY": 2.0, "TECS_LAND_ARSPD": 25.0, "TECS_LAND_SINK": 1.5,
    "LEVEL_ROLL_LIMIT": 0.0,
}


def _landing_tour(overrides: dict[str, float]) -> tuple[np.ndarray, list[bool]]:
    """A 6-DOF ground start: NAV_TAKEOFF, a waypoint, NAV_LAND in a crosswind, then the
    roll-out; returns the track and the armed flag of every step."""
    sim = Simulation.from_scenario(parse_scenario(scenario_text("6dof", start="ground")),
                                   wind=SteadyWind(0.0, -3.0))
    sim.params.update(overrides)
    sim.set_mission(Mission((NavTakeoff(0.0, 0.0, 30.0), NavWaypoint(500.0, 0.0, 30.0),
                             NavLand(1100.0, 0.0, 0.0))))
    track: list[tuple[float, float, float]] = []
    armed: list[bool] = []

    def record(t: float, s: object) -> None:
        track.append((sim.position.north_m, sim.position.east_m, sim.position.altitude_m))
        armed.append(sim.armed)

    sim.add_step_hook(record)
    sim.set_armed(True)
    sim.set_mode("AUTO")
    sim.run_until(95.0)
    return np.array(track), armed


def test_every_landing_parameter_changes_the_landing() -> None:
    reference, reference_armed = _landing_tour({"LAND_DISARMDELAY": 5.0})
    assert not reference_armed[-1]  # landed and disarmed within the tour
    for name, value in LANDING_CHANGED.items():
        overrides = {"LAND_DISARMDELAY": 5.0, name: value}
        track, armed = _landing_tour(overrides)
        gap_m = float(np.max(np.linalg.norm(track - reference, axis=1)))
        assert gap_m > 0.5 or armed != reference_armed, (
            f"{name} = {value} left the landing unchanged ({gap_m:.2f} m)")


def test_every_parameter_changes_the_flight() -> None:
    assert set(CHANGED) | set(LANDING_CHANGED) == {spec.name for spec in PARAMETER_SPECS}
    reference = _tour({})
    for name, value in CHANGED.items():
        overrides = {name: value}
        if name == "AIRSPEED_MIN":
            overrides["AIRSPEED_CRUISE"] = 13.0
        if name == "AIRSPEED_MAX":
            overrides["AIRSPEED_CRUISE"] = 13.0
        track = _tour(overrides)
        gap_m = float(np.max(np.linalg.norm(track - reference, axis=1)))
        assert gap_m > 2.0, f"{name} = {value} left the flight unchanged ({gap_m:.2f} m)"


def _rise_and_overshoot(t: list[float], y: list[float], start: float, target: float
                        ) -> tuple[float, float]:
    """10-90 % rise time and overshoot (%) of samples y(t) of a step start -> target."""
    n = [(v - start) / (target - start) for v in y]
    t10 = next(ti for ti, ni in zip(t, n, strict=True) if ni >= 0.1)
    t90 = next(ti for ti, ni in zip(t, n, strict=True) if ni >= 0.9)
    return t90 - t10, 100.0 * max(0.0, max(n) - 1.0)


def test_guided_roll_steps_rise_and_overshoot_as_arduplanes_and_keep_altitude() -> None:
    # ArduPlane 4.7-dev SITL, the same +-20 deg steps: 0.28 s rise, ~20 % overshoot; the
    # SITL before the roll reference model: 0.17-0.19 s, 1-8 %, and 27 m lost over the script.
    text = scenario_text("6dof", airspeed_mps=25.0).replace(
        "altitude_m = 100.0\n", 'altitude_m = 100.0\nroll_response = "arduplane"\n', 1)
    scenario = parse_scenario(text)
    assert scenario.aircraft.roll_response == "arduplane"
    sim = Simulation.from_scenario(scenario)
    sim.run_until(2.0)
    sim.set_mode("GUIDED")
    start_alt = sim.position.altitude_m
    figures = []
    previous = 0.0
    for roll_deg, pitch_deg, hold_s in ((20.0, 0.0, 5.0), (-20.0, 0.0, 5.0),
                                        (0.0, 5.0, 4.0), (0.0, 0.0, 3.0)):
        t: list[float] = []
        y: list[float] = []
        end = sim.time_s + hold_s
        while sim.time_s < end - 1e-9:
            if sim.clock.steps % 2 == 0:  # 25 Hz setpoints
                sim.set_attitude_target(math.radians(roll_deg), math.radians(pitch_deg))
            sim.step()
            t.append(sim.time_s)
            y.append(math.degrees(float(sim.state.roll_rad[0])))
        if roll_deg != previous:
            figures.append(_rise_and_overshoot(t, y, previous, roll_deg))
        previous = roll_deg
    for rise_s, overshoot_pct in figures[:2]:
        assert 0.24 < rise_s < 0.32
        assert 14.0 < overshoot_pct < 26.0
    assert sim.position.altitude_m - start_alt > -12.0
