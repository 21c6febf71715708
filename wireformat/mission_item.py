"""One mission item as MAVLink carries it (MISSION_ITEM_INT), the one form both ends use.

The ground station builds, uploads and downloads `MissionItemInt`s (`gcs.vehicle_link`); the
simulated vehicle stores the items it was sent and answers a download with them
(`sitl.mavlink_mission`), as ArduPilot does. ArduPilot keeps home at seq 0; the flown items
are 1..N.

The form takes any float, NaN included, as the wire does: the vehicle must see a NaN item to
refuse it with ArduPilot's MAV_MISSION_INVALID_PARAM* code (`MissionItemError`). The ground
station never sends one: it builds its items through `MissionItemInt.waypoint` or checks them
with `require_finite` before an upload.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

__all__ = ["MissionItemError", "MissionItemInt"]

_FLOAT_FIELDS = ("param1", "param2", "param3", "param4", "z")


class MissionItemError(ValueError):
    """An item a vehicle refuses, with the MAV_MISSION_RESULT code of the refusal."""

    def __init__(self, result: int, reason: str) -> None:
        super().__init__(reason)
        self.result = result


@dataclass(frozen=True)
class MissionItemInt:
    """One MISSION_ITEM_INT's fields: x, y in degE7 for global frames (int32), z in m."""

    command: int
    frame: int = mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    autocontinue: int = 1

    def __post_init__(self) -> None:
        if not (-2**31 <= self.x < 2**31 and -2**31 <= self.y < 2**31):
            raise ValueError(f"MissionItemInt x/y must fit int32, got {self.x}, {self.y}")

    def require_finite(self) -> MissionItemInt:
        """This item, or ValueError naming a non-finite parameter (a ground station's check
        before it sends an item)."""
        for name in _FLOAT_FIELDS:
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ValueError(f"MissionItemInt.{name} must be finite, got {value}")
        return self

    @staticmethod
    def waypoint(latitude_deg: float, longitude_deg: float, relative_altitude_m: float,
                 acceptance_radius_m: float = 0.0) -> MissionItemInt:
        """A NAV_WAYPOINT at a position, altitude above home; ValueError for an impossible
        position or a non-finite number."""
        if not (-90.0 <= latitude_deg <= 90.0 and -180.0 <= longitude_deg <= 180.0):
            raise ValueError(f"waypoint position {latitude_deg}, {longitude_deg} is impossible")
        return MissionItemInt(mavlink2.MAV_CMD_NAV_WAYPOINT, param2=acceptance_radius_m,
                              x=round(latitude_deg * 1e7), y=round(longitude_deg * 1e7),
                              z=relative_altitude_m).require_finite()

    @staticmethod
    def from_message(msg: Any) -> MissionItemInt:
        """From a MISSION_ITEM_INT, or a legacy MISSION_ITEM (degrees, converted to degE7:
        MissionItemError with INVALID_PARAM5_X / 6_Y when they cannot be)."""
        if msg.get_type() == "MISSION_ITEM":
            x = _deg_e7("latitude", float(msg.x), mavlink2.MAV_MISSION_INVALID_PARAM5_X)
            y = _deg_e7("longitude", float(msg.y), mavlink2.MAV_MISSION_INVALID_PARAM6_Y)
        else:
            x, y = int(msg.x), int(msg.y)
        return MissionItemInt(
            command=int(msg.command), frame=int(msg.frame), param1=float(msg.param1),
            param2=float(msg.param2), param3=float(msg.param3), param4=float(msg.param4),
            x=x, y=y, z=float(msg.z), autocontinue=int(msg.autocontinue))

    def to_message(self, seq: int, target_system: int, target_component: int,
                   current: bool = False, legacy: bool = False) -> Any:
        """MISSION_ITEM_INT (or MISSION_ITEM when `legacy`) carrying this item as `seq`."""
        if legacy:
            return mavlink2.MAVLink_mission_item_message(
                target_system, target_component, seq, self.frame, self.command, int(current),
                self.autocontinue, self.param1, self.param2, self.param3, self.param4,
                self.x / 1e7, self.y / 1e7, self.z, mavlink2.MAV_MISSION_TYPE_MISSION)
        return mavlink2.MAVLink_mission_item_int_message(
            target_system, target_component, seq, self.frame, self.command, int(current),
            self.autocontinue, self.param1, self.param2, self.param3, self.param4,
            self.x, self.y, self.z, mavlink2.MAV_MISSION_TYPE_MISSION)


def _deg_e7(name: str, degrees: float, result: int) -> int:
    if not math.isfinite(degrees):
        raise MissionItemError(result, f"{name} {degrees} is not a finite number")
    if abs(degrees) > 180.0:
        raise MissionItemError(result, f"{name} {degrees:g} deg is impossible")
    return round(degrees * 1e7)
