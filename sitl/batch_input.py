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
        raise ValueError(f"dt_s must be positive and finite (seconds), got {dt_s!r}")
    names = ("command.roll_rad", "command.pitch_rad", "command.airspeed_mps")
    fields = (command.roll_rad, command.pitch_rad, command.airspeed_mps)
    if n == 1:
        roll, pitch, airspeed, wind1 = check_single_step_inputs(command, wind_ned_mps, dt_s)
        return np.array([roll]), np.array([pitch]), np.array([airspeed]), np.array([wind1])
    try:
        stacked = np.array(np.broadcast_arrays(*fields), dtype=np.float64)
    except ValueError as exc:
        raise ValueError(f"command fields must broadcast to ({n},): {exc}") from exc
    if stacked.shape != (3, n):
        stacked = np.array([as_batch_field(f, n, name) for f, name in zip(fields, names,
                                                                           strict=True)])
    if not np.isfinite(stacked).all():
        for row, name in zip(stacked, names, strict=True):
            if not np.isfinite(row).all():
                raise ValueError(f"{name} must be finite, got {row}")
    wind = np.asarray(wind_ned_mps, dtype=np.float64)
    if wind.shape == (3,):
        wind = np.broadcast_to(wind, (n, 3))
    if wind.shape != (n, 3):
        raise ValueError(f"wind_ned_mps must have shape ({n}, 3) or (3,), got {wind.shape}")
    if not np.isfinite(wind).all():
        raise ValueError("wind_ned_mps must be finite")
    return stacked[0], stacked[1], stacked[2], np.array(wind, dtype=np.float64)


def check_single_step_inputs(
    command: StabilisedCommand, wind_ned_mps: FloatArray, dt_s: float
) -> tuple[float, float, float, tuple[float, float, float]]:
    """`check_step_inputs` for one aircraft, as floats: (roll, pitch, airspeed, wind NED).

    Skips numpy's per-call overhead, which dominates a one-aircraft step.
    """
    if not (isinstance(dt_s, int | float) and math.isfinite(dt_s) and dt_s > 0.0):
        raise ValueError(f"dt_s must be positive and finite (seconds), got {dt_s!r}")
    names = ("command.roll_rad", "command.pitch_rad", "command.airspeed_mps")
    fields = (command.roll_rad, command.pitch_rad, command.airspeed_mps)
    out = []
    for value, name in zip(fields, names, strict=True):
        if isinstance(value, np.ndarray) and value.shape == (1,):
            v = float(value[0])
        else:
            arr = np.asarray(value, dtype=np.float64)
            if arr.size != 1 or arr.ndim > 1:
                raise ValueError(f"{name} must be a scalar or shape (1,), got shape {arr.shape}")
            v = float(arr.reshape(-1)[0])
        if not math.isfinite(v):
            raise ValueError(f"{name} must be finite, got {v}")
        out.append(v)
    wind = wind_ned_mps if isinstance(wind_ned_mps, np.ndarray) else np.asarray(
        wind_ned_mps, dtype=np.float64)
    if wind.shape not in ((3,), (1, 3)):
        raise ValueError(f"wind_ned_mps must have shape (1, 3) or (3,), got {wind.shape}")
    wn, we, wd = (float(c) for c in wind.reshape(-1).tolist())
    if not (math.isfinite(wn) and math.isfinite(we) and math.isfinite(wd)):
        raise ValueError("wind_ned_mps must be finite")
    return out[0], out[1], out[2], (wn, we, wd)
