"""The "track_target" behaviour: keep a ground target in the side camera (seed chapter 4).

What it does, tick by tick (vehicle clock throughout):

* **Acquisition.** The pipeline shows it every processed frame of the side camera
  (`FrameObservation`, the largest red patch of seed 4.6 or none). A detection is geolocated
  on the ground plane from the frame's own capture pose (`ground_point_ne`), so the video
  delay never enters the geometry: the target's ground position is delayed, not the
  aircraft's. The range and bearing the law needs are then those from the aircraft's
  *current* GPS position and heading to that point (`relative_geometry`), i.e. the seed's
  eq 4.9 inverted with the known height (a flat-earth range, where the bearing-only EKF would
  need a manoeuvre or the target's size to observe range). A moving target's velocity is the
  slope of a least-squares line through the last few seconds of fixes (`TargetTrack`).
* **Start.** Tracking is armed at ``start_s`` (scenario setting) or, with gain
  ``on_command = 1``, by an operator command (`start_tracking`, which the MQTT
  ``track_target`` handler calls). Armed and seen: the behaviour takes command (GUIDED) and
  flies `guidance.target_tracking.track_target`.
* **Loss and reacquisition.** No detection for ``lost_after_s``: the target is lost; the law
  keeps flying on the predicted position until then. Lost, or armed and never seen for
  ``acquire_timeout_s``: the loiter-and-search fallback, the right bank of
  `guidance.target_tracking.search_roll_rad` whose camera axis hits the ground at the loiter
  centre, so the camera sweeps the ground round it. The first detection ends the search.
* **Wind.** From the vehicle's WIND message; without one (or with ``use_wind_message = 0``)
  from GPS ground velocity and airspeed over the last turn (`wind_from_turn`, no heading
  needed) or, in straight flight, the velocity triangle with the ATTITUDE heading. Wind not
  below the airspeed: the law cannot orbit (Theorem 4.3.3), so the behaviour searches.
* **Design check at configuration** (`TrackingDesignSummary`): the settled orbit at the
  standoff range must hold without a clipped roll (`check_tracking_design` on the eta = 0
  orbit of Theorem 4.3.3 through ``standoff_m``), the wind below the airspeed and a moving
  target below the speed bound; with ``require_guarantee = 1`` the full Theorem 4.3.2 too.
  A failure refuses the configuration, naming the constraint, unless ``allow_unsafe = 1``.
* **Altitude.** The law is lateral (the seed's aircraft holds altitude); the pitch setpoint
  is a PI altitude hold about the pitch flown when command was taken.

Every setpoint is finite and its roll within the eq 4.27-4.28 bounds and +-phi_bar: the law's
output is checked, and any ValueError from the law or the geometry falls back to the search
roll (counted in the report), never a NaN.

Gains (``[gcs.gains]``, numbers; booleans are 0 / 1) are listed in `GAIN_DEFAULTS`;
docs/target-tracking.md ("Flying it with the daemon") explains them.
"""

from __future__ import annotations

import functools
import math
from collections import deque
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from gcs.behaviours.interface import BehaviourInputs, FrameObservation
from gcs.config_schema import GcsConfig
from guidance.messages import AttitudeSetpoint
from guidance.target_tracking import (
    NuRule,
    TrackingGains,
    TrackingLimits,
    TrackingState,
    TrackingStatus,
    roll_bounds_rad,
    search_roll_rad,
    track_target,
    wind_from_turn,
    wind_from_velocity_triangle,
)
from guidance.tracking_design import (
    TrackingDesign,
    TrackingVerdict,
    check_tracking_design,
    max_target_speed_mps,
    minimum_standoff_m,
)
from guidance.tracking_kinematics import (
    CALM,
    STILL,
    VelocityNE,
    WindNE,
    air_velocity_heading_rad,
    angle_of_attack_rad,
)
from guidance.tracking_simulation import conic_eccentricity
from vision.camera import CameraSpec, pixel_ray_ned
from vision.frames import wrap_pi
from vision.geodesy import GeodeticOrigin, ned_from_geodetic

