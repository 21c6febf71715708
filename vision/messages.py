"""Typed, validated messages exchanged between the vision front end and the estimators.

Every message is a frozen dataclass that checks its fields in ``__post_init__``: a NaN or
infinite number, a negative area or standard deviation, an empty pixel set, is a
``ValueError`` naming the field -- bad data stops at the edge and never reaches a filter.

Angles are radians; bearing eta is positive to the right of the optical axis (house
convention); times are seconds on the ground station's clock (``capture_time_s`` is when
the camera exposed the frame, not when the result arrived).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vision.frames import FloatArray

GRAVITY_MPS2 = 9.80665


def _require_finite(owner: str, **values: float) -> None:
    for name, value in values.items():
        if not math.isfinite(value):
            raise ValueError(f"{owner}.{name} must be finite, got {value!r}")


def _require_positive(owner: str, **values: float) -> None:
    for name, value in values.items():
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f"{owner}.{name} must be finite and > 0, got {value!r}")


@dataclass(frozen=True)
class Blob:
    """One connected patch of the segmented colour, in pixel coordinates (u column, v row).

    ``left_col``/``right_col`` are the extreme columns of the patch (inclusive, pixel centres);
    ``pixels_uv`` holds every pixel of the patch, (N, 2) as (u, v), for roll-exact edge bearings.
    """

    label: int
    area_px: int
    centroid_uv: tuple[float, float]
    bbox_uvwh: tuple[int, int, int, int]
    left_col: int
    right_col: int
    pixels_uv: FloatArray

    def __post_init__(self) -> None:
        if self.area_px <= 0:
            raise ValueError(f"Blob.area_px must be > 0, got {self.area_px}")
        _require_finite("Blob", cu=self.centroid_uv[0], cv=self.centroid_uv[1])
        if self.right_col < self.left_col:
            raise ValueError("Blob.right_col must be >= left_col")
        if self.pixels_uv.ndim != 2 or self.pixels_uv.shape[1] != 2 or len(self.pixels_uv) == 0:
            raise ValueError("Blob.pixels_uv must be a non-empty (N, 2) array")


@dataclass(frozen=True)
class Detection:
    """The blobs found in one frame, with the frame's capture time and the attitude then."""

    capture_time_s: float
    blobs: tuple[Blob, ...]
    roll_rad: float = 0.0
    pitch_rad: float = 0.0

    def __post_init__(self) -> None:
        _require_finite(
            "Detection",
            capture_time_s=self.capture_time_s,
            roll_rad=self.roll_rad,
            pitch_rad=self.pitch_rad,
        )


@dataclass(frozen=True)
class BearingMeasurement:
    """A camera measurement of one object: bearing, and optionally bearing rate and angular size.

    The seed (eq 3.31) measures (eta_dot, eta); the angular size (full width subtended,
    ``size_rad``) adds range information when the object's radius is known. ``object_index``
    picks the object in a multi-object filter (0 = left, 1 = right for two obstacles).
    ``edge_sign`` -1 / +1: ``bearing_rad`` is the object's left / right edge, not its centre
    (a patch cut by the image border on the other side: its visible edge is still exact, its
    width is not, so no size goes with it).

    ``base_depression_rad``: how far below the horizontal the object's foot is seen (the
    lowest point of a cylinder standing on flat ground, its base's nearest point), from a
    camera ``camera_height_m`` above that ground. It gives range without the radius: the
    foot lies camera_height_m / tan(depression) away. None: the foot is not seen (cut by the
    border, or the object is not known to stand on the ground).
    """

    capture_time_s: float
    bearing_rad: float
    bearing_std_rad: float
    bearing_rate_radps: float | None = None
    bearing_rate_std_radps: float = 0.05
    size_rad: float | None = None
    size_std_rad: float = 0.003
    object_index: int = 0
    edge_sign: int = 0
    base_depression_rad: float | None = None
    base_depression_std_rad: float = 0.005
    camera_height_m: float = 0.0

    def __post_init__(self) -> None:
        _require_finite(
            "BearingMeasurement",
            capture_time_s=self.capture_time_s,
            bearing_rad=self.bearing_rad,
        )
        if abs(self.bearing_rad) > math.pi:
            raise ValueError(
                f"BearingMeasurement.bearing_rad outside [-pi, pi]: {self.bearing_rad}"
            )
        _require_positive(
            "BearingMeasurement",
            bearing_std_rad=self.bearing_std_rad,
            bearing_rate_std_radps=self.bearing_rate_std_radps,
            size_std_rad=self.size_std_rad,
            base_depression_std_rad=self.base_depression_std_rad,
        )
        if self.base_depression_rad is not None and not (
            math.isfinite(self.base_depression_rad) and 0.0 < self.base_depression_rad < math.pi / 2
            and math.isfinite(self.camera_height_m) and self.camera_height_m > 0.0
        ):
            raise ValueError(
                "BearingMeasurement: base_depression_rad must be in (0, pi/2) and "
                f"camera_height_m > 0, got {self.base_depression_rad}, {self.camera_height_m}")
        if self.bearing_rate_radps is not None:
            _require_finite("BearingMeasurement", bearing_rate_radps=self.bearing_rate_radps)
        if self.size_rad is not None and not (
            math.isfinite(self.size_rad) and 0.0 < self.size_rad < math.pi
        ):
            raise ValueError(f"BearingMeasurement.size_rad must be in (0, pi), got {self.size_rad}")
        if self.object_index < 0:
            raise ValueError("BearingMeasurement.object_index must be >= 0")
        if self.edge_sign not in (-1, 0, 1):
            raise ValueError(f"BearingMeasurement.edge_sign must be -1, 0 or 1, got "
                             f"{self.edge_sign!r}")
        if self.edge_sign != 0 and self.size_rad is not None:
            raise ValueError("BearingMeasurement: an edge bearing carries no size (the patch "
                             "is cut by the border)")


