"""Pixels to angles: de-roll (seed eq 3.28), bearing and elevation (eq 3.29 with its erratum),
obstacle edge bearings (for eq 3.6-3.7), apparent size, looming and time to collision.

All functions take the camera as the shared `vision.camera.CameraSpec` (one source of truth
with the SITL renderer). Pixel coordinates are (u column, v row) with integer values at pixel
centres. Bearing eta is measured in the horizontal plane, from the camera's mount azimuth,
positive to the right; elevation is positive above the horizon.

Seed eq 3.28-3.29 are the forward-camera, zero-pitch special case: rotating the image point
(relative to the principal point) by the roll angle and taking atan(u_hat / f). Erratum:
the text prints atan(u_hat / v_hat), but its own next line defines f, the focal length in
pixels; u_hat / v_hat is not an angle of anything. `bearing_elevation_from_pixels` is the
exact version for any roll, pitch and camera mount; the two agree to rounding when pitch,
azimuth and depression are zero (tested).
"""

from __future__ import annotations

import functools
import math

import numpy as np

from vision.camera import CameraSpec
from vision.frames import FloatArray, rotation_ned_from_body


def deroll_pixel(
    spec: CameraSpec, u_px: float, v_px: float, roll_rad: float
) -> tuple[float, float]:
    """Seed eq 3.28: the image point relative to the principal point, rotated by the roll.

    Returns (u_hat, v_hat) in pixels, u_hat right and v_hat down of the principal point in a
    camera rolled back to wings level. With the body axes (x fwd, y right, z down) and a
    forward camera, the ray (f, u, v) levels to y = cos(phi) u - sin(phi) v,
    z = sin(phi) u + cos(phi) v, which is eq 3.28.
    """
    cx, cy = spec.principal_point_px
    du, dv = u_px - cx, v_px - cy
    c, s = math.cos(roll_rad), math.sin(roll_rad)
    return c * du - s * dv, s * du + c * dv


def bearing_from_pixel_seed(spec: CameraSpec, u_px: float, v_px: float, roll_rad: float) -> float:
    """Seed eq 3.29 with the erratum: eta = atan(u_hat / f), u_hat from eq 3.28.

    Exact for a forward camera at zero pitch; use `bearing_elevation_from_pixels` otherwise.
    """
    u_hat, _ = deroll_pixel(spec, u_px, v_px, roll_rad)
    return math.atan2(u_hat, spec.focal_px)


def bearing_elevation_from_pixels(
    spec: CameraSpec, pixels_uv: FloatArray, roll_rad: float, pitch_rad: float
) -> tuple[FloatArray, FloatArray]:
    """Exact horizontal bearing and elevation of the rays through N pixels (N, 2).

    The ray is taken to NED with the aircraft's roll and pitch (yaw 0, so the result is
    relative to the heading), then the camera's mount azimuth is subtracted: eta = 0 on the
    camera's own azimuth, positive clockwise seen from above (to the right).
    """
    uv = np.atleast_2d(np.asarray(pixels_uv, dtype=float))
    if uv.shape[1] != 2:
        raise ValueError(f"pixels must be (N, 2), got shape {uv.shape}")
    if not np.isfinite(uv).all():
        raise ValueError("pixel coordinates must be finite")
    cx, cy = spec.principal_point_px
    f = spec.focal_px
    rays_cam = np.empty((len(uv), 3))
    np.divide(uv[:, 0] - cx, f, out=rays_cam[:, 0])
    np.divide(uv[:, 1] - cy, f, out=rays_cam[:, 1])
    rays_cam[:, 2] = 1.0
    r_level_from_cam = rotation_ned_from_body(roll_rad, pitch_rad, 0.0) @ (
        _camera_from_body(spec).T
    )
    rays = rays_cam @ r_level_from_cam.T
    azimuth = np.arctan2(rays[:, 1], rays[:, 0]) - spec.azimuth_rad
    bearing = (azimuth + np.pi) % (2.0 * np.pi) - np.pi
    elevation = np.arctan2(-rays[:, 2], np.hypot(rays[:, 0], rays[:, 1]))
    return bearing, elevation


@functools.lru_cache(maxsize=32)
def _camera_from_body(spec: CameraSpec) -> FloatArray:
    """`spec.rotation_camera_from_body()`, read-only, computed once per camera: a frame's
    bearings need it for every blob, and the mount does not move."""
    rotation = spec.rotation_camera_from_body()
    rotation.flags.writeable = False
    return rotation


def bearing_elevation_from_pixel(
    spec: CameraSpec, u_px: float, v_px: float, roll_rad: float, pitch_rad: float
) -> tuple[float, float]:
    """Scalar form of `bearing_elevation_from_pixels`."""
    b, e = bearing_elevation_from_pixels(spec, np.array([[u_px, v_px]]), roll_rad, pitch_rad)
    return float(b[0]), float(e[0])


