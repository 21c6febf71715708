"""NAV_LAND as ArduPlane's slope landing: the glide slope's geometry, the flare's sink
demand, the stages, and whole landings of the 6-DOF from a ground start (take off, fly the
waypoints, land, roll out, disarm), in-process through the MAVLink layer."""

from __future__ import annotations

import itertools
import math
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl.mavlink_transport import LoopbackConnection
from sitl.mavlink_vehicle import MavlinkVehicle
from sitl.mission import Mission, NavLand, NavWaypoint
from sitl.path_manager import Point3
from sitl.scenario import parse_scenario
from sitl.simulation import Simulation
from sitl.takeoff_landing import (
    GlideSlope,
    Landing,
    LandingParameters,
    LandingStage,
    NavTakeoff,
    flare_sink_mps,
)
from tests.sitl.mavlink_harness import FakeWallClock, InProcess, of_type, scenario_text
from tests.sitl.test_mavlink_mission import item_int, upload

PARAMS = LandingParameters(flare_alt_m=3.0, flare_sec_s=2.0, pitch_min_rad=0.0,
                           approach_airspeed_mps=20.0, land_sink_mps=0.25,
                           level_roll_limit_rad=math.radians(5.0))


# ------------------------------------------------------------------ the glide slope
@given(length=st.floats(50.0, 3000.0), height=st.floats(5.0, 200.0),
       speed=st.floats(10.0, 35.0), bearing=st.floats(-math.pi, math.pi))
def test_the_glide_slope_runs_from_the_previous_waypoint_to_the_aim_height(
        length: float, height: float, speed: float, bearing: float) -> None:
    start = Point3(0.0, 0.0, height)
    land = Point3(length * math.cos(bearing), length * math.sin(bearing), 0.0)
    slope = GlideSlope.plan(start, land, speed, PARAMS)
    # ArduPlane's aim height: LAND_FLARE_SEC of the sink rate the leg needs, <= 2 flare alts.
    sink_rate = height / max(length / speed, 0.5)
    assert slope.aim_height_m == pytest.approx(min(2.0 * sink_rate, 6.0))
    assert slope.altitude_m(start) == pytest.approx(height)
    assert slope.altitude_m(land) == pytest.approx(slope.aim_height_m, abs=1e-6)
    half = Point3(0.5 * land.north_m, 0.5 * land.east_m, 0.0)
    assert slope.altitude_m(half) == pytest.approx(0.5 * (height + slope.aim_height_m))
    assert slope.proportion(land) == pytest.approx(1.0)


def test_a_level_leg_aims_at_the_flare_altitude() -> None:
    slope = GlideSlope.plan(Point3(0, 0, 0.0), Point3(500, 0, 0.0), 20.0, PARAMS)
    assert slope.aim_height_m == 3.0 and slope.slope == pytest.approx(-3.0 / 500)


def test_the_flare_sink_demand_goes_from_the_entry_rate_to_tecs_land_sink() -> None:
    assert flare_sink_mps(3.0, 3.0, 1.2, 0.25) == pytest.approx(1.2)
    assert flare_sink_mps(1.5, 3.0, 1.2, 0.25) == pytest.approx(0.725)
    assert flare_sink_mps(0.0, 3.0, 1.2, 0.25) == pytest.approx(0.25)
    assert flare_sink_mps(-1.0, 3.0, 1.2, 0.25) == pytest.approx(0.25)
    assert flare_sink_mps(2.0, 0.0, 1.2, 0.25) == pytest.approx(0.25)


# ------------------------------------------------------------------ the stages
def _landing() -> Landing:
    return Landing(NavLand(1000.0, 0.0, 0.0), Point3(0.0, 0.0, 50.0), Point3(0.0, 0.0, 50.0),
                   20.0, PARAMS)


def test_the_landing_announces_its_approach_and_slope_as_arduplane() -> None:
    landing = _landing()
    assert landing.texts == ["Landing approach start at 50.0m",
                             f"Landing glide slope {math.degrees(landing.slope.angle_rad):.1f} "
                             "degrees"]


