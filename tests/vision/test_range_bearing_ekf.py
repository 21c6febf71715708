"""Range/bearing EKF (seed eq 3.30-3.33 with the erratum; eq 4.7-4.8): model, Jacobians, filter."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vision.messages import GRAVITY_MPS2, BearingMeasurement, InertialSample
from vision.range_bearing_ekf import (
    NoiseModel,
    RangeBearingEkf,
    RelativeModel,
    discrete_transition,
    gate_threshold,
    state_derivative,
    state_jacobian,
)

rho_s = st.floats(5.0, 300.0)
eta_s = st.floats(-1.2, 1.2)
wind_s = st.floats(-8.0, 8.0)


def sample(
    va: float = 13.0, roll: float = 0.0, psi: float = 0.0, wn: float = 0.0, we: float = 0.0,
    t: float = 0.0,
) -> InertialSample:
    return InertialSample(t, va, roll, heading_rad=psi, wind_north_mps=wn, wind_east_mps=we)


@settings(max_examples=100, deadline=None)
@given(rho=rho_s, eta=eta_s, roll=st.floats(-0.6, 0.6), va=st.floats(8, 25))
def test_forward_model_is_seed_eq_3_4_and_3_5(rho: float, eta: float, roll: float,
                                              va: float) -> None:
    x = np.array([rho, eta])
    f = state_derivative(x, sample(va, roll), RelativeModel())
    assert f[0] == pytest.approx(-va * math.cos(eta))  # erratum of 3.30: not (V/rho) cos(eta)
    assert f[1] == pytest.approx(va / rho * math.sin(eta) - GRAVITY_MPS2 / va * math.tan(roll))
    a = state_jacobian(x, sample(va, roll), RelativeModel())
    seed_3_32 = [[0, va * math.sin(eta)], [-va / rho**2 * math.sin(eta), va / rho * math.cos(eta)]]
    np.testing.assert_allclose(a, seed_3_32, atol=1e-12)


@settings(max_examples=100, deadline=None)
@given(rho=rho_s, eta=eta_s, psi=st.floats(-3, 3), chi=st.floats(-3, 3), vw=st.floats(0, 8),
       rate=st.floats(-0.5, 0.5))
def test_side_camera_model_is_seed_eq_4_7_and_4_8_with_bearing_sign_flipped(
    rho: float, eta: float, psi: float, chi: float, vw: float, rate: float
) -> None:
    va = 13.0
    u = InertialSample(0.0, va, 0.0, heading_rad=psi, heading_rate_radps=rate,
                       wind_north_mps=vw * math.cos(chi), wind_east_mps=vw * math.sin(chi))
    f = state_derivative(np.array([rho, eta]), u, RelativeModel(camera_azimuth_rad=math.pi / 2))
    es = -eta  # the seed's chapter-4 bearing is positive toward the nose
    rho_dot_seed = -va * math.sin(es) - vw * math.sin(es + chi - psi)
    eta_dot_seed = rate - va / rho * math.cos(es) - vw / rho * math.cos(es + chi - psi)
    assert f[0] == pytest.approx(rho_dot_seed, abs=1e-9)
    assert -f[1] == pytest.approx(eta_dot_seed, abs=1e-9)


def test_model_matches_simulated_geometry_in_wind() -> None:
    """Integrate the true planar motion and compare (rho, eta) with the model's integration."""
    model = RelativeModel(camera_azimuth_rad=math.pi / 2)
    pos, psi, va, wind = np.array([0.0, 0.0]), 0.3, 13.0, np.array([-3.0, 2.0])
    obj = np.array([20.0, 60.0])
    rate = 0.12

    def truth(p: np.ndarray, h: float) -> np.ndarray:
        d = obj - p
        return np.array([np.hypot(*d), math.remainder(math.atan2(d[1], d[0]) - h - math.pi / 2,
                                                      2 * math.pi)])

    x = truth(pos, psi)
    dt = 1e-3
    for _ in range(3000):
        u = InertialSample(0.0, va, 0.0, heading_rad=psi, heading_rate_radps=rate,
                           wind_north_mps=wind[0], wind_east_mps=wind[1])
        k1 = state_derivative(x, u, model)
        x = x + dt * k1
        pos = pos + dt * (va * np.array([math.cos(psi), math.sin(psi)]) + wind)
        psi += rate * dt
    np.testing.assert_allclose(x, truth(pos, psi), atol=0.05)


