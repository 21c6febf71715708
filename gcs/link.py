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
`max_vehicles` are dropped and counted; garbage bytes are counted by the codec. No background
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
import functools
import logging
import math
import random
import time
from collections import deque
from collections.abc import Callable, Coroutine, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from types import MappingProxyType, TracebackType
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.codec import CodecConfig, MavlinkCodec, MAVLinkMessage, raw_packet
from gcs.timesync import ClockMap, ClockSync, TimeSyncConfig
from gcs.tlog import TlogWriter
from gcs.transport import (
    Address,
    Transport,
    TransportClosed,
    UdpTransport,
    make_transport,
    parse_transport_url,
)
from gcs.vehicle_state import AUTOPILOT_COMPONENT_ID, Telemetry, TelemetryBuilder
from vision.frames import quaternion_from_euler

log = logging.getLogger("gcs.link")

ATTITUDE_ONLY_TYPE_MASK = 71
"""SET_ATTITUDE_TARGET type_mask: ignore body roll, pitch and yaw rates (1+2+4) and throttle
(64); the attitude quaternion is the setpoint."""
_IGNORE_THROTTLE = 64

LIMIT_PARAMETERS: tuple[str, str, str] = ("ROLL_LIMIT_DEG", "PTCH_LIM_MAX_DEG",
                                          "PTCH_LIM_MIN_DEG")

DEFAULT_MESSAGE_RATES_HZ: Mapping[str, float] = MappingProxyType({
    "ATTITUDE": 20.0, "GLOBAL_POSITION_INT": 10.0, "VFR_HUD": 4.0, "WIND": 2.0,
    "SYS_STATUS": 1.0,
})

PLANE_MODES: Mapping[str, int] = MappingProxyType(
    {name: number for number, name in mavutil.mode_mapping_apm.items()})
"""ArduPlane custom modes by name (AUTO 10, RTL 11, LOITER 12, GUIDED 15 ...)."""

_MAX_PENDING_TIMESYNC = 32
_FAST_TIMESYNC_ROUNDS = 12
_REBOOT_STEP_BACK_MS = 1000
"""The autopilot's time_boot_ms going back by more than this means it restarted (one clock
stamps all its messages, so reordering on the link cannot explain a full second)."""


class LinkError(RuntimeError):
    """A protocol exchange with a vehicle failed (refused, or no answer after retries)."""


class LinkTimeout(LinkError):
    """No (confirming) answer from the vehicle after every retry."""


class LinkEventKind(StrEnum):
    TRANSPORT_OPENED = "transport_opened"
    TRANSPORT_CLOSED = "transport_closed"
    TRANSPORT_ERROR = "transport_error"
    VEHICLE_FOUND = "vehicle_found"
    LINK_LOST = "link_lost"
    LINK_BACK = "link_back"
    STREAMS_REQUESTED = "streams_requested"
    SYSTEM_ID_CHANGED = "system_id_changed"
    SYSTEM_REFUSED = "system_refused"
    VEHICLE_REBOOTED = "vehicle_rebooted"
    TASK_ERROR = "task_error"


@dataclass(frozen=True)
class LinkEvent:
    """Something that happened to the link, at `local_time_s` (the manager's monotonic clock)."""

    kind: LinkEventKind
    system_id: int | None
    local_time_s: float
    detail: str = ""


def backoff_delay_s(attempt: int, initial_s: float, max_s: float, jitter: float,
                    rng: random.Random) -> float:
    """Wait before reconnection attempt `attempt` (0 = first):
    ``min(max_s, initial_s * 2**attempt)`` scaled by a uniform factor in
    [1 - jitter, 1 + jitter], so that many ground stations losing one vehicle do not retry in
    lock step."""
    if attempt < 0:
        raise ValueError(f"backoff attempt must be >= 0, got {attempt}")
    base = min(max_s, initial_s * 2.0 ** min(attempt, 60))
    return base * (1.0 + jitter * (2.0 * rng.random() - 1.0))


def _message_id(name: str) -> int:
    msg_id = getattr(mavlink2, f"MAVLINK_MSG_ID_{name}", None)
    if not isinstance(msg_id, int):
        raise ValueError(f"unknown MAVLink message {name!r}")
    return msg_id


