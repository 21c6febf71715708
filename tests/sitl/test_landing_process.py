"""A landing through the real interface: `python -m sitl run` (6-DOF, ``start = "ground"``)
in another process, flown by raw MAVLink over UDP as a ground station would: upload NAV_TAKEOFF
-> waypoints -> NAV_LAND, set LAND_DISARMDELAY, arm, AUTO; the vehicle takes off, flies the
waypoints, lands, rolls out and disarms itself, saying so as ArduPlane does; report.json
carries the touchdown."""

from __future__ import annotations

import os
import socket
import time
from pathlib import Path
from typing import Any

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from tests.sitl.mavlink_harness import free_port, sitl_process
from tests.sitl.test_landing import _landing_plan

pytestmark = [pytest.mark.integration, pytest.mark.timeout(240)]

SPEEDUP = 10.0


def _upload(m: Any, items: list[Any]) -> int:
    """Answer MISSION_REQUESTs until the MISSION_ACK; returns its type."""
    m.mav.mission_count_send(1, 1, len(items), 0)
    deadline = time.monotonic() + 20.0
    while time.monotonic() < deadline:
        msg = m.recv_match(type=["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"],
                           blocking=True, timeout=0.5)
        if msg is None:
            continue
        if msg.get_type() == "MISSION_ACK":
            return int(msg.type)
        m.mav.send(items[msg.seq])
    raise AssertionError("no MISSION_ACK")


def _command(m: Any, command: int, *params: float) -> int:
    p = [*params, *([0.0] * (7 - len(params)))]
    m.mav.command_long_send(1, 1, command, 0, *p)
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5)
        if ack is not None and ack.command == command:
            return int(ack.result)
    raise AssertionError(f"no COMMAND_ACK for {command}")


def test_a_sitl_process_takes_off_flies_lands_and_disarms_over_udp(tmp_path: Path) -> None:
    port = free_port(socket.SOCK_DGRAM)
    m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255,
                                   source_component=190)
    texts: list[str] = []
    landed_states: list[int] = []
    try:
        with sitl_process(tmp_path, [f"udpout:127.0.0.1:{port}"], speedup=SPEEDUP,
                          model="6dof", start="ground") as proc:
            hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=30)
            assert hb is not None
            assert _upload(m, _landing_plan()) == mav.MAV_MISSION_ACCEPTED
            m.mav.param_set_send(1, 1, b"LAND_DISARMDELAY", 5.0, mav.MAV_PARAM_TYPE_INT8)
            assert _command(m, mav.MAV_CMD_SET_MESSAGE_INTERVAL,
                            mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 500_000) == 0
            armed = False
            deadline = time.monotonic() + 30.0
            while not armed and time.monotonic() < deadline:  # pre-arm: EKF still booting
                armed = _command(m, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
                time.sleep(0.1)
            assert armed
            assert _command(m, mav.MAV_CMD_DO_SET_MODE, 1, 10) == 0
            deadline = time.monotonic() + 200.0 / SPEEDUP + 60.0
            while "Auto disarmed" not in texts and time.monotonic() < deadline:
                msg = m.recv_match(type=["STATUSTEXT", "EXTENDED_SYS_STATE"], blocking=True,
                                   timeout=0.5)
                if msg is None:
                    continue
                if msg.get_type() == "STATUSTEXT":
                    texts.append(msg.text)
                elif not landed_states or landed_states[-1] != msg.landed_state:
                    landed_states.append(msg.landed_state)
            assert "Auto disarmed" in texts, texts
            hb = None
            while hb is None or hb.get_type() != "HEARTBEAT" or hb.get_srcComponent() != 1:
                hb = m.recv_match(type=["HEARTBEAT", "STATUSTEXT"], blocking=True, timeout=5)
                assert hb is not None
                if hb.get_type() == "STATUSTEXT":
                    texts.append(hb.text)
            assert hb is not None and not hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
            time.sleep(0.3)
            report = proc.stop()
    finally:
        m.close()
    assert any(t.startswith("Flare ") for t in texts)
    assert any(t.startswith("Distance from LAND point=") for t in texts)
    assert landed_states[-2:] == [mav.MAV_LANDED_STATE_LANDING, mav.MAV_LANDED_STATE_ON_GROUND]
    landing = report["landing"]
    # The same flight as the in-process test (flights run on the sim clock).
    assert 0.0 <= landing["touchdown_along_m"] <= 40.0
    assert abs(landing["touchdown_cross_m"]) <= 3.0
    assert 0.0 < landing["touchdown_sink_mps"] <= 2.5
    assert landing["disarm_time_s"] - landing["touchdown_time_s"] == pytest.approx(5.0, abs=0.03)
    assert landing["stop_distance_m"] <= 70.0
