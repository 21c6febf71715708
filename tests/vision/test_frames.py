"""Rotations: orthonormality, round trips, and agreement between the Euler and quaternion forms."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from vision.frames import (
    euler_from_quaternion,
    euler_from_rotation,
    quaternion_from_euler,
    rotation_ned_from_body,
    rotation_ned_from_body_batch,
    wrap_pi,
)

angles = st.tuples(
    st.floats(-math.pi + 1e-3, math.pi - 1e-3),
    st.floats(-math.pi / 2 + 1e-3, math.pi / 2 - 1e-3),
    st.floats(-math.pi + 1e-3, math.pi - 1e-3),
)


def quaternion_rotation(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def test_yaw_ninety_degrees_turns_body_forward_to_east() -> None:
    r = rotation_ned_from_body(0.0, 0.0, math.pi / 2)
    np.testing.assert_allclose(r @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-12)


def test_positive_roll_puts_right_wing_down() -> None:
    r = rotation_ned_from_body(math.radians(30), 0.0, 0.0)
    right_wing_ned = r @ [0.0, 1.0, 0.0]
    assert right_wing_ned[2] > 0.0


def test_positive_pitch_raises_the_nose() -> None:
    r = rotation_ned_from_body(0.0, math.radians(10), 0.0)
    assert (r @ [1.0, 0.0, 0.0])[2] < 0.0


@settings(max_examples=100, deadline=None)
@given(angles)
def test_rotation_is_orthonormal_and_round_trips(rpy: tuple[float, float, float]) -> None:
    r = rotation_ned_from_body(*rpy)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) > 0.0
    np.testing.assert_allclose(euler_from_rotation(r), rpy, atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(angles)
def test_quaternion_matches_rotation_matrix(rpy: tuple[float, float, float]) -> None:
    q = quaternion_from_euler(*rpy)
    assert math.isclose(float(np.linalg.norm(q)), 1.0, abs_tol=1e-12)
    np.testing.assert_allclose(quaternion_rotation(q), rotation_ned_from_body(*rpy), atol=1e-12)
    np.testing.assert_allclose(euler_from_quaternion(q), rpy, atol=1e-9)


def test_batch_rotation_equals_single() -> None:
    rng = np.random.default_rng(3)
    rpy = rng.uniform(-1.2, 1.2, size=(20, 3))
    batch = rotation_ned_from_body_batch(rpy[:, 0], rpy[:, 1], rpy[:, 2])
    for k in range(20):
        np.testing.assert_allclose(batch[k], rotation_ned_from_body(*rpy[k]), atol=1e-14)


def test_wrap_pi_range() -> None:
    for a in (-7.0, -math.pi, 0.0, math.pi, 3 * math.pi, 10.0):
        w = wrap_pi(a)
        assert -math.pi <= w < math.pi
        assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-12)
