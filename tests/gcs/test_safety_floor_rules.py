"""The safety floor's rules as a pure state machine (gcs.safety_floor): the take-command gate's
reasons and their rate-limited events, the floor's look-ahead, progress by distance."""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.safety_floor import SafetyConfig, SafetyMonitor, command_refusal
from gcs.vehicle_state import HeartbeatSample, LandedStateSample, PositionSample, Telemetry

ARMED = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED | mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
LAT, LON = 47.0, 8.0
M_PER_DEG_LAT = 6_378_137.0 * math.pi / 180.0


def _telemetry(height_m: float | None = 60.0, armed: bool = True,
               status: int = mavlink2.MAV_STATE_ACTIVE, landed: int | None = None,
               north_m: float = 0.0, climb_mps: float = 0.0, speed_mps: float = 20.0
               ) -> Telemetry:
    hb = HeartbeatSample(1, 3, ARMED if armed else 1, 10, status)
    pos = None if height_m is None else PositionSample(
        0, LAT + north_m / M_PER_DEG_LAT, LON, 400.0 + height_m, height_m,
        (speed_mps, 0.0, -climb_mps), 0.0)
    return Telemetry(1, 0, heartbeat=hb, position=pos,
                     landed=None if landed is None else LandedStateSample(0, landed))


def test_each_reason_holds_command_back_and_a_flying_vehicle_above_the_minimum_passes() -> None:
    assert command_refusal(_telemetry(armed=False), 15.0)[0] == "disarmed"  # type: ignore[index]
    assert command_refusal(_telemetry(status=mavlink2.MAV_STATE_STANDBY), 15.0)[0] \
        == "on_ground"  # type: ignore[index]
    # EXTENDED_SYS_STATE, when sent, says it instead of system_status.
    assert command_refusal(_telemetry(status=mavlink2.MAV_STATE_STANDBY,
                                      landed=mavlink2.MAV_LANDED_STATE_IN_AIR), 15.0) is None
    assert command_refusal(_telemetry(landed=mavlink2.MAV_LANDED_STATE_TAKEOFF), 15.0)[0] \
        == "on_ground"  # type: ignore[index]
    assert command_refusal(_telemetry(height_m=1.0, speed_mps=2.0), 0.0)[0] \
        == "on_ground"  # type: ignore[index]
    assert command_refusal(_telemetry(height_m=10.0), 15.0)[0] \
        == "below_min_altitude"  # type: ignore[index]
    assert command_refusal(_telemetry(height_m=None), 15.0)[0] \
        == "no_position"  # type: ignore[index]
    assert command_refusal(_telemetry(height_m=15.0), 15.0) is None


def test_a_reason_is_an_event_once_then_at_most_every_repeat_s_with_the_ticks_held_back() -> None:
    monitor = SafetyMonitor(SafetyConfig(repeat_s=30.0))
    for k in range(25 * 70):  # 70 s at 25 Hz, disarmed throughout
        assert not monitor.may_take_command(k / 25.0, _telemetry(armed=False))
    events = [e for e in monitor.events if e.kind == "waiting"]
    assert [round(e.time_s) for e in events] == [0, 30, 60]
    assert [e.held_back for e in events] == [1, 750, 750]
    assert monitor.held_back["disarmed"] == 25 * 70
    assert monitor.may_take_command(70.0, _telemetry())
    assert monitor.events[-1].kind == "cleared" and monitor.waiting is None


def test_the_floor_trips_when_the_predicted_height_is_below_it() -> None:
    """h + lookahead * climb < min: at 20 m sinking 3 m/s with 2 s of look-ahead (14 m) under a
    15 m floor it trips; at 22 m (16 m predicted) it does not."""
    monitor = SafetyMonitor(SafetyConfig(min_altitude_m=15.0, lookahead_s=2.0))
    monitor.start(0.0, _telemetry())
    assert monitor.check(1.0, _telemetry(height_m=22.0, climb_mps=-3.0), None) is None
    trip = monitor.check(1.1, _telemetry(height_m=20.0, climb_mps=-3.0), None)
    assert trip is not None and trip.reason == "altitude" and trip.action == "handback"
    assert monitor.blocked and monitor.trips["altitude"] == 1
    monitor.let_go()
    assert not monitor.blocked


def test_progress_is_new_distance_or_the_behaviour_s_own_signal() -> None:
    config = SafetyConfig(max_no_progress_s=10.0, progress_m=30.0)
    circling = SafetyMonitor(config)
    circling.start(0.0, _telemetry())
    for k in range(1, 200):  # 20 m back and forth: never 30 m further than before
        t = k * 0.1
        trip = circling.check(t, _telemetry(north_m=20.0 * math.sin(t)), None)
        if trip is not None:
            break
    assert trip is not None and trip.reason == "no_progress" and 10.0 < t < 10.2
    going = SafetyMonitor(config)
    going.start(0.0, _telemetry())
    assert all(going.check(k * 0.1, _telemetry(north_m=2.0 * k), None) is None
               for k in range(1, 300))
    signalled = SafetyMonitor(config)
    signalled.start(0.0, _telemetry())
    assert all(signalled.check(k * 0.1, _telemetry(), float(k // 50)) is None
               for k in range(1, 300))  # its signal grows every 5 s
