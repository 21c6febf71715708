"""The SITL vehicle's MAVLink core: links, output, the service loop, streams and dispatch.

The protocol handlers live in `sitl.mavlink_mission_protocol`, `sitl.mavlink_commands` and
`sitl.mavlink_vehicle`, which subclass `VehicleBase` in that order.
"""


from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import Any, ClassVar

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl import mavlink_telemetry as telemetry
from sitl.arming import initialising
from sitl.connection import Connection
from sitl.link_figures import SetpointArrivals
from sitl.link_model import LinkConfig
from sitl.lockstep import Lockstep
from sitl.mavlink_announcements import Announcer
from sitl.mavlink_link import GcsLink, MissionUpload, StreamSchedule
from sitl.mavlink_mission import (
    WireItem,
    wire_from_item,
)
from sitl.mavlink_params import VehicleParameters
from sitl.simulation import Simulation
from vision.geodesy import GeodeticOrigin
from wireformat.signing import (
    SigningCounters,
    is_disable_key,
)

DEFAULT_ORIGIN = GeodeticOrigin.from_degrees(-35.363261, 149.165230, 584.0)
"""Geodetic position of the simulation's NED origin (ArduPilot SITL's default location,
CMAC, Canberra); home is the point below the aircraft's start on this plane."""

FORCE_DISARM_MAGIC = 21196.0
"""MAV_CMD_COMPONENT_ARM_DISARM param2 that forces a disarm in flight (ArduPilot)."""

QUATERNION_NORM_TOLERANCE = 1e-3
"""|‖q‖ - 1| above which SET_ATTITUDE_TARGET is refused (float32 transport keeps ~1e-7)."""

STATUSTEXT_CHUNK = 50

COUNTERS: tuple[str, ...] = (
    "mavlink_messages_received",
    "mavlink_messages_sent",
    "mavlink_rejected_bad_bytes",
    "mavlink_rejected_unknown_message",
    "mavlink_rejected_wrong_target",
    "mavlink_rejected_param",
    "mavlink_rejected_mission_item",
    "mavlink_rejected_mission_protocol",
    "mavlink_rejected_attitude_target",
    "mavlink_rejected_command",
    "mavlink_rejected_handler_error",
    "mavlink_ignored_unhandled",
    "mavlink_ignored_attitude_target_not_guided",
    "mavlink_lost_uplink",
    "mavlink_lost_downlink",
)


