"""Vision-based obstacle avoidance as daemon behaviours (seed chapter 3, issue 8).

Four behaviours, registered in `gcs.behaviours`:

* ``single_obstacle``: the roll law of seed 3.2 (eq 3.10/3.11) under
  `guidance.single_obstacle.SingleObstacleSupervisor` (take command when an obstacle on the
  path is in view within ``engage_range_m``, hand back once it has left the view and is past);
* ``two_obstacles``: the backstepping law of seed 3.3 (eq 3.20) between the nearest obstacle
  left and the nearest right of the path, both within range; a lone obstacle on the path
  falls back to the single-obstacle supervisor;
* ``avoid_2d``: seed Algorithm 1 (`guidance.decision_2d.decide_2d`) on a level scan line
  built from the tracked obstacles;
* ``avoid_3d``: seed Algorithm 2 (`guidance.decision_3d.decide_3d`) on scan lines at several
  elevations, built from the tracked obstacles' vertical extents: pitch and roll setpoints.

Inputs. The pipeline hands every received frame to `observe_raw_frame` (an optional hook of the
Behaviour protocol); `gcs.behaviours.obstacle_tracks` turns it into red patches with exact
edge angles and runs one OOSM-EKF per obstacle, fed with the telemetry's inertial samples on
every tick, so the laws see range and bearing *now*, not 0.33 s ago. Position comes from
GLOBAL_POSITION_INT (flat earth around the first fix), heading from ATTITUDE.

Tiers (seed Fig 3.1): this is the reactive tier; while it wants command the mission's
setpoints are not flown. The mission course is latched when command is taken (the course
over ground the mission was flying) and used for the "on the path" and "past it" tests.
Range gate: ``engage_range_m`` (~70 m in the seed at 13 m/s) and ``ttc_s`` (time to
collision range / V): either makes an obstacle on the path a threat; mode switches to GUIDED
take up to one HEARTBEAT (1 s), which the defaults allow for.

Fallbacks (never a NaN setpoint):
* an obstacle that fills the view (both side edges cut by the border): maximum roll to the
  latched side and ``climb_pitch_deg`` (supervisor FILLS_VIEW; Algorithm 1/2's NO_GAP);
  with no track yet its range is taken as R / sin(half view), the farthest it can be;
* flickering detections: the supervisor coasts on the remembered obstacle for
  ``coast_timeout_s``; the scan-line behaviours keep command for ``hold_s`` after the last
  blocked decision instead of chattering between modes;
* any law raising ValueError (a geometry it refuses): wings level and climb, counted.

Gains (the ``[gcs] gains`` table, degrees at this edge) are mapped onto the laws' frozen
gains at configuration time; unknown names and gains that break the seed's constraints
(eta_d outside the view, 3.22 for k1) are refused there, by name.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from gcs.behaviours.interface import BehaviourInputs
from gcs.behaviours.obstacle_tracks import (
    FrameObstacle,
    ObstacleTracker,
    OverheadSolution,
    ParallaxRanger,
    TrackedObstacle,
    TrackerConfig,
    frame_obstacles,
    ray_circle_depth_m,
)
from gcs.config_schema import GcsConfig
from guidance.decision_2d import DecisionConfig, DecisionMode, ScanLine, decide_2d
from guidance.decision_3d import Decision3DConfig, PitchGains, decide_3d, pitch_rate_radps
from guidance.messages import AttitudeSetpoint, EdgeEstimate, PassSide
from guidance.single_obstacle import (
    AvoidanceMode,
    ObstacleSighting,
    SingleObstacleGains,
    SingleObstacleSupervisor,
    SupervisorConfig,
    SupervisorInput,
    SupervisorState,
)
from guidance.two_obstacles import TwoObstacleGains, two_obstacle_command
from vision.camera import CameraSpec
from vision.frames import euler_from_quaternion, wrap_pi
from vision.geodesy import GeodeticOrigin, ned_from_geodetic
from vision.messages import InertialSample

_SIDE_MEMORY_S = 10.0
"""How long a handed-back obstacle's pass side is kept for taking it on again."""

ESTIMATE_COLUMNS = 6
"""Columns of `VisionAvoidance.estimate_log` (and of a report's "estimates")."""

_DEFAULTS: Mapping[str, float] = {
    # camera (must match the [vision] table / the aircraft's forward camera)
    "hfov_deg": 60.0, "width_px": 640.0, "height_px": 480.0, "min_area_px": 20.0,
    # obstacles and tiers
    "obstacle_radius_m": 5.0, "engage_range_m": 90.0, "ttc_s": 3.0,
    "sighting_timeout_s": 0.8, "hold_s": 1.5,
    # single obstacle (seed 3.2)
    "k_per_s": 0.6, "edge_bearing_deg": 25.0, "roll_limit_deg": 40.0,
    "clearance_m": 10.0, "safety_margin_m": 8.0, "release_margin_m": 5.0,
    "coast_timeout_s": 2.0, "climb_pitch_deg": 12.0,
    # two obstacles (seed 3.3)
    "k1_per_s": 0.001, "k2_per_s": 0.6, "max_range_difference_m": 50.0,
    "design_airspeed_mps": 20.0, "two_half_fov_deg": 40.0, "min_gap_m": 8.0,
    # decision layers (seed 3.3.1)
    "safe_distance_m": 70.0, "path_clearance_m": 10.0, "pseudo_offset_m": 20.0,
    "max_gap_bearing_deg": 28.0, "k3_per_s": 0.8, "max_climb_deg": 12.0, "max_dive_deg": 10.0,
    "vertical_margin_m": 6.0,
}


