"""Colour segmentation: the right pixels of every red object, in synthetic and SITL frames."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vision.camera import CameraSpec, project_points_ned
from vision.segmentation import (
    RED,
    ColourThreshold,
    SegmentationConfig,
    SegmentationMode,
    clean_mask,
    colour_mask,
    segment,
    segmentation_mask,
)

SPEC = CameraSpec(640, 480, math.radians(60.0))


def textured_background(rng: np.random.Generator, spec: CameraSpec = SPEC) -> np.ndarray:
    """Blue-grey sky over a green/brown noisy ground (no pixel is red)."""
    h, w = spec.height_px, spec.width_px
    img = np.zeros((h, w, 3), dtype=np.uint8)
    img[: h // 2] = (190, 170, 150)
    ground = np.empty((h - h // 2, w, 3))
    mix = rng.random((h - h // 2, w))[..., None]
    green, brown = np.array([50, 140, 60]), np.array([40, 80, 120])
    ground[:] = mix * green + (1 - mix) * brown
    ground += rng.normal(0, 12, ground.shape)
    img[h // 2 :] = np.clip(ground, 0, 255).astype(np.uint8)
    return img


def cylinder_polygon(
    north: float, east: float, radius: float, height: float, spec: CameraSpec = SPEC
) -> np.ndarray:
    """Convex hull (pixels) of a vertical cylinder seen from 50 m altitude flying north."""
    ang = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    ring = np.column_stack([north + radius * np.cos(ang), east + radius * np.sin(ang)])
    pts = np.vstack(
        [np.column_stack([ring, np.zeros(64)]), np.column_stack([ring, -height * np.ones(64)])]
    )
    uv, depth = project_points_ned(spec, pts, np.array([0.0, 0.0, -50.0]), 0.0, 0.0, 0.0)
    assert np.all(depth > 0)
    return cv2.convexHull(np.round(uv * 16).astype(np.int32))


def iou(a: np.ndarray, b: np.ndarray) -> float:
    a, b = a > 0, b > 0
    return float((a & b).sum() / max((a | b).sum(), 1))


def test_segmentation_finds_each_synthetic_red_cylinder_with_high_iou() -> None:
    rng = np.random.default_rng(3)
    frame = textured_background(rng)
    truth = np.zeros(frame.shape[:2], dtype=np.uint8)
    cylinders = [(120.0, -30.0, 3.0, 60.0), (90.0, 5.0, 2.0, 70.0), (150.0, 40.0, 4.0, 80.0)]
    for n, e, r, h in cylinders:
        hull = cylinder_polygon(n, e, r, h)
        cv2.fillConvexPoly(frame, hull, (30, 30, 200), lineType=cv2.LINE_8, shift=4)
        cv2.fillConvexPoly(truth, hull, 255, lineType=cv2.LINE_8, shift=4)
    blobs = segment(frame)
    assert len(blobs) == 3
    assert [b.left_col for b in blobs] == sorted(b.left_col for b in blobs)
    assert iou(segmentation_mask(frame), truth) > 0.97


def test_target_mode_returns_only_the_largest_patch() -> None:
    frame = np.full((100, 200, 3), 90, dtype=np.uint8)
    cv2.rectangle(frame, (10, 10), (20, 20), (0, 0, 220), -1)
    cv2.rectangle(frame, (100, 30), (140, 70), (0, 0, 220), -1)
    blobs = segment(frame, SegmentationConfig(mode=SegmentationMode.TARGET))
    assert len(blobs) == 1
    assert blobs[0].area_px == 41 * 41
    assert blobs[0].bbox_uvwh == (100, 30, 41, 41)
    assert blobs[0].centroid_uv == pytest.approx((120.0, 50.0))


def test_red_hue_wrap_keeps_both_sides_of_zero_hue() -> None:
    frame = np.zeros((40, 80, 3), dtype=np.uint8)
    hsv = np.array([[[3, 220, 200], [176, 220, 200]]], dtype=np.uint8)
    bgr = cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)
    frame[:, :40] = bgr[0, 0]
    frame[:, 40:] = bgr[0, 1]
    assert colour_mask(frame, RED).all()
    only_low = ColourThreshold(hue_ranges=((0, 10),))
    assert colour_mask(frame, only_low)[:, :40].all()
    assert not colour_mask(frame, only_low)[:, 40:].any()


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 8), st.integers(0, 5), st.integers(3, 12),
                          st.integers(3, 12)), min_size=1, max_size=6, unique_by=lambda t: t[0]))
def test_every_separated_red_rectangle_is_one_blob_with_its_exact_area(
    rects: list[tuple[int, int, int, int]],
) -> None:
    frame = np.full((120, 400, 3), (60, 120, 60), dtype=np.uint8)
    expected = []
    for slot, row, w, h in rects:
        x0, y0 = 5 + slot * 44, 5 + row * 18
        cv2.rectangle(frame, (x0, y0), (x0 + w - 1, y0 + h - 1), (20, 20, 210), -1)
        expected.append((x0, w * h, x0 + w - 1))
    blobs = segment(frame, SegmentationConfig(min_area_px=1))
    assert [(b.left_col, b.area_px, b.right_col) for b in blobs] == sorted(expected)
    for b in blobs:
        assert len(b.pixels_uv) == b.area_px


def test_small_speckle_is_removed_and_min_area_filters() -> None:
    frame = np.full((60, 60, 3), 100, dtype=np.uint8)
    frame[5, 5] = (0, 0, 255)
    cv2.rectangle(frame, (30, 30), (34, 34), (0, 0, 255), -1)
    assert len(segment(frame, SegmentationConfig(min_area_px=1))) == 1
    assert segment(frame, SegmentationConfig(min_area_px=26)) == ()


@pytest.mark.parametrize("value", [0, 255])
def test_black_and_saturated_frames_have_no_blobs(value: int) -> None:
    assert segment(np.full((48, 64, 3), value, dtype=np.uint8)) == ()


@pytest.mark.parametrize(
    "frame",
    [
        np.zeros((0, 0, 3), dtype=np.uint8),
        np.zeros((10, 10), dtype=np.uint8),
        np.zeros((10, 10, 3), dtype=np.float32),
        np.zeros((10, 10, 4), dtype=np.uint8),
    ],
)
def test_corrupt_frames_raise_value_error(frame: np.ndarray) -> None:
    with pytest.raises(ValueError, match="frame"):
        segment(frame)


def test_bad_thresholds_are_rejected() -> None:
    with pytest.raises(ValueError, match="hue range"):
        ColourThreshold(hue_ranges=((170, 190),))
    with pytest.raises(ValueError, match="min_area"):
        SegmentationConfig(min_area_px=0)


def test_segmentation_matches_sitl_renderer_mask_for_every_red_obstacle() -> None:
    render = pytest.importorskip("sitl.render")
    world_mod = pytest.importorskip("sitl.world")
    world = world_mod.World(
        obstacles=(
            world_mod.Cylinder(north_m=80.0, east_m=-12.0, radius_m=3.0, height_m=60.0),
            world_mod.Cylinder(north_m=110.0, east_m=15.0, radius_m=4.0, height_m=70.0),
            world_mod.Cylinder(north_m=60.0, east_m=30.0, radius_m=2.0, height_m=40.0,
                               color="green"),
        )
    )
    renderer = render.CameraRenderer(world, SPEC)
    frame = renderer.render(np.array([0.0, 0.0, -30.0]), math.radians(10), 0.02, 0.0)
    assert frame.mask is not None
    blobs = segment(frame.image_bgr)
    assert len(blobs) == 2
    mask = segmentation_mask(frame.image_bgr)
    for i in (0, 1):
        truth = frame.mask == renderer.obstacle_id(i)
        assert truth.sum() > 200
        labels = np.zeros_like(mask)
        for b in blobs:
            px = b.pixels_uv.astype(int)
            if truth[px[:, 1], px[:, 0]].mean() > 0.5:
                labels[px[:, 1], px[:, 0]] = 255
        assert iou(labels, truth.astype(np.uint8)) > 0.95
    assert iou(mask, ((frame.mask == 2) | (frame.mask == 3)).astype(np.uint8)) > 0.95


def test_detect_stamps_blobs_with_capture_time_and_attitude() -> None:
    from vision.segmentation import detect

    frame = np.full((60, 80, 3), 90, dtype=np.uint8)
    cv2.rectangle(frame, (10, 10), (30, 40), (0, 0, 220), -1)
    det = detect(frame, 12.5, 0.1, -0.05)
    assert det.capture_time_s == 12.5 and det.roll_rad == 0.1 and det.pitch_rad == -0.05
    assert len(det.blobs) == 1 and det.blobs[0].area_px == 21 * 31
    with pytest.raises(ValueError, match="capture_time_s"):
        detect(frame, float("nan"), 0.0, 0.0)


def _random_red_frame(seed: int, rows: int, cols: int, speckle: float) -> np.ndarray:
    """Noisy background, red speckle and red ellipses partly outside the frame."""
    rng = np.random.default_rng(seed)
    frame = rng.integers(0, 256, (rows, cols, 3), dtype=np.uint8)
    frame[rng.random((rows, cols)) < 0.6] = (60, 120, 60)
    frame[rng.random((rows, cols)) < speckle] = (0, 0, 230)
    for _ in range(int(rng.integers(0, 7))):
        centre = (int(rng.integers(-5, cols + 5)), int(rng.integers(-5, rows + 5)))
        axes = (int(rng.integers(0, 20)), int(rng.integers(0, 20)))
        cv2.ellipse(frame, centre, axes, float(rng.uniform(0, 180)), 0, 360,
                    (20, 20, int(rng.integers(150, 256))), -1)
    return frame


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 90), st.integers(1, 90), st.floats(0.0, 0.1),
       st.sampled_from([0, 1, 2, 3, 4, 5]))
def test_windowed_mask_equals_whole_frame_threshold_and_opening(
    seed: int, rows: int, cols: int, speckle: float, kernel: int
) -> None:
    """segmentation_mask thresholds only a window found on the even-pixel lattice; it must be
    the whole frame's colour_mask + opening, pixel for pixel."""
    frame = _random_red_frame(seed, rows, cols, speckle)
    cfg = SegmentationConfig(opening_kernel_px=kernel)
    expected = clean_mask(colour_mask(frame, RED), kernel)
    np.testing.assert_array_equal(segmentation_mask(frame, cfg), expected)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 90), st.integers(1, 90), st.floats(0.0, 0.1),
       st.sampled_from([0, 3, 5]), st.integers(1, 25), st.sampled_from(list(SegmentationMode)))
