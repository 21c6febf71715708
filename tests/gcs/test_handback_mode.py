"""Hand-back goes to the mode command was taken from (issue 20): RTL after the mission ended,
LOITER after an operator's fallback, the operator's choice over both; AUTO only when the
vehicle's mode was never seen. The ModeManager on its own, then `gcs run` against `sitl run`
taking command from RTL and handing back to RTL (the mission is not restarted)."""

from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path

from flighttest.fly import free_udp_port
from gcs.link import PLANE_MODES
from gcs.setpoints import CommandState, ModeManager
from tests.gcs.conftest import PYTHON, ROOT, sitl_process


def _requested_mode(messages: list[object]) -> str:
    (msg,) = messages
    number = int(msg.param2)  # type: ignore[attr-defined]
    return next(name for name, n in PLANE_MODES.items() if n == number)


def _take_then_hand_back(modes: ModeManager, from_mode: str | None) -> str:
    modes.update(0.0, True, from_mode)
    modes.update(0.1, True, "GUIDED")
    assert modes.state is CommandState.IN_COMMAND
    out, events = modes.update(0.2, False, "GUIDED")
    assert [e.kind for e in events] == ["handback"]
    return _requested_mode(out)


def test_hand_back_returns_to_the_mode_command_was_taken_from() -> None:
    assert _take_then_hand_back(ModeManager(1), "RTL") == "RTL"
    assert _take_then_hand_back(ModeManager(1), "LOITER") == "LOITER"
    assert _take_then_hand_back(ModeManager(1), "AUTO") == "AUTO"
    assert _take_then_hand_back(ModeManager(1), None) == "AUTO"  # never seen: resume


def test_an_operators_choice_wins_for_that_hand_back_only() -> None:
    modes = ModeManager(1)
    modes.update(0.0, True, "AUTO")
    modes.update(0.1, True, "GUIDED")
    modes.handback_mode = "LOITER"
    out, _ = modes.release(0.2, "operator stop")
    assert _requested_mode(out) == "LOITER"
    modes.update(0.3, False, "LOITER")
    assert modes.state is CommandState.AUTOPILOT
    # Taken again from LOITER: handed back to LOITER, not to the mission (AUTO).
    assert _take_then_hand_back(modes, "LOITER") == "LOITER"


def test_a_retried_hand_back_asks_for_the_same_mode() -> None:
    modes = ModeManager(1, retry_s=1.0)
    modes.update(0.0, True, "RTL")
    modes.update(0.1, True, "GUIDED")
    modes.update(0.2, False, "GUIDED")
    out, events = modes.update(1.3, False, "GUIDED")
    assert [e.kind for e in events] == ["request"] and _requested_mode(out) == "RTL"


RTL_SCENARIO = """
name = "handback_rtl"
duration_s = 30
seed = 2
[aircraft]
model = "kinematic"
airspeed_mps = 13.0
altitude_m = 60.0
[mission]
end_action = "rtl"
[[waypoints]]
north_m = 80.0
east_m = 0.0
altitude_m = 60.0
"""


def test_gcs_run_hands_back_to_rtl_after_the_mission_ended(tmp_path: Path) -> None:
    scenario = tmp_path / "rtl.toml"
    scenario.write_text(RTL_SCENARIO)
    port = free_udp_port()
    gcs = subprocess.Popen(
        [PYTHON, "-m", "gcs", "run", "--connect", f"udpin:127.0.0.1:{port}",
         "--steps", "15,0,3", "--gcs-start-s", "14", "--exit-after-link-lost-s", "1.0"],
        cwd=ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True)
    assert gcs.stderr is not None
    head: list[str] = []
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline and "event=started" not in (head or [""])[-1]:
        head.append(gcs.stderr.readline())
    sitl = sitl_process(scenario, port, tmp_path / "r")
    try:
        _, err = gcs.communicate(timeout=60)
        sitl.wait(timeout=30)
    finally:
        for proc in (gcs, sitl):
            if proc.poll() is None:
                proc.kill()
                proc.wait(timeout=10)
        if sitl.stderr is not None:
            sitl.stderr.close()
    assert gcs.returncode == 0, "".join(head) + err
    report = json.loads((tmp_path / "r/report.json").read_text())
    changes = [(c["from"], c["to"]) for c in report["mode_changes"]]
    assert changes == [("AUTO", "RTL"), ("RTL", "GUIDED"), ("GUIDED", "RTL")], changes