GAIN_DEFAULTS: dict[str, float] = {
    "k1_per_s": 3.0,  # bearing gain k1 (eq 4.10)
    "theta": 0.5,  # nu bound fraction (eq 4.11)
    "lambda_s": 1.0,  # W2 look-ahead (eq 4.14)
    "discrete_nu": 0.0,  # 1: the discrete nu rule instead of eq 4.14
    "eta_bar_deg": 30.0,  # lateral bearing bound eta_bar (<= half the horizontal view)
    "phi_bar_deg": 20.0,  # roll limit phi_bar
    "standoff_m": -1.0,  # range nu drives towards; < 0: 1.2 x the steady-orbit minimum
    "design_airspeed_mps": 13.0,  # the design point the checker verifies
    "design_wind_mps": 0.0,
    "design_altitude_m": 100.0,
    "design_target_speed_mps": 0.0,
    "camera_hfov_deg": 60.0,  # the side camera the checker assumes ([camera.side])
    "camera_width_px": 640.0,
    "camera_height_px": 480.0,
    "camera_depression_deg": 30.0,
    "view_margin_deg": 3.0,  # kept clear of the top and bottom of the view (roll lag, delay)
    "allow_unsafe": 0.0,  # 1: fly a configuration the checker refuses
    "require_guarantee": 0.0,  # 1: also refuse unless Theorem 4.3.2 holds in full
    "on_command": 0.0,  # 1: wait for an operator command instead of start_s
    "lost_after_s": 1.5,  # no detection this long: target lost
    "acquire_timeout_s": 10.0,  # armed, never seen this long: loiter and search
    "use_wind_message": 1.0,  # 0: always estimate the wind from GPS and airspeed
    "target_altitude_m": 0.0,  # the target's height above home
    "target_window_s": 4.0,  # fixes used for the target's position and velocity
    "target_min_speed_mps": 0.7,  # slower fitted velocities are treated as a still target
    "settle_s": 40.0,  # orbit statistics start this long after capture
    "altitude_kp": 0.015,  # rad / m
    "altitude_ki": 0.002,  # rad / (m s)
    "altitude_kd": 0.03,  # rad / (m / s)
    "pitch_limit_deg": 25.0,  # the vehicle's PTCH_LIM_* clamp it further
}
_BOOLEAN_GAINS = ("discrete_nu", "allow_unsafe", "require_guarantee", "on_command",
                  "use_wind_message")
MAX_BEARING_FOR_LAW_RAD = math.radians(80.0)
"""Beyond this bearing the target is (nearly) off the camera's side: approach instead."""
APPROACH_FACTOR = 2.5
"""A known target point beyond this many standoffs is approached head-on first."""
APPROACH_GAIN_PER_S = 0.4
WIND_WINDOW_S = 30.0
MIN_HEIGHT_M = 5.0
LOST_FRAMES = 3
"""Frames without the target (after ``lost_after_s``) that make it lost, not a video gap."""
VIDEO_GAP_LIMIT_S = 10.0
"""A video gap longer than this is a loss too: the prediction is not trusted further."""
MEASURE_AFTER_S = 2.0
"""The measured roll is reported from this long after taking command (the autopilot's own
GUIDED-entry transient comes before the first setpoint)."""
CRAB_FILTER_S = 3.0
"""Time constant (s) of the low-pass on the crab between yaw and air-velocity heading."""
MAX_ALPHA_RAD = math.radians(25.0)
"""The angle of attack behind the crab is held to where a small airframe flies, so a bad
climb-rate sample cannot turn the heading."""
RECORD_PERIOD_S = 0.2
SAMPLE_COLUMNS = ("time_s", "aircraft_north_m", "aircraft_east_m", "target_north_m",
                  "target_east_m", "bearing_rad", "tracking", "roll_cmd_rad", "range_m",
                  "heading_rad", "yaw_rad")
"""One recorded sample of the law (``tracking`` is 1 while the target is seen); the
heading is the air-velocity heading the law used, the yaw the ATTITUDE's."""
MAX_RECORDS = 40_000
"""Recorded samples and image positions kept for the figures (over 2 h at 5 Hz): a daemon
that runs for days keeps the latest."""


class UnsafeTrackingConfig(ValueError):
    """The design checker refused the configuration; the message names the constraint."""


# -- pure geometry ---------------------------------------------------------------------------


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


# -- configuration --------------------------------------------------------------------------


@functools.lru_cache(maxsize=64)
def _steady_minimum_standoff_m(gains: TrackingGains, limits: TrackingLimits,
                               airspeed_mps: float, wind_mps: float) -> float | None:
    """`minimum_standoff_m` of the settled orbit (a pure function of frozen inputs, and a
    scan of a thousand checks: memoised, so a sweep or a restart pays for it once)."""
    return minimum_standoff_m(gains, limits, airspeed_mps, wind_mps, steady_orbit_only=True)


@dataclass(frozen=True)
class TrackingDesignSummary:
    """What the configuration check concluded: the standoff used, the steady-orbit verdict
    (decides), the full Theorem 4.3.2 verdict (reported) and the moving-target bound."""

    standoff_m: float
    steady: TrackingVerdict
    full: TrackingVerdict
    max_target_speed_mps: float
    refusals: tuple[str, ...]

    def as_dict(self) -> dict[str, object]:
        return {
            "standoff_m": self.standoff_m,
            "steady_orbit_ok": self.steady.in_view_guaranteed,
            "in_view_guaranteed": self.full.in_view_guaranteed,
            "theorem_failed_constraints": list(self.full.reasons),
            "circular_orbit_possible": self.full.circular_orbit_possible,
            "max_target_speed_mps": self.max_target_speed_mps,
            "refusals": list(self.refusals),
        }


