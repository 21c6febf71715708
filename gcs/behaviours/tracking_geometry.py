"""The pure geometry and estimators of the tracking behaviour (gcs.behaviours.tracking): the
ground point under a pixel, the target's relative geometry, the target's fitted track and the
wind from the velocity triangle."""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from guidance.target_tracking import (
    wind_from_turn,
    wind_from_velocity_triangle,
)
from guidance.tracking_kinematics import (
    CALM,
    STILL,
    VelocityNE,
    WindNE,
)
from vision.camera import CameraSpec, pixel_ray_ned
from vision.frames import wrap_pi

# -- pure geometry ---------------------------------------------------------------------------

WIND_WINDOW_S = 30.0
"""GPS and airspeed samples the turn-based wind estimate uses (s)."""


def ground_point_ne(camera: CameraSpec, u_px: float, v_px: float, roll_rad: float,
                    pitch_rad: float, yaw_rad: float, aircraft_ne: tuple[float, float],
                    height_m: float) -> tuple[float, float] | None:
    """Where the ray through pixel (u, v) meets flat ground ``height_m`` below the camera:
    (north, east) in the aircraft position's frame; None when the ray does not point down."""
    if not height_m > 0.0:
        raise ValueError(f"height above the ground must be > 0, got {height_m}")
    ray = pixel_ray_ned(camera, u_px, v_px, roll_rad, pitch_rad, yaw_rad)
    if ray[2] <= 1e-6:
        return None
    scale = height_m / float(ray[2])
    return aircraft_ne[0] + scale * float(ray[0]), aircraft_ne[1] + scale * float(ray[1])


def relative_geometry(aircraft_ne: tuple[float, float], heading_rad: float,
                      target_ne: tuple[float, float]) -> tuple[float, float]:
    """(range_m, bearing_rad) of a ground point from the aircraft, the bearing in the house
    sign of seed Fig 4.1 mirrored: the line of sight lies along NED angle
    ``psi + pi/2 + eta`` (positive = aft of the right wing)."""
    dn, de = target_ne[0] - aircraft_ne[0], target_ne[1] - aircraft_ne[1]
    return math.hypot(dn, de), wrap_pi(math.atan2(de, dn) - heading_rad - 0.5 * math.pi)


class TargetTrack:
    """The target's ground fixes over a sliding window: position now and velocity.

    With at least 5 fixes spanning half the window, a straight line per axis is fitted by
    least squares; its slope is the velocity, used when faster than ``min_speed_mps``
    (otherwise the target is taken as still and its position is the window mean, which
    averages the geolocation noise).
    """

    def __init__(self, window_s: float, min_speed_mps: float) -> None:
        if not (math.isfinite(window_s) and window_s > 0.0):
            raise ValueError(f"target_window_s must be > 0, got {window_s}")
        if not (math.isfinite(min_speed_mps) and min_speed_mps >= 0.0):
            raise ValueError(f"target_min_speed_mps must be >= 0, got {min_speed_mps}")
        self.window_s = window_s
        self.min_speed_mps = min_speed_mps
        self._fixes: deque[tuple[float, float, float]] = deque()

    def add(self, time_s: float, north_m: float, east_m: float) -> None:
        if not all(math.isfinite(x) for x in (time_s, north_m, east_m)):
            raise ValueError("target fix must be finite")
        if self._fixes and time_s < self._fixes[-1][0]:
            return  # a frame older than the newest fix adds nothing to a sliding window
        self._fixes.append((time_s, north_m, east_m))
        while self._fixes and self._fixes[0][0] < time_s - self.window_s:
            self._fixes.popleft()

    @property
    def empty(self) -> bool:
        return not self._fixes

    def estimate(self, time_s: float) -> tuple[tuple[float, float], VelocityNE]:
        """(position at ``time_s``, velocity); ValueError without fixes."""
        if not self._fixes:
            raise ValueError("no target fix yet")
        data = np.array(self._fixes)
        t, n, e = data[:, 0], data[:, 1], data[:, 2]
        if len(t) >= 5 and t[-1] - t[0] >= 0.5 * self.window_s:
            tc = t - t.mean()
            denom = float(np.sum(tc * tc))
            vn = float(np.sum(tc * (n - n.mean())) / denom)
            ve = float(np.sum(tc * (e - e.mean())) / denom)
            if math.hypot(vn, ve) > self.min_speed_mps:
                dt = time_s - float(t.mean())
                return ((float(n.mean()) + vn * dt, float(e.mean()) + ve * dt),
                        VelocityNE(vn, ve))
        return (float(n.mean()), float(e.mean())), STILL


class WindEstimator:
    """Wind (TO) without a WIND message: `wind_from_turn` over the last WIND_WINDOW_S of GPS
    ground velocities and airspeeds when the course spans a turn, else the velocity triangle
    with the ATTITUDE heading (seed 4.5: the crab angle is not measured; course is)."""

    def __init__(self) -> None:
        self._samples: deque[tuple[float, float, float, float]] = deque()
        self.source = "none"

    def add(self, time_s: float, vg_north: float, vg_east: float, airspeed_mps: float) -> None:
        if self._samples and time_s <= self._samples[-1][0]:
            return
        self._samples.append((time_s, vg_north, vg_east, airspeed_mps))
        while self._samples and self._samples[0][0] < time_s - WIND_WINDOW_S:
            self._samples.popleft()

    def estimate(self, heading_rad: float) -> WindNE:
        if not self._samples:
            self.source = "none"
            return CALM
        data = np.array(self._samples)
        course = np.arctan2(data[:, 2], data[:, 1])
        spread = float(np.ptp(np.unwrap(course)))
        if len(data) >= 10 and spread > math.radians(90.0):
            try:
                wind = wind_from_turn(data[:, 1:3], data[:, 3])
                self.source = "gps_turn"
                return wind
            except ValueError:
                pass
        _, vn, ve, va = self._samples[-1]
        self.source = "gps_triangle"
        return wind_from_velocity_triangle(math.hypot(vn, ve), math.atan2(ve, vn), va,
                                           heading_rad)
