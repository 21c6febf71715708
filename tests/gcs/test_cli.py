"""The `gcs` command line: bad input, `gcs fly` end to end, and `gcs run` under SIGTERM."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import time
from pathlib import Path

import pytest

from flighttest.fly import free_udp_port
from gcs.cli import SUBCOMMANDS, main, register_subcommand
from tests.gcs.conftest import PYTHON, ROOT, sitl_process, write_scenario


@pytest.mark.parametrize(("argv", "needle"), [
    ([], "expected a command"),
    (["fly"], "--scenario"),
    (["fly", "--scenario", "/nonexistent.toml"], "scenario file not found"),
    (["fly", "--scenario", "examples/step_response.toml", "--speedup", "-1"], "must be > 0"),
    (["run", "--connect", "udpn:127.0.0.1:1"], "unknown kind 'udpn'"),
    (["run", "--gcs-behaviour", "step_responce"], "did you mean 'step_response'"),
    (["run", "--steps", "20,0"], "ROLL_DEG,PITCH_DEG,HOLD_S"),
    (["replay", "/nonexistent.tlog"], "tlog not found"),
])
def test_bad_command_lines_exit_2_naming_the_problem(argv: list[str], needle: str,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv, environ={}) == 2
    assert needle in capsys.readouterr().err


def test_a_config_file_with_a_typo_exits_2(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "gcs.toml"
    path.write_text("[vision]\nhfov_dg = 60\n")
    assert main(["run", "--config", str(path)], environ={}) == 2
    assert "vision.hfov_dg: unknown key" in capsys.readouterr().err
    assert main(["run"], environ={"GCS_CONECT": "udpin:127.0.0.1:1"}) == 2
    assert "GCS_CONECT" in capsys.readouterr().err


def test_a_bad_gcs_table_in_a_scenario_exits_2(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    text = (ROOT / "examples/step_response.toml").read_text().replace(
        'behaviour = "step_response"', 'behaviour = "stepresponse"')
    path = tmp_path / "bad.toml"
    path.write_text(text)
    assert main(["fly", "--scenario", str(path), "--report-dir", str(tmp_path / "r")],
                environ={}) == 2
    assert "unknown behaviour 'stepresponse'" in capsys.readouterr().err


def test_steps_take_a_value_starting_with_a_minus_as_a_separate_argument() -> None:
    from gcs.cli import make_parser

    args = make_parser().parse_args(["run", "--steps", "-25,0,30;0,0,2", "--tlog", "x.tlog"])
    assert args.steps == "-25,0,30;0,0,2"
    assert make_parser().parse_args(["run", "--steps=-5,0,1"]).steps == "-5,0,1"


def test_the_subcommand_registry_is_open() -> None:
    register_subcommand("probe_cmd", "test", lambda p: p.add_argument("--x", type=int),
                        lambda args, env: 7 if args.x == 3 else 0)
    try:
        assert main(["probe_cmd", "--x", "3"], environ={}) == 7
        with pytest.raises(ValueError, match="already registered"):
            register_subcommand("run", "again", lambda p: None, lambda a, e: 0)
    finally:
        del SUBCOMMANDS["probe_cmd"]


def test_gcs_fly_writes_the_merged_report_with_step_metrics(
        flown_step_response: tuple[Path, int, str]) -> None:
    report_dir, status, stdout = flown_step_response
    assert status == 0, stdout
    report = json.loads((report_dir / "report.json").read_text())
    assert report["ended_by"] == "duration" and report["sitl_exit_status"] == 0
    assert report["setpoint_rate_hz"] >= 10.0
    assert [e["kind"] for e in report["mode_switches"]] == ["request", "confirmed", "handback",
                                                            "resumed"]
    assert report["frames_received"] == 0 and report["frames_dropped"] == 0
    assert "loop_latency_ms_p99" in report
    steps = report["gcs"]["behaviour_report"]["steps"]
    rolls = [m for m in steps if m["axis"] == "roll"]
    assert [round(math.degrees(m["target_rad"])) for m in rolls] == [20, -20, 0]
    for m in rolls:
        assert 0.0 < m["rise_time_s"] < 2.0
        assert abs(m["steady_state_error_rad"]) < math.radians(3.0)
    assert (report_dir / "flight.tlog").stat().st_size > 0
    assert "rise" in stdout and "report:" in stdout


def test_sigterm_hands_control_back_before_the_daemon_exits(tmp_path: Path) -> None:
    scenario = write_scenario(tmp_path / "s.toml", duration=20.0)
    port = free_udp_port()
    gcs = subprocess.Popen(
        [PYTHON, "-m", "gcs", "run", "--connect", f"udpin:127.0.0.1:{port}", "--config",
         str(_config(tmp_path))], cwd=ROOT, stdin=subprocess.DEVNULL, stderr=subprocess.PIPE,
        text=True)
    assert gcs.stderr is not None
    lines: list[str] = []

    def wait_for(event: str) -> None:
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline:
            line = gcs.stderr.readline()  # type: ignore[union-attr]
            lines.append(line)
            if event in line:
                return
        pytest.fail("".join(lines))

    wait_for("event=started")
    sitl = sitl_process(scenario, port, tmp_path / "r")
    wait_for("event=mode_confirmed")
    time.sleep(0.3)
    gcs.send_signal(signal.SIGTERM)
    _, rest = gcs.communicate(timeout=30)
    sitl.wait(timeout=30)
    log = "".join(lines) + rest
    assert gcs.returncode == 0, log
    assert "event=mode_resumed" in log, log
    assert log.index("event=stopping reason=sigterm") < log.index("event=mode_resumed")
    assert "Traceback" not in log
    sitl_report = json.loads((tmp_path / "r/report.json").read_text())
    assert [(c["from"], c["to"]) for c in sitl_report["mode_changes"]] == [
        ("AUTO", "GUIDED"), ("GUIDED", "AUTO")]


def _config(tmp_path: Path) -> Path:
    path = tmp_path / "gcs.toml"
    path.write_text('[gcs]\nbehaviour = "step_response"\nstart_s = 1.0\n'
                    '[[gcs.steps]]\nroll_deg = 15.0\nhold_s = 100.0\n')
    return path
