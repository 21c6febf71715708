"""`sitl run`: the report folder, exit statuses, bad input on stderr without a traceback,
signals ending a run with its report, attachments around the run loop."""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sitl import cli
from sitl.simulation import Simulation
from sitl.truth_log import read_truth_log

ROOT = Path(__file__).resolve().parents[2]
PYTHON = sys.executable

SHORT = """
name = "short"
duration_s = 4
[aircraft]
model = "kinematic"
airspeed_mps = 13
altitude_m = 50
[[waypoints]]
north_m = 100
east_m = 0
altitude_m = 50
"""


def _sitl(*args: str, **kw: object) -> subprocess.CompletedProcess[str]:
    done: subprocess.CompletedProcess[str] = subprocess.run(
        [PYTHON, "-m", "sitl", *args], cwd=ROOT, capture_output=True, text=True, timeout=120,
        check=False, **kw)  # type: ignore[call-overload]
    return done


def test_run_square_writes_the_report_folder(tmp_path: Path) -> None:
    out = tmp_path / "rep"
    done = _sitl("run", "--scenario", "examples/square.toml", "--speedup", "0",
                 "--report-dir", str(out))
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""  # quiet when not on a terminal
    report = json.loads((out / "report.json").read_text())
    for key in ("duration_s", "waypoints_reached", "max_cross_track_m", "real_time_factor",
                "scenario", "model", "mode_changes"):
        assert key in report
    assert report["scenario"] == "square" and report["model"] == "6dof"
    assert report["ended_by"] == "duration" and report["duration_s"] == pytest.approx(120.0)
    assert report["waypoints_reached"] >= 4
    # Corners cut from the turn distance on: near each corner, and close to the legs.
    assert max(report["closest_approach_m"]) < 90.0
    assert report["max_cross_track_m"] < 30.0
    assert (out / "ground_track.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    log = read_truth_log(out / "truth.csv")
    assert log["time_s"][-1] == pytest.approx(120.0)


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "s.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("text,needle", [
    ("name = \n", "malformed TOML"),
    (SHORT.replace("airspeed_mps", "airsped_mps"), "aircraft.airsped_mps: unknown key"),
    (SHORT.replace("airspeed_mps = 13", 'airspeed_mps = "fast"'),
     "aircraft.airspeed_mps: expected a number, got 'fast'"),
    (SHORT.replace("altitude_m = 50\n[[", "altitude_m = nan\n[["), "aircraft.altitude_m"),
    (SHORT.replace("airspeed_mps = 13", "airspeed_mps = -4"), "aircraft.airspeed_mps: must be"),
    ("waypoints = []\n" + SHORT.split("[[waypoints]]")[0], "at least one waypoint"),
])
def test_bad_scenarios_exit_2_with_the_problem_on_stderr(tmp_path: Path, text: str,
                                                         needle: str,
                                                         capsys: pytest.CaptureFixture[str]
                                                         ) -> None:
    path = _write(tmp_path, text)
    status = cli.main(["run", "--scenario", str(path), "--report-dir", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert status == 2
    assert needle in err and "Traceback" not in err
    assert not (tmp_path / "r" / "report.json").exists()


@pytest.mark.parametrize("args,needle", [
    (["run", "--scenario", "no/such/file.toml"], "scenario file not found"),
    (["run", "--scenario", "examples/square.toml", "--speedup", "-1"], "--speedup"),
    (["run", "--scenario", "examples/square.toml", "--speedup", "nan"], "--speedup"),
    (["run", "--scenario", "examples/square.toml", "--sysid", "300"], "--sysid"),
    (["run"], "--scenario"),
    (["fly"], "invalid choice"),
    ([], "expected a command"),
])
def test_bad_command_lines_exit_2(args: list[str], needle: str,
                                  capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(args) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err


def test_bad_input_from_a_real_process_has_no_traceback(tmp_path: Path) -> None:
    done = _sitl("run", "--scenario", str(_write(tmp_path, SHORT.replace("= 13", "= 1e999"))))
    assert done.returncode == 2
    assert "aircraft.airspeed_mps" in done.stderr and "Traceback" not in done.stderr


@pytest.mark.parametrize("signum,status,name", [(signal.SIGINT, 130, "sigint"),
                                                (signal.SIGTERM, 143, "sigterm")])
def test_a_signal_mid_run_still_writes_the_report(tmp_path: Path, signum: int, status: int,
                                                  name: str) -> None:
    out = tmp_path / "rep"
    proc = subprocess.Popen([PYTHON, "-m", "sitl", "run", "--scenario",
                             "examples/kinematic_square.toml", "--speedup", "1",
                             "--report-dir", str(out)], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60.0
        truth = out / "truth.csv"
        while time.monotonic() < deadline:
            if truth.exists() and truth.stat().st_size > 4000:
                break
            time.sleep(0.05)
        os.kill(proc.pid, signum)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == status, err
    report = json.loads((out / "report.json").read_text())
    assert report["ended_by"] == name
    assert 0.0 < report["duration_s"] < 150.0
    assert (out / "ground_track.png").exists()


class _Recorder:
    def __init__(self, options: cli.RunOptions) -> None:
        self.options = options
        self.events: list[str] = []
        self.steps = 0

    def start(self, sim: Simulation) -> None:
        self.events.append("start")
        sim.add_step_hook(lambda t, s: setattr(self, "steps", self.steps + 1))

    def stop(self, sim: Simulation) -> None:
        self.events.append(f"stop at {sim.time_s:.2f}")


def test_attachments_get_the_options_and_wrap_the_run(tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    made: list[_Recorder] = []

    def factory(sim: Simulation, options: cli.RunOptions) -> list[_Recorder]:
        made.append(_Recorder(options))
        return made[-1:]

    monkeypatch.setattr(cli, "ATTACHMENT_FACTORIES", [factory])
    status = cli.main(["run", "--scenario", str(_write(tmp_path, SHORT)), "--speedup", "0",
                       "--report-dir", str(tmp_path / "r"), "--mavlink", "udpout:127.0.0.1:14550",
                       "--mavlink", "tcpin:127.0.0.1:5760", "--sysid", "7"])
    assert status == 0
    (rec,) = made
    assert rec.options.mavlink == ("udpout:127.0.0.1:14550", "tcpin:127.0.0.1:5760")
    assert rec.options.sysid == 7
    assert rec.events == ["start", "stop at 4.00"]
    assert rec.steps == 200


def test_progress_bar_only_on_a_terminal() -> None:
    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    tty, pipe = Tty(), io.StringIO()
    for stream in (tty, pipe):
        bar = cli._Progress(stream, 10.0)
        bar.update(5.0, 1.0, force=True)
        bar.finish()
    assert "5.0/10.0 s" in tty.getvalue() and "#" * 15 in tty.getvalue()
    assert pipe.getvalue() == ""


def test_default_report_dir_is_named_after_the_scenario(tmp_path: Path,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    path = _write(tmp_path, SHORT)
    monkeypatch.chdir(tmp_path)
    assert cli.main(["run", "--scenario", str(path), "--speedup", "0"]) == 0
    assert (tmp_path / "reports" / "short" / "report.json").exists()
