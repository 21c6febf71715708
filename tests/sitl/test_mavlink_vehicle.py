"""The MAVLink vehicle layer in-process, over a loopback connection: streams, parameters,
commands, GUIDED attitude setpoints, the link model and bad input."""

from __future__ import annotations

import math
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl.airframe import Airframe
from sitl.autopilot import ROLL_LIMIT_MARGIN, energy_airspeed_mps
from sitl.link_model import LinkConfig
from sitl.mavlink_transport import LoopbackConnection
from sitl.mavlink_vehicle import MavlinkVehicle
from sitl.modes import AttitudeAxes, FlightMode, attitude_target_axes
from sitl.scenario import parse_scenario
from sitl.simulation import Simulation
from sitl.wind_sources import SteadyWind
from tests.sitl.mavlink_harness import (
    FakeWallClock,
    InProcess,
    make_in_process,
    of_type,
    scenario_text,
)
from vision.frames import quaternion_from_euler
from vision.geodesy import ned_from_geodetic

ATTITUDE_ONLY = 71  # ignore body rates (1|2|4) and throttle (64)


def command_long(command: int, *params: float, target: int = 1) -> mav.MAVLink_message:
    p = [*params, *([0.0] * (7 - len(params)))]
    return mav.MAVLink_command_long_message(target, 1, command, 0, *p)


def ack_of(messages: list[Any], command: int) -> Any:
    acks = [m for m in of_type(messages, "COMMAND_ACK") if m.command == command]
    assert acks, f"no COMMAND_ACK for {command}"
    return acks[-1]


def attitude_target(roll_rad: float, pitch_rad: float, type_mask: int = ATTITUDE_ONLY,
                    thrust: float = 0.0, q: list[float] | None = None) -> mav.MAVLink_message:
    quat = q if q is not None else [float(v) for v in quaternion_from_euler(roll_rad,
                                                                             pitch_rad, 0.3)]
    return mav.MAVLink_set_attitude_target_message(0, 1, 1, type_mask, quat, 0.0, 0.0, 0.0,
                                                   thrust)


def texts(messages: list[Any]) -> list[str]:
    return [m.text for m in of_type(messages, "STATUSTEXT")]


def mode_of(v: InProcess) -> FlightMode:
    return v.sim.mode


@pytest.fixture
def v() -> InProcess:
    return make_in_process()


# ------------------------------------------------------------------ streams
def test_heartbeat_carries_arduplane_identity_mode_and_armed_flag(v: InProcess) -> None:
    beats = of_type(v.run(2.1), "HEARTBEAT")
    assert len(beats) == 3  # at 0.02, 1.02 and 2.02 s
    hb = beats[-1]
    assert (hb.type, hb.autopilot) == (mav.MAV_TYPE_FIXED_WING, mav.MAV_AUTOPILOT_ARDUPILOTMEGA)
    assert hb.custom_mode == 10  # ArduPlane AUTO
    assert hb.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    v.sim.set_mode("GUIDED")
    assert of_type(v.run(1.0), "HEARTBEAT")[-1].custom_mode == 15


def test_a_mode_change_sends_a_heartbeat_right_behind_its_ack_as_arduplane(
        v: InProcess) -> None:
    v.run(0.5)  # between two 1 Hz heartbeats
    for request, ack_id, mode in (
            (command_long(mav.MAV_CMD_DO_SET_MODE, 1, 15), mav.MAV_CMD_DO_SET_MODE, 15),
            (mav.MAVLink_set_mode_message(1, 1, 10), mav.MAVLINK_MSG_ID_SET_MODE, 10)):
        v.send(request)
        got = v.run(v.sim.control_period_s)  # one control step
        kinds = [(m.get_type(), getattr(m, "command", None)) for m in got]
        ack_at = kinds.index(("COMMAND_ACK", ack_id))
        beats = [i for i, m in enumerate(got) if m.get_type() == "HEARTBEAT"]
        assert len(beats) == 1 and beats[0] > ack_at
        assert got[beats[0]].custom_mode == mode
    # A change the vehicle makes itself is announced the same way (ArduPlane's set_mode).
    v.sim.set_mode("LOITER", reason="failsafe")
    assert of_type(v.run(v.sim.control_period_s), "HEARTBEAT")[-1].custom_mode == 12
    # The 1 Hz schedule is kept: the next regular one is due at 1.02 s.
    assert len(of_type(v.run(1.0), "HEARTBEAT")) == 1


def test_default_stream_rates_follow_the_mavn_parameters_at_arduplanes_1_hz(
        v: InProcess) -> None:
    got = v.run(10.0)
    for kind, group in (("ATTITUDE", "EXTRA1"), ("SYS_STATUS", "EXT_STAT"),
                        ("GLOBAL_POSITION_INT", "POSITION"), ("WIND", "EXTRA3"),
                        ("VFR_HUD", "EXTRA2")):
        rate = v.vehicle.params.stream_rate_hz(0, group)
        assert rate == 1.0
        assert abs(len(of_type(got, kind)) - 10.0 * rate) <= 1, kind


def test_mavn_parameter_set_changes_the_stream_rate(v: InProcess) -> None:
    v.exchange(mav.MAVLink_param_set_message(1, 1, b"MAV1_EXTRA1", 10.0,
                                             mav.MAV_PARAM_TYPE_INT16))
    assert abs(len(of_type(v.run(5.0), "ATTITUDE")) - 50) <= 1


