"""Flying between two obstacles: the backstepping roll law of seed 3.3 (eq 3.12-3.22).

State: rho_l, eta_l, rho_r, eta_r (ranges and bearings of the left and right obstacle
points), each obeying rho_dot = -V cos(eta), eta_dot = V/rho sin(eta) - psi_dot (3.12-3.13)
with psi_dot = u = g/V tan(phi). Errors: rho_d = rho_r - rho_l, eta_m = (eta_r + eta_l)/2.

Step 1 (3.14-3.15). W1 = k1 rho_d^2 / 2. Treating eta_m as the input beta,
    beta = (eta_l + acos(c)) / 2,   c = cos(eta_l) + k1 rho_d / V
gives rho_d_dot = -k1 rho_d and W1_dot = -k1^2 rho_d^2. acos needs c in [-1, 1]: the
argument is clamped and the violation reported (erratum 3.22) instead of returning NaN.

Step 2 (3.16-3.21). zeta = eta_m - beta, W2 = k1 rho_d^2 / 2 + zeta^2 / 2. With
s = sqrt(1 - c^2) (erratum 3.17: the seed's root lost the square), eta_r = 2 zeta + acos(c)
and the closed forms of the 3.18 series (erratum 3.18-3.20),
    f1(z) = (1 - cos 2z)/(2z) = sin^2(z)/z  (-> 0),   f2(z) = sin(2z)/(2z)  (-> 1),
    W2_dot = -k1^2 rho_d^2 + zeta [2 k1 rho_d V (c f1(zeta) + s f2(zeta)) + zeta_dot].
beta_dot, derived again from 3.15 (erratum 3.17), is
    beta_dot = ((a_l - u)(1 + sin(eta_l)/s) - k1 (cos eta_l - cos eta_r)/s) / 2,
with a_l = V/rho_l sin(eta_l). It contains the commanded turn rate u itself, so
zeta_dot = A - B u with
    A = a_m - a_l (1 + sin(eta_l)/s)/2 + k1 (cos eta_l - cos eta_r)/(2 s),
    B = (1 - sin(eta_l)/s)/2,   a_m = (V/rho_r sin eta_r + V/rho_l sin eta_l)/2.
Choosing u = (A + 2 k1 rho_d V (c f1 + s f2) + k2 zeta) / B gives W2_dot = -k1^2 rho_d^2 -
k2 zeta^2 (3.21) exactly. Deviations from the printed 3.16/3.20, both needed for 3.21 to
hold: the seed writes eta_m_dot as V/rho_m sin(eta_m) - g/V tan(phi), the rate of a point
at the mean range and bearing; the rate of the mean bearing it regulates is a_m - u. And
the seed evaluates beta_dot with the current psi_dot, leaving u on both sides of 3.20;
solving for u gives the 1/B factor (B = 1 on the bisector, B >= 1/2 whenever eta_l <= 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from guidance.messages import EdgeEstimate, require_finite, require_positive

GRAVITY_MPS2 = 9.80665


@dataclass(frozen=True)
class TwoObstacleGains:
    """Gains of the two-obstacle law, checked against the seed's constraint 3.22.

    k1_per_s weights rho_d, k2_per_s weights zeta. half_fov_rad is eta_bar and max_range_
    difference_m is rho_dmax; airspeed_mps is the design airspeed V. Construction refuses
    gains with cos(eta_bar) + k1 rho_dmax / V >= 1 (3.22). min_b bounds B away from zero
    (B vanishes only when the left obstacle is well right of the axis, far off the law's
    design region); min_range_m floors ranges in the V/rho terms.
    """

    k1_per_s: float = 0.02
    k2_per_s: float = 0.5
    half_fov_rad: float = math.radians(40.0)
    max_range_difference_m: float = 50.0
    airspeed_mps: float = 13.0
    roll_limit_rad: float = math.radians(35.0)
    min_range_m: float = 1.0
    min_b: float = 0.1

    def __post_init__(self) -> None:
        for name in (
            "k1_per_s",
            "k2_per_s",
            "half_fov_rad",
            "max_range_difference_m",
            "airspeed_mps",
            "roll_limit_rad",
            "min_range_m",
            "min_b",
        ):
            require_positive(name, getattr(self, name))
        if self.half_fov_rad >= math.pi / 2:
            raise ValueError(f"half_fov_rad must be < pi/2, got {self.half_fov_rad!r}")
        if self.roll_limit_rad >= math.pi / 2:
            raise ValueError(f"roll_limit_rad must be < pi/2, got {self.roll_limit_rad!r}")
        if self.min_b > 1.0:
            raise ValueError(f"min_b must be <= 1, got {self.min_b!r}")
        lhs = constraint_3_22(
            self.k1_per_s, self.half_fov_rad, self.max_range_difference_m, self.airspeed_mps
        )
        if lhs >= 1.0:
            raise ValueError(
                "gains violate seed constraint 3.22, cos(eta_bar) + k1 rho_dmax / V < 1: "
                f"cos({self.half_fov_rad:.4f}) + {self.k1_per_s} * "
                f"{self.max_range_difference_m} / {self.airspeed_mps} = {lhs:.4f}; "
                "lower k1_per_s or max_range_difference_m"
            )


def constraint_3_22(
    k1_per_s: float, half_fov_rad: float, max_range_difference_m: float, airspeed_mps: float
) -> float:
    """Left side of seed eq 3.22, cos(eta_bar) + k1 rho_dmax / V; the law needs it < 1."""
    return math.cos(half_fov_rad) + k1_per_s * max_range_difference_m / airspeed_mps


def series_odd(z: float) -> float:
    """sum_i (2z)^(2i+1) (-1)^i / (2i+2)! of eq 3.18 in closed form, (1 - cos 2z)/(2z)."""
    if abs(z) < 1e-6:
        return z - z**3 / 3.0
    return math.sin(z) ** 2 / z


def series_even(z: float) -> float:
    """sum_i (2z)^(2i) (-1)^i / (2i+1)! of eq 3.18 in closed form, sin(2z)/(2z)."""
    if abs(z) < 1e-6:
        return 1.0 - (2.0 * z) ** 2 / 6.0
    return math.sin(2.0 * z) / (2.0 * z)


@dataclass(frozen=True)
class TwoObstacleCommand:
    """Roll command and the quantities behind it (for logs and tests).

    acos_clamped says the argument c of 3.15 left [-1, 1] and was clamped: rho_d is
    beyond what the gains can regulate from this geometry, and 3.21 does not hold.
    b_clamped says B was raised to min_b. saturated says |roll| hit the limit.
    """

    roll_rad: float
    turn_rate_radps: float
    beta_rad: float
    zeta_rad: float
    range_difference_m: float
    acos_argument: float
    acos_clamped: bool
    b_clamped: bool
    saturated: bool

    def lyapunov(self, k1_per_s: float) -> float:
        """W2 = k1 rho_d^2 / 2 + zeta^2 / 2."""
        return 0.5 * k1_per_s * self.range_difference_m**2 + 0.5 * self.zeta_rad**2


def beta_rad(left: EdgeEstimate, right: EdgeEstimate, gains: TwoObstacleGains) -> float:
    """Virtual input beta of eq 3.15 with its acos argument clamped to [-1, 1]."""
    c = (
        math.cos(left.bearing_rad)
        + gains.k1_per_s * (right.range_m - left.range_m) / gains.airspeed_mps
    )
    return 0.5 * (left.bearing_rad + math.acos(min(max(c, -1.0), 1.0)))


def beta_rate_radps(
    left: EdgeEstimate, right: EdgeEstimate, turn_rate_radps: float, gains: TwoObstacleGains
) -> float:
    """d(beta)/dt along 3.12-3.13 for a given turn rate psi_dot (3.17, re-derived)."""
    v = gains.airspeed_mps
    eta_l, eta_r = left.bearing_rad, right.bearing_rad
    c = math.cos(eta_l) + gains.k1_per_s * (right.range_m - left.range_m) / v
    a_l = v / max(left.range_m, gains.min_range_m) * math.sin(eta_l)
    if not -1.0 < c < 1.0:
        return 0.5 * (a_l - turn_rate_radps)
    s = math.sqrt(max(1.0 - c * c, 1e-12))
    return 0.5 * (
        (a_l - turn_rate_radps) * (1.0 + math.sin(eta_l) / s)
        - gains.k1_per_s * (math.cos(eta_l) - math.cos(eta_r)) / s
    )


def two_obstacle_command(
    left: EdgeEstimate, right: EdgeEstimate, gains: TwoObstacleGains
) -> TwoObstacleCommand:
    """Roll (rad) that flies between the left and right obstacle points (seed eq 3.20).

    Implements the exact backstepping solution derived in the module docstring, so that
    W2_dot = -k1^2 rho_d^2 - k2 zeta^2 (3.21) while neither clamp nor saturation is active.
    """
    v = gains.airspeed_mps
    k1, k2 = gains.k1_per_s, gains.k2_per_s
    eta_l, eta_r = left.bearing_rad, right.bearing_rad
    rho_l = max(left.range_m, gains.min_range_m)
    rho_r = max(right.range_m, gains.min_range_m)
    rho_d = right.range_m - left.range_m

    c_raw = math.cos(eta_l) + k1 * rho_d / v
    c = min(max(c_raw, -1.0), 1.0)
    acos_clamped = c != c_raw
    beta = 0.5 * (eta_l + math.acos(c))
    zeta = 0.5 * (eta_l + eta_r) - beta

    a_l = v / rho_l * math.sin(eta_l)
    a_m = 0.5 * (v / rho_r * math.sin(eta_r) + a_l)
    if acos_clamped:
        # beta = (eta_l + acos(+-1))/2 no longer depends on c: beta_dot = eta_l_dot / 2
        s = 0.0
        a_term = a_m - 0.5 * a_l
        b_raw = 0.5
    else:
        s = math.sqrt(max(1.0 - c * c, 1e-12))
        sin_ratio = math.sin(eta_l) / s
        a_term = (
            a_m - 0.5 * a_l * (1.0 + sin_ratio) + 0.5 * k1 * (math.cos(eta_l) - math.cos(eta_r)) / s
        )
        b_raw = 0.5 * (1.0 - sin_ratio)
    b = max(b_raw, gains.min_b)
    cross = 2.0 * k1 * rho_d * v * (c * series_odd(zeta) + s * series_even(zeta))
    turn_rate = (a_term + cross + k2 * zeta) / b
    roll_unsat = math.atan(v * turn_rate / GRAVITY_MPS2)
    roll = min(max(roll_unsat, -gains.roll_limit_rad), gains.roll_limit_rad)
    for name, value in (("turn_rate", turn_rate), ("roll", roll)):
        require_finite(name, value)
    return TwoObstacleCommand(
        roll_rad=roll,
        turn_rate_radps=turn_rate,
        beta_rad=beta,
        zeta_rad=zeta,
        range_difference_m=rho_d,
        acos_argument=c_raw,
        acos_clamped=acos_clamped,
        b_clamped=b != b_raw,
        saturated=roll != roll_unsat,
    )
