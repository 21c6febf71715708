"""The stacked-array batch kernel against the reference equations of sitl.dynamics."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sitl import dynamics
from sitl.aircraft import StabilisedCommand
from sitl.airframe import Airframe
from sitl.dynamics_batch import BatchDynamics
from sitl.elementwise import ARRAY_OPS
from sitl.inner_loops import BatchInnerLoops, inner_loop_controls
from sitl.sixdof import SixDofBatch
from tests.sitl.test_dynamics import _random_states

AF = Airframe.aerosonde()


def _with_edge_cases(x: np.ndarray, wind: np.ndarray, gust: np.ndarray) -> None:
    """Standing still in calm air, a deep stall, flying backwards, a steep bank."""
    x[0, 3:6] = 0.0
    wind[0] = 0.0
    gust[0] = 0.0
    x[1, 5] = 40.0
    x[2, 3] = -20.0
    x[3, 6] = 2.5


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_batch_derivative_and_rk4_equal_the_reference_equations(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = 7
    x, delta, wind, gust = _random_states(rng, n)
    _with_edge_cases(x, wind, gust)
    kernel = BatchDynamics(AF, n)
    kernel.set_air(wind.T, gust.T)
    kernel.set_controls(delta.T)
    xs = np.ascontiguousarray(x.T)
    got = np.empty((12, n))
    kernel.derivative(xs, got)
    np.testing.assert_allclose(got.T, dynamics.derivative(x, delta, wind, AF, gust),
                               rtol=1e-12, atol=1e-10)
    va, alpha, beta, _, _, _ = dynamics.air_data(tuple(x.T), tuple(wind.T), tuple(gust.T),
                                                 ARRAY_OPS)
    np.testing.assert_allclose(kernel.va, va, rtol=1e-13)
    np.testing.assert_allclose(kernel.alpha, alpha, atol=1e-13)
    np.testing.assert_allclose(kernel.beta, beta, atol=1e-13)
    stepped = np.empty((12, n))
    kernel.rk4(xs, 0.01, stepped)
    np.testing.assert_allclose(stepped.T, dynamics.rk4_step(x, delta, wind, AF, 0.01, gust),
                               rtol=1e-12, atol=1e-10)
    kernel.rk4(xs, 0.01, xs)  # in place, the way SixDofBatch steps
    np.testing.assert_array_equal(xs, stepped)


def test_half_angle_sines_and_cosines_are_within_a_few_ulps() -> None:
    n = 2001
    x = np.zeros((12, n))
    angles = np.linspace(-math.pi, math.pi, n)
    x[6], x[7], x[8] = angles, angles[::-1], 3.0 * angles
    kernel = BatchDynamics(AF, n)
    kernel.set_air(np.zeros((3, n)), np.zeros((3, n)))
    kernel.air(x)
    np.testing.assert_allclose(kernel.sin, np.sin(x[6:9]), rtol=0.0, atol=4e-16)
    np.testing.assert_allclose(kernel.cos, np.cos(x[6:9]), rtol=0.0, atol=4e-16)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), override=st.booleans())
def test_batch_inner_loops_equal_inner_loop_controls(seed: int, override: bool) -> None:
    rng = np.random.default_rng(seed)
    n = 6
    x, _, wind, gust = _random_states(rng, n)
    six = SixDofBatch(2)
    command = (rng.uniform(-1.2, 1.2, n), rng.uniform(-0.6, 0.6, n), rng.uniform(5, 40, n))
    integrators = rng.normal(0.0, 0.3, (3, n))
    rudder = ((rng.uniform(-0.7, 0.7, n), (rng.uniform(size=n) < 0.5).astype(float))
              if override else None)
    va, _, beta, _, _, _ = dynamics.air_data(tuple(x.T), tuple(wind.T), tuple(gust.T),
                                             ARRAY_OPS)
    want, want_integ = inner_loop_controls(
        tuple(x.T), (va, beta), command, six._trim_delta, tuple(integrators), six.gains, 0.01,
        ARRAY_OPS, rudder if rudder is not None else (0.0, 0.0))
    kernel = BatchDynamics(AF, n)
    kernel.set_air(wind.T, gust.T)
    xs = np.ascontiguousarray(x.T)
    kernel.air(xs)
    loops = BatchInnerLoops(six.gains, six._trim_delta, n)
    got = np.empty((4, n))
    loops(xs, kernel.sin[0], kernel.cos[1], kernel.va, kernel.beta, command, integrators,
          0.01, rudder, got)
    np.testing.assert_allclose(got, np.array(want), rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(integrators, np.array(want_integ), rtol=1e-12, atol=1e-13)


def test_batch_of_aircraft_steps_like_the_reference_loop() -> None:
    """SixDofBatch's stacked step against the reference: air data, inner loops and RK4 of
    sitl.dynamics on ARRAY_OPS, 200 substeps in wind with a rudder demand on one aircraft."""
    rng = np.random.default_rng(11)
    n = 4
    yaw = rng.uniform(-3, 3, n)
    wind = rng.normal(0, 3, (n, 3)) * [1, 1, 0.1]
    roll, pitch, va_c = rng.uniform(-0.5, 0.5, n), rng.uniform(0.0, 0.15, n), np.full(n, 24.0)
    rudder_fraction = np.array([np.nan, 0.3, np.nan, np.nan])
    batch = SixDofBatch(n, yaw_rad=yaw, initial_wind_ned_mps=wind)
    x = tuple(batch.full_state()[:, :12].T.copy())
    integ: tuple = (np.zeros(n), np.zeros(n), np.zeros(n))
    finite = np.isfinite(rudder_fraction)
    override = (-np.clip(np.where(finite, rudder_fraction, 0.0), -1, 1)
                * batch.gains.rudder_limit_rad, finite.astype(float))
    gust = (np.zeros(n),) * 3
    w = tuple(wind.T)
    cmd = StabilisedCommand(roll, pitch, va_c, rudder_fraction)
    for _ in range(200):
        va, _, beta, _, _, _ = dynamics.air_data(x, w, gust, ARRAY_OPS)
        delta, integ = inner_loop_controls(x, (va, beta), (roll, pitch, va_c),
                                           batch._trim_delta, integ, batch.gains, 0.01,
                                           ARRAY_OPS, override)
        x = dynamics.rk4_fields(x, delta, w, gust, AF, ARRAY_OPS, 0.01)
        batch.step(cmd, wind, 0.01)
    np.testing.assert_allclose(batch.full_state()[:, :12], np.column_stack(x), rtol=1e-9,
                               atol=1e-9)
    np.testing.assert_allclose(batch.controls, np.column_stack(delta), rtol=1e-9, atol=1e-9)