def test_set_message_interval_sets_disables_and_restores_a_stream(v: InProcess) -> None:
    got = v.exchange(command_long(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 30, 100_000))
    assert ack_of(got, mav.MAV_CMD_SET_MESSAGE_INTERVAL).result == mav.MAV_RESULT_ACCEPTED
    assert abs(len(of_type(v.run(5.0), "ATTITUDE")) - 50) <= 1
    v.exchange(command_long(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 30, -1))
    assert of_type(v.run(3.0), "ATTITUDE") == []
    v.exchange(command_long(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 30, 0))
    assert abs(len(of_type(v.run(5.0), "ATTITUDE")) - 5) <= 1
    # An on-request message can be streamed too (MAVSDK does this with HOME_POSITION).
    v.exchange(command_long(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 242, 500_000))
    assert abs(len(of_type(v.run(5.0), "HOME_POSITION")) - 10) <= 1
    got = v.exchange(command_long(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 100_000))
    assert ack_of(got, mav.MAV_CMD_SET_MESSAGE_INTERVAL).result == mav.MAV_RESULT_FAILED


def test_get_message_interval_reports_the_effective_interval(v: InProcess) -> None:
    got = v.exchange(command_long(mav.MAV_CMD_GET_MESSAGE_INTERVAL, 30))
    assert of_type(got, "MESSAGE_INTERVAL")[-1].interval_us == 1_000_000


def test_get_message_interval_after_an_interval_of_0_is_the_default_1_s(
        v: InProcess) -> None:
    v.exchange(command_long(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 30, 100_000))
    v.exchange(command_long(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 30, 0))
    got = v.exchange(command_long(mav.MAV_CMD_GET_MESSAGE_INTERVAL, 30))
    assert of_type(got, "MESSAGE_INTERVAL")[-1].interval_us == 1_000_000


def test_request_data_stream_sets_the_group_rate_as_arduplane(v: InProcess) -> None:
    v.exchange(mav.MAVLink_request_data_stream_message(1, 1, mav.MAV_DATA_STREAM_EXTRA1, 10, 1))
    assert v.vehicle.params.get("MAV1_EXTRA1") == 10.0
    assert abs(len(of_type(v.run(5.0), "ATTITUDE")) - 50) <= 1
    v.exchange(mav.MAVLink_request_data_stream_message(1, 1, mav.MAV_DATA_STREAM_ALL, 0, 0))
    got = v.run(3.0)
    assert of_type(got, "ATTITUDE") == [] and of_type(got, "SYS_STATUS") == []
    assert len(of_type(got, "HEARTBEAT")) == 3  # heartbeats are not a stream


def test_request_message_sends_home_and_autopilot_version_once(v: InProcess) -> None:
    got = v.exchange(command_long(mav.MAV_CMD_REQUEST_MESSAGE, 242))
    assert ack_of(got, mav.MAV_CMD_REQUEST_MESSAGE).result == mav.MAV_RESULT_ACCEPTED
    home = of_type(got, "HOME_POSITION")
    assert len(home) == 1
    north, east, _ = ned_from_geodetic(v.vehicle.origin, math.radians(home[0].latitude / 1e7),
                                          math.radians(home[0].longitude / 1e7),
                                          home[0].altitude / 1000)
    assert north == pytest.approx(v.sim.home.north_m, abs=0.02)
    assert east == pytest.approx(v.sim.home.east_m, abs=0.02)
    got = v.exchange(command_long(mav.MAV_CMD_REQUEST_MESSAGE, 148))
    version = of_type(got, "AUTOPILOT_VERSION")
    assert len(version) == 1 and version[0].capabilities & mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert of_type(v.run(2.0), "AUTOPILOT_VERSION") == []


def test_timestamps_are_the_simulation_clock(v: InProcess) -> None:
    v.run(3.0)
    got = v.run(0.5)
    end_ms = v.sim.time_boot_ms
    for m in of_type(got, "ATTITUDE") + of_type(got, "GLOBAL_POSITION_INT"):
        assert end_ms - 500 <= m.time_boot_ms <= end_ms
    got = v.run(2.0)
    st_msg = of_type(got, "SYSTEM_TIME")[-1]
    assert st_msg.time_unix_usec == 1_700_000_000_000_000 + st_msg.time_boot_ms * 1000


def test_global_position_is_the_geodetic_image_of_the_ned_position(v: InProcess) -> None:
    got = v.run(6.0)
    local = {m.time_boot_ms: m for m in of_type(got, "LOCAL_POSITION_NED")}
    pairs = [(g, local[g.time_boot_ms]) for g in of_type(got, "GLOBAL_POSITION_INT")]
    assert len(pairs) >= 5  # POSITION at ArduPlane's default 1 Hz
    for g, lp in pairs:
        n, e, d = ned_from_geodetic(v.vehicle.origin, math.radians(g.lat / 1e7),
                                    math.radians(g.lon / 1e7), g.alt / 1000)
        assert n == pytest.approx(lp.x, abs=0.02)
        assert e == pytest.approx(lp.y, abs=0.02)
        assert d == pytest.approx(lp.z, abs=0.002)
        assert g.relative_alt == pytest.approx(-lp.z * 1000, abs=1)


@pytest.mark.parametrize(("north_mps", "east_mps", "from_deg"),
                         [(-6.0, 0.0, 0.0), (0.0, -6.0, 90.0), (6.0, 0.0, 180.0),
                          (0.0, 6.0, -90.0)])
