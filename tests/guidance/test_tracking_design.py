"""Tests of the tracking design checker (Theorems 4.3.2, 4.3.3) against closed-loop worst cases."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from guidance.target_tracking import TrackingGains, TrackingLimits
from guidance.tracking_design import (
    TrackingDesign,
    check_tracking_design,
    circular_orbit_possible,
    max_target_speed_mps,
    minimum_standoff_m,
    seed_fit_max_gain_per_s,
    seed_fit_min_initial_range_m,
)
from guidance.tracking_kinematics import VelocityNE, WindNE, range_rate_mps
from guidance.tracking_simulation import ClosedLoopCase, simulate_tracking

AIRSPEED = 13.0


def _fig_4_3_limits(altitude_m: float, bearing_limit_deg: float = 40.0) -> TrackingLimits:
    """Seed 4.3.3 worst-case set-up: eta_bar = eta_bar_e = 40 deg, alpha_e = 30, phi_bar = 30."""
    return TrackingLimits(
        bearing_limit_rad=math.radians(bearing_limit_deg),
        roll_limit_rad=math.radians(30.0),
        vertical_half_fov_rad=math.radians(40.0),
        depression_rad=math.radians(30.0),
        altitude_m=altitude_m,
    )


# --- Theorem 4.3.3 ---------------------------------------------------------------------------


@settings(max_examples=100, deadline=None, derandomize=True)
@given(ratio=st.floats(0.0, 0.99), eta_bar=st.floats(0.0, 1.5))
def test_circular_orbit_condition_matches_brute_force_maximum_of_theorem_4_3_3(
    ratio: float, eta_bar: float
) -> None:
    psi = np.linspace(0.0, 2.0 * math.pi, 200001)
    brute = float(np.max(np.abs(ratio * np.sin(psi) / (1.0 + ratio * np.cos(psi)))))
    closed = ratio / math.sqrt(1.0 - ratio**2)
    assert brute == pytest.approx(closed, rel=1e-6, abs=1e-9)
    if abs(math.tan(eta_bar) - closed) > 1e-6:
        assert circular_orbit_possible(AIRSPEED, ratio * AIRSPEED, eta_bar) == (
            math.tan(eta_bar) >= closed)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(ratio=st.floats(0.0, 0.95), gamma=st.floats(-math.pi, math.pi))
def test_theorem_4_3_3_bearing_profile_holds_the_range_constant(ratio: float, gamma: float) -> None:
    # House sign: rho_dot = 0 when tan(eta) = eps sin(gamma) / (1 + eps cos(gamma)),
    # gamma = chi_w - psi (the seed's profile with eta_seed = -eta).
    eta = math.atan2(ratio * math.sin(gamma), 1.0 + ratio * math.cos(gamma))
    wind = WindNE(ratio * AIRSPEED * math.cos(gamma), ratio * AIRSPEED * math.sin(gamma))
    assert range_rate_mps(AIRSPEED, eta, 0.0, wind) == pytest.approx(0.0, abs=1e-9)
    assert abs(eta) <= math.asin(ratio) + 1e-12


def test_wind_at_or_above_airspeed_is_refused_by_the_checker() -> None:
    limits = _fig_4_3_limits(100.0)
    gains = TrackingGains(k1_per_s=0.3)
    verdict = check_tracking_design(TrackingDesign(gains, limits, AIRSPEED, 14.0, 200.0, 400.0))
    assert not verdict.in_view_guaranteed
    assert "wind below airspeed" in verdict.failed
    assert verdict.eta_zero_eccentricity is None
    assert not verdict.circular_orbit_possible
    assert minimum_standoff_m(gains, limits, AIRSPEED, 14.0) is None
    assert any("cannot orbit" in reason for reason in verdict.reasons)


# --- Theorem 4.3.2 ---------------------------------------------------------------------------


def test_impossible_field_of_view_names_the_failing_constraint() -> None:
    # Camera 80 deg down with a 5 deg half view and a 10 deg roll limit: from 100 m at 50 m
    # altitude the target sits 26.6 deg down, far above the view whatever the roll.
    limits = TrackingLimits(bearing_limit_rad=0.1, roll_limit_rad=math.radians(10.0),
                            vertical_half_fov_rad=math.radians(5.0),
                            depression_rad=math.radians(80.0), altitude_m=50.0)
    verdict = check_tracking_design(
        TrackingDesign(TrackingGains(k1_per_s=0.3), limits, AIRSPEED, 2.0, 100.0, 300.0))
    assert not verdict.in_view_guaranteed
    assert "eq 4.19" in verdict.failed
    assert verdict.roll_available_rad[0] > verdict.roll_available_rad[1]
    assert all(reason for reason in verdict.reasons)


def test_larger_rho_min_never_breaks_a_guarantee() -> None:
    limits = _fig_4_3_limits(100.0)
    gains = TrackingGains(k1_per_s=0.3, theta=0.5)
    held = [
        check_tracking_design(
            TrackingDesign(gains, limits, AIRSPEED, 3.0, rho, 1.5 * 116.0)
        ).in_view_guaranteed
        for rho in np.linspace(20.0, 1.5 * 116.0, 40)
    ]
    first = held.index(True)
    assert all(held[first:])


def test_checker_verdict_is_sound_on_simulated_worst_cases() -> None:
    """Seed Fig 4.3: eta = eta_bar with the target ahead of the wing (the law turns away from
    it), wind blowing from the aircraft to the target. Whenever the checker, given the range
    band the run actually kept to, guarantees the view, the run must show no clipped roll, the
    bearing within eta_bar and the target inside the vertical view."""
    guaranteed, refused = 0, 0
    for k1, wind_speed, altitude in itertools.product((0.1, 0.3), (0.0, 4.0), (40.0, 100.0)):
        limits = _fig_4_3_limits(altitude)
        gains = TrackingGains(k1_per_s=k1, theta=0.5)
        standoff = minimum_standoff_m(gains, limits, AIRSPEED, wind_speed)
        if standoff is None:
            refused += 1
            continue
        gains = dataclasses.replace(gains, standoff_m=1.15 * standoff)
        eta0 = -limits.bearing_limit_rad
        los = 0.5 * math.pi + eta0
        wind = WindNE(wind_speed * math.cos(los), wind_speed * math.sin(los))
        for start in (1.2, 2.0, 4.0):
            result = simulate_tracking(ClosedLoopCase(
                gains, limits, AIRSPEED, wind, start * standoff, eta0, 0.0, 40.0,
                roll_bandwidth_per_s=None))
            verdict = check_tracking_design(TrackingDesign(
                gains, limits, AIRSPEED, wind_speed,
                float(result.range_m.min()), float(result.range_m.max())))
            if verdict.in_view_guaranteed:
                guaranteed += 1
                assert result.lost_at_s is None
                assert result.roll_limited_steps == 0
                assert np.max(np.abs(result.bearing_rad)) <= limits.bearing_limit_rad + 1e-3
                assert np.max(np.abs(result.vertical_offset_rad)) <= (
                    limits.vertical_half_fov_rad + 1e-9)
            else:
                refused += 1
                assert verdict.reasons
    assert guaranteed > 0
    assert refused > 0


def test_checker_guarantees_some_and_refuses_some_worst_cases() -> None:
    verdicts = []
    for k1 in (0.3, 3.0):
        limits = _fig_4_3_limits(100.0)
        verdicts.append(check_tracking_design(TrackingDesign(
            TrackingGains(k1_per_s=k1, theta=0.5), limits, AIRSPEED, 4.0, 156.0, 281.0)))
    assert verdicts[0].in_view_guaranteed
    assert not verdicts[1].in_view_guaranteed
    assert {"eq 4.20", "eq 4.21"} <= set(verdicts[1].failed)


# --- seed fit, eq 4.16-4.17 ------------------------------------------------------------------


@settings(max_examples=50, deadline=None, derandomize=True)
@given(k1=st.floats(0.05, 5.0), h=st.floats(10.0, 300.0), va=st.floats(8.0, 40.0),
       vw=st.floats(0.0, 7.0))
def test_eq_4_17_is_eq_4_16_solved_for_the_gain(k1: float, h: float, va: float, vw: float) -> None:
    rho0 = seed_fit_min_initial_range_m(k1, h, va, vw)
    assert seed_fit_max_gain_per_s(rho0, h, va, vw) == pytest.approx(k1, rel=1e-9)


@settings(max_examples=50, deadline=None, derandomize=True)
@given(rho0=st.floats(50.0, 5000.0), h=st.floats(10.0, 300.0), vw=st.floats(0.0, 7.0))
def test_gain_bound_matches_printed_eq_4_17_with_its_last_term_in_va_over_h(
    rho0: float, h: float, vw: float
) -> None:
    printed = 0.2562 * rho0 * AIRSPEED / h**2 + 0.0075 * vw / h - 0.1258 * AIRSPEED / h
    assert seed_fit_max_gain_per_s(rho0, h, AIRSPEED, vw) == pytest.approx(
        printed, rel=1e-3, abs=1e-4)


# --- moving target ---------------------------------------------------------------------------


def _moving_target_design() -> tuple[TrackingGains, TrackingLimits, float, float]:
    limits = _fig_4_3_limits(100.0, bearing_limit_deg=10.0)
    gains = TrackingGains(k1_per_s=0.3, theta=0.5)
    standoff = minimum_standoff_m(gains, limits, AIRSPEED, 3.0)
    assert standoff is not None
    gains = dataclasses.replace(gains, standoff_m=1.3 * standoff)
    bound = max_target_speed_mps(TrackingDesign(gains, limits, AIRSPEED, 3.0, standoff))
    return gains, limits, standoff, bound


def test_target_slower_than_the_speed_bound_stays_in_view() -> None:
    gains, limits, _, bound = _moving_target_design()
    speed = 0.8 * bound
    for direction in (0.0, 1.5, 3.0, 4.5):
        target = VelocityNE(speed * math.cos(direction), speed * math.sin(direction))
        result = simulate_tracking(ClosedLoopCase(
            gains, limits, AIRSPEED, WindNE.from_meteorological(3.0, 1.0), 75.0, 0.0, 0.0,
            60.0, target_velocity=target, roll_bandwidth_per_s=None))
        # The bound's premise, with the range band this run kept to:
        observed = TrackingDesign(gains, limits, AIRSPEED, 3.0, float(result.range_m.min()),
                                  target_speed_mps=speed)
        assert speed < max_target_speed_mps(observed)
        assert result.lost_at_s is None
        assert result.roll_limited_steps == 0
        assert np.max(np.abs(result.bearing_rad)) <= limits.bearing_limit_rad


def test_target_well_above_the_speed_bound_is_refused_and_does_leave_the_bearing_bound() -> None:
    gains, limits, standoff, bound = _moving_target_design()
    speed = 3.0 * bound
    verdict = check_tracking_design(TrackingDesign(
        gains, limits, AIRSPEED, 3.0, standoff, 1.6 * standoff, target_speed_mps=speed))
    assert not verdict.in_view_guaranteed
    assert "target speed" in verdict.failed
    worst = 0.0
    for direction in (0.0, 1.5):
        target = VelocityNE(speed * math.cos(direction), speed * math.sin(direction))
        result = simulate_tracking(ClosedLoopCase(
            gains, limits, AIRSPEED, WindNE.from_meteorological(3.0, 1.0), 75.0, 0.0, 0.0,
            60.0, target_velocity=target, roll_bandwidth_per_s=None))
        worst = max(worst, float(np.max(np.abs(result.bearing_rad))))
    assert worst > limits.bearing_limit_rad


def test_target_faster_than_airspeed_plus_wind_is_lost() -> None:
    gains, limits, _, _ = _moving_target_design()
    result = simulate_tracking(ClosedLoopCase(
        gains, limits, AIRSPEED, WindNE.from_meteorological(3.0, 1.0), 75.0, 0.0, 0.0, 90.0,
        target_velocity=VelocityNE(AIRSPEED + 6.0, 0.0), roll_bandwidth_per_s=None))
    verdict = check_tracking_design(TrackingDesign(
        gains, limits, AIRSPEED, 3.0, 60.0, target_speed_mps=AIRSPEED + 6.0))
    assert "target speed" in verdict.failed
    assert result.range_m[-1] > 10.0 * result.range_m[0]
    assert np.max(np.abs(result.bearing_rad)) > limits.bearing_limit_rad


def test_bad_design_inputs_are_refused_with_named_errors() -> None:
    limits = _fig_4_3_limits(100.0)
    gains = TrackingGains()
    with pytest.raises(ValueError, match="wind_speed_mps"):
        TrackingDesign(gains, limits, AIRSPEED, -1.0, 100.0)
    with pytest.raises(ValueError, match="rho_max_m"):
        TrackingDesign(gains, limits, AIRSPEED, 1.0, 100.0, 50.0)
    with pytest.raises(ValueError, match="airspeed_mps"):
        TrackingDesign(gains, limits, math.nan, 1.0, 100.0)


finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)


@settings(max_examples=100, deadline=None, derandomize=True)
@given(k1=finite, theta=finite, eta_bar=finite, roll=finite, vfov=finite, dep=finite, h=finite,
       va=finite, vw=finite, rho_min=finite, rho_span=st.floats(1.0, 100.0),
       target=st.floats(0.0, 50.0))
def test_random_finite_designs_are_refused_or_give_a_finite_verdict(
    k1: float, theta: float, eta_bar: float, roll: float, vfov: float, dep: float, h: float,
    va: float, vw: float, rho_min: float, rho_span: float, target: float,
) -> None:
    try:
        design = TrackingDesign(
            TrackingGains(k1_per_s=k1, theta=theta), TrackingLimits(eta_bar, roll, vfov, dep, h),
            va, vw, rho_min, rho_min * rho_span, target_speed_mps=target)
    except ValueError as error:
        assert str(error)
        return
    verdict = check_tracking_design(design)
    assert all(math.isfinite(c.margin) for c in verdict.checks)
    assert verdict.in_view_guaranteed == (not verdict.failed)
    assert len(verdict.reasons) == len(verdict.failed)
    assert math.isfinite(verdict.max_target_speed_mps)