def test_segment_equals_whole_frame_connected_components(
    seed: int, rows: int, cols: int, speckle: float, kernel: int, min_area: int,
    mode: SegmentationMode,
) -> None:
    """The windowed labelling gives the blobs of labelling the whole cleaned mask: the same
    areas, boxes, centroids and pixels, in the same order."""
    frame = _random_red_frame(seed, rows, cols, speckle)
    mask = clean_mask(colour_mask(frame, RED), kernel)
    count, labels, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
    expected = []
    for label in range(1, count):
        x, y, w, h, area = (int(v) for v in stats[label])
        if area >= min_area:
            rows_, cols_ = np.nonzero(labels == label)
            expected.append((x, float(centroids[label, 0]), float(centroids[label, 1]), area,
                             (x, y, w, h), np.column_stack([cols_, rows_]).astype(float)))
    expected.sort(key=lambda e: (e[0], e[1]))
    if mode is SegmentationMode.TARGET and expected:
        expected = [max(expected, key=lambda e: (e[3], -e[0]))]
    blobs = segment(frame, SegmentationConfig(mode=mode, min_area_px=min_area,
                                              opening_kernel_px=kernel))
    assert len(blobs) == len(expected)
    for blob, (x, cu, cv, area, box, pixels) in zip(blobs, expected, strict=True):
        assert (blob.left_col, blob.area_px, blob.bbox_uvwh) == (x, area, box)
        assert blob.right_col == box[0] + box[2] - 1
        assert blob.centroid_uv == pytest.approx((cu, cv), abs=1e-9)
        np.testing.assert_array_equal(blob.pixels_uv, pixels)
