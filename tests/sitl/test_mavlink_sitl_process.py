"""`python -m sitl run --mavlink ...` in another process, driven with pymavlink over real
loopback sockets: two ground stations at once, parameters, missions, commands, the GUIDED
contract, a delayed link, and bad input counted in report.json.

The tests share one SITL process (6-DOF aircraft, --speedup 10, --sysid 7) and run in file
order; the last one stops it and reads the report.
"""

from __future__ import annotations

import math
import os
import random
import socket
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl.autopilot import ROLL_LIMIT_MARGIN
from tests.sitl.mavlink_harness import (
    SitlProcess,
    free_port,
    sitl_process,
    wait_for_tcp,
)
from vision.frames import quaternion_from_euler

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]

SYSID = 7
SPEEDUP = 10.0


class Gcs:
    """A pymavlink ground station on one link."""

    def __init__(self, url: str) -> None:
        self.m = mavutil.mavlink_connection(url, source_system=255, source_component=190)

    def wait(self, kind: str | list[str], timeout_s: float = 5.0,
             condition: Any = None) -> Any:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            msg = self.m.recv_match(type=kind, blocking=True, timeout=0.2)
            if msg is not None and (condition is None or condition(msg)):
                return msg
        raise AssertionError(f"no {kind} within {timeout_s} s")

    def drain(self) -> list[Any]:
        got = []
        while (msg := self.m.recv_match(blocking=False)) is not None:
            got.append(msg)
        return got

    def command(self, command: int, *params: float) -> Any:
        p = [*params, *([0.0] * (7 - len(params)))]
        # An unread UDP socket buffer full of telemetry would drop the answer.
        self.drain()
        self.m.mav.command_long_send(SYSID, 1, command, 0, *p)
        return self.wait("COMMAND_ACK", condition=lambda a: a.command == command)

    def mode(self) -> int:
        return int(self.wait("HEARTBEAT", condition=lambda h: h.get_srcComponent() == 1)
                   .custom_mode)


@pytest.fixture(scope="module")
def sitl(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[SitlProcess, Gcs, Gcs,
                                                                       Gcs]]:
    tmp: Path = tmp_path_factory.mktemp("mavlink_sitl")
    tcp_port = free_port()
    udp_port = free_port(socket.SOCK_DGRAM)
    slow_port = free_port(socket.SOCK_DGRAM)
    udp = Gcs(f"udpin:127.0.0.1:{udp_port}")
    slow = Gcs(f"udpin:127.0.0.1:{slow_port}")
    urls = [f"tcpin:127.0.0.1:{tcp_port}", f"udpout:127.0.0.1:{udp_port}",
            f"udpout:127.0.0.1:{slow_port}?delay=2.0"]
    with sitl_process(tmp, urls, speedup=SPEEDUP, model="6dof", sysid=SYSID) as proc:
        wait_for_tcp(tcp_port, proc.proc)
        tcp = Gcs(f"tcp:127.0.0.1:{tcp_port}")
        yield proc, tcp, udp, slow
        for gcs in (tcp, udp, slow):
            gcs.m.close()


def test_every_ground_station_sees_the_configured_system(sitl: Any) -> None:
    _, tcp, udp, slow = sitl
    for gcs in (tcp, udp, slow):
        hb = gcs.wait("HEARTBEAT", timeout_s=10.0)
        assert (hb.get_srcSystem(), hb.get_srcComponent()) == (SYSID, 1)
        assert (hb.type, hb.autopilot, hb.custom_mode) == (1, 3, 10)
        assert gcs.m.WIRE_PROTOCOL_VERSION == "2.0"


