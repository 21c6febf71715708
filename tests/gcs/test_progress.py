"""Progress bars show to a person at a terminal only: `gcs sweep` draws one on stderr when its
stdout is a terminal, and nothing with --json or into a pipe."""

from __future__ import annotations

import io
import os
import pty
import subprocess
import sys
from pathlib import Path

import pytest

from gcs.progress import progress_shown, tracked

ROOT = Path(__file__).resolve().parents[2]


def test_bars_are_shown_on_a_terminal_unless_quiet() -> None:
    master, slave = pty.openpty()
    try:
        with os.fdopen(slave, "w") as terminal:
            assert progress_shown(False, terminal)
            assert not progress_shown(True, terminal)
    finally:
        os.close(master)
    assert not progress_shown(False, io.StringIO())


def test_tracked_yields_every_item_in_order() -> None:
    assert list(tracked(iter(range(5)), 5, "x", quiet=True)) == [0, 1, 2, 3, 4]


def _sweep_stderr(json_flag: bool) -> str:
    master, slave = pty.openpty()
    args = [sys.executable, "-m", "gcs", "sweep", "--scenario",
            str(ROOT / "examples/single_obstacles.toml"), "--runs", "1", "--workers", "0",
            "--duration", "3"] + (["--json"] if json_flag else [])
    try:
        done = subprocess.run(args, cwd=ROOT, stdin=subprocess.DEVNULL, stdout=slave,
                              stderr=subprocess.PIPE, timeout=120)
    finally:
        os.close(slave)
        os.close(master)
    assert done.returncode == 0, done.stderr.decode(errors="replace")[-2000:]
    return done.stderr.decode(errors="replace")


@pytest.mark.integration
def test_gcs_sweep_draws_a_bar_on_a_terminal_and_none_with_json() -> None:
    assert "sweep single_obstacles: 100%" in _sweep_stderr(False)
    assert "100%" not in _sweep_stderr(True)
