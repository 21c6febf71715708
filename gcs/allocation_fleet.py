"""The team the task allocation flies: the vehicles' liveness and poses in the team's NED
frame, and each route uploaded as the vehicle's mission (MAVLink mission protocol through the
link), flown in AUTO from its first target.

Frame: the home of the team's lowest system id (HOME_POSITION, or its first fix until it sends
one: `gcs.vehicle_state.HomeSample`), held from the first plan flown on. The route a vehicle
flies is a list of NAV_WAYPOINTs at its targets and a NAV_LOITER_UNLIM over the last one (a
vehicle with an empty route loiters where it is: the seed's planner "removes it from flight").
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable, Sequence
from typing import Any, Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.link import LinkError, LinkManager, MissionItemInt
from gcs.vehicle_state import AUTOPILOT_COMPONENT_ID, HomeSample
from vision.geodesy import GeodeticOrigin, geodetic_from_ned, ned_from_geodetic

log = logging.getLogger("gcs.allocation")


def route_mission(targets: Sequence[tuple[float, float]], altitude_m: float,
                  origin: GeodeticOrigin, here: tuple[float, float]) -> list[MissionItemInt]:
    """Mission items flying through `targets` (NED m) at `altitude_m` above home, then
    loitering over the last one; an empty route loiters over `here` (the vehicle's position).
    Seq 0 is the home slot, which ArduPilot fills with its own home."""
    def lat_lon(north: float, east: float) -> tuple[float, float]:
        lat, lon, _ = geodetic_from_ned(origin, north, east, 0.0)
        return math.degrees(lat), math.degrees(lon)

    items = [MissionItemInt.waypoint(*lat_lon(*here), 0.0)]
    for north, east in targets:
        items.append(MissionItemInt.waypoint(*lat_lon(north, east), altitude_m))
    lat, lon = lat_lon(*(targets[-1] if targets else here))
    items.append(MissionItemInt(mavlink2.MAV_CMD_NAV_LOITER_UNLIM, x=round(lat * 1e7),
                                y=round(lon * 1e7), z=altitude_m))
    return items


class Fleet(Protocol):
    """What the service needs from the vehicles: liveness, poses, and flying a mission."""

    @property
    def origin(self) -> GeodeticOrigin | None:
        """The frame of `position` and of routes, or None until a vehicle has told its home
        (a HOME_POSITION that comes after the first fix moves it, until it is held)."""

    def hold_origin(self) -> GeodeticOrigin | None:
        """Keep `origin` as it is now from here on (a plan is about to be flown in it)."""

    def alive(self, system_id: int) -> bool: ...

    def position(self, system_id: int) -> tuple[float, float, float, float] | None:
        """(north_m, east_m, course_rad, relative_altitude_m) now, or None if unknown."""

    async def fly_mission(self, system_id: int, items: Sequence[MissionItemInt]) -> None:
        """Upload `items` and fly them from the first one (AUTO); LinkError on failure."""


class LinkFleet:
    """The vehicles of one or several `LinkManager`s, positions in the NED frame of `origin`:
    the home of the lowest system id that has told one (module docstring), held from the
    first plan flown on so that its targets never move; `origin` given holds it from the
    start (a harness that knows where the simulation's frame is)."""

    def __init__(self, managers: Iterable[LinkManager],
                 origin: GeodeticOrigin | None = None) -> None:
        self.managers = list(managers)
        self._origin = origin

    @property
    def origin(self) -> GeodeticOrigin | None:
        if self._origin is not None:
            return self._origin
        for system_id in self.system_ids():
            vehicle = self._vehicle(system_id)
            home: HomeSample | None = None if vehicle is None else vehicle.telemetry.home
            if home is not None:
                return home.origin()
        return None

    def hold_origin(self) -> GeodeticOrigin | None:
        if self._origin is None:
            self._origin = self.origin
            if self._origin is not None:
                o = self._origin
                log.info("allocation: the frame's origin is held at %.7f, %.7f, %.1f m",
                         math.degrees(o.lat_rad), math.degrees(o.lon_rad), o.alt_m)
        return self._origin

    def _vehicle(self, system_id: int) -> Any:
        for manager in self.managers:
            vehicle = manager.vehicle(system_id)
            if vehicle is not None:
                return vehicle
        return None

    def system_ids(self) -> list[int]:
        return sorted({s for m in self.managers for s in m.vehicles})

    def alive(self, system_id: int) -> bool:
        vehicle = self._vehicle(system_id)
        return bool(vehicle is not None and vehicle.alive)

    def position(self, system_id: int) -> tuple[float, float, float, float] | None:
        vehicle = self._vehicle(system_id)
        origin = self.origin
        if vehicle is None or vehicle.telemetry.position is None or origin is None:
            return None
        pos = vehicle.telemetry.position
        north, east, _ = ned_from_geodetic(origin, math.radians(pos.latitude_deg),
                                           math.radians(pos.longitude_deg), pos.altitude_msl_m)
        vn, ve, _ = pos.velocity_ned_mps
        if math.hypot(vn, ve) > 1.0:
            course = math.atan2(ve, vn)
        elif pos.heading_rad is not None:
            course = pos.heading_rad
        else:
            att = vehicle.telemetry.attitude
            course = att.yaw_rad if att is not None else 0.0
        return north, east, course, pos.relative_altitude_m

    async def fly_mission(self, system_id: int, items: Sequence[MissionItemInt]) -> None:
        vehicle = self._vehicle(system_id)
        if vehicle is None:
            raise LinkError(f"system {system_id} is unknown")
        await vehicle.upload_mission(items)
        result = await vehicle.command_long(mavlink2.MAV_CMD_DO_SET_MISSION_CURRENT, [1.0])
        if result == mavlink2.MAV_RESULT_UNSUPPORTED:
            # Autopilots older than the command (ArduPilot < 4.4) take the message instead.
            vehicle.send(vehicle.manager.codec.mav.mission_set_current_encode(
                system_id, AUTOPILOT_COMPONENT_ID, 1))
        elif result != mavlink2.MAV_RESULT_ACCEPTED:
            raise LinkError(f"system {system_id} refused DO_SET_MISSION_CURRENT ({result})")
        heartbeat = vehicle.telemetry.heartbeat
        if heartbeat is None or heartbeat.mode_name != "AUTO":
            await vehicle.set_mode("AUTO")
