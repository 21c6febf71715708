"""Lockstep (sitl.lockstep): the simulation holds at the end of each step until every ground
station in lockstep has answered its TIMESYNC request, so a slow or paused ground station
cannot change what the aircraft does; a silent one is dropped and counted."""

from __future__ import annotations

import socket
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl.lockstep import Lockstep
from tests.sitl.mavlink_harness import GCS_COMPID, GCS_SYSID, free_port, sitl_process


class FakeClock:
    def __init__(self) -> None:
        self.now_s = 0.0

    def __call__(self) -> float:
        return self.now_s


class FakeLink:
    """A link whose ground station answers each request `answer_after_reads` reads after it
    was sent (None: never), and also answers some other request every read."""

    def __init__(self, link_id: int, lockstep: Lockstep, clock: FakeClock,
                 answer_after_reads: int | None) -> None:
        self.link_id = link_id
        self.lockstep = lockstep
        self.clock = clock
        self.answer_after_reads = answer_after_reads
        self.requests: list[int] = []
        self._pending: list[list[int]] = []  # [stamp, reads since sent]
        self.foreign_consumed = 0

    def pack(self, msg: mav.MAVLink_message, compid: int) -> bytes:
        assert msg.get_type() == "TIMESYNC" and msg.tc1 == 0
        self.requests.append(int(msg.ts1))
        if all(p[0] != int(msg.ts1) for p in self._pending):
            self._pending.append([int(msg.ts1), 0])
        return b"request"

    def send_now(self, data: bytes) -> None:
        assert data == b"request"

    def fileno(self) -> int | None:
        return None

    def read(self) -> None:
        self.clock.now_s += 0.01
        self.foreign_consumed += self.lockstep.on_reply(self.link_id, 12345)
        for pending in list(self._pending):
            pending[1] += 1
            if self.answer_after_reads is not None and pending[1] >= self.answer_after_reads:
                self._pending.remove(pending)
                self.lockstep.on_reply(self.link_id, pending[0])


def _lockstep_with(links_spec: list[int | None]) -> tuple[Lockstep, list[FakeLink], FakeClock]:
    clock = FakeClock()
    lockstep = Lockstep(timeout_s=1.0, join_timeout_s=3.0, monotonic=clock)
    links = [FakeLink(i, lockstep, clock, n) for i, n in enumerate(links_spec)]
    return lockstep, links, clock


def _read_all(links: list[FakeLink]) -> None:
    for link in links:
        link.read()


def test_the_first_step_waits_for_a_ground_station_to_join() -> None:
    lockstep, links, clock = _lockstep_with([5])
    lockstep.end_step(0.02, links, lambda: _read_all(links))
    assert lockstep.members == {0} and lockstep.counters.joined == 1
    assert clock.now_s == pytest.approx(0.05)
    assert links[0].requests[0] == 20_000_000  # ts1: the vehicle's clock in ns


def test_each_step_holds_until_every_member_answered_and_ignores_foreign_answers() -> None:
    lockstep, links, clock = _lockstep_with([2, 7])
    lockstep.end_step(0.02, links, lambda: _read_all(links))
    assert lockstep.members == {0}  # the join ends with the first answer
    t_s = 0.02
    while lockstep.members != {0, 1} and t_s < 0.2:
        t_s += 0.02
        lockstep.end_step(t_s, links, lambda: _read_all(links))
    # link 1's late answer to an earlier request made it a member
    assert lockstep.members == {0, 1}
    lockstep.end_step(t_s + 0.02, links, lambda: _read_all(links))  # its answers catch up
    before = clock.now_s
    lockstep.end_step(t_s + 0.04, links, lambda: _read_all(links))
    # held until the slower member answered this step's request (7 reads of 2 links)
    assert clock.now_s - before == pytest.approx(0.14)
    assert all(link.foreign_consumed == 0 for link in links)
    assert lockstep.counters.timeouts == 0


