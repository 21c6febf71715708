"""Tests of the 6-DOF equations of motion (sitl.dynamics and its scalar fast path)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sitl import dynamics
from sitl.airframe import Airframe
from sitl.dynamics_scalar import (
    make_scalar_derivative,
    make_scalar_rk4,
    scalar_airspeed_and_sideslip,
)
from sitl.elementwise import ARRAY_OPS, SCALAR_OPS
from vision.frames import rotation_ned_from_body

AF = Airframe.aerosonde()


def _random_states(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                              np.ndarray]:
    x = np.column_stack([
        rng.normal(0, 100, n), rng.normal(0, 100, n), rng.uniform(-300, -20, n),
        rng.uniform(15, 35, n), rng.normal(0, 2, n), rng.normal(0, 3, n),
        rng.uniform(-0.8, 0.8, n), rng.uniform(-0.5, 0.5, n), rng.uniform(-3, 3, n),
        rng.normal(0, 0.5, n), rng.normal(0, 0.5, n), rng.normal(0, 0.5, n),
    ])
    delta = np.column_stack([rng.uniform(-0.3, 0.3, (n, 3)), rng.uniform(0, 1, n)])
    wind = rng.normal(0, 4, (n, 3))
    gust = rng.normal(0, 1, (n, 3))
    return x, delta, wind, gust


def _skew(w: np.ndarray) -> np.ndarray:
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def test_gammas_equal_inverse_inertia_euler_equations() -> None:
    """p,q,r dots with the corrected Gammas (seed A.6 erratum) == J^-1 (M - w x J w)."""
    rng = np.random.default_rng(3)
    j = np.array([[AF.jx_kgm2, 0, -AF.jxz_kgm2], [0, AF.jy_kgm2, 0],
                  [-AF.jxz_kgm2, 0, AF.jz_kgm2]])
    for _ in range(20):
        omega = rng.normal(0, 1, 3)
        moments = rng.normal(0, 10, 3)
        x = (0, 0, 0, 20.0, 0, 0, 0.1, 0.2, 0.3, *omega)
        fm = (0.0, 0.0, 0.0, *moments)
        d = dynamics.rigid_body_derivative(x, fm, AF, SCALAR_OPS)
        expected = np.linalg.solve(j, moments - np.cross(omega, j @ omega))
        np.testing.assert_allclose(d[9:], expected, rtol=1e-12, atol=1e-12)


def test_euler_kinematics_match_numeric_derivative_of_rotation_matrix() -> None:
    """R(angles + h angle_dot) - R(angles - h angle_dot) / 2h == R [omega]x."""
    rng = np.random.default_rng(4)
    for _ in range(20):
        phi, theta, psi = rng.uniform(-1.2, 1.2), rng.uniform(-1.2, 1.2), rng.uniform(-3, 3)
        omega = rng.normal(0, 1, 3)
        x = (0, 0, 0, 20.0, 1.0, 2.0, phi, theta, psi, *omega)
        d = dynamics.rigid_body_derivative(x, (0.0,) * 6, AF, SCALAR_OPS)
        rate = np.array(d[6:9])
        h = 1e-6
        plus = rotation_ned_from_body(*(np.array([phi, theta, psi]) + h * rate))
        minus = rotation_ned_from_body(*(np.array([phi, theta, psi]) - h * rate))
        numeric = (plus - minus) / (2 * h)
        analytic = rotation_ned_from_body(phi, theta, psi) @ _skew(omega)
        np.testing.assert_allclose(numeric, analytic, atol=1e-8)
        np.testing.assert_allclose(d[0:3], rotation_ned_from_body(phi, theta, psi) @ [20, 1, 2],
                                   atol=1e-12)


def _gravity_only_rk4(x: tuple[float, ...], h: float) -> tuple[float, ...]:
    def f(s: tuple[float, ...]) -> tuple[float, ...]:
        g = dynamics.gravity_force(s, AF, SCALAR_OPS)
        return dynamics.rigid_body_derivative(s, (*g, 0.0, 0.0, 0.0), AF, SCALAR_OPS)

    k1 = f(x)
    k2 = f(tuple(a + 0.5 * h * b for a, b in zip(x, k1, strict=True)))
    k3 = f(tuple(a + 0.5 * h * b for a, b in zip(x, k2, strict=True)))
    k4 = f(tuple(a + h * b for a, b in zip(x, k3, strict=True)))
    return tuple(a + h / 6 * (b + 2 * c + 2 * d + e)
                 for a, b, c, d, e in zip(x, k1, k2, k3, k4, strict=True))


def test_aero_off_free_fall_is_ballistic_and_conserves_rotational_energy_and_momentum() -> None:
    omega0 = np.array([0.4, -0.3, 0.7])
    x: tuple[float, ...] = (0.0, 0.0, -500.0, 20.0, 1.0, -2.0, 0.3, 0.2, 1.0, *omega0)
    v0 = rotation_ned_from_body(0.3, 0.2, 1.0) @ np.array([20.0, 1.0, -2.0])
    j = np.array([[AF.jx_kgm2, 0, -AF.jxz_kgm2], [0, AF.jy_kgm2, 0],
                  [-AF.jxz_kgm2, 0, AF.jz_kgm2]])

    def invariants(s: tuple[float, ...]) -> tuple[float, np.ndarray]:
        w = np.array(s[9:12])
        r = rotation_ned_from_body(s[6], s[7], s[8])
        return 0.5 * w @ j @ w, r @ (j @ w)  # energy, angular momentum in NED

    e0, h0 = invariants(x)
    t, dt = 0.0, 0.001
    for _ in range(3000):
        x = _gravity_only_rk4(x, dt)
        t += dt
    r = rotation_ned_from_body(x[6], x[7], x[8])
    v_ned = r @ np.array(x[3:6])
    g = AF.gravity_mps2
    np.testing.assert_allclose(v_ned, v0 + np.array([0, 0, g * t]), atol=1e-6)
    fall = np.array([0, 0, -500.0 + 0.5 * g * t**2])
    np.testing.assert_allclose(x[0:3], fall + v0 * t,
                               atol=1e-5)
    e1, h1 = invariants(x)
    assert e1 == pytest.approx(e0, rel=1e-6)
    np.testing.assert_allclose(h1, h0, atol=1e-6)


def test_forces_at_a_given_state_match_hand_computed_values() -> None:
    """Level attitude, alpha = 0.1 rad, Va = 25 m/s, no rates: lift, drag, thrust by hand."""
    va, alpha, d_e, d_t = 25.0, 0.1, -0.1, 0.4
    u, w = va * math.cos(alpha), va * math.sin(alpha)
    state = np.array([[0, 0, -100, u, 0, w, 0, 0, 0, 0, 0, 0]])
    fm, air = dynamics.forces_moments(state, np.array([[d_e, 0, 0, d_t]]), np.zeros((1, 3)), AF)
    np.testing.assert_allclose(air[0], [va, alpha, 0.0], atol=1e-12)
    qbar_s = 0.5 * 1.2682 * 25.0**2 * 0.55  # 217.97 N
    ar = 2.8956**2 / 0.55
    c_l = 0.28 + 3.45 * 0.1 + (-0.36) * d_e  # sigma(0.1) ~ 1e-8: linear lift
    c_d = 0.0437 + (0.28 + 3.45 * 0.1) ** 2 / (math.pi * 0.9 * ar)
    thrust = 0.5 * 1.2682 * 0.2027 * 1.0 * ((80 * d_t) ** 2 - va**2)
    lift, drag = qbar_s * c_l, qbar_s * c_d
    fx = -drag * math.cos(alpha) + lift * math.sin(alpha) + thrust
    fz = -drag * math.sin(alpha) - lift * math.cos(alpha) + 13.5 * 9.80665
    m_pitch = qbar_s * 0.18994 * (-0.02338 - 0.38 * alpha - 0.5 * d_e)
    np.testing.assert_allclose(fm[0], [fx, 0, fz, 0, m_pitch, 0], rtol=1e-6, atol=1e-6)
    assert lift == pytest.approx(144.08, abs=0.01)  # 217.97 N * 0.661
    assert drag == pytest.approx(11.50, abs=0.01)  # 217.97 N * 0.05276


def test_lateral_force_and_moments_at_a_given_state_match_hand_computed_values() -> None:
    """Sideslip 0.1 rad, p = 0.2, r = -0.1 rad/s, aileron 0.05, rudder -0.02, Va = 20 m/s."""
    va, beta, p, r, d_a, d_r = 20.0, 0.1, 0.2, -0.1, 0.05, -0.02
    u, v = va * math.cos(beta), va * math.sin(beta)
    state = np.array([[0, 0, -100, u, v, 0, 0, 0, 0, p, 0, r]])
    fm, air = dynamics.forces_moments(state, np.array([[0.0, d_a, d_r, 0.0]]),
                                      np.zeros((1, 3)), AF)
    assert air[0, 2] == pytest.approx(beta, abs=1e-12)
    qbar_s = 0.5 * 1.2682 * 20.0**2 * 0.55  # 139.50 N
    b, pn, rn = 2.8956, p * 2.8956 / 40.0, r * 2.8956 / 40.0
    fy = qbar_s * (-0.98 * beta - 0.17 * d_r)
    ell = qbar_s * b * (-0.12 * beta - 0.26 * pn + 0.14 * rn + 0.08 * d_a + 0.105 * d_r)
    en = qbar_s * b * (0.25 * beta + 0.022 * pn - 0.35 * rn + 0.06 * d_a - 0.032 * d_r)
    np.testing.assert_allclose(fm[0, [1, 3, 5]], [fy, ell, en], rtol=1e-9)
    assert fy == pytest.approx(-13.196, abs=1e-3)  # 139.50 * (-0.098 + 0.0034)


def test_lift_blends_into_flat_plate_past_stall() -> None:
    for alpha in (0.8, 1.0, -0.9):
        sa = math.sin(alpha)
        flat = 2 * math.copysign(1, alpha) * sa * sa * math.cos(alpha)
        assert dynamics.lift_coefficient(alpha, AF, SCALAR_OPS) == pytest.approx(flat, rel=1e-6)
    assert dynamics.stall_blend(0.0, AF, SCALAR_OPS) < 1e-9
    assert dynamics.lift_coefficient(0.1, AF, SCALAR_OPS) == pytest.approx(0.28 + 0.345, rel=1e-7)
    alphas = np.linspace(0.3, 0.7, 41)
    cl = dynamics.lift_coefficient(alphas, AF, ARRAY_OPS)
    assert cl.max() > cl[-1] + 0.3  # lift peaks then drops: stall, not linear


def test_pitch_moment_derivative_matches_finite_difference_of_the_equations() -> None:
    """d q_dot / d delta_e and d p_dot / d delta_a: the book's linear coefficients."""
    x = np.array([[0, 0, -100, 25.0, 0, 1.0, 0, 0.04, 0, 0, 0, 0]])
    delta = np.array([[-0.1, 0.0, 0.0, 0.35]])
    h = 1e-6
    g = AF.gammas
    qsb = 0.5 * AF.air_density_kgpm3 * (25.0**2 + 1.0) * AF.wing_area_m2 * AF.span_m
    qsc = 0.5 * AF.air_density_kgpm3 * (25.0**2 + 1.0) * AF.wing_area_m2 * AF.chord_m
    for col, row, expected in (
        (0, 10, qsc * AF.c_m_delta_e / AF.jy_kgm2),
        (1, 9, qsb * (g[2] * AF.c_ell_delta_a + g[3] * AF.c_n_delta_a)),
        (2, 11, qsb * (g[3] * AF.c_ell_delta_r + g[7] * AF.c_n_delta_r)),
    ):
        dp, dm = delta.copy(), delta.copy()
        dp[0, col] += h
        dm[0, col] -= h
        fd = (dynamics.derivative(x, dp, np.zeros((1, 3)), AF)
              - dynamics.derivative(x, dm, np.zeros((1, 3)), AF))[0, row] / (2 * h)
        assert fd == pytest.approx(expected, rel=1e-6)


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_scalar_fast_path_equals_vectorised_derivative(seed: int) -> None:
    rng = np.random.default_rng(seed)
    x, delta, wind, gust = _random_states(rng, 4)
    batch = dynamics.derivative(x, delta, wind, AF, gust)
    f = make_scalar_derivative(AF)
    rk4 = make_scalar_rk4(AF)
    stepped = dynamics.rk4_step(x, delta, wind, AF, 0.01, gust)
    for i in range(4):
        args = (tuple(x[i]), tuple(delta[i]), tuple(wind[i]), tuple(gust[i]))
        np.testing.assert_allclose(f(*args), batch[i], rtol=1e-12, atol=1e-10)
        np.testing.assert_allclose(rk4(*args, 0.01), stepped[i], rtol=1e-12, atol=1e-10)
        single = dynamics.derivative(x[i:i + 1], delta[i:i + 1], wind[i:i + 1], AF,
                                     gust[i:i + 1])
        np.testing.assert_allclose(single[0], batch[i], rtol=1e-14, atol=1e-12)


