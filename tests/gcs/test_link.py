"""The link layer against real processes: the bundled SITL and a minimal peer, over UDP/TCP.

Every test here starts subprocesses and talks to them over 127.0.0.1 sockets.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import math
import random
import signal
import socket
import subprocess
import sys
import time
from collections.abc import AsyncIterator, Iterator
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.codec import MavlinkCodec, raw_packet
from gcs.link import (
    LinkConfig,
    LinkError,
    LinkEventKind,
    LinkManager,
    MissionItemInt,
    Subscription,
    VehicleLink,
    backoff_delay_s,
)
from gcs.tlog import read_tlog
from gcs.transport import UdpTransport
from vision.frames import quaternion_from_euler

ROOT = Path(__file__).resolve().parents[2]
PEER = Path(__file__).with_name("mavlink_peer.py")
SCENARIO = ROOT / "examples" / "square.toml"


@contextlib.contextmanager
def process(args: list[str]) -> Iterator[subprocess.Popen[bytes]]:
    proc = subprocess.Popen(args, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        yield proc
    finally:
        proc.terminate()
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
        if proc.stdout is not None:
            proc.stdout.close()


def sitl(port: int, report_dir: Path, sysid: int = 1, speedup: float = 5.0,
         options: str = "") -> list[str]:
    return [sys.executable, "-m", "sitl", "run", "--scenario", str(SCENARIO), "--mavlink",
            f"udpout:127.0.0.1:{port}{options}", "--speedup", str(speedup), "--sysid",
            str(sysid), "--report-dir", str(report_dir)]


async def found(link: LinkManager, proc: subprocess.Popen[bytes], system_id: int,
                timeout_s: float = 20.0) -> VehicleLink:
    """The vehicle once heard; on failure, the process's own output says why."""
    try:
        return await link.wait_vehicle(system_id, timeout_s=timeout_s)
    except TimeoutError:
        output = b""
        if proc.poll() is not None and proc.stdout is not None:
            output = proc.stdout.read()[-2000:]
        raise AssertionError(f"system {system_id} never heard (exit {proc.poll()}): "
                             f"{output.decode(errors='replace')}") from None


def local_port(link: LinkManager) -> int:
    assert isinstance(link.transport, UdpTransport)
    return link.transport.local_port


@contextlib.asynccontextmanager
async def udp_link(**kwargs: object) -> AsyncIterator[LinkManager]:
    config = LinkConfig("udpin:127.0.0.1:0", seed=1, **kwargs)  # type: ignore[arg-type]
    async with LinkManager(config) as link:
        yield link


