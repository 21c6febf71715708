"""The safety floor under every behaviour, and the gate before command is taken: a pure state
machine on the vehicle clock, consulted by the pipeline at each control tick.

Take-command gate (`SafetyMonitor.may_take_command`): command is never taken of a vehicle that
is

* disarmed (HEARTBEAT base_mode without MAV_MODE_FLAG_SAFETY_ARMED);
* on the ground: EXTENDED_SYS_STATE's landed_state when the vehicle sends one (anything but
  MAV_LANDED_STATE_IN_AIR: on the ground, taking off, landing); without it ArduPlane's
  HEARTBEAT system_status, STANDBY when its `is_flying()` is false (ACTIVE in flight); and
  for any vehicle, a height under `GROUND_HEIGHT_M` above home with a groundspeed under
  `GROUND_SPEED_MPS`;
* below `min_altitude_m` above home, or of unknown height (no GLOBAL_POSITION_INT yet).

The gate waits: each reason is an event the first time it holds command back, and again at
most every `repeat_s` of vehicle time (with the count of the ticks it held command back in
between); command is taken on the first tick no reason holds it back.

Safety floor (`SafetyMonitor.check`), while setpoints stream:

* altitude: the height above home predicted `lookahead_s` ahead at the present climb rate
  (h + lookahead_s * climb, GLOBAL_POSITION_INT vz, positive down) below `min_altitude_m`
  trips the floor before the vehicle reaches it. ``floor_action = "handback"`` (the default)
  hands back at once: the autopilot's own mode holds its altitude (ArduPlane's TECS in AUTO,
  RTL, LOITER). ``"climb"`` first flies wings level at `climb_pitch_deg` (within PTCH_LIM_MAX)
  until the height is `recover_margin_m` above the floor, then hands back.
* progress: none for `max_no_progress_s` of vehicle time in command hands back. Progress is the
  behaviour's own signal when it has one (`gcs.behaviours.ProgressReporter`: a number that grows
  as it gets on, e.g. the time its target was last seen) growing, or the vehicle getting
  somewhere: its horizontal distance from where command was taken passing its largest so far by
  `progress_m`. An aircraft circling in place with nothing to show makes none.

A trip is logged once (an event), counted by reason, and the behaviour that tripped it may not
take command again until it has let go of it once (as after a pilot's override).
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Literal

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.link import AttitudeLimits
from gcs.vehicle_state import Telemetry
from guidance.messages import AttitudeSetpoint
from vision.geodesy import GeodeticOrigin, ned_from_geodetic
from wireformat.dataclass_loader import between

GROUND_HEIGHT_M = 3.0
"""Below this height above home and `GROUND_SPEED_MPS` a vehicle is taken to be on the ground,
whatever its messages say (no fixed wing flies at walking pace)."""
GROUND_SPEED_MPS = 5.0
EVENTS_KEPT = 256
CLIMB_LIMIT_S = 30.0
"""A climb that has not reached the recovery height after this long hands back anyway."""


@dataclass(frozen=True)
class SafetyConfig:
    """[safety]: the floor the daemon keeps under every behaviour (module docstring).

    min_altitude_m: height above home below which command is neither taken nor kept;
    lookahead_s: how far ahead the height is predicted at the present climb rate;
    floor_action: "handback" (at once) or "climb" (wings level, `climb_pitch_deg` up, until
    `recover_margin_m` above the floor, then hand back); max_no_progress_s: hand back after this
    long in command without progress (0 = never), progress_m: the new distance that counts as
    progress; repeat_s: how often a reason that goes on holding command back is logged again.
    """

    min_altitude_m: float = field(default=15.0, metadata=between(0.0, 10000.0))
    lookahead_s: float = field(default=2.0, metadata=between(0.0, 60.0))
    floor_action: Literal["handback", "climb"] = "handback"
    climb_pitch_deg: float = field(default=10.0, metadata=between(0.0, 45.0, open_low=True))
    recover_margin_m: float = field(default=10.0, metadata=between(0.0, 1000.0))
    max_no_progress_s: float = field(default=60.0, metadata=between(0.0, 86400.0))
    progress_m: float = field(default=30.0, metadata=between(0.0, 10000.0, open_low=True))
    repeat_s: float = field(default=30.0, metadata=between(0.0, 3600.0, open_low=True))


@dataclass(frozen=True)
class SafetyEvent:
    """One thing the gate or the floor did, at vehicle time time_s.

    kind: "waiting" (the gate holds command back for `reason`), "cleared" (command taken after
    waiting), "floor" (the altitude floor tripped: `action` handback or climb), "no_progress"
    (handed back), "recovered" (the climb reached the recovery height: handed back); reason: a
    short key (disarmed, on_ground, below_min_altitude, no_position, no_heartbeat, altitude,
    no_progress); held_back: the ticks the gate held command back for this reason since its last
    event of it.
    """

    time_s: float
    kind: str
    reason: str
    detail: str
    action: str = ""
    held_back: int = 0


def command_refusal(telemetry: Telemetry, min_altitude_m: float) -> tuple[str, str] | None:
    """Why command may not be taken of the vehicle `telemetry` describes, as (reason, detail);
    None when it may (the gate of the module docstring)."""
    hb = telemetry.heartbeat
    if hb is None:
        return "no_heartbeat", "no HEARTBEAT from the autopilot yet"
    if not hb.armed:
        return "disarmed", "the vehicle is disarmed"
    landed = telemetry.landed
    if landed is not None and landed.landed_state != mavlink2.MAV_LANDED_STATE_UNDEFINED:
        if landed.landed_state != mavlink2.MAV_LANDED_STATE_IN_AIR:
            return "on_ground", f"EXTENDED_SYS_STATE landed_state {landed.name}"
    elif hb.system_status == mavlink2.MAV_STATE_STANDBY:
        return "on_ground", "HEARTBEAT system_status STANDBY (ArduPlane: not flying)"
    pos = telemetry.position
    if pos is None:
        return "no_position", "no GLOBAL_POSITION_INT yet: height above home unknown"
    height = pos.relative_altitude_m
    speed = math.hypot(pos.velocity_ned_mps[0], pos.velocity_ned_mps[1])
    if height < GROUND_HEIGHT_M and speed < GROUND_SPEED_MPS:
        return "on_ground", (f"{height:.1f} m above home at {speed:.1f} m/s groundspeed")
    if height < min_altitude_m:
        return "below_min_altitude", (f"{height:.1f} m above home, below the minimum "
                                      f"{min_altitude_m:g} m")
    return None


@dataclass(frozen=True)
class Trip:
    """The floor tripped: `action` is "handback" (let go now) or "climb" (fly `climb_setpoint`)."""

    reason: str
    detail: str
    action: str


class SafetyMonitor:
    """The gate and the floor of one vehicle (module docstring)."""

    def __init__(self, config: SafetyConfig) -> None:
        self.config = config
        self.events: list[SafetyEvent] = []
        """The newest `EVENTS_KEPT` events (`events_total` counts them all)."""
        self.events_total = 0
        self.trips: Counter[str] = Counter()
        self.held_back: Counter[str] = Counter()
        """Ticks the gate held command back, by reason."""
        self.blocked = False
        """Tripped: no command until the behaviour has let go once."""
        self.climbing = False
        self.last_trip: SafetyEvent | None = None
        self.waiting: str | None = None
        """The reason the gate holds command back now (None: not holding it back)."""
        self._logged_s: dict[str, float] = {}
        self._unlogged: Counter[str] = Counter()
        self._origin: GeodeticOrigin | None = None
        self._best_m = 0.0
        self._best_signal: float | None = None
        self._progress_s = 0.0
        self._climb_s = 0.0

    # -- the gate ------------------------------------------------------------------------

    def may_take_command(self, time_s: float, telemetry: Telemetry) -> bool:
        """True when command may be taken now; else the reason is counted (and an event once per
        reason, again every `repeat_s`)."""
        refusal = command_refusal(telemetry, self.config.min_altitude_m)
        if refusal is None:
            if self.waiting is not None:
                self._event(SafetyEvent(time_s, "cleared", self.waiting,
                                        "the vehicle may be taken: armed, flying, above the "
                                        f"minimum {self.config.min_altitude_m:g} m"))
                self.waiting = None
            return True
        reason, detail = refusal
        self.held_back[reason] += 1
        self._unlogged[reason] += 1
        last = self._logged_s.get(reason)
        if last is None or time_s - last >= self.config.repeat_s:
            self._logged_s[reason] = time_s
            self._event(SafetyEvent(time_s, "waiting", reason, detail,
                                    held_back=self._unlogged.pop(reason)))
        self.waiting = reason
        return False

    def let_go(self) -> None:
        """The behaviour does not want command (any more): a trip's block is lifted."""
        self.blocked = False
        self.waiting = None

    # -- the floor -----------------------------------------------------------------------

    def start(self, time_s: float, telemetry: Telemetry) -> None:
        """Command is being taken at `time_s`: progress is measured from here."""
        self.climbing = False
        self._progress_s = time_s
        self._best_m = 0.0
        self._best_signal = None
        pos = telemetry.position
        self._origin = (None if pos is None else GeodeticOrigin.from_degrees(
            pos.latitude_deg, pos.longitude_deg, 0.0))

    def check(self, time_s: float, telemetry: Telemetry, signal: float | None) -> Trip | None:
        """The floor at `time_s` while setpoints stream; `signal` is the behaviour's own
        progress (None: it has none). A Trip the first time it trips (and when a climb ends)."""
        cfg = self.config
        pos = telemetry.position
        if self.climbing:
            height = None if pos is None else pos.relative_altitude_m
            timed_out = time_s - self._climb_s > CLIMB_LIMIT_S
            if timed_out or (height is not None
                             and height >= cfg.min_altitude_m + cfg.recover_margin_m):
                self.climbing = False
                self.blocked = True
                where = "unknown" if height is None else f"{height:.1f} m above home"
                detail = (f"climb not done after {CLIMB_LIMIT_S:g} s ({where}): handed back"
                          if timed_out else f"climbed to {where}: handed back")
                self._event(SafetyEvent(time_s, "recovered", "altitude", detail, "handback"))
                return Trip("altitude", detail, "handback")
            return None
        if pos is not None:
            predicted = pos.relative_altitude_m - cfg.lookahead_s * pos.velocity_ned_mps[2]
            if predicted < cfg.min_altitude_m:
                detail = (f"{pos.relative_altitude_m:.1f} m above home, "
                          f"{-pos.velocity_ned_mps[2]:+.1f} m/s: {predicted:.1f} m in "
                          f"{cfg.lookahead_s:g} s, under the floor {cfg.min_altitude_m:g} m")
                return self._trip(time_s, "floor", "altitude", detail, cfg.floor_action)
            self._note_progress(time_s, pos.latitude_deg, pos.longitude_deg, signal)
        if cfg.max_no_progress_s > 0.0 and time_s - self._progress_s > cfg.max_no_progress_s:
            detail = (f"no progress for {time_s - self._progress_s:.1f} s in command (limit "
                      f"{cfg.max_no_progress_s:g} s; {self._best_m:.0f} m at most from where "
                      "command was taken)")
            return self._trip(time_s, "no_progress", "no_progress", detail, "handback")
        return None

    def restart_clock(self, time_s: float) -> None:
        """The vehicle rebooted: its clock reads `time_s` now; progress and the log's rate
        limit are timed from here."""
        self._progress_s = time_s
        self._climb_s = time_s
        self._logged_s.clear()

    def climb_setpoint(self, time_s: float, limits: AttitudeLimits) -> AttitudeSetpoint:
        """Wings level, nose up by `climb_pitch_deg` within the vehicle's pitch limit."""
        return AttitudeSetpoint(0.0, min(math.radians(self.config.climb_pitch_deg),
                                         limits.pitch_max_rad), time_s)

    def _note_progress(self, time_s: float, lat_deg: float, lon_deg: float,
                       signal: float | None) -> None:
        if signal is not None and math.isfinite(signal) and (
                self._best_signal is None or signal > self._best_signal):
            if self._best_signal is not None:
                self._progress_s = time_s
            self._best_signal = signal
        if self._origin is None:
            self._origin = GeodeticOrigin.from_degrees(lat_deg, lon_deg, 0.0)
            return
        north, east, _ = ned_from_geodetic(self._origin, math.radians(lat_deg),
                                           math.radians(lon_deg), 0.0)
        distance = math.hypot(north, east)
        if distance >= self._best_m + self.config.progress_m:
            self._best_m = distance
            self._progress_s = time_s

    def _trip(self, time_s: float, kind: str, reason: str, detail: str, action: str) -> Trip:
        self.trips[reason] += 1
        event = SafetyEvent(time_s, kind, reason, detail, action)
        self.last_trip = event
        self._event(event)
        if action == "climb":
            self.climbing = True
            self._climb_s = time_s
        else:
            self.blocked = True
        return Trip(reason, detail, action)

    def _event(self, event: SafetyEvent) -> None:
        self.events_total += 1
        self.events.append(event)
        if len(self.events) > EVENTS_KEPT:
            del self.events[: len(self.events) - EVENTS_KEPT]

    # -- figures -------------------------------------------------------------------------

    def report(self) -> dict[str, object]:
        """The floor's figures: trips by reason, the last trip, the gate's held-back ticks by
        reason, what it waits for now, and the state."""
        last = self.last_trip
        return {"trips": dict(self.trips), "held_back": dict(self.held_back),
                "waiting": self.waiting, "climbing": self.climbing,
                "last_trip": None if last is None else {
                    "time_s": last.time_s, "reason": last.reason, "detail": last.detail,
                    "action": last.action},
                "min_altitude_m": self.config.min_altitude_m,
                "max_no_progress_s": self.config.max_no_progress_s}