@settings(max_examples=100, deadline=None)
@given(rho=rho_s, eta=eta_s, wn=wind_s, we=wind_s, psi=st.floats(-3, 3), side=st.booleans(),
       roll=st.floats(-0.5, 0.5))
def test_jacobians_match_finite_differences(rho: float, eta: float, wn: float, we: float,
                                            psi: float, side: bool, roll: float) -> None:
    model = RelativeModel(camera_azimuth_rad=math.pi / 2 if side else 0.0, n_objects=2,
                          object_radius_m=2.0)
    x = np.array([rho, eta, rho * 1.3 + 3.0, -eta / 2])
    u = sample(13.0, roll, psi, wn, we)
    h = 1e-6
    num = np.column_stack([
        (state_derivative(x + h * e, u, model) - state_derivative(x - h * e, u, model)) / (2 * h)
        for e in np.eye(4)
    ])
    np.testing.assert_allclose(state_jacobian(x, u, model), num, rtol=1e-5, atol=1e-7)
    dt = 0.12
    _, f = discrete_transition(x, u, dt, model)
    num_f = np.column_stack([
        (discrete_transition(x + h * e, u, dt, model)[0]
         - discrete_transition(x - h * e, u, dt, model)[0]) / (2 * h)
        for e in np.eye(4)
    ])
    np.testing.assert_allclose(f, num_f, rtol=1e-5, atol=1e-7)
    ekf = RangeBearingEkf(model)
    z = BearingMeasurement(0.0, eta, 0.01, bearing_rate_radps=0.0, size_rad=0.05,
                           object_index=1)
    _, hm, _, _hx = ekf.measurement_model(x, z, u)
    num_h = np.column_stack([
        (ekf.measurement_model(x + h * e, z, u)[3] - ekf.measurement_model(x - h * e, z, u)[3])
        / (2 * h)
        for e in np.eye(4)
    ])
    np.testing.assert_allclose(hm, num_h, rtol=1e-5, atol=1e-7)
    for sign in (-1, 1):
        edge = BearingMeasurement(0.0, eta, 0.01, bearing_rate_radps=0.0, object_index=1,
                                  edge_sign=sign)
        _, hm, _, hx = ekf.measurement_model(x, edge, u)
        assert hx[1] == pytest.approx(x[3] + sign * math.asin(2.0 / x[2]))
        num_h = np.column_stack([
            (ekf.measurement_model(x + h * e, edge, u)[3]
             - ekf.measurement_model(x - h * e, edge, u)[3]) / (2 * h)
            for e in np.eye(4)
        ])
        np.testing.assert_allclose(hm, num_h, rtol=1e-5, atol=1e-7)


@settings(max_examples=100, deadline=None)
@given(rho=st.floats(6.0, 600.0), height=st.floats(2.0, 150.0), radius=st.none() | st.floats(
    0.5, 5.0))
def test_the_foot_row_is_the_depression_of_the_base_s_nearest_point(
        rho: float, height: float, radius: float | None) -> None:
    # The foot of a cylinder standing on flat ground, rho - R away, is seen atan(H / (rho -
    # R)) below the horizontal; its row's slope in range matches finite differences.
    ekf = RangeBearingEkf(RelativeModel(object_radius_m=radius))
    z = BearingMeasurement(0.0, 0.1, 0.01, base_depression_rad=0.2, camera_height_m=height)
    x = np.array([rho, 0.1])
    _, hm, _, hx = ekf.measurement_model(x, z, sample())
    near = rho - (radius or 0.0)
    assert hx[-1] == pytest.approx(math.atan2(height, near), rel=1e-12)
    h = 1e-4 * rho
    step = np.array([h, 0.0])
    num = (ekf.measurement_model(x + step, z, sample())[3][-1]
           - ekf.measurement_model(x - step, z, sample())[3][-1]) / (2 * h)
    assert hm[-1, 0] == pytest.approx(num, rel=1e-5)
    assert hm[-1, 1] == 0.0


