"""Mission items around one home for the laser behaviours' tests (and the web view's, which
draws a laser behaviour's mission): waypoints placed by north/east metres, and back."""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.link import MissionItemInt
from vision.geodesy import GeodeticOrigin, geodetic_from_ned, ned_from_geodetic

HOME = GeodeticOrigin.from_degrees(-35.363261, 149.165230, 584.0)
ALT_M = 40.0


def waypoint_item(north_m: float, east_m: float) -> MissionItemInt:
    """A waypoint `north_m`, `east_m` from HOME at ALT_M."""
    lat, lon, _ = geodetic_from_ned(HOME, north_m, east_m, 0.0)
    return MissionItemInt.waypoint(math.degrees(lat), math.degrees(lon), ALT_M)


def home_item() -> MissionItemInt:
    """Item 0 of a mission: HOME."""
    return MissionItemInt(mavlink2.MAV_CMD_NAV_WAYPOINT, x=round(math.degrees(HOME.lat_rad) * 1e7),
                          y=round(math.degrees(HOME.lon_rad) * 1e7), z=HOME.alt_m)


def item_ne(item: MissionItemInt) -> tuple[float, float]:
    """(north, east) of a mission item from HOME, m."""
    n, e, _ = ned_from_geodetic(HOME, math.radians(item.x * 1e-7), math.radians(item.y * 1e-7),
                                HOME.alt_m)
    return n, e
