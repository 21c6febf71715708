"""Tests of the side-camera tracking law (seed 4.2-4.3.2) and its kinematics."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from guidance.target_tracking import (
    NuBound,
    NuRule,
    TrackingGains,
    TrackingLimits,
    TrackingState,
    TrackingStatus,
    nu_interval_radps,
    nu_limit_radps,
    predicted_range_cost_m2,
    range_acceleration_mps2,
    roll_bounds_rad,
    search_roll_rad,
    track_target,
    wind_from_turn,
    wind_from_velocity_triangle,
)
from guidance.tracking_design import minimum_standoff_m
from guidance.tracking_kinematics import (
    GRAVITY_MPS2,
    VelocityNE,
    WindNE,
    air_velocity_heading_rad,
    angle_of_attack_rad,
    bearing_rate_radps,
    line_of_sight_rate_radps,
    longitudinal_offset_rad,
    range_rate_mps,
    relative_state_from_positions,
)
from guidance.tracking_simulation import (
    ClosedLoopCase,
    conic_eccentricity,
    last_orbit_slice,
    simulate_tracking,
)
from vision.camera import CameraSpec, project_points_ned
from vision.frames import rotation_ned_from_body

SIDE_CAMERA = CameraSpec(azimuth_rad=0.5 * math.pi, depression_rad=math.radians(30.0))
SEED_WIND = WindNE.from_meteorological(5.0, 0.0)  # 5 m/s from the North
AIRSPEED = 13.0

angles = st.floats(-math.pi, math.pi)
bearings = st.floats(-1.2, 1.2)
ranges = st.floats(5.0, 2000.0)
wind_components = st.floats(-8.0, 8.0)


def _wide_limits(bearing_limit_rad: float) -> TrackingLimits:
    """Limits so generous that the roll never clips: the setting of Theorem 4.3.1."""
    return TrackingLimits(
        bearing_limit_rad=bearing_limit_rad,
        roll_limit_rad=math.radians(89.0),
        vertical_half_fov_rad=math.radians(89.0),
        depression_rad=0.0,
        altitude_m=50.0,
    )


# --- kinematics, eq 4.7-4.9 ---------------------------------------------------------------


@settings(max_examples=60, deadline=None, derandomize=True)
@given(rho=ranges, eta=bearings, psi=angles, psi_dot=st.floats(-0.5, 0.5),
       wn=wind_components, we=wind_components)
def test_range_and_bearing_rates_match_finite_differences_of_positions(
    rho: float, eta: float, psi: float, psi_dot: float, wn: float, we: float
) -> None:
    wind = WindNE(wn, we)
    los = psi + 0.5 * math.pi + eta
    north, east = -rho * math.cos(los), -rho * math.sin(los)
    dt = 1e-6

    def state_at(t: float) -> tuple[float, float]:
        n = north + t * (AIRSPEED * math.cos(psi) + wn)
        e = east + t * (AIRSPEED * math.sin(psi) + we)
        return relative_state_from_positions(n, e, psi + psi_dot * t, 0.0, 0.0)

    (r1, b1), (r0, b0) = state_at(dt), state_at(-dt)
    assert (r1 - r0) / (2 * dt) == pytest.approx(
        range_rate_mps(AIRSPEED, eta, psi, wind), abs=1e-5)
    assert math.remainder(b1 - b0, 2 * math.pi) / (2 * dt) == pytest.approx(
        bearing_rate_radps(rho, AIRSPEED, eta, psi, psi_dot, wind), abs=1e-5)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(rho=ranges, eta=st.floats(-0.5, 0.5), psi=angles)
def test_bearing_sign_is_positive_right_of_the_optical_axis_in_the_image(
    rho: float, eta: float, psi: float
) -> None:
    level_camera = dataclasses.replace(SIDE_CAMERA, depression_rad=0.0)
    los = psi + 0.5 * math.pi + eta
    target = np.array([[rho * math.cos(los), rho * math.sin(los), 0.0]])
    uv, depth = project_points_ned(level_camera, target, np.zeros(3), 0.0, 0.0, psi)
    cx, _ = level_camera.principal_point_px
    assert depth[0] > 0
    assert math.atan((uv[0, 0] - cx) / level_camera.focal_px) == pytest.approx(eta, abs=1e-9)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(rho=ranges, h=st.floats(10.0, 300.0), roll=st.floats(-0.6, 0.6), psi=angles)
def test_longitudinal_offset_eq_4_9_matches_the_camera_projection(
    rho: float, h: float, roll: float, psi: float
) -> None:
    # The target on the right-wing line (eta = 0), h below the aircraft.
    target = np.array([[rho * math.cos(psi + 0.5 * math.pi), rho * math.sin(psi + 0.5 * math.pi),
                        h]])
    uv, depth = project_points_ned(SIDE_CAMERA, target, np.zeros(3), roll, 0.0, psi)
    _, cy = SIDE_CAMERA.principal_point_px
    if depth[0] <= 0:
        return
    below_axis = math.atan((uv[0, 1] - cy) / SIDE_CAMERA.focal_px)
    assert below_axis == pytest.approx(
        longitudinal_offset_rad(h, rho, roll, SIDE_CAMERA.depression_rad), abs=1e-9)


# --- the law, eq 4.10-4.15 ------------------------------------------------------------------


@settings(max_examples=60, deadline=None, derandomize=True)
@given(rho=ranges, eta=bearings, psi=angles, wn=wind_components, we=wind_components,
       rule=st.sampled_from(list(NuRule)), bound=st.sampled_from(list(NuBound)))
def test_law_makes_bearing_obey_eq_4_15_within_the_nu_bound(
    rho: float, eta: float, psi: float, wn: float, we: float, rule: NuRule, bound: NuBound
) -> None:
    gains = TrackingGains(k1_per_s=2.0, theta=0.6, rule=rule, bound=bound)
    limits = _wide_limits(math.radians(40.0))
    state = TrackingState(rho, eta, psi, AIRSPEED, WindNE(wn, we))
    cmd = track_target(state, gains, limits)
    assert abs(cmd.nu_radps) <= nu_limit_radps(gains, limits, eta) + 1e-12
    eta_dot = bearing_rate_radps(rho, AIRSPEED, eta, psi, cmd.heading_rate_radps, state.wind)
    assert eta_dot == pytest.approx(-gains.k1_per_s * eta + cmd.nu_radps, abs=1e-9)
    if cmd.status is TrackingStatus.TRACKING:
        assert math.tan(cmd.setpoint.roll_rad) * GRAVITY_MPS2 / AIRSPEED == pytest.approx(
            cmd.heading_rate_radps, rel=1e-9, abs=1e-12)


@settings(max_examples=50, deadline=None, derandomize=True)
@given(rho=ranges, eta=bearings, psi=angles, wn=wind_components, we=wind_components,
       nu=st.floats(-0.5, 0.5))
def test_range_acceleration_eq_4_12_matches_differentiating_range_rate_along_the_flow(
    rho: float, eta: float, psi: float, wn: float, we: float, nu: float
) -> None:
    gains = TrackingGains(k1_per_s=3.0, theta=0.5)
    wind = WindNE(wn, we)
    state = TrackingState(rho, eta, psi, AIRSPEED, wind)
    psi_dot = line_of_sight_rate_radps(rho, AIRSPEED, eta, psi, wind) + 3.0 * eta - nu
    eta_dot = -3.0 * eta + nu
    dt = 1e-6

    def rho_dot_at(t: float) -> float:
        return range_rate_mps(AIRSPEED, eta + eta_dot * t, psi + psi_dot * t, wind)

    numeric = (rho_dot_at(dt) - rho_dot_at(-dt)) / (2 * dt)
    assert range_acceleration_mps2(state, gains, nu) == pytest.approx(numeric, abs=1e-5)


@settings(max_examples=50, deadline=None, derandomize=True)
@given(rho=ranges, eta=bearings, psi=angles, wn=wind_components, we=wind_components)
def test_continuous_nu_minimises_w2_dot_as_brute_force_does(
    rho: float, eta: float, psi: float, wn: float, we: float
) -> None:
    gains = TrackingGains(k1_per_s=3.0, theta=0.5, lambda_s=1.5, rule=NuRule.CONTINUOUS)
    limits = _wide_limits(math.radians(40.0))
    state = TrackingState(rho, eta, psi, AIRSPEED, WindNE(wn, we))
    chosen = track_target(state, gains, limits).nu_radps
    rho_dot = range_rate_mps(AIRSPEED, eta, psi, state.wind)

    def w2_dot(nu: float) -> float:
        return (rho + gains.lambda_s * rho_dot) * (
            rho_dot + gains.lambda_s * range_acceleration_mps2(state, gains, nu))

    low, high, _ = nu_interval_radps(state, gains, limits)
    assert -nu_limit_radps(gains, limits, eta) <= low <= high <= nu_limit_radps(gains, limits, eta)
    brute = min(w2_dot(float(nu)) for nu in np.linspace(low, high, 201))
    assert w2_dot(chosen) <= brute + 1e-9 * max(1.0, abs(brute))


@settings(max_examples=30, deadline=None, derandomize=True)
@given(rho=st.floats(20.0, 500.0), eta=bearings, psi=angles, wn=wind_components,
       we=wind_components)
def test_discrete_nu_minimises_predicted_range_as_brute_force_does(
    rho: float, eta: float, psi: float, wn: float, we: float
) -> None:
    gains = TrackingGains(k1_per_s=3.0, theta=0.5, rule=NuRule.DISCRETE, sample_period_s=0.2)
    limits = _wide_limits(math.radians(40.0))
    state = TrackingState(rho, eta, psi, AIRSPEED, WindNE(wn, we))
    chosen = track_target(state, gains, limits).nu_radps
    low, high, _ = nu_interval_radps(state, gains, limits)
    brute = min(predicted_range_cost_m2(state, gains, float(nu))
                for nu in np.linspace(low, high, 2001))
    assert predicted_range_cost_m2(state, gains, chosen) <= brute + 1e-9


def test_discrete_bearing_update_is_the_exact_zero_order_hold_of_eq_4_15() -> None:
    k1, nu, eta0, period = 3.0, 0.2, 0.3, 0.25
    fine = 20000
    eta = eta0
    h = period / fine
    for _ in range(fine):  # RK4 on eta_dot = -k1 eta + nu
        a = -k1 * eta + nu
        b = -k1 * (eta + 0.5 * h * a) + nu
        c = -k1 * (eta + 0.5 * h * b) + nu
        d = -k1 * (eta + h * c) + nu
        eta += h / 6 * (a + 2 * b + 2 * c + d)
    decay = math.exp(-k1 * period)
    assert eta == pytest.approx(decay * eta0 + (1 - decay) * nu / k1, abs=1e-12)
    # The seed's printed update, without 1/k1, misses it.
    assert abs(eta - (decay * eta0 + (1 - decay) * nu)) > 1e-2


# --- Theorem 4.3.1 in closed loop -------------------------------------------------------------


@settings(max_examples=25, deadline=None, derandomize=True)
@given(eta_bar_deg=st.floats(5.0, 40.0), start_fraction=st.floats(-1.0, 1.0),
       rho0=st.floats(60.0, 400.0), psi0=angles, wind_speed=st.floats(0.0, 7.0),
       wind_from=angles, bound=st.sampled_from(list(NuBound)),
       rule=st.sampled_from([NuRule.CONTINUOUS, NuRule.DISCRETE]))
def test_law_keeps_bearing_within_eta_bar_from_any_start_inside_it(
    eta_bar_deg: float, start_fraction: float, rho0: float, psi0: float, wind_speed: float,
    wind_from: float, bound: NuBound, rule: NuRule,
) -> None:
    eta_bar = math.radians(eta_bar_deg)
    case = ClosedLoopCase(
        gains=TrackingGains(k1_per_s=3.0, theta=0.5, bound=bound, rule=rule),
        limits=_wide_limits(eta_bar),
        airspeed_mps=AIRSPEED,
        wind=WindNE.from_meteorological(wind_speed, wind_from),
        start_range_m=rho0,
        start_bearing_rad=start_fraction * eta_bar,
        start_heading_rad=psi0,
        duration_s=12.0,
        roll_bandwidth_per_s=None,
        step_s=0.01,
    )
    result = simulate_tracking(case)
    assert result.lost_at_s is None
    assert result.roll_limited_steps == 0
    assert np.max(np.abs(result.bearing_rad)) <= eta_bar + 1e-3
    if bound is NuBound.BEARING:
        # W1 = eta^2 / 2 decreases along the sampled trajectory (up to the hold's O(dt^2)).
        magnitude = np.abs(result.bearing_rad)
        assert np.all(np.diff(magnitude) <= 1e-4)


def test_first_order_roll_keeps_bearing_within_eta_bar_up_to_the_roll_lag() -> None:
    eta_bar = math.radians(20.0)
    worst = 0.0
    for start in (-1.0, -0.5, 0.5, 1.0):
        case = ClosedLoopCase(
            gains=TrackingGains(k1_per_s=1.0, theta=0.5),
            limits=_wide_limits(eta_bar),
            airspeed_mps=AIRSPEED, wind=SEED_WIND, start_range_m=150.0,
            start_bearing_rad=start * eta_bar, start_heading_rad=1.0, duration_s=30.0,
            roll_bandwidth_per_s=20.0,
        )
        result = simulate_tracking(case)
        worst = max(worst, float(np.max(np.abs(result.bearing_rad))))
    assert worst <= eta_bar + math.radians(2.0)


# --- Theorem 4.3.3 and the seed's scenario ---------------------------------------------------


@pytest.mark.parametrize("wind_speed", [2.0, 5.0, 8.0])
def test_eta_zero_orbit_is_an_ellipse_of_eccentricity_vw_over_va(wind_speed: float) -> None:
    wind = WindNE.from_meteorological(wind_speed, 0.7)
    case = ClosedLoopCase(
        gains=TrackingGains(k1_per_s=3.0, theta=0.5, rule=NuRule.NONE),
        limits=_wide_limits(0.0), airspeed_mps=AIRSPEED, wind=wind, start_range_m=120.0,
        start_bearing_rad=0.0, start_heading_rad=0.3, duration_s=150.0,
        roll_bandwidth_per_s=None, step_s=0.01,
    )
    result = simulate_tracking(case)
    orbit = last_orbit_slice(result, 2)
    eccentricity = conic_eccentricity(result.north_m[orbit], result.east_m[orbit])
    assert eccentricity == pytest.approx(wind_speed / AIRSPEED, abs=0.03)
    # The invariant behind it: rho (Va + Vw cos(chi_w - psi)) is constant on the orbit.
    invariant = result.range_m * (
        AIRSPEED + wind_speed * np.cos(wind.to_direction_rad - result.heading_rad))
    assert np.ptp(invariant) / invariant[0] < 1e-3


def _seed_scenario(eta_bar_deg: float, roll_limit_deg: float) -> tuple[float, float, float]:
    """Va 13 m/s, k1 3, side camera 30 deg down, 5 m/s from the North, h 100 m.

    Returns (eccentricity of the last two orbits, max |eta|, max |varphi|)."""
    limits = TrackingLimits.from_camera(
        SIDE_CAMERA, math.radians(eta_bar_deg), math.radians(roll_limit_deg), 100.0)
    gains = TrackingGains(k1_per_s=3.0, theta=0.5)
    standoff = minimum_standoff_m(gains, limits, AIRSPEED, 5.0, steady_orbit_only=True)
    assert standoff is not None
    gains = dataclasses.replace(gains, standoff_m=1.2 * standoff)
    # Start on the settled eta = 0 ellipse through the standoff (at its far point).
    start = 1.2 * standoff * (AIRSPEED + 5.0) / (AIRSPEED - 5.0)
    result = simulate_tracking(ClosedLoopCase(
        gains, limits, AIRSPEED, SEED_WIND, start_range_m=start, start_bearing_rad=0.0,
        start_heading_rad=0.0, duration_s=240.0))
    assert result.lost_at_s is None
    orbit = last_orbit_slice(result, 2)
    eccentricity = conic_eccentricity(result.north_m[orbit], result.east_m[orbit])
    return (eccentricity, float(np.max(np.abs(result.bearing_rad))),
            float(np.max(np.abs(result.vertical_offset_rad))))


@pytest.mark.parametrize("roll_limit_deg", [20.0, 30.0])
def test_seed_scenario_eccentricity_and_view(roll_limit_deg: float) -> None:
    vfov_half = 0.5 * SIDE_CAMERA.vfov_rad
    ecc_0, eta_0, varphi_0 = _seed_scenario(0.0, roll_limit_deg)
    ecc_30, eta_30, varphi_30 = _seed_scenario(30.0, roll_limit_deg)
    print(f"phi_bar {roll_limit_deg}: eccentricity eta_bar=0 {ecc_0:.3f} (seed 0.42),"
          f" eta_bar=30 {ecc_30:.3f} (seed 0.33)")
    assert ecc_0 == pytest.approx(5.0 / AIRSPEED, abs=0.03)
    assert ecc_30 < ecc_0 - 0.02
    assert eta_0 <= math.radians(1.0)
    assert eta_30 <= math.radians(30.0)
    assert max(varphi_0, varphi_30) <= vfov_half + math.radians(0.5)
    if roll_limit_deg == 20.0:
        assert ecc_30 == pytest.approx(0.33, abs=0.05)


# --- bad input -------------------------------------------------------------------------------


def test_empty_vertical_band_gives_view_unreachable_with_a_finite_bounded_roll() -> None:
    limits = TrackingLimits(bearing_limit_rad=0.2, roll_limit_rad=math.radians(10.0),
                            vertical_half_fov_rad=math.radians(5.0),
                            depression_rad=math.radians(60.0), altitude_m=50.0)
    lower, upper = roll_bounds_rad(limits, 500.0)
    assert lower > upper
    cmd = track_target(TrackingState(500.0, 0.1, 0.0, AIRSPEED, SEED_WIND),
                       TrackingGains(), limits)
    assert cmd.status is TrackingStatus.VIEW_UNREACHABLE
    assert abs(cmd.setpoint.roll_rad) <= limits.roll_limit_rad


finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)


@settings(max_examples=100, deadline=None, derandomize=True)
@given(rho=finite, eta=finite, psi=finite, va=finite, wn=finite, we=finite, tn=finite,
       te=finite, k1=finite, theta=finite, eta_bar=finite, roll=finite, vfov=finite,
       dep=finite, h=finite, rule=st.sampled_from(list(NuRule)),
       bound=st.sampled_from(list(NuBound)))
def test_random_finite_inputs_are_refused_or_give_a_finite_command(
    rho: float, eta: float, psi: float, va: float, wn: float, we: float, tn: float, te: float,
    k1: float, theta: float, eta_bar: float, roll: float, vfov: float, dep: float, h: float,
    rule: NuRule, bound: NuBound,
) -> None:
    try:
        state = TrackingState(rho, eta, psi, va, WindNE(wn, we), VelocityNE(tn, te))
        gains = TrackingGains(k1_per_s=k1, theta=theta, rule=rule, bound=bound)
        limits = TrackingLimits(eta_bar, roll, vfov, dep, h)
    except ValueError as error:
        assert str(error)
        return
    cmd = track_target(state, gains, limits)
    values = (cmd.setpoint.roll_rad, cmd.heading_rate_radps, cmd.nu_radps)
    assert all(math.isfinite(v) for v in values)
    assert abs(cmd.setpoint.roll_rad) <= limits.roll_limit_rad + 1e-12


def test_non_finite_state_is_refused_with_a_named_error() -> None:
    with pytest.raises(ValueError, match="range_m"):
        TrackingState(math.nan, 0.0, 0.0, AIRSPEED)
    with pytest.raises(ValueError, match="bearing_rad"):
        TrackingState(100.0, 2.0, 0.0, AIRSPEED)
    with pytest.raises(ValueError, match="theta"):
        TrackingGains(theta=1.0)
    with pytest.raises(ValueError, match="azimuth"):
        TrackingLimits.from_camera(CameraSpec(), 0.1, 0.3, 50.0)
    with pytest.raises(ValueError, match="half horizontal field of view"):
        TrackingLimits.from_camera(SIDE_CAMERA, math.radians(40.0), 0.3, 50.0)


# --- fallback and wind estimation ------------------------------------------------------------


def test_search_roll_points_the_camera_at_the_loiter_centre() -> None:
    limits = TrackingLimits.from_camera(SIDE_CAMERA, 0.3, math.radians(35.0), 80.0)
    roll = search_roll_rad(AIRSPEED, limits)
    radius = AIRSPEED**2 / (GRAVITY_MPS2 * math.tan(roll))
    assert 0.0 < roll <= limits.roll_limit_rad
    assert longitudinal_offset_rad(80.0, radius, roll, limits.depression_rad) == pytest.approx(
        0.0, abs=1e-9)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(wn=wind_components, we=wind_components, psi=angles)
def test_wind_from_velocity_triangle_inverts_eq_4_1_4_2(wn: float, we: float, psi: float) -> None:
    vn = AIRSPEED * math.cos(psi) + wn
    ve = AIRSPEED * math.sin(psi) + we
    wind = wind_from_velocity_triangle(math.hypot(vn, ve), math.atan2(ve, vn), AIRSPEED, psi)
    assert (wind.north_mps, wind.east_mps) == pytest.approx((wn, we), abs=1e-9)


def test_wind_from_turn_recovers_wind_without_heading() -> None:
    rng = np.random.default_rng(7)
    headings = np.linspace(0.0, 1.5 * math.pi, 60)
    airspeed = 13.0 + rng.normal(0.0, 0.05, headings.size)
    truth = np.array([-4.0, 1.5])
    ground = np.column_stack([airspeed * np.cos(headings), airspeed * np.sin(headings)]) + truth
    exact = wind_from_turn(ground, airspeed)
    assert (exact.north_mps, exact.east_mps) == pytest.approx(tuple(truth), abs=1e-9)
    noisy = wind_from_turn(ground + rng.normal(0.0, 0.1, ground.shape), airspeed)
    assert math.hypot(noisy.north_mps - truth[0], noisy.east_mps - truth[1]) < 0.2
    with pytest.raises(ValueError, match="turn"):
        wind_from_turn(np.tile([[13.0, 0.0]], (10, 1)), np.full(10, 13.0))


@settings(max_examples=100, deadline=None)
@given(st.floats(-1.0, 1.0), st.floats(-0.4, 0.4), angles, st.floats(-0.1, 0.35))
def test_angle_of_attack_and_air_heading_invert_the_body_velocity(
        roll: float, pitch: float, yaw: float, alpha: float) -> None:
    """A no-sideslip velocity (cos a, 0, sin a) in body axes, taken to NED: its flight-path
    angle gives back alpha, and its horizontal direction is the air-velocity heading."""
    velocity = rotation_ned_from_body(roll, pitch, yaw) @ np.array(
        [math.cos(alpha), 0.0, math.sin(alpha)])
    gamma = -math.asin(float(velocity[2]))
    assert angle_of_attack_rad(roll, pitch, gamma) == pytest.approx(alpha, abs=1e-9)
    heading = air_velocity_heading_rad(roll, pitch, yaw, alpha)
    expected = math.atan2(float(velocity[1]), float(velocity[0]))
    assert math.remainder(heading - expected, 2.0 * math.pi) == pytest.approx(0.0, abs=1e-9)


def test_aerosonde_turn_trim_heading_trails_yaw_by_about_alpha_sin_phi() -> None:
    """The 6-DOF Aerosonde trimmed in a 200 m right turn at 18 m/s: the attitude alone gives
    its angle of attack, and its air velocity points outside the yaw by ~alpha sin(phi)."""
    from sitl.airframe import Airframe
    from sitl.trim import trim

    result = trim(Airframe.aerosonde(), 18.0, 0.0, 200.0)
    roll, pitch = float(result.state[6]), float(result.state[7])
    assert angle_of_attack_rad(roll, pitch, 0.0) == pytest.approx(result.alpha_rad, abs=1e-9)
    crab = air_velocity_heading_rad(roll, pitch, 0.0, result.alpha_rad)
    assert result.alpha_rad > math.radians(10.0)  # the Aerosonde is slow here
    assert crab < 0.0  # trails the yaw in a right turn: the camera's zero is not the heading's
    assert crab == pytest.approx(-result.alpha_rad * math.sin(roll), rel=0.1)


def test_angle_of_attack_is_refused_near_knife_edge() -> None:
    with pytest.raises(ValueError, match="no angle of attack"):
        angle_of_attack_rad(0.5 * math.pi, 0.0, 0.1)
    with pytest.raises(ValueError, match="roll_rad"):
        angle_of_attack_rad(math.nan, 0.0, 0.0)