@dataclass(frozen=True)
class LinkConfig:
    """Everything a `LinkManager` needs; validated on construction (a bad URL is refused here).

    url: transport URL (`gcs.transport.parse_transport_url`).
    codec: our system/component id and signing.
    link_timeout_s: a vehicle silent this long is lost.
    backoff_*: reconnection waits, `backoff_delay_s`.
    message_rates_hz: message name -> rate requested with SET_MESSAGE_INTERVAL (vehicle clock).
    command_timeout_s / command_retries: per-attempt wait and extra attempts of every protocol.
    allowed_system_ids: only these vehicles are accepted (None: any).
    tlog_path: record every packet sent and received there (None: no tlog).
    seed: seed of the backoff jitter (None: from the OS).
    """

    url: str
    codec: CodecConfig = field(default_factory=CodecConfig)
    heartbeat_period_s: float = 1.0
    link_timeout_s: float = 3.0
    backoff_initial_s: float = 0.5
    backoff_max_s: float = 8.0
    backoff_jitter: float = 0.25
    message_rates_hz: Mapping[str, float] = field(default_factory=lambda: DEFAULT_MESSAGE_RATES_HZ)
    command_timeout_s: float = 1.0
    command_retries: int = 3
    timesync_period_s: float = 1.0
    queue_size: int = 512
    max_vehicles: int = 16
    allowed_system_ids: frozenset[int] | None = None
    tlog_path: str | Path | None = None
    seed: int | None = None
    timesync: TimeSyncConfig = field(default_factory=TimeSyncConfig)
    # False: the owner answers the vehicle's TIMESYNC requests itself (`VehicleLink.
    # answer_timesync`), as the daemon does once it has processed what came before them.
    answer_timesync_requests: bool = True

    def __post_init__(self) -> None:
        parse_transport_url(self.url)
        for name in ("heartbeat_period_s", "link_timeout_s", "backoff_initial_s",
                     "backoff_max_s", "command_timeout_s", "timesync_period_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"LinkConfig.{name} must be a positive number, got {value}")
        if self.backoff_max_s < self.backoff_initial_s:
            raise ValueError("LinkConfig.backoff_max_s must be >= backoff_initial_s")
        if not 0.0 <= self.backoff_jitter < 1.0:
            raise ValueError(f"LinkConfig.backoff_jitter must be in [0, 1), "
                             f"got {self.backoff_jitter}")
        if self.command_retries < 0:
            raise ValueError(f"LinkConfig.command_retries must be >= 0, "
                             f"got {self.command_retries}")
        if self.queue_size < 1 or self.max_vehicles < 1:
            raise ValueError("LinkConfig.queue_size and max_vehicles must be >= 1")
        for name, rate in self.message_rates_hz.items():
            _message_id(name)
            if not (math.isfinite(rate) and rate > 0.0):
                raise ValueError(f"LinkConfig.message_rates_hz[{name!r}] must be a positive "
                                 f"rate in Hz, got {rate}")
        if self.allowed_system_ids is not None:
            bad = [s for s in self.allowed_system_ids if not 1 <= s <= 255]
            if bad:
                raise ValueError(f"LinkConfig.allowed_system_ids must be 1..255, got {bad}")


class Subscription:
    """A bounded queue of one vehicle's (or every vehicle's) messages, as an async iterator.

    `types` limits it to some message names (None: all). When the consumer falls behind the
    oldest messages are dropped and counted in `dropped`. `close` (or leaving a ``with``
    block) unregisters it.
    """

    def __init__(self, types: Iterable[str] | None, maxsize: int,
                 unregister: Callable[[Subscription], None]) -> None:
        self.types = frozenset(types) if types is not None else None
        self._queue: asyncio.Queue[MAVLinkMessage] = asyncio.Queue(maxsize)
        self._unregister = unregister
        self.dropped = 0
        self.closed = False

    def wants(self, msg_type: str) -> bool:
        return self.types is None or msg_type in self.types

    def put(self, msg: MAVLinkMessage) -> None:
        while True:
            try:
                self._queue.put_nowait(msg)
                return
            except asyncio.QueueFull:
                self._queue.get_nowait()
                self.dropped += 1

    async def get(self, timeout_s: float | None = None) -> MAVLinkMessage:
        """The next message; TimeoutError after `timeout_s`."""
        if timeout_s is None:
            return await self._queue.get()
        async with asyncio.timeout(timeout_s):
            return await self._queue.get()

    def get_nowait(self) -> MAVLinkMessage | None:
        try:
            return self._queue.get_nowait()
        except asyncio.QueueEmpty:
            return None

    def __aiter__(self) -> Subscription:
        return self

    async def __anext__(self) -> MAVLinkMessage:
        if self.closed and self._queue.empty():
            raise StopAsyncIteration
        return await self._queue.get()

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self._unregister(self)

    def __enter__(self) -> Subscription:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


class EventSubscription:
    """A bounded queue of `LinkEvent`s (oldest dropped when full)."""

    def __init__(self, maxsize: int, unregister: Callable[[EventSubscription], None]) -> None:
        self._queue: asyncio.Queue[LinkEvent] = asyncio.Queue(maxsize)
        self._unregister = unregister
        self.dropped = 0

    def put(self, event: LinkEvent) -> None:
        while True:
            try:
                self._queue.put_nowait(event)
                return
            except asyncio.QueueFull:
                self._queue.get_nowait()
                self.dropped += 1

    async def get(self, timeout_s: float | None = None) -> LinkEvent:
        if timeout_s is None:
            return await self._queue.get()
        async with asyncio.timeout(timeout_s):
            return await self._queue.get()

    async def wait_for(self, kind: LinkEventKind, system_id: int | None = None,
                       timeout_s: float = 10.0) -> LinkEvent:
        """The next event of `kind` (of `system_id` if given); TimeoutError after `timeout_s`."""
        async with asyncio.timeout(timeout_s):
            while True:
                event = await self._queue.get()
                if event.kind == kind and (system_id is None or event.system_id == system_id):
                    return event

    def __aiter__(self) -> EventSubscription:
        return self

    async def __anext__(self) -> LinkEvent:
        return await self._queue.get()

    def close(self) -> None:
        with contextlib.suppress(ValueError):
            self._unregister(self)

    def __enter__(self) -> EventSubscription:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


@dataclass(frozen=True)
class AttitudeLimits:
    """The vehicle's attitude limits (ROLL_LIMIT_DEG, PTCH_LIM_MAX_DEG, PTCH_LIM_MIN_DEG)."""

    roll_max_rad: float
    pitch_max_rad: float
    pitch_min_rad: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.roll_max_rad) and self.roll_max_rad > 0.0):
            raise ValueError(f"roll limit must be positive, got {self.roll_max_rad} rad")
        if not (math.isfinite(self.pitch_min_rad) and math.isfinite(self.pitch_max_rad)
                and self.pitch_min_rad < self.pitch_max_rad):
            raise ValueError(f"pitch limits must satisfy min < max, got "
                             f"{self.pitch_min_rad}, {self.pitch_max_rad} rad")