def test_a_silent_member_is_dropped_after_the_timeout_and_counted() -> None:
    lockstep, links, clock = _lockstep_with([1])
    lockstep.end_step(0.02, links, lambda: _read_all(links))
    links[0].answer_after_reads = None  # the ground station stops answering (paused, gone)
    before = clock.now_s
    lockstep.end_step(0.04, links, lambda: _read_all(links))
    assert clock.now_s - before == pytest.approx(1.0, abs=0.02)
    assert lockstep.members == set() and lockstep.counters.timeouts == 1
    before = clock.now_s
    lockstep.end_step(0.06, links, lambda: _read_all(links))
    assert clock.now_s - before < 0.05  # no more holding: paced by --speedup alone


def test_nobody_answering_the_join_lets_the_run_go_on_after_the_join_timeout() -> None:
    lockstep, links, clock = _lockstep_with([None])
    lockstep.end_step(0.02, links, lambda: _read_all(links))
    assert clock.now_s == pytest.approx(3.0, abs=0.02)
    assert lockstep.members == set() and lockstep.counters.joined == 0


def test_a_hold_ends_uncounted_once_the_run_is_stopping() -> None:
    lockstep, links, clock = _lockstep_with([1])
    lockstep.end_step(0.02, links, lambda: _read_all(links))
    links[0].answer_after_reads = None
    before = clock.now_s
    lockstep.end_step(0.04, links, lambda: _read_all(links),
                      stopping=lambda: clock.now_s >= before + 0.3)
    assert clock.now_s - before == pytest.approx(0.3, abs=0.015)  # not the 1 s timeout
    assert lockstep.members == {links[0].link_id} and lockstep.counters.timeouts == 0


def test_bad_timeouts_are_refused() -> None:
    with pytest.raises(ValueError, match="timeout_s"):
        Lockstep(timeout_s=0.0)


def _recv_times(sock: socket.socket, parser: mav.MAVLink, seconds: float,
                answer: bool) -> tuple[list[int], int]:
    """(time_boot_ms of the ATTITUDE messages received for `seconds`, the vehicle time in ms
    of the last TIMESYNC request answered); requests are answered when `answer`."""
    seen: list[int] = []
    last_answered_ms = -1
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        sock.settimeout(max(0.01, deadline - time.monotonic()))
        try:
            data, address = sock.recvfrom(65536)
        except TimeoutError:
            continue
        for msg in parser.parse_buffer(data) or []:
            if msg.get_type() == "ATTITUDE":
                seen.append(int(msg.time_boot_ms))
            elif msg.get_type() == "TIMESYNC" and msg.tc1 == 0 and answer:
                sock.sendto(parser.timesync_encode(time.monotonic_ns(), msg.ts1).pack(parser),
                            address)
                last_answered_ms = int(msg.ts1) // 1_000_000
    return seen, last_answered_ms


@pytest.mark.integration
@pytest.mark.timeout(120)
def test_a_sitl_process_in_lockstep_holds_its_clock_while_the_ground_station_is_silent(
        tmp_path: Path) -> None:
    port = free_port(socket.SOCK_DGRAM)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", port))
        parser = mav.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
        parser.robust_parsing = True
        # As fast as possible: only the ground station's answers pace the simulation.
        with sitl_process(tmp_path, [f"udpout:127.0.0.1:{port}"], speedup=0.0,
                          extra_args=("--lockstep",)) as sitl:
            last_ms = -1
            deadline = time.monotonic() + 60.0
            while last_ms < 1000 and time.monotonic() < deadline:
                _, last_ms = _recv_times(sock, parser, 0.5, answer=True)
            assert last_ms >= 1000  # it runs while answered
            held, _ = _recv_times(sock, parser, 2.0, answer=False)
            # The step after the last answer may end; then the clock stands still (for the
            # lockstep timeout, 5 s) although the run is unpaced.
            assert held == [] or max(held) <= last_ms + 20
            resumed, resumed_ms = _recv_times(sock, parser, 1.0, answer=True)
            assert resumed and resumed_ms > last_ms + 100
            # Stopped while it holds for an answer: the hold ends at the SIGTERM, uncounted,
            # instead of waiting out the timeout and calling the ground station silent.
            _recv_times(sock, parser, 0.3, answer=False)
            report = sitl.stop()
    assert report["ended_by"] == "sigterm"
    assert report["lockstep_joined"] == 1 and report["lockstep_timeouts"] == 0
    assert report["lockstep_steps_waited"] > 50
