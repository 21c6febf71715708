"""Setpoint clamping, SET_ATTITUDE_TARGET encoding, the rate schedule and mode management."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.codec import MavlinkCodec
from gcs.link import AttitudeLimits
from gcs.setpoints import (
    CommandState,
    ModeManager,
    SetpointSchedule,
    attitude_target,
    clamp_setpoint,
)
from guidance.messages import AttitudeSetpoint
from vision.frames import euler_from_quaternion

LIMITS = AttitudeLimits(math.radians(40.0), math.radians(15.0), math.radians(-20.0))
angles = st.floats(-1.5, 1.5)


@settings(max_examples=100, deadline=None)
@given(roll=angles, pitch=angles)
def test_clamped_setpoint_is_within_limits_and_unchanged_when_already_inside(
        roll: float, pitch: float) -> None:
    sp = clamp_setpoint(AttitudeSetpoint(roll, pitch), LIMITS)
    assert -LIMITS.roll_max_rad <= sp.roll_rad <= LIMITS.roll_max_rad
    assert LIMITS.pitch_min_rad <= sp.pitch_rad <= LIMITS.pitch_max_rad
    if abs(roll) <= LIMITS.roll_max_rad:
        assert sp.roll_rad == roll
    if LIMITS.pitch_min_rad <= pitch <= LIMITS.pitch_max_rad:
        assert sp.pitch_rad == pitch


@settings(max_examples=50, deadline=None)
@given(roll=st.floats(-0.69, 0.69), pitch=st.floats(-0.34, 0.26))
def test_attitude_target_carries_roll_and_pitch_through_the_wire(roll: float,
                                                                 pitch: float) -> None:
    codec = MavlinkCodec()
    msg = attitude_target(AttitudeSetpoint(roll, pitch), 123456, 1)
    (decoded,) = MavlinkCodec().decode(codec.encode(msg))
    # 196: ArduPlane takes roll and pitch from q and keeps its own rudder and throttle.
    assert decoded.type_mask == 196 and decoded.time_boot_ms == 123456
    r, p, y = euler_from_quaternion(np.array(decoded.q, dtype=float))
    assert r == pytest.approx(roll, abs=1e-6)
    assert p == pytest.approx(pitch, abs=1e-6)
    assert y == pytest.approx(0.0, abs=1e-6)


def test_schedule_streams_at_the_rate_and_answers_fresh_data_at_once() -> None:
    schedule = SetpointSchedule(rate_hz=25.0, max_rate_hz=50.0)
    ticks = np.round(np.arange(0.0, 2.0, 0.02), 3)  # 50 Hz telemetry
    sent = [t for t in ticks if schedule.due(float(t))]
    assert len(sent) == pytest.approx(50, abs=1)  # 25 Hz over 2 s
    schedule.reset()
    assert schedule.due(0.0)
    assert not schedule.due(0.01, fresh=True)  # above max_rate_hz
    assert schedule.due(0.02, fresh=True)  # fresh data: not held for the 40 ms period
    with pytest.raises(ValueError, match=">= 10 Hz"):
        SetpointSchedule(rate_hz=5.0)


def _mode(msg: object) -> int:
    return int(msg.param2)  # type: ignore[attr-defined]


def test_mode_manager_takes_guided_and_hands_back_to_auto() -> None:
    m = ModeManager(target_system=1, retry_s=1.0)
    out, events = m.update(10.0, True, "AUTO")
    assert [_mode(x) for x in out] == [15] and events[0].kind == "request"
    assert m.state is CommandState.REQUESTING
    out, events = m.update(10.5, True, "GUIDED")
    assert m.in_command and events[0].kind == "confirmed" and not out
    out, events = m.update(20.0, False, "GUIDED")
    assert [_mode(x) for x in out] == [10] and events[0].kind == "handback"
    out, events = m.update(20.5, False, "AUTO")
    assert m.state.value == "autopilot" and events[0].kind == "resumed"
    assert [e.kind for e in m.events] == ["request", "confirmed", "handback", "resumed"]


def test_pilot_override_releases_command_until_the_behaviour_lets_go() -> None:
    m = ModeManager(target_system=1, retry_s=1.0)
    m.update(0.0, True, "AUTO")
    m.update(0.2, True, "GUIDED")
    out, events = m.update(1.0, True, "MANUAL")
    assert events[0].kind == "override" and not m.in_command and not out
    out, _ = m.update(5.0, True, "MANUAL")
    assert out == []  # the pilot has it: no new GUIDED request
    m.update(6.0, False, "MANUAL")
    out, _ = m.update(7.0, True, "AUTO")
    assert [_mode(x) for x in out] == [15]


def test_unconfirmed_guided_is_retried_then_given_up() -> None:
    m = ModeManager(target_system=1, retry_s=1.0, max_requests=3)
    sent = []
    for k in range(60):
        out, _ = m.update(k * 0.1, True, "AUTO")
        sent.extend(out)
    assert len(sent) == 3
    assert [x.param1 for x in sent] == [1.0, 1.0, 1.0]
    assert [x.confirmation for x in sent] == [0, 1, 2]
    assert m.events[-1].kind == "refused" and m.state is CommandState.AUTOPILOT


def test_release_at_shutdown_requests_auto_only_when_holding_command() -> None:
    m = ModeManager(target_system=1)
    assert m.release(0.0, "shutdown") == ([], [])
    m.update(0.0, True, "AUTO")
    m.update(0.1, True, "GUIDED")
    out, events = m.release(0.2, "shutdown")
    assert [_mode(x) for x in out] == [10] and events[0].detail == "shutdown"
