"""Setpoint streaming and mode management, as pure state machines on the vehicle clock.

`clamp_setpoint` keeps every setpoint within the vehicle's ROLL_LIMIT_DEG and PTCH_LIM_* (read
at connect, `gcs.link.AttitudeLimits`); `attitude_target` builds the SET_ATTITUDE_TARGET
(type_mask 196: q's roll and pitch, the rudder and throttle left to the autopilot) stamped with
the vehicle time the setpoint was computed for, so that a replay of a recording produces the
very same bytes.

`SetpointSchedule` decides when a setpoint is due: at `rate_hz` (>= 10 Hz, ArduPlane drops a
GUIDED attitude target after a few seconds of silence and ArduPlane fixes that at 3 s), and
also at once when fresh information (a fused camera measurement) arrives, capped at
`max_rate_hz`, so the loop latency is the processing time and not a wait for the next tick.

`ModeManager` is ArduPlane's mode dance: GUIDED when a behaviour takes command (confirmed by
the autopilot's HEARTBEAT, re-requested every `retry_s` up to `max_requests`), and when it
hands back, the mode the vehicle was in when command was taken (RTL after the mission ended,
LOITER after an operator's fallback: handing back to AUTO there would restart the mission at
item 1, as ArduPlane does) unless an operator chose another (`handback_mode`); AUTO only when
the vehicle's mode was never seen. A mode change nobody asked for while we are in command is a
pilot override: command is released at once and not taken again until the behaviour has stopped
wanting it. Every switch is a `ModeEvent`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.link import PLANE_MODES, AttitudeLimits
from gcs.vehicle_state import AUTOPILOT_COMPONENT_ID
from guidance.messages import AttitudeSetpoint
from vision.frames import quaternion_from_euler

GUIDED = "GUIDED"
AUTO = "AUTO"

ROLL_PITCH_TYPE_MASK = 196
"""SET_ATTITUDE_TARGET type_mask: ignore the attitude (128), the yaw rate (4) and the throttle
(64), leave the roll and pitch rate bits clear. ArduPlane then takes roll and pitch from q and
keeps its own rudder (yaw damping, rudder mix) and TECS throttle; under 71 it would also take
q's yaw, as a direct rudder demand, and a yaw of 0 would lock the rudder at neutral."""


def clamp_setpoint(setpoint: AttitudeSetpoint, limits: AttitudeLimits) -> AttitudeSetpoint:
    """The setpoint with roll in [-roll_max, roll_max] and pitch in [pitch_min, pitch_max]."""
    roll = min(max(setpoint.roll_rad, -limits.roll_max_rad), limits.roll_max_rad)
    pitch = min(max(setpoint.pitch_rad, limits.pitch_min_rad), limits.pitch_max_rad)
    return AttitudeSetpoint(roll, pitch, setpoint.time_s)


def attitude_target(setpoint: AttitudeSetpoint, time_boot_ms: int, target_system: int,
                    target_component: int = AUTOPILOT_COMPONENT_ID) -> Any:
    """SET_ATTITUDE_TARGET for `setpoint` (q from roll, pitch, yaw 0; ROLL_PITCH_TYPE_MASK)."""
    if not 0 <= time_boot_ms < 2**32:
        raise ValueError(f"time_boot_ms must fit a uint32, got {time_boot_ms}")
    q = [float(v) for v in quaternion_from_euler(setpoint.roll_rad, setpoint.pitch_rad, 0.0)]
    return mavlink2.MAVLink_set_attitude_target_message(
        time_boot_ms, target_system, target_component, ROLL_PITCH_TYPE_MASK, q,
        0.0, 0.0, 0.0, 0.0)