@dataclass(frozen=True)
class AvoidanceGains:
    """The ``[gcs] gains`` of the avoidance behaviours, turned into the laws' frozen gains.

    Building it validates everything: an unknown key, a non-finite value, eta_d outside the
    camera's half view (seed 3.2), k1 breaking 3.22, a pseudo offset not above the minimum
    gap, all raise ValueError naming the gain.
    """

    values: Mapping[str, float]
    spec: CameraSpec = field(init=False)
    supervisor: SupervisorConfig = field(init=False)
    two: TwoObstacleGains = field(init=False)
    plane: DecisionConfig = field(init=False)
    pitch: PitchGains = field(init=False)
    tracker: TrackerConfig = field(init=False)

    def __post_init__(self) -> None:
        unknown = sorted(set(self.values) - set(_DEFAULTS))
        if unknown:
            raise ValueError(f"gcs.gains.{unknown[0]}: unknown avoidance gain (known: "
                             f"{', '.join(sorted(_DEFAULTS))})")
        v = {**_DEFAULTS, **{k: float(x) for k, x in self.values.items()}}
        for key, value in v.items():
            if not math.isfinite(value):
                raise ValueError(f"gcs.gains.{key}: must be finite, got {value}")
        for key in ("width_px", "height_px", "min_area_px"):
            if v[key] != int(v[key]) or v[key] < 1:
                raise ValueError(f"gcs.gains.{key}: must be a positive integer, got {v[key]}")
        object.__setattr__(self, "values", v)

        def build(keys: str, make: Any) -> Any:
            try:
                return make()
            except ValueError as exc:
                raise ValueError(f"gcs.gains ({keys}): {exc}") from None

        spec = build("hfov_deg, width_px, height_px", lambda: CameraSpec(
            int(v["width_px"]), int(v["height_px"]), math.radians(v["hfov_deg"]), 0.0, 0.0))
        half_fov = 0.5 * spec.hfov_rad
        if v["edge_bearing_deg"] >= math.degrees(half_fov):
            raise ValueError(f"gcs.gains.edge_bearing_deg: eta_d = {v['edge_bearing_deg']} deg "
                             f"must lie inside the half view ({math.degrees(half_fov):.1f} deg, "
                             "seed 3.2): the held edge would leave the image")
        single = build("k_per_s, edge_bearing_deg, roll_limit_deg", lambda: SingleObstacleGains(
            k_per_s=v["k_per_s"], edge_bearing_rad=math.radians(v["edge_bearing_deg"]),
            half_fov_rad=half_fov, roll_limit_rad=math.radians(v["roll_limit_deg"])))
        supervisor = build("engage_range_m, clearance_m, ...", lambda: SupervisorConfig(
            gains=single, engage_range_m=v["engage_range_m"], clearance_m=v["clearance_m"],
            safety_margin_m=v["safety_margin_m"], release_margin_m=v["release_margin_m"],
            coast_timeout_s=v["coast_timeout_s"], default_radius_m=v["obstacle_radius_m"],
            climb_pitch_rad=math.radians(v["climb_pitch_deg"])))
        two = build("k1_per_s, k2_per_s, max_range_difference_m, two_half_fov_deg",
                    lambda: TwoObstacleGains(
                        k1_per_s=v["k1_per_s"], k2_per_s=v["k2_per_s"],
                        half_fov_rad=math.radians(v["two_half_fov_deg"]),
                        max_range_difference_m=v["max_range_difference_m"],
                        airspeed_mps=v["design_airspeed_mps"],
                        roll_limit_rad=math.radians(v["roll_limit_deg"])))
        plane = build("safe_distance_m, min_gap_m, ...", lambda: DecisionConfig(
            safe_distance_m=v["safe_distance_m"], min_gap_m=v["min_gap_m"],
            path_clearance_m=v["path_clearance_m"], pseudo_offset_m=v["pseudo_offset_m"],
            max_gap_bearing_rad=math.radians(v["max_gap_bearing_deg"]),
            roll_limit_rad=math.radians(v["roll_limit_deg"])))
        pitch = build("k3_per_s, max_climb_deg, max_dive_deg", lambda: PitchGains(
            k3_per_s=v["k3_per_s"], max_climb_rad=math.radians(v["max_climb_deg"]),
            max_dive_rad=math.radians(v["max_dive_deg"])))
        tracker = build("obstacle_radius_m", lambda: TrackerConfig(
            object_radius_m=v["obstacle_radius_m"]))
        for key in ("ttc_s", "sighting_timeout_s", "hold_s", "vertical_margin_m"):
            if v[key] <= 0.0:
                raise ValueError(f"gcs.gains.{key}: must be > 0, got {v[key]}")
        for name, value in (("spec", spec), ("supervisor", supervisor), ("two", two),
                            ("plane", plane), ("pitch", pitch), ("tracker", tracker)):
            object.__setattr__(self, name, value)

    def __getitem__(self, key: str) -> float:
        return self.values[key]


@dataclass(frozen=True)
class _Own:
    """The aircraft now, in the behaviour's local frame."""

    time_s: float
    north_m: float
    east_m: float
    altitude_m: float
    yaw_rad: float
    pitch_rad: float
    course_rad: float
    airspeed_mps: float
    flight_path_rad: float


