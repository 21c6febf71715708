"""Between the daemon's links and its pipelines: the one bounded inbox every link's pump fills
and the pipeline task empties (`Inbox`: the oldest message dropped when full, the stale copies
of `FRESHEST_ONLY` telemetry skipped after a stall), and the ticks that wake the tasks acting
at a point of the message stream (`PipelineTicks`)."""

from __future__ import annotations

import asyncio
import contextlib
from collections import deque
from dataclasses import dataclass, field

from gcs.codec import MAVLinkMessage

INBOX_SIZE = 4096


FRESHEST_ONLY = frozenset({"ATTITUDE", "GLOBAL_POSITION_INT"})
"""Telemetry a newer copy of which makes an older one worthless: after a stall the pipeline
skips every one of these with a later one of its vehicle already in the inbox, so it computes
one setpoint from the newest state instead of one for each queued ATTITUDE. Ordered by the
vehicle's clock (the link only passes sane times); in lockstep the inbox never holds two."""


@dataclass
class Inbox:
    """The messages of every link in arrival order, `INBOX_SIZE` at most; `wake` is set when one
    arrives, `stop` is the daemon's stop request."""

    stop: asyncio.Event = field(default_factory=asyncio.Event)
    messages: deque[MAVLinkMessage] = field(
        default_factory=lambda: deque(maxlen=INBOX_SIZE))
    wake: asyncio.Event = field(default_factory=asyncio.Event)
    # (system id, message type) -> time_boot_ms of the latest such message put in the inbox.
    newest_ms: dict[tuple[int, str], int] = field(default_factory=dict)

    def put(self, msg: MAVLinkMessage) -> MAVLinkMessage | None:
        """Queue `msg`; the oldest message, dropped to make room for it (None: none was)."""
        dropped = self.messages[0] if len(self.messages) == self.messages.maxlen else None
        msg_type = msg.get_type()
        if msg_type in FRESHEST_ONLY:
            self.newest_ms[(msg.get_srcSystem(), msg_type)] = msg.time_boot_ms
        self.messages.append(msg)
        self.wake.set()
        return dropped

    def is_stale(self, msg: MAVLinkMessage) -> bool:
        """`msg` is FRESHEST_ONLY telemetry with a newer copy of its vehicle queued behind it."""
        msg_type = msg.get_type()
        return (msg_type in FRESHEST_ONLY and msg.time_boot_ms
                < self.newest_ms.get((msg.get_srcSystem(), msg_type), -1))


class PipelineTicks:
    """Wakes the tasks that act on the pipeline's state (mission uploads) each time the
    pipeline has consumed messages, so they act at a point of the message stream rather than
    at a moment of the wall clock."""

    def __init__(self) -> None:
        self._event = asyncio.Event()

    def notify(self) -> None:
        self._event.set()
        self._event = asyncio.Event()

    async def wait(self, timeout_s: float) -> None:
        """Until the next notify, or `timeout_s` of wall time at most."""
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(self._event.wait(), timeout_s)