def test_wind_reports_the_direction_it_blows_from(north_mps: float, east_mps: float,
                                                  from_deg: float) -> None:
    v = make_in_process(wind=SteadyWind(north_mps, east_mps))
    wind = of_type(v.run(2.0), "WIND")[-1]
    assert wind.speed == pytest.approx(6.0, abs=1e-5)
    assert math.cos(math.radians(wind.direction - from_deg)) == pytest.approx(1.0, abs=1e-6)


# --------------------------------------------------------------- parameters
def test_param_request_list_sends_every_parameter_with_its_index(v: InProcess) -> None:
    got = of_type(v.exchange(mav.MAVLink_param_request_list_message(1, 1)), "PARAM_VALUE")
    assert len(got) == len(v.vehicle.params)
    assert sorted(m.param_index for m in got) == list(range(len(got)))
    names = {m.param_id for m in got}
    assert {"ROLL_LIMIT_DEG", "PTCH_LIM_MAX_DEG", "PTCH_LIM_MIN_DEG", "AIRSPEED_CRUISE",
            "RTL_ALTITUDE", "TKOFF_ALT", "CRS_KP", "ARMING_CHECK", "MAV1_EXTRA1"} <= names
    assert not {"GUID_TIMEOUT", "ALT_HOLD_RTL", "SR0_EXTRA1"} & names  # not in ArduPlane 4.7
    types = {m.param_id: m.param_type for m in got}
    assert types["AIRSPEED_MIN"] == mav.MAV_PARAM_TYPE_INT16
    assert types["ARMING_CHECK"] == mav.MAV_PARAM_TYPE_INT32
    assert types["MAV1_EXTRA1"] == mav.MAV_PARAM_TYPE_INT16
    assert types["ROLL_LIMIT_DEG"] == mav.MAV_PARAM_TYPE_REAL32


def test_param_request_read_by_name_answers_index_65535_and_agrees_with_by_index(
        v: InProcess) -> None:
    by_name = of_type(v.exchange(mav.MAVLink_param_request_read_message(
        1, 1, b"TKOFF_ALT", -1)), "PARAM_VALUE")[-1]
    assert by_name.param_index == 65535
    index = v.vehicle.params.index_of("TKOFF_ALT")
    by_index = of_type(v.exchange(mav.MAVLink_param_request_read_message(
        1, 1, b"", index)), "PARAM_VALUE")[-1]
    assert by_index.param_index == index
    assert by_name.param_id == by_index.param_id == "TKOFF_ALT"
    assert by_name.param_value == by_index.param_value == 50.0
    assert by_name.param_type == mav.MAV_PARAM_TYPE_INT16


def test_param_set_of_an_integer_parameter_keeps_the_integer_part_as_arduplane(
        v: InProcess) -> None:
    got = v.exchange(mav.MAVLink_param_set_message(1, 1, b"WP_RADIUS", 20.7,
                                                   mav.MAV_PARAM_TYPE_INT16))
    reply = of_type(got, "PARAM_VALUE")[-1]
    assert reply.param_value == 20.0 and reply.param_index == 65535
    assert v.sim.params["WP_RADIUS"] == 20.0


def test_param_set_roll_limit_limits_the_flown_bank(v: InProcess) -> None:
    got = v.exchange(mav.MAVLink_param_set_message(1, 1, b"ROLL_LIMIT_DEG", 20.0, 9))
    assert of_type(got, "PARAM_VALUE")[-1].param_value == 20.0
    assert v.sim.params["ROLL_LIMIT_DEG"] == 20.0
    v.sim.set_mode("GUIDED")
    for _ in range(8):
        v.exchange(attitude_target(math.radians(40), 0.0), 0.5)
    # Held ROLL_LIMIT_MARGIN inside the limit so that the flown bank never passes it.
    assert math.degrees(float(v.sim.state.roll_rad[0])) == pytest.approx(
        20.0 * (1.0 - ROLL_LIMIT_MARGIN), abs=1.0)


@pytest.mark.parametrize("value", [math.nan, math.inf, 1000.0, 1.0])
def test_param_set_refuses_bad_values_with_the_unchanged_value_and_a_reason(
        v: InProcess, value: float) -> None:
    got = v.exchange(mav.MAVLink_param_set_message(1, 1, b"ROLL_LIMIT_DEG", value, 9))
    assert of_type(got, "PARAM_VALUE")[-1].param_value == 45.0
    assert v.sim.params["ROLL_LIMIT_DEG"] == 45.0
    assert any("ROLL_LIMIT_DEG" in t for t in texts(got))
    assert v.vehicle.counters["mavlink_rejected_param"] == 1


def test_param_set_of_an_unknown_name_is_refused_with_a_statustext(v: InProcess) -> None:
    got = v.exchange(mav.MAVLink_param_set_message(1, 1, b"NO_SUCH_PARAM", 1.0, 9))
    assert of_type(got, "PARAM_VALUE") == []
    assert any("NO_SUCH_PARAM" in t for t in texts(got))


def test_guided_setpoints_live_arduplanes_fixed_3_s(v: InProcess) -> None:
    v.sim.set_mode("GUIDED")
    v.exchange(attitude_target(math.radians(10), 0.0))
    v.run(2.8)
    assert v.sim.navigator.guided_active(v.sim.time_s)
    v.run(0.4)
    assert not v.sim.navigator.guided_active(v.sim.time_s)


