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

import math
from collections import deque
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from gcs.behaviours.interface import BehaviourInputs, FrameObservation
from gcs.behaviours.tracking_config import TrackingBehaviourConfig, UnsafeTrackingConfig
from gcs.behaviours.tracking_geometry import (
    TargetTrack,
    WindEstimator,
    ground_point_ne,
    relative_geometry,
)
from gcs.config_schema import GcsConfig
from gcs.mqtt_commands import TrackTarget
from guidance.messages import AttitudeSetpoint
from guidance.target_tracking import (
    TrackingLimits,
    TrackingState,
    TrackingStatus,
    roll_bounds_rad,
    search_roll_rad,
    track_target,
)
from guidance.tracking_kinematics import (
    STILL,
    WindNE,
    air_velocity_heading_rad,
    angle_of_attack_rad,
)
from guidance.tracking_simulation import conic_eccentricity
from vision.camera import CameraSpec
from vision.frames import wrap_pi
from vision.geodesy import GeodeticOrigin, ned_from_geodetic

MAX_BEARING_FOR_LAW_RAD = math.radians(80.0)
"""Beyond this bearing the target is (nearly) off the camera's side: approach instead."""
APPROACH_FACTOR = 2.5
"""A known target point beyond this many standoffs is approached head-on first."""
APPROACH_GAIN_PER_S = 0.4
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

    def track_target(self, args: TrackTarget) -> dict[str, object]:
        """The MQTT ``track_target`` command (gcs.mqtt_daemon hands its `TrackTarget` here):
        arm tracking now. ``target_id`` 0 is the largest red patch, the only target this
        behaviour follows; a latitude / longitude is where to loiter and search (the law
        orbits it) until the camera sees the target. ValueError for anything else."""
        target_id, lat, lon = args.target_id, args.latitude_deg, args.longitude_deg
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

    def progress(self) -> float:
        """The safety floor's progress signal (gcs.safety_floor): the vehicle time the
        target was last seen, so orbiting a target in view is progress."""
        return -math.inf if self.last_seen_s is None else self.last_seen_s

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