@pytest.mark.integration
@pytest.mark.slow
async def test_sitl_limits_modes_attitude_following_and_tlog(tmp_path: Path) -> None:
    tlog = tmp_path / "link.tlog"
    async with udp_link(tlog_path=tlog) as link:
        events = link.events()
        with process(sitl(local_port(link), tmp_path / "sitl")) as proc:
            vehicle = await found(link, proc, 1)
            await events.wait_for(LinkEventKind.STREAMS_REQUESTED, 1, timeout_s=10.0)
            assert all(r == mavlink2.MAV_RESULT_ACCEPTED for r in vehicle.stream_results.values())
            t = await vehicle.wait_telemetry(
                lambda t: t.attitude is not None and t.position is not None
                and t.air_data is not None and t.heartbeat is not None, timeout_s=10.0)
            assert t.mode_name == "AUTO" and t.air_data is not None
            assert t.air_data.airspeed_mps > 10.0

            limits = await vehicle.read_attitude_limits()
            assert 0.0 < limits.roll_max_rad < math.radians(90.0)
            assert limits.pitch_min_rad < 0.0 < limits.pitch_max_rad

            await vehicle.set_mode("GUIDED")
            assert vehicle.telemetry.mode_name == "GUIDED"
            setpoint_rad = min(math.radians(20.0), 0.5 * limits.roll_max_rad)
            with vehicle.subscribe({"ATTITUDE"}) as attitudes:
                rolls: list[float] = []
                for _ in range(120):  # 6 s of wall clock at 20 Hz
                    vehicle.send_attitude_target(setpoint_rad, 0.0)
                    await asyncio.sleep(0.05)
                    while (msg := attitudes.get_nowait()) is not None:
                        rolls.append(msg.roll)
                    if len(rolls) > 20 and all(abs(r - setpoint_rad) < math.radians(2.0)
                                               for r in rolls[-20:]):
                        break
            assert all(abs(r - setpoint_rad) < math.radians(2.0) for r in rolls[-20:]), \
                f"last rolls (deg) {[round(math.degrees(r), 1) for r in rolls[-20:]]}"

            await vehicle.set_mode("AUTO")
            assert vehicle.telemetry.mode_name == "AUTO"

            assert t.position is not None
            lat, lon = t.position.latitude_deg, t.position.longitude_deg
            home = MissionItemInt.waypoint(lat, lon, 0.0)
            square = [MissionItemInt.waypoint(lat + dn * 0.003, lon + de * 0.004, 120.0)
                      for dn, de in ((1, 0), (1, 1), (0, 1))]
            await vehicle.upload_mission([home, *square])
            downloaded = await vehicle.download_mission()
            assert [(i.command, i.x, i.y, i.z) for i in downloaded[1:]] == \
                [(i.command, i.x, i.y, i.z) for i in square]
            bad = MissionItemInt(mavlink2.MAV_CMD_NAV_WAYPOINT, x=950_000_000, y=0, z=100.0)
            with pytest.raises(LinkError, match="MAV_MISSION_INVALID_PARAM5_X"):
                await vehicle.upload_mission([home, bad])
            # A NaN item is the wire's to carry (the SITL refuses it with INVALID_PARAM7), but
            # the ground station never sends one: refused before the MISSION_COUNT.
            with pytest.raises(ValueError, match="z must be finite"):
                await vehicle.upload_mission([home, MissionItemInt(
                    mavlink2.MAV_CMD_NAV_WAYPOINT, x=home.x, y=home.y, z=float("nan"))])
            assert [(i.x, i.y) for i in (await vehicle.download_mission())[1:]] == \
                [(i.x, i.y) for i in square]
            with pytest.raises(ValueError, match="unknown ArduPlane mode"):
                await vehicle.set_mode("GUIDD")

            for _ in range(50):
                clock = vehicle.clock_map
                if clock is not None and clock.samples >= 6:
                    break
                await asyncio.sleep(0.1)
            # The SITL's clock runs --speedup 5 times faster than ours.
            assert clock is not None and clock.rate == pytest.approx(5.0, rel=0.1)
            assert t.attitude is not None
            assert clock.local_s_from_time_boot_ms(t.attitude.time_boot_ms) < link._now()
    ours = [(r.msg.get_type(), r.msg.get_srcSystem(), r.direction, raw_packet(r.msg))
            for r in read_tlog(tlog)]
    conn = mavutil.mavlink_connection(str(tlog))
    theirs = []
    while (msg := conn.recv_match()) is not None:
        theirs.append((msg.get_type(), msg.get_srcSystem(), raw_packet(msg)))
    assert [(a, b, c) for a, b, _, c in ours] == theirs
    records = list(read_tlog(tlog))
    targets = [r.msg for r in records if r.msg.get_type() == "SET_ATTITUDE_TARGET"]
    expected_q = quaternion_from_euler(setpoint_rad, 0.0, 0.0)
    assert targets and all(m.type_mask == 71 and m.target_system == 1 for m in targets)
    assert list(targets[0].q) == pytest.approx(list(expected_q), abs=1e-6)
    kinds = {(kind, direction) for kind, _, direction, _ in ours}
    assert {("SET_ATTITUDE_TARGET", "sent"), ("HEARTBEAT", "sent"), ("ATTITUDE", "received"),
            ("PARAM_VALUE", "received"), ("COMMAND_ACK", "received")} <= kinds


