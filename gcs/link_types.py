"""What the link's parts share: the SET_ATTITUDE_TARGET mask, the limit parameters, ArduPlane's
modes, the link's errors and events, its configuration, message and event subscriptions and
the attitude limits (gcs.link's module docstring). The mission item form both ends use is
`wireformat.mission_item.MissionItemInt`."""

from __future__ import annotations

import asyncio
import contextlib
import ipaddress
import math
import random
from collections import OrderedDict
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from types import MappingProxyType, TracebackType

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.codec import CodecConfig, MAVLinkMessage
from gcs.timesync import TimeSyncConfig
from gcs.transport import (
    parse_transport_url,
)

ATTITUDE_ONLY_TYPE_MASK = 71
"""SET_ATTITUDE_TARGET type_mask: ignore body roll, pitch and yaw rates (1+2+4) and throttle
(64); the attitude quaternion is the setpoint."""
IGNORE_THROTTLE = 64

LIMIT_PARAMETERS: tuple[str, str, str] = ("ROLL_LIMIT_DEG", "PTCH_LIM_MAX_DEG",
                                          "PTCH_LIM_MIN_DEG")

DEFAULT_MESSAGE_RATES_HZ: Mapping[str, float] = MappingProxyType({
    "ATTITUDE": 20.0, "GLOBAL_POSITION_INT": 10.0, "VFR_HUD": 4.0, "WIND": 2.0,
    "SYS_STATUS": 1.0,
})

PLANE_MODES: Mapping[str, int] = MappingProxyType(
    {name: number for number, name in mavutil.mode_mapping_apm.items()})
"""ArduPlane custom modes by name (AUTO 10, RTL 11, LOITER 12, GUIDED 15 ...)."""

MAX_PENDING_TIMESYNC = 32
FAST_TIMESYNC_ROUNDS = 12
REBOOT_STEP_BACK_MS = 1000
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
    CLOCK_SUSPECT = "clock_suspect"
    PEER_LOCKED = "peer_locked"
    PEER_CHANGED = "peer_changed"
    PEER_REFUSED = "peer_refused"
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


def parse_peer_address(text: str) -> tuple[str, int]:
    """``(host, port)`` of a ``HOST:PORT`` peer address (a numeric IPv4/IPv6 host, as the
    socket reports senders); ValueError naming the problem otherwise."""
    host, sep, port_text = text.strip().rpartition(":")
    try:
        port = int(port_text)
        packed = ipaddress.ip_address(host.strip("[]"))
    except ValueError:
        raise ValueError(f"peer address {text!r}: expected NUMERIC_HOST:PORT, "
                         f"e.g. 192.168.1.20:14555") from None
    if not sep or not 1 <= port <= 65535:
        raise ValueError(f"peer address {text!r}: port must be 1..65535")
    return str(packed), port


def unsafe_link_warning(config: LinkConfig) -> str | None:
    """Why an unsigned link is open to a third party (None when signed, or when every end is
    on this machine's loopback): docs/gcs-link.md, which links need signing."""
    if config.codec.signing is not None:
        return None
    url = parse_transport_url(config.url)
    if url.kind == "serial":
        return (f"{url} is unsigned: anyone on the radio's channel can speak as the vehicle; "
                f"set signing_key_file")
    if answers_locally(config.url):
        return None
    locked = ("its frames are only accepted from " + config.peer_address
              if config.peer_address is not None
              else "replies follow whoever speaks last" if config.follow_sender
              else "it locks onto the first HEARTBEAT of each system id")
    return (f"{url} is unsigned and reachable from the network ({locked}); a forged source "
            f"address defeats that: set signing_key_file")


LOCAL_BACKOFF_MAX_S = 2.0
"""Reconnection waits of a link that answers locally (loopback, a serial device) stop growing
here: a refused connection there costs nothing, and an 8 s cap left the vehicle unheard for
8.5 s after it was back (issue 21)."""


def answers_locally(url_text: str) -> bool:
    """Whether the link's far end is on this machine: a loopback host, or a serial device."""
    url = parse_transport_url(url_text)
    if url.kind == "serial":
        return True
    try:
        return ipaddress.ip_address(url.host.strip("[]")).is_loopback
    except ValueError:
        return url.host == "localhost"


class WarningGate:
    """Which repeats of a warning to let through: the first of each key, then at most one
    every `period_s` carrying the count suppressed since; at most `max_keys` keys are kept
    (the least recently seen forgotten), so a flood of new keys cannot grow memory."""

    def __init__(self, period_s: float = 10.0, max_keys: int = 64) -> None:
        if not (math.isfinite(period_s) and period_s > 0.0) or max_keys < 1:
            raise ValueError("WarningGate needs period_s > 0 and max_keys >= 1")
        self.period_s = period_s
        self.max_keys = max_keys
        self._keys: OrderedDict[object, tuple[float, int]] = OrderedDict()
        self.suppressed = 0

    def admit(self, key: object, now_s: float) -> int | None:
        """None to stay silent; otherwise how many of `key` were suppressed before this one."""
        last = self._keys.pop(key, None)
        if last is not None and now_s - last[0] < self.period_s:
            self._keys[key] = (last[0], last[1] + 1)
            self.suppressed += 1
            return None
        self._keys[key] = (now_s, 0)
        while len(self._keys) > self.max_keys:
            self._keys.popitem(last=False)
        return 0 if last is None else last[1]


def message_id(name: str) -> int:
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
    peer_address: ``HOST:PORT`` the vehicles of this UDP link speak from; frames from anywhere
        else are refused (None: each system id locks onto the address of its first HEARTBEAT).
    follow_sender: answer each system id wherever it last spoke from (the old ``udpin``
        behaviour; any host that can reach the port can then take the link: opt-in).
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
    peer_address: str | None = None
    follow_sender: bool = False

    def __post_init__(self) -> None:
        url = parse_transport_url(self.url)
        if self.peer_address is not None:
            if url.kind not in ("udpin", "udpout"):
                raise ValueError(f"LinkConfig.peer_address is for UDP links; {url.kind} has "
                                 f"one peer by construction")
            if self.follow_sender:
                raise ValueError("LinkConfig.peer_address and follow_sender exclude each other")
            parse_peer_address(self.peer_address)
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
            message_id(name)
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