def test_parameters_are_read_set_refused_and_broadcast(sitl: Any) -> None:
    _, tcp, udp, _ = sitl
    tcp.m.mav.param_request_read_send(SYSID, 1, b"PTCH_LIM_MAX_DEG", -1)
    assert tcp.wait("PARAM_VALUE", condition=lambda p: p.param_id == "PTCH_LIM_MAX_DEG"
                    ).param_value == 20.0
    udp.drain()
    tcp.m.mav.param_set_send(SYSID, 1, b"PTCH_LIM_MAX_DEG", 15.0, 9)
    assert tcp.wait("PARAM_VALUE", condition=lambda p: p.param_id == "PTCH_LIM_MAX_DEG"
                    ).param_value == 15.0
    # A set is announced on every link, as ArduPilot does.
    assert udp.wait("PARAM_VALUE", condition=lambda p: p.param_id == "PTCH_LIM_MAX_DEG"
                    ).param_value == 15.0
    tcp.m.mav.param_set_send(SYSID, 1, b"PTCH_LIM_MAX_DEG", float("nan"), 9)
    text = tcp.wait("STATUSTEXT", condition=lambda s: "PTCH_LIM_MAX_DEG" in s.text)
    assert "nan" in text.text
    tcp.m.mav.param_request_read_send(SYSID, 1, b"PTCH_LIM_MAX_DEG", -1)
    assert tcp.wait("PARAM_VALUE", condition=lambda p: p.param_id == "PTCH_LIM_MAX_DEG"
                    ).param_value == 15.0


def _item(seq: int, command: int, lat: float, lon: float, alt: float, frame: int = 6,
          p1: float = 0.0) -> Any:
    return mav.MAVLink_mission_item_int_message(SYSID, 1, seq, frame, command, 0, 1, p1, 0, 0,
                                                0, round(lat * 1e7), round(lon * 1e7), alt, 0)


def test_mission_upload_download_and_set_current_over_udp(sitl: Any) -> None:
    _, _, udp, _ = sitl
    items = [_item(0, 16, -35.363261, 149.165230, 584.0, frame=5),
             _item(1, 16, -35.360, 149.1652, 100.0),
             _item(2, 16, -35.360, 149.1700, 110.0),
             _item(3, 18, -35.3633, 149.1700, 100.0, p1=2.0)]
    udp.m.mav.mission_count_send(SYSID, 1, len(items), 0)
    while True:
        msg = udp.wait(["MISSION_REQUEST", "MISSION_ACK"])
        if msg.get_type() == "MISSION_ACK":
            assert msg.type == mav.MAV_MISSION_ACCEPTED
            break
        udp.m.mav.send(items[msg.seq])
    udp.m.mav.mission_request_list_send(SYSID, 1, 0)
    count = udp.wait("MISSION_COUNT").count
    assert count == 4
    got = []
    for seq in range(count):
        udp.m.mav.mission_request_int_send(SYSID, 1, seq, 0)
        got.append(udp.wait("MISSION_ITEM_INT", condition=lambda m, s=seq: m.seq == s))
    udp.m.mav.mission_ack_send(SYSID, 1, 0, 0)
    assert got[0].frame == mav.MAV_FRAME_GLOBAL_INT  # home, as ArduPilot keeps it
    assert [(m.command, m.x, m.y, m.z) for m in got[1:]] == [
        (i.command, i.x, i.y, i.z) for i in items[1:]]
    udp.m.mav.mission_set_current_send(SYSID, 1, 2)
    assert udp.wait("MISSION_CURRENT", condition=lambda m: m.seq == 2).seq == 2


def _attitude_target(gcs: Gcs, roll_deg: float, pitch_deg: float) -> None:
    q = quaternion_from_euler(math.radians(roll_deg), math.radians(pitch_deg), 0.0)
    gcs.m.mav.set_attitude_target_send(0, SYSID, 1, 71, [float(v) for v in q], 0, 0, 0, 0)


def _fly_setpoint(gcs: Gcs, roll_deg: float, pitch_deg: float, sim_s: float) -> list[float]:
    """Stream the setpoint at 10 Hz of sim time; the rolls seen in the last quarter."""
    rolls: list[tuple[float, float]] = []
    end = time.monotonic() + sim_s / SPEEDUP
    while time.monotonic() < end:
        _attitude_target(gcs, roll_deg, pitch_deg)
        deadline = time.monotonic() + 0.1 / SPEEDUP
        while time.monotonic() < deadline:
            msg = gcs.m.recv_match(type="ATTITUDE", blocking=True, timeout=0.005)
            if msg is not None:
                rolls.append((time.monotonic(), math.degrees(msg.roll)))
    last = end - 0.25 * sim_s / SPEEDUP
    return [r for t, r in rolls if t >= last]


