"""Lockstep with the ground station: the simulation does not run ahead of the daemon.

In a `gcs fly` flight the SITL and the daemon share the machine's cores. Paced by the wall clock
alone, a loaded machine lets the simulated aircraft fly on while the daemon is still planning or
segmenting a frame, so the outcome of a test flight would depend on the machine's load. With
``sitl run --lockstep`` the vehicle ends every control step with a TIMESYNC request (ts1 = its own
clock in nanoseconds, as ArduPilot's requests carry) sent at once, past the link model, and does
not start the next step before every ground station in lockstep has answered it. The daemon
answers a vehicle's TIMESYNC request only after it has processed every message it received
before it (`gcs.daemon`), so an answer means that what the vehicle delivered up to this step has
been consumed and every reply to it has been sent. Those replies are read while waiting and enter
the uplink model stamped with this step's time, the same time whatever the load.

A ground station joins the lockstep by answering a request, even late (an answer to one of the
last few requests counts for joining). The first step waits up to
`join_timeout_s` of wall time for one to answer, so the flight starts with the daemon listening.
One that stays silent for `timeout_s` (stopped, crashed, or not in lockstep at all) leaves the
lockstep, is counted, and the simulation goes on paced by ``--speedup`` alone.

A hold also ends, uncounted, once the run is asked to stop (SIGTERM, SIGINT, a collision):
a ground station that has stopped answering because it is itself shutting down must not keep the
SITL waiting out the timeout, nor be reported as a lockstep failure.
"""

from __future__ import annotations

import math
import select
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

from pymavlink.dialects.v20 import ardupilotmega as mav

# While holding, the request is repeated: a datagram sent before the daemon bound its port, or
# lost on the way, would otherwise hold the step until the timeout.
_RESEND_S = 0.1
# How many past requests a late answer may belong to and still make its sender a member.
_RECENT_REQUESTS = 16


class LockstepLink(Protocol):
    """What the lockstep needs of a ground-station link (`sitl.mavlink_vehicle.GcsLink`)."""

    link_id: int

    def pack(self, msg: mav.MAVLink_message, compid: int) -> bytes: ...

    def send_now(self, data: bytes) -> None: ...

    def fileno(self) -> int | None: ...


@dataclass
class LockstepCounters:
    """Figures for the report: steps held, wall time spent holding, links that timed out."""

    steps_waited: int = 0
    wait_wall_s: float = 0.0
    joined: int = 0
    timeouts: int = 0

    def as_report(self) -> dict[str, float | int]:
        return {"lockstep_steps_waited": self.steps_waited,
                "lockstep_wait_wall_s": round(self.wait_wall_s, 3),
                "lockstep_joined": self.joined, "lockstep_timeouts": self.timeouts}


class Lockstep:
    """The hold at the end of each step; `on_reply` is fed every TIMESYNC answer the vehicle
    parses, `end_step` sends the request and waits."""

    def __init__(self, timeout_s: float = 5.0, join_timeout_s: float = 30.0,
                 component_id: int = 1,
                 monotonic: Callable[[], float] = time.monotonic) -> None:
        for name, value in (("timeout_s", timeout_s), ("join_timeout_s", join_timeout_s)):
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"lockstep {name} must be positive, got {value}")
        self.timeout_s = timeout_s
        self.join_timeout_s = join_timeout_s
        self.component_id = component_id
        self._monotonic = monotonic
        self.members: set[int] = set()
        self.counters = LockstepCounters()
        self._stamp: int | None = None
        self._recent: deque[int] = deque(maxlen=_RECENT_REQUESTS)
        self._answered: set[int] = set()
        self._joining = True

    def on_reply(self, link_id: int, ts1: int) -> bool:
        """Note a TIMESYNC answer from `link_id`; True when it answered our request (and is
        consumed here), False for any other answer."""
        if ts1 not in self._recent:
            return False
        if ts1 == self._stamp:
            self._answered.add(link_id)
        if link_id not in self.members:
            self.members.add(link_id)
            self.counters.joined += 1
        return True

    def end_step(self, time_s: float, links: Sequence[LockstepLink],
                 read: Callable[[], None],
                 stopping: Callable[[], bool] = lambda: False) -> None:
        """Request an answer from every link for the step ending at `time_s` and hold until the
        members have answered; `read` reads every link once (feeding `on_reply`). The hold ends
        early, and nobody is counted silent, once `stopping()` is true (the run is ending)."""
        self._stamp = round(time_s * 1e9)
        self._recent.append(self._stamp)
        self._answered = set()
        request = mav.MAVLink_timesync_message(0, self._stamp)
        self._send(request, links)
        start = self._monotonic()
        if self._joining:
            self._hold(links, read, start + self.join_timeout_s, request,
                       done=lambda: bool(self._answered) or stopping())
            self._joining = False
        elif self.members:
            self._hold(links, read, start + self.timeout_s, request,
                       done=lambda: self.members <= self._answered or stopping())
            silent = self.members - self._answered
            if silent and not stopping():
                self.counters.timeouts += len(silent)
                self.members -= silent
        self.counters.steps_waited += 1
        self.counters.wait_wall_s += self._monotonic() - start

    def _send(self, request: mav.MAVLink_message, links: Sequence[LockstepLink]) -> None:
        for link in links:
            link.send_now(link.pack(request, self.component_id))

    def _hold(self, links: Sequence[LockstepLink], read: Callable[[], None], deadline: float,
              request: mav.MAVLink_message, done: Callable[[], bool]) -> None:
        next_resend = self._monotonic() + _RESEND_S
        read()
        while not done():
            now = self._monotonic()
            if now >= deadline:
                return
            if now >= next_resend:
                self._send(request, links)
                next_resend = now + _RESEND_S
            wait_s = max(min(deadline, next_resend) - now, 0.0)
            fds = [fd for fd in (link.fileno() for link in links) if fd is not None]
            try:
                if fds:
                    select.select(fds, [], [], wait_s)
                else:
                    time.sleep(min(wait_s, 0.01))
            except (OSError, ValueError):
                time.sleep(min(wait_s, 0.01))  # a socket closed under us: read() drops it
            read()