@pytest.mark.integration
@pytest.mark.slow
async def test_parameters_and_modes_survive_a_lossy_link_by_retrying(tmp_path: Path) -> None:
    tlog = tmp_path / "lossy.tlog"
    async with udp_link(tlog_path=tlog, command_timeout_s=0.3, command_retries=12,
                        message_rates_hz={"ATTITUDE": 10.0}) as link:
        options = "?loss=0.3&seed=5"
        with process(sitl(local_port(link), tmp_path / "sitl", options=options)) as proc:
            vehicle = await found(link, proc, 1)
            limits = await vehicle.read_attitude_limits()
            assert limits.roll_max_rad > 0.0
            await vehicle.set_mode("LOITER")
            assert vehicle.telemetry.mode_name == "LOITER"
    requests = [r for r in read_tlog(tlog) if r.msg.get_type() == "PARAM_REQUEST_READ"]
    assert len(requests) >= 3 and all(r.direction == "sent" for r in requests)


def free_port(kind: int) -> int:
    probe = socket.socket(socket.AF_INET, kind)
    probe.bind(("127.0.0.1", 0))
    port = int(probe.getsockname()[1])
    probe.close()
    return port


@pytest.mark.integration
@pytest.mark.slow
@pytest.mark.parametrize("ours, theirs, kind", [
    ("udpout", "udpin", socket.SOCK_DGRAM), ("tcp", "tcpin", socket.SOCK_STREAM)])
async def test_link_reaches_a_sitl_that_waits_to_be_spoken_to(
        tmp_path: Path, ours: str, theirs: str, kind: int) -> None:
    port = free_port(kind)
    args = [sys.executable, "-m", "sitl", "run", "--scenario", str(SCENARIO), "--mavlink",
            f"{theirs}:127.0.0.1:{port}", "--speedup", "5", "--report-dir", str(tmp_path)]
    with process(args) as proc:
        # The tcp link retries with backoff until the SITL listens; udpout's HEARTBEAT wakes
        # the SITL's udpin.
        config = LinkConfig(f"{ours}:127.0.0.1:{port}", seed=3, backoff_initial_s=0.2)
        async with LinkManager(config) as link:
            vehicle = await found(link, proc, 1)
            snapshot = await vehicle.wait_telemetry(lambda t: t.attitude is not None, 5.0)
            assert snapshot.system_id == 1
            assert (await vehicle.read_parameters(["ROLL_LIMIT_DEG"]))["ROLL_LIMIT_DEG"] > 0


class UdpRelay(asyncio.DatagramProtocol):
    """Forwards datagrams between the SITL and the link; `cut` drops everything both ways."""

    def __init__(self, link_port: int) -> None:
        self.link_address = ("127.0.0.1", link_port)
        self.vehicle_address: tuple[str, int] | None = None
        self.cut = False
        self.transport: asyncio.DatagramTransport | None = None
        self.uplink = MavlinkCodec()
        self.uplink_commands: list[tuple[float, int]] = []

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        if self.cut or self.transport is None:
            return
        if addr == self.link_address:
            for msg in self.uplink.decode(data):
                if msg.get_type() == "COMMAND_LONG":
                    self.uplink_commands.append((asyncio.get_running_loop().time(),
                                                 msg.command))
            if self.vehicle_address is not None:
                self.transport.sendto(data, self.vehicle_address)
        else:
            self.vehicle_address = addr
            self.transport.sendto(data, self.link_address)