@dataclass(frozen=True)
class TrackingBehaviourConfig:
    """The behaviour's settings, from ``[gcs]`` (see `GAIN_DEFAULTS`)."""

    gains: TrackingGains
    limits: TrackingLimits
    camera: CameraSpec
    design_airspeed_mps: float
    design_wind_mps: float
    design_target_speed_mps: float
    start_s: float
    values: dict[str, float]

    @classmethod
    def from_gains(cls, raw: dict[str, float], start_s: float = 0.0) -> TrackingBehaviourConfig:
        unknown = sorted(set(raw) - set(GAIN_DEFAULTS))
        if unknown:
            raise ValueError(f"gcs.gains.{unknown[0]}: unknown gain for track_target "
                             f"(known: {', '.join(sorted(GAIN_DEFAULTS))})")
        v = {**GAIN_DEFAULTS, **{k: float(x) for k, x in raw.items()}}
        for key, value in v.items():
            if not math.isfinite(value):
                raise ValueError(f"gcs.gains.{key}: must be finite, got {value}")
        for key in _BOOLEAN_GAINS:
            if v[key] not in (0.0, 1.0):
                raise ValueError(f"gcs.gains.{key}: must be 0 or 1, got {v[key]:g}")
        for key in ("design_airspeed_mps", "design_altitude_m", "lost_after_s",
                    "target_window_s", "settle_s", "pitch_limit_deg", "camera_hfov_deg"):
            if not v[key] > 0.0:
                raise ValueError(f"gcs.gains.{key}: must be > 0, got {v[key]:g}")
        for key in ("design_wind_mps", "design_target_speed_mps", "acquire_timeout_s",
                    "altitude_kp", "altitude_ki", "altitude_kd", "target_min_speed_mps"):
            if v[key] < 0.0:
                raise ValueError(f"gcs.gains.{key}: must be >= 0, got {v[key]:g}")
        if v["pitch_limit_deg"] >= 45.0:
            raise ValueError(f"gcs.gains.pitch_limit_deg: must be < 45, got "
                             f"{v['pitch_limit_deg']:g}")
        try:
            camera = CameraSpec(int(v["camera_width_px"]), int(v["camera_height_px"]),
                                math.radians(v["camera_hfov_deg"]), 0.5 * math.pi,
                                math.radians(v["camera_depression_deg"]))
            gains = TrackingGains(
                k1_per_s=v["k1_per_s"], theta=v["theta"], lambda_s=v["lambda_s"],
                rule=NuRule.DISCRETE if v["discrete_nu"] else NuRule.CONTINUOUS,
                standoff_m=max(v["standoff_m"], 0.0))
            limits = TrackingLimits.from_camera(
                camera, math.radians(v["eta_bar_deg"]), math.radians(v["phi_bar_deg"]),
                v["design_altitude_m"])
            margin = math.radians(v["view_margin_deg"])
            if not 0.0 <= margin < limits.vertical_half_fov_rad:
                raise ValueError(f"gcs.gains.view_margin_deg: must lie in [0, "
                                 f"{math.degrees(limits.vertical_half_fov_rad):.1f}) deg (half "
                                 f"the vertical view), got {v['view_margin_deg']:g}")
            limits = replace(limits,
                             vertical_half_fov_rad=limits.vertical_half_fov_rad - margin)
        except ValueError as exc:
            raise ValueError(f"track_target: {exc}") from None
        return cls(gains, limits, camera, v["design_airspeed_mps"], v["design_wind_mps"],
                   v["design_target_speed_mps"], start_s, v)

    def flag(self, key: str) -> bool:
        return self.values[key] == 1.0

    def design(self) -> TrackingDesignSummary:
        """Run the design checker (module docstring); the standoff it settles on."""
        va, vw = self.design_airspeed_mps, self.design_wind_mps
        refusals: list[str] = []
        if vw >= va:
            refusals.append(f"wind below airspeed: design wind {vw:g} m/s >= airspeed "
                            f"{va:g} m/s, no orbit exists (Theorem 4.3.3)")
        standoff = self.values["standoff_m"]
        if standoff < 0.0:
            found = _steady_minimum_standoff_m(self.gains, self.limits, va,
                                               min(vw, 0.999 * va))
            if found is None:
                refusals.append("steady orbit: no range up to 100 km lets the settled orbit "
                                "keep the target in the vertical view within the roll limit "
                                "(eq 4.18-4.23 with eta_bar = 0)")
                standoff = 10.0 * self.limits.altitude_m
            else:
                # The middle (geometric) of the eta = 0 orbit's range band through `found`:
                # nu drives the mean range there, so the orbit swings about it both ways.
                standoff = found * math.sqrt(
                    (va + min(vw, 0.999 * va)) / (va - min(vw, 0.999 * va)))
        elif standoff == 0.0:
            standoff = self.limits.altitude_m  # the seed's "minimise rho": check at rho = h
        # The band is the eta = 0 orbit of Theorem 4.3.3 centred (geometrically) on the
        # standoff: rho (Va + Vw cos) is constant along it, so rho_max / rho_min = ratio.
        vw_c = min(vw, 0.999 * va)
        ratio = (va + vw_c) / (va - vw_c)
        rho_min, rho_max = standoff / math.sqrt(ratio), standoff * math.sqrt(ratio)
        steady = check_tracking_design(TrackingDesign(
            gains=self.gains, limits=replace(self.limits, bearing_limit_rad=0.0),
            airspeed_mps=va, wind_speed_mps=vw_c, rho_min_m=rho_min, rho_max_m=rho_max))
        full_design = TrackingDesign(
            gains=self.gains, limits=self.limits, airspeed_mps=va, wind_speed_mps=vw_c,
            rho_min_m=rho_min, rho_max_m=rho_max, target_speed_mps=self.design_target_speed_mps)
        full = check_tracking_design(full_design)
        speed_bound = max_target_speed_mps(full_design)
        if not steady.in_view_guaranteed:
            refusals.extend(f"steady orbit {r}" for r in steady.reasons
                            if not r.startswith("wind below airspeed"))
        if self.design_target_speed_mps > 0.0 and self.design_target_speed_mps >= speed_bound:
            refusals.append(f"target speed: {self.design_target_speed_mps:g} m/s is not below "
                            f"the bound {speed_bound:.2f} m/s = min(k1 (1 - theta) eta_bar "
                            f"rho_min, Va - Vw)")
        if self.flag("require_guarantee") and not full.in_view_guaranteed:
            refusals.extend(f"Theorem 4.3.2 {r}" for r in full.reasons)
        return TrackingDesignSummary(standoff, steady, full, speed_bound, tuple(refusals))