class VisionAvoidance:
    """Shared machinery of the four behaviours: tracking, own state, events, fallbacks.

    Subclasses implement `_decide(own, tracks) -> (setpoint or None, reason)`; None means the
    mission keeps (or gets back) control.
    """

    name = "vision_avoidance"
    # The lateral laws (3.2, 3.3, Alg. 1) say nothing about pitch: their pitch is read as a
    # flight-path angle (0 = hold the altitude at take-command, > 0 = the climb fallback).
    pitch_is_flight_path = True

    def __init__(self, config: GcsConfig) -> None:
        if config.steps:
            raise ValueError(f"behaviour {self.name!r} takes no steps")
        self.gains = AvoidanceGains(dict(config.gains))
        self.start_s = config.start_s
        self.tracker = ObstacleTracker(self.gains.tracker, self.gains.spec)
        self._origin: GeodeticOrigin | None = None
        self._last_inertial_ms: int | None = None
        self._decided_at: tuple[float, int] | None = None
        self._frames = 0
        self._setpoint: AttitudeSetpoint | None = None
        self._reason = "no obstacle"
        self._latched_course: float | None = None
        self._event_start: float | None = None
        self._event_reason = ""
        self.events: list[dict[str, object]] = []
        self.counts: dict[str, int] = {}
        # (time_s, range_m, bearing_rad, track_id, range_std_m, bearing_std_rad) of the
        # nearest track each decision: what the laws flew on, for the consistency figures.
        self.estimate_log: list[tuple[float, float, float, float, float, float]] = []
        self.frame_errors = 0
        self._last_frame_obstacles: list[FrameObstacle] = []
        self._hold_altitude_m: float | None = None
        self._alpha_rad: float | None = None
        self._alpha_time_s: float | None = None
        self._mission_geo: list[tuple[float, float]] = []
        self._legs: list[tuple[float, float, float, float]] | None = None
        self._roll_rad = 0.0

    # -- Behaviour protocol ----------------------------------------------------------

    def observe_raw_frame(self, frame: Any, spec: CameraSpec | None = None) -> bool:
        """A received camera frame (gcs.video_receiver.ReceivedFrame): its red patches go to
        the tracker at the frame's capture time. True: consumed (the pipeline skips its own
        vision and ticks); False: a frame of the wrong size, counted."""
        roll, pitch, _ = euler_from_quaternion(frame.attitude_q)
        try:
            obstacles = frame_obstacles(self.gains.spec, frame.image,
                                        frame.capture_time_boot_ms / 1000.0, roll, pitch,
                                        frame.position.relative_alt_m,
                                        int(self.gains["min_area_px"]))
        except ValueError:
            self.frame_errors += 1
            return False
        self._frames += 1
        self.tracker.add_frame(obstacles)
        self._last_frame_obstacles = obstacles
        return True

    def wants_command(self, state: BehaviourInputs) -> bool:
        self._update(state)
        return self._setpoint is not None

    def step(self, inputs: BehaviourInputs) -> AttitudeSetpoint | None:
        self._update(inputs)
        return self._setpoint

    def hand_back(self, inputs: BehaviourInputs, reason: str) -> None:
        self._close_event(inputs.time_s, reason)
        self._reset_law()
        self._latched_course = None
        self._setpoint = None

    def mission_downloaded(self, items: list[Any]) -> None:
        """The vehicle's mission (item 0 home, then its items; gcs.link.MissionItemInt): its
        NAV_WAYPOINT legs are where the aircraft will fly, which the take-command test looks
        along besides the current course (`_leg_course`)."""
        self._mission_geo = [(math.radians(it.x * 1e-7), math.radians(it.y * 1e-7))
                             for it in items[1:] if it.command == 16]
        self._legs = None

    def _mission_legs(self) -> list[tuple[float, float, float, float]]:
        """(north0, east0, north1, east1) of every leg in the local frame, the closing leg
        of a looping mission included (a leg too many only makes the test more careful)."""
        if self._legs is None and self._origin is not None:
            pts = [ned_from_geodetic(self._origin, lat, lon, 0.0)[:2]
                   for lat, lon in self._mission_geo]
            if len(pts) >= 3:
                pts.append(pts[0])
            self._legs = [(float(a[0]), float(a[1]), float(b[0]), float(b[1]))
                          for a, b in itertools.pairwise(pts)
                          if math.hypot(b[0] - a[0], b[1] - a[1]) > 1.0]
        return self._legs or []

    def _leg_course(self, own: _Own, track: TrackedObstacle, extra_m: float) -> float | None:
        """A mission leg passes within R + extra_m of the track's centre ahead of the
        aircraft (it will fly that leg, even while still turning onto it): the course to the
        leg's point abeam the centre (`_leg_course_to`), or None."""
        b = own.yaw_rad + track.bearing_rad
        return self._leg_course_to(own, own.north_m + track.range_m * math.cos(b),
                                   own.east_m + track.range_m * math.sin(b), track.radius_m,
                                   extra_m)

    def _leg_course_to(self, own: _Own, north_m: float, east_m: float, radius_m: float,
                       extra_m: float, past_course: bool = False) -> float | None:
        """The course from the aircraft to the point of the nearest mission leg abeam a disc
        (centre north_m, east_m), if that leg passes within radius_m + extra_m of the centre
        and the aircraft is not yet abeam the centre along it: a ray the supervisor's path
        test sees blocked. Once abeam: the leg's own course if `past_course` (a ray that
        leaves the disc behind), else None. None when no leg near the disc."""
        best: tuple[float, float] | None = None
        for n0, e0, n1, e1 in self._mission_legs():
            length = math.hypot(n1 - n0, e1 - e0)
            un, ue = (n1 - n0) / length, (e1 - e0) / length
            along = (north_m - n0) * un + (east_m - e0) * ue
            if not -radius_m <= along <= length + radius_m:
                continue
            lateral = abs((north_m - n0) * ue - (east_m - e0) * un)
            if lateral >= radius_m + extra_m or (best is not None and lateral >= best[0]):
                continue
            if (own.north_m - n0) * un + (own.east_m - e0) * ue >= along:
                if past_course:
                    best = (lateral, math.atan2(ue, un))
                continue
            fn, fe = n0 + along * un - own.north_m, e0 + along * ue - own.east_m
            course = math.atan2(fe, fn) if math.hypot(fn, fe) > 1.0 else math.atan2(ue, un)
            best = (lateral, course)
        return None if best is None else best[1]

    def _turning_course(self, own: _Own, track: TrackedObstacle, extra_m: float
                        ) -> float | None:
        """The track's centre within R + extra_m of the arc the aircraft flies at its present
        bank (turn rate g/V tan(phi)) over the time to reach it plus the TTC gate: the course
        from the aircraft to the arc's point nearest the centre; else None."""
        rate = 9.80665 / own.airspeed_mps * math.tan(self._roll_rad)
        if abs(rate) < 0.02:
            return None
        horizon_s = track.range_m / own.airspeed_mps + self.gains["ttc_s"]
        b = own.yaw_rad + track.bearing_rad
        dn, de = track.range_m * math.cos(b), track.range_m * math.sin(b)
        t = np.linspace(0.0, min(horizon_s, abs(math.pi / rate)), 64)
        heading = own.course_rad + rate * t
        radius = own.airspeed_mps / rate
        pn = radius * (np.sin(heading) - math.sin(own.course_rad))
        pe = -radius * (np.cos(heading) - math.cos(own.course_rad))
        miss = np.hypot(pn - dn, pe - de)
        k = int(np.argmin(miss))
        if miss[k] >= track.radius_m + extra_m or k == 0:
            return None
        return math.atan2(float(pe[k]), float(pn[k]))

    def _untracked_clipped(self, own: _Own, tracks: list[TrackedObstacle]
                           ) -> list[TrackedObstacle]:
        """Upright patches cut by one side of the image that no fresh track explains, as
        tracks at the farthest range their visible width allows (R / sin(width / 2)).

        The tracker starts no track on a clipped patch (its width gives no range), so a post
        first seen at the border -- a turn swinging the view onto it close in -- would
        otherwise never be answered."""
        out = []
        half = 0.5 * self.gains.spec.hfov_rad
        radius = self.gains["obstacle_radius_m"]
        gate = math.radians(6.0)
        for ob in self._last_frame_obstacles:
            if (ob.left_clipped == ob.right_clipped or not ob.upright
                    or own.time_s - ob.capture_time_s > self.gains["sighting_timeout_s"]):
                continue
            lo = -math.pi if ob.left_clipped else ob.left_rad - gate
            hi = math.pi if ob.right_clipped else ob.right_rad + gate
            if any(lo <= t.bearing_rad <= hi for t in tracks):
                continue
            width = max(ob.right_rad - ob.left_rad, 1e-3)
            rng = radius / math.sin(min(0.5 * width, half))
            offset = math.asin(min(radius / rng, 1.0))
            bearing = ob.right_rad - offset if ob.left_clipped else ob.left_rad + offset
            out.append(TrackedObstacle(-1, own.time_s, rng, bearing, radius, math.inf,
                                       ob.capture_time_s, ob, math.inf, -math.inf))
        return out

    def report(self) -> dict[str, object]:
        return {"report_fields": {"avoidance_events": list(self.events)},
                "avoidance_events": list(self.events), "decisions": dict(self.counts),
                "tracker": dict(self.tracker.outcomes), "frames_observed": self._frames,
                "frame_errors": self.frame_errors,
                "estimates": [list(e) for e in self.estimate_log]}

    # -- shared --------------------------------------------------------------------

    def _own(self, inputs: BehaviourInputs) -> _Own | None:
        tel = inputs.telemetry
        att, pos, air = tel.attitude, tel.position, tel.air_data
        if att is None or pos is None or air is None or not air.airspeed_mps > 1.0:
            return None
        lat, lon = math.radians(pos.latitude_deg), math.radians(pos.longitude_deg)
        if self._origin is None:
            self._origin = GeodeticOrigin(lat, lon, 0.0)
        north, east, _ = ned_from_geodetic(self._origin, lat, lon, 0.0)
        vn, ve, _ = pos.velocity_ned_mps
        course = math.atan2(ve, vn) if math.hypot(vn, ve) > 2.0 else att.yaw_rad
        gamma = math.asin(max(-1.0, min(1.0, air.climb_rate_mps / air.airspeed_mps)))
        return _Own(inputs.time_s, north, east, pos.relative_altitude_m, att.yaw_rad,
                    att.pitch_rad, course, air.airspeed_mps, gamma)

    def _feed_inertial(self, inputs: BehaviourInputs) -> None:
        tel = inputs.telemetry
        att, air = tel.attitude, tel.air_data
        if att is None or air is None or not air.airspeed_mps > 1.0:
            return
        if abs(att.roll_rad) >= math.pi / 2 or att.time_boot_ms == self._last_inertial_ms:
            return
        self._last_inertial_ms = att.time_boot_ms
        self._roll_rad = att.roll_rad
        wind_n, wind_e = (0.0, 0.0) if tel.wind is None else tel.wind.velocity_to_ned_mps
        self.tracker.add_inertial(InertialSample(
            att.time_boot_ms / 1000.0, air.airspeed_mps, att.roll_rad, heading_rad=att.yaw_rad,
            pitch_rad=att.pitch_rad, wind_north_mps=wind_n, wind_east_mps=wind_e))

    def _fresh(self, tracks: list[TrackedObstacle], now_s: float) -> list[TrackedObstacle]:
        """Tracks whose obstacle was in the image recently (the camera still sees it)."""
        limit = self.gains["sighting_timeout_s"]
        return [t for t in tracks if now_s - t.last_seen_s <= limit]

    def _threat_range_m(self, own: _Own) -> float:
        """Engage range: engage_range_m, or ttc_s at the current airspeed if that is more."""
        return max(self.gains["engage_range_m"], self.gains["ttc_s"] * own.airspeed_mps)

    def _update(self, inputs: BehaviourInputs) -> None:
        self._feed_inertial(inputs)
        key = (inputs.time_s, self._frames)
        if self._decided_at == key:
            return
        self._decided_at = key
        own = self._own(inputs)
        if own is None or inputs.time_s < self.start_s:
            self._setpoint = None
            return
        tracks = self.tracker.tracks()
        if tracks:
            t = tracks[0]
            self.estimate_log.append((t.time_s, t.range_m, t.bearing_rad, float(t.track_id),
                                      t.range_std_m, t.bearing_std_rad))
        try:
            setpoint, reason = self._decide(own, tracks)
        except ValueError as exc:
            setpoint = AttitudeSetpoint(0.0, math.radians(self.gains["climb_pitch_deg"]),
                                        inputs.time_s)
            reason = f"law refused the geometry ({exc}): wings level and climb"
        self._track_alpha(own)
        if setpoint is None:
            self._hold_altitude_m = None
        elif self.pitch_is_flight_path:
            setpoint = AttitudeSetpoint(setpoint.roll_rad, self._pitch_for(own, setpoint.pitch_rad),
                                        setpoint.time_s)
        self.counts[reason] = self.counts.get(reason, 0) + 1
        if setpoint is not None and self._event_start is None:
            self._event_start = inputs.time_s
            self._event_reason = reason
        if setpoint is None and self._event_start is not None:
            self._close_event(inputs.time_s, reason)
        self._setpoint = setpoint
        self._reason = reason

    def _track_alpha(self, own: _Own) -> None:
        """Low-passed angle of attack, pitch - flight-path angle (1 s time constant: gusts)."""
        alpha = min(max(own.pitch_rad - own.flight_path_rad, -0.1), 0.3)
        if self._alpha_rad is None or self._alpha_time_s is None:
            self._alpha_rad = alpha
        else:
            dt = min(max(own.time_s - self._alpha_time_s, 0.0), 1.0)
            self._alpha_rad += (alpha - self._alpha_rad) * dt
        self._alpha_time_s = own.time_s

    def _pitch_for(self, own: _Own, flight_path_rad: float) -> float:
        """Pitch setpoint flying `flight_path_rad` (0: hold the altitude of take-command).

        The autopilot holds pitch, not altitude, in GUIDED: a pitch of 0 would descend at
        the angle of attack (about 8 deg on the Aerosonde), so the angle of attack is added.
        """
        if flight_path_rad == 0.0:
            if self._hold_altitude_m is None:
                self._hold_altitude_m = own.altitude_m
            gamma = min(max(0.08 * (self._hold_altitude_m - own.altitude_m), -0.1), 0.1)
        else:
            self._hold_altitude_m = None
            gamma = flight_path_rad
        alpha = self._alpha_rad if self._alpha_rad is not None else 0.0
        return min(max(gamma + alpha, -1.2), 1.2)

    def _close_event(self, time_s: float, reason: str) -> None:
        if self._event_start is None:
            return
        self.events.append({"start_s": self._event_start, "end_s": time_s,
                            "behaviour": self.name, "start_reason": self._event_reason,
                            "end_reason": reason})
        self._event_start = None

    def _course(self, own: _Own) -> float:
        if self._latched_course is None:
            return own.course_rad
        return self._latched_course

    def _reset_law(self) -> None:
        """Forget the law's latched state (subclasses)."""

    def _decide(self, own: _Own, tracks: list[TrackedObstacle]
                ) -> tuple[AttitudeSetpoint | None, str]:
        raise ValueError(f"behaviour {self.name} has no decision rule")

    # -- helpers for the subclasses ------------------------------------------------

    def _on_path(self, own: _Own, track: TrackedObstacle, course: float, extra_m: float) -> bool:
        """Ahead along `course` and passing within R + extra_m of the centre."""
        rel = wrap_pi(own.yaw_rad + track.bearing_rad - course)
        along = track.range_m * math.cos(rel)
        lateral = abs(track.range_m * math.sin(rel))
        return along > 0.0 and lateral < track.radius_m + extra_m

    def _sighting(self, track: TrackedObstacle) -> ObstacleSighting:
        half = 0.5 * self.gains.spec.hfov_rad
        left, right = track.left_edge_rad, track.right_edge_rad
        left_clipped = track.last.left_clipped or left <= -half
        right_clipped = track.last.right_clipped or right >= half
        lim = math.pi / 2 - 1e-3
        return ObstacleSighting(track.tangent_range_m, max(left, -lim), min(right, lim),
                                left_clipped, right_clipped)

    def _fills_view_sighting(self, now_s: float) -> ObstacleSighting | None:
        """A sighting for a patch that fills the image's width with no track behind it."""
        big = [o for o in self._last_frame_obstacles if o.fills_width
               and now_s - o.capture_time_s <= self.gains["sighting_timeout_s"]]
        if not big:
            return None
        half = 0.5 * self.gains.spec.hfov_rad
        radius = self.gains["obstacle_radius_m"]
        range_m = radius / math.sin(half)
        return ObstacleSighting(math.sqrt(max(range_m**2 - radius**2, 1.0)), -half, half,
                                True, True)


