"""The Simulation API: AUTO missions pass their waypoints (both models, with and without
wind), GUIDED setpoints are followed, clamped and time out into a loiter at the guided
point, AUTO resumes its item, and the run is deterministic on the simulation clock."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from sitl.aircraft import KinematicState
from sitl.autopilot import ROLL_LIMIT_MARGIN
from sitl.mission import Mission, NavWaypoint
from sitl.modes import FlightMode
from sitl.scenario import (
    AircraftConfig,
    MissionConfig,
    Scenario,
    WaypointConfig,
    WindConfig,
)
from sitl.simulation import Simulation


def _square(model: str, side_m: float, airspeed: float, wind: WindConfig,
            end_action: str = "loop", duration_s: float = 100.0) -> Scenario:
    corners = [(side_m, 0.0), (side_m, side_m), (0.0, side_m), (0.0, 0.0)]
    return Scenario(
        name="sq", duration_s=duration_s, seed=3,
        aircraft=AircraftConfig(airspeed_mps=airspeed, altitude_m=100.0, model=model),  # type: ignore[arg-type]
        waypoints=[WaypointConfig(n, e, 100.0) for n, e in corners],
        wind=wind, mission=MissionConfig(end_action),  # type: ignore[arg-type]
        parameters={"AIRSPEED_MIN": 18.0} if model == "6dof" else {},
    )


def _kinematic(**kw: object) -> Simulation:
    scenario = _square("kinematic", 200.0, 13.0, WindConfig(), **kw)  # type: ignore[arg-type]
    return Simulation.from_scenario(scenario)


CALM = WindConfig()
WINDY = WindConfig(speed_mps=5.0, from_deg=315.0, gusts="light")


# limit_m bounds the distance from the legs. A 90 deg corner entered at ArduPlane's turn
# distance min(WP_RADIUS, L1) (53 m at 13 m/s, 90 m at 25 m/s) cuts inside the corner by
# up to ~(sqrt 2 - 1) d / sqrt 2 (a circle tangent to both legs at d): 16 m and 26 m.
@pytest.mark.parametrize("model,side,airspeed,wind,limit_m", [
    ("kinematic", 200.0, 13.0, CALM, 30.0),
    ("kinematic", 200.0, 13.0, WINDY, 40.0),
    ("6dof", 400.0, 25.0, CALM, 30.0),
    ("6dof", 400.0, 25.0, WINDY, 40.0),
])
def test_auto_mission_passes_every_waypoint(model: str, side: float, airspeed: float,
                                            wind: WindConfig, limit_m: float) -> None:
    scenario = _square(model, side, airspeed, wind, end_action="loiter")
    sim = Simulation.from_scenario(scenario)
    lap_s = 4.0 * side / (airspeed - wind.speed_mps)
    sim.run_until(lap_s + 25.0)
    assert [p.index for p in sim.passes] == [0, 1, 2, 3]
    assert sim.navigator.mission_finished
    # Corners are cut from ArduPlane's turn distance on (<= WP_RADIUS): what stays small is
    # the distance from the mission's legs.
    closest = sim.closest_approach_m()
    assert max(closest) < sim.params["WP_RADIUS"], closest
    assert sim.max_cross_track_m < limit_m
    assert sim.mode == FlightMode.AUTO
    assert abs(sim.position.altitude_m - 100.0) < 10.0


def test_mission_ending_with_rtl_flies_home_and_circles_it() -> None:
    sim = _kinematic(end_action="rtl")
    sim.run_until(150.0)
    assert sim.mode == FlightMode.RTL
    assert [c.reason for c in sim.mode_changes] == ["mission complete"]
    p = sim.position
    distance = math.hypot(p.north_m - sim.home.north_m, p.east_m - sim.home.east_m)
    assert distance == pytest.approx(sim.params.loiter_radius_m, abs=5.0)


def test_guided_setpoints_are_followed_clamped_and_time_out_into_a_loiter() -> None:
    sim = _kinematic()
    sim.run_until(10.0)
    sim.set_mode("GUIDED")
    entry = sim.position
    assert sim.guided_point == entry
    sim.set_attitude_target(math.radians(20.0), math.radians(3.0))
    sim.run_until(12.0)
    assert math.degrees(sim.state.roll_rad[0]) == pytest.approx(20.0, abs=0.5)
    assert math.degrees(sim.state.pitch_rad[0]) == pytest.approx(3.0, abs=0.3)
    # Beyond the limits: clamped to ROLL_LIMIT_DEG and PTCH_LIM_MAX_DEG.
    # Beyond the limits: clamped to PTCH_LIM_MAX_DEG, and to ROLL_LIMIT_DEG less the margin
    # the commands keep free (a held 20 deg climb would trade the speed away, as TECS does).
    sim.set_attitude_target(math.radians(75.0), math.radians(40.0))
    sim.run_until(sim.time_s + 0.1)
    assert math.degrees(sim.last_command.pitch_rad) == pytest.approx(20.0)
    sim.set_attitude_target(math.radians(75.0), math.radians(3.0))
    sent_s = sim.time_s
    sim.run_until(sent_s + 2.9)
    flown = 45.0 * (1.0 - ROLL_LIMIT_MARGIN)
    assert math.degrees(sim.last_command.roll_rad) == pytest.approx(flown, abs=0.2)
    assert math.degrees(sim.state.roll_rad[0]) == pytest.approx(flown, abs=0.5)
    # 3 s after the last setpoint the autopilot takes roll and pitch back; mode stays GUIDED.
    sim.run_until(sent_s + 3.2)
    assert sim.mode == FlightMode.GUIDED
    assert math.degrees(sim.last_command.pitch_rad) < 19.0
    sim.run_until(sent_s + 120.0)
    p = sim.position
    assert math.hypot(p.north_m - entry.north_m, p.east_m - entry.east_m) == pytest.approx(
        sim.params.loiter_radius_m, abs=4.0)
    assert p.altitude_m == pytest.approx(entry.altitude_m, abs=2.0)


def test_guided_timeout_is_arduplanes_fixed_3_s_on_the_sim_clock() -> None:
    sim = _kinematic()
    sim.set_mode(FlightMode.GUIDED)
    sim.set_attitude_target(0.4, 0.0)
    sim.run_until(2.9)
    assert sim.last_command.roll_rad == pytest.approx(0.4)
    sim.run_until(3.2)
    assert sim.last_command.roll_rad != pytest.approx(0.4)


def test_reposition_moves_the_guided_loiter_and_thrust_sets_airspeed() -> None:
    sim = _kinematic()
    sim.set_guided_point(400.0, -300.0, 120.0)
    assert sim.mode == FlightMode.GUIDED
    sim.run_until(150.0)
    p = sim.position
    assert math.hypot(p.north_m - 400.0, p.east_m + 300.0) == pytest.approx(
        sim.params.loiter_radius_m, abs=4.0)
    assert p.altitude_m == pytest.approx(120.0, abs=2.0)
    sim.set_attitude_target(0.0, 0.0, thrust=1.0)
    sim.run_until(152.5)
    assert sim.last_command.airspeed_mps == sim.params["AIRSPEED_MAX"]
    assert sim.state.airspeed_mps[0] > 24.0
    sim.set_attitude_target(0.0, 0.0, thrust=0.0)
    sim.run_until(152.6)
    assert sim.last_command.airspeed_mps == sim.params["AIRSPEED_MIN"]


def test_switching_back_to_auto_resumes_the_current_item() -> None:
    sim = _kinematic()
    sim.run_until(18.0)  # past waypoint 0 (200 m north at 13 m/s, reached 53 m before it)
    item = sim.current_item
    assert item == 1
    sim.set_mode("LOITER")
    sim.run_until(60.0)
    assert sim.current_item == item
    sim.set_mode(10, reason="operator")  # ArduPlane custom_mode AUTO
    assert [(c.new, c.reason) for c in sim.mode_changes] == [(FlightMode.LOITER, "command"),
                                                             (FlightMode.AUTO, "operator")]
    passes_before = sim.waypoints_reached
    sim.run_until(120.0)
    assert sim.passes[passes_before].index == item


def test_set_current_item_and_cruise_airspeed_take_effect() -> None:
    sim = _kinematic()
    sim.set_current_item(2)
    sim.set_cruise_airspeed(16.0)
    sim.run_until(40.0)
    assert sim.passes[0].index == 2
    assert sim.state.airspeed_mps[0] == pytest.approx(16.0, abs=0.1)


def test_refused_commands_leave_the_simulation_unchanged() -> None:
    sim = _kinematic()
    with pytest.raises(ValueError, match="GUIDED only"):
        sim.set_attitude_target(0.1, 0.0)
    with pytest.raises(ValueError, match="needs a pilot"):
        sim.set_mode("MANUAL")
    with pytest.raises(ValueError, match="unknown flight mode"):
        sim.set_mode("ACRO")
    with pytest.raises(ValueError, match="AIRSPEED_CRUISE"):
        sim.set_cruise_airspeed(80.0)
    with pytest.raises(ValueError, match="does not exist"):
        sim.set_current_item(7)
    with pytest.raises(ValueError, match="finite"):
        sim.set_guided_point(math.nan, 0.0, 100.0)
    assert sim.mode == FlightMode.AUTO and sim.current_item == 0
    sim.set_mode("GUIDED")
    with pytest.raises(ValueError, match="finite"):
        sim.set_attitude_target(math.nan, 0.0)
    with pytest.raises(ValueError, match="thrust"):
        sim.set_attitude_target(0.0, 0.0, thrust=1.5)
    assert sim.last_setpoint is None
    sim.run_until(1.0)
    assert np.isfinite(sim.aircraft.full_state()).all()


def test_runs_are_deterministic_and_hooks_see_every_step() -> None:
    tracks = []
    for _ in range(2):
        sim = Simulation.from_scenario(_square("kinematic", 200.0, 13.0, WINDY))
        seen: list[tuple[float, KinematicState]] = []
        sim.add_step_hook(lambda t, s, seen=seen: seen.append((t, s)))  # type: ignore[misc]
        sim.run_until(5.0)
        assert [round(t, 9) for t, _ in seen] == [round(0.02 * k, 9) for k in range(1, 251)]
        assert sim.time_boot_ms == 5000
        tracks.append(sim.aircraft.full_state())
    np.testing.assert_array_equal(tracks[0], tracks[1])


def test_run_until_stops_when_asked() -> None:
    sim = _kinematic()
    calls: list[int] = []

    def stop_after_four() -> bool:
        calls.append(1)
        return len(calls) > 4

    assert sim.run_until(10.0, should_stop=stop_after_four) is False
    assert sim.clock.steps == 4


def test_a_simulation_flies_exactly_one_aircraft() -> None:
    from sitl.kinematic import KinematicBatch
    with pytest.raises(ValueError, match="one aircraft"):
        Simulation(KinematicBatch(2, airspeed_mps=13.0),
                   Mission((NavWaypoint(100.0, 0.0, 100.0),)))


def test_scenario_parameters_reach_the_simulation() -> None:
    scenario = replace(_square("kinematic", 200.0, 13.0, CALM),
                       parameters={"ROLL_LIMIT_DEG": 30.0})
    sim = Simulation.from_scenario(scenario)
    assert sim.params["ROLL_LIMIT_DEG"] == 30.0
    assert sim.params["AIRSPEED_CRUISE"] == 13.0
    rolls: list[float] = []

    def record(t: float, s: KinematicState) -> None:
        rolls.append(abs(float(s.roll_rad[0])))

    sim.add_step_hook(record)
    sim.run_until(40.0)  # through the first corner
    assert sim.passes
    # The commands keep ROLL_LIMIT_MARGIN of the limit free so the flown bank stays inside.
    assert math.radians(30.0 * (1.0 - ROLL_LIMIT_MARGIN) - 1.0) < max(rolls)
    assert max(rolls) <= math.radians(30.0) + 1e-9


def test_wall_pacer_sleeps_to_the_speedup_and_not_at_zero() -> None:
    from sitl.clock import SimClock, WallPacer

    now = [100.0]
    slept: list[float] = []

    def sleep(s: float) -> None:
        slept.append(s)
        now[0] += s

    pacer = WallPacer(4.0, monotonic=lambda: now[0], sleep=sleep)
    pacer.pace(0.0)
    clock = SimClock(0.02)
    for _ in range(200):  # 4 s simulated
        clock.advance()
        now[0] += 0.001  # the step itself costs 1 ms of wall time
        pacer.pace(clock.time_s)
    assert pacer.wall_elapsed_s() == pytest.approx(1.0, abs=1e-9)
    assert clock.time_boot_ms == 4000
    fast = WallPacer(0.0, monotonic=lambda: now[0], sleep=sleep)
    slept.clear()
    fast.pace(0.0)
    fast.pace(50.0)
    assert slept == []
    with pytest.raises(ValueError, match="speedup"):
        WallPacer(-1.0)
    with pytest.raises(ValueError, match="control period"):
        SimClock(0.0)


def test_leaving_guided_forgets_the_setpoint() -> None:
    sim = _kinematic()
    sim.set_mode("GUIDED")
    sim.set_attitude_target(0.2, 0.0)
    sim.run_until(1.0)
    sim.set_mode("LOITER")
    assert sim.last_setpoint is None
    sim.set_mode("GUIDED")
    sim.run_until(2.0)
    assert sim.last_command.roll_rad != pytest.approx(0.2)


def test_takeoff_mode_climbs_at_full_throttle_to_tkoff_alt_then_loiters() -> None:
    sim = _kinematic()
    sim.params.set("TKOFF_ALT", 140.0)
    target = sim.home.altitude_m + 140.0
    sim.set_mode("TAKEOFF")
    sim.run_until(3.0)
    assert sim.last_command.airspeed_mps == sim.params["AIRSPEED_MAX"]
    assert sim.last_command.pitch_rad > 0.0
    sim.run_until(120.0)
    assert sim.mode == FlightMode.TAKEOFF
    assert sim.position.altitude_m == pytest.approx(target, abs=3.0)
    assert sim.last_command.airspeed_mps == sim.params["AIRSPEED_CRUISE"]
    takeoff = sim.navigator._takeoff
    assert takeoff is not None and takeoff.loiter_centre is not None
    c = takeoff.loiter_centre
    p = sim.position
    assert math.hypot(p.north_m - c.north_m, p.east_m - c.east_m) == pytest.approx(
        sim.params.loiter_radius_m, abs=6.0)


def test_fbwa_without_sticks_flies_wings_level_at_the_trim_pitch() -> None:
    sim = _kinematic()
    sim.set_mode("FBWA")
    sim.run_until(10.0)
    assert sim.last_command.roll_rad == 0.0
    assert abs(float(sim.state.roll_rad[0])) < math.radians(1.0)
    assert sim.last_command.pitch_rad == sim.navigator.trim_pitch_rad
