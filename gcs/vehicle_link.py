"""One vehicle on a link (): its telemetry, subscriptions, clock map and counters,
and its protocols: commands, message rates, parameters, modes, attitude targets, missions
(gcs.link's module docstring)."""

from __future__ import annotations

import asyncio
import functools
import logging
import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.codec import MavlinkCodec, MAVLinkMessage
from gcs.link_types import (
    ATTITUDE_ONLY_TYPE_MASK,
    IGNORE_THROTTLE,
    LIMIT_PARAMETERS,
    PLANE_MODES,
    REBOOT_STEP_BACK_MS,
    AttitudeLimits,
    LinkConfig,
    LinkError,
    LinkEventKind,
    LinkTimeout,
    Subscription,
    message_id,
)
from gcs.timesync import ClockMap, ClockSync
from gcs.transport import Address, Transport
from gcs.vehicle_state import AUTOPILOT_COMPONENT_ID, Telemetry, TelemetryBuilder
from vision.frames import quaternion_from_euler
from wireformat.mission_item import MissionItemInt

log = logging.getLogger("gcs.link")


class ManagerSide(Protocol):
    """What a `VehicleLink` uses of the link that carries it (`gcs.link.LinkManager`)."""

    codec: MavlinkCodec
    config: LinkConfig
    transport: Transport
    pending_timesync: dict[int, float]

    def send(self, msg: MAVLinkMessage, address: Address = None) -> bool: ...

    def time_boot_ms(self) -> int: ...

    def emit_event(self, kind: LinkEventKind, system_id: int | None, detail: str = "") -> None: ...


@dataclass
class VehicleCounters:
    messages: int = 0
    invalid_telemetry: int = 0
    sequence_gaps: int = 0
    clock_suspect: int = 0
    lost_events: int = 0
    stream_requests: int = 0
    last_error: str = ""


CLOCK_CONFIRM_FRAMES = 5
CLOCK_CONFIRM_HEARTBEATS = 2
CLOCK_FORWARD_SLACK_MS = 5000.0
CLOCK_MAX_RATE = 32.0
"""Vehicle milliseconds a local millisecond may carry: a SITL runs up to this much faster than
real time; a stamp further ahead than the slack plus this rate times the local time elapsed is
no clock the vehicle can have had."""


def _on_timeline(last_ms: int, last_local_s: float, time_boot_ms: int, now_s: float) -> bool:
    """Whether `time_boot_ms` (heard at `now_s`) can follow `last_ms` (heard at
    `last_local_s`): not back by more than REBOOT_STEP_BACK_MS, not ahead by more than
    CLOCK_FORWARD_SLACK_MS + CLOCK_MAX_RATE * elapsed local ms."""
    elapsed_ms = max(0.0, now_s - last_local_s) * 1000.0
    step = time_boot_ms - last_ms
    return -REBOOT_STEP_BACK_MS <= step <= CLOCK_FORWARD_SLACK_MS + CLOCK_MAX_RATE * elapsed_ms


@dataclass
class _SuspectClock:
    last_ms: int
    last_local_s: float
    frames: int = 1
    heartbeats: int = 0


