"""From a segmented blob to the estimator's `BearingMeasurement` (the front end's last step).

Bearing: for an obstacle (a vertical cylinder), the middle of its two edge bearings -- the
tangent lines sit symmetrically about the centre's bearing (eq 3.6); for a ground target,
the bearing of the blob's centroid. Angular size: the difference of the edge bearings
(for `RangeBearingEkf`'s size measurement and for looming). Bearing rate: the difference
with the previous measurement of the same object over the capture-time difference, as the
seed measures eta_dot "from movement in the image plane". Noise standard deviations come
from the pixel noise through the focal length.
"""

from __future__ import annotations

import math

from vision.camera import CameraSpec
from vision.geometry import bearing_elevation_from_pixel, obstacle_edge_bearings
from vision.messages import BearingMeasurement, Blob


def bearing_measurement_from_blob(
    spec: CameraSpec,
    blob: Blob,
    capture_time_s: float,
    roll_rad: float,
    pitch_rad: float,
    previous: BearingMeasurement | None = None,
    object_index: int = 0,
    pixel_noise_px: float = 1.0,
    use_centroid: bool = False,
) -> BearingMeasurement:
    """The measurement of one blob captured at capture_time_s under the given attitude."""
    if not (math.isfinite(pixel_noise_px) and pixel_noise_px > 0):
        raise ValueError(f"pixel_noise_px must be finite and > 0, got {pixel_noise_px}")
    left, right = obstacle_edge_bearings(spec, blob.pixels_uv, roll_rad, pitch_rad)
    if use_centroid:
        bearing, _ = bearing_elevation_from_pixel(
            spec, blob.centroid_uv[0], blob.centroid_uv[1], roll_rad, pitch_rad
        )
    else:
        bearing = 0.5 * (left + right)
    pixel_rad = pixel_noise_px / spec.focal_px
    rate = None
    rate_std = 0.05
    if previous is not None and previous.object_index == object_index:
        dt = capture_time_s - previous.capture_time_s
        if dt > 0:
            rate = math.remainder(bearing - previous.bearing_rad, 2 * math.pi) / dt
            rate_std = math.sqrt(2.0) * pixel_rad / dt
    size = right - left
    return BearingMeasurement(
        capture_time_s=capture_time_s,
        bearing_rad=bearing,
        bearing_std_rad=pixel_rad,
        bearing_rate_radps=rate,
        bearing_rate_std_radps=rate_std,
        size_rad=size if size > 0 else None,
        size_std_rad=math.sqrt(2.0) * pixel_rad,
        object_index=object_index,
    )
