"""The daemon's safety floor and take-command gate (gcs.safety_floor), flown as separate
processes: a `sitl run --lockstep` 6-DOF vehicle and a `gcs run` daemon over UDP loopback, the
outcome on the sim clock whatever the machine's load."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import pytest

from tests.gcs.daemon_process import DaemonProcess, sitl_lockstep

pytestmark = [pytest.mark.integration, pytest.mark.timeout(300)]

BANK_SCENARIO = """
name = "floor"
duration_s = {duration}
seed = 3
[aircraft]
model = "6dof"
airspeed_mps = 22.0
altitude_m = {altitude}
[parameters]
ROLL_LIMIT_DEG = 45.0
[[waypoints]]
north_m = 600.0
east_m = 0.0
altitude_m = {altitude}
[[waypoints]]
north_m = 600.0
east_m = 600.0
altitude_m = {altitude}
"""


def fly_bank(tmp_path: Path, *flags: str, altitude_m: float = 60.0,
             duration_s: float = 40.0) -> tuple[dict[str, Any], str, list[dict[str, str]]]:
    """The issue's case: step_response holding a 20 deg bank at pitch 0 from 3 s; (daemon
    report, daemon log, SITL truth rows)."""
    scenario = tmp_path / "bank.toml"
    scenario.write_text(BANK_SCENARIO.format(duration=duration_s, altitude=altitude_m))
    daemon = DaemonProcess(tmp_path, "--gcs-behaviour", "step_response", "--gcs-start-s", "3",
                           "--steps=20,0,600", *flags)
    sitl = None
    try:
        daemon.wait_for("event=started", 60.0)
        sitl = sitl_lockstep(scenario, [f"udpout:127.0.0.1:{daemon.port}"], tmp_path / "r")
        _, err = sitl.communicate(timeout=240)
        assert sitl.returncode == 0, err.decode(errors="replace")[-2000:]
    finally:
        if sitl is not None and sitl.poll() is None:
            sitl.kill()
            sitl.wait(5)
        report = daemon.stop()
    with open(tmp_path / "r" / "truth.csv", newline="") as f:
        truth = list(csv.DictReader(f))
    return report, daemon.log, truth


def _events(log: str, name: str) -> list[str]:
    return [line for line in log.splitlines() if f"event={name} " in line]


@pytest.mark.parametrize("action", ["handback", "climb"])
def test_a_held_bank_at_pitch_zero_is_stopped_above_the_floor(tmp_path: Path,
                                                              action: str) -> None:
    """20 deg of bank at pitch 0 sinks the 6-DOF from 60 m; with the floor at 45 m above home
    the daemon lets go (or climbs wings level first) before it: the vehicle never goes under
    45 m, the trip is logged once and counted, and the report says why."""
    report, log, truth = fly_bank(tmp_path, "--safety-min-altitude-m", "45",
                                  "--safety-floor-action", action)
    guided = [r for r in truth if r["mode"] == "GUIDED"]
    assert guided, log[-3000:]
    lowest = min(float(r["altitude_m"]) for r in truth if float(r["time_s"]) > 3.0)
    assert lowest > 45.0, (lowest, log[-3000:])
    trips = _events(log, "safety_floor")
    assert len(trips) == 1 and "reason=altitude" in trips[0] and f"action={action}" in trips[0]
    safety = report["safety"]
    assert safety["trips"] == {"altitude": 1}
    assert safety["last_trip"]["action"] == action
    assert report["behaviour_report"]["ended_by"] == "safety_floor: altitude"
    # Handed back to the mode command was taken from, and not taken again.
    kinds = [(e["kind"], e["mode"]) for e in report["mode_switches"]]
    assert kinds[-2:] == [("handback", "AUTO"), ("resumed", "AUTO")], kinds
    assert sum(1 for k, m in kinds if k == "request" and m == "GUIDED") == 1
    if action == "climb":
        assert len(_events(log, "safety_recovered")) == 1
        climbing = [r for r in guided if float(r["sp_pitch_rad"]) > 0.1]
        assert climbing and all(abs(float(r["sp_roll_rad"])) < 1e-6 for r in climbing)


def test_without_the_floor_the_same_bank_sinks_through_it(tmp_path: Path) -> None:
    """The control case: the floor at 0 m and no progress limit, the same flight goes under
    45 m (so the test above can fail)."""
    report, _, truth = fly_bank(tmp_path, "--safety-min-altitude-m", "0",
                                  "--safety-max-no-progress-s", "0", duration_s=25.0)
    lowest = min(float(r["altitude_m"]) for r in truth if float(r["time_s"]) > 3.0)
    assert lowest < 45.0, lowest
    assert report["safety"]["trips"] == {}


def test_a_behaviour_making_no_progress_is_handed_back_after_the_configured_time(
        tmp_path: Path) -> None:
    """Circling in place (the held bank, floor well below) gets nowhere new after half an orbit
    (~135 m radius: ~270 m from where command was taken); 10 s later the daemon hands back."""
    report, log, truth = fly_bank(tmp_path, "--safety-min-altitude-m", "15",
                                  "--safety-max-no-progress-s", "10", altitude_m=100.0,
                                  duration_s=50.0)
    trips = _events(log, "safety_no_progress")
    assert len(trips) == 1, log[-3000:]
    safety = report["safety"]
    assert safety["trips"] == {"no_progress": 1}
    trip_s = safety["last_trip"]["time_s"]
    switches = report["mode_switches"]
    confirmed = next(e["time_s"] for e in switches if e["kind"] == "confirmed")
    # Half an orbit at 22 m/s and 20 deg (pi R / V with R = V^2 / (g tan 20 deg)), plus 10 s.
    assert 20.0 < trip_s - confirmed < 40.0, (confirmed, trip_s)
    handback = next(e for e in switches if e["kind"] == "handback")
    assert handback["time_s"] == pytest.approx(trip_s, abs=0.05)
    assert report["behaviour_report"]["ended_by"] == "safety_floor: no_progress"
    after = [r for r in truth if float(r["time_s"]) > trip_s + 2.0]
    assert after and all(r["mode"] == "AUTO" for r in after)
