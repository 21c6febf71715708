"""A real lens: an OpenCV calibration read from cv2.FileStorage YAML/JSON, and detection pixels
undistorted before bearings -- checked on SITL frames given a known barrel distortion."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from sitl.render import CameraRenderer
from sitl.world import Cylinder, World
from vision.calibration import (
    CameraCalibration,
    distortion_maps,
    load_calibration,
    save_calibration,
    undistort_pixels,
)
from vision.camera import CameraSpec
from vision.frames import wrap_pi
from vision.geometry import obstacle_edge_bearings
from vision.segmentation import SegmentationConfig, SegmentationMode, segment

SPEC = CameraSpec(320, 240, math.radians(70.0), 0.0, 0.0)
# A wide lens with strong barrel distortion, its principal point off centre, as calibrated.
K = np.array([[SPEC.focal_px * 1.02, 0.0, 163.5], [0.0, SPEC.focal_px * 1.02, 117.0],
              [0.0, 0.0, 1.0]])
DISTORTION = np.array([-0.32, 0.11, 0.001, -0.0015, -0.015])
LENS = CameraCalibration(K, DISTORTION, SPEC.width_px, SPEC.height_px)


@pytest.mark.parametrize("suffix", [".yaml", ".json"])
def test_a_calibration_round_trips_through_cv2_filestorage(tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"lens{suffix}"
    save_calibration(path, LENS)
    loaded = load_calibration(path)
    np.testing.assert_allclose(loaded.camera_matrix, K)
    np.testing.assert_allclose(loaded.distortion, DISTORTION)
    assert (loaded.width_px, loaded.height_px) == (320, 240)


def test_bad_calibration_files_are_refused_naming_the_problem(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="not found"):
        load_calibration(tmp_path / "none.yaml")
    no_k = tmp_path / "no_k.yaml"
    no_k.write_text("%YAML:1.0\n---\nimage_width: 320\nimage_height: 240\n")
    with pytest.raises(ValueError, match="no camera_matrix"):
        load_calibration(no_k)
    garbage = tmp_path / "garbage.yaml"
    garbage.write_text("this is : not [ yaml")
    with pytest.raises(ValueError, match=r"garbage\.yaml"):
        load_calibration(garbage)
    with pytest.raises(ValueError, match="distortion_coefficients must be"):
        CameraCalibration(K, np.array([0.1, 0.2, 0.3]), 320, 240)


def test_undistortion_inverts_the_lens_model() -> None:
    """cv2.projectPoints through the lens, then undistort_pixels: the ideal pinhole's pixels."""
    rng = np.random.default_rng(2)
    ideal = rng.uniform([10.0, 10.0], [310.0, 230.0], size=(50, 2))
    cx, cy = SPEC.principal_point_px
    rays = np.column_stack([(ideal[:, 0] - cx) / SPEC.focal_px,
                            (ideal[:, 1] - cy) / SPEC.focal_px, np.ones(len(ideal))])
    real, _ = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), K, DISTORTION)
    np.testing.assert_allclose(undistort_pixels(LENS, real.reshape(-1, 2), SPEC), ideal,
                               atol=1e-3)


def _tangent_bearings(cyl: Cylinder) -> tuple[float, float]:
    rng = math.hypot(cyl.north_m, cyl.east_m)
    centre = wrap_pi(math.atan2(cyl.east_m, cyl.north_m))
    half = math.asin(cyl.radius_m / rng)
    return centre - half, centre + half


@pytest.mark.parametrize("east_m", [-22.0, 14.0, 26.0])
def test_bearings_match_the_truth_after_undistortion_and_miss_it_without(east_m: float) -> None:
    cyl = Cylinder(60.0, east_m, 3.0, 80.0)
    frame = CameraRenderer(World(obstacles=(cyl,)), SPEC).render(
        np.array([0.0, 0.0, -40.0]), 0.0, 0.0, 0.0, with_mask=False)
    map_u, map_v = distortion_maps(LENS, SPEC)
    seen = cv2.remap(frame.image_bgr, map_u, map_v, cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_CONSTANT)
    blobs = segment(seen, SegmentationConfig(mode=SegmentationMode.TARGET, min_area_px=20))
    assert blobs
    pixels = blobs[0].pixels_uv
    truth = np.array(_tangent_bearings(cyl))
    pixel_rad = SPEC.hfov_rad / SPEC.width_px
    corrected = np.array(obstacle_edge_bearings(SPEC, undistort_pixels(LENS, pixels, SPEC),
                                                0.0, 0.0))
    raw = np.array(obstacle_edge_bearings(SPEC, pixels, 0.0, 0.0))
    assert np.all(np.abs(corrected - truth) < 1.5 * pixel_rad), (corrected, truth)
    assert np.max(np.abs(raw - truth)) > 3.0 * pixel_rad, (raw, truth)