class VehicleBase:
    """The links, output, loop and dispatch of `sitl.mavlink_vehicle.MavlinkVehicle`."""

    _HANDLERS: ClassVar[dict[str, Callable[[Any, GcsLink, Any], None]]] = {}
    """Message type -> handler, filled by the subclass that defines the handlers."""

    def __init__(self, sim: Simulation, *, system_id: int = 1, component_id: int = 1,
                 origin: GeodeticOrigin = DEFAULT_ORIGIN,
                 endpoint_links: Sequence[LinkConfig] = (LinkConfig(),),
                 monotonic: Callable[[], float] = time.monotonic,
                 boot_unix_usec: int | None = None, request_retry_s: float = 1.0,
                 upload_timeout_s: float = 8.0, signing_key: bytes | None = None) -> None:
        if not 1 <= system_id <= 255 or not 1 <= component_id <= 255:
            raise ValueError(f"system and component ids are 1..255, got {system_id}, "
                             f"{component_id}")
        if not endpoint_links:
            raise ValueError("MavlinkVehicle needs at least one endpoint")
        if not (request_retry_s > 0.0 and upload_timeout_s > request_retry_s):
            raise ValueError("need 0 < request_retry_s < upload_timeout_s")
        self.sim = sim
        self.system_id = system_id
        self.component_id = component_id
        self.origin = origin
        self.endpoint_links = tuple(endpoint_links)
        self.params = VehicleParameters(sim.params, len(endpoint_links))
        self.request_retry_s = request_retry_s
        self.upload_timeout_s = upload_timeout_s
        self._monotonic = monotonic
        boot = boot_unix_usec if boot_unix_usec is not None else round(time.time() * 1e6)
        self.ctx = telemetry.TelemetryContext(sim, origin, boot, armed=sim.armed,
                                              initialising=initialising(sim),
                                              on_ground=sim.on_ground)
        self.counters: dict[str, int] = dict.fromkeys(COUNTERS, 0)
        self.links: list[GcsLink] = []
        self.lockstep: Lockstep | None = None
        self.schedules = [StreamSchedule() for _ in endpoint_links]
        self.wire_items: list[WireItem] = [wire_from_item(i, origin) for i in sim.mission.items]
        self.ctx.mission_count = len(self.wire_items)
        self._next_link_id = 0
        self._upload: MissionUpload | None = None
        self._last_heartbeat_s = -math.inf
        self._mode_changes_seen = len(sim.mode_changes)
        self.announcer = Announcer()
        self._statustext_id = 0
        if signing_key is not None and len(signing_key) != 32:
            raise ValueError("a MAVLink signing key must be exactly 32 bytes")
        self.signing_key = signing_key
        self.signing_counters = SigningCounters()
        """What signature checking refused on every link (docs/signing.md)."""
        self._repacker = mav.MAVLink(None)
        self._after_ack: list[tuple[mav.MAVLink_message, GcsLink]] = []
        self.setpoints = SetpointArrivals()
        self.links_seen: list[GcsLink] = []

    # ------------------------------------------------------------------ links
    @property
    def armed(self) -> bool:
        return self.ctx.armed

    def add_connection(self, connection: Connection, endpoint_index: int = 0) -> GcsLink:
        """Serve a new ground-station connection of endpoint `endpoint_index`."""
        if not 0 <= endpoint_index < len(self.endpoint_links):
            raise ValueError(f"endpoint index {endpoint_index} out of range")
        link = GcsLink(self._next_link_id, endpoint_index, connection,
                       self.endpoint_links[endpoint_index], self.system_id,
                       self.signing_key, self.signing_counters)
        self._next_link_id += 1
        self.links.append(link)
        self.links_seen.append(link)
        return link

    def receive_bytes(self, link: GcsLink, data: bytes) -> None:
        """Parse bytes from `link` and queue the messages through its uplink delay model."""
        try:
            messages = link.parser.parse_buffer(data) or []
        except Exception:  # a parser state pymavlink's robust mode still raises on
            self.counters["mavlink_rejected_bad_bytes"] += 1
            link.parser = link.new_parser()
            return
        now = self.sim.time_s
        for msg in messages:
            if isinstance(msg, mav.MAVLink_bad_data):
                self.counters["mavlink_rejected_bad_bytes"] += 1
                continue
            if (self.lockstep is not None and msg.get_msgId() == mav.MAVLINK_MSG_ID_TIMESYNC
                    and msg.tc1 != 0 and self.lockstep.on_reply(link.link_id, msg.ts1)):
                continue
            # The packet's size: a bandwidth-limited uplink serialises it.
            if not link.uplink.push(now, msg, len(msg.get_msgbuf())):
                self.counters["mavlink_lost_uplink"] += 1

    # ----------------------------------------------------------------- output
    def send(self, msg: mav.MAVLink_message, compid: int | None = None,
             link: GcsLink | None = None) -> None:
        """Send `msg` from component `compid` (default: the autopilot) to `link`, or to every
        link, through the links' delay models."""
        comp = self.component_id if compid is None else compid
        now = self.sim.time_s
        for target in self.links if link is None else [link]:
            data = target.pack(msg, comp)
            if target.downlink.push(now, data, len(data)):
                self.counters["mavlink_messages_sent"] += 1
            else:
                self.counters["mavlink_lost_downlink"] += 1

    def send_packed(self, packets: Sequence[bytes]) -> None:
        """Already packed packets of one group (a video frame, `VideoSender.pack_all`) to
        every link, as one `DelayLine.push_group` each."""
        now = self.sim.time_s
        for target in self.links:
            if target.signing_key is not None:
                packets = [self._resign(target, p) for p in packets]
            kept = target.downlink.push_group(now, list(packets), [len(p) for p in packets])
            self.counters["mavlink_messages_sent"] += kept
            self.counters["mavlink_lost_downlink"] += len(packets) - kept

    def _resign(self, link: GcsLink, packet: bytes) -> bytes:
        """`packet` (packed unsigned by its component) packed again, signed, for `link`."""
        msg = self._repacker.decode(bytearray(packet))
        return link.pack(msg, msg.get_srcComponent())

    def signing_report(self) -> dict[str, int]:
        """The signing counters as ``signing_*`` report figures (empty without a key)."""
        if self.signing_key is None and not self.signing_counters.refused:
            return {}
        c = self.signing_counters
        return {f"signing_{name}": int(getattr(c, name)) for name in (
            "accepted_signed", "accepted_unsigned", "refused_unsigned",
            "refused_bad_signature", "refused_replay", "refused_stale_stream",
            "refused_stream_table_full")}

    def _on_setup_signing(self, link: GcsLink, msg: Any) -> None:
        """SETUP_SIGNING: the key for every link at once (an all-zero key and timestamp: off),
        as ArduPilot. Once signing is on, only a message signed with the current key gets
        here (it is not on the unsigned list)."""
        key = bytes(msg.secret_key)
        if is_disable_key(key, msg.initial_timestamp):
            self.signing_key = None
        else:
            self.signing_key = key
        for target in self.links:
            target.set_signing_key(self.signing_key, int(msg.initial_timestamp))

    def statustext(self, severity: int, text: str, link: GcsLink | None = None) -> None:
        """STATUSTEXT, split into 50-character chunks sharing an id when longer."""
        raw = text.encode("ascii", "replace")
        if len(raw) <= STATUSTEXT_CHUNK:
            self.send(mav.MAVLink_statustext_message(severity, raw, 0, 0), link=link)
            return
        self._statustext_id = self._statustext_id % 65535 + 1
        chunks = [raw[i:i + STATUSTEXT_CHUNK] for i in range(0, len(raw), STATUSTEXT_CHUNK)]
        for seq, chunk in enumerate(chunks):
            self.send(mav.MAVLink_statustext_message(severity, chunk, self._statustext_id,
                                                     seq), link=link)

    def _flush_downlinks(self) -> None:
        now = self.sim.time_s
        for link in self.links:
            for data in link.downlink.pop_due(now):
                link.connection.send(data)
            link.connection.flush()

    # ------------------------------------------------------------------- loop
    def read_links(self) -> None:
        """Read every link once, queueing what arrived through the uplink models."""
        for link in self.links:
            for chunk in link.connection.recv():
                self.receive_bytes(link, chunk)

    def service(self) -> None:
        """One pass: read every link, handle due messages, send due streams and packets."""
        self.read_links()
        self.ctx.initialising = initialising(self.sim)
        # The vehicle disarms itself after a landing (LAND_DISARMDELAY).
        self.ctx.armed = self.sim.armed
        self.ctx.on_ground = self.sim.on_ground
        now = self.sim.time_s
        for link in list(self.links):
            for msg in link.uplink.pop_due(now):
                self._dispatch(link, msg)
        self._service_upload()
        self._announce_mode_changes()
        self._send_streams()
        self._flush_downlinks()
        closed = [link for link in self.links if link.connection.closed]
        for link in closed:
            self.links.remove(link)
            if self._upload is not None and self._upload.link is link:
                self._upload = None

    def _service_upload(self) -> None:
        """Re-request or time out a mission upload in progress (`MissionProtocol`)."""

    def _announce_mode_changes(self) -> None:
        """Mode changes the vehicle made itself, then ArduPlane's own EKF and mission
        STATUSTEXTs (`sitl.mavlink_announcements`); after any mode change, commanded or
        not, a HEARTBEAT to every link at once, as ArduPlane's `Plane::set_mode` queues
        one (`gcs().send_message(MSG_HEARTBEAT)`) behind the COMMAND_ACK it has already
        sent. The 1 Hz heartbeat keeps its own schedule."""
        for text in self.announcer.due(self.sim):
            self.statustext(mav.MAV_SEVERITY_INFO, text)
        changes = self.sim.mode_changes
        fresh = changes[self._mode_changes_seen:]
        for change in fresh:
            if change.reason != "command":
                self.statustext(mav.MAV_SEVERITY_INFO, f"Mode {change.new.name} "
                                f"({change.reason})")
        self._mode_changes_seen = len(changes)
        if fresh:
            heartbeat = self._build(mav.MAVLINK_MSG_ID_HEARTBEAT)
            if heartbeat is not None:
                self.send(heartbeat)

    def _build(self, msg_id: int) -> mav.MAVLink_message | None:
        builder = telemetry.BUILDERS.get(msg_id)
        if builder is None:
            return None
        try:
            return builder(self.ctx)
        except (ValueError, OverflowError):
            # A state the message cannot carry (e.g. non-finite while a model diverges):
            # skip this sample rather than stop the link.
            return None

    def _send_streams(self) -> None:
        now = self.sim.time_s
        half_period = 0.5 * self.sim.control_period_s
        if now - self._last_heartbeat_s >= 1.0 - half_period:
            self._last_heartbeat_s = now
            heartbeat = self._build(mav.MAVLINK_MSG_ID_HEARTBEAT)
            if heartbeat is not None:
                self.send(heartbeat)
        for index, schedule in enumerate(self.schedules):
            targets = [link for link in self.links if link.endpoint_index == index]
            if not targets:
                continue
            for msg_id in (*telemetry.STREAMED, *schedule.interval_s):
                # A stream not yet due is skipped before its interval is looked up (a send
                # sets its next due time, so only streams due or never sent reach it).
                due = schedule.next_due_s.get(msg_id, -math.inf)
                if now < due - 1e-9 or msg_id == mav.MAVLINK_MSG_ID_HEARTBEAT:
                    continue
                interval = self._interval_s(index, msg_id)
                if interval is None:
                    continue
                # Due times advance by the interval, not from the send instant, so a rate
                # that is no divisor of the control rate is still kept on average.
                due += interval
                schedule.next_due_s[msg_id] = due if due > now - half_period else now + interval
                msg = self._build(msg_id)
                if msg is not None:
                    for link in targets:
                        self.send(msg, link=link)

    def _interval_s(self, endpoint_index: int, msg_id: int) -> float | None:
        """Seconds between two sends of `msg_id` on the endpoint; None = not sent."""
        override = self.schedules[endpoint_index].interval_s.get(msg_id)
        if override is not None:
            return None if override < 0.0 else override
        group = telemetry.STREAMED.get(msg_id)
        if group is None:
            return None
        rate = self.params.stream_rate_hz(endpoint_index, group)
        return 1.0 / rate if rate > 0.0 else None

    # --------------------------------------------------------------- dispatch
    def _for_us(self, msg: Any) -> bool:
        """False (counted) when a targeted message names another system or component."""
        system = getattr(msg, "target_system", None)
        if system is not None and system not in (0, self.system_id):
            self.counters["mavlink_rejected_wrong_target"] += 1
            return False
        component = getattr(msg, "target_component", None)
        if component is not None and component not in (0, self.component_id):
            self.counters["mavlink_rejected_wrong_target"] += 1
            return False
        return True

    def _dispatch(self, link: GcsLink, msg: Any) -> None:
        self.counters["mavlink_messages_received"] += 1
        if isinstance(msg, mav.MAVLink_unknown):
            self.counters["mavlink_rejected_unknown_message"] += 1
            return
        kind = msg.get_type()
        handler = self._HANDLERS.get(kind)
        if handler is None:
            if kind not in ("HEARTBEAT", "MISSION_ACK", "SYSTEM_TIME", "STATUSTEXT"):
                self.counters["mavlink_ignored_unhandled"] += 1
            return
        if not self._for_us(msg):
            return
        try:
            handler(self, link, msg)
        except Exception as exc:  # the loop keeps flying whatever a handler met
            self._after_ack.clear()
            self.counters["mavlink_rejected_handler_error"] += 1
            self.statustext(mav.MAV_SEVERITY_ERROR, f"{kind} failed: {exc}", link)