@dataclass(frozen=True)
class MissionItemInt:
    """One MISSION_ITEM_INT (x, y in degE7 for global frames; z in m). Item 0 is home on
    ArduPilot, which overwrites it; the flown items are 1..N."""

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
        for name in ("param1", "param2", "param3", "param4", "z"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"MissionItemInt.{name} must be finite, got "
                                 f"{getattr(self, name)}")
        if not (-2**31 <= self.x < 2**31 and -2**31 <= self.y < 2**31):
            raise ValueError(f"MissionItemInt x/y must fit int32, got {self.x}, {self.y}")

    @staticmethod
    def waypoint(latitude_deg: float, longitude_deg: float, relative_altitude_m: float,
                 acceptance_radius_m: float = 0.0) -> MissionItemInt:
        """A NAV_WAYPOINT at a position, altitude above home."""
        if not (-90.0 <= latitude_deg <= 90.0 and -180.0 <= longitude_deg <= 180.0):
            raise ValueError(f"waypoint position {latitude_deg}, {longitude_deg} is impossible")
        return MissionItemInt(mavlink2.MAV_CMD_NAV_WAYPOINT, param2=acceptance_radius_m,
                              x=round(latitude_deg * 1e7), y=round(longitude_deg * 1e7),
                              z=relative_altitude_m)


@dataclass
class VehicleCounters:
    messages: int = 0
    invalid_telemetry: int = 0
    sequence_gaps: int = 0
    lost_events: int = 0
    stream_requests: int = 0
    last_error: str = ""


