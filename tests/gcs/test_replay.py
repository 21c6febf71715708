"""`gcs replay`: a recorded flight reproduces its setpoints exactly; a doctored one does not."""

from __future__ import annotations

import shutil
import struct
from pathlib import Path

import pytest

from gcs.cli import main
from gcs.codec import MavlinkCodec
from gcs.config import load_config
from gcs.replay import replay_tlog
from gcs.tlog import TlogWriter, read_tlog


def test_replay_of_a_flight_reproduces_every_setpoint(
        flown_step_response: tuple[Path, int, str]) -> None:
    report_dir, status, _ = flown_step_response
    assert status == 0
    config = load_config(report_dir / "gcs-config.json", {}, {})
    result = replay_tlog(report_dir / "flight.tlog", config)
    assert result.setpoints_logged > 300
    assert result.identical, result.first_mismatch
    assert result.setpoints_matched == result.setpoints_reproduced == result.setpoints_logged
    assert result.mode_commands_reproduced == result.mode_commands_logged


def test_replay_command_exits_0_when_identical(flown_step_response: tuple[Path, int, str],
                                               capsys: pytest.CaptureFixture[str]) -> None:
    report_dir, _, _ = flown_step_response
    assert main(["replay", str(report_dir / "flight.tlog")], environ={}) == 0
    assert "identical" in capsys.readouterr().out


def _doctored(source: Path, target: Path) -> None:
    """Copy the tlog with the roll of one logged setpoint changed by 0.01 rad."""
    codec = MavlinkCodec()
    changed = False
    with TlogWriter(target) as out:
        for record in read_tlog(source):
            msg = record.msg
            if (not changed and record.direction == "sent"
                    and msg.get_type() == "SET_ATTITUDE_TARGET"):
                msg.q = [msg.q[0], msg.q[1] + 0.005, msg.q[2], msg.q[3]]
                packet = codec.encode(msg)
                changed = True
            else:
                packet = bytes(msg.get_msgbuf())
            out.write(packet, record.timestamp_us)
    assert changed


def test_a_doctored_setpoint_is_reported_as_a_mismatch(
        flown_step_response: tuple[Path, int, str], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    report_dir, _, _ = flown_step_response
    shutil.copy(report_dir / "gcs-config.json", tmp_path / "gcs-config.json")
    _doctored(report_dir / "flight.tlog", tmp_path / "flight.tlog")
    assert main(["replay", str(tmp_path / "flight.tlog")], environ={}) == 1
    out = capsys.readouterr().out
    assert "MISMATCH: setpoint 0" in out


def test_a_tlog_cut_by_a_crash_replays_every_setpoint_before_the_cut(
        flown_step_response: tuple[Path, int, str], tmp_path: Path) -> None:
    report_dir, _, _ = flown_step_response
    data = (report_dir / "flight.tlog").read_bytes()
    cut = tmp_path / "cut.tlog"
    cut.write_bytes(data[: len(data) // 2] + struct.pack(">Q", 1)[:5])
    config = load_config(report_dir / "gcs-config.json", {}, {})
    result = replay_tlog(cut, config)
    assert result.setpoints_logged > 100
    assert result.setpoints_matched == result.setpoints_logged
    # The setpoint computed from the last message before the cut may have lost its record.
    assert result.setpoints_reproduced - result.setpoints_logged in (0, 1)
