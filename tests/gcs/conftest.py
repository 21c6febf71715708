"""Shared pieces of the cross-process ground-station tests."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.gcs.mosquitto_broker import MosquittoBroker

ROOT = Path(__file__).resolve().parents[2]
PYTHON = sys.executable

KINEMATIC_SCENARIO = """
name = "{name}"
duration_s = {duration}
seed = 2

[aircraft]
model = "kinematic"
airspeed_mps = 13.0
altitude_m = 60.0

[parameters]
ROLL_LIMIT_DEG = 35.0

[[waypoints]]
north_m = 300.0
east_m = 0.0
altitude_m = 60.0

[[waypoints]]
north_m = 300.0
east_m = 300.0
altitude_m = 60.0

[gcs]
behaviour = "step_response"
start_s = 2.0

[[gcs.steps]]
roll_deg = 20.0
hold_s = 3.0

[[gcs.steps]]
roll_deg = -50.0
hold_s = {last_hold}
"""


def write_scenario(path: Path, name: str = "gcs_test", duration: float = 14.0,
                   last_hold: float = 60.0) -> Path:
    path.write_text(KINEMATIC_SCENARIO.format(name=name, duration=duration,
                                              last_hold=last_hold))
    return path


def sitl_process(scenario: Path, port: int, report_dir: Path, speedup: float = 10.0,
                 lockstep: bool = False) -> subprocess.Popen[bytes]:
    """`sitl run` sending to `port`; with `lockstep`, its steps wait for the daemon's answers
    (sitl.lockstep), so what the daemon sees and sends does not depend on the machine's load."""
    return subprocess.Popen(
        [PYTHON, "-m", "sitl", "run", "--scenario", str(scenario), "--mavlink",
         f"udpout:127.0.0.1:{port}", "--speedup", str(speedup), "--report-dir",
         str(report_dir), *(["--lockstep"] if lockstep else [])], cwd=ROOT,
        stdin=subprocess.DEVNULL, stderr=subprocess.PIPE)


@pytest.fixture(scope="session")
def flown_step_response(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, int, str]:
    """`gcs fly --scenario examples/step_response.toml --speedup 10`, once per session:
    (report folder, exit status, stdout)."""
    report_dir = tmp_path_factory.mktemp("fly") / "report"
    done = subprocess.run(
        [PYTHON, "-m", "gcs", "fly", "--scenario", str(ROOT / "examples/step_response.toml"),
         "--speedup", "10", "--report-dir", str(report_dir)], cwd=ROOT, capture_output=True,
        text=True, timeout=90)
    return report_dir, done.returncode, done.stdout


@pytest.fixture
def broker(tmp_path: Path) -> Iterator[MosquittoBroker]:
    """A Mosquitto of the test's own on a free loopback port, stopped afterwards."""
    with MosquittoBroker(tmp_path) as running:
        yield running
