"""Scan lines of a depth map (seed eq 3.23) and the depth map built from the detections.

This module is the image side of Algorithms 1 and 2: it says which pixels form a scan line
and what depth each one sees. The gap choice itself (the decision layers) lives in
`guidance.decision_2d` and `guidance.decision_3d`; `guidance.decision_2d.scan_line_from_samples`
turns a `SampledScanLine` into their input.

Scan line (eq 3.23, derived again). The obstacles at the aircraft's altitude are those whose
rays lie in the level plane through the aircraft; at an elevation offset epsilon (a climb or
descent of the path), the plane tilted up by epsilon about the level lateral axis. A plane
through the camera centre images to a straight line: with its normal n_c in the camera frame,
n_c . ((u - cx)/f, (v - cy)/f, 1) = 0. For a forward camera this is

    v(u) = cy - tan(phi) (u - cx) + f tan(theta - epsilon) / cos(phi)        (rows down)

Errata to the printed eq 3.23, y = tan(phi)(x - S_x/2) + S_y/2 - theta S_y/phi_V cos(phi):
its y runs up from the bottom row (so the signs of both terms flip for image rows), theta
S_y/phi_V is the small-angle form of f tan(theta), and the pitch offset, a perpendicular
distance f tan(theta) from the centre, meets the vertical through the centre at
f tan(theta) / cos(phi): the printed cos(phi) multiplies where it must divide. The code uses
the plane-normal form, exact for any camera mount.

Depth is range along the ray (m). A depth or time-to-collision map is built from the
detections: every pixel of a blob carries that obstacle's range estimate; for static obstacles
a time to collision tau converts to range as rho = tau V cos(eta) (from eq 3.4).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vision.camera import CameraSpec
from vision.frames import FloatArray, rotation_ned_from_body
from vision.geometry import bearing_elevation_from_pixels
from vision.messages import Blob


def scan_line_rows(
    spec: CameraSpec, roll_rad: float, pitch_rad: float, elevation_offset_rad: float = 0.0
) -> FloatArray:
    """Row v (float, pixel-centre coordinates) of the scan line at every column u = 0..W-1.

    Exact form of eq 3.23 (module docstring): the image of the plane through the camera
    tilted up by elevation_offset_rad from the level plane; with the default 0 it is the
    line whose rays are horizontal in NED (the aircraft's altitude). Rows may fall outside
    [0, height_px) when that line is out of the frame.
    """
    ce, se = math.cos(elevation_offset_rad), math.sin(elevation_offset_rad)
    normal_level = np.array([se, 0.0, ce])
    normal_body = rotation_ned_from_body(roll_rad, pitch_rad, 0.0).T @ normal_level
    n_c = spec.rotation_camera_from_body() @ normal_body
    if abs(n_c[1]) < 1e-9:
        raise ValueError("scan plane is vertical in the image (roll near 90 deg): no scan line")
    cx, cy = spec.principal_point_px
    f = spec.focal_px
    cols = np.arange(spec.width_px, dtype=float)
    rows: FloatArray = cy - f * (n_c[0] * (cols - cx) / f + n_c[2]) / n_c[1]
    return rows


def scan_line_rows_eq_3_23(
    width_px: int, height_px: int, vfov_rad: float, roll_rad: float, pitch_rad: float
) -> FloatArray:
    """Row y(x) of the level scan line for every column x, as printed in seed eq 3.23.

    y = tan(phi) (x - S_x/2) + S_y/2 - theta S_y / phi_V cos(phi), with x counted from the
    left column and y counted upward from the bottom row (the signs of roll and pitch in
    the print only fit a y axis pointing up): image row v = (S_y - 1) - y. A small-angle
    approximation of `scan_line_rows` (pitch offset theta S_y/phi_V vs f tan(theta)), kept
    to test the print against the exact form.
    """
    x = np.arange(width_px, dtype=np.float64)
    rows: FloatArray = (
        math.tan(roll_rad) * (x - width_px / 2.0)
        + height_px / 2.0
        - pitch_rad * height_px / vfov_rad * math.cos(roll_rad)
    )
    return rows


@dataclass(frozen=True)
class SampledScanLine:
    """Depth samples along one scan line; columns whose row falls off the image are dropped.

    bearing_rad is each sample's horizontal bearing relative to the camera's mount azimuth
    (`vision.geometry.bearing_elevation_from_pixels`), ascending left to right for an
    upright camera; elevation_offset_rad is the line's angle above the horizontal.
    """

    elevation_offset_rad: float
    cols: FloatArray
    rows: FloatArray
    depth_m: FloatArray
    bearing_rad: FloatArray


def sample_scan_line(
    depth_map_m: FloatArray,
    spec: CameraSpec,
    roll_rad: float,
    pitch_rad: float,
    elevation_offset_rad: float = 0.0,
) -> SampledScanLine:
    """Read the depth map along the scan line (nearest row), with each sample's bearing."""
    if depth_map_m.shape != (spec.height_px, spec.width_px):
        raise ValueError(
            f"depth map shape {depth_map_m.shape} != camera {(spec.height_px, spec.width_px)}"
        )
    rows = scan_line_rows(spec, roll_rad, pitch_rad, elevation_offset_rad)
    cols = np.arange(spec.width_px, dtype=float)
    r_int = np.rint(rows)
    inside = (r_int >= 0) & (r_int < spec.height_px)
    cols, rows, r_int = cols[inside], rows[inside], r_int[inside].astype(int)
    depth = depth_map_m[r_int, cols.astype(int)].astype(float)
    if cols.size:
        bearing, _ = bearing_elevation_from_pixels(
            spec, np.column_stack([cols, rows]), roll_rad, pitch_rad
        )
    else:
        bearing = np.zeros(0)
    return SampledScanLine(elevation_offset_rad, cols, rows, depth, bearing)


def depth_map_from_blobs(
    spec: CameraSpec, blobs: tuple[Blob, ...], ranges_m: tuple[float, ...]
) -> FloatArray:
    """Depth map (H, W): +inf everywhere but the blobs' pixels, which carry their range."""
    if len(blobs) != len(ranges_m):
        raise ValueError(f"{len(blobs)} blobs but {len(ranges_m)} ranges")
    depth = np.full((spec.height_px, spec.width_px), np.inf)
    for blob, rng in zip(blobs, ranges_m, strict=True):
        if not (math.isfinite(rng) and rng > 0):
            raise ValueError(f"obstacle range must be finite and > 0, got {rng}")
        px = blob.pixels_uv.astype(int)
        inside = (px[:, 0] >= 0) & (px[:, 0] < spec.width_px) & (px[:, 1] >= 0) & (
            px[:, 1] < spec.height_px
        )
        px = px[inside]
        depth[px[:, 1], px[:, 0]] = np.minimum(depth[px[:, 1], px[:, 0]], rng)
    return depth


def depth_from_time_to_collision(
    ttc_map_s: FloatArray, airspeed_mps: float, spec: CameraSpec, roll_rad: float,
    pitch_rad: float,
) -> FloatArray:
    """Depth map from a time-to-collision map for static obstacles: rho = tau V cos(eta)."""
    if ttc_map_s.shape != (spec.height_px, spec.width_px):
        raise ValueError("time-to-collision map does not match the camera size")
    if not (math.isfinite(airspeed_mps) and airspeed_mps > 0):
        raise ValueError(f"airspeed must be finite and > 0, got {airspeed_mps}")
    vv, uu = np.mgrid[0 : spec.height_px, 0 : spec.width_px]
    bearing, _ = bearing_elevation_from_pixels(
        spec, np.column_stack([uu.ravel(), vv.ravel()]).astype(float), roll_rad, pitch_rad
    )
    closing = airspeed_mps * np.cos(bearing.reshape(ttc_map_s.shape))
    with np.errstate(invalid="ignore"):
        depth = np.where(
            np.isfinite(ttc_map_s) & (ttc_map_s > 0) & (closing > 0), ttc_map_s * closing, np.inf
        )
    return np.asarray(depth, dtype=np.float64)
