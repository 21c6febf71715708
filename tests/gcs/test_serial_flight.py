"""The daemon flies the SITL over a 57,600-baud serial link: two processes, a pseudo-terminal
pair wired as a null-modem cable, `gcs run --connect serial:...` against
`sitl run --mavlink serial:...`, the step_response behaviour commanding the aircraft."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.null_modem import null_modem

BAUD = 57600

SCENARIO = """
name = "serial_steps"
duration_s = 16
seed = 3

[aircraft]
model = "6dof"
airspeed_mps = 25.0
altitude_m = 100.0
heading_deg = 0.0

[parameters]
ROLL_LIMIT_DEG = 45.0

[[waypoints]]
north_m = 600.0
east_m = 0.0
altitude_m = 100.0

[[waypoints]]
north_m = 600.0
east_m = 600.0
altitude_m = 100.0
"""


def _env() -> dict[str, str]:
    root = str(Path(__file__).resolve().parents[2])
    return {**os.environ, "PYTHONPATH": root}


def fly_over_serial(tmp_path: Path, scenario_text: str, steps: str,
                    gcs_extra: tuple[str, ...] = ()) -> tuple[dict, dict, int]:
    """(SITL report, daemon report, bytes the cable carried) of one flight over a null modem."""
    scenario = tmp_path / "scenario.toml"
    scenario.write_text(scenario_text, encoding="utf-8")
    with null_modem() as cable:
        gcs = subprocess.Popen(
            [sys.executable, "-m", "gcs", "run", "--connect",
             f"serial:{cable.device_a}:{BAUD}", "--steps", steps, "--gcs-start-s", "3",
             "--exit-after-link-lost-s", "2", "--report", str(tmp_path / "gcs.json"),
             *gcs_extra],
            env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        try:
            sitl = subprocess.run(
                [sys.executable, "-m", "sitl", "run", "--scenario", str(scenario),
                 "--mavlink", f"serial:{cable.device_b}:{BAUD}", "--speedup", "4",
                 "--lockstep", "--report-dir", str(tmp_path / "sitl")],
                env=_env(), capture_output=True, text=True, timeout=240)
            out, _ = gcs.communicate(timeout=60)
        finally:
            if gcs.poll() is None:
                gcs.kill()
                gcs.wait()
        carried = cable.bytes_a_to_b + cable.bytes_b_to_a
    assert sitl.returncode == 0, sitl.stderr
    assert gcs.returncode == 0, out.decode("utf-8", "replace")[-3000:]
    sitl_report = json.loads((tmp_path / "sitl" / "report.json").read_text(encoding="utf-8"))
    gcs_report = json.loads((tmp_path / "gcs.json").read_text(encoding="utf-8"))
    return sitl_report, gcs_report, carried


@pytest.mark.timeout(300)
def test_daemon_commands_steps_over_a_57600_baud_pseudo_terminal(tmp_path: Path) -> None:
    sitl, gcs, carried = fly_over_serial(tmp_path, SCENARIO, "20,0,4;-20,0,4;0,0,3")
    # Telemetry reached the daemon and the behaviour ran its steps from it.
    steps = gcs["behaviour_report"]["steps"]
    assert {m["index"] for m in steps} == {0, 1, 2}
    rolls = [m for m in steps if m["axis"] == "roll" and m["index"] < 2]
    assert all(m["rise_time_s"] is not None for m in rolls), steps
    assert gcs["setpoint_rate_hz"] == pytest.approx(25.0, rel=0.1)
    # The vehicle obeyed the setpoints at their rate, and they were fresh when they came.
    assert sitl["setpoint_rate_received_hz"] == pytest.approx(25.0, rel=0.1)
    assert sitl["setpoints_received"] > 200
    assert sitl["setpoint_age_ms"]["p99"] < 250.0
    # The link was the UART's: 5,760 bytes/s each way, nothing dropped at 57,600 baud.
    link = sitl["telemetry_links"][0]
    assert link["downlink"]["bandwidth_bytes_per_s"] == pytest.approx(BAUD / 10)
    assert link["uplink"]["bandwidth_bytes_per_s"] == pytest.approx(BAUD / 10)
    assert link["downlink"]["items_dropped_queue_full"] == 0
    assert link["uplink"]["items_dropped_queue_full"] == 0
    assert carried > 10_000
