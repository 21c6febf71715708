"""The ground station's MAVLink link: one transport, any number of vehicles by system id.

`LinkManager` is an async context manager. Entering it opens the transport (`gcs.transport`)
and starts its named background tasks in one `asyncio.TaskGroup`; leaving it cancels them and
closes the transport and the tlog. The tasks:

* ``link:reader``     -- bytes -> `gcs.codec` -> per-vehicle dispatch and tlog; re-opens a
  tcp/serial transport after it closed, with jittered exponential backoff;
* ``link:heartbeat``  -- our HEARTBEAT (MAV_TYPE_GCS) every `heartbeat_period_s`;
* ``link:supervisor`` -- link loss: a vehicle silent for `link_timeout_s` is LINK_LOST; when
  every vehicle of a tcp/serial link is lost the transport is closed, so the reader reconnects;
* ``link:timesync``   -- TIMESYNC exchanges with every live vehicle (`gcs.timesync`);
* ``link:tlog``       -- flushes the tlog once a second;
* ``streams:<sysid>`` -- (short-lived) MAV_CMD_SET_MESSAGE_INTERVAL for the configured message
  rates, when a vehicle is found and again whenever it may have forgotten them: back after a
  loss, heard again on a re-opened tcp/serial transport, or rebooted.

Liveness counts ANY message of a vehicle (any component), not only its HEARTBEAT. Every
system id has its own `VehicleLink` (telemetry, subscriptions, clock map, counters): the states
of two vehicles are never mixed. Messages with our own system id (echoes), other ground
stations (HEARTBEAT type GCS), system ids outside `allowed_system_ids` and vehicles beyond
`max_vehicles` are dropped and counted; garbage bytes are counted by the codec.

Peer locking (UDP links): each system id is locked to the address of its first HEARTBEAT (or to
`LinkConfig.peer_address`); frames claiming that system id from any other address are dropped
before they touch liveness, telemetry or the clock, counted in `LinkCounters.peer_refused` and
reported as PEER_REFUSED once per source (then at most every `WARNING_PERIOD_S` with the count).
Replies go to the locked address only. A vehicle lost for `link_timeout_s` may re-lock from a new
address with a HEARTBEAT (a restarted process gets a new port), reported as PEER_CHANGED;
never with a configured `peer_address`. `follow_sender` turns locking off (opt-in).
Warning log lines are rate-limited per kind and vehicle (`WarningGate`); the events themselves
all reach subscribers. No background
task lets an exception escape: an unexpected one is counted and reported as a TASK_ERROR event
and the loop goes on.

Per-vehicle protocols (`VehicleLink`): `command_long` (COMMAND_ACK, retries),
`request_message_rates`, `read_parameters` (PARAM_REQUEST_READ with retries),
`read_attitude_limits`, `set_mode` (MAV_CMD_DO_SET_MODE, confirmed by the HEARTBEAT's
custom_mode, retried), `send_attitude_target` (SET_ATTITUDE_TARGET, type_mask 71),
`upload_mission` (MISSION_COUNT / MISSION_REQUEST_INT / MISSION_ITEM_INT / MISSION_ACK),
`download_mission`. docs/gcs-link.md is the guide.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import random
import time
from collections import deque
from collections.abc import Callable, Coroutine, Iterable, Mapping
from dataclasses import dataclass
from types import MappingProxyType, TracebackType
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.codec import MavlinkCodec, MAVLinkMessage, raw_packet
from gcs.link_types import (
    ATTITUDE_ONLY_TYPE_MASK,
    DEFAULT_MESSAGE_RATES_HZ,
    FAST_TIMESYNC_ROUNDS,
    LIMIT_PARAMETERS,
    LOCAL_BACKOFF_MAX_S,
    MAX_PENDING_TIMESYNC,
    PLANE_MODES,
    AttitudeLimits,
    EventSubscription,
    LinkConfig,
    LinkError,
    LinkEvent,
    LinkEventKind,
    LinkTimeout,
    Subscription,
    WarningGate,
    answers_locally,
    backoff_delay_s,
    parse_peer_address,
)
from gcs.tlog import TlogWriter
from gcs.transport import (
    Address,
    Transport,
    TransportClosed,
    UdpTransport,
    make_transport,
)
from gcs.vehicle_link import VehicleCounters, VehicleLink, result_name
from wireformat.mission_item import MissionItemInt

# The link's vocabulary lives in gcs.link_types and one vehicle in gcs.vehicle_link; the
# names are importable from here too, where the rest of the daemon has always found them.
__all__ = ["ATTITUDE_ONLY_TYPE_MASK", "DEFAULT_MESSAGE_RATES_HZ", "LIMIT_PARAMETERS",
           "PLANE_MODES", "AttitudeLimits", "EventSubscription", "LinkConfig", "LinkCounters",
           "LinkError", "LinkEvent", "LinkEventKind", "LinkManager", "LinkTimeout",
           "MissionItemInt", "Subscription", "VehicleCounters", "VehicleLink",
           "backoff_delay_s"]

log = logging.getLogger("gcs.link")

WARNING_PERIOD_S = 10.0
"""At most one log line per warning kind, vehicle (and refused source) this often."""


@dataclass
class LinkCounters:
    own_echoes: int = 0
    other_gcs: int = 0
    refused_systems: int = 0
    peer_refused: int = 0
    peer_changes: int = 0
    task_errors: int = 0
    reconnects: int = 0
    last_error: str = ""


class LinkManager:
    """One transport, its codec and tlog, and a `VehicleLink` per system id heard."""

    def __init__(self, config: LinkConfig, monotonic: Callable[[], float] = time.monotonic,
                 record_sent: Callable[[bytes], None] | None = None) -> None:
        self.config = config
        # Every packet sent is also handed here (the daemon's whole tlog, gcs.daemon).
        self._record_sent = record_sent
        self._now = monotonic
        self.codec = MavlinkCodec(config.codec)
        self.transport: Transport = make_transport(config.url, config.follow_sender)
        self._peer: tuple[str, int] | None = (
            None if config.peer_address is None else parse_peer_address(config.peer_address))
        if self._peer is not None and isinstance(self.transport, UdpTransport):
            self.transport.peer = self._peer
        self._warnings = WarningGate(WARNING_PERIOD_S, max_keys=256)
        self._backoff_max_s = (min(config.backoff_max_s,
                                   max(LOCAL_BACKOFF_MAX_S, config.backoff_initial_s))
                               if answers_locally(config.url) else config.backoff_max_s)
        self.counters = LinkCounters()
        self.events_history: deque[LinkEvent] = deque(maxlen=512)
        self._vehicles: dict[int, VehicleLink] = {}
        self._gcs_peers: set[int] = set()
        self._refused: set[int] = set()
        self._all_subscriptions: list[Subscription] = []
        self._event_subscriptions: list[EventSubscription] = []
        self.pending_timesync: dict[int, float] = {}
        self._rng = random.Random(config.seed)
        self._tlog: TlogWriter | None = None
        self._stack: contextlib.AsyncExitStack | None = None
        self._tasks: list[asyncio.Task[None]] = []
        self._group: asyncio.TaskGroup | None = None
        self._start_s = monotonic()
        self._last_reopen_s = -math.inf

    # -- lifecycle --------------------------------------------------------------------------

    async def __aenter__(self) -> LinkManager:
        if self.config.tlog_path is not None:
            self._tlog = TlogWriter(self.config.tlog_path)
        try:
            await self.transport.open()
        except OSError as exc:
            if not self.transport.url.reopenable:
                if self._tlog is not None:
                    self._tlog.close()
                raise OSError(f"cannot open {self.transport.url}: {exc}") from exc
            # A tcp/serial peer not up yet: the reader keeps trying with backoff.
            self.emit_event(LinkEventKind.TRANSPORT_ERROR, None, f"{self.transport.url}: {exc}")
        else:
            self.emit_event(LinkEventKind.TRANSPORT_OPENED, None, str(self.transport.url))
        self._stack = contextlib.AsyncExitStack()
        self._group = await self._stack.enter_async_context(asyncio.TaskGroup())
        self.start_task("link:reader", self._reader())
        self.start_task("link:heartbeat", self._periodic(self.config.heartbeat_period_s,
                                                         self._send_heartbeat))
        self.start_task("link:supervisor", self._periodic(
            min(0.2, self.config.link_timeout_s / 4), self._supervise))
        self.start_task("link:timesync", self._timesync_loop())
        if self._tlog is not None:
            self.start_task("link:tlog", self._periodic(1.0, self._tlog.flush))
        return self

    async def __aexit__(self, exc_type: type[BaseException] | None,
                        exc: BaseException | None, tb: TracebackType | None) -> None:
        for task in self._tasks:
            task.cancel()
        try:
            if self._stack is not None:
                await self._stack.aclose()
        finally:
            self._stack = None
            self._group = None
            self._tasks.clear()
            await self.transport.close()
            if self._tlog is not None:
                self._tlog.close()

    def start_task(self, name: str, coro: Coroutine[Any, Any, None]) -> asyncio.Task[None]:
        """Run `coro` as a named task of the link's TaskGroup (cancelled when the link closes)."""
        if self._group is None:
            coro.close()
            raise RuntimeError("LinkManager is not running (use 'async with')")
        task = self._group.create_task(self._guard(name, coro), name=name)
        self._tasks.append(task)
        task.add_done_callback(lambda done: self._forget(done, coro))
        return task

    def _forget(self, task: asyncio.Task[None], coro: Coroutine[Any, Any, None]) -> None:
        # A task cancelled before its first step never started `coro`: close it quietly.
        coro.close()
        with contextlib.suppress(ValueError):
            self._tasks.remove(task)

    async def _guard(self, name: str, coro: Coroutine[Any, Any, None]) -> None:
        try:
            await coro
        except asyncio.CancelledError:
            raise
        except Exception as exc:
            self.counters.task_errors += 1
            self.counters.last_error = f"{name}: {type(exc).__name__}: {exc}"
            self.emit_event(LinkEventKind.TASK_ERROR, None, self.counters.last_error)

    async def _periodic(self, period_s: float, action: Callable[[], None]) -> None:
        while True:
            try:
                action()
            except Exception as exc:
                self.counters.task_errors += 1
                self.counters.last_error = f"{action.__name__}: {type(exc).__name__}: {exc}"
                self.emit_event(LinkEventKind.TASK_ERROR, None, self.counters.last_error)
            await asyncio.sleep(period_s)

    # -- public API -------------------------------------------------------------------------

    @property
    def vehicles(self) -> Mapping[int, VehicleLink]:
        return MappingProxyType(self._vehicles)

    def vehicle(self, system_id: int) -> VehicleLink | None:
        return self._vehicles.get(system_id)

    async def wait_vehicle(self, system_id: int | None = None,
                           timeout_s: float = 10.0) -> VehicleLink:
        """The `VehicleLink` of `system_id` (or of the first vehicle) once it has been heard."""
        async with asyncio.timeout(timeout_s):
            while True:
                if system_id is None and self._vehicles:
                    return next(iter(self._vehicles.values()))
                if system_id is not None and system_id in self._vehicles:
                    return self._vehicles[system_id]
                await asyncio.sleep(0.02)

    def subscribe_all(self, types: Iterable[str] | None = None,
                      maxsize: int | None = None) -> Subscription:
        """A queue of every accepted vehicle's messages (use msg.get_srcSystem() to tell them)."""
        sub = Subscription(types, maxsize or self.config.queue_size,
                           self._all_subscriptions.remove)
        self._all_subscriptions.append(sub)
        return sub

    def events(self, maxsize: int = 256) -> EventSubscription:
        """A queue of link events from now on."""
        sub = EventSubscription(maxsize, self._event_subscriptions.remove)
        self._event_subscriptions.append(sub)
        return sub

    def send(self, msg: MAVLinkMessage, address: Address = None) -> bool:
        """Pack `msg` as the ground station and send it, recording it in the tlog if the
        transport took it; False if the transport dropped it (not connected, or full).

        On a udpin link, `address` picks the peer (default: the last one heard from)."""
        packet = self.codec.encode(msg)
        if address is not None and isinstance(self.transport, UdpTransport):
            sent = self.transport.send_to(packet, address)
        else:
            sent = self.transport.send(packet)
        if sent:
            self._recorded(packet)
        return sent

    def _recorded(self, packet: bytes) -> None:
        if self._tlog is not None:
            self._tlog.write(packet)
        if self._record_sent is not None:
            self._record_sent(packet)

    def broadcast(self, msg: MAVLinkMessage) -> bool:
        """Send `msg` (HEARTBEAT, TIMESYNC) once to every vehicle's address on a udpin link,
        as one packet (one sequence number, one tlog record); elsewhere like `send`."""
        if not isinstance(self.transport, UdpTransport) or self.transport.url.kind != "udpin":
            return self.send(msg)
        addresses = {v.address for v in self._vehicles.values() if v.address is not None}
        if not addresses:
            return self.send(msg)
        packet = self.codec.encode(msg)
        sent = [self.transport.send_to(packet, address) for address in sorted(addresses)]
        if any(sent):
            self._recorded(packet)
        return all(sent)

    def time_boot_ms(self) -> int:
        """Milliseconds since this link manager started (our time_boot_ms)."""
        return int((self._now() - self._start_s) * 1000.0) & 0xFFFFFFFF

    # -- internals --------------------------------------------------------------------------

    def refusals(self) -> dict[str, int]:
        """What this link refused, by reason: ``signing`` (bad or missing signatures),
        ``peer`` (a locked system id from another address), ``clock`` (suspect vehicle
        times), ``parse`` (bytes that were no valid packet), ``system`` (echoes, other
        ground stations, system ids not allowed)."""
        signing = self.codec.signing_counters
        return {
            "signing": 0 if signing is None else int(signing.refused),
            "peer": self.counters.peer_refused,
            "clock": sum(v.counters.clock_suspect for v in self._vehicles.values()),
            "parse": self.codec.stats.bad_packets,
            "system": (self.counters.refused_systems + self.counters.own_echoes
                       + self.counters.other_gcs),
        }

    def emit_event(self, kind: LinkEventKind, system_id: int | None, detail: str = "",
                   source: Address = None) -> None:
        now = self._now()
        event = LinkEvent(kind, system_id, now, detail)
        self.events_history.append(event)
        level = logging.INFO if kind in (LinkEventKind.VEHICLE_FOUND, LinkEventKind.LINK_BACK,
                                         LinkEventKind.TRANSPORT_OPENED,
                                         LinkEventKind.STREAMS_REQUESTED,
                                         LinkEventKind.PEER_LOCKED) else logging.WARNING
        suppressed: int | None = 0
        if level == logging.WARNING:
            suppressed = self._warnings.admit((kind, system_id, source), now)
        if suppressed is not None:
            more = f" ({suppressed} more like it not logged)" if suppressed else ""
            log.log(level, "%s system=%s %s%s", kind.value, system_id, detail, more)
        for sub in self._event_subscriptions:
            sub.put(event)

    async def _reader(self) -> None:
        attempt = 0
        while True:
            transport = self.transport
            if not transport.is_open:
                if not transport.url.reopenable:
                    return
                await asyncio.sleep(backoff_delay_s(
                    attempt, self.config.backoff_initial_s, self._backoff_max_s,
                    self.config.backoff_jitter, self._rng))
                attempt += 1
                try:
                    await transport.open()
                except OSError as exc:
                    self.emit_event(LinkEventKind.TRANSPORT_ERROR, None,
                                f"{transport.url} (attempt {attempt}): {exc}")
                    continue
                self.counters.reconnects += 1
                for vehicle in self._vehicles.values():
                    vehicle.needs_streams = True
                self.emit_event(LinkEventKind.TRANSPORT_OPENED, None,
                            f"{transport.url} (attempt {attempt})")
                self._send_heartbeat()
            try:
                data, address = await transport.recv()
            except TransportClosed as exc:
                self.emit_event(LinkEventKind.TRANSPORT_CLOSED, None, str(exc))
                await transport.close()
                continue
            attempt = 0
            try:
                self._on_bytes(data, address)
            except Exception as exc:
                # One bad message must not end the reader: count it and keep reading.
                self.counters.task_errors += 1
                self.counters.last_error = f"link:reader: {type(exc).__name__}: {exc}"
                self.emit_event(LinkEventKind.TASK_ERROR, None, self.counters.last_error)

    def _on_bytes(self, data: bytes, address: Address) -> None:
        now = self._now()
        for msg in self.codec.decode(data):
            if self._tlog is not None:
                self._tlog.write(raw_packet(msg))
            self._on_message(msg, now, address)

    def _on_message(self, msg: MAVLinkMessage, now: float, address: Address) -> None:
        system_id = msg.get_srcSystem()
        vehicle = self._vehicles.get(system_id)
        if not self._peer_accepts(msg, system_id, vehicle, now, address):
            return
        if vehicle is None:
            vehicle = self._admit(msg, system_id, now, address)
            if vehicle is None:
                return
        elif not vehicle.alive:
            vehicle.alive = True
            vehicle.needs_streams = True
            self.emit_event(LinkEventKind.LINK_BACK, system_id,
                        f"after {now - vehicle.last_rx_s:.1f} s of silence")
        accepted = vehicle._on_message(msg, now, address)
        if vehicle.needs_streams:
            vehicle.needs_streams = False
            self.start_task(f"streams:{system_id}", self._request_streams(vehicle))
        if not accepted:
            return
        msg_type = msg.get_type()
        for sub in self._all_subscriptions:
            if sub.wants(msg_type):
                sub.put(msg)

    def _peer_accepts(self, msg: MAVLinkMessage, system_id: int, vehicle: VehicleLink | None,
                      now: float, address: Address) -> bool:
        """Whether a frame of `system_id` from `address` may reach the vehicle (peer locking,
        the module docstring); locks, re-locks, or counts and reports the refusal."""
        if (address is None or self.config.follow_sender
                or not isinstance(self.transport, UdpTransport)):
            return True
        if self._peer is not None:
            locked: Address = self._peer
        else:
            locked = None if vehicle is None else vehicle.locked_address
        heartbeat = msg.get_type() == "HEARTBEAT"
        if locked is None:
            if heartbeat and vehicle is not None:
                self._lock(vehicle, address, "first HEARTBEAT")
            return True
        if address == locked:
            return True
        if (self._peer is None and vehicle is not None and not vehicle.alive and heartbeat
                and now - vehicle.last_rx_s > self.config.link_timeout_s):
            self.counters.peer_changes += 1
            self.emit_event(LinkEventKind.PEER_CHANGED, system_id,
                            f"lost at {locked[0]}:{locked[1]} for "
                            f"{now - vehicle.last_rx_s:.1f} s, heard again from "
                            f"{address[0]}:{address[1]}: replies go there now")
            self._lock(vehicle, address, "HEARTBEAT after loss")
            return True
        self.counters.peer_refused += 1
        self.emit_event(LinkEventKind.PEER_REFUSED, system_id,
                        f"{msg.get_type()} claiming system {system_id} from "
                        f"{address[0]}:{address[1]}, not its peer {locked[0]}:{locked[1]}: "
                        f"dropped ({self.counters.peer_refused} so far)", source=address)
        return False

    def _lock(self, vehicle: VehicleLink, address: tuple[str, int], why: str) -> None:
        vehicle.locked_address = address
        vehicle.address = address
        if (isinstance(self.transport, UdpTransport) and self.transport.url.kind == "udpin"
                and (self.transport.peer is None or len(self._vehicles) == 1)):
            self.transport.peer = address
        self.emit_event(LinkEventKind.PEER_LOCKED, vehicle.system_id,
                        f"locked to {address[0]}:{address[1]} ({why})")

    def _admit(self, msg: MAVLinkMessage, system_id: int, now: float,
               address: Address) -> VehicleLink | None:
        if system_id == self.config.codec.system_id:
            self.counters.own_echoes += 1
            return None
        if system_id in self._gcs_peers:
            self.counters.other_gcs += 1
            return None
        if msg.get_type() == "HEARTBEAT" and msg.type == mavlink2.MAV_TYPE_GCS:
            self._gcs_peers.add(system_id)
            self.counters.other_gcs += 1
            return None
        allowed = self.config.allowed_system_ids
        reason = None
        if allowed is not None and system_id not in allowed:
            reason = f"system id {system_id} is not one of the allowed {sorted(allowed)}"
        elif len(self._vehicles) >= self.config.max_vehicles:
            reason = f"already {len(self._vehicles)} vehicles (max_vehicles)"
        if reason is not None:
            self.counters.refused_systems += 1
            if system_id not in self._refused:
                self._refused.add(system_id)
                self.emit_event(LinkEventKind.SYSTEM_REFUSED, system_id, f"{reason}; ignored")
            return None
        vehicle = VehicleLink(self, system_id, now)
        if address is not None and self.transport.url.kind == "udpin":
            for other in self._vehicles.values():
                if address in other.addresses:
                    self.emit_event(LinkEventKind.SYSTEM_ID_CHANGED, system_id,
                                f"system {system_id} speaks from {address[0]}:{address[1]}, "
                                f"the address of system {other.system_id}: renumbered "
                                f"vehicle or a router; their states stay separate")
        self._vehicles[system_id] = vehicle
        self.emit_event(LinkEventKind.VEHICLE_FOUND, system_id,
                    f"first message {msg.get_type()} from component {msg.get_srcComponent()}")
        if (address is not None and msg.get_type() == "HEARTBEAT" and self._peer is None
                and not self.config.follow_sender and isinstance(self.transport, UdpTransport)):
            self._lock(vehicle, address, "first HEARTBEAT")
        self.start_task(f"streams:{system_id}", self._request_streams(vehicle))
        return vehicle

    async def _request_streams(self, vehicle: VehicleLink) -> None:
        if not self.config.message_rates_hz:
            return
        results = await vehicle.request_message_rates()
        accepted = sum(r == mavlink2.MAV_RESULT_ACCEPTED for r in results.values())
        self.emit_event(LinkEventKind.STREAMS_REQUESTED, vehicle.system_id,
                    f"{accepted}/{len(results)} accepted: "
                    + ", ".join(f"{n}={'no ack' if r is None else result_name(r)}"
                                for n, r in results.items()))

    def _send_heartbeat(self) -> None:
        self.broadcast(self.codec.mav.heartbeat_encode(
            mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0,
            mavlink2.MAV_STATE_ACTIVE))

    async def _timesync_loop(self) -> None:
        """TIMESYNC every `timesync_period_s`, faster (4 Hz) for the first rounds so that a
        clock map with a rate exists within a few seconds of the first vehicle."""
        rounds = 0
        while True:
            try:
                if self._send_timesync():
                    rounds += 1
            except Exception as exc:
                self.counters.task_errors += 1
                self.counters.last_error = f"timesync: {type(exc).__name__}: {exc}"
                self.emit_event(LinkEventKind.TASK_ERROR, None, self.counters.last_error)
            fast = rounds < FAST_TIMESYNC_ROUNDS
            await asyncio.sleep(min(0.25, self.config.timesync_period_s) if fast
                                else self.config.timesync_period_s)

    def _send_timesync(self) -> bool:
        if not any(v.alive for v in self._vehicles.values()):
            return False
        stamp = time.monotonic_ns()
        if len(self.pending_timesync) >= MAX_PENDING_TIMESYNC:
            self.pending_timesync.pop(next(iter(self.pending_timesync)))
        self.pending_timesync[stamp] = self._now()
        # This dialect's TIMESYNC has no target fields: every vehicle answers the one request,
        # each reply matched to its vehicle by source system and to the request by ts1.
        self.broadcast(self.codec.mav.timesync_encode(0, stamp))
        return True

    def _supervise(self) -> None:
        now = self._now()
        timeout = self.config.link_timeout_s
        for vehicle in self._vehicles.values():
            if vehicle.alive and now - vehicle.last_rx_s > timeout:
                vehicle.alive = False
                vehicle.counters.lost_events += 1
                self.emit_event(LinkEventKind.LINK_LOST, vehicle.system_id,
                            f"no traffic for {now - vehicle.last_rx_s:.1f} s")
        if (self.transport.url.reopenable and self.transport.is_open and self._vehicles
                and not any(v.alive for v in self._vehicles.values())
                and all(now - v.last_rx_s > timeout for v in self._vehicles.values())
                and now - self._last_reopen_s > timeout):
            self._last_reopen_s = now
            self.start_task("link:reopen", self.transport.close())