class VehicleLink:
    """Everything the ground station knows about one system id, and its protocols."""

    def __init__(self, manager: LinkManager, system_id: int, now_s: float) -> None:
        self.manager = manager
        self.system_id = system_id
        self.counters = VehicleCounters()
        self.first_seen_s = now_s
        self.last_rx_s = now_s
        self.alive = True
        self.addresses: set[tuple[str, int]] = set()
        self.address: Address = None
        """Where this vehicle last spoke from (udpin links answer it there)."""
        self._builder = TelemetryBuilder(system_id)
        self._subscriptions: list[Subscription] = []
        self._next_seq: dict[int, int] = {}
        self._clock = ClockSync(manager.config.timesync)
        self._last_time_boot_ms = -1
        self._last_timesync_stamp = -1
        self._mode_lock = asyncio.Lock()
        self._mission_lock = asyncio.Lock()
        self._command_lock = asyncio.Lock()
        self.stream_results: dict[str, int | None] = {}
        self.needs_streams = False
        """Set when the vehicle may have forgotten our message rates (transport re-opened,
        vehicle rebooted): the next message of the vehicle triggers a new request."""

    @property
    def telemetry(self) -> Telemetry:
        return self._builder.snapshot()

    @property
    def clock_map(self) -> ClockMap | None:
        """vehicle clock <-> local monotonic clock (None before the first TIMESYNC answer)."""
        return self._clock.clock_map

    def subscribe(self, types: Iterable[str] | None = None,
                  maxsize: int | None = None) -> Subscription:
        """A queue of this vehicle's messages (of `types` if given), from now on."""
        sub = Subscription(types, maxsize or self.manager.config.queue_size,
                           self._subscriptions.remove)
        self._subscriptions.append(sub)
        return sub

    def _on_message(self, msg: MAVLinkMessage, now_s: float, address: Address) -> None:
        self.counters.messages += 1
        self.last_rx_s = now_s
        if address is not None:
            self.address = address
            if len(self.addresses) < 16:
                self.addresses.add(address)
        component = msg.get_srcComponent()
        seq = msg.get_seq()
        expected = self._next_seq.get(component)
        if expected is not None and seq != expected:
            self.counters.sequence_gaps += (seq - expected) % 256
        self._next_seq[component] = (seq + 1) % 256
        msg_type = msg.get_type()
        time_boot_ms = getattr(msg, "time_boot_ms", None)
        if isinstance(time_boot_ms, int) and component == AUTOPILOT_COMPONENT_ID:
            if time_boot_ms + _REBOOT_STEP_BACK_MS < self._last_time_boot_ms:
                self.manager._event(LinkEventKind.VEHICLE_REBOOTED, self.system_id,
                                    f"time_boot_ms went back from {self._last_time_boot_ms} "
                                    f"to {time_boot_ms}")
                self.needs_streams = True
            self._last_time_boot_ms = time_boot_ms
        try:
            self._builder.update(msg)
        except ValueError as exc:
            self.counters.invalid_telemetry += 1
            self.counters.last_error = str(exc)
        if msg_type == "TIMESYNC":
            self._on_timesync(msg, now_s)
        for sub in self._subscriptions:
            if sub.wants(msg_type):
                sub.put(msg)

    def _on_timesync(self, msg: MAVLinkMessage, now_s: float) -> None:
        if msg.tc1 == 0:
            if self.manager.config.answer_timesync_requests:
                self.answer_timesync(msg)
            return
        stamp = int(msg.ts1)
        sent_s = self.manager._pending_timesync.get(stamp)
        if sent_s is not None and stamp > self._last_timesync_stamp:
            self._last_timesync_stamp = stamp
            self._clock.add_exchange(sent_s, msg.tc1 * 1e-9, now_s)

    def answer_timesync(self, request: MAVLinkMessage) -> None:
        """Answer the vehicle's TIMESYNC request with our clock, as ArduPilot's GCS peers do."""
        self.send(self.manager.codec.mav.timesync_encode(time.monotonic_ns(), request.ts1))

    # -- protocols -------------------------------------------------------------------------

    def send(self, msg: MAVLinkMessage) -> bool:
        """Send `msg` to this vehicle (at its own address on a udpin link)."""
        return self.manager.send(msg, self.address)

    async def command_long(self, command: int, params: Sequence[float] = (),
                           target_component: int = AUTOPILOT_COMPONENT_ID,
                           timeout_s: float | None = None, retries: int | None = None) -> int:
        """Send COMMAND_LONG and return the COMMAND_ACK result (MAV_RESULT); retried with an
        incremented confirmation field; LinkTimeout when no ACK ever comes."""
        if len(params) > 7 or not all(math.isfinite(p) for p in params):
            raise ValueError(f"COMMAND_LONG takes up to 7 finite params, got {list(params)}")
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        cfg = self.manager.config
        wait_s = cfg.command_timeout_s if timeout_s is None else timeout_s
        attempts = 1 + (cfg.command_retries if retries is None else retries)
        async with self._command_lock:
            with self.subscribe({"COMMAND_ACK"}) as acks:
                for confirmation in range(attempts):
                    self.send(self.manager.codec.mav.command_long_encode(
                        self.system_id, target_component, command, min(confirmation, 255), *p))
                    deadline = asyncio.get_running_loop().time() + wait_s
                    while (remaining := deadline - asyncio.get_running_loop().time()) > 0:
                        try:
                            ack = await acks.get(remaining)
                        except TimeoutError:
                            break
                        if ack.command != command:
                            continue
                        if ack.result == mavlink2.MAV_RESULT_IN_PROGRESS:
                            deadline = asyncio.get_running_loop().time() + wait_s
                            continue
                        return int(ack.result)
        raise LinkTimeout(f"system {self.system_id}: no COMMAND_ACK for command {command} "
                          f"after {attempts} attempts")

    async def request_message_rates(self, rates_hz: Mapping[str, float] | None = None
                                    ) -> dict[str, int | None]:
        """MAV_CMD_SET_MESSAGE_INTERVAL for each message; name -> MAV_RESULT (None: no ACK).

        A vehicle that refuses the command for every message is asked the old way as well,
        REQUEST_DATA_STREAM(all) at the highest rate wanted."""
        wanted = dict(self.manager.config.message_rates_hz if rates_hz is None else rates_hz)
        results: dict[str, int | None] = {}
        for name, rate in wanted.items():
            if not (math.isfinite(rate) and rate > 0.0):
                raise ValueError(f"message rate of {name} must be positive, got {rate}")
            try:
                results[name] = await self.command_long(
                    mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, (_message_id(name), 1e6 / rate))
            except LinkTimeout:
                results[name] = None
        self.counters.stream_requests += 1
        if wanted and all(r != mavlink2.MAV_RESULT_ACCEPTED for r in results.values()):
            self.send(self.manager.codec.mav.request_data_stream_encode(
                self.system_id, AUTOPILOT_COMPONENT_ID, mavlink2.MAV_DATA_STREAM_ALL,
                max(1, round(max(wanted.values()))), 1))
        self.stream_results = results
        return results

    async def read_parameters(self, names: Iterable[str], timeout_s: float | None = None,
                              retries: int | None = None) -> dict[str, float]:
        """Values of the named parameters (PARAM_REQUEST_READ by name, the missing ones asked
        again each round); LinkTimeout naming the ones that never came."""
        wanted = list(dict.fromkeys(names))
        for name in wanted:
            if not name or len(name) > 16:
                raise ValueError(f"parameter name must be 1..16 characters, got {name!r}")
        cfg = self.manager.config
        wait_s = cfg.command_timeout_s if timeout_s is None else timeout_s
        attempts = 1 + (cfg.command_retries if retries is None else retries)
        values: dict[str, float] = {}
        with self.subscribe({"PARAM_VALUE"}) as replies:
            for _ in range(attempts):
                missing = [n for n in wanted if n not in values]
                if not missing:
                    break
                for name in missing:
                    self.send(self.manager.codec.mav.param_request_read_encode(
                        self.system_id, AUTOPILOT_COMPONENT_ID, name.encode("ascii"), -1))
                deadline = asyncio.get_running_loop().time() + wait_s
                while (len(values) < len(wanted)
                       and (remaining := deadline - asyncio.get_running_loop().time()) > 0):
                    try:
                        reply = await replies.get(remaining)
                    except TimeoutError:
                        break
                    name = _param_name(reply.param_id)
                    if name in wanted and math.isfinite(reply.param_value):
                        values[name] = float(reply.param_value)
        missing = [n for n in wanted if n not in values]
        if missing:
            raise LinkTimeout(f"system {self.system_id}: no PARAM_VALUE for {missing} "
                              f"after {attempts} attempts")
        return {n: values[n] for n in wanted}

    async def read_attitude_limits(self) -> AttitudeLimits:
        """ROLL_LIMIT_DEG, PTCH_LIM_MAX_DEG, PTCH_LIM_MIN_DEG read from the vehicle, in rad."""
        values = await self.read_parameters(LIMIT_PARAMETERS)
        return AttitudeLimits(math.radians(values["ROLL_LIMIT_DEG"]),
                              math.radians(values["PTCH_LIM_MAX_DEG"]),
                              math.radians(values["PTCH_LIM_MIN_DEG"]))

    async def set_mode(self, mode: str | int, timeout_s: float | None = None,
                       retries: int | None = None) -> None:
        """Switch to an ArduPlane mode (name or custom_mode number) with MAV_CMD_DO_SET_MODE and
        return once the autopilot's HEARTBEAT reports it; LinkError if refused, LinkTimeout
        if never confirmed."""
        if isinstance(mode, str):
            if mode.strip().upper() not in PLANE_MODES:
                raise ValueError(f"unknown ArduPlane mode {mode!r} "
                                 f"(known: {', '.join(sorted(PLANE_MODES))})")
            target = PLANE_MODES[mode.strip().upper()]
        else:
            if int(mode) not in PLANE_MODES.values():
                raise ValueError(f"unknown ArduPlane custom mode number {mode!r}")
            target = int(mode)
        cfg = self.manager.config
        wait_s = 2.0 * cfg.command_timeout_s if timeout_s is None else timeout_s
        attempts = 1 + (cfg.command_retries if retries is None else retries)
        async with self._mode_lock:
            with self.subscribe({"HEARTBEAT", "COMMAND_ACK"}) as replies:
                for confirmation in range(attempts):
                    self.send(self.manager.codec.mav.command_long_encode(
                        self.system_id, AUTOPILOT_COMPONENT_ID, mavlink2.MAV_CMD_DO_SET_MODE,
                        min(confirmation, 255), mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                        target, 0, 0, 0, 0, 0))
                    deadline = asyncio.get_running_loop().time() + wait_s
                    while (remaining := deadline - asyncio.get_running_loop().time()) > 0:
                        try:
                            reply = await replies.get(remaining)
                        except TimeoutError:
                            break
                        if reply.get_type() == "HEARTBEAT":
                            if (reply.get_srcComponent() == AUTOPILOT_COMPONENT_ID
                                    and reply.custom_mode == target):
                                return
                        elif (reply.command == mavlink2.MAV_CMD_DO_SET_MODE
                              and reply.result not in (mavlink2.MAV_RESULT_ACCEPTED,
                                                       mavlink2.MAV_RESULT_IN_PROGRESS)):
                            raise LinkError(f"system {self.system_id} refused mode "
                                            f"{_mode_name(target)}: {_result_name(reply.result)}")
        raise LinkTimeout(f"system {self.system_id}: mode {_mode_name(target)} not confirmed by "
                          f"HEARTBEAT after {attempts} attempts")

    def send_attitude_target(self, roll_rad: float, pitch_rad: float,
                             thrust: float | None = None) -> bool:
        """SET_ATTITUDE_TARGET with q = quaternion_from_euler(roll, pitch, yaw=0) and type_mask
        71 (attitude only; 7 with a thrust in [0, 1]). False if the transport dropped it."""
        if not (math.isfinite(roll_rad) and math.isfinite(pitch_rad)):
            raise ValueError(f"attitude setpoint must be finite, got roll {roll_rad}, "
                             f"pitch {pitch_rad}")
        if thrust is not None and not (math.isfinite(thrust) and 0.0 <= thrust <= 1.0):
            raise ValueError(f"thrust must lie in [0, 1], got {thrust}")
        q = [float(v) for v in quaternion_from_euler(roll_rad, pitch_rad, 0.0)]
        mask = ATTITUDE_ONLY_TYPE_MASK if thrust is None else ATTITUDE_ONLY_TYPE_MASK ^ \
            _IGNORE_THROTTLE
        return self.send(self.manager.codec.mav.set_attitude_target_encode(
            self.manager.time_boot_ms(), self.system_id, AUTOPILOT_COMPONENT_ID, mask, q,
            0.0, 0.0, 0.0, 0.0 if thrust is None else thrust))

    async def upload_mission(self, items: Sequence[MissionItemInt],
                             timeout_s: float | None = None, retries: int | None = None) -> None:
        """Upload `items` (seq 0 = home on ArduPilot) with the mission protocol; re-sends the
        count or the last item when the vehicle goes quiet; LinkError with the MISSION_ACK
        result when refused, LinkTimeout when the vehicle stops answering."""
        if not items:
            raise ValueError("a mission upload needs at least one item")
        cfg = self.manager.config
        wait_s = 1.5 * cfg.command_timeout_s if timeout_s is None else timeout_s
        allowed_silences = 1 + (cfg.command_retries if retries is None else retries)
        mav = self.manager.codec.mav
        count_msg = mav.mission_count_encode(self.system_id, AUTOPILOT_COMPONENT_ID, len(items),
                                             mavlink2.MAV_MISSION_TYPE_MISSION)
        async with self._mission_lock:
            with self.subscribe({"MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"}) as rx:
                last_sent = count_msg
                self.send(count_msg)
                silences = 0
                while True:
                    try:
                        reply = await rx.get(wait_s)
                    except TimeoutError:
                        silences += 1
                        if silences >= allowed_silences:
                            raise LinkTimeout(f"system {self.system_id}: mission upload got no "
                                              f"answer after {silences} tries") from None
                        self.send(last_sent)
                        continue
                    silences = 0
                    if reply.get_type() == "MISSION_ACK":
                        if reply.mission_type != mavlink2.MAV_MISSION_TYPE_MISSION:
                            continue
                        if reply.type == mavlink2.MAV_MISSION_ACCEPTED:
                            return
                        raise LinkError(f"system {self.system_id} refused the mission: "
                                        f"{_mission_result_name(reply.type)}")
                    if reply.mission_type != mavlink2.MAV_MISSION_TYPE_MISSION:
                        continue
                    seq = int(reply.seq)
                    if not 0 <= seq < len(items):
                        raise LinkError(f"system {self.system_id} asked for mission item {seq} "
                                        f"of {len(items)}")
                    it = items[seq]
                    last_sent = mav.mission_item_int_encode(
                        self.system_id, AUTOPILOT_COMPONENT_ID, seq, it.frame, it.command,
                        0, it.autocontinue, it.param1, it.param2, it.param3, it.param4,
                        it.x, it.y, it.z, mavlink2.MAV_MISSION_TYPE_MISSION)
                    self.send(last_sent)

    async def download_mission(self, timeout_s: float | None = None,
                               retries: int | None = None) -> list[MissionItemInt]:
        """The vehicle's mission (seq 0 = home) with MISSION_REQUEST_LIST / MISSION_COUNT /
        MISSION_REQUEST_INT / MISSION_ITEM_INT, each request retried; ends with MISSION_ACK."""
        cfg = self.manager.config
        wait_s = cfg.command_timeout_s if timeout_s is None else timeout_s
        attempts = 1 + (cfg.command_retries if retries is None else retries)
        mav = self.manager.codec.mav
        mission = mavlink2.MAV_MISSION_TYPE_MISSION
        async with self._mission_lock:
            with self.subscribe({"MISSION_COUNT", "MISSION_ITEM_INT"}) as rx:
                count_reply = await self._exchange(
                    rx, lambda: mav.mission_request_list_encode(
                        self.system_id, AUTOPILOT_COMPONENT_ID, mission),
                    lambda m: m.get_type() == "MISSION_COUNT" and m.mission_type == mission,
                    wait_s, attempts, "MISSION_COUNT")
                items: list[MissionItemInt] = []
                for seq in range(int(count_reply.count)):
                    request = functools.partial(mav.mission_request_int_encode, self.system_id,
                                                AUTOPILOT_COMPONENT_ID, seq, mission)
                    reply = await self._exchange(
                        rx, request, functools.partial(_is_mission_item, seq=seq),
                        wait_s, attempts, f"mission item {seq}")
                    items.append(MissionItemInt(
                        int(reply.command), int(reply.frame), float(reply.param1),
                        float(reply.param2), float(reply.param3), float(reply.param4),
                        int(reply.x), int(reply.y), float(reply.z), int(reply.autocontinue)))
                self.send(mav.mission_ack_encode(self.system_id, AUTOPILOT_COMPONENT_ID,
                                                 mavlink2.MAV_MISSION_ACCEPTED, mission))
        return items

    async def _exchange(self, rx: Subscription, request: Callable[[], MAVLinkMessage],
                        matches: Callable[[MAVLinkMessage], bool], wait_s: float,
                        attempts: int, what: str) -> MAVLinkMessage:
        """Send `request()` until a reply that `matches` arrives (each try waits `wait_s`)."""
        loop = asyncio.get_running_loop()
        for _ in range(attempts):
            self.send(request())
            deadline = loop.time() + wait_s
            while (remaining := deadline - loop.time()) > 0:
                try:
                    reply = await rx.get(remaining)
                except TimeoutError:
                    break
                if matches(reply):
                    return reply
        raise LinkTimeout(f"system {self.system_id}: no {what} after {attempts} attempts")

    async def wait_telemetry(self, predicate: Callable[[Telemetry], bool],
                             timeout_s: float = 10.0) -> Telemetry:
        """The first telemetry snapshot (now or later) satisfying `predicate`."""
        async with asyncio.timeout(timeout_s):
            with self.subscribe() as sub:
                while True:
                    snapshot = self.telemetry
                    if predicate(snapshot):
                        return snapshot
                    await sub.get()


