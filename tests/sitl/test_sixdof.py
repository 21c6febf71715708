"""Tests of SixDofBatch: trimmed start, inner loops, turns, batching, wind and gusts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl import dynamics
from sitl.aircraft import StabilisedCommand
from sitl.airframe import Airframe
from sitl.inner_loops import transfer_coefficients
from sitl.kinematic import GRAVITY_MPS2, KinematicBatch
from sitl.sixdof import SixDofBatch
from sitl.trim import trim
from sitl.wind import GustModel

AF = Airframe.aerosonde()
CALM = np.zeros((1, 3))


def _cmd(roll: float, pitch: float, airspeed: float, n: int = 1) -> StabilisedCommand:
    return StabilisedCommand(np.full(n, roll), np.full(n, pitch), np.full(n, airspeed))


def _circle_radius(points: np.ndarray) -> float:
    a = np.column_stack([2 * points[:, 0], 2 * points[:, 1], np.ones(len(points))])
    sol, *_ = np.linalg.lstsq(a, (points**2).sum(axis=1), rcond=None)
    return math.sqrt(sol[2] + sol[0] ** 2 + sol[1] ** 2)


def _turn(batch: SixDofBatch | KinematicBatch, cmd: StabilisedCommand) -> tuple[float, float]:
    """(fitted radius, mean roll) of 30 s of a steady turn after 10 s to settle."""
    for _ in range(200):
        batch.step(cmd, CALM, 0.05)
    pts, rolls = [], []
    for _ in range(600):
        batch.step(cmd, CALM, 0.05)
        pts.append((batch.state.north_m[0], batch.state.east_m[0]))
        rolls.append(batch.state.roll_rad[0])
    return _circle_radius(np.array(pts)), float(np.mean(rolls))


def test_trimmed_level_flight_holds_altitude_within_1m_for_60s() -> None:
    b = SixDofBatch(1, altitude_m=120.0, yaw_rad=0.7, airspeed_mps=25.0)
    cmd = _cmd(0.0, b.trim.state[7], 25.0)
    alts = []
    for _ in range(600):
        b.step(cmd, CALM, 0.1)
        alts.append(b.state.altitude_m[0])
    assert np.max(np.abs(np.array(alts) - 120.0)) < 1.0
    assert b.state.yaw_rad[0] == pytest.approx(0.7, abs=1e-3)
    assert b.state.groundspeed_mps[0] == pytest.approx(25.0 * math.cos(b.trim.gamma_rad),
                                                       rel=1e-3)


@pytest.mark.parametrize("target_deg", [30.0, -30.0])
def test_30deg_bank_settles_within_2s_with_under_10pct_overshoot(target_deg: float) -> None:
    b = SixDofBatch(1, airspeed_mps=25.0)
    target = math.radians(target_deg)
    cmd = _cmd(target, b.trim.state[7], 25.0)
    roll = []
    for _ in range(800):
        b.step(cmd, CALM, 0.01)
        roll.append(b.state.roll_rad[0] / target)  # normalised response
    r = np.array(roll)
    assert r.max() < 1.10
    assert np.all(np.abs(r[200:] - 1.0) < 0.05)  # within 5 % (1.5 deg) from t = 2 s on
    rise = (np.argmax(r > 0.9) - np.argmax(r > 0.1)) * 0.01
    assert 0.1 < rise < 0.5


@pytest.mark.parametrize("roll_deg", [20.0, 30.0, 45.0])
def test_steady_turn_radius_is_v2_over_g_tan_phi_and_kinematic_agrees(roll_deg: float) -> None:
    va = 25.0
    six = SixDofBatch(1, airspeed_mps=va)
    cmd = _cmd(math.radians(roll_deg), six.trim.state[7], va)
    r6, phi6 = _turn(six, cmd)
    rk, phik = _turn(KinematicBatch(1, airspeed_mps=va), cmd)
    assert phi6 == pytest.approx(math.radians(roll_deg), abs=math.radians(0.5))
    v6 = six.state.airspeed_mps[0]
    assert r6 == pytest.approx(v6**2 / (GRAVITY_MPS2 * math.tan(phi6)), rel=0.05)
    assert rk == pytest.approx(va**2 / (GRAVITY_MPS2 * math.tan(phik)), rel=0.05)
    assert r6 == pytest.approx(rk, rel=0.05)
    assert abs(six.state.beta_rad[0]) < 1e-3  # coordinated


def test_kinematic_roll_response_resembles_sixdof_roll_loop() -> None:
    target = math.radians(30.0)

    def rise_time(batch: SixDofBatch | KinematicBatch, pitch: float) -> float:
        r = []
        for _ in range(150):
            batch.step(_cmd(target, pitch, 25.0), CALM, 0.01)
            r.append(batch.state.roll_rad[0] / target)
        a = np.array(r)
        return float((np.argmax(a > 0.9) - np.argmax(a > 0.1)) * 0.01)

    six = SixDofBatch(1)
    assert rise_time(KinematicBatch(1), 0.0) == pytest.approx(rise_time(six, six.trim.state[7]),
                                                              abs=0.1)


def test_batch_of_n_equals_n_single_runs() -> None:
    rng = np.random.default_rng(21)
    n = 3
    yaw = rng.uniform(-3, 3, n)
    north, east = rng.normal(0, 50, n), rng.normal(0, 50, n)
    wind = rng.normal(0, 3, (n, 3)) * [1, 1, 0.1]
    roll, pitch, va = rng.uniform(-0.5, 0.5, n), rng.uniform(0.0, 0.15, n), rng.uniform(22, 28, n)
    batch = SixDofBatch(n, north_m=north, east_m=east, yaw_rad=yaw, initial_wind_ned_mps=wind)
    cmd = StabilisedCommand(roll, pitch, va)
    for _ in range(100):
        batch.step(cmd, wind, 0.05)
    for i in range(n):
        single = SixDofBatch(1, north_m=north[i], east_m=east[i], yaw_rad=yaw[i],
                             initial_wind_ned_mps=wind[i])
        cmd_i = StabilisedCommand(roll[i:i + 1], pitch[i:i + 1], va[i:i + 1])
        for _ in range(100):
            single.step(cmd_i, wind[i:i + 1], 0.05)
        np.testing.assert_allclose(single.full_state()[0], batch.full_state()[i], rtol=1e-9,
                                   atol=1e-7)


def test_result_does_not_depend_on_the_step_dt_given() -> None:
    a, b = SixDofBatch(1), SixDofBatch(1)
    cmd = _cmd(0.4, 0.1, 27.0)
    for _ in range(20):
        a.step(cmd, CALM, 0.1)
    for _ in range(200):
        b.step(cmd, CALM, 0.01)
    np.testing.assert_allclose(a.full_state(), b.full_state(), rtol=1e-9, atol=1e-9)


def test_airborne_start_in_steady_wind_keeps_airspeed_and_drifts_with_the_wind() -> None:
    wind = np.array([[4.0, -3.0, 0.0]])
    b = SixDofBatch(1, yaw_rad=0.3, initial_wind_ned_mps=wind)
    cmd = _cmd(0.0, b.trim.state[7], 25.0)
    for _ in range(100):
        b.step(cmd, wind, 0.1)
        assert b.state.airspeed_mps[0] == pytest.approx(25.0, abs=1e-6)
    air = b.state.velocity_ned_mps[0] - wind[0]
    assert float(np.linalg.norm(air)) == pytest.approx(25.0, rel=1e-6)
    assert b.state.altitude_m[0] == pytest.approx(100.0, abs=1.0)


def test_airspeed_loop_tracks_a_speed_change() -> None:
    b = SixDofBatch(1, airspeed_mps=25.0)
    for _ in range(300):
        b.step(_cmd(0.0, b.trim.state[7], 28.0), CALM, 0.1)
    assert b.state.airspeed_mps[0] == pytest.approx(28.0, abs=0.3)
    assert 0.0 <= b.state.throttle[0] <= 1.0


def test_transfer_coefficients_match_finite_difference_jacobian_at_trim() -> None:
    t = trim(AF, 25.0)
    tc = transfer_coefficients(AF, t)
    x0, d0 = t.state[None, :], t.delta[None, :]

    def partial(kind: str, col: int, row: int, h: float = 1e-6) -> float:
        xp, xm, dp, dm = x0.copy(), x0.copy(), d0.copy(), d0.copy()
        (xp if kind == "x" else dp)[0, col] += h
        (xm if kind == "x" else dm)[0, col] -= h
        fp = dynamics.derivative(xp, dp, np.zeros((1, 3)), AF)[0, row]
        fm = dynamics.derivative(xm, dm, np.zeros((1, 3)), AF)[0, row]
        return float((fp - fm) / (2 * h))

    assert -partial("x", 9, 9) == pytest.approx(tc.a_phi1, rel=1e-6)
    assert partial("d", 1, 9) == pytest.approx(tc.a_phi2, rel=1e-6)
    assert -partial("x", 10, 10) == pytest.approx(tc.a_theta1, rel=1e-6)
    assert partial("d", 0, 10) == pytest.approx(tc.a_theta3, rel=1e-6)
    assert partial("d", 3, 3) == pytest.approx(tc.a_v2, rel=1e-6)
    # d q_dot / d alpha at constant Va is -a_theta2.
    h, alpha = 1e-6, t.alpha_rad
    rows = []
    for a in (alpha + h, alpha - h):
        x = x0.copy()
        x[0, 3], x[0, 5] = 25.0 * math.cos(a), 25.0 * math.sin(a)
        rows.append(dynamics.derivative(x, d0, np.zeros((1, 3)), AF)[0, 10])
    assert -(rows[0] - rows[1]) / (2 * h) == pytest.approx(tc.a_theta2, rel=1e-6)


def test_gusts_perturb_the_flight_and_none_gusts_change_nothing() -> None:
    calm = SixDofBatch(1)
    none = SixDofBatch(1, gusts=GustModel.from_intensity("none", 1, 25.0))
    cmd1 = _cmd(0.0, calm.trim.state[7], 25.0)
    for _ in range(100):
        calm.step(cmd1, CALM, 0.1)
        none.step(cmd1, CALM, 0.1)
    np.testing.assert_array_equal(calm.full_state(), none.full_state())
    windy = SixDofBatch(2, gusts=GustModel.from_intensity("moderate", 2, 25.0, seed=3))
    for _ in range(40):
        windy.step(_cmd(0.0, calm.trim.state[7], 25.0, n=2), np.zeros((2, 3)), 0.1)
    s = windy.state
    assert np.all(np.isfinite(windy.full_state()))
    assert np.all(np.abs(s.altitude_m - 100.0) < 30.0)
    assert np.all(np.abs(s.airspeed_mps - 25.0) > 1e-3)
    assert np.all(np.abs(s.roll_rad) < math.radians(20.0))
    assert abs(s.roll_rad[0] - s.roll_rad[1]) > 1e-4  # each aircraft has its own gusts


def test_state_view_and_truth_columns_are_consistent() -> None:
    b = SixDofBatch(4, north_m=np.arange(4.0))
    full = b.full_state()
    assert full.shape == (4, len(b.state_names()))
    np.testing.assert_array_equal(b.state.north_m, full[:, 0])
    assert b.state_names()[:3] == ("north_m", "east_m", "down_m")


def test_bad_inputs_raise_value_errors_naming_them() -> None:
    b = SixDofBatch(2)
    good = _cmd(0.0, 0.05, 25.0, n=2)
    with pytest.raises(ValueError, match="wind_ned_mps"):
        b.step(good, np.zeros((1, 4)), 0.1)
    with pytest.raises(ValueError, match="airspeed_mps"):
        b.step(_cmd(0.0, 0.05, -3.0, n=2), np.zeros((2, 3)), 0.1)
    with pytest.raises(ValueError, match="dt_s"):
        b.step(good, np.zeros((2, 3)), math.inf)
    with pytest.raises(ValueError, match="n must"):
        SixDofBatch(0)
    with pytest.raises(ValueError, match="gusts"):
        SixDofBatch(2, gusts=GustModel.from_intensity("light", 3, 25.0))
    assert np.all(np.isfinite(b.full_state()))
