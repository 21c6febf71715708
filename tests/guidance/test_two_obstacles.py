"""Two-obstacle backstepping law (seed 3.3, eq 3.12-3.22, Thm 3.3.1)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from guidance.messages import EdgeEstimate
from guidance.two_obstacles import (
    GRAVITY_MPS2,
    TwoObstacleGains,
    beta_rad,
    beta_rate_radps,
    constraint_3_22,
    series_even,
    series_odd,
    two_obstacle_command,
)

GAINS = TwoObstacleGains(k1_per_s=0.02, k2_per_s=0.6, roll_limit_rad=math.radians(60.0))
V = GAINS.airspeed_mps
LEFT_POST = (100.0, -20.0)
RIGHT_POST = (100.0, 20.0)


def _observe(x: np.ndarray) -> tuple[EdgeEstimate, EdgeEstimate]:
    def one(post: tuple[float, float]) -> EdgeEstimate:
        dn, de = post[0] - x[0], post[1] - x[1]
        eta = (math.atan2(de, dn) - x[2] + math.pi) % (2 * math.pi) - math.pi
        return EdgeEstimate(math.hypot(dn, de), eta)

    return one(LEFT_POST), one(RIGHT_POST)


def _rhs(x: np.ndarray, gains: TwoObstacleGains) -> np.ndarray:
    cmd = two_obstacle_command(*_observe(x), gains)
    return np.array(
        [V * math.cos(x[2]), V * math.sin(x[2]), GRAVITY_MPS2 / V * math.tan(cmd.roll_rad)]
    )


def _simulate(
    start: tuple[float, float, float], t_end_s: float, dt: float = 0.02
) -> list[np.ndarray]:
    x = np.array(start, dtype=float)
    out = [x.copy()]
    for _ in range(int(t_end_s / dt)):
        k1 = _rhs(x, GAINS)
        k2 = _rhs(x + 0.5 * dt * k1, GAINS)
        k3 = _rhs(x + 0.5 * dt * k2, GAINS)
        k4 = _rhs(x + dt * k3, GAINS)
        x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(x.copy())
    return out


@pytest.mark.parametrize(
    ("start_e", "start_psi"), [(-12.0, 0.1), (-12.0, 0.25), (6.0, -0.1), (5.0, 0.1)]
)
def test_law_drives_range_difference_and_mean_bearing_to_zero(
    start_e: float, start_psi: float
) -> None:
    dt = 0.02
    states = _simulate((0.0, start_e, start_psi), t_end_s=7.0, dt=dt)
    cmds = [two_obstacle_command(*_observe(x), GAINS) for x in states]
    assert not any(c.acos_clamped or c.saturated or c.b_clamped for c in cmds)
    w = np.array([c.lyapunov(GAINS.k1_per_s) for c in cmds])
    assert np.all(np.diff(w) < 0.0)
    assert w[-1] < 0.05 * w[0]
    rho_d = np.array([c.range_difference_m for c in cmds])
    eta_m = np.array([0.5 * sum(e.bearing_rad for e in _observe(x)) for x in states])
    assert abs(rho_d[-1]) < 0.2 * abs(rho_d[0])
    assert abs(eta_m[-1]) < 0.05
    assert abs(states[-1][1]) < 0.1 * abs(start_e)  # near the perpendicular bisector e = 0
    # W2_dot of eq 3.21, by central differences along the closed-loop vector field
    h = 1e-6
    for i in range(0, len(states), 23):
        x, c = states[i], cmds[i]
        xdot = _rhs(x, GAINS)
        w_plus = two_obstacle_command(*_observe(x + h * xdot), GAINS).lyapunov(GAINS.k1_per_s)
        w_minus = two_obstacle_command(*_observe(x - h * xdot), GAINS).lyapunov(GAINS.k1_per_s)
        dw = (w_plus - w_minus) / (2 * h)
        predicted = -(GAINS.k1_per_s**2) * c.range_difference_m**2 - GAINS.k2_per_s * c.zeta_rad**2
        assert dw == pytest.approx(predicted, rel=1e-5, abs=1e-9)


@pytest.mark.parametrize("x0", [(20.0, -7.0, 0.15), (60.0, 4.0, -0.2)])
def test_beta_rate_matches_finite_difference(x0: tuple[float, float, float]) -> None:
    x = np.array(x0)
    u = 0.07
    h = 1e-6
    xdot = np.array([V * math.cos(x[2]), V * math.sin(x[2]), u])
    b0 = beta_rad(*_observe(x - h * xdot), GAINS)
    b1 = beta_rad(*_observe(x + h * xdot), GAINS)
    analytic = beta_rate_radps(*_observe(x), u, GAINS)
    assert analytic == pytest.approx((b1 - b0) / (2 * h), rel=1e-5)


@settings(max_examples=100, deadline=None)
@given(z=st.floats(-3.0, 3.0))
def test_series_closed_forms_match_truncated_sums(z: float) -> None:
    odd = sum((2 * z) ** (2 * i + 1) * (-1) ** i / math.factorial(2 * i + 2) for i in range(30))
    even = sum((2 * z) ** (2 * i) * (-1) ** i / math.factorial(2 * i + 1) for i in range(30))
    assert series_odd(z) == pytest.approx(odd, abs=1e-9)
    assert series_even(z) == pytest.approx(even, abs=1e-9)


def test_series_limits_at_zero() -> None:
    assert series_odd(0.0) == 0.0
    assert series_even(0.0) == 1.0
    assert series_odd(1e-7) == pytest.approx(1e-7)


def test_constraint_3_22_refuses_bad_gains() -> None:
    # seed's typical values: eta_bar = 40 deg, rho_dmax = 50 m
    assert constraint_3_22(0.02, math.radians(40.0), 50.0, 13.0) < 1.0
    with pytest.raises(ValueError, match=r"3\.22"):
        TwoObstacleGains(k1_per_s=0.1, half_fov_rad=math.radians(40.0), max_range_difference_m=50.0)
    with pytest.raises(ValueError, match="k2_per_s"):
        TwoObstacleGains(k2_per_s=-1.0)


def test_acos_argument_out_of_range_is_clamped_and_reported() -> None:
    # left obstacle near the axis, right one much farther: cos(eta_l) + k1 rho_d / V > 1
    cmd = two_obstacle_command(EdgeEstimate(20.0, -0.05), EdgeEstimate(60.0, 0.3), GAINS)
    assert cmd.acos_argument > 1.0
    assert cmd.acos_clamped
    # clamped: beta = eta_l / 2, the bearing that heads straight at the right obstacle
    assert cmd.beta_rad == pytest.approx(-0.025)
    assert math.isfinite(cmd.roll_rad)
    assert abs(cmd.roll_rad) <= GAINS.roll_limit_rad


def test_symmetric_pair_ahead_commands_wings_level() -> None:
    cmd = two_obstacle_command(EdgeEstimate(50.0, -0.3), EdgeEstimate(50.0, 0.3), GAINS)
    assert cmd.roll_rad == pytest.approx(0.0, abs=1e-12)
    assert cmd.beta_rad == pytest.approx(0.0, abs=1e-12)


@settings(max_examples=100, deadline=None)
@given(
    rho_l=st.floats(0.0, 500.0),
    rho_r=st.floats(0.0, 500.0),
    eta_l=st.floats(-math.pi, math.pi),
    eta_r=st.floats(-math.pi, math.pi),
)
def test_roll_always_finite_and_within_limit(
    rho_l: float, rho_r: float, eta_l: float, eta_r: float
) -> None:
    cmd = two_obstacle_command(EdgeEstimate(rho_l, eta_l), EdgeEstimate(rho_r, eta_r), GAINS)
    assert math.isfinite(cmd.roll_rad)
    assert abs(cmd.roll_rad) <= GAINS.roll_limit_rad
