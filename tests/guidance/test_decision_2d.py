"""Constant-altitude decision layer (seed Algorithm 1, eq 3.23)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from guidance.decision_2d import (
    DecisionConfig,
    DecisionMode,
    ScanLine,
    decide_2d,
    find_obstacles,
    gaps_between,
    scan_line_from_samples,
    with_pseudo_obstacles,
)
from guidance.two_obstacles import TwoObstacleGains
from vision.camera import CameraSpec
from vision.geometry import bearing_elevation_from_pixels
from vision.scan import depth_map_from_blobs, sample_scan_line
from vision.segmentation import segment

BEARINGS = np.linspace(-0.5, 0.5, 201)
CONFIG = DecisionConfig()
LAW = TwoObstacleGains()


def _scan(circles: list[tuple[float, float, float]], elevation_rad: float = 0.0) -> ScanLine:
    """Ray-cast circles (x forward, y right, radius) from the origin along BEARINGS."""
    depth = np.full(BEARINGS.shape, np.inf)
    for cx, cy, r in circles:
        ux, uy = np.cos(BEARINGS), np.sin(BEARINGS)
        along = ux * cx + uy * cy
        disc = along**2 - (cx**2 + cy**2 - r**2)
        hit = (disc >= 0.0) & (along > 0.0)
        t = along - np.sqrt(np.where(hit, disc, 0.0))
        depth = np.where(hit & (t < depth), t, depth)
    return ScanLine(BEARINGS, depth, elevation_rad)


def test_clear_path_stays_on_mission() -> None:
    decision = decide_2d(_scan([(40.0, 18.0, 4.0)]), 0.0, CONFIG, LAW)
    assert decision.mode is DecisionMode.MISSION
    assert decision.roll_rad is None
    assert len(decision.obstacles) == 1  # seen, but not on the path


def test_far_obstacle_beyond_safe_distance_is_ignored() -> None:
    decision = decide_2d(_scan([(CONFIG.safe_distance_m + 20.0, 0.0, 5.0)]), 0.0, CONFIG, LAW)
    assert decision.mode is DecisionMode.MISSION


def test_single_obstacle_right_of_path_passes_left_via_pseudo_obstacle() -> None:
    decision = decide_2d(_scan([(40.0, 2.0, 5.0)]), 0.0, CONFIG, LAW)
    assert decision.mode is DecisionMode.GAP
    assert decision.gap is not None
    obstacle = decision.obstacles[0]
    # the gap's right side is the obstacle's left edge; its left side the pseudo-obstacle
    assert decision.gap.right == obstacle.left
    assert decision.gap.width_m == pytest.approx(CONFIG.pseudo_offset_m)
    assert decision.gap.midpoint_bearing_rad < obstacle.left.bearing_rad
    assert decision.roll_rad is not None and decision.roll_rad < 0.0  # turn left


def test_wide_central_gap_is_preferred_and_flown_wings_level() -> None:
    decision = decide_2d(_scan([(40.0, -10.0, 4.0), (40.0, 10.0, 4.0)]), 0.01, CONFIG, LAW)
    assert decision.mode is DecisionMode.GAP
    assert decision.gap is not None
    assert abs(decision.gap.midpoint_bearing_rad) < 0.01
    assert decision.gap.width_m > CONFIG.min_gap_m
    assert decision.roll_rad == pytest.approx(0.0, abs=0.02)


def test_gap_narrower_than_minimum_is_skipped() -> None:
    # 5 m of free space between the posts: below delta_d_hmin = 8 m
    decision = decide_2d(_scan([(40.0, -6.5, 4.0), (40.0, 6.5, 4.0)]), 0.0, CONFIG, LAW)
    assert decision.mode is DecisionMode.GAP
    assert decision.gap is not None
    assert decision.gap.width_m == pytest.approx(CONFIG.pseudo_offset_m)
    assert abs(decision.gap.midpoint_bearing_rad) > 0.2


def test_smallest_heading_change_wins_by_absolute_bearing() -> None:
    # a gap a little right beats a gap far left (the seed's signed comparison would not)
    circles = [(40.0, -16.0, 3.0), (40.0, -1.0, 3.0), (40.0, 14.0, 3.0)]
    decision = decide_2d(_scan(circles), 0.0, CONFIG, LAW)
    assert decision.gap is not None
    assert decision.gap.midpoint_bearing_rad > 0.0
    gaps = gaps_between(with_pseudo_obstacles(list(decision.obstacles), CONFIG.pseudo_offset_m))
    feasible = [
        g
        for g in gaps
        if g.width_m > CONFIG.min_gap_m
        and abs(g.midpoint_bearing_rad) <= CONFIG.max_gap_bearing_rad
    ]
    assert min(g.midpoint_bearing_rad for g in feasible) < 0.0  # a left gap existed
    assert min(feasible, key=lambda g: abs(g.midpoint_bearing_rad)) == decision.gap


def test_wall_filling_view_falls_back_to_max_roll_and_climb() -> None:
    depths = np.full(BEARINGS.shape, 30.0)
    decision = decide_2d(ScanLine(BEARINGS, depths), 0.0, CONFIG, LAW)
    assert decision.mode is DecisionMode.NO_GAP
    assert decision.climb_requested
    assert decision.roll_rad is not None
    assert abs(decision.roll_rad) == CONFIG.roll_limit_rad


def test_pseudo_obstacles_sit_beside_outer_edges_at_their_depth() -> None:
    obstacles = find_obstacles(_scan([(35.0, -5.0, 3.0), (45.0, 9.0, 3.0)]), 60.0)
    padded = with_pseudo_obstacles(obstacles, 15.0)
    assert [o.pseudo for o in padded] == [True, False, False, True]
    for pseudo, edge in ((padded[0], obstacles[0].left), (padded[-1], obstacles[-1].right)):
        p = pseudo.left
        assert p.range_m == pytest.approx(math.hypot(edge.range_m, 15.0))
        assert p.range_m * math.cos(p.bearing_rad - edge.bearing_rad) == pytest.approx(edge.range_m)
    assert padded[0].left.bearing_rad < obstacles[0].left.bearing_rad
    assert padded[-1].right.bearing_rad > obstacles[-1].right.bearing_rad


def test_nan_depth_is_no_return_and_negative_depth_refused() -> None:
    depths = np.full(BEARINGS.shape, np.nan)
    assert not find_obstacles(ScanLine(BEARINGS, depths), 60.0)
    with pytest.raises(ValueError, match="depths_m"):
        ScanLine(BEARINGS, np.full(BEARINGS.shape, -1.0))
    with pytest.raises(ValueError, match="ascending"):
        ScanLine(BEARINGS[::-1], np.full(BEARINGS.shape, 1.0))
    with pytest.raises(ValueError, match="pseudo_offset_m"):
        DecisionConfig(min_gap_m=10.0, pseudo_offset_m=5.0)


@settings(max_examples=100, deadline=None)
@given(
    circles=st.lists(
        st.tuples(st.floats(5.0, 80.0), st.floats(-40.0, 40.0), st.floats(0.5, 8.0)),
        max_size=6,
    ),
    path=st.floats(-0.4, 0.4),
)
def test_decision_always_finite_and_within_limits(
    circles: list[tuple[float, float, float]], path: float
) -> None:
    assume(all(math.hypot(cx, cy) > r for cx, cy, r in circles))  # aircraft outside them
    decision = decide_2d(_scan(circles), path, CONFIG, LAW)
    if decision.mode is DecisionMode.MISSION:
        assert decision.roll_rad is None
        return
    assert decision.roll_rad is not None
    assert math.isfinite(decision.roll_rad)
    assert abs(decision.roll_rad) <= CONFIG.roll_limit_rad
    if decision.mode is DecisionMode.GAP:
        assert decision.gap is not None
        assert decision.gap.width_m > CONFIG.min_gap_m
        assert abs(decision.gap.midpoint_bearing_rad) <= CONFIG.max_gap_bearing_rad


SPEC = CameraSpec(640, 480, math.radians(60.0))


def _wall_depth_map(range_m: float, half_width_rad: float, centre_rad: float) -> np.ndarray:
    """Depth map of a wall range_m away over |bearing - centre| < half_width, to 0.2 rad up."""
    vv, uu = np.mgrid[0 : SPEC.height_px, 0 : SPEC.width_px]
    pixels = np.column_stack([uu.ravel(), vv.ravel()]).astype(float)
    bearing, elevation = (a.reshape(vv.shape) for a in bearing_elevation_from_pixels(
        SPEC, pixels, 0.0, 0.0))
    inside = (np.abs(bearing - centre_rad) < half_width_rad) & (elevation < 0.2)
    return np.where(inside, range_m, np.inf)


def test_sampled_scan_line_obstacles_are_runs_of_near_pixels() -> None:
    line = scan_line_from_samples(sample_scan_line(_wall_depth_map(50.0, 0.05, 0.0), SPEC, 0, 0))
    obstacles = find_obstacles(line, 70.0)
    assert len(obstacles) == 1
    assert obstacles[0].nearest_m == 50.0
    assert obstacles[0].left.bearing_rad == pytest.approx(-0.05, abs=2 / SPEC.focal_px)
    assert obstacles[0].right.bearing_rad == pytest.approx(0.05, abs=2 / SPEC.focal_px)
    assert find_obstacles(line, 40.0) == []
    off_path = sample_scan_line(_wall_depth_map(40.0, 0.05, 0.4), SPEC, 0.0, 0.0)
    assert decide_2d(scan_line_from_samples(off_path), 0.0, CONFIG, LAW).mode is (
        DecisionMode.MISSION
    )


def test_scan_line_out_of_the_frame_is_refused() -> None:
    # pitched up past half the vertical field of view: the level line is below the image
    samples = sample_scan_line(np.full((480, 640), np.inf), SPEC, 0.0, 0.6)
    assert samples.depth_m.size == 0
    with pytest.raises(ValueError, match="length >= 2"):
        scan_line_from_samples(samples)


def test_rendered_obstacle_right_of_centre_is_passed_on_the_left() -> None:
    render = pytest.importorskip("sitl.render")
    world_mod = pytest.importorskip("sitl.world")
    world = world_mod.World(obstacles=(
        world_mod.Cylinder(north_m=45.0, east_m=1.0, radius_m=3.0, height_m=80.0),))
    frame = render.CameraRenderer(world, SPEC).render(np.array([0.0, 0.0, -20.0]), 0.0, 0.0, 0.0)
    depth = depth_map_from_blobs(SPEC, segment(frame.image_bgr), (45.0,))
    line = scan_line_from_samples(sample_scan_line(depth, SPEC, 0.0, 0.0))
    decision = decide_2d(line, 0.0, CONFIG, LAW)
    assert decision.mode is DecisionMode.GAP and decision.gap is not None
    assert decision.gap.midpoint_bearing_rad < 0.0
    assert decision.roll_rad is not None and decision.roll_rad < 0.0
