"""Minimum separation: eq 5.4 against dense sampling, and the certified bracket with turns."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from guidance.dubins import DubinsChain, Pose, shortest_dubins_path
from guidance.separation import (
    certified_min_distance,
    min_separation,
    straight_closest_approach,
)

vec = st.tuples(st.floats(-500, 500), st.floats(-500, 500))
vel = st.tuples(st.floats(-20, 20), st.floats(-20, 20))


@settings(max_examples=100, deadline=None)
@given(vec, vel, vec, vel, st.floats(0.0, 100.0))
def test_straight_legs_closed_form_matches_dense_sampling(wa, va, wb, vb, duration):
    t_star, d_star = straight_closest_approach(
        np.array(wa), np.array(va), np.array(wb), np.array(vb), duration
    )
    t = np.linspace(0.0, duration, 20001)
    gap = (np.array(wa) - np.array(wb))[None, :] + t[:, None] * (np.array(va) - np.array(vb))
    dense = np.hypot(gap[:, 0], gap[:, 1])
    # The closed form is the true minimum: never above any sample, and within one
    # sample step of relative motion of the best one.
    assert float(d_star) <= dense.min() + 1e-9
    rel_speed = math.hypot(va[0] - vb[0], va[1] - vb[1])
    assert float(d_star) >= dense.min() - rel_speed * (t[1] - t[0]) - 1e-9
    assert 0.0 <= float(t_star) <= duration


def test_head_on_legs_meet_at_the_predicted_time():
    # Seed eq 5.4 by hand: 1000 m apart, closing at 10 + 15 m/s, offset 30 m sideways.
    t, d = straight_closest_approach(
        np.array([0.0, 0.0]), np.array([10.0, 0.0]), np.array([1000.0, 30.0]),
        np.array([-15.0, 0.0]), 100.0,
    )
    assert float(t) == pytest.approx(40.0)
    assert float(d) == pytest.approx(30.0)


def test_closest_approach_is_clipped_to_the_window_and_handles_parallel_flight():
    # Closest approach would be at t = 40 s, but the legs end at 10 s.
    t, d = straight_closest_approach(
        np.array([0.0, 0.0]), np.array([10.0, 0.0]), np.array([1000.0, 30.0]),
        np.array([-15.0, 0.0]), 10.0,
    )
    assert float(t) == 10.0 and float(d) == pytest.approx(math.hypot(750.0, 30.0))
    # Equal velocities: the distance never changes, t = 0.
    t, d = straight_closest_approach(
        np.array([0.0, 0.0]), np.array([5.0, 5.0]), np.array([3.0, 4.0]), np.array([5.0, 5.0]), 9.0
    )
    assert float(t) == 0.0 and float(d) == pytest.approx(5.0)


def test_closest_approach_is_vectorised():
    rng = np.random.default_rng(3)
    wa, va, wb, vb = (rng.normal(0, 100, (40, 2)) for _ in range(4))
    t, d = straight_closest_approach(wa, va, wb, vb, 5.0)
    for i in range(40):
        ti, di = straight_closest_approach(wa[i], va[i], wb[i], vb[i], 5.0)
        assert t[i] == pytest.approx(float(ti)) and d[i] == pytest.approx(float(di))


def _straight_chain(n0: float, e0: float, heading: float, length: float) -> DubinsChain:
    end = Pose(n0 + length * math.cos(heading), e0 + length * math.sin(heading), heading)
    return DubinsChain((shortest_dubins_path(Pose(n0, e0, heading), end, 30.0),))


@settings(max_examples=50, deadline=None)
@given(vec, st.floats(-math.pi, math.pi), vec, st.floats(-math.pi, math.pi))
def test_sampled_bracket_contains_the_exact_straight_minimum(pa, ha, pb, hb):
    va, vb = 13.0, 17.0
    a = _straight_chain(pa[0], pa[1], ha, 600.0)
    b = _straight_chain(pb[0], pb[1], hb, 500.0)
    res = min_separation(a, va, b, vb, step_s=0.5)
    window = min(600.0 / va, 500.0 / vb)
    _, exact = straight_closest_approach(
        np.array(pa), va * np.array([math.cos(ha), math.sin(ha)]),
        np.array(pb), vb * np.array([math.cos(hb), math.sin(hb)]), window,
    )
    assert res.window_s == pytest.approx(window)
    assert res.lower_bound_m - 1e-9 <= float(exact) <= res.distance_m + 1e-9
    assert res.error_bound_m <= (va + vb) * 0.5 / 2 + 1e-9


def test_turning_paths_bracket_matches_a_very_fine_reference():
    a = DubinsChain((shortest_dubins_path(Pose(0, 0, 0), Pose(0, 200, math.pi), 60.0),))
    b = DubinsChain((shortest_dubins_path(Pose(250, 100, math.pi), Pose(-100, 90, math.pi), 40.0),))
    res = min_separation(a, 12.0, b, 14.0, step_s=0.4)
    t = np.linspace(0.0, res.window_s, 200001)
    diff = a.positions_at_times(t, 12.0) - b.positions_at_times(t, 14.0)
    reference = float(np.hypot(diff[:, 0], diff[:, 1]).min())
    assert res.lower_bound_m <= reference + 1e-6
    assert res.distance_m >= reference - 1e-6
    # The refinement makes the attained value nearly exact even at a coarse step.
    assert res.distance_m - reference < 0.05
    # Far tighter than the seed's turn bounds (2R to 4R = 80-240 m here).
    assert res.error_bound_m <= (12.0 + 14.0) * 0.4 / 2 + 1e-9


def test_only_the_common_flying_time_counts():
    # b stops after 10 s, well before a would have flown into its final position.
    a = _straight_chain(0.0, 0.0, 0.0, 1000.0)
    b = _straight_chain(1000.0, 0.0, 0.0, 50.0)
    res = min_separation(a, 20.0, b, 5.0, step_s=0.1)
    assert res.window_s == pytest.approx(10.0)
    assert res.distance_m == pytest.approx(1000.0 + 50.0 - 200.0, abs=1e-6)


def test_certified_bound_for_a_v_shaped_distance():
    # d(t) = |t - 0.55| * 10 sampled every 0.1 s: true min 0 between samples.
    t = np.arange(0.0, 1.01, 0.1)
    d = np.abs(t - 0.55) * 10.0
    k, lb = certified_min_distance(d, 0.1, 10.0)
    assert lb == pytest.approx(0.0, abs=1e-12)
    assert d[k] == pytest.approx(0.5)


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf])
def test_bad_step_or_speed_is_rejected(bad):
    a = _straight_chain(0, 0, 0, 100)
    with pytest.raises(ValueError, match="step_s"):
        min_separation(a, 10.0, a, 10.0, step_s=bad)
    with pytest.raises(ValueError, match="speed_a_mps"):
        min_separation(a, bad, a, 10.0)


def test_nan_inputs_are_rejected_not_propagated():
    with pytest.raises(ValueError, match="start_a"):
        straight_closest_approach(np.array([np.nan, 0]), np.zeros(2), np.zeros(2), np.zeros(2), 1)
    with pytest.raises(ValueError, match="duration_s"):
        straight_closest_approach(np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2), -1.0)