def test_guided_contract_follow_clamp_fall_back_and_resume(sitl: Any) -> None:
    _, tcp, _, _ = sitl
    # ATTITUDE at 20 Hz: ArduPlane's default 1 Hz gives too few samples to judge a hold.
    assert tcp.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 30, 50_000).result == 0
    tcp.m.mav.mission_set_current_send(SYSID, 1, 3)
    tcp.wait("MISSION_CURRENT", condition=lambda m: m.seq == 3)
    _attitude_target(tcp, 30.0, 0.0)  # AUTO: ignored
    assert tcp.command(mav.MAV_CMD_DO_SET_MODE, 1, 15).result == mav.MAV_RESULT_ACCEPTED
    rolls = _fly_setpoint(tcp, 25.0, 3.0, 8.0)
    assert rolls and all(abs(r - 25.0) < 2.0 for r in rolls), rolls
    rolls = _fly_setpoint(tcp, 70.0, 3.0, 6.0)  # ROLL_LIMIT_DEG = 45, less the command margin
    flown = 45.0 * (1.0 - ROLL_LIMIT_MARGIN)
    assert rolls and all(abs(r - flown) < 2.0 and r <= 45.0 for r in rolls), rolls
    time.sleep(5.0 / SPEEDUP)  # > the fixed 3 s GUIDED timeout of sim time without setpoints
    nav = tcp.wait("NAV_CONTROLLER_OUTPUT", condition=lambda n: abs(n.nav_roll - 45.0) > 5.0)
    assert abs(nav.nav_roll) <= 45.0
    assert tcp.mode() == 15  # still GUIDED, loitering at the guided point
    assert tcp.command(mav.MAV_CMD_DO_SET_MODE, 1, 10).result == mav.MAV_RESULT_ACCEPTED
    assert tcp.wait("MISSION_CURRENT", condition=lambda m: m.mission_mode == 1).seq == 3


def test_a_mode_change_is_confirmed_by_a_heartbeat_before_the_next_control_step(
        sitl: Any) -> None:
    """ArduPlane queues a HEARTBEAT on every mode change; the daemon confirms GUIDED by the
    HEARTBEAT, so it must not wait for the 1 Hz one. With ATTITUDE sent every control step,
    none may arrive between the ACK and that HEARTBEAT."""
    _, tcp, _, _ = sitl
    assert tcp.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 30, 20_000).result == 0
    # From AUTO: a request for the mode the vehicle is in changes nothing and, as on
    # ArduPlane (set_mode returns early), sends no HEARTBEAT.
    assert tcp.command(mav.MAV_CMD_DO_SET_MODE, 1, 10).result == mav.MAV_RESULT_ACCEPTED
    try:
        for mode in (15, 10, 15, 10):
            tcp.drain()
            tcp.m.mav.command_long_send(SYSID, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, mode,
                                        0, 0, 0, 0, 0)
            tcp.wait("COMMAND_ACK", condition=lambda a: a.command == mav.MAV_CMD_DO_SET_MODE)
            between = []
            while (msg := tcp.wait(["HEARTBEAT", "ATTITUDE"])).get_type() != "HEARTBEAT" \
                    or msg.get_srcComponent() != 1:
                between.append(msg.get_type())
            assert msg.custom_mode == mode
            assert "ATTITUDE" not in between, between
    finally:
        assert tcp.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 30, 50_000).result == 0


def test_delay_option_delays_only_its_own_link(sitl: Any) -> None:
    _, tcp, _, slow = sitl
    # ATTITUDE at 10 Hz on both links (ArduPlane's default 1 Hz is too coarse to time).
    for link in (tcp, slow):
        link.m.mav.command_long_send(SYSID, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 30,
                                     100_000, 0, 0, 0, 0, 0)
    time.sleep(4.5 / SPEEDUP)  # the slow link's request arrives 2 s (sim) late
    tcp.drain()
    slow.drain()
    time.sleep(0.3)
    fresh = [m.time_boot_ms for m in tcp.drain() if m.get_type() == "ATTITUDE"]
    late = [m.time_boot_ms for m in slow.drain() if m.get_type() == "ATTITUDE"]
    assert fresh and late
    assert max(fresh) - max(late) == pytest.approx(2000, abs=700)