# ----------------------------------------------------------------- commands
def test_do_set_mode_and_set_mode_switch_modes_and_refuse_pilot_modes(v: InProcess) -> None:
    got = v.exchange(command_long(mav.MAV_CMD_DO_SET_MODE, 1, 12))
    assert ack_of(got, mav.MAV_CMD_DO_SET_MODE).result == mav.MAV_RESULT_ACCEPTED
    assert mode_of(v) == FlightMode.LOITER
    got = v.exchange(command_long(mav.MAV_CMD_DO_SET_MODE, 1, 0))
    assert ack_of(got, mav.MAV_CMD_DO_SET_MODE).result == mav.MAV_RESULT_FAILED
    assert mode_of(v) == FlightMode.LOITER and texts(got)
    got = v.exchange(mav.MAVLink_set_mode_message(1, 1, 11))
    assert ack_of(got, mav.MAVLINK_MSG_ID_SET_MODE).result == mav.MAV_RESULT_ACCEPTED
    assert mode_of(v) == FlightMode.RTL


def test_unknown_commands_are_unsupported(v: InProcess) -> None:
    got = v.exchange(command_long(mav.MAV_CMD_DO_FLIGHTTERMINATION, 1))
    assert ack_of(got, mav.MAV_CMD_DO_FLIGHTTERMINATION).result == mav.MAV_RESULT_UNSUPPORTED
    got = v.exchange(mav.MAVLink_command_int_message(1, 1, 0, 31999, 0, 0, 0, 0, 0, 0, 0, 0, 0))
    assert ack_of(got, 31999).result == mav.MAV_RESULT_UNSUPPORTED


