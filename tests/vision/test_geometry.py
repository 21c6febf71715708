"""Pixels to angles: de-roll (eq 3.28), bearing (eq 3.29 erratum), edges, size and looming."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vision.camera import CameraSpec, project_points_ned
from vision.geometry import (
    angular_size,
    bearing_elevation_from_pixel,
    bearing_elevation_from_pixels,
    bearing_from_pixel_seed,
    deroll_pixel,
    edge_from_centre,
    half_pixel_angle_rad,
    obstacle_edge_bearings,
    range_from_angular_size,
    time_to_collision,
)
from vision.segmentation import segment

SPEC = CameraSpec(640, 480, math.radians(60.0))
SIDE = CameraSpec(640, 480, math.radians(60.0), azimuth_rad=math.pi / 2,
                  depression_rad=math.radians(30.0))

angles = st.floats(-0.7, 0.7)
_vv, _uu = np.mgrid[0:480, 0:640]
ALL_PIXELS = np.column_stack([_uu.ravel(), _vv.ravel()]).astype(float)


def true_bearing(point: np.ndarray, pos: np.ndarray, yaw: float, azimuth: float) -> float:
    d = point - pos
    return math.remainder(math.atan2(d[1], d[0]) - yaw - azimuth, 2 * math.pi)


@settings(max_examples=100, deadline=None)
@given(u=st.floats(0, 639), v=st.floats(0, 479), roll=angles)
def test_seed_bearing_equals_exact_bearing_at_zero_pitch(u: float, v: float, roll: float) -> None:
    exact, _ = bearing_elevation_from_pixel(SPEC, u, v, roll, 0.0)
    assert bearing_from_pixel_seed(SPEC, u, v, roll) == pytest.approx(exact, abs=1e-12)


def test_deroll_is_a_rotation_about_the_principal_point() -> None:
    cx, cy = SPEC.principal_point_px
    assert deroll_pixel(SPEC, cx, cy, 0.4) == pytest.approx((0.0, 0.0))
    uh, vh = deroll_pixel(SPEC, cx + 100.0, cy, math.pi / 2)
    assert (uh, vh) == pytest.approx((0.0, 100.0), abs=1e-9)


@settings(max_examples=100, deadline=None)
@given(
    n=st.floats(20, 200), e=st.floats(-60, 60), d=st.floats(-30, 30),
    roll=angles, pitch=st.floats(-0.3, 0.3), yaw=st.floats(-3, 3), side=st.booleans(),
)
def test_pixel_bearing_matches_truth_exactly_and_within_rounding_bound(
    n: float, e: float, d: float, roll: float, pitch: float, yaw: float, side: bool
) -> None:
    spec = SIDE if side else SPEC
    pos = np.array([1.0, 2.0, -50.0])
    c, s = math.cos(yaw + spec.azimuth_rad), math.sin(yaw + spec.azimuth_rad)
    point = pos + np.array([n * c - e * s, n * s + e * c, d])
    uv, depth = project_points_ned(spec, point[None, :], pos, roll, pitch, yaw)
    if depth[0] <= 0 or not (0 <= uv[0, 0] <= 639 and 0 <= uv[0, 1] <= 479):
        return
    truth = true_bearing(point, pos, yaw, spec.azimuth_rad)
    exact, elev = bearing_elevation_from_pixel(spec, uv[0, 0], uv[0, 1], roll, pitch)
    assert exact == pytest.approx(truth, abs=1e-9)
    assert elev == pytest.approx(math.atan2(-(point[2] - pos[2]), math.hypot(n, e)), abs=1e-9)
    # Rounding to the pixel centre moves the point at most to a corner of that pixel.
    r = np.rint(uv[0])
    corners = r + np.array([[-0.5, -0.5], [0.5, -0.5], [-0.5, 0.5], [0.5, 0.5]])
    b_corners, _ = bearing_elevation_from_pixels(spec, corners, roll, pitch)
    b_round, _ = bearing_elevation_from_pixel(spec, r[0], r[1], roll, pitch)
    assert abs(b_round - truth) <= np.max(np.abs(b_corners - b_round)) + 1e-12


@settings(max_examples=100, deadline=None)
@given(n=st.floats(20, 200), e=st.floats(-60, 60))
def test_rounded_pixel_bearing_within_half_pixel_angle_level_forward_camera(
    n: float, e: float
) -> None:
    pos = np.array([0.0, 0.0, -50.0])
    point = np.array([n, e, -50.0])
    uv, _ = project_points_ned(SPEC, point[None, :], pos, 0.0, 0.0, 0.0)
    if not (0 <= uv[0, 0] <= 639):
        return
    b, _ = bearing_elevation_from_pixel(SPEC, round(uv[0, 0]), round(uv[0, 1]), 0.0, 0.0)
    assert abs(b - math.atan2(e, n)) <= half_pixel_angle_rad(SPEC) + 1e-12


def test_edge_bearings_of_rendered_cylinder_match_tangent_lines() -> None:
    render = pytest.importorskip("sitl.render")
    world_mod = pytest.importorskip("sitl.world")
    world = world_mod.World(
        obstacles=(world_mod.Cylinder(north_m=70.0, east_m=8.0, radius_m=3.0, height_m=80.0),)
    )
    renderer = render.CameraRenderer(world, SPEC)
    for roll in (0.0, math.radians(25.0), math.radians(-35.0)):
        pos = np.array([0.0, 0.0, -30.0])
        frame = renderer.render(pos, roll, 0.05, 0.0)
        (blob,) = segment(frame.image_bgr)
        left, right = obstacle_edge_bearings(SPEC, blob.pixels_uv, roll, 0.05)
        rho, eta = math.hypot(70.0, 8.0), math.atan2(8.0, 70.0)
        _, true_left = edge_from_centre(rho, eta, 3.0)
        _, true_right = edge_from_centre(rho, eta, -3.0)
        # OpenCV's polygon fill in the renderer is up to about a pixel fat at the edges.
        tol = 1.5 / SPEC.focal_px
        assert left == pytest.approx(true_left, abs=tol)
        assert right == pytest.approx(true_right, abs=tol)
        size = right - left
        assert range_from_angular_size(3.0, size) == pytest.approx(rho, rel=0.05)


@settings(max_examples=20, deadline=None)
@given(n=st.floats(30, 150), e=st.floats(-40, 40), radius=st.floats(1, 6), roll=angles,
       pitch=st.floats(-0.2, 0.2))
def test_edge_bearings_of_ideal_centre_sampled_silhouette_are_within_one_pixel_inward(
    n: float, e: float, radius: float, roll: float, pitch: float
) -> None:
    rho, eta = math.hypot(n, e), math.atan2(e, n)
    _, true_left = edge_from_centre(rho, eta, radius)
    _, true_right = edge_from_centre(rho, eta, -radius)
    pix = ALL_PIXELS
    bearing, _ = bearing_elevation_from_pixels(SPEC, pix, roll, pitch)
    lit = (bearing >= true_left) & (bearing <= true_right)
    if lit.sum() < 50 or bearing[lit].min() < -0.45 or bearing[lit].max() > 0.45:
        return
    left, right = obstacle_edge_bearings(SPEC, pix[lit], roll, pitch)
    pixel = 1.0 / SPEC.focal_px
    assert 0.0 <= left - true_left < pixel
    assert 0.0 <= true_right - right < pixel


@settings(max_examples=100, deadline=None)
@given(radius=st.floats(0.5, 10), rng=st.floats(11, 500))
def test_range_from_angular_size_inverts_angular_size(radius: float, rng: float) -> None:
    assert range_from_angular_size(radius, angular_size(radius, rng)) == pytest.approx(rng)


@settings(max_examples=50, deadline=None)
@given(radius=st.floats(0.5, 5), rng=st.floats(10, 200), closing=st.floats(1, 30))
def test_time_to_collision_from_looming_equals_range_over_closing_speed(
    radius: float, rng: float, closing: float
) -> None:
    h = 1e-6
    s0, s1 = angular_size(radius, rng + closing * h), angular_size(radius, rng - closing * h)
    rate = (s1 - s0) / (2 * h)
    assert time_to_collision(angular_size(radius, rng), rate) == pytest.approx(
        rng / closing, rel=1e-5
    )


def test_time_to_collision_is_infinite_when_not_closing() -> None:
    assert time_to_collision(0.1, 0.0) == math.inf
    assert time_to_collision(0.1, -0.01) == math.inf


def test_bad_geometry_inputs_raise_value_error() -> None:
    with pytest.raises(ValueError, match="range"):
        angular_size(5.0, 4.0)
    with pytest.raises(ValueError, match="angular size"):
        range_from_angular_size(1.0, 0.0)
    with pytest.raises(ValueError, match="finite"):
        bearing_elevation_from_pixels(SPEC, np.array([[np.nan, 1.0]]), 0.0, 0.0)
    with pytest.raises(ValueError, match="no pixels"):
        obstacle_edge_bearings(SPEC, np.zeros((0, 2)), 0.0, 0.0)