@pytest.mark.integration
@pytest.mark.slow
async def test_link_cut_for_five_seconds_is_lost_then_back_with_streams_re_requested(
        tmp_path: Path) -> None:
    async with udp_link(link_timeout_s=2.0) as link:
        events = link.events()
        loop = asyncio.get_running_loop()
        relay_transport, relay = await loop.create_datagram_endpoint(
            lambda: UdpRelay(local_port(link)), local_addr=("127.0.0.1", 0))
        relay_port = relay_transport.get_extra_info("sockname")[1]
        try:
            with process(sitl(relay_port, tmp_path / "sitl")) as proc:
                vehicle = await found(link, proc, 1)
                await events.wait_for(LinkEventKind.STREAMS_REQUESTED, 1, timeout_s=10.0)
                relay.cut = True
                cut_at = loop.time()
                lost = await events.wait_for(LinkEventKind.LINK_LOST, 1, timeout_s=5.0)
                assert not vehicle.alive and "no traffic" in lost.detail
                await asyncio.sleep(max(0.0, 5.0 - (loop.time() - cut_at)))
                relay.cut = False
                restored_at = loop.time()
                await events.wait_for(LinkEventKind.LINK_BACK, 1, timeout_s=5.0)
                assert vehicle.alive
                requested = await events.wait_for(LinkEventKind.STREAMS_REQUESTED, 1, 10.0)
                assert "5/5 accepted" in requested.detail
                again = [c for t, c in relay.uplink_commands if t >= restored_at]
                assert again.count(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL) >= 5
                # Telemetry flows again.
                with vehicle.subscribe({"ATTITUDE"}) as sub:
                    await sub.get(5.0)
                assert vehicle.counters.lost_events == 1
        finally:
            relay_transport.close()


@pytest.mark.integration
@pytest.mark.slow
async def test_two_sitl_vehicles_on_one_manager_never_mix(tmp_path: Path) -> None:
    async with udp_link() as link:
        port = local_port(link)
        with process(sitl(port, tmp_path / "a", sysid=1)) as proc_one, \
                process(sitl(port, tmp_path / "b", sysid=2)) as proc_two:
            one = await found(link, proc_one, 1)
            two = await found(link, proc_two, 2)
            sub_one = one.subscribe()
            sub_two = two.subscribe()
            await two.set_mode("LOITER")
            await two.wait_telemetry(lambda t: t.mode_name == "LOITER", 5.0)
            await asyncio.sleep(1.0)
            assert one.telemetry.mode_name == "AUTO"
            assert two.telemetry.mode_name == "LOITER"
            seen_one = [m.get_srcSystem() for m in iter(sub_one.get_nowait, None)]
            seen_two = [m.get_srcSystem() for m in iter(sub_two.get_nowait, None)]
            assert seen_one and set(seen_one) == {1}
            assert seen_two and set(seen_two) == {2}
            assert one.telemetry.system_id == 1 and two.telemetry.system_id == 2
            assert one.clock_map is not None and two.clock_map is not None
            limits = await asyncio.gather(one.read_attitude_limits(), two.read_attitude_limits())
            assert limits[0] == limits[1]


@pytest.mark.integration
async def test_garbage_and_renumbered_vehicle_are_counted_and_the_link_keeps_running() -> None:
    async with udp_link(link_timeout_s=1.0, message_rates_hz={"ATTITUDE": 10.0}) as link:
        events = link.events()
        args = [sys.executable, str(PEER), f"udpout:127.0.0.1:{local_port(link)}", "--garbage",
                "--change-sysid-after", "1.5", "--new-sysid", "7", "--duration", "6"]
        with process(args):
            first = await link.wait_vehicle(1, timeout_s=10.0)
            changed = await events.wait_for(LinkEventKind.SYSTEM_ID_CHANGED, 7, timeout_s=5.0)
            assert "system 1" in changed.detail
            await events.wait_for(LinkEventKind.LINK_LOST, 1, timeout_s=3.0)
            renumbered = link.vehicle(7)
            assert renumbered is not None and renumbered.alive and not first.alive
            assert renumbered.telemetry.mode_name == "AUTO"
            assert link.codec.stats.bad_packets > 10
            assert link.counters.task_errors == 0
            assert first.counters.messages > 0 and renumbered.counters.messages > 0


