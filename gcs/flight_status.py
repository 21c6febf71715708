"""The one-line live status of a flight on a terminal (`gcs fly`): vehicle time against the
scenario's duration, the mode, the behaviour (and whether it holds command), the clearance to
the nearest true obstacle, the setpoints sent. Silent when the stream is not a terminal.
"""

from __future__ import annotations

from typing import TextIO

from gcs.daemon import Daemon
from gcs.web.snapshot import LocalFrame, WebScene


class LiveStatus:
    """The one-line live status on a terminal: time, mode, behaviour, clearance (m, to the
    nearest true obstacle), setpoints."""

    def __init__(self, stream: TextIO, total_s: float, scene: WebScene) -> None:
        self.stream = stream
        self.enabled = stream.isatty()
        self.total_s = total_s
        self.scene = scene
        self._frame = LocalFrame(scene)

    def update(self, daemon: Daemon) -> None:
        if not self.enabled:
            return
        pipeline = daemon.pipeline
        t = pipeline.vehicle_time_s or 0.0
        tel = pipeline.telemetry.snapshot()
        clearance = None
        if tel.position is not None:
            north, east = self._frame.north_east(tel.position.latitude_deg,
                                                 tel.position.longitude_deg)
            clearance = self.scene.clearance_m(north, east)
        width = 20
        filled = int(width * min(t / self.total_s, 1.0))
        command = " (in command)" if pipeline.modes.in_command else ""
        self.stream.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {t:6.1f}/"
                          f"{self.total_s:.0f} s  {tel.mode_name or '-':<8} "
                          f"{daemon.behaviour.name}{command}"
                          f"  clearance {'-' if clearance is None else f'{clearance:.1f} m'}"
                          f"  setpoints {pipeline.stats.setpoints_sent}\x1b[K")
        self.stream.flush()

    def finish(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()
