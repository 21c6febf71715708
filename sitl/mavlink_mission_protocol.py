"""The mission protocol of the SITL vehicle: download, upload (the vehicle drives it and
re-requests on the wall clock), clear, set current, and GUIDED's "fly to here" item."""


from __future__ import annotations

import math
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl.mavlink_link import GcsLink, MissionUpload
from sitl.mavlink_mission import (
    GLOBAL_FRAMES,
    MAX_MISSION_ITEMS,
    RELATIVE_FRAMES,
    MissionItemError,
    WireItem,
    home_wire_item,
    item_from_wire,
    land_from_wire,
)
from sitl.mavlink_vehicle_base import VehicleBase
from sitl.mission import DoJump, Mission, MissionItem, NavLoiterUnlimited
from sitl.modes import FlightMode
from sitl.path_manager import Point3
from sitl.takeoff_landing import NavTakeoff
from vision.geodesy import GeodeticOrigin


def _item_from_wire(wire: WireItem, origin: GeodeticOrigin, home: Point3,
                    runway: bool = True) -> MissionItem:
    """`item_from_wire`, plus MAV_CMD_NAV_TAKEOFF (param7 = altitude; its latitude and
    longitude are ignored, as ArduPlane ignores them) as a `NavTakeoff` over home, and
    MAV_CMD_NAV_LAND (`land_from_wire`), refused (UNSUPPORTED) unless the aircraft can
    land (`Simulation.can_land`: the 6-DOF on the runway of ``start = "ground"``)."""
    if wire.command == mav.MAV_CMD_NAV_LAND:
        if not runway:
            raise MissionItemError(mav.MAV_MISSION_UNSUPPORTED,
                                   "NAV_LAND needs model = \"6dof\" and start = "
                                   "\"ground\" (a runway to touch down on)")
        return land_from_wire(wire, origin)
    if wire.command != mav.MAV_CMD_NAV_TAKEOFF:
        return item_from_wire(wire, origin)
    if wire.frame in RELATIVE_FRAMES:
        altitude_m = wire.z
    elif wire.frame in GLOBAL_FRAMES:
        altitude_m = wire.z - origin.alt_m
    else:
        raise MissionItemError(mav.MAV_MISSION_UNSUPPORTED_FRAME,
                               f"frame {wire.frame} (use GLOBAL_RELATIVE_ALT or GLOBAL)")
    if not (math.isfinite(altitude_m) and 0.0 < altitude_m <= 10_000.0):
        raise MissionItemError(mav.MAV_MISSION_INVALID_PARAM7,
                               f"takeoff altitude {altitude_m:g} m above home outside "
                               "(0, 10000]")
    return NavTakeoff(home.north_m, home.east_m, altitude_m)