@pytest.mark.integration
async def test_vehicle_reboot_is_detected_and_streams_are_requested_again() -> None:
    async with udp_link(message_rates_hz={"ATTITUDE": 10.0}) as link:
        events = link.events()
        args = [sys.executable, str(PEER), f"udpout:127.0.0.1:{local_port(link)}",
                "--reboot-after", "1.8", "--duration", "5"]
        with process(args):
            await events.wait_for(LinkEventKind.STREAMS_REQUESTED, 1, timeout_s=10.0)
            rebooted = await events.wait_for(LinkEventKind.VEHICLE_REBOOTED, 1, timeout_s=5.0)
            assert "went back" in rebooted.detail
            again = await events.wait_for(LinkEventKind.STREAMS_REQUESTED, 1, timeout_s=5.0)
            assert "1/1 accepted" in again.detail
            vehicle = link.vehicle(1)
            assert vehicle is not None and vehicle.alive and vehicle.counters.lost_events == 0


@pytest.mark.integration
async def test_refused_system_id_is_reported_once_and_ignored() -> None:
    async with udp_link(allowed_system_ids=frozenset({3})) as link:
        events = link.events()
        args = [sys.executable, str(PEER), f"udpout:127.0.0.1:{local_port(link)}",
                "--duration", "3"]
        with process(args):
            refused = await events.wait_for(LinkEventKind.SYSTEM_REFUSED, 1, timeout_s=10.0)
            assert "not one of the allowed [3]" in refused.detail
            await asyncio.sleep(0.5)
            assert link.vehicles == {} and link.counters.refused_systems > 1
            assert sum(e.kind == LinkEventKind.SYSTEM_REFUSED for e in link.events_history) == 1


@pytest.mark.integration
async def test_tcp_link_reconnects_after_the_vehicle_drops_the_connection() -> None:
    with process([sys.executable, str(PEER), "tcpin:127.0.0.1:0", "--drop-after", "1.0",
                  "--duration", "10"]) as peer:
        assert peer.stdout is not None
        ready = await asyncio.to_thread(peer.stdout.readline)
        port = int(ready.split()[1])
        config = LinkConfig(f"tcp:127.0.0.1:{port}", seed=2, backoff_initial_s=0.1,
                            message_rates_hz={"ATTITUDE": 10.0})
        async with LinkManager(config) as link:
            events = link.events()
            vehicle = await link.wait_vehicle(1, timeout_s=5.0)
            await events.wait_for(LinkEventKind.STREAMS_REQUESTED, 1, timeout_s=5.0)
            await events.wait_for(LinkEventKind.TRANSPORT_CLOSED, timeout_s=5.0)
            await events.wait_for(LinkEventKind.TRANSPORT_OPENED, timeout_s=5.0)
            # A new connection may be a restarted vehicle: the rates are asked for again.
            again = await events.wait_for(LinkEventKind.STREAMS_REQUESTED, 1, timeout_s=5.0)
            assert "1/1 accepted" in again.detail
            with vehicle.subscribe({"ATTITUDE"}) as sub:
                await sub.get(3.0)
            assert link.counters.reconnects >= 1


@pytest.mark.integration
@pytest.mark.slow
async def test_tcp_link_to_a_frozen_vehicle_is_reopened_and_streams_re_requested() -> None:
    with process([sys.executable, str(PEER), "tcpin:127.0.0.1:0", "--duration", "15"]) as peer:
        assert peer.stdout is not None
        port = int((await asyncio.to_thread(peer.stdout.readline)).split()[1])
        config = LinkConfig(f"tcp:127.0.0.1:{port}", seed=4, link_timeout_s=1.0,
                            backoff_initial_s=0.1, message_rates_hz={"ATTITUDE": 10.0})
        async with LinkManager(config) as link:
            events = link.events()
            vehicle = await link.wait_vehicle(1, timeout_s=5.0)
            await events.wait_for(LinkEventKind.STREAMS_REQUESTED, 1, timeout_s=5.0)
            peer.send_signal(signal.SIGSTOP)  # the vehicle freezes; its socket stays open
            try:
                await events.wait_for(LinkEventKind.LINK_LOST, 1, timeout_s=3.0)
                await events.wait_for(LinkEventKind.TRANSPORT_CLOSED, timeout_s=3.0)
                await events.wait_for(LinkEventKind.TRANSPORT_OPENED, timeout_s=3.0)
            finally:
                peer.send_signal(signal.SIGCONT)
            await events.wait_for(LinkEventKind.LINK_BACK, 1, timeout_s=5.0)
            again = await events.wait_for(LinkEventKind.STREAMS_REQUESTED, 1, timeout_s=5.0)
            assert "1/1 accepted" in again.detail
            assert vehicle.alive and link.counters.reconnects >= 1