def obstacle_edge_bearings(
    spec: CameraSpec, pixels_uv: FloatArray, roll_rad: float, pitch_rad: float
) -> tuple[float, float]:
    """(left, right) bearings of an obstacle's silhouette edges from its segmented pixels.

    The single-obstacle law (seed eq 3.6-3.10) steers on the edge of the obstacle, not its
    centre. The edges are the extreme exact bearings of the lit pixel centres. A vertical edge
    keeps one horizontal bearing along its whole length, so roll does not smear it; a pixel
    is lit when its centre lies inside the silhouette, so the true edge lies outward of the
    extreme centre by less than one pixel's angle (by about half a pixel at zero roll, and
    by almost nothing under roll, where the tilted edge crosses many rows at different
    sub-pixel phases).
    """
    uv = np.atleast_2d(np.asarray(pixels_uv, dtype=float))
    if uv.size == 0:
        raise ValueError("obstacle has no pixels")
    bearings, _ = bearing_elevation_from_pixels(spec, uv, roll_rad, pitch_rad)
    return float(np.min(bearings)), float(np.max(bearings))


def edge_from_centre(range_m: float, bearing_rad: float, radius_m: float) -> tuple[float, float]:
    """Range and bearing (rho_hat, eta_hat) to the LEFT tangent edge of a cylinder (eq 3.6-3.7).

    From R = rho sin(eta - eta_hat) and rho_hat = rho cos(eta - eta_hat): the tangent ray is
    offset by asin(R / rho). Use -radius_m for the right edge.
    """
    if not (math.isfinite(range_m) and range_m > abs(radius_m)):
        raise ValueError(f"range {range_m} m must exceed the obstacle radius {abs(radius_m)} m")
    offset = math.asin(radius_m / range_m)
    return range_m * math.cos(offset), bearing_rad - offset


def angular_size(radius_m: float, range_m: float) -> float:
    """Full angle subtended by a cylinder or sphere of radius R at range rho: 2 asin(R / rho)."""
    if not (radius_m > 0 and math.isfinite(radius_m)):
        raise ValueError(f"radius must be finite and > 0, got {radius_m}")
    if not (math.isfinite(range_m) and range_m > radius_m):
        raise ValueError(f"range {range_m} m must exceed the radius {radius_m} m")
    return 2.0 * math.asin(radius_m / range_m)


def range_from_angular_size(radius_m: float, size_rad: float) -> float:
    """Range from a known radius and the measured full angular size: R / sin(size / 2)."""
    if not (radius_m > 0 and math.isfinite(radius_m)):
        raise ValueError(f"radius must be finite and > 0, got {radius_m}")
    if not (math.isfinite(size_rad) and 0.0 < size_rad < math.pi):
        raise ValueError(f"angular size must be in (0, pi) rad, got {size_rad}")
    return radius_m / math.sin(size_rad / 2.0)


def looming_rate(size_prev_rad: float, size_now_rad: float, dt_s: float) -> float:
    """Growth rate of the angular size between two frames dt_s apart (rad/s)."""
    if not (math.isfinite(dt_s) and dt_s > 0):
        raise ValueError(f"dt must be finite and > 0, got {dt_s}")
    if not (math.isfinite(size_prev_rad) and math.isfinite(size_now_rad)):
        raise ValueError("angular sizes must be finite")
    return (size_now_rad - size_prev_rad) / dt_s


def time_to_collision(size_rad: float, size_rate_radps: float) -> float:
    """Time to collision tau = -rho / rho_dot from looming: 2 tan(size / 2) / size_rate.

    Derivation: sin(s/2) = R/rho, so cos(s/2) s_dot / 2 = -sin(s/2) rho_dot / rho, hence
    -rho / rho_dot = 2 tan(s/2) / s_dot (the small-angle form is s / s_dot). Returns +inf
    when the object is not growing (not closing), never a negative or NaN time.
    """
    if not (math.isfinite(size_rad) and 0.0 < size_rad < math.pi):
        raise ValueError(f"angular size must be in (0, pi) rad, got {size_rad}")
    if not math.isfinite(size_rate_radps):
        raise ValueError("angular size rate must be finite")
    if size_rate_radps <= 0.0:
        return math.inf
    return 2.0 * math.tan(size_rad / 2.0) / size_rate_radps


def half_pixel_angle_rad(spec: CameraSpec) -> float:
    """The largest angle half a pixel can subtend (at the principal point): atan(0.5 / f)."""
    return math.atan(0.5 / spec.focal_px)
