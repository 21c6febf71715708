"""The simulation clock, and the pacing of simulation time against the wall clock.

Simulation time advances only by whole control periods (`SimClock.advance`), so a run is
deterministic whatever the machine's load. `WallPacer` paces it for a live run: speedup 1 =
real time, 4 = four times faster than real time, 0 = as fast as possible. The wall clock
and the sleep function are injected so tests can pace without sleeping.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable


class SimClock:
    """Counts control periods; time_s = steps * period_s, with no accumulated rounding."""

    def __init__(self, period_s: float) -> None:
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise ValueError(f"control period must be positive and finite, got {period_s}")
        self.period_s = period_s
        self.steps = 0

    @property
    def time_s(self) -> float:
        return self.steps * self.period_s

    @property
    def time_boot_ms(self) -> int:
        """Milliseconds since the simulated autopilot booted (MAVLink's time_boot_ms)."""
        return int(self.steps * self.period_s * 1000.0 + 1e-6)

    def advance(self) -> float:
        """Move on by one control period and return the new time."""
        self.steps += 1
        return self.time_s


class WallPacer:
    """Sleeps so that simulation time runs `speedup` times as fast as the wall clock."""

    def __init__(self, speedup: float, monotonic: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        if not (math.isfinite(speedup) and speedup >= 0.0):
            raise ValueError(f"speedup must be >= 0 (0 = as fast as possible), got {speedup}")
        self.speedup = speedup
        self._monotonic = monotonic
        self._sleep = sleep
        self._wall_start = monotonic()
        self._sim_start: float | None = None

    def wall_elapsed_s(self) -> float:
        """Wall-clock seconds since the pacer was made."""
        return self._monotonic() - self._wall_start

    def pace(self, sim_time_s: float) -> float:
        """Sleep until the wall clock reaches `sim_time_s` scaled by the speedup; returns the
        time slept. The first call sets the origin of simulation time."""
        if self._sim_start is None:
            self._sim_start = sim_time_s
            self._wall_start = self._monotonic()
        if self.speedup == 0.0:
            return 0.0
        due_s = (sim_time_s - self._sim_start) / self.speedup
        lag_s = due_s - (self._monotonic() - self._wall_start)
        if lag_s > 0.0:
            self._sleep(lag_s)
            return lag_s
        return 0.0