class SingleObstacleBehaviour(VisionAvoidance):
    """``single_obstacle``: seed 3.2 under its take-command supervisor (module docstring)."""

    name = "single_obstacle"

    def __init__(self, config: GcsConfig) -> None:
        super().__init__(config)
        self.supervisor = SingleObstacleSupervisor(self.gains.supervisor)
        self.state = SupervisorState()
        self._border_turn: tuple[float, float] | None = None  # (until_s, roll sign)
        # (time_s, north_m, east_m, side) of the last obstacle handed back
        self._released: tuple[float, float, float, PassSide] | None = None

    def _reset_law(self) -> None:
        self.state = SupervisorState()
        self._border_turn = None

    def _primary(self, own: _Own, tracks: list[TrackedObstacle]
                 ) -> tuple[ObstacleSighting | None, float, TrackedObstacle | None]:
        """The sighting the supervisor answers, the course it judges the path along, and
        (taking command) the threat it comes from."""
        half = 0.5 * self.gains.spec.hfov_rad
        recent = self._fresh(tracks, own.time_s)
        fresh = [t for t in recent if abs(t.bearing_rad) < half + 0.2]
        course = self._course(own)
        if self.state.mode is not AvoidanceMode.MISSION:
            # No border-clipped stand-ins here: their range is only an upper bound, and
            # the post being passed, cut by the border as it leaves the view, would drag
            # the remembered disc out to that bound (the law then turns back toward it).
            # Keep holding the obstacle the supervisor latched: the one nearest its memory.
            def miss(t: TrackedObstacle) -> float:
                b = own.yaw_rad + t.bearing_rad
                n = own.north_m + t.range_m * math.cos(b) - self.state.obstacle_north_m
                e = own.east_m + t.range_m * math.sin(b) - self.state.obstacle_east_m
                return math.hypot(n, e)

            near = [t for t in fresh if miss(t) < 3.0 * t.radius_m + 10.0]
            if near:
                return self._sighting(min(near, key=miss)), course, None
            return self._fills_view_sighting(own.time_s), course, None
        # A patch a recent track explains is no stand-in, wherever the track's bearing has
        # moved since (it may have left the gate above while its patch is still cut by
        # the border).
        fresh += self._untracked_clipped(own, recent)
        extra = self.gains["clearance_m"]
        gate = self._threat_range_m(own)
        # Nearest first: where the aircraft flies now (course ray), where its bank takes it,
        # and the mission leg it is on or turning onto; the path is then judged along that.
        for t in sorted(fresh, key=lambda t: t.range_m):
            if t.tangent_range_m > gate:
                continue
            if self._on_path(own, t, course, extra):
                return self._sighting(t), course, t
            for predicted in (self._turning_course(own, t, extra),
                              self._leg_course(own, t, extra)):
                if predicted is not None:
                    return self._sighting(t), predicted, t
        return self._fills_view_sighting(own.time_s), course, None

    def _decide(self, own: _Own, tracks: list[TrackedObstacle]
                ) -> tuple[AttitudeSetpoint | None, str]:
        sighting, course, threat = self._primary(own, tracks)
        if (self.state.mode is AvoidanceMode.MISSION and sighting is not None
                and sighting.range_m > self._threat_range_m(own)):
            sighting = None
        if self.state.mode is AvoidanceMode.MISSION:
            if sighting is not None and threat is not None and threat.track_id < 0:
                # A threat cut by the image border, untracked: its range is only a bound
                # (the post may be nearer) and the edge law would turn toward the hidden
                # side. The strongest manoeuvre the limits allow, away from that border,
                # until it is tracked (the law takes over) or gone for sighting_timeout_s.
                sign = 1.0 if threat.last.left_clipped else -1.0
                self._border_turn = (own.time_s + self.gains["sighting_timeout_s"], sign)
            if self._border_turn is not None and own.time_s <= self._border_turn[0]:
                roll = self._border_turn[1] * math.radians(self.gains["roll_limit_deg"])
                return (AttitudeSetpoint(roll, 0.0, own.time_s),
                        "post cut by the image border: turning away at the roll limit")
            self._border_turn = None
        # The supervisor's engage gate is engage_range_m; widen it to the TTC gate.
        cfg = self.supervisor.config
        gate = self._threat_range_m(own)
        if abs(cfg.engage_range_m - gate) > 1.0:
            self.supervisor = SingleObstacleSupervisor(replace(cfg, engage_range_m=gate))
        was_mission = self.state.mode is AvoidanceMode.MISSION
        if not was_mission:
            # The mission flies back onto its leg once handed back: judge the path along
            # that leg, not along the course latched at take-command. Before abeam the
            # obstacle still stands on it (a turn away makes the latched course miss the
            # post while the turn back onto the leg runs into it); from abeam on, the leg
            # leaves it behind, and holding on would only circle it (Theorem 3.2.1).
            st = self.state
            ahead = self._leg_course_to(own, st.obstacle_north_m, st.obstacle_east_m,
                                        st.obstacle_radius_m, self.gains["clearance_m"]
                                        + self.gains["release_margin_m"], past_course=True)
            if ahead is not None:
                course = ahead
        inp = SupervisorInput(own.time_s, own.north_m, own.east_m, own.yaw_rad,
                              own.airspeed_mps, course, sighting,
                              self._remembered_side(own, threat) if was_mission else None)
        before = self.state
        self.state, out = self.supervisor.step(self.state, inp)
        if out.setpoint is None:
            if before.side is not None:
                self._released = (own.time_s, before.obstacle_north_m, before.obstacle_east_m,
                                  before.side)
            self._latched_course = None
            return None, out.reason
        if was_mission:
            self._latched_course = course
        return out.setpoint, out.reason

    def _remembered_side(self, own: _Own, threat: TrackedObstacle | None) -> PassSide | None:
        """The side an obstacle handed back less than `_SIDE_MEMORY_S` ago was passed on,
        if `threat` is that obstacle (its centre within 3 R + 10 m of where it was)."""
        if self._released is None or threat is None:
            return None
        time_s, north_m, east_m, side = self._released
        if own.time_s - time_s > _SIDE_MEMORY_S:
            return None
        b = own.yaw_rad + threat.bearing_rad
        miss = math.hypot(own.north_m + threat.range_m * math.cos(b) - north_m,
                          own.east_m + threat.range_m * math.sin(b) - east_m)
        return side if miss < 3.0 * threat.radius_m + 10.0 else None


