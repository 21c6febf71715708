"""Scan lines (eq 3.23, re-derived) and the depth maps they read (Algorithms 1 and 2)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vision.camera import CameraSpec, pixel_ray_ned, project_points_ned
from vision.geometry import bearing_elevation_from_pixels
from vision.scan import (
    depth_from_time_to_collision,
    depth_map_from_blobs,
    sample_scan_line,
    scan_line_rows,
    scan_line_rows_eq_3_23,
)
from vision.segmentation import segment

SPEC = CameraSpec(640, 480, math.radians(60.0))
_vv, _uu = np.mgrid[0:480, 0:640]
BEARING, ELEVATION = (
    a.reshape(480, 640)
    for a in bearing_elevation_from_pixels(
        SPEC, np.column_stack([_uu.ravel(), _vv.ravel()]).astype(float), 0.0, 0.0
    )
)


@settings(max_examples=100, deadline=None)
@given(roll=st.floats(-0.6, 0.6), pitch=st.floats(-0.3, 0.3), eps=st.floats(-0.2, 0.2),
       fwd=st.floats(20, 300), lat=st.floats(-0.5, 0.5), yaw=st.floats(-3, 3))
def test_points_on_the_tilted_plane_project_onto_the_scan_line(
    roll: float, pitch: float, eps: float, fwd: float, lat: float, yaw: float
) -> None:
    pos = np.array([5.0, -3.0, -40.0])
    c, s = math.cos(yaw), math.sin(yaw)
    right = fwd * lat
    point = pos + np.array([fwd * c - right * s, fwd * s + right * c, -fwd * math.tan(eps)])
    uv, depth = project_points_ned(SPEC, point[None, :], pos, roll, pitch, yaw)
    if depth[0] <= 0 or not (0 <= uv[0, 0] <= 639):
        return
    rows = scan_line_rows(SPEC, roll, pitch, eps)
    cols = np.arange(640.0)
    assert np.interp(uv[0, 0], cols, rows) == pytest.approx(uv[0, 1], abs=1e-6)


@settings(max_examples=50, deadline=None)
@given(roll=st.floats(-0.6, 0.6), pitch=st.floats(-0.3, 0.3), eps=st.floats(-0.2, 0.2))
def test_forward_camera_scan_line_closed_form_corrects_eq_3_23(
    roll: float, pitch: float, eps: float
) -> None:
    cx, cy = SPEC.principal_point_px
    f = SPEC.focal_px
    u = np.arange(640.0)
    closed = cy - math.tan(roll) * (u - cx) + f * math.tan(pitch - eps) / math.cos(roll)
    np.testing.assert_allclose(scan_line_rows(SPEC, roll, pitch, eps), closed, atol=1e-6)


@pytest.mark.parametrize(("roll", "pitch"), [(0.0, 0.0), (0.3, 0.1), (-0.5, -0.15)])
def test_level_scan_line_rays_are_horizontal(roll: float, pitch: float) -> None:
    spec = CameraSpec()
    rows = scan_line_rows(spec, roll, pitch)
    for u in (0, spec.width_px // 3, spec.width_px - 1):
        ray = pixel_ray_ned(spec, float(u), float(rows[u]), roll, pitch, 0.7)
        assert ray[2] == pytest.approx(0.0, abs=1e-12)


def test_eq_3_23_approximates_exact_scan_line_at_small_angles() -> None:
    spec = CameraSpec()
    roll, pitch = 0.03, 0.02
    exact = scan_line_rows(spec, roll, pitch)
    printed = scan_line_rows_eq_3_23(spec.width_px, spec.height_px, spec.vfov_rad, roll, pitch)
    # the print counts rows upward from the bottom; ours count down from the top
    assert np.max(np.abs(exact - ((spec.height_px - 1) - printed))) < 1.0
    assert np.mean(np.diff(exact)) == pytest.approx(-np.mean(np.diff(printed)), rel=0.05)


def test_depth_map_from_rendered_detections_and_time_to_collision_round_trip() -> None:
    render = pytest.importorskip("sitl.render")
    world_mod = pytest.importorskip("sitl.world")
    world = world_mod.World(obstacles=(
        world_mod.Cylinder(north_m=45.0, east_m=1.0, radius_m=3.0, height_m=80.0),))
    frame = render.CameraRenderer(world, SPEC).render(np.array([0.0, 0.0, -20.0]), 0.0, 0.0, 0.0)
    blobs = segment(frame.image_bgr)
    depth = depth_map_from_blobs(SPEC, blobs, (45.0,))
    near = sample_scan_line(depth, SPEC, 0.0, 0.0)
    hit = np.isfinite(near.depth_m)
    assert np.all(near.depth_m[hit] == 45.0)
    # the cylinder (1 m right of the axis, 3 m radius) spans the centre, more of it right
    assert near.bearing_rad[hit].min() < 0.0 < near.bearing_rad[hit].max()
    assert near.bearing_rad[hit].mean() > 0.0
    ttc = np.where(np.isfinite(depth), depth / (13.0 * np.cos(BEARING)), np.inf)
    back = depth_from_time_to_collision(ttc, 13.0, SPEC, 0.0, 0.0)
    np.testing.assert_allclose(back[np.isfinite(depth)], 45.0)
    assert np.all(np.isinf(back[~np.isfinite(depth)]))


def test_bad_scan_inputs_raise_value_error() -> None:
    with pytest.raises(ValueError, match="depth map shape"):
        sample_scan_line(np.zeros((10, 10)), SPEC, 0.0, 0.0)
    with pytest.raises(ValueError, match="range"):
        depth_map_from_blobs(SPEC, (), (1.0,))
