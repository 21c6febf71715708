"""A `gcs run` daemon and a `sitl run --lockstep` vehicle as separate processes, for the tests
that fly one against the other over UDP loopback."""

from __future__ import annotations

import json
import signal
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

from flighttest.fly import free_udp_port
from tests.gcs.conftest import PYTHON, ROOT


class DaemonProcess:
    """`gcs run` on a free udpin port, its log lines collected by a thread."""

    def __init__(self, tmp_path: Path, *flags: str) -> None:
        self.port = free_udp_port()
        self.report = tmp_path / "daemon.json"
        self.proc = subprocess.Popen(
            [PYTHON, "-m", "gcs", "run", "--connect", f"udpin:127.0.0.1:{self.port}",
             "--report", str(self.report), *flags], cwd=ROOT, stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stderr is not None
        for raw in self.proc.stderr:
            self.lines.append(raw.decode(errors="replace"))

    @property
    def log(self) -> str:
        return "".join(self.lines)

    def wait_for(self, text: str, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if text in self.log:
                return
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)
        raise AssertionError(f"daemon never logged {text!r}:\n{self.log[-3000:]}")

    def stop(self) -> dict[str, Any]:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(5)
        self._reader.join(5)
        return json.loads(self.report.read_text()) if self.report.exists() else {}


def sitl_lockstep(scenario: Path, urls: list[str], report_dir: Path,
                  speedup: float = 0.0) -> subprocess.Popen[bytes]:
    mavlink = [arg for url in urls for arg in ("--mavlink", url)]
    return subprocess.Popen(
        [PYTHON, "-m", "sitl", "run", "--scenario", str(scenario), *mavlink, "--speedup",
         str(speedup), "--lockstep", "--report-dir", str(report_dir)], cwd=ROOT,
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