class TwoObstaclesBehaviour(SingleObstacleBehaviour):
    """``two_obstacles``: fly between the nearest obstacle left and right of the path with
    the law of seed 3.3; a lone obstacle on the path goes to the single-obstacle supervisor.

    The pair's centres are remembered in the local frame while it is tracked: at an acute
    approach the nearer post leaves the image (and its track is lost) before the gap is
    reached, and the law then flies the remembered positions seen from the aircraft now.
    Command is handed back `hold_s` after the aircraft is past both posts along the latched
    course (or when the pair has not been tracked for twice `coast_timeout_s`).
    """

    name = "two_obstacles"

    def __init__(self, config: GcsConfig) -> None:
        super().__init__(config)
        self._memory: tuple[tuple[float, float], tuple[float, float]] | None = None
        self._pair_last_s = -math.inf
        self._passed_s: float | None = None

    def _reset_law(self) -> None:
        super()._reset_law()
        self._memory = None
        self._passed_s = None

    def _pair_tracks(self, own: _Own, tracks: list[TrackedObstacle]
                     ) -> tuple[TrackedObstacle, TrackedObstacle] | None:
        course = self._course(own)
        gate = self._threat_range_m(own)
        live = tracks if self._memory is not None else self._fresh(tracks, own.time_s)
        near = [t for t in live if t.range_m <= gate]
        left = [t for t in near if wrap_pi(own.yaw_rad + t.bearing_rad - course) < 0.0]
        right = [t for t in near if wrap_pi(own.yaw_rad + t.bearing_rad - course) >= 0.0]
        if not left or not right:
            return None
        a, b = left[0], right[0]
        gap = _distance_between(a, b) - a.radius_m - b.radius_m
        if gap < self.gains["min_gap_m"]:
            return None
        return a, b

    @staticmethod
    def _world(own: _Own, t: TrackedObstacle) -> tuple[float, float]:
        b = own.yaw_rad + t.bearing_rad
        return own.north_m + t.range_m * math.cos(b), own.east_m + t.range_m * math.sin(b)

    def _past(self, own: _Own) -> bool:
        """Beyond both remembered posts (plus their radius and 5 m) along the latched course."""
        if self._memory is None:
            return False
        c = self._course(own)
        un, ue = math.cos(c), math.sin(c)
        radius = self.gains["obstacle_radius_m"]
        ahead = max((n - own.north_m) * un + (e - own.east_m) * ue for n, e in self._memory)
        return ahead < -(radius + 5.0)

    def _law(self, own: _Own, left: EdgeEstimate, right: EdgeEstimate, note: str
             ) -> tuple[AttitudeSetpoint, str]:
        cmd = two_obstacle_command(left, right, self.gains.two)
        self.last_two_command = cmd
        reason = f"between two obstacles{note}" + (" (3.22 clamp active)" if cmd.acos_clamped
                                                   else "")
        return AttitudeSetpoint(cmd.roll_rad, 0.0, own.time_s), reason

    def _remembered_edges(self, own: _Own) -> tuple[EdgeEstimate, EdgeEstimate] | None:
        assert self._memory is not None
        radius = self.gains["obstacle_radius_m"]
        edges = []
        for (n, e), sign in zip(self._memory, (1.0, -1.0), strict=True):
            rng = math.hypot(n - own.north_m, e - own.east_m)
            if rng <= radius + 1.0:
                return None
            centre = wrap_pi(math.atan2(e - own.east_m, n - own.north_m) - own.yaw_rad)
            edge = wrap_pi(centre + sign * math.asin(radius / rng))
            edges.append(EdgeEstimate(math.sqrt(rng**2 - radius**2), edge))
        return edges[0], edges[1]

    def _decide(self, own: _Own, tracks: list[TrackedObstacle]
                ) -> tuple[AttitudeSetpoint | None, str]:
        pair = self._pair_tracks(own, tracks) if self._passed_s is None else None
        if self.state.mode is not AvoidanceMode.MISSION:
            if pair is None:
                return super()._decide(own, tracks)
            # A second obstacle has come into range beside the one being avoided: the
            # single-obstacle pass would turn toward it; the gap between them is the way.
            self.state = SupervisorState()
        if pair is not None:
            if self._memory is None and self._latched_course is None:
                self._latched_course = own.course_rad
            self._memory = (self._world(own, pair[0]), self._world(own, pair[1]))
            self._pair_last_s = own.time_s
        if self._memory is None:
            return super()._decide(own, tracks)
        if self._passed_s is None and self._past(own):
            self._passed_s = own.time_s
        if self._passed_s is not None:
            if own.time_s - self._passed_s <= self.gains["hold_s"]:
                return AttitudeSetpoint(0.0, 0.0, own.time_s), "passing the gap"
            self._reset_law()
            self._latched_course = None
            return None, "passed between the obstacles"
        if own.time_s - self._pair_last_s > 2.0 * self.gains["coast_timeout_s"]:
            self._reset_law()
            self._latched_course = None
            return None, "pair lost beyond the coast timeout"
        if pair is not None:
            left_ob, right_ob = pair
            return self._law(own, EdgeEstimate(left_ob.tangent_range_m, left_ob.right_edge_rad),
                             EdgeEstimate(right_ob.tangent_range_m, right_ob.left_edge_rad), "")
        edges = self._remembered_edges(own)
        if edges is None:
            return AttitudeSetpoint(0.0, 0.0, own.time_s), "passing the gap"
        return self._law(own, edges[0], edges[1], " (remembered)")


