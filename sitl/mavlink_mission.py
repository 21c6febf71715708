"""Mission items as MAVLink carries them, and their conversion to and from `sitl.mission`.

ArduPilot keeps home at mission seq 0 and the flown items at 1..N; `sitl.mission` numbers
the items from 0 without home, so ``index = seq - 1`` (DO_JUMP targets included). A
`WireItem` (`wireformat.mission_item.MissionItemInt`, the form the ground station uses too) is
the MISSION_ITEM_INT content of one item, NaN fields and all; the vehicle stores the uploaded
WireItems so a download returns what was uploaded, as ArduPilot does.

Supported commands: NAV_WAYPOINT (16), NAV_LOITER_UNLIM (17), NAV_LOITER_TURNS (18, param1
turns), NAV_LOITER_TIME (19, param1 seconds), with param3 the loiter radius (0 = WP_LOITER_RAD,
negative = counter-clockwise, ArduPlane's convention), and DO_JUMP (177, param1 target seq,
param2 repeat count, -1 = forever). Frames: GLOBAL / GLOBAL_INT (altitude above mean sea
level), GLOBAL_RELATIVE_ALT / _INT (above home), MISSION (for DO_JUMP).

`item_from_wire` refuses an item with the MAV_MISSION_RESULT code ArduPilot would give:
NaN or impossible latitude -> INVALID_PARAM5_X, longitude -> INVALID_PARAM6_Y, altitude ->
INVALID_PARAM7, bad parameters -> INVALID_PARAM1..4, unknown command -> UNSUPPORTED, frame
-> UNSUPPORTED_FRAME.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl.mission import (
    DoJump,
    MissionItem,
    NavLand,
    NavLoiterTime,
    NavLoiterTurns,
    NavLoiterUnlimited,
    NavWaypoint,
)
from sitl.path_manager import Point3
from vision.geodesy import GeodeticOrigin, geodetic_from_ned, ned_from_geodetic
from wireformat.mission_item import MissionItemError as MissionItemError
from wireformat.mission_item import MissionItemInt

MAX_ITEM_DISTANCE_M = 100_000.0
"""Items farther than this from home are refused: the flat-earth conversion (vision.geodesy)
is meant for the few kilometres a small UAV covers."""

MAX_MISSION_ITEMS = 700
"""Most items (home included) an upload may announce, ArduPlane's typical storage size."""

