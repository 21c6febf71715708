"""Tests of the closed-loop harness used to check the tracking theorems."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from guidance.target_tracking import NuRule, TrackingGains, TrackingLimits
from guidance.tracking_kinematics import WindNE
from guidance.tracking_simulation import (
    ClosedLoopCase,
    conic_eccentricity,
    last_orbit_slice,
    simulate_tracking,
)


@settings(max_examples=50, deadline=None, derandomize=True)
@given(a=st.floats(10.0, 500.0), ratio=st.floats(0.05, 1.0), tilt=st.floats(-3.0, 3.0),
       cn=st.floats(-1e3, 1e3), ce=st.floats(-1e3, 1e3))
def test_conic_fit_recovers_the_eccentricity_of_a_sampled_ellipse(
    a: float, ratio: float, tilt: float, cn: float, ce: float
) -> None:
    t = np.linspace(0.0, 2.0 * math.pi, 400)
    x, y = a * np.cos(t), ratio * a * np.sin(t)
    north = cn + x * math.cos(tilt) - y * math.sin(tilt)
    east = ce + x * math.sin(tilt) + y * math.cos(tilt)
    assert conic_eccentricity(north, east) == pytest.approx(math.sqrt(1 - ratio**2), abs=1e-6)


def test_conic_fit_refuses_a_parabola() -> None:
    with pytest.raises(ValueError, match="not an ellipse"):
        conic_eccentricity(np.linspace(0, 1, 50), 2.0 * np.linspace(0, 1, 50) ** 2 + 1.0)


def test_calm_eta_zero_orbit_is_a_circle_of_the_start_range() -> None:
    limits = TrackingLimits(0.0, math.radians(89.0), math.radians(89.0), 0.0, 50.0)
    case = ClosedLoopCase(TrackingGains(rule=NuRule.NONE), limits, 13.0, WindNE(), 80.0, 0.0,
                          0.5, 60.0, roll_bandwidth_per_s=None, step_s=0.01)
    result = simulate_tracking(case)
    orbit = last_orbit_slice(result, 1)
    assert np.ptp(result.range_m[orbit]) < 1e-3
    assert result.roll_rad[orbit] == pytest.approx(math.atan(13.0**2 / (9.80665 * 80.0)), abs=1e-6)
