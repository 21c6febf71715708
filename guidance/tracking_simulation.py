"""Closed-loop integration of the tracking law on the seed's kinematics (eq 4.1-4.5), in wind.

Pure and deterministic: the aircraft state (north, east, heading, roll) is integrated with RK4
while the law is sampled at a fixed period and held in between (zero-order hold), the roll
follows its command through the first-order autopilot of eq 4.5, and airspeed is held constant
(eq 4.4 at its fixed point). Setting ``roll_bandwidth_per_s`` to ``None`` makes the heading rate
follow the law's clipped command exactly, which is the model Theorem 4.3.1 is stated for.

Also computes the geometric eccentricity of a closed path (conic fit), so orbit shapes can be
compared with Theorem 4.3.3.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from guidance.messages import require_finite, require_positive
from guidance.target_tracking import (
    TrackingGains,
    TrackingLimits,
    TrackingState,
    TrackingStatus,
    track_target,
)
from guidance.tracking_kinematics import (
    STILL,
    VelocityNE,
    WindNE,
    longitudinal_offset_rad,
    relative_state_from_positions,
)
from vision.frames import FloatArray


@dataclass(frozen=True)
class ClosedLoopCase:
    """One closed-loop run: start pose relative to the target, the air mass, the law's settings.

    The target starts at the origin and moves with constant ``target_velocity``. When
    ``law_knows_target_velocity`` is False the law sees a fixed target (worst case for the
    moving-target bound).
    """

    gains: TrackingGains
    limits: TrackingLimits
    airspeed_mps: float
    wind: WindNE
    start_range_m: float
    start_bearing_rad: float
    start_heading_rad: float
    duration_s: float
    target_velocity: VelocityNE = STILL
    law_knows_target_velocity: bool = False
    roll_bandwidth_per_s: float | None = 20.0
    step_s: float = 0.02

    def __post_init__(self) -> None:
        require_positive("airspeed_mps", self.airspeed_mps)
        require_positive("start_range_m", self.start_range_m)
        require_finite("start_bearing_rad", self.start_bearing_rad)
        require_finite("start_heading_rad", self.start_heading_rad)
        require_positive("duration_s", self.duration_s)
        require_positive("step_s", self.step_s)
        if self.roll_bandwidth_per_s is not None:
            require_positive("roll_bandwidth_per_s", self.roll_bandwidth_per_s)


@dataclass(frozen=True)
class ClosedLoopResult:
    """Time histories of a closed-loop run (arrays over samples; positions relative to start)."""

    time_s: FloatArray
    north_m: FloatArray
    east_m: FloatArray
    target_north_m: FloatArray
    target_east_m: FloatArray
    heading_rad: FloatArray
    roll_rad: FloatArray
    range_m: FloatArray
    bearing_rad: FloatArray
    vertical_offset_rad: FloatArray
    nu_radps: FloatArray
    roll_limited_steps: int
    lost_at_s: float | None


def _derivatives(
    x: FloatArray, roll_cmd: float, heading_rate_cmd: float, case: ClosedLoopCase
) -> FloatArray:
    """d/dt of (north, east, heading, roll) under eq 4.1-4.3 and 4.5."""
    g = case.limits.gravity_mps2
    va = case.airspeed_mps
    heading, roll = float(x[2]), float(x[3])
    if case.roll_bandwidth_per_s is None:
        heading_rate, roll_rate = heading_rate_cmd, 0.0
    else:
        heading_rate = g / va * math.tan(roll)
        roll_rate = case.roll_bandwidth_per_s * (roll_cmd - roll)
    return np.array(
        [
            va * math.cos(heading) + case.wind.north_mps,
            va * math.sin(heading) + case.wind.east_mps,
            heading_rate,
            roll_rate,
        ]
    )


def simulate_tracking(case: ClosedLoopCase) -> ClosedLoopResult:
    """Fly ``case`` and record it. The run stops early if the target leaves the camera's
    horizontal half-angle of pi/2 or the range leaves the law's domain (``lost_at_s``)."""
    g = case.limits.gravity_mps2
    steps = math.ceil(case.duration_s / case.step_s)
    los = case.start_heading_rad + 0.5 * math.pi + case.start_bearing_rad
    x = np.array(
        [
            -case.start_range_m * math.cos(los),
            -case.start_range_m * math.sin(los),
            case.start_heading_rad,
            0.0,
        ]
    )
    known_target = case.target_velocity if case.law_knows_target_velocity else STILL
    rows: list[tuple[float, ...]] = []
    roll_limited = 0
    lost_at: float | None = None
    for k in range(steps + 1):
        t = k * case.step_s
        tn = case.target_velocity.north_mps * t
        te = case.target_velocity.east_mps * t
        range_m, bearing = relative_state_from_positions(
            float(x[0]), float(x[1]), float(x[2]), tn, te
        )
        roll_now = float(x[3])
        varphi = longitudinal_offset_rad(
            case.limits.altitude_m, max(range_m, 1e-9), roll_now, case.limits.depression_rad
        )
        if abs(bearing) >= 0.5 * math.pi - 1e-6 or not 0.1 <= range_m <= 1.0e6:
            lost_at = t
            break
        command = track_target(
            TrackingState(
                range_m=range_m,
                bearing_rad=bearing,
                heading_rad=float(x[2]),
                airspeed_mps=case.airspeed_mps,
                wind=case.wind,
                target_velocity=known_target,
            ),
            case.gains,
            case.limits,
        )
        if command.status is not TrackingStatus.TRACKING:
            roll_limited += 1
        roll_cmd = command.setpoint.roll_rad
        heading_rate_cmd = g / case.airspeed_mps * math.tan(roll_cmd)
        rows.append((t, float(x[0]), float(x[1]), tn, te, float(x[2]),
                     roll_now if case.roll_bandwidth_per_s is not None else roll_cmd,
                     range_m, bearing, varphi, command.nu_radps))
        if k == steps:
            break
        h = case.step_s
        k1 = _derivatives(x, roll_cmd, heading_rate_cmd, case)
        k2 = _derivatives(x + 0.5 * h * k1, roll_cmd, heading_rate_cmd, case)
        k3 = _derivatives(x + 0.5 * h * k2, roll_cmd, heading_rate_cmd, case)
        k4 = _derivatives(x + h * k3, roll_cmd, heading_rate_cmd, case)
        x = x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    data = np.array(rows, dtype=float).reshape(-1, 11)
    if case.roll_bandwidth_per_s is None:
        # The roll is the command itself; recompute varphi with it.
        data[:, 9] = np.arctan2(case.limits.altitude_m, data[:, 7]) - data[:, 6] - (
            case.limits.depression_rad
        )
    return ClosedLoopResult(
        time_s=data[:, 0],
        north_m=data[:, 1],
        east_m=data[:, 2],
        target_north_m=data[:, 3],
        target_east_m=data[:, 4],
        heading_rad=data[:, 5],
        roll_rad=data[:, 6],
        range_m=data[:, 7],
        bearing_rad=data[:, 8],
        vertical_offset_rad=data[:, 9],
        nu_radps=data[:, 10],
        roll_limited_steps=roll_limited,
        lost_at_s=lost_at,
    )


