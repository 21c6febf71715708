"""`sitl run --mavlink URL --sysid N`: option parsing and the attachment wiring."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from sitl.cli import EXIT_BAD_INPUT, EXIT_OK, main, parse_run_options
from sitl.mavlink_server import mavlink_attachments
from sitl.mavlink_vehicle_base import COUNTERS
from tests.sitl.mavlink_harness import scenario_text


def test_bare_mavlink_flag_serves_the_ardupilot_default_endpoint() -> None:
    options = parse_run_options(["run", "--scenario", "x.toml", "--mavlink"])
    assert options.mavlink == ("tcpin:127.0.0.1:5760",)
    options = parse_run_options(["run", "--scenario", "x.toml", "--mavlink", "udpin:0.0.0.0:1",
                                 "--mavlink", "udpout:127.0.0.1:2?delay=0.1", "--sysid", "9"])
    assert options.mavlink == ("udpin:0.0.0.0:1", "udpout:127.0.0.1:2?delay=0.1")
    assert options.sysid == 9


def test_bad_mavlink_url_is_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    status = main(["run", "--scenario", str(tmp_path / "x.toml"), "--mavlink", "tcp:1.2.3.4:5"])
    assert status == EXIT_BAD_INPUT
    assert "kind must be one of tcpin, udpout, udpin, serial" in capsys.readouterr().err


def test_no_mavlink_flag_attaches_nothing(tmp_path: Path) -> None:
    options = parse_run_options(["run", "--scenario", "x.toml"])
    assert mavlink_attachments(None, options) == []  # type: ignore[arg-type]


def test_run_with_mavlink_writes_the_counters_into_the_report(tmp_path: Path) -> None:
    scenario = tmp_path / "short.toml"
    scenario.write_text(scenario_text(duration_s=5.0))
    report_dir = tmp_path / "report"
    status = main(["run", "--scenario", str(scenario), "--mavlink", "tcpin:127.0.0.1:0",
                   "--speedup", "0", "--report-dir", str(report_dir)])
    assert status == EXIT_OK
    report = json.loads((report_dir / "report.json").read_text())
    assert set(COUNTERS) <= set(report)
    assert report["mavlink_messages_received"] == 0