def _distance_between(a: TrackedObstacle, b: TrackedObstacle) -> float:
    ax, ay = a.range_m * math.cos(a.bearing_rad), a.range_m * math.sin(a.bearing_rad)
    bx, by = b.range_m * math.cos(b.bearing_rad), b.range_m * math.sin(b.bearing_rad)
    return math.hypot(ax - bx, ay - by)


class Avoid2DBehaviour(VisionAvoidance):
    """``avoid_2d``: seed Algorithm 1 on the level scan line of the tracked obstacles."""

    name = "avoid_2d"
    samples = 121

    def __init__(self, config: GcsConfig) -> None:
        super().__init__(config)
        self._blocked_last_s = -math.inf
        self._last_setpoint: AttitudeSetpoint | None = None

    def _reset_law(self) -> None:
        self._blocked_last_s = -math.inf
        self._last_setpoint = None

    def _bearings(self) -> np.ndarray:
        half = 0.5 * self.gains.spec.hfov_rad
        return np.linspace(-half, half, self.samples)

    def _line(self, tracks: list[TrackedObstacle], elevation_rad: float = 0.0,
              own_altitude_m: float | None = None) -> ScanLine:
        bearings = self._bearings()
        depth = np.full(bearings.shape, np.inf)
        for t in tracks:
            if own_altitude_m is not None:
                horizontal = max(t.range_m - t.radius_m, 1.0)
                up = own_altitude_m + horizontal * math.tan(elevation_rad)
                if not t.bottom_altitude_m <= up <= t.top_altitude_m:
                    continue
            depth = np.minimum(depth, ray_circle_depth_m(bearings, t.range_m, t.bearing_rad,
                                                         t.radius_m))
        return ScanLine(bearings, depth, elevation_rad)

    def _hold(self, own: _Own, setpoint: AttitudeSetpoint | None, reason: str
              ) -> tuple[AttitudeSetpoint | None, str]:
        if setpoint is not None:
            self._blocked_last_s = own.time_s
            self._last_setpoint = setpoint
            if self._latched_course is None:
                self._latched_course = own.course_rad
            return setpoint, reason
        if self._last_setpoint is not None and own.time_s - self._blocked_last_s <= \
                self.gains["hold_s"]:
            # A flickering or just-passed obstacle: keep the last command briefly.
            held = AttitudeSetpoint(self._last_setpoint.roll_rad, self._last_setpoint.pitch_rad,
                                    own.time_s)
            return held, "holding the last decision"
        self._last_setpoint = None
        self._latched_course = None
        return None, reason

    def _decide(self, own: _Own, tracks: list[TrackedObstacle]
                ) -> tuple[AttitudeSetpoint | None, str]:
        fresh = self._fresh(tracks, own.time_s)
        path = wrap_pi(self._course(own) - own.yaw_rad)
        fill = self._fills_view_sighting(own.time_s)
        if fill is not None:
            return self._hold(own, AttitudeSetpoint(
                math.radians(self.gains["roll_limit_deg"]),
                math.radians(self.gains["climb_pitch_deg"]), own.time_s),
                "obstacle fills the view: turn away and climb")
        decision = decide_2d(self._line(fresh), path, self.gains.plane, self.gains.two)
        if decision.mode is DecisionMode.MISSION or decision.roll_rad is None:
            return self._hold(own, None, "path clear")
        pitch = math.radians(self.gains["climb_pitch_deg"]) if decision.climb_requested else 0.0
        reason = "flying the chosen gap" if decision.mode is DecisionMode.GAP else \
            "no feasible gap: maximum roll and climb"
        return self._hold(own, AttitudeSetpoint(decision.roll_rad, pitch, own.time_s), reason)


