"""Delay, jitter, bandwidth and loss of one simulated radio link, on the simulation clock.

A `DelayLine` is a scheduler: the sender `push`es items stamped with the sim time they were
sent, and the consumer asks `pop_due(t_now_s)` for everything whose arrival time has come.
Nothing here reads a clock or sleeps, so a run at any speed-up (or as fast as possible) sees
exactly the same deliveries for the same seed.

It carries anything: MAVLink messages, packed bytes, telemetry samples. The video sender
pushes one camera frame's MAVLink messages as a *group* (`push_group`), so that a whole frame
can be dropped at once (`frame_drop`, e.g. the camera or encoder skipping a frame) while
single packets are lost independently (`packet_loss`, radio errors), which leaves incomplete
frames for the ground receiver to time out. Telemetry delay (`telemetry_delay_s` in the
scenario) is a `DelayLine` with `LinkConfig(delay_s=telemetry_delay_s)`.

Arrival time of an item pushed at ``t`` of ``size_bytes`` bytes:
``tx_end = max(t, previous tx_end) + size_bytes / bandwidth``  (when a bandwidth is set),
``arrival = tx_end + delay_s + U(0, jitter_s)``, and, with ``preserve_order`` (the default,
as on a serial telemetry radio), never before the previous item's arrival. Jitter is
therefore one-sided: no item arrives sooner than the configured latency.

With a bandwidth, ``queue_bytes`` bounds the transmit queue as a radio's buffer does: the
bytes still waiting at ``t`` are ``(previous tx_end - t) * bandwidth``; an item (a group: all
its bytes) that would not fit beside them is dropped whole, counted in
`LinkStats.items_dropped_queue_full` (groups: ``groups_dropped_queue_full``), and takes no
transmitter time.

The seed's flight tests (3.6) saw about 0.1 s of video delay and its simulations (3.5)
0.33 s; both are expressed as ``delay_s``.
"""

from __future__ import annotations

import dataclasses
import heapq
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Generic, TypeVar

import numpy as np

T = TypeVar("T")


@dataclass(frozen=True)
class LinkConfig:
    """Parameters of one direction of one link.

    delay_s: fixed latency added to every item.
    jitter_s: each item gets an extra delay drawn uniformly from [0, jitter_s].
    frame_drop: probability that a whole group (`DelayLine.push_group`) is discarded.
    packet_loss: probability that any single item is discarded, independently.
    bandwidth_bytes_per_s: link capacity; None means unlimited (no serialisation delay).
    queue_bytes: the transmit queue behind a bandwidth limit (None: unbounded); what does not
        fit is dropped.
    preserve_order: deliver in push order (FIFO radio); False lets jitter reorder items.
    seed: seed of the loss and jitter draws, for reproducible runs.
    """

    delay_s: float = 0.0
    jitter_s: float = 0.0
    frame_drop: float = 0.0
    packet_loss: float = 0.0
    bandwidth_bytes_per_s: float | None = None
    queue_bytes: int | None = None
    preserve_order: bool = True
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("delay_s", "jitter_s"):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0.0:
                raise ValueError(f"LinkConfig.{name} must be finite and >= 0, got {value}")
        for name in ("frame_drop", "packet_loss"):
            value = getattr(self, name)
            if not (0.0 <= value <= 1.0):
                raise ValueError(f"LinkConfig.{name} is a probability in [0, 1], got {value}")
        bw = self.bandwidth_bytes_per_s
        if bw is not None and (not math.isfinite(bw) or bw <= 0.0):
            raise ValueError(f"LinkConfig.bandwidth_bytes_per_s must be > 0 or None, got {bw}")
        if self.queue_bytes is not None and self.queue_bytes <= 0:
            raise ValueError(f"LinkConfig.queue_bytes must be > 0 or None, got {self.queue_bytes}")
        if self.seed < 0:
            raise ValueError(f"LinkConfig.seed must be >= 0, got {self.seed}")


UART_BITS_PER_BYTE = 10
"""Start bit + 8 data bits + stop bit (8N1)."""

DEFAULT_QUEUE_S = 1.0
"""Default queue of a serial link, in seconds of its throughput: what the radio and the
autopilot's UART buffer hold before new packets are dropped."""


