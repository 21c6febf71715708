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

The seed's flight tests (3.6) saw about 0.1 s of video delay and its simulations (3.5)
0.33 s; both are expressed as ``delay_s``.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Iterable, Sequence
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
    preserve_order: deliver in push order (FIFO radio); False lets jitter reorder items.
    seed: seed of the loss and jitter draws, for reproducible runs.
    """

    delay_s: float = 0.0
    jitter_s: float = 0.0
    frame_drop: float = 0.0
    packet_loss: float = 0.0
    bandwidth_bytes_per_s: float | None = None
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
        if self.seed < 0:
            raise ValueError(f"LinkConfig.seed must be >= 0, got {self.seed}")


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
        sizes: Iterable[int] = sizes_bytes if sizes_bytes is not None else [0] * len(items)
        return sum(
            self._schedule(send_time_s, item, size)
            for item, size in zip(items, sizes, strict=True)
        )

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