class Avoid3DBehaviour(Avoid2DBehaviour):
    """``avoid_3d``: seed Algorithm 2 over scan lines at several elevations (roll and pitch).

    Besides the tracked cylinders, a patch wider than tall with its bottom edge in view (an
    overpass deck, Fig 3.19) is ranged by `ParallaxRanger` and enters every
    line whose ray at the deck's range passes within `vertical_margin_m` of its height band;
    only a patch clipped on all four sides triggers the fill-the-view fallback.
    """

    name = "avoid_3d"
    pitch_is_flight_path = False
    elevations_deg = (-12.5, -10.0, -7.5, -5.0, -2.5, 0.0, 2.5, 5.0, 7.5, 10.0, 12.5)

    def __init__(self, config: GcsConfig) -> None:
        super().__init__(config)
        self._last_time_s: float | None = None
        self.ranger = ParallaxRanger()
        self._axis: tuple[float, float] | None = None
        self._own_now: _Own | None = None
        self.deck: OverheadSolution | None = None
        self._gamma_cmd: float | None = None
        self._committed = False

    def observe_raw_frame(self, frame: Any, spec: CameraSpec | None = None) -> bool:
        if not super().observe_raw_frame(frame, spec):
            return False
        if self._origin is None or self._own_now is None:
            return True
        wide = [o for o in self._last_frame_obstacles if not o.upright]
        if not wide:
            return True
        ob = max(wide, key=lambda o: o.area_px)
        if self._axis is None:
            c = self._own_now.course_rad
            self._axis = (math.cos(c), math.sin(c))
        pos = frame.position
        north, east, _ = ned_from_geodetic(self._origin, pos.lat_rad, pos.lon_rad, 0.0)
        along = north * self._axis[0] + east * self._axis[1]
        self.ranger.add(ob.capture_time_s, along, pos.relative_alt_m, ob.bottom_elevation_rad,
                        None if ob.top_clipped else ob.top_elevation_rad)
        return True

    def _reset_law(self) -> None:
        super()._reset_law()
        self._gamma_cmd = None
        self._committed = False

    def _deck_range_m(self, own: _Own) -> float | None:
        last = self.ranger.last_time_s
        stale = last is None or own.time_s - last > 2.0 * self.gains["hold_s"]
        # Committed under the deck, its edge may leave the view (or stop changing) close in:
        # the last solution still says where the deck is, and forgetting it would hand the
        # aircraft back to a mission that climbs into it.
        if self._axis is None or (stale and not (self._committed and self.deck is not None)):
            self.deck = None
            return None
        solution = self.ranger.solve()
        if solution is not None:
            self.deck = solution
        if self.deck is None:
            return None
        along = own.north_m * self._axis[0] + own.east_m * self._axis[1]
        return self.deck.along_m - along

    def _lines(self, own: _Own, fresh: list[TrackedObstacle]) -> list[ScanLine]:
        lines = [self._line(fresh, math.radians(e), own.altitude_m) for e in self.elevations_deg]
        deck_range = self._deck_range_m(own)
        if deck_range is None or self.deck is None or deck_range <= 0.0:
            return lines
        margin = self.gains["vertical_margin_m"]
        out = []
        for line in lines:
            up = own.altitude_m + deck_range * math.tan(line.elevation_rad)
            if self.deck.bottom_m - margin <= up <= self.deck.top_m + margin:
                depth = np.minimum(line.depths_m, deck_range)
                line = ScanLine(line.bearings_rad, depth, line.elevation_rad)
            out.append(line)
        return out

    def _decide(self, own: _Own, tracks: list[TrackedObstacle]
                ) -> tuple[AttitudeSetpoint | None, str]:
        self._own_now = own
        fresh = self._fresh(tracks, own.time_s)
        boxed = [o for o in self._last_frame_obstacles if o.fills_width and o.top_clipped
                 and o.bottom_clipped
                 and own.time_s - o.capture_time_s <= self.gains["sighting_timeout_s"]]
        if boxed:
            return self._hold(own, AttitudeSetpoint(
                math.radians(self.gains["roll_limit_deg"]),
                math.radians(self.gains["climb_pitch_deg"]), own.time_s),
                "obstacle fills the view: turn away and climb")
        lines = self._lines(own, fresh)
        path = wrap_pi(self._course(own) - own.yaw_rad)
        dt = 0.04 if self._last_time_s is None else min(max(own.time_s - self._last_time_s,
                                                            0.01), 0.2)
        self._last_time_s = own.time_s
        deck_range = self._deck_range_m(own)
        if (self.deck is not None and deck_range is not None
                and deck_range > -own.airspeed_mps * self.gains["hold_s"]
                and deck_range < 3.0 * own.airspeed_mps and own.altitude_m < self.deck.top_m
                and (self._committed or (self._gamma_cmd is not None and self._gamma_cmd < 0.0)
                     or own.altitude_m < self.deck.bottom_m)):
            # Committed to the dive under the deck: close in, its margin band blocks every
            # line, and the seed's no-gap fallback (climb) would fly into it; from below its
            # bottom within 3 s no climb clears its top either. Fly to vertical_margin_m below
            # the deck on altitude feedback (both ways: the pull-out of the dive leaves the
            # aircraft climbing) until a hold_s flight past its near face.
            self._committed = True
            target_m = self.deck.bottom_m - self.gains["vertical_margin_m"]
            self._gamma_cmd = min(max(0.08 * (target_m - own.altitude_m),
                                      -self.gains.pitch.max_dive_rad), 0.05)
            # The current pitch - flight path, as in the gap law below: the low-passed alpha
            # is inflated by the pull-out (pitch leads the flight path) and would hold the
            # climb; this way the pitch setpoint moves by the flight-path error.
            alpha = own.pitch_rad - own.flight_path_rad
            pitch = self._gamma_cmd + alpha
            return self._hold(own, AttitudeSetpoint(0.0, min(max(pitch, -1.2), 1.2),
                                                    own.time_s),
                              "committed under the overhead obstacle: holding the flight path")
        config = Decision3DConfig(plane=self.gains.plane, pitch=self.gains.pitch)
        # alpha is not ~0 on the Aerosonde (about 8 deg nose up in level flight): the law's
        # vertical angle is taken from the flight path, not the nose (seed 3.3.1 assumes
        # they coincide), and the pitch setpoint adds the current alpha back.
        decision = decide_3d(lines, path, own.flight_path_rad, own.airspeed_mps, dt, config,
                             self.gains.two)
        if decision.mode is DecisionMode.MISSION or decision.setpoint is None:
            self._gamma_cmd = None
            return self._hold(own, None, "path clear")
        sp = decision.setpoint
        if decision.mode is not DecisionMode.GAP or decision.eta_theta_rad is None \
                or decision.gap is None:
            self._gamma_cmd = None
            return self._hold(own, AttitudeSetpoint(sp.roll_rad, sp.pitch_rad, own.time_s),
                              "no feasible gap: maximum roll and climb")
        # Eq 3.26 is a pitch *rate*: integrate it into a commanded flight-path angle that
        # persists between ticks (integrating from the measured angle each tick would
        # leave the command within rate x dt of the aircraft and never get there).
        if self._gamma_cmd is None:
            self._gamma_cmd = own.flight_path_rad
        rate = pitch_rate_radps(decision.gap.midpoint_range_m, decision.eta_theta_rad,
                                own.airspeed_mps, self.gains.pitch)
        limits = self.gains.pitch
        self._gamma_cmd = min(max(self._gamma_cmd + rate * dt, -limits.max_dive_rad),
                              limits.max_climb_rad)
        alpha = own.pitch_rad - own.flight_path_rad
        pitch = min(max(self._gamma_cmd + alpha, -1.2), 1.2)
        return self._hold(own, AttitudeSetpoint(sp.roll_rad, pitch, own.time_s),
                          "flying the cheapest gap")


BEHAVIOUR_CLASSES: Mapping[str, type[VisionAvoidance]] = {
    cls.name: cls for cls in (SingleObstacleBehaviour, TwoObstaclesBehaviour, Avoid2DBehaviour,
                              Avoid3DBehaviour)
}
