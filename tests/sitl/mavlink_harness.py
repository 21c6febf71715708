"""Test harness of the MAVLink vehicle layer: in-process over a loopback connection, and a
real `python -m sitl run` process over loopback sockets."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl.mavlink_transport import LoopbackConnection
from sitl.mavlink_vehicle import MavlinkVehicle
from sitl.scenario import parse_scenario
from sitl.simulation import Simulation

REPO = Path(__file__).resolve().parents[2]
GCS_SYSID = 255
GCS_COMPID = 190


def scenario_text(model: str = "kinematic", duration_s: float = 3000.0,
                  airspeed_mps: float = 20.0, start: str = "air") -> str:
    """A 500 m triangle at 100 m, looping; long enough for any test to stop it first.
    `start` = "ground": disarmed on the runway at home in MANUAL."""
    return f"""
name = "mavlink_{model}"
duration_s = {duration_s}
seed = 1

[aircraft]
model = "{model}"
airspeed_mps = {airspeed_mps}
altitude_m = 100.0
start = "{start}"

[parameters]
WP_LOITER_RAD = 120.0

[[waypoints]]
north_m = 500.0
east_m = 0.0
altitude_m = 100.0

[[waypoints]]
north_m = 500.0
east_m = 500.0
altitude_m = 100.0

[[waypoints]]
north_m = 0.0
east_m = 500.0
altitude_m = 100.0
"""


class FakeWallClock:
    """A settable monotonic clock for the protocol timeouts."""

    def __init__(self) -> None:
        self.now_s = 0.0

    def __call__(self) -> float:
        return self.now_s


@dataclass
class InProcess:
    """A Simulation with its MavlinkVehicle and one loopback ground station."""

    sim: Simulation
    vehicle: MavlinkVehicle
    conn: LoopbackConnection
    wall: FakeWallClock
    packer: mav.MAVLink = field(default_factory=lambda: mav.MAVLink(
        None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID))
    parser: mav.MAVLink = field(default_factory=lambda: mav.MAVLink(None))
    inbox: list[Any] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.parser.robust_parsing = True

    def send(self, msg: Any) -> None:
        self.conn.inject(bytes(msg.pack(self.packer)))
        self.packer.seq = (self.packer.seq + 1) % 256

    def run(self, seconds: float) -> list[Any]:
        """Fly `seconds` of sim time; returns (and keeps in inbox) what the vehicle sent."""
        self.sim.run_until(self.sim.time_s + seconds)
        got: list[Any] = []
        for data in self.conn.take():
            got.extend(self.parser.parse_buffer(data) or [])
        self.inbox.extend(got)
        return got

    def exchange(self, msg: Any, seconds: float = 0.04) -> list[Any]:
        self.send(msg)
        return self.run(seconds)


def of_type(messages: list[Any], kind: str) -> list[Any]:
    return [m for m in messages if m.get_type() == kind]


def make_in_process(model: str = "kinematic", wind: Any = None,
                    **vehicle_kwargs: Any) -> InProcess:
    sim = Simulation.from_scenario(parse_scenario(scenario_text(model)), wind=wind)
    wall = FakeWallClock()
    vehicle = MavlinkVehicle(sim, monotonic=wall, boot_unix_usec=1_700_000_000_000_000,
                             **vehicle_kwargs)
    conn = LoopbackConnection()
    vehicle.add_connection(conn)
    sim.add_step_hook(lambda t, s: vehicle.service())
    return InProcess(sim, vehicle, conn, wall)


# ----------------------------------------------------------------- processes
def free_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_for_tcp(port: int, proc: subprocess.Popen[bytes] | None = None,
                 timeout_s: float = 30.0) -> None:
    """Until the SITL listens on `port`; fails at once, with its stderr, if it exited."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc is not None and proc.poll() is not None:
            err = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
            raise RuntimeError(f"the SITL exited with {proc.returncode}: {err}")
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                return
        except OSError:
            time.sleep(0.05)
    raise TimeoutError(f"nothing listens on 127.0.0.1:{port}")


@dataclass
class SitlProcess:
    proc: subprocess.Popen[bytes]
    report_dir: Path

    def stop(self) -> dict[str, Any]:
        """SIGTERM, wait, and return report.json."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        self.proc.wait(timeout=30)
        data: dict[str, Any] = json.loads((self.report_dir / "report.json").read_text())
        return data


@contextmanager
def sitl_process(tmp_path: Path, mavlink: list[str], speedup: float = 10.0,
                 model: str = "kinematic", sysid: int = 1,
                 extra_args: tuple[str, ...] = (), start: str = "air"
                 ) -> Iterator[SitlProcess]:
    """`python -m sitl run` in another process; SIGTERM and wait on exit."""
    scenario = tmp_path / "scenario.toml"
    scenario.write_text(scenario_text(model, start=start))
    report_dir = tmp_path / "report"
    cmd = [sys.executable, "-m", "sitl", "run", "--scenario", str(scenario),
           "--speedup", str(speedup), "--report-dir", str(report_dir), "--sysid", str(sysid)]
    for url in mavlink:
        cmd += ["--mavlink", url]
    cmd += list(extra_args)
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    handle = SitlProcess(proc, report_dir)
    try:
        yield handle
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
