"""Telemetry snapshots from decoded messages: units, wind directions, refusals."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.codec import CodecConfig, MavlinkCodec
from gcs.vehicle_state import TelemetryBuilder


def decoded(sysid: int, make: object, compid: int = 1) -> mavlink2.MAVLink_message:
    codec = MavlinkCodec(CodecConfig(system_id=sysid, component_id=compid))
    (msg,) = MavlinkCodec().decode(codec.encode(make(codec.mav)))  # type: ignore[operator]
    return msg


def test_snapshot_converts_units_and_keeps_vehicle_time() -> None:
    builder = TelemetryBuilder(3)
    builder.update(decoded(3, lambda m: m.heartbeat_encode(1, 3, 128 | 1, 15, 4)))
    builder.update(decoded(3, lambda m: m.attitude_encode(1500, 0.2, -0.1, 3.0, 0.01, 0, 0)))
    builder.update(decoded(3, lambda m: m.global_position_int_encode(
        1520, 401234567, -1112345678, 105000, 100000, 1200, -300, 50, 9000)))
    builder.update(decoded(3, lambda m: m.vfr_hud_encode(24.5, 25.0, 90, 55, 105.0, 0.5)))
    builder.update(decoded(3, lambda m: m.wind_encode(270.0, 5.0, 0.2)))
    t = builder.snapshot()
    assert t.system_id == 3 and t.time_boot_ms == 1520
    assert t.heartbeat is not None and t.heartbeat.armed and t.mode_name == "GUIDED"
    assert t.attitude is not None and t.attitude.roll_rad == pytest.approx(0.2)
    assert t.position is not None
    assert t.position.latitude_deg == pytest.approx(40.1234567)
    assert t.position.altitude_msl_m == pytest.approx(105.0)
    assert t.position.velocity_ned_mps == pytest.approx((12.0, -3.0, 0.5))
    assert t.position.heading_rad == pytest.approx(math.pi / 2)
    assert t.air_data is not None and t.air_data.airspeed_mps == pytest.approx(24.5)
    assert t.air_data.time_boot_ms == 1520
    assert t.wind is not None
    # From the west (270 deg) means blowing to the east.
    north, east = t.wind.velocity_to_ned_mps
    assert north == pytest.approx(0.0, abs=1e-9) and east == pytest.approx(5.0)
    assert builder.snapshot() is t


def test_non_finite_message_is_refused_and_changes_nothing() -> None:
    builder = TelemetryBuilder(1)
    builder.update(decoded(1, lambda m: m.attitude_encode(10, 0.1, 0, 0, 0, 0, 0)))
    before = builder.snapshot()
    with pytest.raises(ValueError, match="non-finite"):
        builder.update(decoded(1, lambda m: m.attitude_encode(20, float("nan"), 0, 0, 0, 0, 0)))
    assert builder.snapshot() is before


def test_message_of_another_system_is_refused() -> None:
    builder = TelemetryBuilder(1)
    with pytest.raises(ValueError, match="system 2"):
        builder.update(decoded(2, lambda m: m.attitude_encode(10, 0.1, 0, 0, 0, 0, 0)))


def test_camera_heartbeat_does_not_overwrite_the_autopilot_mode() -> None:
    builder = TelemetryBuilder(1)
    builder.update(decoded(1, lambda m: m.heartbeat_encode(1, 3, 1, 10, 4)))
    assert not builder.update(decoded(1, lambda m: m.heartbeat_encode(30, 8, 0, 0, 4), 100))
    assert builder.snapshot().mode_name == "AUTO"


def test_home_is_the_first_fix_until_the_vehicle_sends_home_position() -> None:
    builder = TelemetryBuilder(2)
    assert builder.snapshot().home is None
    # 105 m above sea level, 100 m above home: home is 5 m above sea level, where it was.
    builder.update(decoded(2, lambda m: m.global_position_int_encode(
        1000, 473977420, 85455940, 105000, 100000, 0, 0, 0, 0)))
    builder.update(decoded(2, lambda m: m.global_position_int_encode(
        2000, 473987420, 85465940, 110000, 105000, 0, 0, 0, 0)))
    home = builder.snapshot().home
    assert home is not None and home.source == "first fix"
    assert (home.latitude_deg, home.longitude_deg) == pytest.approx((47.397742, 8.545594))
    assert home.altitude_msl_m == pytest.approx(5.0)
    builder.update(decoded(2, lambda m: m.home_position_encode(
        473970000, 85450000, 488000, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0, 0)))
    home = builder.snapshot().home
    assert home is not None and home.source == "HOME_POSITION"
    assert (home.latitude_deg, home.altitude_msl_m) == pytest.approx((47.397, 488.0))
    origin = home.origin()
    assert math.degrees(origin.lon_rad) == pytest.approx(8.545) and origin.alt_m == 488.0
