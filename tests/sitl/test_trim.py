"""Tests of the trim solver (wings-level and coordinated-turn trim)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sitl import dynamics
from sitl.airframe import Airframe
from sitl.trim import trim

AF = Airframe.aerosonde()


def _expected_derivative(va: float, gamma: float, radius: float) -> np.ndarray:
    out = np.zeros(10)  # columns pd .. r
    out[0] = -va * math.sin(gamma)
    out[6] = 0.0 if math.isinf(radius) else va * math.cos(gamma) / radius
    return out


@settings(max_examples=25, deadline=None)
@given(
    va=st.floats(18.0, 35.0),
    gamma=st.floats(-0.1, 0.1),
    radius=st.one_of(st.just(math.inf), st.floats(80.0, 2000.0), st.floats(-2000.0, -80.0)),
)
def test_trim_residual_is_zero_and_derivative_matches_the_trim_conditions(
    va: float, gamma: float, radius: float
) -> None:
    t = trim(AF, va, gamma, radius)
    assert t.residual_norm < 1e-9
    xdot = dynamics.derivative(t.state[None, :], t.delta[None, :], np.zeros((1, 3)), AF)[0]
    np.testing.assert_allclose(xdot[2:], _expected_derivative(va, gamma, radius), atol=1e-8)
    speed = float(np.linalg.norm(t.state[3:6]))
    assert speed == pytest.approx(va, rel=1e-12)
    assert 0.0 <= t.delta[3] <= 1.0
    # Horizontal speed over the turn rate is the requested radius.
    if not math.isinf(radius):
        assert va * math.cos(gamma) / xdot[8] == pytest.approx(radius, rel=1e-6)


def test_wings_level_trim_is_symmetric_and_flies_straight() -> None:
    t = trim(AF, 25.0)
    assert t.state[6] == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(t.delta[1:3], 0.0, atol=1e-9)
    assert t.state[7] == pytest.approx(t.alpha_rad, abs=1e-9)  # gamma = 0: theta = alpha
    # Lift balances weight: C_L(alpha*) q S + thrust sin(alpha) ~ m g.
    assert 0.0 < t.alpha_rad < AF.alpha0_rad


def test_turn_trim_banks_as_a_coordinated_turn_and_mirrors_left_right() -> None:
    va, radius = 25.0, 150.0
    right, left = trim(AF, va, 0.0, radius), trim(AF, va, 0.0, -radius)
    phi_ideal = math.atan(va**2 / (AF.gravity_mps2 * radius))
    assert right.state[6] == pytest.approx(phi_ideal, rel=0.05)
    assert left.state[6] == pytest.approx(-right.state[6], abs=1e-9)
    assert left.delta[1] == pytest.approx(-right.delta[1], abs=1e-9)


def test_faster_flight_needs_less_angle_of_attack_and_climb_needs_more_throttle() -> None:
    assert trim(AF, 30.0).alpha_rad < trim(AF, 20.0).alpha_rad
    assert trim(AF, 25.0, 0.1).delta[3] > trim(AF, 25.0, 0.0).delta[3]


def test_impossible_trims_raise_value_errors() -> None:
    with pytest.raises(ValueError, match="airspeed"):
        trim(AF, -1.0)
    with pytest.raises(ValueError, match="gamma"):
        trim(AF, 25.0, 2.0)
    with pytest.raises(ValueError, match="turn_radius"):
        trim(AF, 25.0, 0.0, 0.0)
    with pytest.raises(ValueError, match=r"stall|converge|limit|throttle"):
        trim(AF, 8.0)
