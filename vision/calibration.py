"""A real camera's geometry: an OpenCV calibration, and pixels undistorted onto the pinhole.

The bearing geometry (`vision.camera`, `vision.geometry`) is that of an ideal pinhole camera,
`CameraSpec`: focal length f = (W / 2) / tan(hfov / 2), principal point at the image centre, no
distortion. A real lens has its own camera matrix K (fx, fy, cx, cy) and a distortion
(Brown-Conrady: radial k1, k2, k3, tangential p1, p2, and OpenCV's longer forms), found by
calibrating it (``cv2.calibrateCamera``) and saved as ``cv2.FileStorage`` writes YAML or JSON,
under the names OpenCV's calibration sample uses: ``camera_matrix`` (3x3),
``distortion_coefficients`` (1xN), and optionally ``image_width`` / ``image_height``.

`undistort_pixels` maps detected pixels of the real image to where the ideal camera of the
spec would have seen the same rays: the normalised ray ``x = K^-1 p`` with the distortion
inverted (``cv2.undistortPoints``, iterated to convergence), re-projected with the spec's intrinsics
``K_ideal`` -- after that every bearing formula applies unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from vision.camera import CameraSpec
from vision.frames import FloatArray

_VALID_DISTORTION_LENGTHS = (4, 5, 8, 12, 14)
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-10)


@dataclass(frozen=True)
class CameraCalibration:
    """K (3x3), distortion coefficients (k1, k2, p1, p2[, k3, ...]) and the calibrated size."""

    camera_matrix: FloatArray
    distortion: FloatArray
    width_px: int
    height_px: int

    def __post_init__(self) -> None:
        k = np.asarray(self.camera_matrix, dtype=float)
        if k.shape != (3, 3) or not np.all(np.isfinite(k)):
            raise ValueError(f"camera_matrix must be a finite 3x3 matrix, got shape {k.shape}")
        if not (k[0, 0] > 0.0 and k[1, 1] > 0.0) or not np.allclose(k[2], [0.0, 0.0, 1.0]):
            raise ValueError("camera_matrix must have positive fx, fy and last row 0 0 1")
        d = np.asarray(self.distortion, dtype=float).ravel()
        if d.size not in _VALID_DISTORTION_LENGTHS or not np.all(np.isfinite(d)):
            raise ValueError(f"distortion_coefficients must be {_VALID_DISTORTION_LENGTHS} "
                             f"finite numbers, got {d.size}")
        if self.width_px < 2 or self.height_px < 2:
            raise ValueError(f"calibrated image size must be at least 2x2, got "
                             f"{self.width_px}x{self.height_px}")

    def hfov_rad(self) -> float:
        """Horizontal field of view of the calibrated pinhole, 2 atan((W / 2) / fx)."""
        return 2.0 * math.atan((self.width_px / 2.0) / float(self.camera_matrix[0][0]))


def load_calibration(path: str | Path, width_px: int | None = None,
                     height_px: int | None = None) -> CameraCalibration:
    """The calibration in `path` (YAML or JSON of cv2.FileStorage); ValueError naming what is
    missing or wrong. The size comes from the file, else from `width_px` / `height_px`."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"{p}: calibration file not found")
    try:
        storage = cv2.FileStorage(str(p), cv2.FILE_STORAGE_READ)
    except cv2.error as exc:
        raise ValueError(f"{p}: not an OpenCV calibration file: {exc}") from None
    try:
        if not storage.isOpened():
            raise ValueError(f"{p}: cannot read it as an OpenCV FileStorage (YAML/JSON)")
        k = storage.getNode("camera_matrix").mat()
        d = storage.getNode("distortion_coefficients").mat()
        if k is None:
            raise ValueError(f"{p}: no camera_matrix")
        if d is None:
            raise ValueError(f"{p}: no distortion_coefficients")
        w_node, h_node = storage.getNode("image_width"), storage.getNode("image_height")
        width = int(w_node.real()) if not w_node.empty() else width_px
        height = int(h_node.real()) if not h_node.empty() else height_px
    finally:
        storage.release()
    if width is None or height is None:
        raise ValueError(f"{p}: no image_width / image_height, and none given")
    try:
        return CameraCalibration(np.asarray(k, dtype=float), np.asarray(d, dtype=float).ravel(),
                                 width, height)
    except ValueError as exc:
        raise ValueError(f"{p}: {exc}") from None


def save_calibration(path: str | Path, calibration: CameraCalibration) -> None:
    """Write `calibration` as cv2.FileStorage does (YAML, or JSON for a .json path)."""
    storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    try:
        storage.write("image_width", calibration.width_px)
        storage.write("image_height", calibration.height_px)
        storage.write("camera_matrix", np.asarray(calibration.camera_matrix, dtype=float))
        storage.write("distortion_coefficients",
                      np.asarray(calibration.distortion, dtype=float).reshape(1, -1))
    finally:
        storage.release()


def undistort_pixels(calibration: CameraCalibration, pixels_uv: FloatArray,
                     ideal: CameraSpec) -> FloatArray:
    """Pixels (N, 2) of the real camera moved to where `ideal`'s pinhole sees the same rays:
    ``K_ideal undistort(K^-1 p)``."""
    uv = np.asarray(pixels_uv, dtype=np.float64).reshape(-1, 1, 2)
    if uv.size == 0:
        return np.zeros((0, 2))
    if (ideal.width_px, ideal.height_px) != (calibration.width_px, calibration.height_px):
        raise ValueError(f"calibration is for {calibration.width_px}x{calibration.height_px}, "
                         f"the camera is {ideal.width_px}x{ideal.height_px}")
    # Iterated to convergence: the default 5 iterations leave 0.02 px at the corners of a
    # wide lens, a tenth of the bearing budget there.
    out = cv2.undistortPoints(uv, np.asarray(calibration.camera_matrix, dtype=np.float64),
                              np.asarray(calibration.distortion, dtype=np.float64),
                              R=None, P=ideal.intrinsics(), criteria=_UNDISTORT_CRITERIA)
    result: FloatArray = np.asarray(out, dtype=float).reshape(-1, 2)
    return result


def distortion_maps(calibration: CameraCalibration,
                    ideal: CameraSpec) -> tuple[FloatArray, FloatArray]:
    """``cv2.remap`` maps that turn an image of the ideal pinhole into the one the calibrated
    camera sees: each real pixel looks up where the ideal camera saw its ray."""
    u, v = np.meshgrid(np.arange(calibration.width_px, dtype=np.float64),
                       np.arange(calibration.height_px, dtype=np.float64))
    ideal_uv = undistort_pixels(calibration, np.column_stack([u.ravel(), v.ravel()]), ideal)
    shape = (calibration.height_px, calibration.width_px)
    return (ideal_uv[:, 0].reshape(shape).astype(np.float32),
            ideal_uv[:, 1].reshape(shape).astype(np.float32))