# -- the behaviour --------------------------------------------------------------------------


class _AltitudeHold:
    """PI altitude hold with climb-rate damping: the pitch setpoint about ``pitch0``."""

    def __init__(self, kp: float, ki: float, kd: float, limit_rad: float) -> None:
        self.kp, self.ki, self.kd, self.limit_rad = kp, ki, kd, limit_rad
        self.reference_m: float | None = None
        self.pitch0_rad = 0.0
        self._integral = 0.0
        self._last_s: float | None = None

    def engage(self, altitude_m: float, pitch_rad: float) -> None:
        if self.reference_m is None:
            self.reference_m = altitude_m
            self.pitch0_rad = max(-self.limit_rad, min(self.limit_rad, pitch_rad))
        self._last_s = None

    def pitch(self, time_s: float, altitude_m: float, climb_rate_mps: float) -> float:
        ref = altitude_m if self.reference_m is None else self.reference_m
        error = ref - altitude_m
        if self._last_s is not None and self.ki > 0.0:
            dt = min(max(time_s - self._last_s, 0.0), 0.5)
            self._integral += error * dt
            bound = self.limit_rad / self.ki
            self._integral = max(-bound, min(bound, self._integral))
        self._last_s = time_s
        raw = (self.pitch0_rad + self.kp * error + self.ki * self._integral
               - self.kd * climb_rate_mps)
        return max(-self.limit_rad, min(self.limit_rad, raw))