def test_lined_up_on_the_line_is_the_approach_then_the_flare_altitude_flares() -> None:
    landing = _landing()
    out = landing.update(Point3(100.0, 20.0, 45.0), 0.0, -1.0, 20.0, False, 0.05, 0.02)
    assert landing.stage == LandingStage.NORMAL  # 20 m off the line, 10 % along
    assert out.throttle_closed is False and out.pitch_rad is None
    assert out.altitude_m == pytest.approx(landing.slope.altitude_m(Point3(100.0, 20.0, 0.0)))
    landing.update(Point3(200.0, 1.0, 40.0), 0.0, -1.0, 20.0, False, 0.05, 0.02)
    assert landing.stage == LandingStage.APPROACH
    out = landing.update(Point3(950.0, 0.5, 2.9), 0.0, -1.0, 20.0, False, 0.05, 0.02)
    assert landing.stage == LandingStage.FLARE
    assert landing.texts[-1].startswith("Flare 2.9m sink=")
    assert out.throttle_closed and out.roll_limit_rad == pytest.approx(math.radians(5.0))
    assert out.pitch_rad is not None and out.pitch_rad >= 0.0
    landing.update(Point3(990.0, 0.5, 0.0), 0.0, 0.0, 18.0, True, 0.1, 0.02)
    assert landing.stage == LandingStage.ROLLOUT
    assert landing.touchdown == Point3(990.0, 0.5, 0.0)


def test_passing_the_landing_point_flares_whatever_the_stage() -> None:
    landing = _landing()
    landing.update(Point3(1001.0, 40.0, 30.0), 1.0, 0.0, 20.0, False, 0.0, 0.02)
    assert landing.stage == LandingStage.FLARE


def test_the_flare_pitches_up_while_the_aircraft_sinks_faster_than_demanded() -> None:
    landing = _landing()
    landing.update(Point3(950.0, 0.0, 3.0), 0.0, -1.0, 20.0, False, 0.05, 0.02)
    pitches = [landing.update(Point3(960.0, 0.0, 2.0), 0.0, -1.5, 18.0, False, 0.05,
                              0.02).pitch_rad for _ in range(20)]
    assert all(b is not None and a is not None and b > a
               for a, b in itertools.pairwise(pitches))


# ------------------------------------------------------------------ whole landings
def _vehicle(model: str = "6dof", start: str = "ground") -> InProcess:
    sim = Simulation.from_scenario(parse_scenario(scenario_text(model, start=start)))
    wall = FakeWallClock()
    vehicle = MavlinkVehicle(sim, monotonic=wall, boot_unix_usec=1_700_000_000_000_000)
    conn = LoopbackConnection()
    vehicle.add_connection(conn)
    sim.add_step_hook(lambda t, s: vehicle.service())
    return InProcess(sim, vehicle, conn, wall)


LAND_NORTH_M, LAND_EAST_M = -500.0, 400.0


def _landing_plan() -> list[Any]:
    """Home, NAV_TAKEOFF to 50 m, three waypoints stepping down to 30 m, NAV_LAND 500 m on."""
    return [item_int(0, mav.MAV_CMD_NAV_WAYPOINT),
            mav.MAVLink_mission_item_int_message(1, 1, 1, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                                 mav.MAV_CMD_NAV_TAKEOFF, 0, 1, 0, 0, 0, 0, 0,
                                                 0, 50.0, 0),
            item_int(2, mav.MAV_CMD_NAV_WAYPOINT, 600.0, 0.0, 50.0),
            item_int(3, mav.MAV_CMD_NAV_WAYPOINT, 600.0, 400.0, 40.0),
            item_int(4, mav.MAV_CMD_NAV_WAYPOINT, 0.0, 400.0, 30.0),
            item_int(5, mav.MAV_CMD_NAV_LAND, LAND_NORTH_M, LAND_EAST_M, 0.0)]


def _fly(v: InProcess, seconds: float, until: Any) -> None:
    end = v.sim.time_s + seconds
    while v.sim.time_s < end and not until():
        v.run(1.0)