async def test_udpin_on_a_busy_port_and_bad_urls_are_refused_clearly() -> None:
    with pytest.raises(ValueError, match="did you mean 'udpin'"):
        LinkConfig("udpinn:127.0.0.1:14550")
    with pytest.raises(ValueError, match="unknown MAVLink message 'ATTITUDEE'"):
        LinkConfig("udpin:127.0.0.1:0", message_rates_hz={"ATTITUDEE": 5.0})
    async with udp_link() as first:
        with pytest.raises(OSError, match="cannot open udpin"):
            async with LinkManager(LinkConfig(f"udpin:127.0.0.1:{local_port(first)}")):
                pass


async def test_protocols_refuse_bad_arguments_without_sending() -> None:
    async with udp_link() as link:
        sent_before = link.codec.stats.packets_out
        v = VehicleLink(link, 1, 0.0)
        with pytest.raises(ValueError, match="finite"):
            v.send_attitude_target(float("nan"), 0.0)
        with pytest.raises(ValueError, match="thrust"):
            v.send_attitude_target(0.1, 0.0, thrust=1.5)
        with pytest.raises(ValueError, match="at least one item"):
            await v.upload_mission([])
        with pytest.raises(ValueError, match="16 characters"):
            await v.read_parameters(["A" * 17])
        assert link.codec.stats.packets_out == sent_before


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 20), st.floats(0.01, 2.0), st.floats(2.0, 60.0), st.floats(0.0, 0.99),
       st.integers(0, 2**32))
def test_backoff_doubles_up_to_the_cap_within_jitter(attempt: int, initial: float, cap: float,
                                                     jitter: float, seed: int) -> None:
    delay = backoff_delay_s(attempt, initial, cap, jitter, random.Random(seed))
    base = min(cap, initial * 2.0**attempt)
    assert base * (1 - jitter) - 1e-12 <= delay <= base * (1 + jitter) + 1e-12


def test_mission_item_validation() -> None:
    item = MissionItemInt.waypoint(40.0, -111.0, 100.0)
    assert item.x == 400_000_000 and item.command == mavlink2.MAV_CMD_NAV_WAYPOINT
    with pytest.raises(ValueError, match="impossible"):
        MissionItemInt.waypoint(91.0, 0.0, 100.0)
    with pytest.raises(ValueError, match="finite"):
        MissionItemInt.waypoint(40.0, -111.0, float("nan"))
    # The one form carries what the wire does (the vehicle needs NaN to refuse it) ...
    raw = MissionItemInt(16, z=float("inf"))
    # ... and the ground station's check refuses it before anything is sent.
    with pytest.raises(ValueError, match="z must be finite"):
        raw.require_finite()
    with pytest.raises(ValueError, match="int32"):
        MissionItemInt(16, x=2**31)
    assert issubclass(LinkError, RuntimeError)


async def test_subscription_is_bounded_drops_oldest_and_filters_types() -> None:
    removed: list[Subscription] = []
    sub = Subscription({"ATTITUDE"}, 3, removed.append)
    codec = MavlinkCodec()
    for i in range(5):
        sub.put(codec.mav.attitude_encode(i, 0, 0, 0, 0, 0, 0))
    assert sub.dropped == 2
    assert [m.time_boot_ms for m in iter(sub.get_nowait, None)] == [2, 3, 4]
    assert sub.wants("ATTITUDE") and not sub.wants("HEARTBEAT")
    with pytest.raises(TimeoutError):
        await sub.get(0.01)
    sub.close()
    sub.close()
    assert removed == [sub]


