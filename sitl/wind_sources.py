"""Wind at the aircraft as the simulation reads it: the `WindSource` interface, and the calm
and steady sources (the gusty one is `sitl.models`' Dryden wind)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from sitl.aircraft import KinematicState
from vision.frames import FloatArray


class WindSource(Protocol):
    """Wind at the aircraft: (N, 3) NED m/s, the direction it blows TO."""

    def wind_ned_mps(self, time_s: float, state: KinematicState) -> FloatArray: ...


@dataclass(frozen=True)
class CalmWind:
    """No wind."""

    def wind_ned_mps(self, time_s: float, state: KinematicState) -> FloatArray:
        return np.zeros((state.north_m.shape[0], 3))


@dataclass(frozen=True)
class SteadyWind:
    """A constant wind vector (NED, blowing TO)."""

    north_mps: float
    east_mps: float
    down_mps: float = 0.0

    def __post_init__(self) -> None:
        if not all(math.isfinite(v) for v in (self.north_mps, self.east_mps, self.down_mps)):
            raise ValueError(f"SteadyWind must be finite, got {self}")

    def wind_ned_mps(self, time_s: float, state: KinematicState) -> FloatArray:
        n = state.north_m.shape[0]
        return np.tile(np.array([self.north_mps, self.east_mps, self.down_mps]), (n, 1))