def uart_bytes_per_s(baud: int) -> float:
    """Payload throughput of an 8N1 UART at `baud` bits per second: baud / 10 bytes per second."""
    if baud <= 0:
        raise ValueError(f"baud rate must be positive, got {baud}")
    return baud / UART_BITS_PER_BYTE


DEFAULT_VIDEO_QUEUE_S = 0.25
"""Default queue of a video link, in seconds of its throughput. Short on purpose: a frame that
waits is worth less than the next one (the estimator wants fresh bearings, and a late frame
only delays the ones behind it), so a thin video link drops frames rather than delay them. With
a one-second queue, a 500 kbit/s link carried 320x240 frames a second late and the avoidance
flight hit its post."""


def with_bandwidth(base: LinkConfig, bandwidth_bps: float | None,
                   queue_bytes: int | None = None,
                   queue_s: float = DEFAULT_QUEUE_S) -> LinkConfig:
    """`base` limited to `bandwidth_bps` (bits per second, 10 a byte) with a transmit queue of
    `queue_bytes` (None: `queue_s` of the throughput); `base` itself when `bandwidth_bps` is
    None or `base` already has a bandwidth (the more specific setting)."""
    if bandwidth_bps is None or base.bandwidth_bytes_per_s is not None:
        return base
    rate = bandwidth_bps / UART_BITS_PER_BYTE
    queue = queue_bytes if queue_bytes is not None else max(round(rate * queue_s), 1)
    return dataclasses.replace(base, bandwidth_bytes_per_s=rate, queue_bytes=queue)


def uart_link_config(base: LinkConfig, baud: int) -> LinkConfig:
    """`base` with the UART's throughput and a queue of `DEFAULT_QUEUE_S` of it, unless `base`
    already sets a bandwidth (an explicit ``?bandwidth_bps=`` wins) or a queue."""
    bandwidth = base.bandwidth_bytes_per_s or uart_bytes_per_s(baud)
    queue = base.queue_bytes if base.queue_bytes is not None else round(
        bandwidth * DEFAULT_QUEUE_S)
    return dataclasses.replace(base, bandwidth_bytes_per_s=bandwidth, queue_bytes=queue)


@dataclass(frozen=True)
class Delivery(Generic[T]):
    """One item leaving the link: when it was sent, when it arrives, and the item."""

    send_time_s: float
    arrival_time_s: float
    item: T


@dataclass
class LinkStats:
    """Counters of what a `DelayLine` did with the items pushed into it."""

    items_pushed: int = 0
    items_delivered: int = 0
    items_lost: int = 0
    groups_pushed: int = 0
    groups_dropped: int = 0
    items_in_dropped_groups: int = 0
    items_dropped_queue_full: int = 0
    groups_dropped_queue_full: int = 0
    bytes_dropped_queue_full: int = 0


@dataclass(order=True)
class _Scheduled(Generic[T]):
    arrival_time_s: float
    order: int
    send_time_s: float = field(compare=False)
    item: T = field(compare=False)