def set_mode_command(mode: str, target_system: int, confirmation: int = 0) -> Any:
    """COMMAND_LONG MAV_CMD_DO_SET_MODE to an ArduPlane mode name (custom mode)."""
    if mode not in PLANE_MODES:
        raise ValueError(f"unknown ArduPlane mode {mode!r}")
    return mavlink2.MAVLink_command_long_message(
        target_system, AUTOPILOT_COMPONENT_ID, mavlink2.MAV_CMD_DO_SET_MODE,
        min(confirmation, 255), float(mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
        float(PLANE_MODES[mode]), 0.0, 0.0, 0.0, 0.0, 0.0)


class SetpointSchedule:
    """When the next setpoint is due, on the vehicle clock."""

    def __init__(self, rate_hz: float = 25.0, max_rate_hz: float = 50.0) -> None:
        if not (math.isfinite(rate_hz) and rate_hz >= 10.0):
            raise ValueError(f"setpoint rate must be >= 10 Hz, got {rate_hz}")
        if not (math.isfinite(max_rate_hz) and max_rate_hz >= rate_hz):
            raise ValueError(f"max setpoint rate must be >= rate ({rate_hz}), got {max_rate_hz}")
        self.period_s = 1.0 / rate_hz
        self.min_period_s = 1.0 / max_rate_hz
        self._last_s: float | None = None

    def due(self, time_s: float, fresh: bool = False) -> bool:
        """True when a setpoint should go at `time_s` (then counted as sent)."""
        if self._last_s is not None:
            elapsed = time_s - self._last_s
            # Half a millisecond of slack: stream ticks land on time_boot_ms integers.
            needed = self.min_period_s if fresh else self.period_s
            if elapsed < needed - 5e-4:
                return False
        self._last_s = time_s
        return True

    def reset(self) -> None:
        self._last_s = None


class CommandState(StrEnum):
    AUTOPILOT = "autopilot"  # the autopilot flies its own modes
    REQUESTING = "requesting"  # GUIDED requested, not yet confirmed
    IN_COMMAND = "in_command"  # GUIDED confirmed: setpoints stream
    RELEASING = "releasing"  # AUTO requested after a hand-back


@dataclass(frozen=True)
class ModeEvent:
    """A mode switch or attempt, at vehicle time time_s."""

    time_s: float
    kind: str  # request, confirmed, refused, handback, override, resumed
    mode: str
    detail: str = ""


class ModeManager:
    """GUIDED while a behaviour wants command, AUTO when it hands back (module docstring)."""

    def __init__(self, target_system: int, retry_s: float = 2.0, max_requests: int = 5) -> None:
        if not (math.isfinite(retry_s) and retry_s > 0.0) or max_requests < 1:
            raise ValueError("ModeManager needs retry_s > 0 and max_requests >= 1")
        self.target_system = target_system
        self.retry_s = retry_s
        self.max_requests = max_requests
        self.state = CommandState.AUTOPILOT
        self.events: list[ModeEvent] = []
        self._requested_s = -math.inf
        self._requests = 0
        self._blocked = False  # overridden or refused: wait for the behaviour to let go
        self.return_mode: str | None = None
        """The vehicle's mode when command was last taken (None: never seen)."""
        self.handback_mode: str | None = None
        """The mode an operator chose to hand back to (None: `return_mode`)."""

    def handback_target(self) -> str:
        """Where a hand-back goes: the operator's choice, else the mode command was taken
        from, else AUTO."""
        return self.handback_mode or self.return_mode or AUTO

    @property
    def in_command(self) -> bool:
        return self.state is CommandState.IN_COMMAND

    def update(self, time_s: float, wants_command: bool, vehicle_mode: str | None
               ) -> tuple[list[Any], list[ModeEvent]]:
        """Advance to vehicle time `time_s`; (messages to send, new events)."""
        out: list[Any] = []
        new: list[ModeEvent] = []
        if not wants_command:
            self._blocked = False
        if self.state is CommandState.AUTOPILOT:
            if wants_command and not self._blocked:
                if vehicle_mode is not None and vehicle_mode != GUIDED:
                    self.return_mode = vehicle_mode
                self.handback_mode = None  # an operator's choice was for the last hand-back
                self._request(time_s, GUIDED, out, new, "behaviour takes command")
                self.state = CommandState.REQUESTING
        elif self.state is CommandState.REQUESTING:
            if not wants_command:
                self._request(time_s, self.handback_target(), out, new,
                              "behaviour let go before GUIDED", handback=True)
                self.state = CommandState.RELEASING
            elif vehicle_mode == GUIDED:
                self.state = CommandState.IN_COMMAND
                new.append(ModeEvent(time_s, "confirmed", GUIDED))
            elif time_s - self._requested_s >= self.retry_s:
                if self._requests >= self.max_requests:
                    new.append(ModeEvent(time_s, "refused", GUIDED,
                                         f"not confirmed after {self._requests} requests"))
                    self.state = CommandState.AUTOPILOT
                    self._blocked = True
                else:
                    self._request(time_s, GUIDED, out, new, "retry")
        elif self.state is CommandState.IN_COMMAND:
            if vehicle_mode is not None and vehicle_mode != GUIDED:
                new.append(ModeEvent(time_s, "override", vehicle_mode,
                                     "mode changed by someone else: command released"))
                self.state = CommandState.AUTOPILOT
                self._blocked = True
            elif not wants_command:
                self._request(time_s, self.handback_target(), out, new,
                              "behaviour hands back", handback=True)
                self.state = CommandState.RELEASING
        elif self.state is CommandState.RELEASING:
            if vehicle_mode is not None and vehicle_mode != GUIDED:
                new.append(ModeEvent(time_s, "resumed", vehicle_mode))
                self.state = CommandState.AUTOPILOT
            elif time_s - self._requested_s >= self.retry_s:
                if self._requests >= self.max_requests:
                    new.append(ModeEvent(time_s, "refused", self.handback_target(),
                                         f"not confirmed after {self._requests} requests"))
                    self.state = CommandState.AUTOPILOT
                else:
                    self._request(time_s, self.handback_target(), out, new, "retry",
                                  handback=True)
        self.events.extend(new)
        return out, new

    def restart_clock(self, time_s: float) -> None:
        """The vehicle rebooted: its clock reads `time_s` now, and a request pending is timed
        from here (its retry would otherwise wait for the new clock to pass the old one)."""
        if math.isfinite(self._requested_s):
            self._requested_s = time_s

    def release(self, time_s: float, reason: str) -> tuple[list[Any], list[ModeEvent]]:
        """Hand control back now (shutdown), to `handback_target`, if we hold or asked for
        GUIDED."""
        out: list[Any] = []
        new: list[ModeEvent] = []
        if self.state in (CommandState.IN_COMMAND, CommandState.REQUESTING,
                          CommandState.RELEASING):
            self._request(time_s, self.handback_target(), out, new, reason, handback=True)
            self.state = CommandState.RELEASING
        self.events.extend(new)
        return out, new

    def _request(self, time_s: float, mode: str, out: list[Any], new: list[ModeEvent],
                 detail: str, handback: bool = False) -> None:
        retry = detail == "retry"
        self._requests = self._requests + 1 if retry else 1
        self._requested_s = time_s
        out.append(set_mode_command(mode, self.target_system, self._requests - 1))
        new.append(ModeEvent(time_s, "handback" if handback and not retry else "request",
                             mode, detail))
