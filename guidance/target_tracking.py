"""Heading-rate law that keeps a ground target in a right-wing strap-down camera (seed 4.3).

The law (seed eq 4.10, house bearing sign ``eta = -eta_seed``, see `guidance.tracking_kinematics`)::

    psi_dot = (Va cos(eta) + Vw cos(eta_s + chi_w - psi)) / rho + k1 eta - nu

makes the bearing obey ``eta_dot = -k1 eta + nu`` (seed eq 4.15, mirrored). With
``|nu| <= k1 theta |eta|`` (eq 4.11) ``W1 = eta^2 / 2`` decreases everywhere (Theorem 4.3.1);
with ``|nu| <= k1 theta eta_bar`` it still decreases on the boundary ``|eta| = eta_bar``, which is
all the proof of Theorem 4.3.1 uses, and leaves the target free to move inside the view. Only
the second choice (`NuBound.FIELD_OF_VIEW`, the default) lets the orbit become rounder than the
``eta = 0`` ellipse of eccentricity ``Vw / Va``: with the first, ``|eta|`` decays at least like
``exp(-(1 - theta) k1 t)`` and ``nu`` with it, so every orbit ends on that ellipse, which
contradicts the seed's own Fig 4.12 (eccentricity 0.33 < 5/13).

``nu`` minimises the range (seed 4.3.2) by one of two rules:

* `NuRule.CONTINUOUS`, eq 4.14: ``argmin (rho + lambda rho_dot)(rho_dot + lambda rho_ddot(nu))``.
  ``rho_ddot`` (eq 4.12-4.13) is affine in ``nu`` with slope ``Va cos(eta)`` (house sign), so the
  minimiser is an end of the admissible interval.
* `NuRule.DISCRETE`: ``argmin rho_{k+2}`` one sample ahead, with the exact zero-order-hold
  bearing update ``eta_{k+1} = e^{-k1 T} eta_k + (1 - e^{-k1 T}) nu_k / k1`` (the seed drops the
  ``1 / k1``, and writes ``V_m`` for ``V_w``).

The admissible interval for ``nu`` is the bound above intersected with the ``nu`` that keep the
roll command of eq 4.6 inside the roll bounds of eq 4.27-4.28 (vertical field of view, eq 4.9,
and the roll limit). When the two do not meet, the bearing bound wins and the roll is clipped;
the command says so (`TrackingStatus.ROLL_LIMITED`).

Roll (eq 4.6): ``phi = atan(Va psi_dot / g)``. The law commands the rate of the HEADING, and a
coordinated turn relates heading rate to airspeed (eq 4.3) whatever the wind, so no wind
correction applies; ``g / Vg`` would be right only for a course-rate command.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

from guidance.messages import AttitudeSetpoint, require_finite, require_positive
from guidance.tracking_kinematics import (
    CALM,
    GRAVITY_MPS2,
    STILL,
    VelocityNE,
    WindNE,
    line_of_sight_rate_radps,
    range_rate_mps,
)
from vision.camera import CameraSpec
from vision.frames import FloatArray

MIN_RANGE_M = 0.1
MAX_RANGE_M = 1.0e6
MAX_AIRSPEED_MPS = 200.0
_DISCRETE_GRID = 17
_GOLDEN_ITERATIONS = 24


class NuRule(Enum):
    """How the free signal ``nu`` of eq 4.10 is chosen."""

    NONE = "none"
    CONTINUOUS = "continuous"
    DISCRETE = "discrete"


class NuBound(Enum):
    """Magnitude bound on ``nu``: eq 4.11 literally, or on the view boundary only."""

    BEARING = "bearing"
    FIELD_OF_VIEW = "field_of_view"


class TrackingStatus(Enum):
    """What the law could honour this step."""

    TRACKING = "tracking"
    ROLL_LIMITED = "roll_limited"
    VIEW_UNREACHABLE = "view_unreachable"


@dataclass(frozen=True)
class TrackingGains:
    """Gains of eq 4.10-4.14: ``k1`` (1/s), ``theta`` in (0, 1), ``lambda`` (s), period T (s).

    ``standoff_m`` is the range ``nu`` drives towards (0 = the seed's "minimise rho"). The seed's
    ``W2 = (rho + lambda rho_dot)^2 / 2`` pulls the aircraft in until the roll bounds bind, after
    which neither Theorem 4.3.1 nor 4.3.2 holds; ``W2 = (rho - rho_s + lambda rho_dot)^2 / 2``
    with ``rho_s`` the smallest range at which Theorem 4.3.2's constraints hold
    (`guidance.tracking_design.feasible_range_band_m`) keeps both theorems in force.
    """

    k1_per_s: float = 3.0
    theta: float = 0.5
    lambda_s: float = 1.0
    rule: NuRule = NuRule.CONTINUOUS
    bound: NuBound = NuBound.FIELD_OF_VIEW
    sample_period_s: float = 0.05
    standoff_m: float = 0.0

    def __post_init__(self) -> None:
        require_positive("k1_per_s", self.k1_per_s)
        require_finite("theta", self.theta)
        if not 0.0 < self.theta < 1.0:
            raise ValueError(f"theta must lie in (0, 1) (Theorem 4.3.1), got {self.theta!r}")
        require_positive("lambda_s", self.lambda_s)
        require_positive("sample_period_s", self.sample_period_s)
        require_finite("standoff_m", self.standoff_m)
        if self.standoff_m < 0.0:
            raise ValueError(f"standoff_m must be >= 0, got {self.standoff_m!r}")
        if self.k1_per_s > 1.0e3:
            raise ValueError(f"k1_per_s {self.k1_per_s!r} is beyond any roll loop's bandwidth")


@dataclass(frozen=True)
class TrackingLimits:
    """Field-of-view and roll limits of the tracking problem (seed 4.2.3-4.2.4).

    ``bearing_limit_rad`` is ``eta_bar`` (the lateral design bound, at most half the horizontal
    field of view), ``vertical_half_fov_rad`` is ``eta_bar_e``, ``depression_rad`` is
    ``alpha_e``, ``roll_limit_rad`` is ``phi_bar`` and ``altitude_m`` is ``h`` above the target.
    """

    bearing_limit_rad: float
    roll_limit_rad: float
    vertical_half_fov_rad: float
    depression_rad: float
    altitude_m: float
    gravity_mps2: float = GRAVITY_MPS2

    def __post_init__(self) -> None:
        require_finite("bearing_limit_rad", self.bearing_limit_rad)
        if not 0.0 <= self.bearing_limit_rad < 0.5 * math.pi:
            raise ValueError(
                f"bearing_limit_rad must lie in [0, pi/2), got {self.bearing_limit_rad!r}"
            )
        require_positive("roll_limit_rad", self.roll_limit_rad)
        if self.roll_limit_rad >= 0.5 * math.pi:
            raise ValueError(f"roll_limit_rad must be < pi/2, got {self.roll_limit_rad!r}")
        require_positive("vertical_half_fov_rad", self.vertical_half_fov_rad)
        if self.vertical_half_fov_rad >= 0.5 * math.pi:
            raise ValueError(
                f"vertical_half_fov_rad must be < pi/2, got {self.vertical_half_fov_rad!r}"
            )
        require_finite("depression_rad", self.depression_rad)
        if abs(self.depression_rad) >= 0.5 * math.pi:
            raise ValueError(
                f"depression_rad must lie in (-pi/2, pi/2), got {self.depression_rad!r}"
            )
        require_positive("altitude_m", self.altitude_m)
        require_positive("gravity_mps2", self.gravity_mps2)

    @classmethod
    def from_camera(
        cls,
        camera: CameraSpec,
        bearing_limit_rad: float,
        roll_limit_rad: float,
        altitude_m: float,
        gravity_mps2: float = GRAVITY_MPS2,
    ) -> TrackingLimits:
        """Limits for a right-wing camera: ``eta_bar_e`` is half its vertical field of view."""
        if not math.isclose(camera.azimuth_rad, 0.5 * math.pi, abs_tol=1e-6):
            raise ValueError(
                "the tracking law assumes a camera out of the right wing (azimuth 90 deg), got"
                f" azimuth {math.degrees(camera.azimuth_rad):.1f} deg"
            )
        if bearing_limit_rad > 0.5 * camera.hfov_rad:
            raise ValueError(
                f"bearing limit {math.degrees(bearing_limit_rad):.1f} deg exceeds the camera's"
                f" half horizontal field of view {math.degrees(0.5 * camera.hfov_rad):.1f} deg"
            )
        return cls(
            bearing_limit_rad=bearing_limit_rad,
            roll_limit_rad=roll_limit_rad,
            vertical_half_fov_rad=0.5 * camera.vfov_rad,
            depression_rad=camera.depression_rad,
            altitude_m=altitude_m,
            gravity_mps2=gravity_mps2,
        )


@dataclass(frozen=True)
class TrackingState:
    """Estimated relative state: range ``rho`` (m), house-sign bearing ``eta`` (rad), heading
    ``psi`` (rad), airspeed ``Va`` (m/s), wind (TO) and the target's ground velocity if known."""

    range_m: float
    bearing_rad: float
    heading_rad: float
    airspeed_mps: float
    wind: WindNE = CALM
    target_velocity: VelocityNE = STILL

    def __post_init__(self) -> None:
        require_finite("range_m", self.range_m)
        if not MIN_RANGE_M <= self.range_m <= MAX_RANGE_M:
            raise ValueError(
                f"range_m must lie in [{MIN_RANGE_M}, {MAX_RANGE_M}] m, got {self.range_m!r}"
            )
        require_finite("bearing_rad", self.bearing_rad)
        if abs(self.bearing_rad) >= 0.5 * math.pi:
            raise ValueError(
                f"bearing_rad {self.bearing_rad!r} puts the target behind the camera's image plane"
            )
        require_finite("heading_rad", self.heading_rad)
        require_positive("airspeed_mps", self.airspeed_mps)
        if self.airspeed_mps > MAX_AIRSPEED_MPS:
            raise ValueError(f"airspeed_mps {self.airspeed_mps!r} exceeds {MAX_AIRSPEED_MPS}")
        self.relative_wind()

    def relative_wind(self) -> WindNE:
        """The wind seen from the target, ``wind - v_t``: all the kinematics depend on."""
        return self.wind.relative_to(self.target_velocity)


@dataclass(frozen=True)
class TrackingCommand:
    """The law's output: the attitude to fly and the terms that produced it."""

    setpoint: AttitudeSetpoint
    heading_rate_radps: float
    nu_radps: float
    roll_lower_rad: float
    roll_upper_rad: float
    status: TrackingStatus


def roll_bounds_rad(limits: TrackingLimits, range_m: float) -> tuple[float, float]:
    """Roll interval ``(phi_lo, phi_up)`` of seed eq 4.27-4.28 at horizontal range ``range_m``.

    ``phi_up = min(atan(h/rho) + eta_bar_e - alpha_e, phi_bar)`` and
    ``phi_lo = max(atan(h/rho) - eta_bar_e - alpha_e, -phi_bar)``, from ``|varphi| <= eta_bar_e``
    with ``varphi`` of eq 4.9. The interval is empty (lo > up) when no roll within the limit
    keeps the target in the vertical field of view.
    """
    require_positive("range_m", range_m)
    elevation = math.atan2(limits.altitude_m, range_m)
    upper = min(elevation + limits.vertical_half_fov_rad - limits.depression_rad,
                limits.roll_limit_rad)
    lower = max(elevation - limits.vertical_half_fov_rad - limits.depression_rad,
                -limits.roll_limit_rad)
    return lower, upper


def roll_from_heading_rate(
    heading_rate_radps: float, airspeed_mps: float, gravity_mps2: float = GRAVITY_MPS2
) -> float:
    """Coordinated-turn roll for a heading rate, seed eq 4.6: ``phi = atan(Va psi_dot / g)``."""
    require_finite("heading_rate_radps", heading_rate_radps)
    require_positive("airspeed_mps", airspeed_mps)
    return math.atan(airspeed_mps * heading_rate_radps / gravity_mps2)


def nu_limit_radps(gains: TrackingGains, limits: TrackingLimits, bearing_rad: float) -> float:
    """Largest admissible ``|nu|``: ``k1 theta |eta|`` (eq 4.11) or ``k1 theta eta_bar``."""
    if gains.bound is NuBound.BEARING:
        return gains.k1_per_s * gains.theta * abs(bearing_rad)
    return gains.k1_per_s * gains.theta * limits.bearing_limit_rad


def range_acceleration_mps2(state: TrackingState, gains: TrackingGains, nu_radps: float) -> float:
    """``rho_ddot`` under the law, seed eq 4.12-4.13 in the house sign.

    ``rho_ddot = Va cos(eta) (nu - k1 eta) + Vw cos(eta_s + chi_w - psi) * LOS rate``; the wind
    is the relative wind ``wind - v_t`` (constant).
    """
    wind = state.relative_wind()
    los_rate = line_of_sight_rate_radps(
        state.range_m, state.airspeed_mps, state.bearing_rad, state.heading_rad, wind
    )
    wind_across = state.range_m * los_rate - state.airspeed_mps * math.cos(state.bearing_rad)
    return (
        state.airspeed_mps * math.cos(state.bearing_rad)
        * (nu_radps - gains.k1_per_s * state.bearing_rad)
        + wind_across * los_rate
    )


def _nu_continuous(state: TrackingState, gains: TrackingGains, low: float, high: float) -> float:
    """Eq 4.14: the end of [low, high] minimising W2_dot (affine in nu), W2 about the standoff."""
    wind = state.relative_wind()
    rho_dot = range_rate_mps(state.airspeed_mps, state.bearing_rad, state.heading_rad, wind)
    slope = (
        (state.range_m - gains.standoff_m + gains.lambda_s * rho_dot)
        * gains.lambda_s * state.airspeed_mps * math.cos(state.bearing_rad)
    )
    if slope > 0.0:
        return low
    if slope < 0.0:
        return high
    return min(max(0.0, low), high)


def predicted_range_rate_mps(
    state: TrackingState, gains: TrackingGains, nu_radps: float
) -> float:
    """Range rate one sample ahead, the only ``nu``-dependent term of ``rho_{k+2}``.

    ``rho_{k+2} = rho_{k+1} + T rho_dot(eta_{k+1}, psi_{k+1})`` with the exact zero-order-hold
    ``eta_{k+1}`` and the Euler ``psi_{k+1}`` of seed 4.3.2.
    """
    wind = state.relative_wind()
    t = gains.sample_period_s
    decay = math.exp(-gains.k1_per_s * t)
    los_rate = line_of_sight_rate_radps(
        state.range_m, state.airspeed_mps, state.bearing_rad, state.heading_rad, wind
    )
    bearing_next = decay * state.bearing_rad + (1.0 - decay) * nu_radps / gains.k1_per_s
    heading_rate = los_rate + gains.k1_per_s * state.bearing_rad - nu_radps
    heading_next = state.heading_rad + t * heading_rate
    return range_rate_mps(state.airspeed_mps, bearing_next, heading_next, wind)


def predicted_range_cost_m2(state: TrackingState, gains: TrackingGains, nu_radps: float) -> float:
    """``(rho_{k+2} - rho_s)^2``: the discrete rule's cost (``rho_s = 0`` gives "minimise
    ``rho_{k+2}``" of seed 4.3.2 for as long as the prediction stays positive)."""
    wind = state.relative_wind()
    t = gains.sample_period_s
    rho_next = state.range_m + t * range_rate_mps(
        state.airspeed_mps, state.bearing_rad, state.heading_rad, wind
    )
    rho_after = rho_next + t * predicted_range_rate_mps(state, gains, nu_radps)
    return (rho_after - gains.standoff_m) ** 2


def _nu_discrete(state: TrackingState, gains: TrackingGains, low: float, high: float) -> float:
    """argmin over [low, high] of the discrete cost: a grid, then golden section near the best."""
    if high - low <= 0.0:
        return low
    grid = np.linspace(low, high, _DISCRETE_GRID)
    values = [predicted_range_cost_m2(state, gains, float(nu)) for nu in grid]
    best = int(np.argmin(values))
    a = float(grid[max(best - 1, 0)])
    b = float(grid[min(best + 1, _DISCRETE_GRID - 1)])
    ratio = 0.5 * (math.sqrt(5.0) - 1.0)
    for _ in range(_GOLDEN_ITERATIONS):
        c = b - ratio * (b - a)
        d = a + ratio * (b - a)
        if predicted_range_cost_m2(state, gains, c) <= predicted_range_cost_m2(state, gains, d):
            b = d
        else:
            a = c
    candidate = 0.5 * (a + b)
    if predicted_range_cost_m2(state, gains, candidate) <= values[best]:
        return candidate
    return float(grid[best])


def nu_interval_radps(
    state: TrackingState, gains: TrackingGains, limits: TrackingLimits
) -> tuple[float, float, TrackingStatus]:
    """Admissible ``nu``: the bound of eq 4.11 intersected with the ``nu`` whose heading rate
    ``psi_dot = nominal - nu`` has its eq 4.6 roll inside the bounds of eq 4.27-4.28.

    When the two sets do not meet, ``nu`` is pinned to the end of its bound nearest the roll
    bounds (status ROLL_LIMITED); when the roll bounds are empty, the eq 4.11 bound alone is
    returned (status VIEW_UNREACHABLE).
    """
    g = limits.gravity_mps2
    va = state.airspeed_mps
    nominal = _nominal_heading_rate_radps(state, gains)
    nu_max = nu_limit_radps(gains, limits, state.bearing_rad)
    lower, upper = roll_bounds_rad(limits, state.range_m)
    if lower > upper:
        return -nu_max, nu_max, TrackingStatus.VIEW_UNREACHABLE
    low = max(-nu_max, nominal - g / va * math.tan(upper))
    high = min(nu_max, nominal - g / va * math.tan(lower))
    if low > high:
        pinned = nu_max if nominal - g / va * math.tan(upper) > nu_max else -nu_max
        return pinned, pinned, TrackingStatus.ROLL_LIMITED
    return low, high, TrackingStatus.TRACKING


def _nominal_heading_rate_radps(state: TrackingState, gains: TrackingGains) -> float:
    """Eq 4.10 without ``nu``: the line-of-sight rate plus ``k1 eta`` (house sign)."""
    los_rate = line_of_sight_rate_radps(
        state.range_m, state.airspeed_mps, state.bearing_rad, state.heading_rad,
        state.relative_wind(),
    )
    return los_rate + gains.k1_per_s * state.bearing_rad


def track_target(
    state: TrackingState,
    gains: TrackingGains,
    limits: TrackingLimits,
    pitch_rad: float = 0.0,
) -> TrackingCommand:
    """One step of the tracking law: eq 4.10 with ``nu`` from eq 4.14 or the discrete rule,
    the roll of eq 4.6 kept inside eq 4.27-4.28. ``pitch_rad`` is passed through (the autopilot
    holds altitude; the law is lateral only)."""
    require_finite("pitch_rad", pitch_rad)
    g = limits.gravity_mps2
    va = state.airspeed_mps
    low, high, status = nu_interval_radps(state, gains, limits)
    if status is TrackingStatus.VIEW_UNREACHABLE:
        roll_low, roll_high = -limits.roll_limit_rad, limits.roll_limit_rad
    else:
        roll_low, roll_high = roll_bounds_rad(limits, state.range_m)

    if gains.rule is NuRule.CONTINUOUS:
        nu = _nu_continuous(state, gains, low, high)
    elif gains.rule is NuRule.DISCRETE:
        nu = _nu_discrete(state, gains, low, high)
    else:
        nu = min(max(0.0, low), high)

    heading_rate = _nominal_heading_rate_radps(state, gains) - nu
    roll_wanted = roll_from_heading_rate(heading_rate, va, g)
    roll = min(max(roll_wanted, roll_low), roll_high)
    if status is TrackingStatus.TRACKING and roll != roll_wanted:
        status = TrackingStatus.ROLL_LIMITED
    return TrackingCommand(
        setpoint=AttitudeSetpoint(roll_rad=roll, pitch_rad=pitch_rad),
        heading_rate_radps=heading_rate,
        nu_radps=nu,
        roll_lower_rad=roll_low,
        roll_upper_rad=roll_high,
        status=status,
    )


def search_roll_rad(airspeed_mps: float, limits: TrackingLimits) -> float:
    """Fallback when the target is lost: the right-bank loiter whose camera axis hits the ground
    at the loiter centre, ``atan(h / R(phi)) = phi + alpha_e`` with ``R = Va^2 / (g tan phi)``.

    The camera then sweeps the ground around the last position while the aircraft circles it.
    Solved by bisection on (0, phi_bar]; ``phi_bar`` when even that bank leaves the camera
    looking outside the circle (a depression larger than the geometry allows).
    """
    require_positive("airspeed_mps", airspeed_mps)
    g = limits.gravity_mps2

    def miss(phi: float) -> float:
        radius = airspeed_mps**2 / (g * math.tan(phi))
        return math.atan2(limits.altitude_m, radius) - phi - limits.depression_rad

    # miss() rises from -alpha_e (wings level, infinite radius) as the bank steepens.
    low, high = 1e-6, limits.roll_limit_rad
    if miss(high) <= 0.0:
        return limits.roll_limit_rad
    if miss(low) >= 0.0:
        return low
    for _ in range(60):
        mid = 0.5 * (low + high)
        if miss(mid) < 0.0:
            low = mid
        else:
            high = mid
    return 0.5 * (low + high)


def wind_from_velocity_triangle(
    groundspeed_mps: float, course_rad: float, airspeed_mps: float, heading_rad: float
) -> WindNE:
    """Wind (TO) from one GPS course/groundspeed and airspeed/heading pair: ``w = v_g - v_a``."""
    for name, value in (("groundspeed_mps", groundspeed_mps), ("course_rad", course_rad),
                        ("airspeed_mps", airspeed_mps), ("heading_rad", heading_rad)):
        require_finite(name, value)
    if groundspeed_mps < 0.0 or airspeed_mps < 0.0:
        raise ValueError("groundspeed_mps and airspeed_mps must be >= 0")
    return WindNE(
        groundspeed_mps * math.cos(course_rad) - airspeed_mps * math.cos(heading_rad),
        groundspeed_mps * math.sin(course_rad) - airspeed_mps * math.sin(heading_rad),
    )


def wind_from_turn(ground_velocity_ne_mps: FloatArray, airspeed_mps: FloatArray) -> WindNE:
    """Wind (TO) from GPS ground velocities and airspeeds over a turn, without the heading.

    Each sample obeys ``|v_g - w|^2 = Va^2``, i.e. ``2 v_g . w - c = |v_g|^2 - Va^2`` with
    ``c = |w|^2``: linear least squares in ``(w_n, w_e, c)``. Needs headings spread over more than
    a straight line (the seed notes crab angle is not measurable; course and airspeed are).
    """
    vg = np.asarray(ground_velocity_ne_mps, dtype=float)
    va = np.asarray(airspeed_mps, dtype=float).reshape(-1)
    if vg.ndim != 2 or vg.shape[1] != 2 or vg.shape[0] != va.shape[0]:
        raise ValueError("ground_velocity_ne_mps must be (N, 2) and airspeed_mps (N,)")
    if vg.shape[0] < 3:
        raise ValueError(f"need at least 3 samples, got {vg.shape[0]}")
    if not (np.all(np.isfinite(vg)) and np.all(np.isfinite(va))):
        raise ValueError("ground velocities and airspeeds must be finite")
    design = np.column_stack([2.0 * vg, -np.ones(vg.shape[0])])
    rhs = np.sum(vg**2, axis=1) - va**2
    if np.linalg.matrix_rank(design) < 3:
        raise ValueError("ground velocities span no turn: the wind is not observable")
    solution, *_ = np.linalg.lstsq(design, rhs, rcond=None)
    return WindNE(float(solution[0]), float(solution[1]))
