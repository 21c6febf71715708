"""Pinhole camera model shared by the SITL renderer and the ground-station vision.

Frames: the camera frame is x right, y down, z along the optical axis (OpenCV's).
A camera is mounted on the body at an azimuth (0 forward, +pi/2 out of the right
wing) and a depression below the body x-y plane (seed 4.2: the side camera looks
30 deg down). Pixel (u, v) = (column, row), integer values at pixel centres, the
principal point at the image centre.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vision.frames import FloatArray, rotation_ned_from_body


@dataclass(frozen=True)
class CameraSpec:
    """Geometry of one camera: image size, horizontal field of view and mount angles."""

    width_px: int = 640
    height_px: int = 480
    hfov_rad: float = math.radians(60.0)
    azimuth_rad: float = 0.0
    depression_rad: float = 0.0

    def __post_init__(self) -> None:
        if self.width_px < 2 or self.height_px < 2:
            raise ValueError(
                f"camera size must be at least 2x2 px, got {self.width_px}x{self.height_px}"
            )
        if not (0.0 < self.hfov_rad < math.pi) or not math.isfinite(self.hfov_rad):
            raise ValueError(f"hfov must be in (0, 180) deg, got {math.degrees(self.hfov_rad)} deg")
        for name in ("azimuth_rad", "depression_rad"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"camera {name} must be finite")
        if abs(self.depression_rad) >= math.pi / 2:
            raise ValueError("camera depression must be within (-90, 90) deg")

    @property
    def focal_px(self) -> float:
        """Focal length in pixels, f = (W / 2) / tan(hfov / 2)."""
        return (self.width_px / 2.0) / math.tan(self.hfov_rad / 2.0)

    @property
    def vfov_rad(self) -> float:
        """Vertical field of view, 2 atan((H / 2) / f) (seed eq 4.9 uses its half)."""
        return 2.0 * math.atan((self.height_px / 2.0) / self.focal_px)

    @property
    def principal_point_px(self) -> tuple[float, float]:
        """(cx, cy): the image centre in pixel-centre coordinates."""
        return (self.width_px - 1) / 2.0, (self.height_px - 1) / 2.0

    def intrinsics(self) -> FloatArray:
        """The 3x3 intrinsic matrix K."""
        cx, cy = self.principal_point_px
        f = self.focal_px
        return np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])

    def rotation_camera_from_body(self) -> FloatArray:
        """Rows are the camera's right, down and optical axes expressed in the body frame."""
        ca, sa = math.cos(self.azimuth_rad), math.sin(self.azimuth_rad)
        cd, sd = math.cos(self.depression_rad), math.sin(self.depression_rad)
        optical = np.array([cd * ca, cd * sa, sd])
        right = np.array([-sa, ca, 0.0])
        down = np.cross(optical, right)
        return np.vstack([right, down, optical])


def rotation_camera_from_ned(
    spec: CameraSpec, roll_rad: float, pitch_rad: float, yaw_rad: float
) -> FloatArray:
    """Rotation taking NED vectors into the camera frame for the given aircraft attitude."""
    return spec.rotation_camera_from_body() @ rotation_ned_from_body(roll_rad, pitch_rad, yaw_rad).T


def project_points_ned(
    spec: CameraSpec,
    points_ned: FloatArray,
    position_ned: FloatArray,
    roll_rad: float,
    pitch_rad: float,
    yaw_rad: float,
) -> tuple[FloatArray, FloatArray]:
    """Project N world points (N, 3) to pixels (N, 2); also return their depth (N,) along the axis.

    Points with depth <= 0 are behind the camera: their pixels are NaN.
    """
    pts = np.atleast_2d(np.asarray(points_ned, dtype=float))
    r_cn = rotation_camera_from_ned(spec, roll_rad, pitch_rad, yaw_rad)
    cam = (pts - np.asarray(position_ned, dtype=float)) @ r_cn.T
    depth = cam[:, 2]
    cx, cy = spec.principal_point_px
    f = spec.focal_px
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(depth > 0, cx + f * cam[:, 0] / depth, np.nan)
        v = np.where(depth > 0, cy + f * cam[:, 1] / depth, np.nan)
    return np.column_stack([u, v]), depth


def pixel_ray_camera(spec: CameraSpec, u_px: float, v_px: float) -> FloatArray:
    """Unit vector in the camera frame through pixel (u, v)."""
    cx, cy = spec.principal_point_px
    ray = np.array([(u_px - cx) / spec.focal_px, (v_px - cy) / spec.focal_px, 1.0])
    unit: FloatArray = ray / np.linalg.norm(ray)
    return unit


def pixel_ray_ned(
    spec: CameraSpec, u_px: float, v_px: float, roll_rad: float, pitch_rad: float, yaw_rad: float
) -> FloatArray:
    """Unit vector in NED through pixel (u, v) for the given aircraft attitude."""
    r_cn = rotation_camera_from_ned(spec, roll_rad, pitch_rad, yaw_rad)
    ray: FloatArray = r_cn.T @ pixel_ray_camera(spec, u_px, v_px)
    return ray
