"""Live latency of the ground-station loop: frame capture -> frame received -> setpoint sent.

Three instants per camera frame, all on the ground station's monotonic clock:

* captured: the frame's capture time on the vehicle clock (CAMERA_IMAGE_CAPTURED
  time_boot_ms) mapped to the local clock with the TIMESYNC fit (`gcs.timesync.ClockMap`);
  unknown until the first TIMESYNC answer;
* received: when the pipeline took the completed frame;
* sent: when the first setpoint computed after that frame's measurement went out.

`LatencyTracker` keeps the last `max_samples` of each interval and reports percentiles in ms.
Frames that produced no setpoint (stale, no detection, no behaviour in command) close no loop
and are counted as `frames_without_setpoint` when a newer frame replaces them.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

PERCENTILES: tuple[int, ...] = (50, 90, 99)


def percentiles_ms(samples_s: deque[float] | list[float],
                   levels: tuple[int, ...] = PERCENTILES) -> dict[str, float | None]:
    """{"p50": ms, ...} of the samples in seconds (None for an empty set)."""
    if not samples_s:
        return {f"p{p}": None for p in levels}
    values = np.percentile(np.asarray(samples_s, dtype=float) * 1e3, levels)
    return {f"p{p}": float(v) for p, v in zip(levels, values, strict=True)}


@dataclass(frozen=True)
class LatencySummary:
    """Percentiles (ms) of each interval and the sample counts."""

    capture_to_received_ms: dict[str, float | None]
    received_to_sent_ms: dict[str, float | None]
    capture_to_sent_ms: dict[str, float | None]
    loops_closed: int
    frames_without_setpoint: int


class LatencyTracker:
    """Collects the three instants per frame (module docstring)."""

    def __init__(self, max_samples: int = 10_000) -> None:
        if max_samples < 1:
            raise ValueError(f"max_samples must be >= 1, got {max_samples}")
        self.capture_to_received: deque[float] = deque(maxlen=max_samples)
        self.received_to_sent: deque[float] = deque(maxlen=max_samples)
        self.capture_to_sent: deque[float] = deque(maxlen=max_samples)
        self.loops_closed = 0
        self.frames_without_setpoint = 0
        self._open: tuple[float | None, float] | None = None

    def frame_received(self, received_s: float, captured_s: float | None = None) -> None:
        """A frame's measurement entered the estimator at `received_s` (local clock)."""
        if not math.isfinite(received_s):
            raise ValueError(f"received_s must be finite, got {received_s}")
        if captured_s is not None and math.isfinite(captured_s):
            self.capture_to_received.append(max(received_s - captured_s, 0.0))
        else:
            captured_s = None
        if self._open is not None:
            self.frames_without_setpoint += 1
        self._open = (captured_s, received_s)

    def frame_unused(self) -> None:
        """The newest frame will produce no setpoint (no detection, not in command)."""
        if self._open is not None:
            self.frames_without_setpoint += 1
            self._open = None

    def setpoint_sent(self, sent_s: float) -> None:
        """A setpoint went out at `sent_s`: closes the loop of the frame waiting for one."""
        if self._open is None:
            return
        captured_s, received_s = self._open
        self._open = None
        self.received_to_sent.append(max(sent_s - received_s, 0.0))
        if captured_s is not None:
            self.capture_to_sent.append(max(sent_s - captured_s, 0.0))
        self.loops_closed += 1

    def summary(self) -> LatencySummary:
        return LatencySummary(percentiles_ms(self.capture_to_received),
                              percentiles_ms(self.received_to_sent),
                              percentiles_ms(self.capture_to_sent), self.loops_closed,
                              self.frames_without_setpoint)