def test_a_filter_started_on_a_foot_takes_its_range_from_the_depression_not_the_width() -> None:
    # Two posts in one patch: the width is both posts' (a range 60 % of the truth), the
    # lowest point the nearer one's foot. The start and every update follow the foot.
    radius, height, truth = 5.0, 40.0, 270.0
    dep = math.atan2(height, truth - radius)
    union = 2 * math.asin(radius / truth) * 1.7
    ekf = RangeBearingEkf(RelativeModel(object_radius_m=radius))
    z = BearingMeasurement(0.0, 0.0, 0.002, size_rad=union, size_std_rad=0.003,
                           base_depression_rad=dep, base_depression_std_rad=0.002,
                           camera_height_m=height)
    x, p = ekf.initial_state([z])
    assert x[0] == pytest.approx(truth, rel=1e-9)
    d_rho = height / math.sin(dep) ** 2
    assert p[0, 0] == pytest.approx((d_rho * 0.002) ** 2 + 1.0, rel=1e-9)
    sized = RangeBearingEkf(RelativeModel(object_radius_m=radius)).initial_state(
        [BearingMeasurement(0.0, 0.0, 0.002, size_rad=union)])[0]
    assert sized[0] < 0.65 * truth


def test_a_foot_at_or_inside_the_base_is_not_fused() -> None:
    ekf = RangeBearingEkf(RelativeModel(object_radius_m=5.0))
    z = BearingMeasurement(0.0, 0.0, 0.01, base_depression_rad=1.2, camera_height_m=40.0)
    _, hm, _, _ = ekf.measurement_model(np.array([4.0, 0.0]), z, sample())
    assert hm.shape[0] == 1  # the bearing row only
    (rho, _), _, accepted, _ = ekf.update_flat((4.0, 0.0), (1.0, 0.0, 0.0, 1e-4), z, sample())
    assert accepted and rho == pytest.approx(4.0)


def test_an_edge_bearing_places_the_centre_half_the_subtended_angle_beyond_it() -> None:
    # A post whose left side is cut by the border: its right edge, seen at 0.2 rad, with the
    # range known to 1 m, puts the centre at 0.2 - asin(R / rho), and fusing it moves the
    # range along the tangent's sensitivity, never below the radius.
    ekf = RangeBearingEkf(RelativeModel(object_radius_m=5.0))
    rho = 20.0
    x, p = np.array([rho, 0.0]), np.diag([1.0, 0.1**2])
    z = BearingMeasurement(0.0, 0.2, 1e-4, edge_sign=1)
    result = ekf.update(x, p, z, sample())
    assert result.accepted
    assert result.x[1] + math.asin(5.0 / result.x[0]) == pytest.approx(0.2, abs=1e-3)
    assert result.x[1] < 0.2 - math.asin(5.0 / 21.0)
    inside = ekf.update(np.array([4.0, 0.0]), p, z, sample())
    assert not inside.accepted and inside.mahalanobis_sq == math.inf
    unknown = RangeBearingEkf(RelativeModel())
    assert not unknown.update(x, p, z, sample()).accepted
    with pytest.raises(ValueError, match="edge bearing cannot start"):
        ekf.initial_state([z])


