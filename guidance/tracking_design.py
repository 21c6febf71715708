"""Design checker for the side-camera tracking law: Theorems 4.3.2 and 4.3.3 of the seed.

Given gains, airspeed, a wind speed (any direction), altitude, camera and roll limits, and the
range band ``[rho_min, rho_max]`` the orbit keeps to, `check_tracking_design` says whether the
target is guaranteed to stay in the camera's view, whether circular orbits are possible, and
which constraint fails, as a frozen `TrackingVerdict` with reasons.

The guarantee (Theorem 4.3.2, re-derived)
-----------------------------------------
The law of `guidance.target_tracking` keeps ``|eta| <= eta_bar`` as long as its roll command is
not clipped (Theorem 4.3.1), and keeps the target in the vertical view when the roll stays in
``[phi_lo(rho), phi_up(rho)]`` (eq 4.27-4.28). Over ``|eta| <= eta_bar``, any wind direction,
``rho`` in the band and every admissible ``|nu| <= k1 theta eta_bar`` the commanded heading rate
lies in::

    psi_dot_min = min(0, (Va cos(eta_bar) - Vw) / rho_edge) - k1 (1 + theta) eta_bar
    psi_dot_max = (Va + Vw) / rho_min + k1 (1 + theta) eta_bar

(``rho_edge`` is ``rho_min`` when ``Va cos(eta_bar) < Vw``, else ``rho_max``). If the roll for
``psi_dot_min`` is above ``phi_lo(rho_min)`` (the largest lower bound over the band) and the roll
for ``psi_dot_max`` below ``phi_up(rho_max)`` (the smallest upper bound), the roll is never
clipped. These are the seed's eq 4.18-4.23 with three errata corrected:

* eq 4.34 bounds ``Va cos(eta) / rho`` above by ``Va cos(eta_bar) / rho_min``; ``cos(eta) <= 1``
  makes the upper bound ``Va / rho_min``;
* eq 4.37-4.40 substitute the single choice ``nu = k1 theta eta``; every admissible ``nu`` must be
  covered, so ``-k1 eta + nu`` ranges over ``+-k1 (1 + theta) eta_bar``, and "removing the last
  two terms" of eq 4.39 loosens rather than tightens the bound;
* eq 4.22 uses ``rho -> infinity``; with a finite ``rho_max`` the bound is
  ``atan(h / rho_max) + eta_bar_e - alpha_e``, which is what makes a camera depressed further
  than its half field of view usable at all.

The comparison is made in roll angle rather than in ``tan`` so that it stays defined for any
limits. ``rho_min`` is an assumption of the theorem, as in the seed (whose Fig 4.6 gave it from
simulation); `minimum_standoff_m` finds the smallest orbit range for which the constraints
hold, and using it as the law's ``standoff_m`` makes the aircraft keep to it.

Units of the seed's fitted plane (eq 4.16-4.17)
-----------------------------------------------
The fit was made in nondimensional units: ranges over ``h``, gains times ``h / Va``, wind over
``Va``: ``rho_0min / h > 3.9037 k h / Va - 0.0291 Vw / Va + 0.4911``. The printed eq 4.16 drops
the factor ``h`` on 0.4911 and eq 4.17 writes ``Va / h^2`` where ``Va / h`` belongs (4.17 is 4.16
solved for ``k``: 1 / 3.9037 = 0.2562, 0.0291 / 3.9037 = 0.0075, 0.4911 / 3.9037 = 0.1258). It is
an empirical fit for the seed's Fig 4.3 set-up, reported separately from the analytic guarantee.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from guidance.messages import require_finite, require_positive
from guidance.target_tracking import TrackingGains, TrackingLimits

FIT_GAIN = 3.9037
FIT_WIND = 0.0291
FIT_OFFSET = 0.4911


@dataclass(frozen=True)
class TrackingDesign:
    """A tracking design to check. ``wind_speed_mps`` is a magnitude: every direction is covered.

    ``rho_min_m`` / ``rho_max_m`` bound the horizontal range during the run (``rho_max_m`` may be
    ``math.inf``, the seed's eq 4.22); ``initial_range_m`` enables the seed-fit check of eq 4.16;
    ``target_speed_mps`` is the speed of a target whose motion the law does not know.
    """

    gains: TrackingGains
    limits: TrackingLimits
    airspeed_mps: float
    wind_speed_mps: float
    rho_min_m: float
    rho_max_m: float = math.inf
    initial_range_m: float | None = None
    target_speed_mps: float = 0.0

    def __post_init__(self) -> None:
        require_positive("airspeed_mps", self.airspeed_mps)
        require_finite("wind_speed_mps", self.wind_speed_mps)
        if self.wind_speed_mps < 0.0:
            raise ValueError(f"wind_speed_mps must be >= 0, got {self.wind_speed_mps!r}")
        require_positive("rho_min_m", self.rho_min_m)
        if math.isnan(self.rho_max_m) or self.rho_max_m < self.rho_min_m:
            raise ValueError(
                f"rho_max_m must be >= rho_min_m = {self.rho_min_m!r}, got {self.rho_max_m!r}"
            )
        if self.initial_range_m is not None:
            require_positive("initial_range_m", self.initial_range_m)
        require_finite("target_speed_mps", self.target_speed_mps)
        if self.target_speed_mps < 0.0:
            raise ValueError(f"target_speed_mps must be >= 0, got {self.target_speed_mps!r}")


@dataclass(frozen=True)
class ConstraintCheck:
    """One design constraint: its seed equation, whether it holds, and by how much."""

    name: str
    satisfied: bool
    margin: float
    detail: str


@dataclass(frozen=True)
class TrackingVerdict:
    """What the checker concluded, with the constraint-by-constraint evidence."""

    in_view_guaranteed: bool
    circular_orbit_possible: bool
    checks: tuple[ConstraintCheck, ...]
    heading_rate_bounds_radps: tuple[float, float]
    roll_needed_rad: tuple[float, float]
    roll_available_rad: tuple[float, float]
    eta_zero_eccentricity: float | None
    max_target_speed_mps: float
    seed_fit_satisfied: bool | None

    @property
    def failed(self) -> tuple[str, ...]:
        """Names of the constraints that do not hold."""
        return tuple(c.name for c in self.checks if not c.satisfied)

    @property
    def reasons(self) -> tuple[str, ...]:
        """One sentence per failed constraint (empty when everything holds)."""
        return tuple(f"{c.name}: {c.detail}" for c in self.checks if not c.satisfied)


def heading_rate_bounds_radps(design: TrackingDesign, range_m: float) -> tuple[float, float]:
    """The corrected eq 4.34 at one range: bounds on the law's heading rate over
    ``|eta| <= eta_bar``, every wind direction and every admissible ``nu``."""
    require_positive("range_m", range_m)
    va, vw = design.airspeed_mps, design.wind_speed_mps
    eta_bar = design.limits.bearing_limit_rad
    feedback = design.gains.k1_per_s * (1.0 + design.gains.theta) * eta_bar
    los_min = min(0.0, (va * math.cos(eta_bar) - vw) / range_m)
    los_max = (va + vw) / range_m
    return los_min - feedback, los_max + feedback


def circular_orbit_possible(
    airspeed_mps: float, wind_speed_mps: float, bearing_limit_rad: float
) -> bool:
    """Theorem 4.3.3: ``tan(eta_bar) >= max_psi |eps sin / (1 + eps cos)|`` with ``eps = Vw/Va``.

    The maximum is ``eps / sqrt(1 - eps^2)`` (at ``cos = -eps``), so the condition is
    ``Vw <= Va sin(eta_bar)``; no circle exists once ``Vw >= Va``.
    """
    require_positive("airspeed_mps", airspeed_mps)
    if wind_speed_mps >= airspeed_mps:
        return False
    return wind_speed_mps <= airspeed_mps * math.sin(bearing_limit_rad)


def seed_fit_min_initial_range_m(
    k1_per_s: float, altitude_m: float, airspeed_mps: float, wind_speed_mps: float
) -> float:
    """The seed's fitted plane, eq 4.16 in its nondimensional units, returned in metres."""
    k_nd = k1_per_s * altitude_m / airspeed_mps
    return altitude_m * (FIT_GAIN * k_nd - FIT_WIND * wind_speed_mps / airspeed_mps + FIT_OFFSET)


def seed_fit_max_gain_per_s(
    initial_range_m: float, altitude_m: float, airspeed_mps: float, wind_speed_mps: float
) -> float:
    """Eq 4.17 (4.16 solved for ``k``), corrected units: the largest gain the fit allows, 1/s."""
    rho_nd = initial_range_m / altitude_m
    k_nd = (rho_nd + FIT_WIND * wind_speed_mps / airspeed_mps - FIT_OFFSET) / FIT_GAIN
    return k_nd * airspeed_mps / altitude_m


def max_target_speed_mps(design: TrackingDesign) -> float:
    """Fastest target (unknown to the law) that stays within ``|eta| <= eta_bar``.

    An unmodelled target velocity ``v_t`` adds at most ``|v_t| / rho`` to ``eta_dot``, so on the
    boundary ``|eta| = eta_bar`` the bearing still moves inwards if
    ``-k1 eta_bar + k1 theta eta_bar + |v_t| / rho_min < 0``, i.e.
    ``|v_t| < k1 (1 - theta) eta_bar rho_min``; and the aircraft can keep up with the target only
    if ``|v_t| + Vw < Va``. The bound is the smaller of the two (0 when ``eta_bar = 0``).
    """
    lateral = (
        design.gains.k1_per_s * (1.0 - design.gains.theta) * design.limits.bearing_limit_rad
        * design.rho_min_m
    )
    keep_up = design.airspeed_mps - design.wind_speed_mps
    return max(0.0, min(lateral, keep_up))


def _range_grid(rho_min_m: float, rho_max_m: float, count: int = 240) -> list[float]:
    """Geometric grid over [rho_min, rho_max] (rho_max capped at 1e7 m, beyond which every
    bound has reached its limit to well under a microradian)."""
    top = min(rho_max_m, 1.0e7)
    if top <= rho_min_m:
        return [rho_min_m]
    step = (top / rho_min_m) ** (1.0 / (count - 1))
    return [rho_min_m * step**i for i in range(count - 1)] + [top]


def _roll_for(rate_radps: float, design: TrackingDesign) -> float:
    return math.atan(design.airspeed_mps * rate_radps / design.limits.gravity_mps2)


def check_tracking_design(design: TrackingDesign) -> TrackingVerdict:
    """Evaluate Theorem 4.3.2 (corrected eq 4.18-4.23), Theorem 4.3.3 and the moving-target
    bound for ``design``; see the module docstring for the derivation."""
    lim = design.limits
    va, vw = design.airspeed_mps, design.wind_speed_mps
    checks: list[ConstraintCheck] = []
    checks.append(ConstraintCheck(
        "wind below airspeed", vw < va, va - vw,
        f"wind {vw:.2f} m/s >= airspeed {va:.2f} m/s: the aircraft cannot orbit the target",
    ))
    ranges = _range_grid(design.rho_min_m, design.rho_max_m)
    elevation = [math.atan2(lim.altitude_m, rho) for rho in ranges]
    view_lo = [e - lim.vertical_half_fov_rad - lim.depression_rad for e in elevation]
    view_up = [e + lim.vertical_half_fov_rad - lim.depression_rad for e in elevation]
    rates = [heading_rate_bounds_radps(design, rho) for rho in ranges]
    roll_lo = [_roll_for(lo, design) for lo, _ in rates]
    roll_up = [_roll_for(up, design) for _, up in rates]
    phi_bar = lim.roll_limit_rad

    def worst(margins: list[float]) -> tuple[float, float]:
        i = min(range(len(margins)), key=margins.__getitem__)
        return margins[i], ranges[i]

    def add(name: str, margins: list[float], what: str) -> None:
        margin, at = worst(margins)
        checks.append(ConstraintCheck(
            name, margin >= 0.0, margin,
            f"{what} at range {at:.1f} m (short by {math.degrees(-margin):.2f} deg)",
        ))

    add("eq 4.18", [phi_bar - v for v in view_lo],
        "keeping the target off the bottom of the view needs more roll than the limit")
    add("eq 4.19", [v + phi_bar for v in view_up],
        "keeping the target off the top of the view needs more left roll than the limit")
    add("eq 4.20", [r + phi_bar for r in roll_lo],
        "the law may command a left roll beyond the roll limit")
    add("eq 4.21", [phi_bar - r for r in roll_up],
        "the law may command a right roll beyond the roll limit")
    add("eq 4.22", [v - r for v, r in zip(view_up, roll_up, strict=True)],
        "the law may roll right far enough to tip the target out of the top of the view")
    add("eq 4.23", [r - v for v, r in zip(view_lo, roll_lo, strict=True)],
        "the law may roll left far enough to drop the target out of the bottom of the view")
    rate_lo = min(lo for lo, _ in rates)
    rate_up = max(up for _, up in rates)
    roll_lo_all, roll_up_all = min(roll_lo), max(roll_up)
    avail_lo = max(max(view_lo), -phi_bar)
    avail_up = min(min(view_up), phi_bar)
    speed_bound = max_target_speed_mps(design)
    if design.target_speed_mps > 0.0:
        checks.append(ConstraintCheck(
            "target speed", design.target_speed_mps < speed_bound,
            speed_bound - design.target_speed_mps,
            f"target speed {design.target_speed_mps:.2f} m/s is not below the bound"
            f" {speed_bound:.2f} m/s = min(k1 (1 - theta) eta_bar rho_min, Va - Vw)",
        ))
    fit_ok: bool | None = None
    if design.initial_range_m is not None:
        needed = seed_fit_min_initial_range_m(design.gains.k1_per_s, lim.altitude_m, va, vw)
        fit_ok = design.initial_range_m > needed
    eccentricity = vw / va if vw < va else None
    return TrackingVerdict(
        in_view_guaranteed=all(c.satisfied for c in checks),
        circular_orbit_possible=circular_orbit_possible(va, vw, lim.bearing_limit_rad),
        checks=tuple(checks),
        heading_rate_bounds_radps=(rate_lo, rate_up),
        roll_needed_rad=(roll_lo_all, roll_up_all),
        roll_available_rad=(avail_lo, avail_up),
        eta_zero_eccentricity=eccentricity,
        max_target_speed_mps=speed_bound,
        seed_fit_satisfied=fit_ok,
    )


def minimum_standoff_m(
    gains: TrackingGains,
    limits: TrackingLimits,
    airspeed_mps: float,
    wind_speed_mps: float,
    search_max_m: float = 1.0e5,
    steady_orbit_only: bool = False,
) -> float | None:
    """Smallest orbit range ``rho_min`` for which `check_tracking_design` holds, taking
    ``rho_max`` from the eta = 0 orbit through ``rho_min``: ``rho (Va + Vw cos(chi_w - psi))``
    is constant on it (Theorem 4.3.3), so ``rho_max = rho_min (Va + Vw) / (Va - Vw)``.

    With ``steady_orbit_only`` the bearing excursion is ignored (``eta_bar = 0``): the range at
    which the settled eta = 0 orbit needs no clipped roll, a weaker requirement than the
    theorem's, for designs whose ``k1 (1 + theta) eta_bar`` alone exceeds the roll authority.

    Scans ranges geometrically (1 % steps) from 1 m; None when no range up to ``search_max_m``
    works (or the wind is not below the airspeed).
    """
    require_positive("airspeed_mps", airspeed_mps)
    if steady_orbit_only:
        limits = replace(limits, bearing_limit_rad=0.0)
    if wind_speed_mps >= airspeed_mps:
        return None
    ratio = (airspeed_mps + wind_speed_mps) / (airspeed_mps - wind_speed_mps)
    rho = 1.0
    while rho <= search_max_m:
        verdict = check_tracking_design(TrackingDesign(
            gains=gains, limits=limits, airspeed_mps=airspeed_mps,
            wind_speed_mps=wind_speed_mps, rho_min_m=rho, rho_max_m=rho * ratio,
        ))
        if verdict.in_view_guaranteed:
            return rho
        rho *= 1.01
    return None
