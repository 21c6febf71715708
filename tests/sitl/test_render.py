"""Camera rendering: pinhole geometry, occlusion, near-plane clipping and the truth mask."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from sitl.render import CameraRenderer, RenderOptions
from sitl.render_geometry import FIRST_OBJECT_ID, GROUND_ID, SKY_ID, raycast_mask
from sitl.video_sender import encode_jpeg
from sitl.world import Box, Cylinder, Target, World
from vision.camera import CameraSpec, project_points_ned

SPEC = CameraSpec(640, 480, math.radians(60.0))


@pytest.mark.parametrize(
    ("north", "east", "radius"), [(80.0, 10.0, 4.0), (40.0, -6.0, 2.5), (60.0, 0.0, 3.0)]
)
def test_cylinder_centre_and_width_match_projection(
    north: float, east: float, radius: float
) -> None:
    world = World(obstacles=(Cylinder(north, east, radius, 40.0),))
    pos = np.array([0.0, 0.0, -20.0])
    frame = CameraRenderer(world, SPEC).render(pos, 0.0, 0.0, 0.0)
    assert frame.mask is not None
    row = 240
    cols = np.flatnonzero(frame.mask[row] == FIRST_OBJECT_ID)
    uv, _ = project_points_ned(SPEC, np.array([[north, east, -20.0]]), pos, 0.0, 0.0, 0.0)
    assert abs(0.5 * (cols[0] + cols[-1]) - uv[0, 0]) < 1.0
    rho = math.hypot(north, east)
    bearing = math.atan2(east, north)
    half = math.asin(radius / rho)
    f = SPEC.focal_px
    cx = SPEC.principal_point_px[0]
    left = cx + f * math.tan(bearing - half)
    right = cx + f * math.tan(bearing + half)
    # The mask covers the pixels whose centres see the cylinder (a 48-gon: within 1 px).
    assert abs(len(cols) - (math.floor(right) - math.ceil(left) + 1)) <= 1
    # Off the axis a width grows by 1 / cos^2(bearing); on the axis it is 2 f R / range.
    assert abs(len(cols) - 2.0 * f * radius / (rho * math.cos(bearing) ** 2)) <= 2.0


def test_level_camera_sees_sky_above_and_ground_below_the_horizon() -> None:
    frame = CameraRenderer(World(), SPEC).render(np.array([0.0, 0.0, -50.0]), 0.0, 0.0, 0.3)
    assert frame.mask is not None
    assert np.all(frame.mask[:238] == SKY_ID)
    assert np.all(frame.mask[242:] == GROUND_ID)
    sky = frame.image_bgr[:200].reshape(-1, 3).mean(axis=0)
    assert sky[0] > sky[2]  # blue over red


def test_objects_behind_the_camera_or_occluded_do_not_appear() -> None:
    world = World(obstacles=(
        Cylinder(-60.0, 0.0, 5.0, 40.0),  # behind
        Box(50.0, 0.0, 10.0, 40.0, 0.0, 60.0),  # wall ahead
        Cylinder(120.0, 0.0, 5.0, 40.0),  # hidden by the wall
        Cylinder(30.0, 0.0, 2.0, 40.0),  # in front of the wall
    ))
    frame = CameraRenderer(world, SPEC).render(np.array([0.0, 0.0, -20.0]), 0.0, 0.0, 0.0)
    assert frame.mask is not None
    ids = set(np.unique(frame.mask).tolist())
    assert FIRST_OBJECT_ID + 0 not in ids
    assert FIRST_OBJECT_ID + 2 not in ids
    assert FIRST_OBJECT_ID + 1 in ids and FIRST_OBJECT_ID + 3 in ids
    # The near pole covers the centre column in front of the wall.
    assert frame.mask[240, 320] == FIRST_OBJECT_ID + 3


POSES = [
    (np.array([0.0, 0.0, -20.0]), 0.0, 0.0, 0.0),
    (np.array([-5.0, 2.0, -12.0]), 0.4, -0.2, 0.3),
    (np.array([10.0, 9.0, -8.0]), -0.3, 0.1, 1.2),  # beside a wall half behind the camera
    (np.array([30.0, -20.0, -40.0]), 0.1, -0.6, 0.5),
    (np.array([0.0, 0.0, -60.0]), 0.0, -1.2, 0.0),
]


SCENE = World(
    obstacles=(
        Box(0.0, 14.0, 200.0, 4.0, 0.0, 30.0, color="white"),
        Cylinder(60.0, -10.0, 6.0, 35.0),
        Box(90.0, 30.0, 25.0, 15.0, 0.7, 45.0),
        Box(50.0, -25.0, 8.0, 20.0, 0.0, 5.0, base_m=18.0, color="blue"),
        Cylinder(25.0, 5.0, 1.5, 12.0, color="yellow"),
    ),
    targets=(Target(40.0, 0.0, size_m=4.0), Target(20.0, -15.0, size_m=3.0, color="orange")),
)
SMALL = CameraSpec(160, 120, math.radians(70.0))


def _mask_disagreement_off_edges(
    spec: CameraSpec, position: np.ndarray, roll: float, pitch: float, yaw: float
) -> tuple[np.ndarray, np.ndarray, int]:
    frame = CameraRenderer(SCENE, spec).render(position, roll, pitch, yaw)
    exact = raycast_mask(SCENE, spec, position, roll, pitch, yaw)
    assert frame.mask is not None
    kernel = np.ones((3, 3), np.uint8)
    edges = cv2.dilate(exact, kernel) != cv2.erode(exact, kernel)
    return frame.mask, exact, int(np.sum((frame.mask != exact) & ~edges))


@settings(max_examples=40, deadline=None)
@given(
    st.floats(-60.0, 120.0), st.floats(-60.0, 60.0), st.floats(-80.0, -2.0),
    st.floats(-0.8, 0.8), st.floats(-1.3, 0.5), st.floats(-math.pi, math.pi),
)
# A target seen at a grazing angle: a sliver a few pixels high with near-horizontal edges.
@example(0.0, -15.0, -2.0, 0.25, 0.0, 0.0)
def test_rendered_mask_matches_ray_cast_mask_from_random_poses(
    north: float, east: float, down: float, roll: float, pitch: float, yaw: float
) -> None:
    position = np.array([north, east, down])
    assume(SCENE.clearance_m(position)[0] > 1.0)
    _, _, wrong = _mask_disagreement_off_edges(SMALL, position, roll, pitch, yaw)
    assert wrong == 0


@pytest.mark.parametrize("pose", POSES)
def test_rendered_mask_matches_exact_ray_cast_mask(
    pose: tuple[np.ndarray, float, float, float],
) -> None:
    position, roll, pitch, yaw = pose
    mask, exact, wrong = _mask_disagreement_off_edges(SMALL, position, roll, pitch, yaw)
    # Silhouette edges may differ by a pixel; everything off the edges must agree.
    assert wrong == 0
    assert np.mean(mask == exact) > 0.97
    for obj in np.unique(exact):
        # Edge pixels differ by rounding, so IoU only means something for larger objects.
        if obj < FIRST_OBJECT_ID or np.sum(exact == obj) < 100:
            continue
        inter = np.sum((exact == obj) & (mask == obj))
        union = np.sum((exact == obj) | (mask == obj))
        assert inter / union > 0.9


def test_faces_are_shaded_differently_and_keep_their_colour() -> None:
    world = World(obstacles=(Box(60.0, 0.0, 20.0, 20.0, math.radians(45.0), 80.0, color="red"),))
    frame = CameraRenderer(world, SPEC).render(np.array([0.0, 0.0, -20.0]), 0.0, 0.0, 0.0)
    assert frame.mask is not None
    pixels = frame.image_bgr[frame.mask == FIRST_OBJECT_ID]
    assert np.all(pixels[:, 2] > pixels[:, 1]) and np.all(pixels[:, 2] > pixels[:, 0])
    assert len({tuple(p) for p in pixels.tolist()}) == 2


def test_ground_target_appears_where_it_projects() -> None:
    world = World(targets=(Target(60.0, 0.0, size_m=6.0, velocity_east_mps=2.0),))
    renderer = CameraRenderer(world, SPEC)
    pos = np.array([0.0, 0.0, -40.0])
    frame = renderer.render(pos, 0.0, -0.6, 0.0, time_s=5.0)
    assert frame.mask is not None
    rows, cols = np.nonzero(frame.mask == renderer.target_id(0))
    uv, _ = project_points_ned(SPEC, np.array([[60.0, 10.0, 0.0]]), pos, 0.0, -0.6, 0.0)
    assert abs(cols.mean() - uv[0, 0]) < 1.5 and abs(rows.mean() - uv[0, 1]) < 1.5
    red = frame.image_bgr[rows, cols].astype(int)
    assert np.all(red[:, 2] > red[:, 1] + 50)


def test_sensor_noise_has_the_requested_spread_and_is_seeded() -> None:
    clean = CameraRenderer(World(), SPEC, RenderOptions(seed=5)).render(
        np.array([0.0, 0.0, -30.0]), 0.0, 0.0, 0.0
    )
    noisy_a = CameraRenderer(World(), SPEC, RenderOptions(noise_std=4.0, seed=5))
    noisy_b = CameraRenderer(World(), SPEC, RenderOptions(noise_std=4.0, seed=5))
    a = noisy_a.render(np.array([0.0, 0.0, -30.0]), 0.0, 0.0, 0.0).image_bgr
    b = noisy_b.render(np.array([0.0, 0.0, -30.0]), 0.0, 0.0, 0.0).image_bgr
    assert np.array_equal(a, b)
    diff = a.astype(float) - clean.image_bgr.astype(float)
    assert diff.std() == pytest.approx(4.0, rel=0.1)


def test_yaw_rate_blurs_along_image_rows_only() -> None:
    world = World(obstacles=(Box(60.0, 0.0, 2.0, 20.0, 0.0, 20.0, base_m=15.0, color="white"),))
    pos = np.array([0.0, 0.0, -20.0])
    sharp = CameraRenderer(world, SPEC).render(pos, 0.0, 0.0, 0.0).image_bgr
    blurred = CameraRenderer(world, SPEC, RenderOptions(exposure_s=0.02)).render(
        pos, 0.0, 0.0, 0.0, body_rates_radps=np.array([0.0, 0.0, 1.0])
    ).image_bgr
    gray_s = cv2.cvtColor(sharp, cv2.COLOR_BGR2GRAY).astype(float)
    gray_b = cv2.cvtColor(blurred, cv2.COLOR_BGR2GRAY).astype(float)
    # f r T = 554 * 1 * 0.02 ~ 11 px of horizontal smear; vertical edges keep their contrast.
    horizontal = np.abs(np.diff(gray_b, axis=1)).max() / np.abs(np.diff(gray_s, axis=1)).max()
    vertical = np.abs(np.diff(gray_b, axis=0)).max() / np.abs(np.diff(gray_s, axis=0)).max()
    assert horizontal < 0.3
    assert vertical > 0.8


def test_jpeg_round_trip_and_bad_inputs() -> None:
    frame = CameraRenderer(World(), SPEC).render(np.array([0.0, 0.0, -30.0]), 0.0, 0.0, 0.0)
    decoded = cv2.imdecode(np.frombuffer(encode_jpeg(frame.image_bgr, 70), np.uint8), 1)
    assert decoded is not None and decoded.shape == (480, 640, 3)
    with pytest.raises(ValueError, match="quality"):
        encode_jpeg(frame.image_bgr, 0)
    with pytest.raises(ValueError, match="far_m"):
        RenderOptions(far_m=0.1, near_m=0.2)
    with pytest.raises(ValueError, match="finite"):
        CameraRenderer(World(), SPEC).render(np.array([np.nan, 0.0, -30.0]), 0.0, 0.0, 0.0)


def test_cylinder_half_behind_the_camera_is_clipped_not_dropped() -> None:
    cyl = Cylinder(60.0, -10.0, 6.0, 35.0)
    world = World(obstacles=(cyl,))
    spec = CameraSpec(160, 120, math.radians(120.0))
    pos = np.array([60.0, -1.0, -10.0])  # abreast of the axis: half the cylinder is behind
    _, depth = project_points_ned(spec, np.array([[54.0, -10.0, -10.0], [66.0, -10.0, -10.0]]),
                                  pos, 0.0, 0.0, 0.0)
    assert depth[0] < 0.0 < depth[1]
    frame = CameraRenderer(world, spec).render(pos, 0.0, 0.0, 0.0)
    exact = raycast_mask(world, spec, pos, 0.0, 0.0, 0.0)
    assert frame.mask is not None
    kernel = np.ones((3, 3), np.uint8)
    edges = cv2.dilate(exact, kernel) != cv2.erode(exact, kernel)
    assert np.sum(exact == FIRST_OBJECT_ID) > 500
    assert np.all((frame.mask == exact) | edges)


def test_camera_offset_rotates_with_the_body() -> None:
    from sitl.render import camera_position_ned

    p = camera_position_ned(np.array([1.0, 2.0, -30.0]), 0.0, 0.0, math.pi / 2,
                            np.array([0.5, 0.0, 0.1]))
    assert p == pytest.approx([1.0, 2.5, -29.9])


@settings(max_examples=60, deadline=None)
@given(st.floats(-100.0, 250.0), st.floats(-100.0, 100.0), st.floats(-90.0, 5.0))
def test_vectorised_obstacle_distances_match_the_world(
    north: float, east: float, down: float
) -> None:
    from sitl.render_geometry import ObstacleDistances

    point = np.array([north, east, down])
    expected = SCENE.obstacle_distances_m(point)[0]
    assert ObstacleDistances(SCENE).signed_distance_m(point) == pytest.approx(
        expected, abs=1e-9
    )


@settings(max_examples=80, deadline=None)
@given(st.lists(st.tuples(st.floats(-15.0, 55.0), st.floats(-15.0, 45.0)), min_size=3,
                max_size=8), st.floats(0.0, 1.0))
def test_pixel_centre_fill_covers_exactly_the_centres_inside_the_polygon(
    points: list[tuple[float, float]], squash: float
) -> None:
    from sitl.render_geometry import fill_pixel_centres

    pts = np.array(points, dtype=np.float64)
    pts[:, 1] = 20.0 + (pts[:, 1] - 20.0) * squash  # down to slivers and flat polygons
    hull = cv2.convexHull(pts.astype(np.float32)).reshape(-1, 2).astype(float)
    mask = np.zeros((30, 40), dtype=np.uint16)
    fill_pixel_centres(mask, hull, 7)
    vv, uu = np.mgrid[0:30, 0:40]
    centres = np.column_stack([uu.ravel(), vv.ravel()]).astype(float)
    if len(hull) < 3:
        assert not mask.any()
        return
    edge = np.roll(hull, -1, axis=0) - hull
    cross = (edge[None, :, 0] * (centres[:, None, 1] - hull[None, :, 1])
             - edge[None, :, 1] * (centres[:, None, 0] - hull[None, :, 0]))
    orientation = np.sign(np.sum(hull[:, 0] * np.roll(hull[:, 1], -1)
                                 - np.roll(hull[:, 0], -1) * hull[:, 1]))
    if orientation == 0:
        return
    signed = cross * orientation
    # Centres within 1e-6 px of an edge may go either way.
    sure_in = np.all(signed > 1e-6 * np.linalg.norm(edge, axis=1), axis=1).reshape(30, 40)
    sure_out = np.any(signed < -1e-6 * np.linalg.norm(edge, axis=1), axis=1).reshape(30, 40)
    assert np.all(mask[sure_in] == 7)
    assert np.all(mask[sure_out] == 0)


def test_ground_is_textured_near_the_camera_and_fades_into_the_horizon_haze() -> None:
    renderer = CameraRenderer(World(), SPEC)
    frame = renderer.render(np.array([0.0, 0.0, -30.0]), 0.0, 0.0, 0.0, with_mask=False)
    assert frame.mask is None
    image = frame.image_bgr.astype(float)
    gray = image.mean(axis=2)
    near = gray[400:]
    # Grass and soil grain: pixel-to-pixel contrast near the camera, not a flat fill.
    assert np.abs(np.diff(near, axis=1)).mean() > 2.0
    assert near.std() > 4.0
    # Just below the horizon (ground ~3 km away, past far_m) the ground is the haze colour.
    horizon_bgr = np.array([214.0, 204.0, 196.0])
    assert np.abs(image[242:244].reshape(-1, 3).mean(axis=0) - horizon_bgr).max() < 12.0
    # Haze brightens the ground steadily towards the horizon.
    bands = [gray[r : r + 20].mean() for r in (440, 360, 300, 260)]
    assert bands == sorted(bands)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.floats(-500.0, 500.0), st.floats(-500.0, 500.0),
                          st.floats(0.2, 2000.0)), min_size=3, max_size=8),
       st.lists(st.booleans(), min_size=5, max_size=5))
def test_clipping_and_projection_on_floats_equal_the_array_versions(
        points: list[tuple[float, float, float]], use_plane: list[bool]) -> None:
    from sitl.render_geometry import clip_polygon, clip_polygon_floats

    renderer = CameraRenderer(World(), CameraSpec(320, 240, math.radians(60.0)))
    planes = renderer._planes[np.array(use_plane)]
    poly = np.array(points, dtype=float)
    clipped = clip_polygon(poly, planes)
    floats = clip_polygon_floats(poly.tolist(), planes.tolist())
    assert np.array_equal(np.array(floats, dtype=float).reshape(-1, 3), clipped)
    if len(clipped):
        # Bit for bit the same fixed-point vertices (the flights' pixels depend on it).
        assert np.array_equal(renderer._project_floats(floats), renderer._project(clipped))