def _is_mission_item(msg: MAVLinkMessage, seq: int) -> bool:
    return bool(msg.get_type() == "MISSION_ITEM_INT" and msg.seq == seq
                and msg.mission_type == mavlink2.MAV_MISSION_TYPE_MISSION)


def _param_name(raw: object) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", errors="replace")
    return str(raw).rstrip("\x00")


def _mode_name(number: int) -> str:
    for name, value in PLANE_MODES.items():
        if value == number:
            return name
    return f"MODE{number}"


def _enum_name(enum: str, value: int) -> str:
    entry = mavlink2.enums.get(enum, {}).get(int(value))
    return entry.name if entry is not None else f"{enum}({value})"


def _result_name(value: int) -> str:
    return _enum_name("MAV_RESULT", value)


def _mission_result_name(value: int) -> str:
    return _enum_name("MAV_MISSION_RESULT", value)


@dataclass
class LinkCounters:
    own_echoes: int = 0
    other_gcs: int = 0
    refused_systems: int = 0
    task_errors: int = 0
    reconnects: int = 0
    last_error: str = ""


class LinkManager:
    """One transport, its codec and tlog, and a `VehicleLink` per system id heard."""

    def __init__(self, config: LinkConfig, monotonic: Callable[[], float] = time.monotonic
                 ) -> None:
        self.config = config
        self._now = monotonic
        self.codec = MavlinkCodec(config.codec)
        self.transport: Transport = make_transport(config.url)
        self.counters = LinkCounters()
        self.events_history: deque[LinkEvent] = deque(maxlen=512)
        self._vehicles: dict[int, VehicleLink] = {}
        self._gcs_peers: set[int] = set()
        self._refused: set[int] = set()
        self._all_subscriptions: list[Subscription] = []
        self._event_subscriptions: list[EventSubscription] = []
        self._pending_timesync: dict[int, float] = {}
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
            self._event(LinkEventKind.TRANSPORT_ERROR, None, f"{self.transport.url}: {exc}")
        else:
            self._event(LinkEventKind.TRANSPORT_OPENED, None, str(self.transport.url))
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
            self._event(LinkEventKind.TASK_ERROR, None, self.counters.last_error)

    async def _periodic(self, period_s: float, action: Callable[[], None]) -> None:
        while True:
            try:
                action()
            except Exception as exc:
                self.counters.task_errors += 1
                self.counters.last_error = f"{action.__name__}: {type(exc).__name__}: {exc}"
                self._event(LinkEventKind.TASK_ERROR, None, self.counters.last_error)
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
        if sent and self._tlog is not None:
            self._tlog.write(packet)
        return sent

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
        if any(sent) and self._tlog is not None:
            self._tlog.write(packet)
        return all(sent)

    def time_boot_ms(self) -> int:
        """Milliseconds since this link manager started (our time_boot_ms)."""
        return int((self._now() - self._start_s) * 1000.0) & 0xFFFFFFFF

    # -- internals --------------------------------------------------------------------------

    def _event(self, kind: LinkEventKind, system_id: int | None, detail: str = "") -> None:
        event = LinkEvent(kind, system_id, self._now(), detail)
        self.events_history.append(event)
        level = logging.INFO if kind in (LinkEventKind.VEHICLE_FOUND, LinkEventKind.LINK_BACK,
                                         LinkEventKind.TRANSPORT_OPENED,
                                         LinkEventKind.STREAMS_REQUESTED) else logging.WARNING
        log.log(level, "%s system=%s %s", kind.value, system_id, detail)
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
                    attempt, self.config.backoff_initial_s, self.config.backoff_max_s,
                    self.config.backoff_jitter, self._rng))
                attempt += 1
                try:
                    await transport.open()
                except OSError as exc:
                    self._event(LinkEventKind.TRANSPORT_ERROR, None,
                                f"{transport.url} (attempt {attempt}): {exc}")
                    continue
                self.counters.reconnects += 1
                for vehicle in self._vehicles.values():
                    vehicle.needs_streams = True
                self._event(LinkEventKind.TRANSPORT_OPENED, None,
                            f"{transport.url} (attempt {attempt})")
                self._send_heartbeat()
            try:
                data, address = await transport.recv()
            except TransportClosed as exc:
                self._event(LinkEventKind.TRANSPORT_CLOSED, None, str(exc))
                await transport.close()
                continue
            attempt = 0
            try:
                self._on_bytes(data, address)
            except Exception as exc:
                # One bad message must not end the reader: count it and keep reading.
                self.counters.task_errors += 1
                self.counters.last_error = f"link:reader: {type(exc).__name__}: {exc}"
                self._event(LinkEventKind.TASK_ERROR, None, self.counters.last_error)

    def _on_bytes(self, data: bytes, address: Address) -> None:
        now = self._now()
        for msg in self.codec.decode(data):
            if self._tlog is not None:
                self._tlog.write(raw_packet(msg))
            self._on_message(msg, now, address)

    def _on_message(self, msg: MAVLinkMessage, now: float, address: Address) -> None:
        system_id = msg.get_srcSystem()
        vehicle = self._vehicles.get(system_id)
        if vehicle is None:
            vehicle = self._admit(msg, system_id, now, address)
            if vehicle is None:
                return
        elif not vehicle.alive:
            vehicle.alive = True
            vehicle.needs_streams = True
            self._event(LinkEventKind.LINK_BACK, system_id,
                        f"after {now - vehicle.last_rx_s:.1f} s of silence")
        vehicle._on_message(msg, now, address)
        if vehicle.needs_streams:
            vehicle.needs_streams = False
            self.start_task(f"streams:{system_id}", self._request_streams(vehicle))
        msg_type = msg.get_type()
        for sub in self._all_subscriptions:
            if sub.wants(msg_type):
                sub.put(msg)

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
                self._event(LinkEventKind.SYSTEM_REFUSED, system_id, f"{reason}; ignored")
            return None
        vehicle = VehicleLink(self, system_id, now)
        if address is not None and self.transport.url.kind == "udpin":
            for other in self._vehicles.values():
                if address in other.addresses:
                    self._event(LinkEventKind.SYSTEM_ID_CHANGED, system_id,
                                f"system {system_id} speaks from {address[0]}:{address[1]}, "
                                f"the address of system {other.system_id}: renumbered "
                                f"vehicle or a router; their states stay separate")
        self._vehicles[system_id] = vehicle
        self._event(LinkEventKind.VEHICLE_FOUND, system_id,
                    f"first message {msg.get_type()} from component {msg.get_srcComponent()}")
        self.start_task(f"streams:{system_id}", self._request_streams(vehicle))
        return vehicle

    async def _request_streams(self, vehicle: VehicleLink) -> None:
        if not self.config.message_rates_hz:
            return
        results = await vehicle.request_message_rates()
        accepted = sum(r == mavlink2.MAV_RESULT_ACCEPTED for r in results.values())
        self._event(LinkEventKind.STREAMS_REQUESTED, vehicle.system_id,
                    f"{accepted}/{len(results)} accepted: "
                    + ", ".join(f"{n}={'no ack' if r is None else _result_name(r)}"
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
                self._event(LinkEventKind.TASK_ERROR, None, self.counters.last_error)
            fast = rounds < _FAST_TIMESYNC_ROUNDS
            await asyncio.sleep(min(0.25, self.config.timesync_period_s) if fast
                                else self.config.timesync_period_s)

    def _send_timesync(self) -> bool:
        if not any(v.alive for v in self._vehicles.values()):
            return False
        stamp = time.monotonic_ns()
        if len(self._pending_timesync) >= _MAX_PENDING_TIMESYNC:
            self._pending_timesync.pop(next(iter(self._pending_timesync)))
        self._pending_timesync[stamp] = self._now()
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
                self._event(LinkEventKind.LINK_LOST, vehicle.system_id,
                            f"no traffic for {now - vehicle.last_rx_s:.1f} s")
        if (self.transport.url.reopenable and self.transport.is_open and self._vehicles
                and not any(v.alive for v in self._vehicles.values())
                and all(now - v.last_rx_s > timeout for v in self._vehicles.values())
                and now - self._last_reopen_s > timeout):
            self._last_reopen_s = now
            self.start_task("link:reopen", self.transport.close())