async def test_heartbeat_goes_out_at_one_hertz_as_a_ground_station() -> None:
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listener.bind(("127.0.0.1", 0))
    listener.setblocking(False)
    codec = MavlinkCodec()
    beats: list[tuple[float, Any]] = []
    config = LinkConfig(f"udpout:127.0.0.1:{listener.getsockname()[1]}")
    try:
        async with LinkManager(config):
            end = time.monotonic() + 2.6
            while time.monotonic() < end:
                await asyncio.sleep(0.02)
                with contextlib.suppress(BlockingIOError):
                    for msg in codec.decode(listener.recv(4096)):
                        beats.append((time.monotonic(), msg))
    finally:
        listener.close()
    assert len(beats) == 3
    assert all(m.get_type() == "HEARTBEAT" and m.type == mavlink2.MAV_TYPE_GCS
               and m.get_srcSystem() == 255 and m.get_srcComponent() == 190
               for _, m in beats)
    gaps = [b[0] - a[0] for a, b in itertools.pairwise(beats)]
    assert all(0.9 < gap < 1.2 for gap in gaps), gaps


@pytest.mark.integration
async def test_spoofed_heartbeat_and_forged_clock_from_another_port_are_refused(
        tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    """The issue-21 spoof probe: a third party on another UDP port claims system 1 (HEARTBEAT
    in RTL, ATTITUDE with a forged time_boot_ms); the link keeps the real vehicle."""
    caplog.set_level("WARNING", logger="gcs.link")
    async with udp_link() as link:
        events = link.events()
        with process(sitl(local_port(link), tmp_path / "sitl")) as proc:
            vehicle = await found(link, proc, 1)
            locked = await events.wait_for(LinkEventKind.PEER_LOCKED, 1, timeout_s=5.0)
            real = vehicle.locked_address
            assert real is not None and f"{real[0]}:{real[1]}" in locked.detail
            await vehicle.wait_telemetry(lambda t: t.mode_name == "AUTO", 10.0)
            spoofer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            spoofer.bind(("127.0.0.1", 0))
            spoofer.setblocking(False)
            try:
                forged = MavlinkCodec()  # system 1 needs a codec of its own
                forged.mav.srcSystem, forged.mav.srcComponent = 1, 1
                before_ms = vehicle.telemetry.time_boot_ms
                assert before_ms is not None
                target = ("127.0.0.1", local_port(link))
                seen = vehicle.subscribe({"HEARTBEAT", "ATTITUDE"}, maxsize=4096)
                spoofer.sendto(forged.encode(forged.mav.heartbeat_encode(
                    mavlink2.MAV_TYPE_FIXED_WING, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
                    mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 11,
                    mavlink2.MAV_STATE_ACTIVE)), target)
                for i in range(5):
                    spoofer.sendto(forged.encode(forged.mav.attitude_encode(
                        before_ms + 600_000 + 20 * i, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0)), target)
                await asyncio.sleep(2.5)  # two of our heartbeats, a TIMESYNC round
                with contextlib.suppress(BlockingIOError):
                    leaked = spoofer.recv(4096)
                    raise AssertionError(f"the link answered the spoofer: {leaked[:40]!r}")
                delivered = list(iter(seen.get_nowait, None))
                seen.close()
                assert delivered, "the real vehicle's frames stopped"
                assert not [m for m in delivered if m.get_type() == "HEARTBEAT"
                            and m.custom_mode == 11], "the forged RTL reached the vehicle's state"
                assert not [m for m in delivered if m.get_type() == "ATTITUDE"
                            and m.time_boot_ms >= before_ms + 600_000], "forged clock obeyed"
                assert vehicle.locked_address == real and vehicle.address == real
                assert vehicle.telemetry.mode_name == "AUTO"
                now_ms = vehicle.telemetry.time_boot_ms
                assert now_ms is not None and now_ms < before_ms + 60_000
                assert link.counters.peer_refused == 6
                assert link.refusals()["peer"] == 6
                lines = [r for r in caplog.records if "peer_refused" in r.getMessage()]
                assert len(lines) == 1 and "127.0.0.1" in lines[0].getMessage()
                assert vehicle.alive
            finally:
                spoofer.close()


@pytest.mark.integration
@pytest.mark.parametrize("step_ms", [600_000, -100_000])
async def test_forged_clock_jumps_are_suspect_never_adopted_and_logged_once(
        step_ms: int, caplog: pytest.LogCaptureFixture) -> None:
    """Frames stamped 10 min ahead, or a flood stamped 100 s back (the issue's backwards
    flood), from the vehicle's own address between its true frames: dropped and counted, the
    clock kept, no reboot believed, a log line or two instead of one a frame."""
    caplog.set_level("WARNING", logger="gcs.link")
    async with udp_link(message_rates_hz={"ATTITUDE": 10.0}) as link:
        events = link.events()
        args = [sys.executable, str(PEER), f"udpout:127.0.0.1:{local_port(link)}",
                "--forged-clock-after", "1.5", "--forged-step-ms", str(step_ms),
                "--forged-per-tick", "20", "--duration", "5"]
        with process(args):
            vehicle = await link.wait_vehicle(1, timeout_s=10.0)
            await asyncio.sleep(1.0)
            await events.wait_for(LinkEventKind.CLOCK_SUSPECT, 1, timeout_s=5.0)
            rolls = []
            with vehicle.subscribe({"ATTITUDE"}) as sub:
                deadline = asyncio.get_running_loop().time() + 2.5
                while (left := deadline - asyncio.get_running_loop().time()) > 0:
                    with contextlib.suppress(TimeoutError):
                        rolls.append((await sub.get(left)).roll)
            assert rolls and all(abs(r - 0.1) < 1e-6 for r in rolls)  # true frames only
            assert vehicle.counters.clock_suspect >= 200
            assert link.refusals()["clock"] == vehicle.counters.clock_suspect
            now_ms = vehicle.telemetry.time_boot_ms
            assert now_ms is not None and now_ms < 60_000
            kinds = [e.kind for e in link.events_history]
            assert LinkEventKind.VEHICLE_REBOOTED not in kinds
            lines = [r for r in caplog.records if "clock_suspect" in r.getMessage()]
            assert 1 <= len(lines) <= 2


@pytest.mark.integration
async def test_local_tcp_reconnect_backoff_stops_growing_at_two_seconds() -> None:
    """A loopback vehicle that is down for 8 s: the waits between attempts grow to ~2 s (the
    local cap) and no further (the 8 s default cap left it unheard 8.5 s after it was back),
    and the vehicle is found once it listens."""
    port = free_port(socket.SOCK_STREAM)
    config = LinkConfig(f"tcp:127.0.0.1:{port}", seed=3, message_rates_hz={"ATTITUDE": 10.0})
    assert config.backoff_max_s == 8.0
    async with LinkManager(config) as link:
        events = link.events()
        await asyncio.sleep(8.0)
        errors = [e.local_time_s for e in link.events_history
                  if e.kind == LinkEventKind.TRANSPORT_ERROR]
        waits = [b - a for a, b in itertools.pairwise(errors)]
        assert len(waits) >= 3
        assert max(waits) > 1.4  # grew to the cap ...
        assert max(waits) < 2.0 * (1.0 + config.backoff_jitter) + 0.3  # ... and stopped there
        with process([sys.executable, str(PEER), f"tcpin:127.0.0.1:{port}", "--duration", "8"]):
            await link.wait_vehicle(1, timeout_s=10.0)
            await events.wait_for(LinkEventKind.TRANSPORT_OPENED, timeout_s=1.0)
