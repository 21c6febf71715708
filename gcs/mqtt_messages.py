"""The MQTT topic layout of the daemon and the JSON payloads it publishes, with no I/O.

Topics (``P`` = the configured prefix, default ``uavgcs``; ``S`` = a vehicle's MAVLink system
id; ``G`` = the daemon's id):

====================================  =====  ========  =======================================
topic                                 QoS    retained  payload
====================================  =====  ========  =======================================
``P/gcs/G/status``                    1      yes       online/offline (also the last will),
                                                       link health (`status_payload`)
``P/gcs/G/events``                    1      no        events of the daemon itself
``P/vehicle/S/telemetry``             0      no        `telemetry_payload`, 5 Hz
``P/vehicle/S/detections``            0      no        vision detections of one frame
``P/vehicle/S/estimates``             0      no        estimator outputs (targets, obstacles)
``P/vehicle/S/behaviour``             1      yes       active behaviour (or none)
``P/vehicle/S/setpoint``              0      no        the attitude setpoint sent
``P/vehicle/S/events``                1      no        mode switch, override, link, frames
``P/vehicle/S/command``  (subscribed) 1      no        operator commands (`gcs.mqtt_commands`)
``P/vehicle/S/reply``                 1      no        the answer to every command
====================================  =====  ========  =======================================

Every payload is a JSON object whose field names carry their units (``roll_rad``,
``airspeed_mps``, ``time_unix_s``); NaN and infinities are never sent (None/null instead).
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

from gcs.vehicle_state import Telemetry

__all__ = ["EventKind", "Topics", "event_payload", "json_bytes", "status_payload",
           "telemetry_payload"]

_PREFIX_PATTERN = re.compile(r"^[A-Za-z0-9_\-]+(/[A-Za-z0-9_\-]+)*$")
_GCS_ID_PATTERN = re.compile(r"^[A-Za-z0-9_\-]{1,64}$")


class EventKind(StrEnum):
    """What the ``events`` topics report."""

    MODE_SWITCH = "mode_switch"
    OVERRIDE_START = "override_start"
    OVERRIDE_END = "override_end"
    LINK_LOST = "link_lost"
    LINK_BACK = "link_back"
    FRAMES_DROPPED = "frames_dropped"
    BEHAVIOUR_STARTED = "behaviour_started"
    BEHAVIOUR_STOPPED = "behaviour_stopped"
    SIGNING_REFUSED = "signing_refused"
    MQTT_DROPPED = "mqtt_dropped"


@dataclass(frozen=True)
class Topics:
    """Topic names of one daemon under `prefix`."""

    prefix: str = "uavgcs"
    gcs_id: str = "gcs"

    def __post_init__(self) -> None:
        if not _PREFIX_PATTERN.match(self.prefix):
            raise ValueError(f"MQTT topic prefix {self.prefix!r} must be '/'-separated words "
                             f"of [A-Za-z0-9_-] (no wildcards, no leading or trailing '/')")
        if not _GCS_ID_PATTERN.match(self.gcs_id):
            raise ValueError(f"gcs id {self.gcs_id!r} must be 1..64 characters of "
                             f"[A-Za-z0-9_-]")

    @property
    def status(self) -> str:
        return f"{self.prefix}/gcs/{self.gcs_id}/status"

    @property
    def gcs_events(self) -> str:
        return f"{self.prefix}/gcs/{self.gcs_id}/events"

    def vehicle(self, system_id: int, leaf: str) -> str:
        if not 1 <= system_id <= 255:
            raise ValueError(f"system id must be 1..255, got {system_id}")
        return f"{self.prefix}/vehicle/{system_id}/{leaf}"

    def telemetry(self, system_id: int) -> str:
        return self.vehicle(system_id, "telemetry")

    def detections(self, system_id: int) -> str:
        return self.vehicle(system_id, "detections")

    def estimates(self, system_id: int) -> str:
        return self.vehicle(system_id, "estimates")

    def behaviour(self, system_id: int) -> str:
        return self.vehicle(system_id, "behaviour")

    def setpoint(self, system_id: int) -> str:
        return self.vehicle(system_id, "setpoint")

    def events(self, system_id: int) -> str:
        return self.vehicle(system_id, "events")

    def command(self, system_id: int) -> str:
        return self.vehicle(system_id, "command")

    def reply(self, system_id: int) -> str:
        return self.vehicle(system_id, "reply")

    @property
    def command_filter(self) -> str:
        """The subscription filter matching every vehicle's command topic."""
        return f"{self.prefix}/vehicle/+/command"

    def command_system_id(self, topic: str) -> int | None:
        """The system id of a command topic, None when `topic` is not one (or the id is not
        a decimal 1..255)."""
        head = f"{self.prefix}/vehicle/"
        if not topic.startswith(head) or not topic.endswith("/command"):
            return None
        middle = topic[len(head):-len("/command")]
        if not middle.isdigit() or len(middle) > 3:
            return None
        value = int(middle)
        return value if 1 <= value <= 255 else None