def test_a_mission_takes_off_flies_its_waypoints_lands_rolls_out_and_disarms() -> None:
    v = _vehicle()
    got = upload(v, _landing_plan())
    assert [a.type for a in of_type(got, "MISSION_ACK")] == [mav.MAV_MISSION_ACCEPTED]
    v.exchange(mav.MAVLink_param_set_message(1, 1, b"LAND_DISARMDELAY", 5.0,
                                             mav.MAV_PARAM_TYPE_INT8))
    v.exchange(mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
                                                500_000, 0, 0, 0, 0, 0))
    v.run(2.5)
    v.exchange(mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                1, 0, 0, 0, 0, 0, 0))
    v.exchange(mav.MAVLink_command_long_message(1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, 10,
                                                0, 0, 0, 0, 0))
    _fly(v, 200.0, lambda: not v.sim.armed)
    record = v.sim.landing_record
    assert record is not None and not v.sim.armed and v.sim.on_ground
    # Measured: touchdown 24.7 m past the landing point, 0.24 m off the line, at 1.64 m/s.
    assert 0.0 <= record["touchdown_along_m"] <= 40.0
    assert abs(record["touchdown_cross_m"]) <= 3.0
    assert 0.0 < record["touchdown_sink_mps"] <= 2.5
    assert record["stop_distance_m"] <= 70.0
    assert record["disarm_time_s"] - record["touchdown_time_s"] == pytest.approx(5.0, abs=0.03)
    said = [m.text for m in of_type(v.inbox, "STATUSTEXT")]
    for text in ("Mission: 1 Takeoff", "Mission: 5 Land", "Landing approach start at 30.0m",
                 "Landing glide slope", "Flare ", "Auto disarmed", "Distance from LAND point="):
        assert any(t.startswith(text) for t in said), text
    assert said.index("Auto disarmed") > next(i for i, t in enumerate(said)
                                          if t.startswith("Flare "))
    states = [m.landed_state for m in of_type(v.inbox, "EXTENDED_SYS_STATE")]
    order = [s for i, s in enumerate(states) if i == 0 or s != states[i - 1]]
    assert order == [mav.MAV_LANDED_STATE_ON_GROUND, mav.MAV_LANDED_STATE_TAKEOFF,
                     mav.MAV_LANDED_STATE_IN_AIR, mav.MAV_LANDED_STATE_LANDING,
                     mav.MAV_LANDED_STATE_ON_GROUND]
    beats = of_type(v.run(1.1), "HEARTBEAT")
    assert not beats[-1].base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
    assert beats[-1].system_status == mav.MAV_STATE_STANDBY


@pytest.mark.parametrize("model,start", [("6dof", "air"), ("kinematic", "ground")])
def test_nav_land_is_refused_without_a_runway_and_a_6dof_to_flare(model: str,
                                                                  start: str) -> None:
    v = _vehicle(model, start)
    got = upload(v, _landing_plan())
    assert [a.type for a in of_type(got, "MISSION_ACK")] == [mav.MAV_MISSION_UNSUPPORTED]
    assert any("NAV_LAND needs" in m.text for m in of_type(got, "STATUSTEXT"))
    assert not any(isinstance(i, NavLand) for i in v.sim.mission.items)


def test_a_nav_land_item_downloads_as_nav_land_at_ground_level() -> None:
    from tests.sitl.test_mavlink_mission import download
    v = _vehicle()
    upload(v, _landing_plan())
    items = download(v)
    assert items[5].command == mav.MAV_CMD_NAV_LAND and items[5].z == 0.0


def test_the_landing_item_never_completes_in_the_path_manager() -> None:
    sim = Simulation.from_scenario(parse_scenario(scenario_text("6dof", start="ground")))
    sim.set_mission(Mission((NavTakeoff(0.0, 0.0, 30.0), NavWaypoint(400.0, 0.0, 30.0),
                             NavLand(900.0, 0.0, 0.0)), "loop"))
    sim.set_armed(True)
    sim.set_mode("AUTO")
    sim.run_until(120.0)
    assert sim.current_item == 2 and sim.on_ground
    assert [p.index for p in sim.passes] == [0, 1]


@pytest.mark.parametrize("wind_north_mps,wind_east_mps", [
    (-4.0, 0.0), (4.0, 0.0), (0.0, -3.0), (0.0, 5.0)])
def test_a_landing_in_head_tail_and_crosswind_touches_down_on_the_line(
        wind_north_mps: float, wind_east_mps: float) -> None:
    """Landing north in steady wind (wind_* the air's velocity, NED). Measured: headwind 4 m/s
    0.5 m short, tailwind 4 m/s 31.0 m past, crosswinds 3 and 5 m/s 14.3 / 12.8 m past and
    0.4 / 0.7 m off the line; sink 1.64-1.79 m/s."""
    from sitl.wind_sources import SteadyWind
    sim = Simulation.from_scenario(parse_scenario(scenario_text("6dof", start="ground")),
                                   wind=SteadyWind(wind_north_mps, wind_east_mps))
    sim.params.update({"LAND_DISARMDELAY": 5.0})
    sim.set_mission(Mission((NavTakeoff(0.0, 0.0, 30.0), NavWaypoint(500.0, 0.0, 30.0),
                             NavLand(1100.0, 0.0, 0.0))))
    sim.set_armed(True)
    sim.set_mode("AUTO")
    sim.run_until(110.0)
    record = sim.landing_record
    assert record is not None and not sim.armed and sim.on_ground
    assert -10.0 <= record["touchdown_along_m"] <= 45.0
    assert abs(record["touchdown_cross_m"]) <= 3.0
    assert 0.0 < record["touchdown_sink_mps"] <= 2.5
