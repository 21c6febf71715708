"""The SITL aircraft's MAVLink layer: ArduPlane's streams and protocols over a `Simulation`.

`MavlinkVehicle` is the autopilot component (system `system_id`, component 1) as a ground
station sees it. It never touches the aircraft directly: it reads `Simulation` state for the
streams and calls the Simulation's commands (`set_mode`, `set_attitude_target`,
`set_mission`, `params.set` ...), which refuse bad requests with a ValueError the layer turns
into the COMMAND_ACK / MISSION_ACK / PARAM_VALUE + STATUSTEXT answer ArduPlane gives.

Links: every connection of every ``--mavlink`` endpoint is a `GcsLink` with its own parser
(pymavlink's generated `MAVLink.parse_buffer`, robust mode), its own packers (MAVLink
sequence numbers per link and component) and two `sitl.link_model.DelayLine`s -- uplink
messages and downlink packets -- configured from the endpoint URL (`?delay=&loss=`), so
delay and loss act per message on the simulation clock. Replies go to the link a request
came on; PARAM_VALUE after a set, STATUSTEXT and streams go to every link. Stream rates
(SRn_* parameters, REQUEST_DATA_STREAM, SET_MESSAGE_INTERVAL) are per endpoint n.

`service()` is the whole loop body: accept, read, parse, deliver due uplink messages, run
the mission-upload retries, send due streams, deliver due downlink packets. The attachment
`MavlinkServer` calls it from a simulation step hook; tests may call `receive_bytes` and
`service` on in-memory `LoopbackConnection`s.

Other components of the same system (the cameras, MAV_COMP_ID_CAMERA = 100 / 101) send
through `send(msg, compid)` or, already packed, `send_packed(packets)`, which pushes one
video frame's packets as one group through each link's delay model.

Protocol timeouts (mission upload re-requests) run on the wall clock: they are about the
ground station's responsiveness, which does not speed up with ``--speedup``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl import mavlink_telemetry as telemetry
from sitl.autopilot import rudder_fraction_from_yaw
from sitl.connection import Connection
from sitl.link_figures import SetpointArrivals, link_report
from sitl.link_model import DelayLine, LinkConfig
from sitl.lockstep import Lockstep
from sitl.mavlink_mission import (
    MAX_MISSION_ITEMS,
    MissionItemError,
    WireItem,
    home_wire_item,
    item_from_wire,
    wire_from_item,
)
from sitl.mavlink_params import DATA_STREAM_GROUPS, VehicleParameters
from sitl.mavlink_transport import (
    Endpoint,
    EndpointUrl,
    LoopbackConnection,
    parse_endpoint_url,
)
from sitl.mission import DoJump, Mission, MissionItem, NavLoiterUnlimited
from sitl.modes import FlightMode, attitude_target_axes
from sitl.simulation import Simulation
from vision.frames import euler_from_quaternion
from vision.geodesy import GeodeticOrigin, ned_from_geodetic
from wireformat.signing import (
    ARDUPILOT_UNSIGNED_ALLOWED,
    SigningCounters,
    accept_message_ids,
    install_signing,
    is_disable_key,
    remove_signing,
    signing_key_of,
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

# ATTITUDE_TARGET_TYPEMASK bits: set = "ignore this input".
_IGNORE_THROTTLE = 64

_FTP_OPCODE_NAK = 129
_FTP_OPCODE_OPEN_FILE_RO = 4
_FTP_ERR_FILE_NOT_FOUND = 10
_FTP_ERR_UNKNOWN_COMMAND = 7


@dataclass
class StreamSchedule:
    """Per-endpoint overrides of the stream rates and when each message last went out."""

    interval_s: dict[int, float] = field(default_factory=dict)  # -1 = disabled
    next_due_s: dict[int, float] = field(default_factory=dict)


class GcsLink:
    """One ground station connection: parser, packers and the link model both ways."""

    def __init__(self, link_id: int, endpoint_index: int, connection: Connection,
                 config: LinkConfig, system_id: int, signing_key: bytes | None = None,
                 signing_counters: SigningCounters | None = None) -> None:
        self.link_id = link_id
        self.endpoint_index = endpoint_index
        self.connection = connection
        self.system_id = system_id
        self.signing_key = signing_key
        self.signing_counters = signing_counters if signing_counters is not None else \
            SigningCounters()
        self._packers: dict[int, mav.MAVLink] = {}
        self.parser = self.new_parser()
        self.uplink: DelayLine[Any] = DelayLine(
            dataclasses.replace(config, seed=config.seed * 1000 + 2 * link_id))
        self.downlink: DelayLine[bytes] = DelayLine(
            dataclasses.replace(config, seed=config.seed * 1000 + 2 * link_id + 1))

    def send_now(self, data: bytes) -> None:
        """Send `data` at once, past the downlink model (the lockstep's own requests)."""
        self.connection.send(data)
        self.connection.flush()

    def fileno(self) -> int | None:
        return self.connection.fileno()

    def new_parser(self) -> mav.MAVLink:
        """A fresh robust parser of this link, verifying signatures when a key is set."""
        parser = mav.MAVLink(None, srcSystem=self.system_id, srcComponent=1)
        parser.robust_parsing = True
        self._secure(parser)
        return parser

    def _secure(self, obj: mav.MAVLink) -> None:
        if self.signing_key is not None:
            # As ArduPilot: everything signed but the radios' own RADIO_STATUS / RADIO.
            install_signing(obj, self.signing_key, self.link_id % 256,
                            accept_unsigned=accept_message_ids(ARDUPILOT_UNSIGNED_ALLOWED),
                            counters=self.signing_counters)

    def set_signing_key(self, key: bytes | None, initial_timestamp: int = 0) -> None:
        """Sign and verify with `key` from now on, never signing with a timestamp below
        `initial_timestamp` (None: signing off, accept everything)."""
        self.signing_key = key
        for obj in (self.parser, *self._packers.values()):
            if key is None:
                remove_signing(obj)
            else:
                self._secure(obj)
                obj.signing.timestamp = initial_timestamp

    def pack(self, msg: mav.MAVLink_message, compid: int) -> bytes:
        packer = self._packers.get(compid)
        if packer is None:
            packer = mav.MAVLink(None, srcSystem=self.system_id, srcComponent=compid)
            self._secure(packer)
            self._packers[compid] = packer
        data = bytes(msg.pack(packer))
        packer.seq = (packer.seq + 1) % 256
        return data


@dataclass
class _Upload:
    """A mission upload in progress (the vehicle drives it with MISSION_REQUEST_INT)."""

    link: GcsLink
    peer: tuple[int, int]
    count: int
    items: list[WireItem] = field(default_factory=list)
    requested_wall_s: float = 0.0
    started_wall_s: float = 0.0
    last_progress_wall_s: float = 0.0
    retries: int = 0


class MavlinkVehicle:
    """ArduPlane's MAVLink behaviour over one `Simulation`; see the module docstring."""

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
        self.ctx = telemetry.TelemetryContext(sim, origin, boot)
        self.counters: dict[str, int] = dict.fromkeys(COUNTERS, 0)
        self.links: list[GcsLink] = []
        self.lockstep: Lockstep | None = None
        self.schedules = [StreamSchedule() for _ in endpoint_links]
        self.wire_items: list[WireItem] = [wire_from_item(i, origin) for i in sim.mission.items]
        self.ctx.mission_count = len(self.wire_items)
        self._next_link_id = 0
        self._upload: _Upload | None = None
        self._last_heartbeat_s = -math.inf
        self._mode_changes_seen = len(sim.mode_changes)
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

    def _announce_mode_changes(self) -> None:
        changes = self.sim.mode_changes
        for change in changes[self._mode_changes_seen:]:
            if change.reason != "command":
                self.statustext(mav.MAV_SEVERITY_INFO, f"Mode {change.new.name} "
                                f"({change.reason})")
        self._mode_changes_seen = len(changes)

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
                interval = self._interval_s(index, msg_id)
                if interval is None or msg_id == mav.MAVLINK_MSG_ID_HEARTBEAT:
                    continue
                due = schedule.next_due_s.get(msg_id, -math.inf)
                if now < due - 1e-9:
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

    # ------------------------------------------------------------- parameters
    def _param_value(self, name: str) -> mav.MAVLink_message:
        value = self.params.get(name)
        index = self.params.index_of(name)
        assert value is not None and index is not None
        return mav.MAVLink_param_value_message(name.encode(), value, mav.MAV_PARAM_TYPE_REAL32,
                                               len(self.params), index)

    def _on_param_request_list(self, link: GcsLink, msg: Any) -> None:
        for name in self.params.names:
            self.send(self._param_value(name), link=link)

    def _on_param_request_read(self, link: GcsLink, msg: Any) -> None:
        name = (self.params.name_at(msg.param_index) if msg.param_index >= 0
                else _param_name(msg.param_id))
        if name is None or self.params.get(name) is None:
            self.counters["mavlink_rejected_param"] += 1
            return
        self.send(self._param_value(name), link=link)

    def _on_param_set(self, link: GcsLink, msg: Any) -> None:
        name = _param_name(msg.param_id)
        value = float(msg.param_value)
        reason = self.params.check(name, value)
        if reason is not None:
            self.counters["mavlink_rejected_param"] += 1
            self.statustext(mav.MAV_SEVERITY_WARNING, f"Param refused: {reason}", link)
            if self.params.get(name) is not None:
                self.send(self._param_value(name), link=link)
            return
        self.params.set(name, value)
        self.send(self._param_value(name))

    # ---------------------------------------------------------------- mission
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
        self._upload = _Upload(link, peer, count, requested_wall_s=wall, started_wall_s=wall,
                               last_progress_wall_s=wall)
        self._request_item(self._upload)

    def _request_item(self, upload: _Upload) -> None:
        seq = len(upload.items)
        upload.requested_wall_s = self._monotonic()
        self.send(mav.MAVLink_mission_request_int_message(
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
                item_from_wire(wire, self.origin)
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
            mission = Mission(tuple(item_from_wire(w, self.origin) for w in items),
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

    # --------------------------------------------------------------- commands
    def _ack(self, link: GcsLink, msg: Any, command: int, result: int) -> None:
        if result != mav.MAV_RESULT_ACCEPTED:
            self.counters["mavlink_rejected_command"] += 1
        self.send(mav.MAVLink_command_ack_message(command, result, 0, 0, msg.get_srcSystem(),
                                                  msg.get_srcComponent()), link=link)
        # Requested messages follow their ACK, as ArduPilot queues them.
        for reply, target in self._after_ack:
            self.send(reply, link=target)
        self._after_ack.clear()

    def _on_command_long(self, link: GcsLink, msg: Any) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                  msg.param7)
        result = self._command(link, int(msg.command), params, None)
        self._ack(link, msg, int(msg.command), result)

    def _on_command_int(self, link: GcsLink, msg: Any) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x / 1e7, msg.y / 1e7,
                  msg.z)
        result = self._command(link, int(msg.command), params, int(msg.frame))
        self._ack(link, msg, int(msg.command), result)

    def _command(self, link: GcsLink, command: int, p: tuple[float, ...],
                 frame: int | None) -> int:
        """Run one MAV_CMD; returns its MAV_RESULT."""
        handler = self._COMMANDS.get(command)
        if handler is None:
            return int(mav.MAV_RESULT_UNSUPPORTED)
        return handler(self, link, p, frame)

    def _cmd_arm_disarm(self, link: GcsLink, p: tuple[float, ...], frame: int | None) -> int:
        if p[0] == 1.0:
            self.ctx.armed = True
            return int(mav.MAV_RESULT_ACCEPTED)
        if p[0] != 0.0:
            return int(mav.MAV_RESULT_DENIED)
        if p[1] != FORCE_DISARM_MAGIC:
            self.statustext(mav.MAV_SEVERITY_WARNING, "Disarm refused: flying (force with "
                            "param2 = 21196)", link)
            return int(mav.MAV_RESULT_FAILED)
        self.ctx.armed = False
        self.statustext(mav.MAV_SEVERITY_WARNING, "Disarmed in flight: the SITL has no engine "
                        "cut, the autopilot keeps flying", link)
        return int(mav.MAV_RESULT_ACCEPTED)

    def _set_mode(self, link: GcsLink, base_mode: float, custom_mode: float) -> int:
        if not int(base_mode) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            self.statustext(mav.MAV_SEVERITY_WARNING, "Mode change needs a custom mode", link)
            return int(mav.MAV_RESULT_UNSUPPORTED)
        if not (math.isfinite(custom_mode) and custom_mode == int(custom_mode)):
            return int(mav.MAV_RESULT_DENIED)
        try:
            self.sim.set_mode(int(custom_mode))
        except ValueError as exc:
            self.statustext(mav.MAV_SEVERITY_WARNING, f"Mode refused: {exc}", link)
            return int(mav.MAV_RESULT_FAILED)
        return int(mav.MAV_RESULT_ACCEPTED)

    def _cmd_do_set_mode(self, link: GcsLink, p: tuple[float, ...], frame: int | None) -> int:
        return self._set_mode(link, p[0], p[1])

    def _on_set_mode(self, link: GcsLink, msg: Any) -> None:
        result = self._set_mode(link, float(msg.base_mode), float(msg.custom_mode))
        # ArduPilot acknowledges SET_MODE with the message id in COMMAND_ACK.command.
        self._ack(link, msg, mav.MAVLINK_MSG_ID_SET_MODE, result)

    def _cmd_request_message(self, link: GcsLink, p: tuple[float, ...],
                             frame: int | None) -> int:
        msg_id = p[0]
        if not (math.isfinite(msg_id) and msg_id == int(msg_id)):
            return int(mav.MAV_RESULT_DENIED)
        msg = self._build(int(msg_id))
        if msg is None:
            return int(mav.MAV_RESULT_FAILED)
        self._after_ack.append((msg, link))
        return int(mav.MAV_RESULT_ACCEPTED)

    def _cmd_request_autopilot_version(self, link: GcsLink, p: tuple[float, ...],
                                       frame: int | None) -> int:
        return self._cmd_request_message(
            link, (float(mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION), *p[1:]), frame)

    def _cmd_get_home_position(self, link: GcsLink, p: tuple[float, ...],
                               frame: int | None) -> int:
        return self._cmd_request_message(
            link, (float(mav.MAVLINK_MSG_ID_HOME_POSITION), *p[1:]), frame)

    def _cmd_set_message_interval(self, link: GcsLink, p: tuple[float, ...],
                                  frame: int | None) -> int:
        msg_id, interval_us = p[0], p[1]
        if not (math.isfinite(msg_id) and msg_id == int(msg_id) and math.isfinite(interval_us)):
            return int(mav.MAV_RESULT_DENIED)
        if int(msg_id) not in telemetry.BUILDERS:
            return int(mav.MAV_RESULT_FAILED)
        schedule = self.schedules[link.endpoint_index]
        schedule.next_due_s.pop(int(msg_id), None)
        if interval_us == 0.0:
            schedule.interval_s.pop(int(msg_id), None)
        elif interval_us < 0.0:
            schedule.interval_s[int(msg_id)] = -1.0
        else:
            # Faster than the control loop cannot be honoured: ArduPilot caps the same way.
            schedule.interval_s[int(msg_id)] = max(interval_us * 1e-6,
                                                   self.sim.control_period_s)
        return int(mav.MAV_RESULT_ACCEPTED)

    def _cmd_get_message_interval(self, link: GcsLink, p: tuple[float, ...],
                                  frame: int | None) -> int:
        msg_id = p[0]
        if not (math.isfinite(msg_id) and msg_id == int(msg_id)):
            return int(mav.MAV_RESULT_DENIED)
        interval = self._interval_s(link.endpoint_index, int(msg_id))
        if int(msg_id) == mav.MAVLINK_MSG_ID_HEARTBEAT:
            interval = 1.0
        interval_us = -1 if interval is None else round(interval * 1e6)
        self._after_ack.append((mav.MAVLink_message_interval_message(int(msg_id), interval_us),
                                link))
        return int(mav.MAV_RESULT_ACCEPTED)

    def _cmd_change_speed(self, link: GcsLink, p: tuple[float, ...], frame: int | None) -> int:
        speed_type, speed = p[0], p[1]
        if speed_type != 0.0:
            self.statustext(mav.MAV_SEVERITY_WARNING, "Only airspeed (type 0) can be set", link)
            return int(mav.MAV_RESULT_DENIED)
        if speed in (-1.0, -2.0):
            return int(mav.MAV_RESULT_ACCEPTED)
        try:
            self.sim.set_cruise_airspeed(speed)
        except ValueError as exc:
            self.statustext(mav.MAV_SEVERITY_WARNING, f"Speed refused: {exc}", link)
            return int(mav.MAV_RESULT_DENIED)
        return int(mav.MAV_RESULT_ACCEPTED)

    def _cmd_reposition(self, link: GcsLink, p: tuple[float, ...], frame: int | None) -> int:
        flags, lat_deg, lon_deg, alt = p[1], p[4], p[5], p[6]
        change_mode = math.isfinite(flags) and int(flags) & mav.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
        if not change_mode and self.sim.mode != FlightMode.GUIDED:
            return int(mav.MAV_RESULT_FAILED)
        if not (math.isfinite(lat_deg) and math.isfinite(lon_deg)
                and abs(lat_deg) <= 90.0 and abs(lon_deg) <= 180.0):
            return int(mav.MAV_RESULT_DENIED)
        north, east, _ = ned_from_geodetic(self.origin, math.radians(lat_deg),
                                           math.radians(lon_deg), self.origin.alt_m)
        if not math.isfinite(alt):
            altitude = self.sim.position.altitude_m
        elif frame in (mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_INT):
            altitude = alt - self.origin.alt_m
        else:
            altitude = alt
        if math.hypot(north, east) > 100_000.0:
            return int(mav.MAV_RESULT_DENIED)
        try:
            self.sim.set_guided_point(north, east, altitude)
        except ValueError as exc:
            self.statustext(mav.MAV_SEVERITY_WARNING, f"Reposition refused: {exc}", link)
            return int(mav.MAV_RESULT_DENIED)
        return int(mav.MAV_RESULT_ACCEPTED)

    def _cmd_set_mission_current(self, link: GcsLink, p: tuple[float, ...],
                                 frame: int | None) -> int:
        seq = p[0]
        if not (math.isfinite(seq) and seq == int(seq)):
            return int(mav.MAV_RESULT_DENIED)
        reason = self._set_current_seq(int(seq))
        if reason is not None:
            self.statustext(mav.MAV_SEVERITY_WARNING, f"Set current refused: {reason}", link)
            return int(mav.MAV_RESULT_DENIED)
        return int(mav.MAV_RESULT_ACCEPTED)

    def _cmd_mission_start(self, link: GcsLink, p: tuple[float, ...], frame: int | None) -> int:
        if not self.wire_items:
            return int(mav.MAV_RESULT_FAILED)
        self.sim.set_mode(FlightMode.AUTO)
        return int(mav.MAV_RESULT_ACCEPTED)

    def _cmd_rtl(self, link: GcsLink, p: tuple[float, ...], frame: int | None) -> int:
        self.sim.set_mode(FlightMode.RTL)
        return int(mav.MAV_RESULT_ACCEPTED)

    # --------------------------------------------------------- other messages
    def _on_request_data_stream(self, link: GcsLink, msg: Any) -> None:
        groups = DATA_STREAM_GROUPS.get(int(msg.req_stream_id))
        if groups is None:
            self.counters["mavlink_ignored_unhandled"] += 1
            return
        rate = float(msg.req_message_rate) if msg.start_stop else 0.0
        for group in groups:
            self.params.set_stream_rate_hz(link.endpoint_index, group, rate)

    def _on_set_attitude_target(self, link: GcsLink, msg: Any) -> None:
        """ArduPlane's handling: GUIDED only; which of q's roll, pitch and yaw count is
        `attitude_target_axes` (71: all three, yaw a direct rudder demand; 196: roll and
        pitch, the rudder stays the autopilot's); thrust only when bit 64 is clear. The
        Simulation clamps to ROLL_LIMIT_DEG / PTCH_LIM_* and times out."""
        if self.sim.mode != FlightMode.GUIDED:
            self.counters["mavlink_ignored_attitude_target_not_guided"] += 1
            return
        mask = int(msg.type_mask)
        uses = attitude_target_axes(mask)
        if not (uses.roll and uses.pitch):
            self.counters["mavlink_ignored_unhandled"] += 1
            return
        q = [float(v) for v in msg.q]
        norm = math.sqrt(sum(v * v for v in q)) if all(math.isfinite(v) for v in q) else math.nan
        if not (math.isfinite(norm) and abs(norm - 1.0) <= QUATERNION_NORM_TOLERANCE):
            self.counters["mavlink_rejected_attitude_target"] += 1
            self.statustext(mav.MAV_SEVERITY_WARNING,
                            f"Attitude refused: |q|={norm:.3g} not unit quaternion",
                            link)
            return
        thrust: float | None = None
        if not mask & _IGNORE_THROTTLE:
            thrust = float(msg.thrust)
            if not (math.isfinite(thrust) and 0.0 <= thrust <= 1.0):
                self.counters["mavlink_rejected_attitude_target"] += 1
                self.statustext(mav.MAV_SEVERITY_WARNING,
                                f"Attitude refused: thrust {thrust:.3g} not in [0, 1]",
                                link)
                return
        roll, pitch, yaw = euler_from_quaternion(np.array(q) / norm)
        self.sim.set_attitude_target(roll, pitch, thrust,
                                     rudder_fraction_from_yaw(yaw) if uses.yaw else None)
        self.setpoints.record(self.sim.time_s, int(msg.time_boot_ms))

    def _on_timesync(self, link: GcsLink, msg: Any) -> None:
        if msg.tc1 != 0:
            return  # a reply to someone else's request
        self.send(mav.MAVLink_timesync_message(round(self.sim.time_s * 1e9), msg.ts1),
                  link=link)

    def _on_file_transfer_protocol(self, link: GcsLink, msg: Any) -> None:
        """MAVFTP is not offered: NAK every request (FileNotFound for opens), so MAVProxy
        falls back to the parameter protocol at once."""
        if msg.target_system not in (0, self.system_id):
            return
        payload = bytes(msg.payload)
        if len(payload) < 12:
            self.counters["mavlink_ignored_unhandled"] += 1
            return
        seq = int.from_bytes(payload[0:2], "little")
        session, opcode = payload[2], payload[3]
        error = (_FTP_ERR_FILE_NOT_FOUND if opcode == _FTP_OPCODE_OPEN_FILE_RO
                 else _FTP_ERR_UNKNOWN_COMMAND)
        reply = bytearray(251)
        reply[0:2] = ((seq + 1) % 65536).to_bytes(2, "little")
        reply[2] = session
        reply[3] = _FTP_OPCODE_NAK
        reply[4] = 1
        reply[5] = opcode
        reply[12] = error
        self.send(mav.MAVLink_file_transfer_protocol_message(
            0, msg.get_srcSystem(), msg.get_srcComponent(), list(reply)), link=link)

    _HANDLERS: ClassVar[dict[str, Callable[[MavlinkVehicle, GcsLink, Any], None]]] = {
        "PARAM_REQUEST_LIST": _on_param_request_list,
        "PARAM_REQUEST_READ": _on_param_request_read,
        "PARAM_SET": _on_param_set,
        "MISSION_REQUEST_LIST": _on_mission_request_list,
        "MISSION_REQUEST_INT": _on_mission_request,
        "MISSION_REQUEST": _on_mission_request,
        "MISSION_COUNT": _on_mission_count,
        "MISSION_ITEM_INT": _on_mission_item,
        "MISSION_ITEM": _on_mission_item,
        "MISSION_CLEAR_ALL": _on_mission_clear_all,
        "MISSION_SET_CURRENT": _on_mission_set_current,
        "COMMAND_LONG": _on_command_long,
        "COMMAND_INT": _on_command_int,
        "SET_MODE": _on_set_mode,
        "REQUEST_DATA_STREAM": _on_request_data_stream,
        "SET_ATTITUDE_TARGET": _on_set_attitude_target,
        "TIMESYNC": _on_timesync,
        "FILE_TRANSFER_PROTOCOL": _on_file_transfer_protocol,
        "SETUP_SIGNING": _on_setup_signing,
    }

    _COMMANDS: ClassVar[dict[int, Callable[
        [MavlinkVehicle, GcsLink, tuple[float, ...], int | None], int]]] = {
        mav.MAV_CMD_COMPONENT_ARM_DISARM: _cmd_arm_disarm,
        mav.MAV_CMD_DO_SET_MODE: _cmd_do_set_mode,
        mav.MAV_CMD_REQUEST_MESSAGE: _cmd_request_message,
        mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: _cmd_request_autopilot_version,
        mav.MAV_CMD_GET_HOME_POSITION: _cmd_get_home_position,
        mav.MAV_CMD_SET_MESSAGE_INTERVAL: _cmd_set_message_interval,
        mav.MAV_CMD_GET_MESSAGE_INTERVAL: _cmd_get_message_interval,
        mav.MAV_CMD_DO_CHANGE_SPEED: _cmd_change_speed,
        mav.MAV_CMD_DO_REPOSITION: _cmd_reposition,
        mav.MAV_CMD_DO_SET_MISSION_CURRENT: _cmd_set_mission_current,
        mav.MAV_CMD_MISSION_START: _cmd_mission_start,
        mav.MAV_CMD_NAV_RETURN_TO_LAUNCH: _cmd_rtl,
    }


def _param_name(raw: object) -> str:
    text = raw.decode("ascii", "replace") if isinstance(raw, bytes) else str(raw)
    return text.split("\0", 1)[0]


class MavlinkServer:
    """The `sitl run` attachment: opens the ``--mavlink`` endpoints and services the
    `MavlinkVehicle` after every simulation step."""

    def __init__(self, urls: Iterable[str | EndpointUrl], system_id: int = 1,
                 origin: GeodeticOrigin = DEFAULT_ORIGIN,
                 signing_key: bytes | None = None, lockstep: Lockstep | None = None) -> None:
        self.urls = [u if isinstance(u, EndpointUrl) else parse_endpoint_url(u) for u in urls]
        if not self.urls:
            raise ValueError("MavlinkServer needs at least one endpoint URL")
        self.system_id = system_id
        self.origin = origin
        self.endpoints: list[Endpoint] = []
        self.vehicle: MavlinkVehicle | None = None
        self.signing_key = signing_key
        self.lockstep = lockstep

    def start(self, sim: Simulation) -> None:
        self.vehicle = MavlinkVehicle(sim, system_id=self.system_id, origin=self.origin,
                                      endpoint_links=[u.link for u in self.urls],
                                      signing_key=self.signing_key)
        self.vehicle.lockstep = self.lockstep
        try:
            self.endpoints = [Endpoint(url) for url in self.urls]
        except OSError as exc:
            self.close()
            raise ValueError(f"cannot open MAVLink endpoint: {exc}") from None
        sim.add_step_hook(self._on_step)

    def _on_step(self, time_s: float, state: object) -> None:
        vehicle = self.vehicle
        if vehicle is None:
            return
        for index, endpoint in enumerate(self.endpoints):
            for connection in endpoint.accept():
                vehicle.add_connection(connection, index)
        vehicle.service()
        if self.lockstep is not None:
            self.lockstep.end_step(time_s, vehicle.links, vehicle.read_links)

    def close(self) -> None:
        for endpoint in self.endpoints:
            endpoint.close()
        if self.vehicle is not None:
            for link in self.vehicle.links:
                link.connection.close()
        self.endpoints = []

    def stop(self, sim: Simulation) -> None:
        if self.vehicle is not None:
            extras = getattr(sim, "report_extras", None)
            if isinstance(extras, dict):
                extras.update(self.vehicle.counters)
                extras.update(self.vehicle.signing_report())
                extras.update(self.vehicle.setpoints.report())
                extras.update(link_report(self.vehicle.links_seen))
                if self.lockstep is not None:
                    extras.update(self.lockstep.counters.as_report())
        self.close()


def mavlink_attachments(sim: Simulation, options: Any) -> list[MavlinkServer]:
    """An attachment factory serving the MAVLink layer alone: one MavlinkServer for all
    ``--mavlink`` URLs. (`sitl run` uses `sitl.sensor_streams.vehicle_attachments`, which
    builds the same server with the scenario's telemetry delay, then the sensors.)"""
    urls = tuple(getattr(options, "mavlink", ()))
    if not urls:
        return []
    return [MavlinkServer(urls, system_id=int(getattr(options, "sysid", 1)),
                          signing_key=signing_key_of(options))]


__all__ = [
    "COUNTERS",
    "DEFAULT_ORIGIN",
    "GcsLink",
    "LoopbackConnection",
    "MavlinkServer",
    "MavlinkVehicle",
    "mavlink_attachments",
]
