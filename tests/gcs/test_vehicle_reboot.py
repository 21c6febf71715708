"""A vehicle that reboots while the daemon commands it: `sitl run` stopped and started again on
the same link (its clock starts at 0 again), against a `gcs run` daemon over UDP loopback. Once
the link has confirmed the step back, the daemon's events are on the new clock."""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import pytest

from tests.gcs.conftest import sitl_process, write_scenario
from tests.gcs.daemon_process import DaemonProcess

pytestmark = [pytest.mark.integration, pytest.mark.timeout(240)]

SPEEDUP = 5.0


def _vehicle_time_s(line: str) -> float:
    return float(line.split("vehicle_time_s=")[1].split()[0])


def test_the_override_after_a_reboot_is_timed_on_the_new_clock(tmp_path: Path) -> None:
    scenario = write_scenario(tmp_path / "s.toml", duration=120.0)
    # The restarted vehicle speaks from a new UDP port: the daemon follows the sender.
    daemon = DaemonProcess(tmp_path, "--gcs-behaviour", "step_response", "--gcs-start-s", "1",
                           "--steps=10,0,600", "--follow-sender", "true")
    first: subprocess.Popen[bytes] | None = None
    second: subprocess.Popen[bytes] | None = None
    try:
        daemon.wait_for("event=started", 60.0)
        first = sitl_process(scenario, daemon.port, tmp_path / "a", speedup=SPEEDUP)
        daemon.wait_for("event=mode_confirmed mode=GUIDED", 60.0)
        time.sleep(30.0 / SPEEDUP)  # 30 s of the first boot's clock in command
        first.terminate()
        first.wait(30)
        second = sitl_process(scenario, daemon.port, tmp_path / "b", speedup=SPEEDUP)
        daemon.wait_for("event=mode_override", 60.0)
    finally:
        for proc in (first, second):
            if proc is not None and proc.poll() is None:
                proc.terminate()
                proc.wait(30)
        report = daemon.stop()
    log = daemon.log
    confirmed = next(line for line in log.splitlines() if "event=mode_confirmed" in line)
    override = next(line for line in log.splitlines() if "event=mode_override" in line)
    assert "vehicle_rebooted system=1" in log, log[-3000:]
    assert _vehicle_time_s(confirmed) < 5.0
    # The second boot's clock: seconds since it started, not the first boot's 30 s and more.
    assert _vehicle_time_s(override) < 10.0, override
    assert "mode=AUTO" in override
    assert report["pipeline"]["clock_restarts"] == 1
    switches = report["mode_switches"]
    assert [e["kind"] for e in switches][-1] == "override"
    assert switches[-1]["time_s"] < 10.0
