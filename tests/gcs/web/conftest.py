"""A live ground station with its web view: `gcs run --web` and `sitl run` as separate
processes over UDP loopback, shared by the web tests of a module."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from flighttest.fly import free_udp_port

ROOT = Path(__file__).resolve().parents[3]
TOKEN = "test-token-0123456789abcdef"

WEB_SCENARIO = """
name = "{name}"
duration_s = {duration}
seed = 4

[aircraft]
model = "kinematic"
airspeed_mps = 13.0
altitude_m = 40.0

[parameters]
AIRSPEED_MIN = 10.0
ROLL_LIMIT_DEG = 35.0

[mission]
end_action = "loop"

[[waypoints]]
north_m = 260.0
east_m = 0.0
altitude_m = 40.0

[[waypoints]]
north_m = 260.0
east_m = 260.0
altitude_m = 40.0

[[waypoints]]
north_m = 0.0
east_m = 260.0
altitude_m = 40.0

[[waypoints]]
north_m = 0.0
east_m = 0.0
altitude_m = 40.0

# Beside the first leg: in the camera's view for a while, never in the way.
[[obstacles]]
shape = "cylinder"
north_m = 170.0
east_m = 45.0
radius_m = 5.0
height_m = 70.0
color = "red"

[camera.front]
enabled = true
width_px = 320
height_px = 240
hfov_deg = 60.0
fps = 10.0
jpeg_quality = 75

[gcs]
behaviour = "none"
"""

VISION_FLAGS = ["--vision-width-px", "320", "--vision-height-px", "240"]


def write_web_scenario(path: Path, name: str = "web_test", duration: float = 120.0) -> Path:
    path.write_text(WEB_SCENARIO.format(name=name, duration=duration), encoding="utf-8")
    return path


def free_tcp_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def get_json(url: str, timeout_s: float = 5.0) -> Any:
    with urllib.request.urlopen(url, timeout=timeout_s) as response:
        return json.loads(response.read())


def wait_for(predicate: Any, timeout_s: float, what: str, period_s: float = 0.2) -> Any:
    deadline = time.monotonic() + timeout_s
    last_error: Exception | None = None
    while time.monotonic() < deadline:
        try:
            value = predicate()
        except (OSError, ValueError) as exc:
            last_error = exc
            value = None
        if value:
            return value
        time.sleep(period_s)
    raise AssertionError(f"timed out waiting for {what} (last error: {last_error})")


@dataclass
class LiveStation:
    """A running `gcs run --web` against a running `sitl run`."""

    base_url: str
    gcs: subprocess.Popen[bytes]
    sitl: subprocess.Popen[bytes]
    report_dir: Path
    udp_port: int = 0

    def vehicles(self) -> list[dict[str, Any]]:
        return list(get_json(self.base_url + "api/vehicles"))


def _stop(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@contextlib.contextmanager
def live_station(tmp: Path, duration_s: float = 120.0, speedup: float = 3.0,
                 token: str | None = TOKEN, flags: Sequence[str] = ()) -> Iterator[LiveStation]:
    """`gcs run` (behaviour none, web view on a free loopback port, the token from
    GCS_WEB_TOKEN, more `flags`) and `sitl run` flying `WEB_SCENARIO`, until the block
    ends."""
    scenario = write_web_scenario(tmp / "web.toml", duration=duration_s)
    udp, web = free_udp_port(), free_tcp_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("GCS_")}
    if token is not None:
        env["GCS_WEB_TOKEN"] = token
    gcs = subprocess.Popen(
        [sys.executable, "-m", "gcs", "run", "--connect", f"udpin:127.0.0.1:{udp}", "--web",
         f"127.0.0.1:{web}", "--gcs-behaviour", "none", *VISION_FLAGS, *flags], cwd=ROOT,
        env=env,
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    base = f"http://127.0.0.1:{web}/"
    sitl: subprocess.Popen[bytes] | None = None
    try:
        wait_for(lambda: get_json(base + "api/vehicles") is not None, 30.0, "the web view")
        sitl = subprocess.Popen(
            [sys.executable, "-m", "sitl", "run", "--scenario", str(scenario), "--mavlink",
             f"udpout:127.0.0.1:{udp}", "--speedup", str(speedup), "--report-dir",
             str(tmp / "sitl")], cwd=ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL)
        station = LiveStation(base, gcs, sitl, tmp / "sitl", udp)
        wait_for(lambda: any(v["vehicle_time_s"] and v["cameras"] and v["north_m"] is not None
                             for v in station.vehicles()), 40.0, "telemetry and video")
        yield station
    finally:
        if sitl is not None:
            _stop(sitl)
        _stop(gcs)
        if gcs.stderr is not None:
            gcs.stderr.close()


@pytest.fixture(scope="module")
def station(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveStation]:
    with live_station(tmp_path_factory.mktemp("web")) as running:
        yield running
