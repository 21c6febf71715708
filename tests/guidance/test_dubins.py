"""Dubins paths: known lengths, endpoints of every word, optimality and sampling properties."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from guidance.dubins import (
    WORDS,
    DubinsChain,
    DubinsWord,
    Pose,
    all_dubins_paths,
    dubins_path,
    dubins_word_segments,
    shortest_dubins_path,
)

R = 25.0
coord = st.floats(-300.0, 300.0, allow_nan=False)
angle = st.floats(-math.pi, math.pi, allow_nan=False)
poses = st.builds(Pose, coord, coord, angle)


def _pose_error(a: Pose, b: Pose) -> float:
    return math.hypot(a.north_m - b.north_m, a.east_m - b.east_m) + abs(
        math.remainder(a.heading_rad - b.heading_rad, 2.0 * math.pi)
    )


def _integrated_end(path_start: Pose, word: DubinsWord, segs: tuple[float, ...]) -> Pose:
    """Endpoint by Euler integration of the kinematics, independent of the closed forms."""
    n, e, h = path_start.north_m, path_start.east_m, path_start.heading_rad
    ds = 0.001
    for sign, length in zip(word.curvature_signs, segs, strict=True):
        steps = max(1, round(length / ds))
        step = length / steps
        for _ in range(steps):
            h_mid = h + 0.5 * sign / R * step
            n += step * math.cos(h_mid)
            e += step * math.sin(h_mid)
            h += sign / R * step
    return Pose(n, e, h)


def test_straight_ahead_is_a_pure_straight():
    end = Pose(400 * math.cos(0.3), 400 * math.sin(0.3), 0.3)
    path = shortest_dubins_path(Pose(0, 0, 0.3), end, R)
    assert path.length_m == pytest.approx(400.0, abs=1e-9)
    assert path.segment_lengths_m[0] == pytest.approx(0.0, abs=1e-9)
    assert path.segment_lengths_m[2] == pytest.approx(0.0, abs=1e-9)


def test_u_turn_to_the_right_is_a_half_circle():
    # Facing north, ending 2R to the east facing south: a right half circle of length pi R.
    path = shortest_dubins_path(Pose(0, 0, 0.0), Pose(0, 2 * R, math.pi), R)
    assert path.length_m == pytest.approx(math.pi * R, rel=1e-12)
    mid = path.poses_at_distances(np.array([0.5 * math.pi * R]))[0]
    assert mid[0] == pytest.approx(R) and mid[1] == pytest.approx(R)


def test_pose_just_behind_needs_at_least_a_full_turn():
    # To reach a point behind it with the same heading the vehicle must turn round (pi) and
    # back (pi): at least 2 pi R of arc.
    start, end = Pose(0, 0, 0), Pose(-10, 0, 0)
    best = shortest_dubins_path(start, end, R)
    assert best.length_m == pytest.approx(min(p.length_m for p in all_dubins_paths(start, end, R)))
    assert best.length_m >= 2 * math.pi * R


def test_turning_round_on_the_spot_is_the_seven_thirds_pi_ccc_word():
    # Reverse heading in place: the two outer circles are 2R apart, the middle one touches
    # both, so the centres form an equilateral triangle: arcs pi/3, 5 pi/3, pi/3.
    path = shortest_dubins_path(Pose(0, 0, 0), Pose(0, 0, math.pi), R)
    assert path.word in (DubinsWord.RLR, DubinsWord.LRL)
    assert path.length_m == pytest.approx(7.0 * math.pi * R / 3.0, rel=1e-12)
    np.testing.assert_allclose(
        path.segment_lengths_m, [math.pi * R / 3, 5 * math.pi * R / 3, math.pi * R / 3]
    )


@settings(max_examples=60, deadline=None)
@given(poses, poses)
def test_every_feasible_word_reaches_the_end_pose(start: Pose, end: Pose):
    paths = all_dubins_paths(start, end, R)
    assert len(paths) >= 4  # the four CSC words always exist for distinct or equal poses
    for p in paths:
        assert _pose_error(p.end_pose, end) < 1e-7, p.word


@settings(max_examples=15, deadline=None)
@given(poses, poses)
def test_closed_form_endpoint_matches_integrated_kinematics(start: Pose, end: Pose):
    best = shortest_dubins_path(start, end, R)
    integrated = _integrated_end(start, best.word, best.segment_lengths_m)
    assert _pose_error(integrated, end) < 1e-3


@settings(max_examples=100, deadline=None)
@given(poses, poses)
def test_shortest_is_bounded_by_chord_and_by_chord_plus_two_loops(start: Pose, end: Pose):
    best = shortest_dubins_path(start, end, R)
    chord = math.hypot(end.north_m - start.north_m, end.east_m - start.east_m)
    # 1e-6 m: the closed forms lose ~1e-8 m to cancellation in 2 - 2 cos(alpha - beta).
    assert chord - 1e-6 <= best.length_m <= chord + 4.0 * math.pi * R + 1e-6
    assert best.length_m == pytest.approx(min(p.length_m for p in all_dubins_paths(start, end, R)))


@settings(max_examples=100, deadline=None)
@given(poses, poses)
def test_reversed_path_has_the_same_length(start: Pose, end: Pose):
    # Flying the path backwards joins end-reversed to start-reversed: same shortest length.
    forward = shortest_dubins_path(start, end, R).length_m
    back = shortest_dubins_path(
        Pose(end.north_m, end.east_m, end.heading_rad + math.pi),
        Pose(start.north_m, start.east_m, start.heading_rad + math.pi),
        R,
    ).length_m
    assert back == pytest.approx(forward, rel=1e-9, abs=1e-7)


def test_length_scales_with_radius():
    start, end = Pose(0, 0, 0.4), Pose(120, -80, 2.5)
    small = shortest_dubins_path(start, end, R).length_m
    scaled = shortest_dubins_path(Pose(0, 0, 0.4), Pose(240, -160, 2.5), 2 * R).length_m
    assert scaled == pytest.approx(2 * small, rel=1e-12)


def test_batch_equals_scalar_for_every_word():
    rng = np.random.default_rng(7)
    start = np.column_stack([rng.uniform(-200, 200, (50, 2)), rng.uniform(-4, 4, 50)])
    end = np.column_stack([rng.uniform(-200, 200, (50, 2)), rng.uniform(-4, 4, 50)])
    batch = dubins_word_segments(start, end, R)
    for i in range(50):
        for w_idx, word in enumerate(WORDS):
            path = dubins_path(Pose(*start[i]), Pose(*end[i]), R, word)
            if path is None:
                assert np.all(np.isinf(batch[i, w_idx]))
            else:
                np.testing.assert_allclose(path.segment_lengths_m, batch[i, w_idx], atol=1e-9)


def test_time_sampling_moves_at_the_given_speed_and_is_continuous_across_paths():
    a = shortest_dubins_path(Pose(0, 0, 0), Pose(100, 100, 1.0), R)
    b = shortest_dubins_path(a.end_pose, Pose(-50, 200, -2.0), R)
    chain = DubinsChain((a, b))
    speed = 13.0
    t = np.linspace(0.0, chain.length_m / speed, 4001)
    pos = chain.positions_at_times(t, speed)
    step = np.hypot(*np.diff(pos, axis=0).T)
    # Chords are never longer than the arc flown; on straights they are equal.
    assert np.all(step <= speed * (t[1] - t[0]) + 1e-9)
    assert step.max() == pytest.approx(speed * (t[1] - t[0]), rel=1e-9)
    end = chain.positions_at_times(np.array([chain.length_m / speed]), speed)[0]
    assert end == pytest.approx([-50.0, 200.0], abs=1e-7)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"turn_radius_m": 0.0}, "turn_radius_m"),
        ({"turn_radius_m": math.nan}, "turn_radius_m"),
    ],
)
def test_bad_radius_is_rejected(kwargs, message):
    with pytest.raises(ValueError, match=message):
        shortest_dubins_path(Pose(0, 0, 0), Pose(1, 1, 0), **kwargs)


def test_nan_pose_is_rejected():
    with pytest.raises(ValueError, match="finite"):
        Pose(math.nan, 0.0, 0.0)
    with pytest.raises(ValueError, match="finite"):
        dubins_word_segments(np.array([[0.0, np.nan, 0.0]]), np.zeros((1, 3)), R)


def test_bad_speed_and_empty_chain_are_rejected():
    with pytest.raises(ValueError, match="at least one"):
        DubinsChain(())
    chain = DubinsChain((shortest_dubins_path(Pose(0, 0, 0), Pose(50, 0, 0), R),))
    with pytest.raises(ValueError, match="speed_mps"):
        chain.positions_at_times(np.array([0.0]), 0.0)