def test_stream_requests_timesync_speed_and_clear_over_udp(sitl: Any) -> None:
    _, _, udp, _ = sitl
    assert udp.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 30, 50_000).result == 0
    udp.drain()
    time.sleep(0.5)
    stamps = sorted({m.time_boot_ms for m in udp.drain() if m.get_type() == "ATTITUDE"})
    assert len(stamps) > 10
    # 20 Hz of vehicle time, whatever the machine's load did to the wall-clock pace.
    assert (len(stamps) - 1) / ((stamps[-1] - stamps[0]) / 1000) == pytest.approx(20, rel=0.1)
    udp.m.mav.request_data_stream_send(SYSID, 1, mav.MAV_DATA_STREAM_EXTRA2, 0, 0)
    udp.m.mav.param_request_read_send(SYSID, 1, b"MAV2_EXTRA2", -1)
    assert udp.wait("PARAM_VALUE", condition=lambda p: p.param_id == "MAV2_EXTRA2"
                    ).param_value == 0.0
    assert udp.command(mav.MAV_CMD_REQUEST_MESSAGE, 148).result == 0
    assert udp.wait("AUTOPILOT_VERSION").flight_sw_version >> 24 == 4
    udp.m.mav.timesync_send(0, 987654321)
    sync = udp.wait("TIMESYNC", condition=lambda t: t.ts1 == 987654321)
    attitude = udp.wait("ATTITUDE")
    assert abs(sync.tc1 / 1e6 - attitude.time_boot_ms) < 2000
    assert udp.command(mav.MAV_CMD_DO_CHANGE_SPEED, 0, 22.0, -1).result == 0
    assert udp.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    assert udp.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == mav.MAV_RESULT_FAILED
    udp.m.mav.param_request_read_send(SYSID, 1, b"AIRSPEED_CRUISE", -1)
    assert udp.wait("PARAM_VALUE", condition=lambda p: p.param_id == "AIRSPEED_CRUISE"
                    ).param_value == 22.0
    udp.m.mav.mission_clear_all_send(SYSID, 1, 0)
    assert udp.wait("MISSION_ACK").type == mav.MAV_MISSION_ACCEPTED
    udp.m.mav.mission_request_list_send(SYSID, 1, 0)
    assert udp.wait("MISSION_COUNT").count == 1  # home only


def test_garbage_and_bad_requests_are_refused_and_counted(sitl: Any) -> None:
    proc, tcp, _, _ = sitl
    rng = random.Random(3)
    sock = tcp.m.port
    for _ in range(20):
        sock.send(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))))
    sock.send(bytes(300))
    tcp.m.mav.command_long_send(SYSID + 1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, 12, 0, 0, 0, 0, 0)
    tcp.m.mav.set_attitude_target_send(0, SYSID, 1, 71, [float("nan"), 0, 0, 0], 0, 0, 0, 0)
    assert tcp.command(31000).result == mav.MAV_RESULT_UNSUPPORTED
    tcp.m.mav.param_request_read_send(SYSID, 1, b"CRS_KI", -1)
    assert tcp.wait("PARAM_VALUE", condition=lambda p: p.param_id == "CRS_KI")
    assert tcp.mode() == 10  # the wrong-target mode change did nothing
    report = proc.stop()
    assert report["ended_by"] == "sigterm"
    assert report["mavlink_rejected_bad_bytes"] >= 1
    assert report["mavlink_rejected_wrong_target"] >= 1
    assert report["mavlink_rejected_command"] >= 1
    assert report["mavlink_rejected_param"] >= 1
    assert report["mavlink_rejected_handler_error"] == 0
    assert report["duration_s"] > 20.0
