"""A ground start through the real interface: `python -m sitl run` with
``[aircraft] start = "ground"`` in another process, flown by raw MAVLink over UDP as a ground
station would: boot INITIALISING, then MANUAL disarmed STANDBY; arm with
MAV_CMD_COMPONENT_ARM_DISARM; TAKEOFF (13) to TKOFF_ALT; AUTO flies the mission."""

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

pytestmark = [pytest.mark.integration, pytest.mark.timeout(180)]

SPEEDUP = 5.0


def _wait(m: Any, kind: str | list[str], timeout_s: float, condition: Any = None) -> Any:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = m.recv_match(type=kind, blocking=True, timeout=0.2)
        if msg is not None and (condition is None or condition(msg)):
            return msg
    raise AssertionError(f"no {kind} within {timeout_s} s")


def _command(m: Any, command: int, *params: float) -> Any:
    p = [*params, *([0.0] * (7 - len(params)))]
    while m.recv_match(blocking=False) is not None:
        pass
    m.mav.command_long_send(1, 1, command, 0, *p)
    return _wait(m, "COMMAND_ACK", 5.0, lambda a: a.command == command)


def test_ground_start_arm_takeoff_then_auto_flies_the_mission(tmp_path: Path) -> None:
    port = free_port(socket.SOCK_DGRAM)
    m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255,
                                   source_component=190)
    try:
        with sitl_process(tmp_path, [f"udpout:127.0.0.1:{port}"], speedup=SPEEDUP,
                          model="6dof", start="ground"):
            first = _wait(m, "HEARTBEAT", 30.0, lambda h: h.get_srcComponent() == 1)
            # ArduPlane boots INITIALISING (8, CALIBRATING), then MANUAL disarmed STANDBY.
            if first.custom_mode == 8:
                assert first.system_status == mav.MAV_STATE_CALIBRATING
            hb = _wait(m, "HEARTBEAT", 10.0, lambda h: h.custom_mode != 8)
            assert (hb.custom_mode, hb.base_mode, hb.system_status) == (
                0, 65, mav.MAV_STATE_STANDBY)
            pos = _wait(m, "GLOBAL_POSITION_INT", 5.0)
            assert abs(pos.relative_alt) < 100  # mm: on the ground at home
            assert _command(m, mav.MAV_CMD_DO_SET_MODE, 1, 13).result == 0
            assert _command(m, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
            hb = _wait(m, "HEARTBEAT", 5.0, lambda h: h.base_mode & 128)
            assert (hb.custom_mode, hb.base_mode) == (13, 217)
            climbed = _wait(m, "GLOBAL_POSITION_INT", 60.0,
                            lambda p: p.relative_alt > 45_000)
            assert climbed.relative_alt < 60_000
            assert _wait(m, "HEARTBEAT", 5.0, lambda h: h.custom_mode == 13).system_status \
                == mav.MAV_STATE_ACTIVE
            assert _command(m, mav.MAV_CMD_DO_SET_MODE, 1, 10).result == 0
            text = _wait(m, "STATUSTEXT", 120.0,
                         lambda s: s.text.startswith("Reached waypoint #1"))
            assert text.text.endswith("m")
    finally:
        m.close()