GLOBAL_FRAMES = frozenset({mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_INT})
RELATIVE_FRAMES = frozenset({mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                             mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
NAV_COMMANDS = frozenset({mav.MAV_CMD_NAV_WAYPOINT, mav.MAV_CMD_NAV_LOITER_UNLIM,
                          mav.MAV_CMD_NAV_LOITER_TURNS, mav.MAV_CMD_NAV_LOITER_TIME})


WireItem = MissionItemInt
"""The vehicle's name for the one mission item form (`wireformat.mission_item`)."""


def _radius(param3: float) -> float | None:
    if not math.isfinite(param3):
        raise MissionItemError(mav.MAV_MISSION_INVALID_PARAM3, f"loiter radius {param3}")
    if param3 == 0.0:
        return None
    if abs(param3) < 1.0:
        raise MissionItemError(mav.MAV_MISSION_INVALID_PARAM3,
                               f"loiter radius {param3:g} m: |radius| must be >= 1 m")
    return param3


def _position(item: WireItem, origin: GeodeticOrigin, on_ground: bool = False
              ) -> tuple[float, float, float]:
    """(north_m, east_m, altitude above home m) of a navigation item; `on_ground` lets the
    altitude be 0 (a landing point)."""
    lat_deg, lon_deg = item.x / 1e7, item.y / 1e7
    if not -90.0 <= lat_deg <= 90.0:
        raise MissionItemError(mav.MAV_MISSION_INVALID_PARAM5_X,
                               f"latitude {lat_deg:g} deg is impossible")
    if not -180.0 <= lon_deg <= 180.0:
        raise MissionItemError(mav.MAV_MISSION_INVALID_PARAM6_Y,
                               f"longitude {lon_deg:g} deg is impossible")
    if not math.isfinite(item.z):
        raise MissionItemError(mav.MAV_MISSION_INVALID_PARAM7, f"altitude {item.z}")
    if item.frame in RELATIVE_FRAMES:
        altitude_m = item.z
    elif item.frame in GLOBAL_FRAMES:
        altitude_m = item.z - origin.alt_m
    else:
        raise MissionItemError(mav.MAV_MISSION_UNSUPPORTED_FRAME,
                               f"frame {item.frame} (use GLOBAL_RELATIVE_ALT or GLOBAL)")
    north, east, _ = ned_from_geodetic(origin, math.radians(lat_deg), math.radians(lon_deg),
                                       origin.alt_m)
    if math.hypot(north, east) > MAX_ITEM_DISTANCE_M:
        raise MissionItemError(mav.MAV_MISSION_INVALID_PARAM5_X,
                               f"item {math.hypot(north, east) / 1000:.0f} km from home")
    if on_ground and 0.0 <= altitude_m <= 10_000.0:
        return north, east, altitude_m
    if not 0.0 < altitude_m <= 10_000.0:
        raise MissionItemError(mav.MAV_MISSION_INVALID_PARAM7,
                               f"altitude {altitude_m:g} m above home outside (0, 10000]")
    return north, east, altitude_m


def land_from_wire(item: WireItem, origin: GeodeticOrigin) -> NavLand:
    """MAV_CMD_NAV_LAND (21): the landing point x, y at altitude z (0 = home's height).
    param1 (abort altitude) and param4 (yaw) are not used by a slope landing."""
    north, east, altitude = _position(item, origin, on_ground=True)
    return NavLand(north, east, altitude)


def item_from_wire(item: WireItem, origin: GeodeticOrigin) -> MissionItem:
    """The `sitl.mission` item of a wire item; MissionItemError with the result code."""
    for index, value in enumerate((item.param1, item.param2, item.param3, item.param4)):
        if not math.isfinite(value) and item.command != mav.MAV_CMD_NAV_WAYPOINT:
            raise MissionItemError(mav.MAV_MISSION_INVALID_PARAM1 + index,
                                   f"param{index + 1} is {value}")
    if item.command == mav.MAV_CMD_DO_JUMP:
        target_seq, repeat = item.param1, item.param2
        if not (target_seq >= 1 and target_seq == int(target_seq)):
            raise MissionItemError(mav.MAV_MISSION_INVALID_PARAM1,
                                   f"DO_JUMP target seq {target_seq:g} (items start at 1)")
        if not (repeat >= -1 and repeat == int(repeat)):
            raise MissionItemError(mav.MAV_MISSION_INVALID_PARAM2,
                                   f"DO_JUMP repeat {repeat:g} (-1 = forever, or >= 0)")
        return DoJump(int(target_seq) - 1, int(repeat))
    if item.command not in NAV_COMMANDS:
        raise MissionItemError(mav.MAV_MISSION_UNSUPPORTED,
                               f"command {item.command} is not supported by the SITL")
    north, east, altitude = _position(item, origin)
    if item.command == mav.MAV_CMD_NAV_WAYPOINT:
        # ArduPlane: param2 acceptance radius, param3 pass-by distance, both whole metres
        # in a byte; a non-finite value (QGC sends NaN for unused params) counts as 0.
        extra = []
        for index, value in ((2, item.param2), (3, item.param3)):
            value = value if math.isfinite(value) else 0.0
            if not 0.0 <= value <= 255.0:
                raise MissionItemError(mav.MAV_MISSION_INVALID_PARAM1 + index - 1,
                                       f"NAV_WAYPOINT param{index} {value:g} m outside [0, 255]")
            extra.append(value)
        return NavWaypoint(north, east, altitude, extra[0], extra[1])
    radius = _radius(item.param3)
    if item.command == mav.MAV_CMD_NAV_LOITER_UNLIM:
        return NavLoiterUnlimited(north, east, altitude, radius)
    if item.command == mav.MAV_CMD_NAV_LOITER_TURNS:
        if not item.param1 > 0.0:
            raise MissionItemError(mav.MAV_MISSION_INVALID_PARAM1,
                                   f"LOITER_TURNS needs turns > 0, got {item.param1:g}")
        return NavLoiterTurns(north, east, altitude, item.param1, radius)
    if not item.param1 >= 0.0:
        raise MissionItemError(mav.MAV_MISSION_INVALID_PARAM1,
                               f"LOITER_TIME needs a time >= 0 s, got {item.param1:g}")
    return NavLoiterTime(north, east, altitude, item.param1, radius)


def wire_from_item(item: MissionItem, origin: GeodeticOrigin) -> WireItem:
    """The wire item (GLOBAL_RELATIVE_ALT_INT, DO_JUMP in MISSION frame) of a mission item."""
    if isinstance(item, DoJump):
        return WireItem(mav.MAV_CMD_DO_JUMP, mav.MAV_FRAME_MISSION,
                        param1=float(item.target_index + 1), param2=float(item.repeat))
    lat, lon, _ = geodetic_from_ned(origin, item.north_m, item.east_m, 0.0)
    x, y = round(math.degrees(lat) * 1e7), round(math.degrees(lon) * 1e7)
    frame = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    if isinstance(item, NavLand):
        return WireItem(mav.MAV_CMD_NAV_LAND, frame, x=x, y=y, z=item.altitude_m)
    if isinstance(item, NavWaypoint):
        return WireItem(mav.MAV_CMD_NAV_WAYPOINT, frame, param2=item.acceptance_radius_m,
                        param3=item.pass_by_m, x=x, y=y, z=item.altitude_m)
    radius = 0.0 if item.radius_m is None else item.radius_m
    if isinstance(item, NavLoiterUnlimited):
        return WireItem(mav.MAV_CMD_NAV_LOITER_UNLIM, frame, param3=radius, x=x, y=y,
                        z=item.altitude_m)
    if isinstance(item, NavLoiterTurns):
        return WireItem(mav.MAV_CMD_NAV_LOITER_TURNS, frame, param1=item.turns, param3=radius,
                        x=x, y=y, z=item.altitude_m)
    return WireItem(mav.MAV_CMD_NAV_LOITER_TIME, frame, param1=item.time_s, param3=radius,
                    x=x, y=y, z=item.altitude_m)


def home_wire_item(home: Point3, origin: GeodeticOrigin) -> WireItem:
    """Seq 0 as ArduPilot sends it: a NAV_WAYPOINT at home, altitude above mean sea level."""
    lat, lon, alt = geodetic_from_ned(origin, home.north_m, home.east_m, -home.altitude_m)
    return WireItem(mav.MAV_CMD_NAV_WAYPOINT, mav.MAV_FRAME_GLOBAL_INT,
                    x=round(math.degrees(lat) * 1e7), y=round(math.degrees(lon) * 1e7), z=alt)