@dataclass(frozen=True)
class InertialSample:
    """The aircraft data that drives the prediction (seed Algorithm 3's S_k).

    ``heading_rate_radps`` None means "use the coordinated turn psi_dot = g/V tan(phi)" (seed
    eq 3.3). Wind is the velocity of the air over the ground, NED, blowing TO (kinematics).
    """

    time_s: float
    airspeed_mps: float
    roll_rad: float
    heading_rad: float = 0.0
    pitch_rad: float = 0.0
    heading_rate_radps: float | None = None
    wind_north_mps: float = 0.0
    wind_east_mps: float = 0.0

    def __post_init__(self) -> None:
        _require_finite(
            "InertialSample",
            time_s=self.time_s,
            roll_rad=self.roll_rad,
            heading_rad=self.heading_rad,
            pitch_rad=self.pitch_rad,
            wind_north_mps=self.wind_north_mps,
            wind_east_mps=self.wind_east_mps,
        )
        _require_positive("InertialSample", airspeed_mps=self.airspeed_mps)
        if abs(self.roll_rad) >= math.pi / 2:
            raise ValueError(
                f"InertialSample.roll_rad must be within +-90 deg, got {self.roll_rad}"
            )
        if self.heading_rate_radps is not None:
            _require_finite("InertialSample", heading_rate_radps=self.heading_rate_radps)

    @property
    def turn_rate_radps(self) -> float:
        """psi_dot: the measured heading rate, or g/V tan(phi) for a coordinated turn (eq 3.3)."""
        if self.heading_rate_radps is not None:
            return self.heading_rate_radps
        return GRAVITY_MPS2 / self.airspeed_mps * math.tan(self.roll_rad)


@dataclass(frozen=True)
class RangeBearingEstimate:
    """The estimator's output for one object at ``time_s``: range, bearing and their covariance."""

    time_s: float
    range_m: float
    bearing_rad: float
    covariance: FloatArray
    object_index: int = 0

    def __post_init__(self) -> None:
        _require_finite(
            "RangeBearingEstimate",
            time_s=self.time_s,
            range_m=self.range_m,
            bearing_rad=self.bearing_rad,
        )
        if self.covariance.shape != (2, 2) or not np.all(np.isfinite(self.covariance)):
            raise ValueError("RangeBearingEstimate.covariance must be a finite 2x2 matrix")

    @property
    def range_std_m(self) -> float:
        return math.sqrt(max(float(self.covariance[0, 0]), 0.0))

    @property
    def bearing_std_rad(self) -> float:
        return math.sqrt(max(float(self.covariance[1, 1]), 0.0))
