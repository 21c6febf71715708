"""Tests of the kinematic model (seed eq 4.1-4.5 + pitch channel)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sitl.aircraft import StabilisedCommand
from sitl.kinematic import GRAVITY_MPS2, KinematicBatch, KinematicParams


def _command(n: int, roll: float, pitch: float = 0.0, airspeed: float = 20.0) -> StabilisedCommand:
    return StabilisedCommand(
        roll_rad=np.full(n, roll), pitch_rad=np.full(n, pitch), airspeed_mps=np.full(n, airspeed)
    )


def _fly(batch: KinematicBatch, command: StabilisedCommand, wind: np.ndarray, seconds: float,
         dt: float = 0.05) -> None:
    for _ in range(round(seconds / dt)):
        batch.step(command, wind, dt)


@pytest.mark.parametrize("roll_deg", [10.0, 30.0, 45.0])
def test_steady_turn_radius_matches_coordinated_turn(roll_deg: float) -> None:
    va = 20.0
    batch = KinematicBatch(1, airspeed_mps=va)
    cmd = _command(1, math.radians(roll_deg), airspeed=va)
    _fly(batch, cmd, np.zeros((1, 3)), 10.0)
    track = []
    for _ in range(400):
        batch.step(cmd, np.zeros((1, 3)), 0.05)
        track.append((batch.state.north_m[0], batch.state.east_m[0]))
    pts = np.array(track)
    # Least-squares circle fit: x^2 + y^2 = 2 a x + 2 b y + c.
    a_mat = np.column_stack([2 * pts[:, 0], 2 * pts[:, 1], np.ones(len(pts))])
    sol, *_ = np.linalg.lstsq(a_mat, (pts**2).sum(axis=1), rcond=None)
    radius = math.sqrt(sol[2] + sol[0] ** 2 + sol[1] ** 2)
    expected = va**2 / (GRAVITY_MPS2 * math.tan(math.radians(roll_deg)))
    assert radius == pytest.approx(expected, rel=0.01)


def test_roll_follows_first_order_lag() -> None:
    params = KinematicParams(alpha_phi_per_s=3.0)
    batch = KinematicBatch(1, params=params)
    cmd = _command(1, math.radians(30.0), airspeed=25.0)
    for k in range(1, 41):
        batch.step(cmd, np.zeros((1, 3)), 0.05)
        expected = math.radians(30.0) * (1.0 - math.exp(-3.0 * 0.05 * k))
        assert batch.state.roll_rad[0] == pytest.approx(expected, abs=1e-7)


def test_climb_rate_is_airspeed_times_sine_pitch_and_airspeed_conserved() -> None:
    batch = KinematicBatch(1, airspeed_mps=20.0)
    cmd = _command(1, 0.0, pitch=math.radians(10.0), airspeed=20.0)
    _fly(batch, cmd, np.zeros((1, 3)), 8.0)
    s = batch.state
    assert s.climb_rate_mps[0] == pytest.approx(20.0 * math.sin(s.pitch_rad[0]), rel=1e-9)
    assert float(np.linalg.norm(s.velocity_ned_mps[0])) == pytest.approx(20.0, rel=1e-9)
    assert s.pitch_rad[0] == pytest.approx(math.radians(10.0), abs=1e-4)


def test_steady_wind_drifts_the_aircraft_by_wind_times_time() -> None:
    wind = np.array([[3.0, -2.0, 0.0]])
    calm = KinematicBatch(1, airspeed_mps=20.0)
    windy = KinematicBatch(1, airspeed_mps=20.0)
    cmd = _command(1, math.radians(20.0), airspeed=20.0)
    _fly(calm, cmd, np.zeros((1, 3)), 30.0)
    _fly(windy, cmd, wind, 30.0)
    drift = np.array([windy.state.north_m[0] - calm.state.north_m[0],
                      windy.state.east_m[0] - calm.state.east_m[0]])
    np.testing.assert_allclose(drift, wind[0, :2] * 30.0, atol=1e-6)
    np.testing.assert_allclose(windy.state.velocity_ned_mps - calm.state.velocity_ned_mps, wind,
                               atol=1e-9)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_batch_of_n_equals_n_single_runs(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = 5
    yaw = rng.uniform(-math.pi, math.pi, n)
    va0 = rng.uniform(15.0, 30.0, n)
    roll = rng.uniform(-0.6, 0.6, n)
    pitch = rng.uniform(-0.2, 0.2, n)
    va_c = rng.uniform(15.0, 30.0, n)
    wind = rng.normal(0.0, 3.0, (n, 3))
    batch = KinematicBatch(n, yaw_rad=yaw, airspeed_mps=va0)
    cmd = StabilisedCommand(roll_rad=roll, pitch_rad=pitch, airspeed_mps=va_c)
    for _ in range(20):
        batch.step(cmd, wind, 0.1)
    for i in range(n):
        single = KinematicBatch(1, yaw_rad=yaw[i], airspeed_mps=va0[i])
        cmd_i = StabilisedCommand(roll_rad=roll[i:i + 1], pitch_rad=pitch[i:i + 1],
                                  airspeed_mps=va_c[i:i + 1])
        for _ in range(20):
            single.step(cmd_i, wind[i:i + 1], 0.1)
        np.testing.assert_allclose(single.full_state()[0], batch.full_state()[i], rtol=1e-12,
                                   atol=1e-9)


def test_commands_are_limited() -> None:
    params = KinematicParams()
    batch = KinematicBatch(1, params=params)
    _fly(batch, _command(1, 2.0, pitch=1.0, airspeed=99.0), np.zeros((1, 3)), 20.0)
    s = batch.state
    assert s.roll_rad[0] == pytest.approx(params.roll_limit_rad, abs=1e-6)
    assert s.pitch_rad[0] == pytest.approx(params.pitch_limit_rad, abs=1e-6)
    assert s.airspeed_mps[0] == pytest.approx(params.airspeed_max_mps, rel=1e-3)


def test_substepping_makes_result_independent_of_dt() -> None:
    coarse, fine = KinematicBatch(1), KinematicBatch(1)
    cmd = _command(1, 0.5, airspeed=22.0)
    _fly(coarse, cmd, np.zeros((1, 3)), 5.0, dt=0.5)
    _fly(fine, cmd, np.zeros((1, 3)), 5.0, dt=0.01)
    np.testing.assert_allclose(coarse.full_state(), fine.full_state(), atol=1e-9)


def test_bad_inputs_raise_value_errors_naming_them() -> None:
    batch = KinematicBatch(2)
    good = _command(2, 0.1)
    with pytest.raises(ValueError, match="dt_s"):
        batch.step(good, np.zeros((2, 3)), 0.0)
    with pytest.raises(ValueError, match="wind_ned_mps"):
        batch.step(good, np.zeros((3, 3)), 0.1)
    with pytest.raises(ValueError, match="roll_rad"):
        batch.step(StabilisedCommand(np.array([np.nan, 0.0]), np.zeros(2), np.full(2, 20.0)),
                   np.zeros((2, 3)), 0.1)
    with pytest.raises(ValueError, match="airspeed_mps"):
        KinematicBatch(1, airspeed_mps=0.0)
    with pytest.raises(ValueError, match="alpha_phi"):
        KinematicParams(alpha_phi_per_s=-1.0)
    assert np.all(np.isfinite(batch.full_state()))


def test_state_names_match_full_state_columns() -> None:
    batch = KinematicBatch(3)
    assert batch.full_state().shape == (3, len(batch.state_names()))