def test_wind_and_gust_enter_only_through_the_air_relative_velocity() -> None:
    """Adding a wind W to both ground velocity and wind leaves the forces unchanged."""
    rng = np.random.default_rng(7)
    x, delta, wind, _ = _random_states(rng, 5)
    fm_calm, air_calm = dynamics.forces_moments(x, delta, np.zeros((5, 3)), AF)
    shifted = x.copy()
    for i in range(5):
        r = rotation_ned_from_body(*x[i, 6:9])
        shifted[i, 3:6] += r.T @ wind[i]
    fm_windy, air_windy = dynamics.forces_moments(shifted, delta, wind, AF)
    np.testing.assert_allclose(fm_windy, fm_calm, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(air_windy, air_calm, atol=1e-12)


def test_zero_airspeed_gives_finite_derivative() -> None:
    x = np.zeros((1, 12))
    out = dynamics.derivative(x, np.array([[0, 0, 0, 0.5]]), np.zeros((1, 3)), AF)
    assert np.all(np.isfinite(out))


def test_bad_shapes_and_airframes_raise_value_errors() -> None:
    with pytest.raises(ValueError, match="state"):
        dynamics.derivative(np.zeros((2, 11)), np.zeros((2, 4)), np.zeros((2, 3)), AF)
    with pytest.raises(ValueError, match="delta"):
        dynamics.derivative(np.zeros((2, 12)), np.zeros((3, 4)), np.zeros((2, 3)), AF)
    with pytest.raises(ValueError, match="dt_s"):
        dynamics.rk4_step(np.zeros((1, 12)), np.zeros((1, 4)), np.zeros((1, 3)), AF, -0.1)
    with pytest.raises(ValueError, match="mass_kg"):
        replace(AF, mass_kg=0.0)
    with pytest.raises(ValueError, match="finite"):
        replace(AF, c_l0=math.nan)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_scalar_air_data_equals_vectorised_air_data(seed: int) -> None:
    rng = np.random.default_rng(seed)
    x, _, wind, gust = _random_states(rng, 3)
    cols = tuple(x[:, i] for i in range(12))
    va, _, beta, _, _, _ = dynamics.air_data(cols, tuple(wind.T), tuple(gust.T), ARRAY_OPS)
    for i in range(3):
        got = scalar_airspeed_and_sideslip(tuple(x[i]), tuple(wind[i]), tuple(gust[i]))
        np.testing.assert_allclose(got, (va[i], beta[i]), rtol=1e-12, atol=1e-12)
