"""The take-command gate against a ground-start vehicle (`[aircraft] start = "ground"`): a
`gcs run` daemon whose behaviour wants command from 1 s waits while the `sitl run` vehicle is
disarmed, on the ground and climbing out below the minimum, saying why once per reason, and
takes command once an operator (this test, over its own MAVLink link) has armed it and TAKEOFF
has climbed it above the minimum."""

from __future__ import annotations

import csv
import os
import socket
import time
from pathlib import Path
from typing import Any

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from tests.gcs.daemon_process import DaemonProcess, sitl_lockstep

pytestmark = [pytest.mark.integration, pytest.mark.timeout(300)]

MIN_ALTITUDE_M = 30.0

GROUND_SCENARIO = """
name = "ground_gate"
duration_s = 240
seed = 4
[aircraft]
model = "6dof"
start = "ground"
airspeed_mps = 22.0
altitude_m = 60.0
[[waypoints]]
north_m = 800.0
east_m = 0.0
altitude_m = 60.0
[[waypoints]]
north_m = 800.0
east_m = 800.0
altitude_m = 60.0
"""


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _drain(m: Any) -> None:
    """Read what queued on the operator's socket while the test was not reading: a full
    receive buffer drops the datagrams that arrive next, the COMMAND_ACK among them."""
    deadline = time.monotonic() + 2.0
    while time.monotonic() < deadline and m.recv_match(blocking=False) is not None:
        pass


def _command(m: Any, command: int, *params: float, timeout_s: float = 20.0) -> Any:
    """COMMAND_LONG as the MAVLink command protocol has a GCS send it: resent (confirmation
    counting up) each second until its COMMAND_ACK arrives, since UDP may lose either."""
    _drain(m)
    p = [*params, *([0.0] * (7 - len(params)))]
    deadline = time.monotonic() + timeout_s
    confirmation = 0
    while time.monotonic() < deadline:
        m.mav.command_long_send(1, 1, command, confirmation, *p)
        resend_at = min(deadline, time.monotonic() + 1.0)
        while time.monotonic() < resend_at:
            ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.2)
            if ack is not None and ack.command == command:
                return ack
        confirmation = min(confirmation + 1, 255)
    raise AssertionError(f"no COMMAND_ACK for {command}")


def _events(log: str, name: str) -> list[str]:
    return [line for line in log.splitlines() if f"event={name} " in line]


def test_the_daemon_waits_on_the_ground_and_takes_command_above_the_minimum(
        tmp_path: Path) -> None:
    scenario = tmp_path / "ground.toml"
    scenario.write_text(GROUND_SCENARIO)
    daemon = DaemonProcess(tmp_path, "--gcs-behaviour", "step_response", "--gcs-start-s", "1",
                           "--steps=10,0,5", "--safety-min-altitude-m", str(MIN_ALTITUDE_M),
                           # Each reason once, however long the wall clock lets the vehicle's
                           # clock run before the test arms it (the repeat is tested as a rule).
                           "--safety-repeat-s", "3600")
    operator_port = _free_port()
    operator = mavutil.mavlink_connection(f"udpin:127.0.0.1:{operator_port}",
                                          source_system=254, source_component=190)
    sitl = None
    try:
        daemon.wait_for("event=started", 60.0)
        sitl = sitl_lockstep(scenario, [f"udpout:127.0.0.1:{daemon.port}",
                                        f"udpout:127.0.0.1:{operator_port}"], tmp_path / "r",
                             speedup=3.0)
        daemon.wait_for("event=take_command_waiting reason=disarmed", 60.0)
        # Disarmed for a while: the reason is said once, and nothing is asked of the vehicle.
        time.sleep(3.0)
        assert "event=mode_request" not in daemon.log
        assert len(_events(daemon.log, "take_command_waiting")) == 1
        operator.wait_heartbeat(timeout=10)
        assert _command(operator, mav.MAV_CMD_DO_SET_MODE, 1, 13).result == 0  # TAKEOFF
        assert _command(operator, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
        daemon.wait_for("event=take_command_cleared", 120.0)
        daemon.wait_for("event=mode_resumed", 120.0)
    finally:
        operator.close()
        if sitl is not None:
            sitl.terminate()
            sitl.wait(30)
        report = daemon.stop()
    log = daemon.log
    waits = _events(log, "take_command_waiting")
    reasons = [line.split("reason=")[1].split()[0] for line in waits]
    # Armed on the runway (ArduPlane: STANDBY until it flies), then climbing out below the
    # minimum: each reason once, in the order the vehicle went through them.
    assert reasons[0] == "disarmed" and "below_min_altitude" in reasons, reasons
    assert reasons.index("disarmed") < reasons.index("below_min_altitude")
    assert len(reasons) == len(set(reasons)), reasons
    assert "reason=on_ground" in log or "reason=disarmed" in log
    switches = report["mode_switches"]
    request = next(e for e in switches if e["kind"] == "request" and e["mode"] == "GUIDED")
    with open(tmp_path / "r" / "truth.csv", newline="") as f:
        truth = list(csv.DictReader(f))

    def boot_s(row: dict[str, str]) -> float:
        return float(row["time_boot_ms"]) / 1000.0

    at_request = min(truth, key=lambda r: abs(boot_s(r) - request["time_s"]))
    assert float(at_request["altitude_m"]) >= MIN_ALTITUDE_M - 1.0, at_request
    before = [r for r in truth if boot_s(r) < request["time_s"] - 0.5]
    assert before and all(r["mode"] != "GUIDED" for r in before)
    assert min(float(r["altitude_m"]) for r in before) < 1.0  # it did start on the ground
    # It handed back to the mode it took command from: TAKEOFF.
    handback = next(e for e in switches if e["kind"] == "handback")
    assert handback["mode"] == "TAKEOFF", switches
    assert report["safety"]["held_back"]["disarmed"] > 0