def _clean(value: Any) -> Any:
    """`value` made JSON-safe: non-finite floats become None, tuples lists, enums strings."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if isinstance(value, StrEnum):
        return str(value)
    return value


def json_bytes(body: dict[str, Any]) -> bytes:
    """Compact JSON of `body`, with non-finite numbers replaced by null."""
    return json.dumps(_clean(body), separators=(",", ":"), allow_nan=False,
                      default=str).encode("utf-8")


def telemetry_payload(telemetry: Telemetry, time_unix_s: float) -> dict[str, Any]:
    """The ``telemetry`` object of one vehicle: only the samples received so far."""
    body: dict[str, Any] = {"system_id": telemetry.system_id,
                            "time_boot_ms": telemetry.time_boot_ms,
                            "time_unix_s": round(time_unix_s, 3)}
    hb = telemetry.heartbeat
    if hb is not None:
        body.update(mode=hb.mode_name, armed=hb.armed, custom_mode=hb.custom_mode,
                    system_status=hb.system_status)
    att = telemetry.attitude
    if att is not None:
        body.update(roll_rad=att.roll_rad, pitch_rad=att.pitch_rad, yaw_rad=att.yaw_rad,
                    roll_rate_radps=att.rollspeed_radps, pitch_rate_radps=att.pitchspeed_radps,
                    yaw_rate_radps=att.yawspeed_radps)
    pos = telemetry.position
    if pos is not None:
        body.update(latitude_deg=pos.latitude_deg, longitude_deg=pos.longitude_deg,
                    altitude_msl_m=pos.altitude_msl_m,
                    relative_altitude_m=pos.relative_altitude_m,
                    velocity_ned_mps=list(pos.velocity_ned_mps), heading_rad=pos.heading_rad)
    air = telemetry.air_data
    if air is not None:
        body.update(airspeed_mps=air.airspeed_mps, groundspeed_mps=air.groundspeed_mps,
                    climb_rate_mps=air.climb_rate_mps, throttle_percent=air.throttle_percent)
    wind = telemetry.wind
    if wind is not None:
        body.update(wind_from_direction_rad=wind.from_direction_rad,
                    wind_speed_mps=wind.speed_mps)
    return body


def event_payload(kind: EventKind | str, system_id: int | None, time_unix_s: float,
                  detail: str = "", /, **fields: Any) -> dict[str, Any]:
    """The object of one event; `fields` adds kind-specific values (units in their names)."""
    body: dict[str, Any] = {"kind": str(kind), "system_id": system_id,
                            "time_unix_s": round(time_unix_s, 3), "detail": detail}
    for key in fields:
        if key in body:
            raise ValueError(f"event field {key!r} clashes with a standard field")
    body.update(fields)
    return body


def status_payload(online: bool, gcs_id: str, time_unix_s: float | None,
                   reason: str = "", health: dict[str, Any] | None = None) -> dict[str, Any]:
    """The retained status (the last will has ``online`` false and no time). `health` is the
    daemon's link health as last published: ``refusals`` (frames the links refused, by reason:
    signing, peer, clock, parse, system), ``safety`` per vehicle (the floor's trips by reason,
    what the take-command gate waits for); republished when it changes."""
    body: dict[str, Any] = {"online": online, "gcs_id": gcs_id,
                            "time_unix_s": None if time_unix_s is None
                            else round(time_unix_s, 3), "reason": reason}
    if health is not None:
        body.update(health)
    return body