class DelayLine(Generic[T]):
    """A one-way link: items go in stamped with their send time and come out when due."""

    def __init__(self, config: LinkConfig | None = None) -> None:
        self.config = config if config is not None else LinkConfig()
        self.stats = LinkStats()
        self._rng = np.random.default_rng(self.config.seed)
        self._queue: list[_Scheduled[T]] = []
        self._order = 0
        self._tx_busy_until_s = -math.inf
        self._last_arrival_s = -math.inf
        self._last_send_s = -math.inf

    def __len__(self) -> int:
        """Items in flight (pushed, not lost, not yet popped)."""
        return len(self._queue)

    def push(self, send_time_s: float, item: T, size_bytes: int = 0) -> bool:
        """Send one item at `send_time_s`; False when the link lost it (`packet_loss`)."""
        self._check_send_time(send_time_s)
        self.stats.items_pushed += 1
        if not self._fits(send_time_s, size_bytes):
            self.stats.items_dropped_queue_full += 1
            self.stats.bytes_dropped_queue_full += size_bytes
            return False
        return self._schedule(send_time_s, item, size_bytes)

    def push_group(
        self, send_time_s: float, items: Sequence[T], sizes_bytes: Sequence[int] | None = None
    ) -> int:
        """Send items that live or die together (one video frame); returns how many survive.

        The whole group is dropped with probability `frame_drop`; each surviving item is then
        lost independently with probability `packet_loss`.
        """
        self._check_send_time(send_time_s)
        if sizes_bytes is not None and len(sizes_bytes) != len(items):
            raise ValueError(
                f"push_group: {len(items)} items but {len(sizes_bytes)} sizes were given"
            )
        self.stats.groups_pushed += 1
        self.stats.items_pushed += len(items)
        if self.config.frame_drop > 0.0 and self._rng.random() < self.config.frame_drop:
            self.stats.groups_dropped += 1
            self.stats.items_in_dropped_groups += len(items)
            return 0
        sizes: Sequence[int] = sizes_bytes if sizes_bytes is not None else [0] * len(items)
        if not self._fits(send_time_s, sum(sizes)):
            self.stats.groups_dropped_queue_full += 1
            self.stats.items_dropped_queue_full += len(items)
            self.stats.bytes_dropped_queue_full += sum(sizes)
            return 0
        return sum(
            self._schedule(send_time_s, item, size)
            for item, size in zip(items, sizes, strict=True)
        )

    def queued_bytes(self, t_s: float) -> float:
        """Bytes still waiting for the transmitter at `t_s` (0 without a bandwidth)."""
        bw = self.config.bandwidth_bytes_per_s
        if bw is None:
            return 0.0
        return max(self._tx_busy_until_s - t_s, 0.0) * bw

    def _fits(self, send_time_s: float, size_bytes: int) -> bool:
        limit = self.config.queue_bytes
        if limit is None or self.config.bandwidth_bytes_per_s is None:
            return True
        # A small tolerance: the backlog is a float product of times and a rate.
        return self.queued_bytes(send_time_s) + size_bytes <= limit + 1e-6

    def next_arrival_s(self) -> float | None:
        """Arrival time of the earliest item in flight, or None when the link is empty."""
        return self._queue[0].arrival_time_s if self._queue else None

    def pop_due(self, t_now_s: float) -> list[T]:
        """Items whose arrival time is <= t_now_s, in arrival order, removed from the link."""
        return [d.item for d in self.pop_due_timed(t_now_s)]

    def pop_due_timed(self, t_now_s: float) -> list[Delivery[T]]:
        """Like `pop_due`, with each item's send and arrival times."""
        if not math.isfinite(t_now_s):
            raise ValueError(f"DelayLine.pop_due: t_now_s must be finite, got {t_now_s}")
        out: list[Delivery[T]] = []
        while self._queue and self._queue[0].arrival_time_s <= t_now_s:
            s = heapq.heappop(self._queue)
            out.append(Delivery(s.send_time_s, s.arrival_time_s, s.item))
        self.stats.items_delivered += len(out)
        return out

    def _check_send_time(self, send_time_s: float) -> None:
        if not math.isfinite(send_time_s):
            raise ValueError(f"DelayLine.push: send_time_s must be finite, got {send_time_s}")
        if send_time_s < self._last_send_s:
            raise ValueError(
                f"DelayLine.push: send_time_s={send_time_s} is before the previous push at "
                f"{self._last_send_s}; the sim clock only moves forward"
            )
        self._last_send_s = send_time_s

    def _schedule(self, send_time_s: float, item: T, size_bytes: int) -> bool:
        if size_bytes < 0:
            raise ValueError(f"DelayLine.push: size_bytes must be >= 0, got {size_bytes}")
        cfg = self.config
        # Serialisation happens whether or not the radio then corrupts the packet, so the
        # transmitter is busy for lost items too.
        tx_end = send_time_s
        if cfg.bandwidth_bytes_per_s is not None:
            tx_start = max(send_time_s, self._tx_busy_until_s)
            tx_end = tx_start + size_bytes / cfg.bandwidth_bytes_per_s
            self._tx_busy_until_s = tx_end
        if cfg.packet_loss > 0.0 and self._rng.random() < cfg.packet_loss:
            self.stats.items_lost += 1
            return False
        arrival = tx_end + cfg.delay_s
        if cfg.jitter_s > 0.0:
            arrival += cfg.jitter_s * float(self._rng.random())
        if cfg.preserve_order:
            arrival = max(arrival, self._last_arrival_s)
            self._last_arrival_s = arrival
        heapq.heappush(self._queue, _Scheduled(arrival, self._order, send_time_s, item))
        self._order += 1
        return True