class TrackingBehaviour:
    """The "track_target" behaviour (module docstring). ``observe_frame`` receives every
    processed side-camera frame; `start_tracking` / `stop_tracking` are the operator's."""

    name = "track_target"

    def __init__(self, config: TrackingBehaviourConfig) -> None:
        self.config = config
        self.design = config.design()
        if self.design.refusals and not config.flag("allow_unsafe"):
            raise UnsafeTrackingConfig(
                "track_target: unsafe configuration refused (set gcs.gains.allow_unsafe = 1 "
                "to fly it anyway): " + "; ".join(self.design.refusals))
        v = config.values
        self.gains = replace(config.gains, standoff_m=self.design.standoff_m
                             if v["standoff_m"] != 0.0 else 0.0)
        self.camera: CameraSpec | None = None
        self.camera_mismatch = False
        self.track = TargetTrack(v["target_window_s"], v["target_min_speed_mps"])
        self.wind_estimator = WindEstimator()
        self.altitude = _AltitudeHold(v["altitude_kp"], v["altitude_ki"], v["altitude_kd"],
                                      math.radians(v["pitch_limit_deg"]))
        self.armed_s: float | None = None if config.flag("on_command") else config.start_s
        self.stopped = False
        self.phase = "waiting"
        self.ended_by: str | None = None
        self.origin: GeodeticOrigin | None = None
        self.first_seen_s: float | None = None
        self.capture_s: float | None = None
        self.frames_missed = 0
        self.command_since_s: float | None = None
        self.last_seen_s: float | None = None
        self.losses = 0
        self.reacquisitions = 0
        self.fallbacks: dict[str, int] = {}
        self.status_counts: dict[str, int] = {}
        self.frames_after_capture = 0
        self.frames_seen_after_capture = 0
        self.frames_total = 0
        self.roll_limit_violations = 0
        self.measured_roll_max_rad = 0.0
        self.wind_source = "none"
        self.image_track: deque[tuple[float, float, float]] = deque(maxlen=MAX_RECORDS)
        self.samples: deque[tuple[float, ...]] = deque(maxlen=MAX_RECORDS)
        self._last_record_s = -math.inf
        self._last_attitude_ms = -1
        self._last_position_ms = -1
        self._crab_rad = 0.0
        self._crab_time_s: float | None = None
        self._in_command = False
        self._clock_s = 0.0
        self.search_point_ne: tuple[float, float] | None = None

    @classmethod
    def from_config(cls, config: GcsConfig) -> TrackingBehaviour:
        """From ``[gcs]``: gains as in `GAIN_DEFAULTS`; ``start_s`` arms tracking (unless
        ``on_command = 1``); no steps."""
        if config.steps:
            raise ValueError("behaviour 'track_target' takes no [[gcs.steps]]")
        return cls(TrackingBehaviourConfig.from_gains(dict(config.gains), config.start_s))

    # -- operator ---------------------------------------------------------------------------

    def start_tracking(self, time_s: float) -> None:
        """Operator command: arm tracking from ``time_s`` (vehicle clock)."""
        if not math.isfinite(time_s):
            raise ValueError(f"start_tracking: time must be finite, got {time_s}")
        self.armed_s = time_s
        self.stopped = False

    def stop_tracking(self) -> None:
        """Operator command: give the aircraft back to the autopilot."""
        self.stopped = True
        self.ended_by = "operator"

    def track_target(self, args: Any) -> dict[str, object]:
        """The MQTT ``track_target`` command (gcs.mqtt_daemon hands its `TrackTarget` here):
        arm tracking now. ``target_id`` 0 is the largest red patch, the only target this
        behaviour follows; a latitude / longitude is where to loiter and search (the law
        orbits it) until the camera sees the target. ValueError for anything else."""
        target_id = getattr(args, "target_id", None)
        lat = getattr(args, "latitude_deg", None)
        lon = getattr(args, "longitude_deg", None)
        if target_id is not None and target_id != 0:
            raise ValueError(f"track_target follows target_id 0 (the largest red patch) only, "
                             f"got {target_id}")
        if lat is not None and lon is not None:
            if not (math.isfinite(lat) and math.isfinite(lon)):
                raise ValueError("track_target: latitude and longitude must be finite")
            if self.origin is None:
                self.origin = GeodeticOrigin.from_degrees(lat, lon, 0.0)
            north, east, _ = ned_from_geodetic(self.origin, math.radians(lat),
                                               math.radians(lon), 0.0)
            self.search_point_ne = (north, east)
        self.start_tracking(self._clock_s)
        return {"behaviour": self.name, "armed_s": self._clock_s,
                "search_point_ne_m": self.search_point_ne}

    # -- frames -----------------------------------------------------------------------------

    def observe_frame(self, obs: FrameObservation) -> None:
        """One processed frame: count it and geolocate its detection (a frame whose pose
        cannot be used is counted under fallbacks, never raised into the pipeline)."""
        try:
            self._observe(obs)
        except ValueError as exc:
            self._count(self.fallbacks, "bad_frame: " + str(exc)[:60])

    def _observe(self, obs: FrameObservation) -> None:
        self.frames_total += 1
        if self.camera is None:
            self.camera = obs.camera
            expected = self.config.camera
            self.camera_mismatch = not (
                math.isclose(obs.camera.hfov_rad, expected.hfov_rad, abs_tol=1e-6)
                and math.isclose(obs.camera.depression_rad, expected.depression_rad,
                                 abs_tol=1e-6)
                and math.isclose(obs.camera.azimuth_rad, expected.azimuth_rad, abs_tol=1e-6)
                and (obs.camera.width_px, obs.camera.height_px)
                == (expected.width_px, expected.height_px))
        after_capture = self.capture_s is not None and obs.capture_time_s >= self.capture_s
        if after_capture:
            self.frames_after_capture += 1
        if obs.blob is None:
            if self.last_seen_s is not None and obs.capture_time_s > self.last_seen_s:
                self.frames_missed += 1
            return
        if self.origin is None:
            self.origin = GeodeticOrigin(obs.lat_rad, obs.lon_rad, 0.0)
        north, east, _ = ned_from_geodetic(self.origin, obs.lat_rad, obs.lon_rad, 0.0)
        height = obs.relative_alt_m - self.config.values["target_altitude_m"]
        if height < MIN_HEIGHT_M:
            self._count(self.fallbacks, "frame_too_low")
            return
        u, v = obs.blob.centroid_uv
        point = ground_point_ne(obs.camera, u, v, obs.roll_rad, obs.pitch_rad, obs.yaw_rad,
                                (north, east), height)
        if point is None:
            self._count(self.fallbacks, "detection_above_horizon")
            return
        self.track.add(obs.capture_time_s, point[0], point[1])
        if self.first_seen_s is None:
            self.first_seen_s = obs.capture_time_s
        if after_capture:
            self.frames_seen_after_capture += 1
        if self.last_seen_s is None or obs.capture_time_s > self.last_seen_s:
            self.last_seen_s = obs.capture_time_s
            self.frames_missed = 0
        self.image_track.append((obs.capture_time_s, u, v))

    # -- Behaviour protocol -----------------------------------------------------------------

    def wants_command(self, state: BehaviourInputs) -> bool:
        t = state.time_s
        self._clock_s = max(self._clock_s, t)
        if self.stopped or self.armed_s is None or t < self.armed_s:
            return False
        if self.camera_mismatch:
            # The checker verified another camera: its verdict does not cover this one.
            return False
        if self._seen_recently(t):
            return True
        timeout = self.config.values["acquire_timeout_s"]
        return (self.first_seen_s is not None or self.search_point_ne is not None
                or t - self.armed_s >= timeout)

    def step(self, inputs: BehaviourInputs) -> AttitudeSetpoint | None:
        tel = inputs.telemetry
        att, pos, air = tel.attitude, tel.position, tel.air_data
        if att is None or pos is None or air is None:
            return None
        t = inputs.time_s
        if not self._in_command:
            self._in_command = True
            self.command_since_s = t
            self.altitude.engage(pos.relative_altitude_m, att.pitch_rad)
        if self.origin is None:
            self.origin = GeodeticOrigin(math.radians(pos.latitude_deg),
                                         math.radians(pos.longitude_deg), 0.0)
        self._note_telemetry(inputs)
        height = pos.relative_altitude_m - self.config.values["target_altitude_m"]
        pitch = self.altitude.pitch(t, pos.relative_altitude_m, air.climb_rate_mps)
        limits = self._limits(inputs, max(height, MIN_HEIGHT_M))
        aircraft = self._aircraft_ne(pos, t)
        heading = self._law_heading(att, air, t)
        wind = self._wind(inputs, heading)
        airspeed = air.airspeed_mps
        phase, roll, status, rho, eta, target = "search", None, "search", None, None, None
        if not (math.isfinite(airspeed) and airspeed > 1.0):
            self._count(self.fallbacks, "no_airspeed")
        elif height < MIN_HEIGHT_M:
            self._count(self.fallbacks, "too_low")
        elif wind.speed_mps >= airspeed:
            self._count(self.fallbacks, "wind_exceeds_airspeed")
        elif self.track.empty and self.search_point_ne is not None:
            # The operator's search point: orbit it, the camera on it, until the target shows.
            try:
                roll, status, rho, eta, target = self._track(
                    t, t, aircraft, heading, airspeed, wind, limits,
                    fixed_target=self.search_point_ne)
                status = "search_point"
            except ValueError as exc:
                self._count(self.fallbacks, "law_error: " + str(exc).split(":")[0][:60])
                roll = None
        elif not self.track.empty:
            # Seen recently: track. Lost: the same law about the last known position (moved
            # on with its last velocity up to 2 lost_after_s past the last sighting, then
            # frozen), an orbit that compensates the wind and keeps the camera on where the
            # target was.
            seen = self._seen_recently(t)
            assert self.last_seen_s is not None
            horizon = t if seen else min(t, self.last_seen_s + 2.0 * self.lost_after_s)
            try:
                roll, status, rho, eta, target = self._track(horizon, t, aircraft,
                                                             heading, airspeed, wind,
                                                             limits)
                if seen:
                    phase = "tracking"
                    if self.capture_s is None:
                        self.capture_s = t
                else:
                    status = "search_orbit"
            except ValueError as exc:
                self._count(self.fallbacks, "law_error: " + str(exc).split(":")[0][:60])
                roll = None
        self._transition(phase)
        if roll is None:
            roll = search_roll_rad(max(airspeed, 1.0) if math.isfinite(airspeed) else 1.0,
                                   limits)
        roll = max(-limits.roll_limit_rad, min(limits.roll_limit_rad, roll))
        if not (math.isfinite(roll) and math.isfinite(pitch)):
            self._count(self.fallbacks, "non_finite")
            roll, pitch = 0.0, self.altitude.pitch0_rad
        if abs(roll) > self.config.limits.roll_limit_rad + 1e-9:
            self.roll_limit_violations += 1
        self._count(self.status_counts, status)
        self._record(t, aircraft, target, rho, eta, roll, phase, heading, att.yaw_rad)
        return AttitudeSetpoint(roll, pitch, t)

    def hand_back(self, inputs: BehaviourInputs, reason: str) -> None:
        self._in_command = False
        if reason in ("override", "shutdown") or self.stopped:
            self.ended_by = self.ended_by or reason

    def report(self) -> dict[str, object]:
        fields = self.orbit_statistics()
        return {
            "ended_by": self.ended_by,
            "phase": self.phase,
            "design": self.design.as_dict(),
            "first_seen_s": self.first_seen_s,
            "capture_s": self.capture_s,
            "losses": self.losses,
            "reacquisitions": self.reacquisitions,
            "frames_observed": self.frames_total,
            "frames_after_capture": self.frames_after_capture,
            "frames_seen_after_capture": self.frames_seen_after_capture,
            "law_status": dict(self.status_counts),
            "fallbacks": dict(self.fallbacks),
            "wind_source": self.wind_source,
            "camera_mismatch": self.camera_mismatch,
            "measured_roll_max_deg": math.degrees(self.measured_roll_max_rad),
            "roll_limit_deg": math.degrees(self.config.limits.roll_limit_rad),
            "report_fields": fields,
        }

    # -- figures ----------------------------------------------------------------------------

    def orbit_statistics(self) -> dict[str, float | int | None]:
        """report.json's tracking figures: in-view fraction after capture, orbit eccentricity
        (conic fit to the path relative to the target after ``settle_s``), mean and least
        range, roll-limit violations of the commands."""
        fraction = (self.frames_seen_after_capture / self.frames_after_capture
                    if self.frames_after_capture else None)
        out: dict[str, float | int | None] = {
            "target_in_fov_fraction": fraction,
            "orbit_eccentricity": None,
            "orbit_mean_range_m": None,
            "min_range_m": None,
            "roll_limit_violations": self.roll_limit_violations,
        }
        rows = [s for s in self.samples if s[6] == 1.0]
        if not rows:
            return out
        data = np.array(rows)
        rel_n, rel_e = data[:, 1] - data[:, 3], data[:, 2] - data[:, 4]
        ranges = np.hypot(rel_n, rel_e)
        out["min_range_m"] = float(ranges.min())
        start = (self.capture_s or 0.0) + self.config.values["settle_s"]
        late = data[:, 0] >= start
        if np.count_nonzero(late) >= 10:
            out["orbit_mean_range_m"] = float(ranges[late].mean())
            angle = np.unwrap(np.arctan2(rel_e[late], rel_n[late]))
            if float(np.ptp(angle)) >= 2.0 * math.pi:
                try:
                    out["orbit_eccentricity"] = conic_eccentricity(rel_n[late], rel_e[late])
                except ValueError:
                    out["orbit_eccentricity"] = None
        return out

    def write_report_files(self, report_dir: Path) -> list[Path]:
        """The orbit and image-plane plots (Fig 4.8b-4.14b) and the law's inputs and output
        at RECORD_PERIOD_S (``tracking.csv``, columns in `SAMPLE_COLUMNS`) in ``report_dir``."""
        from gcs.tracking_plots import plot_image_plane, plot_orbit

        table = report_dir / "tracking.csv"
        with table.open("w", encoding="utf-8") as out:
            out.write(",".join(SAMPLE_COLUMNS) + "\n")
            for row in self.samples:
                out.write(",".join(f"{x:.6g}" for x in row) + "\n")
        return [plot_orbit(report_dir / "tracking_orbit.png", self.samples),
                plot_image_plane(report_dir / "tracking_image_plane.png", self.image_track,
                                 self.camera or self.config.camera),
                table]

    # -- internals --------------------------------------------------------------------------

    @property
    def lost_after_s(self) -> float:
        return self.config.values["lost_after_s"]

    def _seen_recently(self, time_s: float) -> bool:
        """Seen within ``lost_after_s``, or since then no frame has shown its absence: a gap
        in the video (frames lost on the radio) is coasted through on the prediction."""
        if self.last_seen_s is None:
            return False
        since = time_s - self.last_seen_s
        if since <= self.lost_after_s:
            return True
        return self.frames_missed < LOST_FRAMES and since <= VIDEO_GAP_LIMIT_S

    def _transition(self, phase: str) -> None:
        if phase == self.phase:
            return
        if self.phase == "tracking" and phase == "search":
            self.losses += 1
        if self.phase == "search" and phase == "tracking" and self.losses:
            self.reacquisitions += 1
        self.phase = phase

    def _limits(self, inputs: BehaviourInputs, height_m: float) -> TrackingLimits:
        roll_limit = min(self.config.limits.roll_limit_rad, inputs.limits.roll_max_rad)
        return replace(self.config.limits, altitude_m=height_m, roll_limit_rad=roll_limit)

    def _aircraft_ne(self, pos: Any, time_s: float) -> tuple[float, float]:
        assert self.origin is not None
        north, east, _ = ned_from_geodetic(self.origin, math.radians(pos.latitude_deg),
                                           math.radians(pos.longitude_deg), 0.0)
        # GLOBAL_POSITION_INT arrives at 10 Hz: bring it forward to the tick.
        dt = min(max(time_s - pos.time_boot_ms / 1000.0, 0.0), 0.5)
        vn, ve, _ = pos.velocity_ned_mps
        return north + vn * dt, east + ve * dt

    def _law_heading(self, att: Any, air: Any, time_s: float) -> float:
        """The heading of the seed's kinematics: the direction of the air-relative velocity,
        the ATTITUDE yaw turned by the crab of `air_velocity_heading_rad` (the angle of
        attack from pitch, roll and the flight path, `angle_of_attack_rad`).

        That crab, about ``-alpha sin(phi)``, is the steady one, with no sideslip. A quick
        roll turns the body, not the velocity (the sideslip it makes decays with the yaw
        mode), so the crab is low-passed over CRAB_FILTER_S: taken raw it would feed the
        measured roll back into the bearing with gain ``k1 Va alpha / g`` (1.3 for the
        Aerosonde at 18 m/s), and the bearing loop would oscillate at 0.5 Hz."""
        crab = self._crab_rad  # held when this tick gives no angle of attack
        airspeed = air.airspeed_mps
        if math.isfinite(airspeed) and airspeed > 1.0:
            sin_gamma = max(-0.5, min(0.5, air.climb_rate_mps / airspeed))
            try:
                alpha = angle_of_attack_rad(att.roll_rad, att.pitch_rad, math.asin(sin_gamma))
                alpha = max(-MAX_ALPHA_RAD, min(MAX_ALPHA_RAD, alpha))
                crab = air_velocity_heading_rad(att.roll_rad, att.pitch_rad, 0.0, alpha)
            except ValueError:
                pass
        if self._crab_time_s is None:
            self._crab_rad = crab
        else:
            dt = max(0.0, time_s - self._crab_time_s)
            self._crab_rad += (crab - self._crab_rad) * min(1.0, dt / CRAB_FILTER_S)
        self._crab_time_s = time_s
        return wrap_pi(att.yaw_rad + self._crab_rad)

    def _wind(self, inputs: BehaviourInputs, heading_rad: float) -> WindNE:
        tel = inputs.telemetry
        if tel.wind is not None and self.config.flag("use_wind_message"):
            self.wind_source = "wind_message"
            return WindNE(*tel.wind.velocity_to_ned_mps)
        wind = self.wind_estimator.estimate(heading_rad)
        self.wind_source = self.wind_estimator.source
        return wind

    def _note_telemetry(self, inputs: BehaviourInputs) -> None:
        tel = inputs.telemetry
        assert tel.attitude is not None and tel.position is not None and tel.air_data is not None
        since = self.command_since_s
        if (tel.attitude.time_boot_ms > self._last_attitude_ms and since is not None
                and inputs.time_s - since >= MEASURE_AFTER_S):
            self._last_attitude_ms = tel.attitude.time_boot_ms
            self.measured_roll_max_rad = max(self.measured_roll_max_rad,
                                             abs(tel.attitude.roll_rad))
        if tel.position.time_boot_ms > self._last_position_ms:
            self._last_position_ms = tel.position.time_boot_ms
            vn, ve, _ = tel.position.velocity_ned_mps
            if math.isfinite(tel.air_data.airspeed_mps):
                self.wind_estimator.add(tel.position.time_boot_ms / 1000.0, vn, ve,
                                        tel.air_data.airspeed_mps)

    def _track(self, target_time_s: float, time_s: float, aircraft: tuple[float, float],
               heading_rad: float, airspeed_mps: float, wind: WindNE, limits: TrackingLimits,
               fixed_target: tuple[float, float] | None = None
               ) -> tuple[float | None, str, float, float, tuple[float, float]]:
        if fixed_target is not None:
            target, velocity = fixed_target, STILL
        else:
            target, velocity = self.track.estimate(target_time_s)
        if target_time_s < time_s:
            velocity = STILL  # a lost target's position is frozen, not moved on
        rho, eta = relative_geometry(aircraft, heading_rad, target)
        # Far away before the first capture (a search point, a first sighting at long
        # range): approach; once tracking, the law's own range drive brings it in.
        far = self.capture_s is None and rho > APPROACH_FACTOR * self.design.standoff_m
        if abs(eta) > MAX_BEARING_FOR_LAW_RAD or far:
            return (self._approach_roll(rho, eta, airspeed_mps, limits), "approach", rho, eta,
                    target)
        state = TrackingState(range_m=rho, bearing_rad=eta, heading_rad=heading_rad,
                              airspeed_mps=airspeed_mps, wind=wind, target_velocity=velocity)
        command = track_target(state, self.gains, limits)
        roll = command.setpoint.roll_rad
        lower, upper = roll_bounds_rad(limits, rho)
        if command.status is not TrackingStatus.VIEW_UNREACHABLE and not (
                lower - 1e-9 <= roll <= upper + 1e-9):
            self.roll_limit_violations += 1
        return roll, command.status.value, rho, eta, target

    def _approach_roll(self, rho: float, eta: float, airspeed_mps: float,
                       limits: TrackingLimits) -> float:
        """Bring a known target point onto the right wing from wherever it is: head for it
        while far (beyond APPROACH_FACTOR standoffs), then turn to put it abeam (eta = 0); a
        coordinated turn at heading rate APPROACH_GAIN x the heading error, within phi_bar."""
        # Heading error to the goal line of sight, from eta (LOS = psi + pi/2 + eta).
        far = self.capture_s is None and rho > APPROACH_FACTOR * self.design.standoff_m
        error = eta + 0.5 * math.pi if far else eta
        error = wrap_pi(error)
        roll = math.atan(airspeed_mps * APPROACH_GAIN_PER_S * error / limits.gravity_mps2)
        return max(-limits.roll_limit_rad, min(limits.roll_limit_rad, roll))

    def _record(self, time_s: float, aircraft: tuple[float, float],
                target: tuple[float, float] | None, rho: float | None, eta: float | None,
                roll: float, phase: str, heading_rad: float, yaw_rad: float) -> None:
        if time_s - self._last_record_s < RECORD_PERIOD_S:
            return
        self._last_record_s = time_s
        tn, te = target if target is not None else (math.nan, math.nan)
        self.samples.append((time_s, aircraft[0], aircraft[1], tn, te,
                             math.nan if eta is None else eta,
                             1.0 if phase == "tracking" else 0.0, roll,
                             math.nan if rho is None else rho, heading_rad, yaw_rad))

    @staticmethod
    def _count(counter: dict[str, int], key: str) -> None:
        counter[key] = counter.get(key, 0) + 1