def conic_eccentricity(north_m: FloatArray, east_m: FloatArray) -> float:
    """Eccentricity of the ellipse fitted (algebraic least squares) to a closed planar path.

    Fits ``A x^2 + B x y + C y^2 + D x + E y + F = 0``; for an ellipse the quadratic form's
    eigenvalues ``l1 <= l2`` (same sign) give ``b^2 / a^2 = l1 / l2``, so
    ``e = sqrt(1 - l1 / l2)``. Raises ValueError when the points do not lie on an ellipse.
    """
    x = np.asarray(north_m, dtype=float)
    y = np.asarray(east_m, dtype=float)
    if x.shape != y.shape or x.size < 6:
        raise ValueError("need at least 6 matching north/east samples to fit a conic")
    cx, cy = float(np.mean(x)), float(np.mean(y))
    scale = float(max(np.std(x), np.std(y), 1e-12))
    u, v = (x - cx) / scale, (y - cy) / scale
    design = np.column_stack([u * u, u * v, v * v, u, v, np.ones_like(u)])
    _, _, vt = np.linalg.svd(design, full_matrices=False)
    a, b, c = vt[-1, 0], vt[-1, 1], vt[-1, 2]
    eig = np.linalg.eigvalsh(np.array([[a, 0.5 * b], [0.5 * b, c]]))
    small, large = sorted(abs(float(e)) for e in eig)
    if eig[0] * eig[1] <= 0.0 or small <= 1e-9 * large:
        raise ValueError("the path is not an ellipse (the fitted conic is not elliptic)")
    return math.sqrt(max(0.0, 1.0 - small / large))


def last_orbit_slice(result: ClosedLoopResult, orbits: int = 1) -> slice:
    """Index range covering the last ``orbits`` full turns of heading (2 pi each)."""
    unwrapped = np.unwrap(result.heading_rad)
    before = np.nonzero(unwrapped <= unwrapped[-1] - 2.0 * math.pi * orbits)[0]
    if before.size == 0:
        raise ValueError(f"the run completed fewer than {orbits} orbit(s)")
    return slice(int(before[-1]), len(unwrapped))
