"""Scan lines (eq 3.23, re-derived) and the gap choice of Algorithms 1 and 2."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vision.camera import CameraSpec, project_points_ned
from vision.geometry import bearing_elevation_from_pixels
from vision.scan import (
    DecisionKind,
    GapConfig,
    ScanObstacle,
    candidate_gaps,
    decide_constant_altitude,
    decide_variable_altitude,
    depth_from_time_to_collision,
    depth_map_from_blobs,
    obstacles_on_line,
    sample_scan_line,
    scan_line_rows,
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


def wall_depth(range_m: float, half_width_rad: float, top_elev_rad: float,
               centre_rad: float = 0.0) -> np.ndarray:
    depth = np.full((480, 640), np.inf)
    inside = (np.abs(BEARING - centre_rad) < half_width_rad) & (top_elev_rad > ELEVATION)
    depth[inside] = range_m
    return depth


def test_clear_path_returns_clear() -> None:
    depth = wall_depth(40.0, 0.05, 0.1, centre_rad=0.4)  # off to the right, out of the corridor
    assert decide_constant_altitude(depth, SPEC, 0.0, 0.0, GapConfig()).kind is DecisionKind.CLEAR


def test_algorithm_1_chooses_the_feasible_gap_with_smallest_heading_change() -> None:
    depth = wall_depth(50.0, 0.06, 0.2, centre_rad=-0.02)
    depth = np.minimum(depth, wall_depth(50.0, 0.05, 0.2, centre_rad=0.25))
    cfg = GapConfig(min_separation_m=6.0)
    decision = decide_constant_altitude(depth, SPEC, 0.0, 0.0, cfg)
    assert decision.kind is DecisionKind.AVOID and decision.gap is not None
    scan = sample_scan_line(depth, SPEC, 0.0, 0.0)
    gaps = candidate_gaps(obstacles_on_line(scan, cfg.safe_distance_m), cfg)
    feasible = [g for g in gaps if g.width_m > cfg.min_separation_m]
    assert len(gaps) == 3
    assert decision.gap.cost == min(abs(g.midpoint_bearing_rad) for g in feasible)
    # The gap between the two obstacles (about 0.17 rad, 8.5 m) beats going round the outside.
    assert decision.gap.left.right_bearing_rad == pytest.approx(0.04, abs=0.005)
    assert decision.gap.right.left_bearing_rad == pytest.approx(0.20, abs=0.005)


def test_algorithm_1_rejects_a_gap_narrower_than_the_minimum_separation() -> None:
    depth = np.minimum(wall_depth(50.0, 0.06, 0.2, -0.02), wall_depth(50.0, 0.05, 0.2, 0.12))
    decision = decide_constant_altitude(depth, SPEC, 0.0, 0.0, GapConfig(min_separation_m=6.0))
    assert decision.gap is not None
    assert decision.gap.width_m > 6.0
    assert decision.gap.left.right_bearing_rad != pytest.approx(0.04, abs=0.005)


def test_algorithm_2_climbs_over_a_low_wide_wall_and_detours_when_climb_is_limited() -> None:
    depth = wall_depth(40.0, 0.6, math.radians(3.0))
    offsets = (math.radians(-5.0), math.radians(5.0), math.radians(10.0))
    climb = decide_variable_altitude(depth, SPEC, 0.0, 0.0, offsets, GapConfig())
    assert climb.kind is DecisionKind.AVOID and climb.gap is not None
    assert climb.gap.elevation_offset_rad == pytest.approx(math.radians(5.0))
    assert climb.gap.cost == pytest.approx(2 * math.radians(5.0))
    limited = decide_variable_altitude(
        depth, SPEC, 0.0, 0.0, offsets, GapConfig(max_pitch_change_rad=math.radians(4.0))
    )
    assert limited.gap is not None and limited.gap.elevation_offset_rad == 0.0
    assert abs(limited.gap.midpoint_bearing_rad) > 0.6


def test_algorithm_2_reports_no_gap_when_everything_is_blocked() -> None:
    depth = np.full((480, 640), 30.0)
    cfg = GapConfig(pseudo_offset_m=4.0, min_separation_m=8.0)
    decision = decide_variable_altitude(depth, SPEC, 0.0, 0.0, (0.05, 0.1), cfg)
    assert decision.kind is DecisionKind.NO_GAP


def test_depth_map_from_rendered_detections_and_time_to_collision_round_trip() -> None:
    render = pytest.importorskip("sitl.render")
    world_mod = pytest.importorskip("sitl.world")
    world = world_mod.World(obstacles=(
        world_mod.Cylinder(north_m=45.0, east_m=1.0, radius_m=3.0, height_m=80.0),))
    frame = render.CameraRenderer(world, SPEC).render(np.array([0.0, 0.0, -20.0]), 0.0, 0.0, 0.0)
    blobs = segment(frame.image_bgr)
    depth = depth_map_from_blobs(SPEC, blobs, (45.0,))
    decision = decide_constant_altitude(depth, SPEC, 0.0, 0.0, GapConfig())
    assert decision.kind is DecisionKind.AVOID and decision.gap is not None
    assert decision.gap.midpoint_bearing_rad < 0  # the obstacle is right of centre: go left
    ttc = np.where(np.isfinite(depth), depth / (13.0 * np.cos(BEARING)), np.inf)
    back = depth_from_time_to_collision(ttc, 13.0, SPEC, 0.0, 0.0)
    np.testing.assert_allclose(back[np.isfinite(depth)], 45.0)
    assert np.all(np.isinf(back[~np.isfinite(depth)]))


def test_obstacles_on_line_are_runs_of_near_samples() -> None:
    depth = wall_depth(50.0, 0.05, 0.2, 0.0)
    obs = obstacles_on_line(sample_scan_line(depth, SPEC, 0.0, 0.0), 70.0)
    assert len(obs) == 1 and isinstance(obs[0], ScanObstacle)
    assert obs[0].range_m == 50.0
    assert obs[0].left_bearing_rad == pytest.approx(-0.05, abs=2 / SPEC.focal_px)
    assert obstacles_on_line(sample_scan_line(depth, SPEC, 0.0, 0.0), 40.0) == []


def test_bad_scan_inputs_raise_value_error() -> None:
    with pytest.raises(ValueError, match="depth map shape"):
        sample_scan_line(np.zeros((10, 10)), SPEC, 0.0, 0.0)
    with pytest.raises(ValueError, match="range"):
        depth_map_from_blobs(SPEC, (), (1.0,))