def test_disarm_in_flight_needs_the_force_magic(v: InProcess) -> None:
    got = v.exchange(command_long(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0))
    assert ack_of(got, mav.MAV_CMD_COMPONENT_ARM_DISARM).result == mav.MAV_RESULT_FAILED
    assert v.vehicle.armed
    got = v.exchange(command_long(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196))
    assert ack_of(got, mav.MAV_CMD_COMPONENT_ARM_DISARM).result == mav.MAV_RESULT_ACCEPTED
    hb = of_type(v.run(1.0), "HEARTBEAT")[-1]
    assert not hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
    v.exchange(command_long(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    assert of_type(v.run(1.0), "HEARTBEAT")[-1].base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED


def test_do_change_speed_sets_cruise_airspeed_and_refuses_out_of_range(v: InProcess) -> None:
    got = v.exchange(command_long(mav.MAV_CMD_DO_CHANGE_SPEED, 0, 17.0, -1))
    assert ack_of(got, mav.MAV_CMD_DO_CHANGE_SPEED).result == mav.MAV_RESULT_ACCEPTED
    assert v.sim.params["AIRSPEED_CRUISE"] == 17.0
    v.run(20.0)
    assert float(v.sim.state.airspeed_mps[0]) == pytest.approx(17.0, abs=0.3)
    got = v.exchange(command_long(mav.MAV_CMD_DO_CHANGE_SPEED, 0, 80.0, -1))
    assert ack_of(got, mav.MAV_CMD_DO_CHANGE_SPEED).result == mav.MAV_RESULT_DENIED
    got = v.exchange(command_long(mav.MAV_CMD_DO_CHANGE_SPEED, 0, math.nan, -1))
    assert ack_of(got, mav.MAV_CMD_DO_CHANGE_SPEED).result == mav.MAV_RESULT_DENIED
    assert v.sim.params["AIRSPEED_CRUISE"] == 17.0


def test_do_reposition_loiters_at_the_point_and_needs_guided_or_the_flag(v: InProcess) -> None:
    origin = v.vehicle.origin
    lat = math.degrees(origin.lat_rad + 300.0 / origin.north_radius_m)
    lon = math.degrees(origin.lon_rad - 200.0 / origin.east_radius_m)
    x, y = round(lat * 1e7), round(lon * 1e7)
    frame = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    got = v.exchange(mav.MAVLink_command_int_message(
        1, 1, frame, mav.MAV_CMD_DO_REPOSITION, 0, 0, -1, 0, 0, 0, x, y, 90.0))
    assert ack_of(got, mav.MAV_CMD_DO_REPOSITION).result == mav.MAV_RESULT_FAILED
    assert mode_of(v) == FlightMode.AUTO
    got = v.exchange(mav.MAVLink_command_int_message(
        1, 1, frame, mav.MAV_CMD_DO_REPOSITION, 0, 0, -1,
        mav.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, 0, x, y, 90.0))
    assert ack_of(got, mav.MAV_CMD_DO_REPOSITION).result == mav.MAV_RESULT_ACCEPTED
    assert mode_of(v) == FlightMode.GUIDED
    g = v.sim.guided_point
    assert g.north_m == pytest.approx(300.0, abs=0.05)
    assert g.east_m == pytest.approx(-200.0, abs=0.05)
    assert g.altitude_m == 90.0
    got = v.exchange(mav.MAVLink_command_int_message(
        1, 1, frame, mav.MAV_CMD_DO_REPOSITION, 0, 0, -1, 1, 0, 0, 95 * 10**7, y, 90.0))
    assert ack_of(got, mav.MAV_CMD_DO_REPOSITION).result == mav.MAV_RESULT_DENIED


def test_timesync_answers_with_vehicle_time_and_echoes_ts1(v: InProcess) -> None:
    v.run(1.0)
    got = v.exchange(mav.MAVLink_timesync_message(0, 123456789), 0.02)
    reply = of_type(got, "TIMESYNC")[-1]
    assert reply.ts1 == 123456789
    assert abs(reply.tc1 - v.sim.time_s * 1e9) <= 0.021e9
    assert of_type(v.exchange(mav.MAVLink_timesync_message(5, 1)), "TIMESYNC") == []


def test_mavftp_requests_get_a_nak_so_mavproxy_falls_back(v: InProcess) -> None:
    payload = bytearray(251)
    payload[0:2] = (7).to_bytes(2, "little")
    payload[3] = 4  # OpenFileRO
    payload[12:30] = b"@PARAM/param.pck\0\0"
    got = v.exchange(mav.MAVLink_file_transfer_protocol_message(0, 1, 1, list(payload)))
    reply = bytes(of_type(got, "FILE_TRANSFER_PROTOCOL")[-1].payload)
    assert int.from_bytes(reply[0:2], "little") == 8
    assert (reply[3], reply[5], reply[12]) == (129, 4, 10)  # NAK of OpenFileRO: not found


# -------------------------------------------------------------- GUIDED setpoints
def test_attitude_targets_are_ignored_outside_guided(v: InProcess) -> None:
    v.exchange(attitude_target(math.radians(30), 0.0))
    assert v.sim.last_setpoint is None
    assert v.vehicle.counters["mavlink_ignored_attitude_target_not_guided"] == 1


def test_guided_roll_follows_q_and_is_clamped_to_the_limits(v: InProcess) -> None:
    v.sim.set_mode("GUIDED")
    entry_altitude_m = v.sim.position.altitude_m
    for _ in range(10):
        v.exchange(attitude_target(math.radians(25), math.radians(4)), 0.5)
    assert math.degrees(float(v.sim.state.roll_rad[0])) == pytest.approx(25.0, abs=2.0)
    assert math.degrees(float(v.sim.state.pitch_rad[0])) == pytest.approx(4.0, abs=2.0)
    for _ in range(10):
        v.exchange(attitude_target(math.radians(75), math.radians(40)), 0.5)
    assert math.degrees(float(v.sim.state.roll_rad[0])) == pytest.approx(
        45.0 * (1.0 - ROLL_LIMIT_MARGIN), abs=1.0)
    assert math.degrees(float(v.sim.state.pitch_rad[0])) == pytest.approx(20.0, abs=2.0)
    # Thrust ignored (mask 71) on the kinematic model: the cruise airspeed (the 6-DOF holds
    # the energy of cruise instead, see the next test).
    assert entry_altitude_m > 0.0
    assert v.sim.last_command.airspeed_mps == v.sim.params["AIRSPEED_CRUISE"]


def test_guided_without_thrust_holds_the_energy_of_cruise_on_the_6dof() -> None:
    v = make_in_process("6dof")
    v.sim.set_mode("GUIDED")
    entry_altitude_m = v.sim.position.altitude_m
    for _ in range(8):
        v.exchange(attitude_target(math.radians(20), math.radians(-3)), 0.5)
    assert v.sim.position.altitude_m < entry_altitude_m - 5.0
    expected = energy_airspeed_mps(v.sim.params["AIRSPEED_CRUISE"], entry_altitude_m,
                                   v.sim.position.altitude_m)
    assert expected > v.sim.params["AIRSPEED_CRUISE"]
    assert v.sim.last_command.airspeed_mps == pytest.approx(
        min(expected, v.sim.params["AIRSPEED_MAX"]), abs=0.3)


def test_guided_thrust_is_used_only_when_the_mask_allows_it(v: InProcess) -> None:
    v.sim.set_mode("GUIDED")
    v.exchange(attitude_target(0.0, 0.0, type_mask=7, thrust=0.5))
    lo, hi = v.sim.params["AIRSPEED_MIN"], v.sim.params["AIRSPEED_MAX"]
    assert v.sim.last_command.airspeed_mps == pytest.approx(lo + 0.5 * (hi - lo))
    got = v.exchange(attitude_target(0.0, 0.0, type_mask=7, thrust=1.5))
    assert v.vehicle.counters["mavlink_rejected_attitude_target"] == 1 and texts(got)


def test_guided_setpoints_time_out_to_the_guided_loiter_and_auto_resumes(v: InProcess) -> None:
    v.run(10.0)
    item = v.sim.current_item
    v.sim.set_mode("GUIDED")
    point = v.sim.guided_point
    v.exchange(attitude_target(math.radians(-30), 0.0), 2.9)
    assert v.sim.navigator.guided_active(v.sim.time_s)
    v.run(0.2)
    assert not v.sim.navigator.guided_active(v.sim.time_s)
    assert mode_of(v) == FlightMode.GUIDED
    v.run(60.0)
    p = v.sim.position
    radius = v.sim.params.loiter_radius_m
    assert math.hypot(p.north_m - point.north_m, p.east_m - point.east_m) == pytest.approx(
        radius, abs=10.0)
    got = v.exchange(command_long(mav.MAV_CMD_DO_SET_MODE, 1, 10))
    assert ack_of(got, mav.MAV_CMD_DO_SET_MODE).result == mav.MAV_RESULT_ACCEPTED
    assert mode_of(v) == FlightMode.AUTO and v.sim.current_item == item


@pytest.mark.parametrize("q", [[math.nan, 0.0, 0.0, 0.0], [1.0, 0.2, 0.0, 0.0],
                               [0.0, 0.0, 0.0, 0.0], [0.5, 0.5, 0.5, math.inf]])
def test_bad_quaternions_are_refused_with_a_statustext(v: InProcess, q: list[float]) -> None:
    v.sim.set_mode("GUIDED")
    got = v.exchange(attitude_target(0.0, 0.0, q=q))
    assert v.sim.last_setpoint is None
    assert v.vehicle.counters["mavlink_rejected_attitude_target"] == 1
    assert any("quaternion" in t for t in texts(got))
    assert mode_of(v) == FlightMode.GUIDED


# ------------------------------------------------------------------ bad input
def test_wrong_target_ids_are_ignored_and_counted(v: InProcess) -> None:
    got = v.exchange(command_long(mav.MAV_CMD_DO_SET_MODE, 1, 12, target=9))
    assert of_type(got, "COMMAND_ACK") == [] and mode_of(v) == FlightMode.AUTO
    v.exchange(mav.MAVLink_param_set_message(1, 77, b"ROLL_LIMIT_DEG", 30.0, 9))
    assert v.sim.params["ROLL_LIMIT_DEG"] == 45.0
    assert v.vehicle.counters["mavlink_rejected_wrong_target"] == 2


def _frame(msg: mav.MAVLink_message) -> bytes:
    return bytes(msg.pack(mav.MAVLink(None, srcSystem=255, srcComponent=190)))


def test_unknown_message_ids_are_counted_and_skipped(v: InProcess) -> None:
    frame = bytearray(_frame(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)))
    frame[7:10] = (60000).to_bytes(3, "little")  # a message id no dialect defines
    v.conn.inject(bytes(frame))
    got = v.exchange(mav.MAVLink_param_request_read_message(1, 1, b"CRS_KP", -1))
    assert v.vehicle.counters["mavlink_rejected_unknown_message"] == 1
    assert of_type(got, "PARAM_VALUE")


def test_truncated_frames_are_counted_and_the_link_recovers(v: InProcess) -> None:
    whole = _frame(mav.MAVLink_param_request_read_message(1, 1, b"CRS_KP", -1))
    v.conn.inject(whole[: len(whole) // 2])
    v.conn.inject(whole)
    v.conn.inject(bytes(300))
    got = v.exchange(mav.MAVLink_param_request_read_message(1, 1, b"ALT_KP", -1))
    assert v.vehicle.counters["mavlink_rejected_bad_bytes"] >= 1
    assert [m.param_id for m in of_type(got, "PARAM_VALUE")][-1] == "ALT_KP"


_VEHICLE = make_in_process()


@settings(max_examples=60, deadline=None)
@given(st.binary(min_size=1, max_size=600))
def test_random_bytes_never_break_the_vehicle(garbage: bytes) -> None:
    v = _VEHICLE
    before = dict(v.vehicle.counters)
    v.conn.inject(garbage)
    v.conn.inject(bytes(300))  # drains a half-read fake frame; zeros are skipped
    got = v.exchange(mav.MAVLink_param_request_read_message(1, 1, b"VF_K_ORBIT", -1), 0.02)
    assert [m.param_id for m in of_type(got, "PARAM_VALUE")][-1:] == ["VF_K_ORBIT"]
    assert all(v.vehicle.counters[k] >= before[k] for k in before)
    assert math.isfinite(float(v.sim.state.north_m[0]))


# --------------------------------------------------------------- link model
def _vehicle_with_link(config: LinkConfig) -> InProcess:
    v = make_in_process()
    vehicle = MavlinkVehicle(v.sim, endpoint_links=[config], monotonic=v.wall)
    conn = LoopbackConnection()
    vehicle.add_connection(conn)
    v.sim.step_hooks.clear()
    v.sim.add_step_hook(lambda t, s: vehicle.service())
    return InProcess(v.sim, vehicle, conn, v.wall)


def test_link_delay_holds_telemetry_and_commands_on_the_sim_clock() -> None:
    v = _vehicle_with_link(LinkConfig(delay_s=0.5))
    v.run(3.0)
    got = v.run(1.0)
    newest = max(m.time_boot_ms for m in of_type(got, "ATTITUDE"))
    assert v.sim.time_boot_ms - newest >= 500
    v.send(command_long(mav.MAV_CMD_DO_SET_MODE, 1, 12))
    assert of_type(v.run(0.96), "COMMAND_ACK") == []
    assert mode_of(v) == FlightMode.LOITER  # arrived after 0.5 s, answer still in flight
    assert of_type(v.run(0.1), "COMMAND_ACK")


def test_link_loss_drops_messages_and_counts_them() -> None:
    v = _vehicle_with_link(LinkConfig(packet_loss=0.5, seed=4))
    got = v.run(80.0)
    counters = v.vehicle.counters
    assert 0.35 < len(of_type(got, "ATTITUDE")) / 80 < 0.65  # 80 sent at 1 Hz
    assert counters["mavlink_lost_downlink"] > 0
    assert counters["mavlink_messages_sent"] == len(got)


def test_other_components_send_through_the_same_links() -> None:
    v = _vehicle_with_link(LinkConfig(delay_s=0.2))
    heartbeat = mav.MAVLink_heartbeat_message(mav.MAV_TYPE_CAMERA, mav.MAV_AUTOPILOT_INVALID,
                                              0, 0, 4, 3)
    v.vehicle.send(heartbeat, compid=mav.MAV_COMP_ID_CAMERA)
    packer = mav.MAVLink(None, srcSystem=1, srcComponent=mav.MAV_COMP_ID_CAMERA2)
    group = [bytes(mav.MAVLink_encapsulated_data_message(i, [i] * 253).pack(packer))
             for i in range(3)]
    v.vehicle.send_packed(group)
    assert of_type(v.run(0.1), "ENCAPSULATED_DATA") == []
    got = v.run(0.2)
    cams = [m for m in of_type(got, "HEARTBEAT") if m.get_srcComponent() == 100]
    assert len(cams) == 1
    data = of_type(got, "ENCAPSULATED_DATA")
    assert [m.seqnr for m in data] == [0, 1, 2]
    assert {m.get_srcComponent() for m in data} == {101}


def test_long_statustext_is_chunked_with_one_id(v: InProcess) -> None:
    v.vehicle.statustext(mav.MAV_SEVERITY_INFO, "x" * 120)
    chunks = [c for c in of_type(v.run(0.02), "STATUSTEXT") if c.text.startswith("x")]
    assert [c.chunk_seq for c in chunks] == [0, 1, 2]
    assert len({c.id for c in chunks}) == 1 and chunks[0].id != 0
    assert "".join(c.text for c in chunks) == "x" * 120



# ------------------------------------------------- rudder under the type_mask (ArduPlane)
def _rudder_flight(type_mask: int, yaw_deg: float) -> tuple[float, float]:
    """(mean rudder deflection in rad, mean roll in deg) of a 6-DOF vehicle given 2 s of
    roll 10 deg, pitch 3 deg, yaw `yaw_deg` setpoints with `type_mask`."""
    v = make_in_process("6dof")
    v.sim.set_mode("GUIDED")
    q = [float(x) for x in quaternion_from_euler(math.radians(10.0), math.radians(3.0),
                                                 math.radians(yaw_deg))]
    rudders, rolls = [], []
    for _ in range(50):
        v.exchange(attitude_target(0.0, 0.0, type_mask=type_mask, q=q), 0.04)
        rudders.append(float(v.sim.aircraft.controls[0, 2]))  # type: ignore[attr-defined]
        rolls.append(math.degrees(float(v.sim.state.roll_rad[0])))
    assert v.sim.last_setpoint is not None
    return sum(rudders[-25:]) / 25, sum(rolls[-10:]) / 10


def test_mask_71_takes_q_yaw_as_a_direct_rudder_demand_as_arduplane_does() -> None:
    # ArduPlane: forced_rpy_cd.z = yaw in cd is the rudder output, +-4500 = full throw;
    # +20 deg is 44 % right rudder (servo 1677 in the issue), B&M's sign negative.
    limit = Airframe.aerosonde().rudder_limit_rad
    right, _ = _rudder_flight(ATTITUDE_ONLY, 20.0)
    left, _ = _rudder_flight(ATTITUDE_ONLY, -20.0)
    assert right == pytest.approx(-20.0 / 45.0 * limit, abs=1e-6)
    assert left == pytest.approx(20.0 / 45.0 * limit, abs=1e-6)
    neutral, _ = _rudder_flight(ATTITUDE_ONLY, 0.0)
    assert neutral == pytest.approx(0.0, abs=1e-6)  # the rudder lock the issue saw


def test_mask_196_takes_roll_and_pitch_and_leaves_the_rudder_to_the_yaw_damper() -> None:
    rudder_a, roll_a = _rudder_flight(196, 20.0)
    rudder_b, roll_b = _rudder_flight(196, -20.0)
    assert roll_a == pytest.approx(10.0, abs=1.0) and roll_b == pytest.approx(10.0, abs=1.0)
    # The yaw in q is ignored: the damper flies the rudder, the same whatever q's yaw says.
    assert rudder_a == pytest.approx(rudder_b, abs=1e-6)
    assert rudder_a != 0.0


def test_attitude_target_axes_read_the_mask_as_arduplane() -> None:
    assert attitude_target_axes(71) == AttitudeAxes(True, True, True)
    assert attitude_target_axes(196) == AttitudeAxes(True, True, False)
    assert attitude_target_axes(7) == AttitudeAxes(True, True, True)
    assert attitude_target_axes(128 | 7) == AttitudeAxes(False, False, False)


# ------------------------------------------------------- ArduPlane 4.7 details
@pytest.mark.parametrize(("mode", "armed", "base_mode"), [
    ("AUTO", True, 217), ("GUIDED", True, 217), ("RTL", True, 217), ("LOITER", True, 217),
    ("TAKEOFF", True, 217), ("FBWA", True, 209), ("AUTO", False, 89), ("FBWA", False, 81),
])
def test_heartbeat_base_mode_is_arduplanes(v: InProcess, mode: str, armed: bool,
                                           base_mode: int) -> None:
    v.sim.set_mode(mode)
    if not armed:
        v.exchange(command_long(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196))
    hb = of_type(v.run(1.1), "HEARTBEAT")[-1]
    assert hb.base_mode == base_mode
    # ArduPlane reports ACTIVE while flying, armed or not.
    assert hb.system_status == mav.MAV_STATE_ACTIVE


def test_autopilot_version_is_arduplane_4_7_with_its_capabilities(v: InProcess) -> None:
    got = v.exchange(command_long(mav.MAV_CMD_REQUEST_MESSAGE, 148))
    version = of_type(got, "AUTOPILOT_VERSION")[-1]
    assert version.flight_sw_version == 0x04070000
    assert version.capabilities == 62319


def test_fbwa_and_takeoff_are_accepted_by_number(v: InProcess) -> None:
    for number in (5, 13):
        got = v.exchange(command_long(mav.MAV_CMD_DO_SET_MODE, 1, number))
        assert ack_of(got, mav.MAV_CMD_DO_SET_MODE).result == mav.MAV_RESULT_ACCEPTED
        assert of_type(v.run(1.1), "HEARTBEAT")[-1].custom_mode == number


def test_ekf_and_mission_progress_statustexts_as_arduplane() -> None:
    v = make_in_process()
    got = v.run(150.0)
    said = texts(got)
    assert [t for t in said if t.startswith("EKF3")] == [
        "EKF3 IMU0 initialised", "EKF3 IMU0 tilt alignment complete",
        "EKF3 IMU0 MAG0 initial yaw alignment complete", "EKF3 IMU0 origin set",
        "EKF3 IMU0 is using GPS"]
    assert "Mission: 1 WP" in said and "Mission: 2 WP" in said
    reached = [t for t in said if t.startswith("Reached waypoint #1 dist ")]
    assert reached and reached[0].endswith("m")
    assert said.index("Mission: 1 WP") < said.index(reached[0]) < said.index("Mission: 2 WP")


# -------------------------------------------------------------- ground start
def _ground_vehicle() -> InProcess:
    sim = Simulation.from_scenario(parse_scenario(scenario_text("kinematic", start="ground")))
    wall = FakeWallClock()
    vehicle = MavlinkVehicle(sim, monotonic=wall, boot_unix_usec=1_700_000_000_000_000)
    conn = LoopbackConnection()
    vehicle.add_connection(conn)
    sim.add_step_hook(lambda t, s: vehicle.service())
    return InProcess(sim, vehicle, conn, wall)


def test_ground_start_boots_initialising_then_manual_disarmed_standby() -> None:
    v = _ground_vehicle()
    beats = of_type(v.run(3.1), "HEARTBEAT")
    assert [(h.custom_mode, h.base_mode, h.system_status) for h in beats] == [
        (8, 1, mav.MAV_STATE_CALIBRATING), (8, 1, mav.MAV_STATE_CALIBRATING),
        (0, 65, mav.MAV_STATE_STANDBY), (0, 65, mav.MAV_STATE_STANDBY)]


def test_arming_runs_the_prearm_checks_and_force_skips_them() -> None:
    v = _ground_vehicle()
    got = v.exchange(command_long(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    assert ack_of(got, mav.MAV_CMD_COMPONENT_ARM_DISARM).result == mav.MAV_RESULT_FAILED
    assert "PreArm: AHRS: waiting for home" in texts(got)
    assert not v.vehicle.armed and not v.sim.armed
    got = v.exchange(command_long(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196))
    assert ack_of(got, mav.MAV_CMD_COMPONENT_ARM_DISARM).result == mav.MAV_RESULT_ACCEPTED
    assert v.vehicle.armed and v.sim.armed
    # On the ground a disarm needs no force.
    got = v.exchange(command_long(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0))
    assert ack_of(got, mav.MAV_CMD_COMPONENT_ARM_DISARM).result == mav.MAV_RESULT_ACCEPTED
    v.run(2.5)
    got = v.exchange(command_long(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    assert ack_of(got, mav.MAV_CMD_COMPONENT_ARM_DISARM).result == mav.MAV_RESULT_ACCEPTED
    hb = of_type(v.run(1.1), "HEARTBEAT")[-1]
    assert (hb.custom_mode, hb.base_mode, hb.system_status) == (0, 193,
                                                                 mav.MAV_STATE_STANDBY)


def test_arming_check_0_disables_the_prearm_checks() -> None:
    v = _ground_vehicle()
    v.exchange(mav.MAVLink_param_set_message(1, 1, b"ARMING_CHECK", 0.0,
                                             mav.MAV_PARAM_TYPE_INT32))
    got = v.exchange(command_long(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    assert ack_of(got, mav.MAV_CMD_COMPONENT_ARM_DISARM).result == mav.MAV_RESULT_ACCEPTED


def test_nav_takeoff_item_climbs_from_the_runway_then_auto_flies_on() -> None:
    from tests.sitl.test_mavlink_mission import item_int, upload
    v = _ground_vehicle()
    items = [item_int(0, mav.MAV_CMD_NAV_WAYPOINT),
             # QGC sends a takeoff item at lat/lon 0: ArduPlane ignores them.
             mav.MAVLink_mission_item_int_message(1, 1, 1, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                                  mav.MAV_CMD_NAV_TAKEOFF, 0, 1, 10.0, 0, 0,
                                                  0, 0, 0, 40.0, 0),
             item_int(2, mav.MAV_CMD_NAV_WAYPOINT, 500.0, 0.0, 100.0),
             item_int(3, mav.MAV_CMD_NAV_WAYPOINT, 500.0, 500.0, 100.0)]
    got = upload(v, items)
    assert [a.type for a in of_type(got, "MISSION_ACK")] == [mav.MAV_MISSION_ACCEPTED]
    v.run(2.5)
    v.exchange(command_long(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    v.exchange(command_long(mav.MAV_CMD_DO_SET_MODE, 1, 10))
    v.run(2.0)
    assert not v.sim.on_ground and v.sim.current_item == 0
    assert v.sim.position.altitude_m > 5.0
    v.run(60.0)
    said = texts(v.inbox)
    assert said.index("Mission: 1 Takeoff") < said.index("Mission: 2 WP")
    assert v.sim.passes[0].index == 0  # the takeoff item, complete at its altitude
    assert any(t.startswith("Reached waypoint #2 dist") for t in said)