def fly_past_obstacle(
    ekf: RangeBearingEkf, rate: bool, size: bool, seed: int = 1, steps: int = 150
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Straight flight past an obstacle 6 m right of track, 30 Hz bearings with noise."""
    rng = np.random.default_rng(seed)
    dt, va = 1 / 30, 13.0
    obj = np.array([80.0, 6.0])
    pos = np.array([0.0, 0.0])

    def truth(p: np.ndarray) -> np.ndarray:
        d = obj - p
        return np.array([np.hypot(*d), math.atan2(d[1], d[0])])

    u = sample(va)
    tr = truth(pos)
    m0 = BearingMeasurement(0.0, tr[1] + rng.normal(0, 0.002), 0.002,
                            size_rad=2 * math.asin(2 / tr[0]) if size else None)
    x, p = ekf.initial_state([m0])
    prev = tr[1]
    for _ in range(steps):
        x, p = ekf.predict(x, p, u, dt)
        pos = pos + dt * va * np.array([1.0, 0.0])
        tr = truth(pos)
        z = BearingMeasurement(
            0.0, tr[1] + rng.normal(0, 0.002), 0.002,
            bearing_rate_radps=(tr[1] - prev) / dt + rng.normal(0, 0.01) if rate else None,
            bearing_rate_std_radps=0.01,
            size_rad=2 * math.asin(2 / tr[0]) + rng.normal(0, 0.0015) if size else None,
            size_std_rad=0.0015,
        )
        prev = tr[1]
        res = ekf.update(x, p, z, u)
        x, p = res.x, res.P
    return x, p, truth(pos)


@pytest.mark.parametrize(("rate", "size"), [(True, False), (False, True), (True, True)])
def test_ekf_converges_on_range_and_bearing_during_approach(rate: bool, size: bool) -> None:
    ekf = RangeBearingEkf(RelativeModel(object_radius_m=2.0), NoiseModel(initial_range_m=50.0))
    x, p, truth = fly_past_obstacle(ekf, rate, size)
    assert abs(x[0] - truth[0]) < 3.0
    assert abs(x[1] - truth[1]) < 0.01
    assert abs(x[0] - truth[0]) < 4 * math.sqrt(p[0, 0])
    assert p[0, 0] < 40.0**2 / 10


def test_outlier_bearing_is_gated_and_leaves_the_state_unchanged() -> None:
    ekf = RangeBearingEkf()
    x = np.array([50.0, 0.1])
    p = np.diag([25.0, 1e-4])
    u = sample()
    good = ekf.update(x, p, BearingMeasurement(0.0, 0.105, 0.003), u)
    assert good.accepted and good.x[1] != x[1]
    bad = ekf.update(x, p, BearingMeasurement(0.0, 0.3, 0.003), u)
    assert not bad.accepted and bad.mahalanobis_sq > 9.0
    assert bad.x is x and bad.P is p


def test_two_obstacle_filter_updates_only_the_measured_object_when_uncorrelated() -> None:
    ekf = RangeBearingEkf(RelativeModel(n_objects=2))
    x0, p0 = ekf.initial_state([BearingMeasurement(0.0, -0.2, 0.003, object_index=0),
                                BearingMeasurement(0.0, 0.25, 0.003, object_index=1)])
    res = ekf.update(x0, p0, BearingMeasurement(0.0, 0.252, 0.003, object_index=1), sample())
    assert res.accepted
    np.testing.assert_allclose(res.x[:2], x0[:2], atol=1e-12)
    assert res.x[3] != x0[3]
    x, p = ekf.predict(res.x, res.P, sample(roll=0.2), 0.5)
    assert np.all(np.isfinite(x)) and np.all(np.linalg.eigvalsh(p) > 0)


def test_bearing_residual_wraps_across_pi() -> None:
    ekf = RangeBearingEkf(RelativeModel(camera_azimuth_rad=math.pi / 2))
    x = np.array([40.0, math.pi - 0.01])
    y, *_ = ekf.measurement_model(x, BearingMeasurement(0.0, -math.pi + 0.01, 0.01), sample())
    assert y[0] == pytest.approx(0.02)


def test_predict_raises_when_range_collapses() -> None:
    ekf = RangeBearingEkf()
    with pytest.raises(ValueError, match="range"):
        ekf.predict(np.array([2.0, 0.0]), np.eye(2), sample(), 1.0)
    with pytest.raises(ValueError, match="dt"):
        ekf.predict(np.array([50.0, 0.0]), np.eye(2), sample(), -0.1)


@pytest.mark.parametrize(
    "make",
    [
        lambda: InertialSample(0.0, float("nan"), 0.0),
        lambda: InertialSample(0.0, 13.0, float("nan")),
        lambda: InertialSample(float("inf"), 13.0, 0.0),
        lambda: InertialSample(0.0, -1.0, 0.0),
        lambda: BearingMeasurement(0.0, float("nan"), 0.01),
        lambda: BearingMeasurement(0.0, 0.1, 0.0),
        lambda: BearingMeasurement(0.0, 0.1, 0.01, size_rad=-0.1),
        lambda: BearingMeasurement(0.0, 0.1, 0.01, edge_sign=2),
        lambda: BearingMeasurement(0.0, 0.1, 0.01, size_rad=0.1, edge_sign=-1),
        lambda: BearingMeasurement(0.0, 0.1, 0.01, base_depression_rad=0.1),
        lambda: BearingMeasurement(0.0, 0.1, 0.01, base_depression_rad=-0.1,
                                   camera_height_m=40.0),
        lambda: BearingMeasurement(0.0, 0.1, 0.01, base_depression_rad=math.nan,
                                   camera_height_m=40.0),
        lambda: BearingMeasurement(0.0, 0.1, 0.01, base_depression_rad=0.1,
                                   base_depression_std_rad=0.0, camera_height_m=40.0),
    ],
)
def test_nan_or_invalid_messages_raise_value_error(make) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ValueError):
        make()


def test_side_camera_target_filter_converges_while_orbiting_in_wind() -> None:
    """Chapter 4: camera out of the right wing, 5 m/s wind from the north, orbiting a target."""
    rng = np.random.default_rng(4)
    model = RelativeModel(camera_azimuth_rad=math.pi / 2)
    ekf = RangeBearingEkf(model, NoiseModel(initial_range_m=60.0, initial_range_std_m=30.0))
    wind = np.array([-5.0, 0.0])  # from the north = blowing to the south
    va, dt, rate = 13.0, 1 / 30, 13.0 / 80.0
    pos, psi = np.array([0.0, -80.0]), 0.0
    target = np.array([0.0, 0.0])

    def truth(p: np.ndarray, h: float) -> np.ndarray:
        d = target - p
        return np.array([np.hypot(*d),
                         math.remainder(math.atan2(d[1], d[0]) - h - math.pi / 2, 2 * math.pi)])

    def inertial(h: float) -> InertialSample:
        return InertialSample(0.0, va, 0.0, heading_rad=h, heading_rate_radps=rate,
                              wind_north_mps=wind[0], wind_east_mps=wind[1])

    tr = truth(pos, psi)
    x, p = ekf.initial_state([BearingMeasurement(0.0, tr[1], 0.003)])
    prev = tr[1]
    errors = []
    for k in range(900):
        x, p = ekf.predict(x, p, inertial(psi), dt)
        pos = pos + dt * (va * np.array([math.cos(psi), math.sin(psi)]) + wind)
        psi += rate * dt
        tr = truth(pos, psi)
        z = BearingMeasurement(0.0, tr[1] + rng.normal(0, 0.002), 0.002,
                               bearing_rate_radps=(tr[1] - prev) / dt + rng.normal(0, 0.02),
                               bearing_rate_std_radps=0.03)
        prev = tr[1]
        res = ekf.update(x, p, z, inertial(psi))
        x, p = res.x, res.P
        if k > 600:
            errors.append(abs(x[0] - tr[0]))
    assert max(errors) < 0.1 * tr[0]
    assert abs(x[1] - tr[1]) < 0.01


def _close_at_scale(fast: np.ndarray, ref: np.ndarray, tol: float = 1e-12) -> None:
    """Equal to `tol` relative to the array's largest entry (a covariance mixes m^2 and
    rad^2 entries: an absolute tolerance would be meaningless for one or the other)."""
    scale = max(float(np.max(np.abs(ref))), 1e-300)
    np.testing.assert_allclose(fast, ref, rtol=0.0, atol=tol * scale)


covariance_s = st.tuples(st.floats(0.5, 40.0), st.floats(1e-3, 0.2), st.floats(-0.9, 0.9))


def _covariance(params: tuple[float, float, float]) -> np.ndarray:
    range_std, bearing_std, corr = params
    off = corr * range_std * bearing_std
    return np.array([[range_std**2, off], [off, bearing_std**2]])


@settings(max_examples=100, deadline=None)
@given(rho=st.floats(10.0, 300.0), eta=eta_s, cov=covariance_s, wn=wind_s, we=wind_s,
       psi=st.floats(-3, 3), roll=st.floats(-0.6, 0.6), rate=st.none() | st.floats(-0.5, 0.5),
       side=st.booleans(), dt=st.floats(1e-3, 0.2))
def test_closed_form_prediction_equals_filterpy(
    rho: float, eta: float, cov: tuple[float, float, float], wn: float, we: float, psi: float,
    roll: float, rate: float | None, side: bool, dt: float,
) -> None:
    model = RelativeModel(camera_azimuth_rad=math.pi / 2 if side else 0.0, object_radius_m=2.0)
    fast, ref = RangeBearingEkf(model), RangeBearingEkf(model, use_filterpy=True)
    u = InertialSample(0.0, 13.0, roll, heading_rad=psi, heading_rate_radps=rate,
                       wind_north_mps=wn, wind_east_mps=we)
    x, p = np.array([rho, eta]), _covariance(cov)
    xf, pf = fast.predict(x, p, u, dt)
    xr, pr = ref.predict(x, p, u, dt)
    _close_at_scale(xf, xr)
    _close_at_scale(pf, pr)


@settings(max_examples=100, deadline=None)
@given(rho=st.floats(10.0, 300.0), eta=eta_s, cov=covariance_s, wn=wind_s, we=wind_s,
       psi=st.floats(-3, 3), side=st.booleans(), bearing_error=st.floats(-0.3, 0.3),
       rate=st.none() | st.floats(-0.5, 0.5), size=st.none() | st.floats(0.005, 0.3),
       stds=st.tuples(st.floats(1e-3, 0.05), st.floats(1e-3, 0.1), st.floats(1e-3, 0.02)),
       edge=st.sampled_from((-1, 0, 1)),
       foot=st.none() | st.tuples(st.floats(0.01, 1.4), st.floats(1e-3, 0.02),
                                  st.floats(2.0, 120.0)))
def test_closed_form_update_equals_filterpy(
    rho: float, eta: float, cov: tuple[float, float, float], wn: float, we: float, psi: float,
    side: bool, bearing_error: float, rate: float | None, size: float | None,
    stds: tuple[float, float, float], edge: int, foot: tuple[float, float, float] | None,
) -> None:
    model = RelativeModel(camera_azimuth_rad=math.pi / 2 if side else 0.0, object_radius_m=2.0)
    fast, ref = RangeBearingEkf(model), RangeBearingEkf(model, use_filterpy=True)
    u = InertialSample(0.0, 13.0, 0.1, heading_rad=psi, wind_north_mps=wn, wind_east_mps=we)
    z = BearingMeasurement(0.0, math.remainder(eta + bearing_error, 2 * math.pi), stds[0],
                           bearing_rate_radps=rate, bearing_rate_std_radps=stds[1],
                           size_rad=None if edge else size, size_std_rad=stds[2],
                           edge_sign=edge,
                           base_depression_rad=None if foot is None else foot[0],
                           base_depression_std_rad=0.005 if foot is None else foot[1],
                           camera_height_m=1.0 if foot is None else foot[2])
    x, p = np.array([rho, eta]), _covariance(cov)
    rf, rr = fast.update(x, p, z, u), ref.update(x, p, z, u)
    assert rf.mahalanobis_sq == pytest.approx(rr.mahalanobis_sq, rel=1e-9)
    assert rf.accepted == rr.accepted
    # The closed form and filterpy's Joseph form round differently, and the gap grows with
    # the innovation covariance's condition number (correlations to 0.9 here): hypothesis
    # found 1.04e-12 of the largest entry, so 1e-10 still catches any algebraic slip.
    _close_at_scale(rf.x, rr.x, tol=1e-10)
    _close_at_scale(rf.P, rr.P, tol=1e-10)


@given(st.floats(0.0, 1.0), st.integers(1, 6))
def test_the_gate_threshold_is_scipys_chi_square_quantile_to_the_bit(
        probability: float, dof: int) -> None:
    from scipy.stats import chi2

    assert gate_threshold(probability, dof) == float(chi2.ppf(probability, dof))


@pytest.mark.parametrize(("probability", "dof"), [(-0.1, 2), (1.5, 2), (math.nan, 2), (0.9, 0)])
def test_a_gate_threshold_out_of_its_domain_is_refused(probability: float, dof: int) -> None:
    with pytest.raises(ValueError, match="gate_threshold"):
        gate_threshold(probability, dof)