class MissionProtocol(VehicleBase):
    """Mission list transfers of `MavlinkVehicle`."""

    def _mission_ack(self, link: GcsLink, peer: tuple[int, int], result: int,
                     mission_type: int = mav.MAV_MISSION_TYPE_MISSION) -> None:
        self.send(mav.MAVLink_mission_ack_message(peer[0], peer[1], result, mission_type),
                  link=link)

    def _refused_mission_type(self, link: GcsLink, peer: tuple[int, int], msg: Any) -> bool:
        """Refuse (counted, MAV_MISSION_UNSUPPORTED) a transfer of a fence or rally list."""
        mission_type = getattr(msg, "mission_type", 0)
        if mission_type == mav.MAV_MISSION_TYPE_MISSION:
            return False
        self.counters["mavlink_rejected_mission_protocol"] += 1
        self._mission_ack(link, peer, mav.MAV_MISSION_UNSUPPORTED, mission_type)
        return True

    def _on_mission_request_list(self, link: GcsLink, msg: Any) -> None:
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        mission_type = getattr(msg, "mission_type", 0)
        count = len(self.wire_items) + 1 if mission_type == mav.MAV_MISSION_TYPE_MISSION else 0
        self.send(mav.MAVLink_mission_count_message(peer[0], peer[1], count, mission_type),
                  link=link)

    def _on_mission_request(self, link: GcsLink, msg: Any) -> None:
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        if self._refused_mission_type(link, peer, msg):
            return
        if self._upload is not None and self._upload.link is link:
            return  # a GCS echo during our own upload: not a download request
        seq = int(msg.seq)
        if not 0 <= seq <= len(self.wire_items):
            self.counters["mavlink_rejected_mission_protocol"] += 1
            self._mission_ack(link, peer, mav.MAV_MISSION_INVALID_SEQUENCE)
            return
        item = (home_wire_item(self.sim.home, self.origin) if seq == 0
                else self.wire_items[seq - 1])
        current = seq == self.sim.current_item + 1 and bool(self.wire_items)
        self.send(item.to_message(seq, peer[0], peer[1], current,
                                  legacy=msg.get_type() == "MISSION_REQUEST"), link=link)

    def _on_mission_count(self, link: GcsLink, msg: Any) -> None:
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        if self._refused_mission_type(link, peer, msg):
            return
        if self._upload is not None and self._upload.link is not link:
            self.counters["mavlink_rejected_mission_protocol"] += 1
            self._mission_ack(link, peer, mav.MAV_MISSION_DENIED)
            return
        count = int(msg.count)
        if count > MAX_MISSION_ITEMS:
            self.counters["mavlink_rejected_mission_protocol"] += 1
            self._mission_ack(link, peer, mav.MAV_MISSION_NO_SPACE)
            return
        if count <= 1:
            self._clear_mission()
            self._upload = None
            self._mission_ack(link, peer, mav.MAV_MISSION_ACCEPTED)
            return
        wall = self._monotonic()
        self._upload = MissionUpload(link, peer, count, requested_wall_s=wall, started_wall_s=wall,
                               last_progress_wall_s=wall)
        self._request_item(self._upload)

    def _request_item(self, upload: MissionUpload) -> None:
        seq = len(upload.items)
        upload.requested_wall_s = self._monotonic()
        # ArduPilot's MissionItemProtocol::queued_request_send asks with MISSION_REQUEST
        # (the ground station may answer with MISSION_ITEM_INT or MISSION_ITEM).
        self.send(mav.MAVLink_mission_request_message(
            upload.peer[0], upload.peer[1], seq, mav.MAV_MISSION_TYPE_MISSION), link=upload.link)

    def _service_upload(self) -> None:
        upload = self._upload
        if upload is None:
            return
        wall = self._monotonic()
        if wall - upload.last_progress_wall_s > self.upload_timeout_s:
            self._upload = None
            self.counters["mavlink_rejected_mission_protocol"] += 1
            self._mission_ack(upload.link, upload.peer, mav.MAV_MISSION_OPERATION_CANCELLED)
            self.statustext(mav.MAV_SEVERITY_WARNING, "Mission upload timed out", upload.link)
        elif wall - upload.requested_wall_s > self.request_retry_s:
            upload.retries += 1
            self._request_item(upload)

    def _on_guided_item(self, link: GcsLink, msg: Any) -> None:
        """A MISSION_ITEM(_INT) with current = 2: ArduPlane's "fly to here" in GUIDED
        (MAVProxy's `guided` command). Refused (MAV_MISSION_ERROR) in other modes, as
        ArduPlane's handle_guided_request does."""
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        if self.sim.mode != FlightMode.GUIDED:
            self.counters["mavlink_rejected_mission_protocol"] += 1
            self.statustext(mav.MAV_SEVERITY_WARNING, "Guided point needs GUIDED mode", link)
            self._mission_ack(link, peer, mav.MAV_MISSION_ERROR)
            return
        try:
            item = item_from_wire(WireItem.from_message(msg), self.origin)
            if isinstance(item, DoJump):
                raise MissionItemError(mav.MAV_MISSION_UNSUPPORTED, "a guided point needs a "
                                       "position")
            self.sim.set_guided_point(item.north_m, item.east_m, item.altitude_m)
        except MissionItemError as exc:
            self.counters["mavlink_rejected_mission_item"] += 1
            self.statustext(mav.MAV_SEVERITY_WARNING, f"Guided point refused: {exc}", link)
            self._mission_ack(link, peer, exc.result)
            return
        self._mission_ack(link, peer, mav.MAV_MISSION_ACCEPTED)

    def _on_mission_item(self, link: GcsLink, msg: Any) -> None:
        if int(msg.current) == 2:
            self._on_guided_item(link, msg)
            return
        upload = self._upload
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        if upload is None or upload.link is not link:
            self.counters["mavlink_rejected_mission_protocol"] += 1
            return
        if getattr(msg, "mission_type", 0) != mav.MAV_MISSION_TYPE_MISSION:
            return
        seq = int(msg.seq)
        expected = len(upload.items)
        if seq != expected:
            # A duplicate of an item already stored, or one ahead: ask again for the next.
            if seq > expected:
                self.counters["mavlink_rejected_mission_protocol"] += 1
            self._request_item(upload)
            return
        try:
            wire = WireItem.from_message(msg)
            if seq > 0:
                _item_from_wire(wire, self.origin, self.sim.home, self.sim.can_land)
        except MissionItemError as exc:
            self._upload = None
            self.counters["mavlink_rejected_mission_item"] += 1
            self._mission_ack(link, peer, exc.result)
            self.statustext(mav.MAV_SEVERITY_WARNING, f"Mission item {seq} refused: {exc}", link)
            return
        upload.items.append(wire)
        upload.last_progress_wall_s = self._monotonic()
        if len(upload.items) < upload.count:
            self._request_item(upload)
            return
        self._upload = None
        items = upload.items[1:]  # seq 0 is home: ArduPilot keeps its own
        try:
            mission = Mission(tuple(_item_from_wire(w, self.origin, self.sim.home,
                                                    self.sim.can_land) for w in items),
                              self.sim.mission.end_action)
        except ValueError as exc:
            self.counters["mavlink_rejected_mission_item"] += 1
            self._mission_ack(link, peer, mav.MAV_MISSION_INVALID)
            self.statustext(mav.MAV_SEVERITY_WARNING, f"Mission refused: {exc}", link)
            return
        self.sim.set_mission(mission)
        self.wire_items = items
        self.ctx.has_mission = True
        self.ctx.mission_count = len(items)
        self._mission_ack(link, peer, mav.MAV_MISSION_ACCEPTED)

    def _clear_mission(self) -> None:
        """No items left: AUTO then loiters over home at the present altitude, as ArduPlane
        flies an empty mission (its seq 0 home)."""
        home = self.sim.home
        altitude = max(self.sim.position.altitude_m, 1.0)
        loiter: MissionItem = NavLoiterUnlimited(home.north_m, home.east_m, altitude)
        self.sim.set_mission(Mission((loiter,), "loiter"))
        self.wire_items = []
        self.ctx.has_mission = False
        self.ctx.mission_count = 0

    def _on_mission_clear_all(self, link: GcsLink, msg: Any) -> None:
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        mission_type = getattr(msg, "mission_type", 0)
        if mission_type == mav.MAV_MISSION_TYPE_MISSION:
            self._upload = None
            self._clear_mission()
        self._mission_ack(link, peer, mav.MAV_MISSION_ACCEPTED, mission_type)

    def _set_current_seq(self, seq: int) -> str | None:
        """Fly mission seq `seq` next (0 means the first item, as in ArduPlane)."""
        if not self.wire_items:
            return "no mission"
        index = max(seq, 1) - 1
        if not 0 <= index < len(self.wire_items):
            return f"seq {seq} outside 1..{len(self.wire_items)}"
        self.sim.set_current_item(index)
        return None

    def _on_mission_set_current(self, link: GcsLink, msg: Any) -> None:
        reason = self._set_current_seq(int(msg.seq))
        if reason is not None:
            self.counters["mavlink_rejected_mission_protocol"] += 1
            self.statustext(mav.MAV_SEVERITY_WARNING, f"Set current refused: {reason}", link)
        current = self._build(mav.MAVLINK_MSG_ID_MISSION_CURRENT)
        if current is not None:
            self.send(current, link=link)