class VehicleLink:
    """Everything the ground station knows about one system id, and its protocols."""

    def __init__(self, manager: ManagerSide, system_id: int, now_s: float) -> None:
        self.manager = manager
        self.system_id = system_id
        self.counters = VehicleCounters()
        self.first_seen_s = now_s
        self.last_rx_s = now_s
        self.alive = True
        self.addresses: set[tuple[str, int]] = set()
        self.address: Address = None
        """Where this vehicle is answered (udpin links): its locked address once locked."""
        self.locked_address: Address = None
        """The one address frames of this system id are accepted from (gcs.link: peer
        locking; None before the first HEARTBEAT, and on tcp/serial links)."""
        self._builder = TelemetryBuilder(system_id)
        self._subscriptions: list[Subscription] = []
        self._next_seq: dict[int, int] = {}
        self._clock = ClockSync(manager.config.timesync)
        self._last_time_boot_ms = -1
        self._last_time_local_s = 0.0
        self._suspect: _SuspectClock | None = None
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

    def _on_message(self, msg: MAVLinkMessage, now_s: float, address: Address) -> bool:
        """Take one frame of this vehicle; False when its clock refused it (a suspect time:
        `_clock_accepts`), so that it reaches no subscriber, the link's or the manager's."""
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
        if msg_type == "HEARTBEAT" and self._suspect is not None:
            self._suspect.heartbeats += 1
        time_boot_ms = getattr(msg, "time_boot_ms", None)
        if (isinstance(time_boot_ms, int) and component == AUTOPILOT_COMPONENT_ID
                and not self._clock_accepts(time_boot_ms, now_s)):
            return False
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
        return True

    def _clock_accepts(self, time_boot_ms: int, now_s: float) -> bool:
        """Whether a frame stamped `time_boot_ms` may reach telemetry and subscribers.

        A stamp that goes back by more than `REBOOT_STEP_BACK_MS`, or forward by more than
        `clock_jump_bound_ms` of the local time elapsed, starts a suspect timeline: its frames
        are dropped and counted (`clock_suspect`) until `CLOCK_CONFIRM_FRAMES` consecutive
        frames and `CLOCK_CONFIRM_HEARTBEATS` HEARTBEATs followed it with no frame on the old
        timeline between (the vehicle really rebooted, or its clock really moved); then it is
        adopted (VEHICLE_REBOOTED when it went back). A frame on the old timeline ends it."""
        last = self._last_time_boot_ms
        if last < 0:
            self._last_time_boot_ms, self._last_time_local_s = time_boot_ms, now_s
            return True
        if _on_timeline(last, self._last_time_local_s, time_boot_ms, now_s):
            self._last_time_boot_ms, self._last_time_local_s = time_boot_ms, now_s
            self._suspect = None
            return True
        self.counters.clock_suspect += 1
        suspect = self._suspect
        if suspect is None or not _on_timeline(suspect.last_ms, suspect.last_local_s,
                                               time_boot_ms, now_s):
            self._suspect = _SuspectClock(time_boot_ms, now_s)
            self.manager.emit_event(LinkEventKind.CLOCK_SUSPECT, self.system_id,
                                    f"time_boot_ms {last} -> {time_boot_ms}: suspect until "
                                    f"confirmed, frames dropped")
            return False
        suspect.last_ms, suspect.last_local_s = time_boot_ms, now_s
        suspect.frames += 1
        if (suspect.frames < CLOCK_CONFIRM_FRAMES
                or suspect.heartbeats < CLOCK_CONFIRM_HEARTBEATS):
            return False
        self._suspect = None
        self._last_time_boot_ms, self._last_time_local_s = time_boot_ms, now_s
        if time_boot_ms < last:
            self.manager.emit_event(LinkEventKind.VEHICLE_REBOOTED, self.system_id,
                                    f"time_boot_ms went back from {last} to {time_boot_ms} "
                                    f"(confirmed by {suspect.frames} frames)")
            self.needs_streams = True
        else:
            self.manager.emit_event(LinkEventKind.CLOCK_SUSPECT, self.system_id,
                                    f"time_boot_ms jump {last} -> {time_boot_ms} confirmed "
                                    f"by {suspect.frames} frames: adopted")
        return True

    def _on_timesync(self, msg: MAVLinkMessage, now_s: float) -> None:
        if msg.tc1 == 0:
            if self.manager.config.answer_timesync_requests:
                self.answer_timesync(msg)
            return
        stamp = int(msg.ts1)
        sent_s = self.manager.pending_timesync.get(stamp)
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
                    mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, (message_id(name), 1e6 / rate))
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
                                            f"{_mode_name(target)}: {result_name(reply.result)}")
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
            IGNORE_THROTTLE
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
        for item in items:
            item.require_finite()  # the vehicle would refuse it half-way through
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
                    items.append(MissionItemInt.from_message(reply))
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


def result_name(value: int) -> str:
    return _enum_name("MAV_RESULT", value)


def _mission_result_name(value: int) -> str:
    return _enum_name("MAV_MISSION_RESULT", value)
