"""Validation of what an `AircraftBatch.step` receives: commands, wind and time step.

Both aircraft models call these so a bad input is refused with a message that names
it, before it can turn into NaN inside the integrator.
"""

from __future__ import annotations

import math

import numpy as np

from sitl.aircraft import StabilisedCommand
from vision.frames import FloatArray


def as_batch_field(value: float | FloatArray, n: int, name: str) -> FloatArray:
    """Broadcast a scalar or an (n,) array to a finite float64 (n,) array, or raise ValueError."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f"{name} must be a scalar or shape ({n},), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr}")
    return arr.copy()


def check_step_inputs(
    command: StabilisedCommand, wind_ned_mps: FloatArray, dt_s: float, n: int
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Return (roll, pitch, airspeed, wind (n, 3)) as float64 arrays after checking them."""
    if not (isinstance(dt_s, int | float) and math.isfinite(dt_s) and dt_s > 0.0):
        raise ValueError(f"dt_s must be a positive finite number of seconds, got {dt_s!r}")
    roll = as_batch_field(command.roll_rad, n, "command.roll_rad")
    pitch = as_batch_field(command.pitch_rad, n, "command.pitch_rad")
    airspeed = as_batch_field(command.airspeed_mps, n, "command.airspeed_mps")
    wind = np.asarray(wind_ned_mps, dtype=np.float64)
    if wind.shape == (3,):
        wind = np.broadcast_to(wind, (n, 3))
    if wind.shape != (n, 3):
        raise ValueError(f"wind_ned_mps must have shape ({n}, 3) or (3,), got {wind.shape}")
    if not np.all(np.isfinite(wind)):
        raise ValueError("wind_ned_mps must be finite")
    return roll, pitch, airspeed, np.array(wind, dtype=np.float64)
