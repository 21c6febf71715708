"""What the vision avoidance behaviours share (`gcs.behaviours.avoidance`): the tracker fed
with every frame and inertial sample, the aircraft's state in the local frame, the mission's
legs and the threat predictions along them and along the turn being flown, the border
stand-ins, events and counts, the pitch of the lateral laws and the fallbacks."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from gcs.behaviours.avoidance_gains import AvoidanceGains
from gcs.behaviours.interface import BehaviourInputs
from gcs.behaviours.obstacle_tracks import (
    FrameObstacle,
    ObstacleTracker,
    TrackedObstacle,
    TrackerConfig,
    frame_obstacles,
)
from gcs.config_schema import GcsConfig
from guidance.messages import AttitudeSetpoint
from guidance.single_obstacle import ObstacleSighting
from vision.camera import CameraSpec
from vision.frames import euler_from_quaternion, wrap_pi
from vision.geodesy import GeodeticOrigin, ned_from_geodetic
from vision.messages import InertialSample

# Below this GPS ground speed the course is taken to be the heading.
_MOVING_MPS = 2.0

ESTIMATE_COLUMNS = 6
"""Columns of `VisionAvoidance.estimate_log` (and of a report's "estimates")."""


@dataclass(frozen=True)
class OwnState:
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
    ground_velocity_ne_mps: tuple[float, float] | None = None
    """GPS ground velocity (north, east), None where not known."""

    @property
    def ground_speed_mps(self) -> float | None:
        """GPS ground speed; None where not known or below 2 m/s (course_rad is then the
        heading)."""
        if self.ground_velocity_ne_mps is None:
            return None
        speed = math.hypot(*self.ground_velocity_ne_mps)
        return speed if speed > _MOVING_MPS else None


class VisionAvoidance:
    """Shared machinery of the four behaviours: tracking, own state, events, fallbacks.

    Subclasses implement `_decide(own, tracks) -> (setpoint or None, reason)`; None means the
    mission keeps (or gets back) control.
    """

    name = "vision_avoidance"
    # The lateral laws (3.2, 3.3, Alg. 1) say nothing about pitch: their pitch is read as a
    # flight-path angle (0 = hold the altitude at take-command, > 0 = the climb fallback).
    pitch_is_flight_path = True

    def tracker_config(self) -> TrackerConfig:
        """The configuration of this behaviour's obstacle tracker (the gains' own)."""
        return self.gains.tracker

    def __init__(self, config: GcsConfig) -> None:
        if config.steps:
            raise ValueError(f"behaviour {self.name!r} takes no steps")
        self.gains = AvoidanceGains(dict(config.gains))
        self.start_s = config.start_s
        self.tracker = ObstacleTracker(self.tracker_config(), self.gains.spec)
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

    @property
    def reason(self) -> str:
        """Why the behaviour does what it does now (its last decision's reason)."""
        return self._reason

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

    def _leg_course(self, own: OwnState, track: TrackedObstacle, extra_m: float
                    ) -> tuple[float, float] | None:
        """A mission leg passes within R + extra_m of the track's centre ahead of the
        aircraft (it will fly that leg, even while still turning onto it): the course to the
        leg's point abeam the centre (`_leg_course_to`) and the leg's own course, the way
        the aircraft passes the track; or None."""
        north_m, east_m = track_centre_ne(own, track)
        for _, leg_course, abeam_n, abeam_e, past in self._legs_near(
                own, north_m, east_m, track.radius_m, extra_m):
            if not past:
                return _course_to(own, abeam_n, abeam_e, leg_course), leg_course
        return None

    def _legs_near(self, own: OwnState, north_m: float, east_m: float, radius_m: float,
                   extra_m: float) -> list[tuple[float, float, float, float, bool]]:
        """The mission legs passing within radius_m + extra_m of a disc's centre (north_m,
        east_m) alongside it, nearest first: (lateral miss, leg course, north, east of the
        leg's point abeam the centre, the aircraft already abeam or beyond it)."""
        out = []
        for n0, e0, n1, e1 in self._mission_legs():
            length = math.hypot(n1 - n0, e1 - e0)
            un, ue = (n1 - n0) / length, (e1 - e0) / length
            along = (north_m - n0) * un + (east_m - e0) * ue
            if not -radius_m <= along <= length + radius_m:
                continue
            lateral = abs((north_m - n0) * ue - (east_m - e0) * un)
            if lateral >= radius_m + extra_m:
                continue
            past = (own.north_m - n0) * un + (own.east_m - e0) * ue >= along
            out.append((lateral, math.atan2(ue, un), n0 + along * un, e0 + along * ue, past))
        return sorted(out, key=lambda leg: leg[0])

    def _leg_course_to(self, own: OwnState, north_m: float, east_m: float, radius_m: float,
                       extra_m: float, past_course: bool = False) -> float | None:
        """The course from the aircraft to the point of the nearest mission leg abeam a disc
        (centre north_m, east_m), if that leg passes within radius_m + extra_m of the centre
        and the aircraft is not yet abeam the centre along it: a ray the supervisor's path
        test sees blocked. Once abeam: the leg's own course if `past_course` (a ray that
        leaves the disc behind), else None. None when no leg near the disc."""
        for _, leg_course, abeam_n, abeam_e, past in self._legs_near(own, north_m, east_m,
                                                                      radius_m, extra_m):
            if past:
                if past_course:
                    return leg_course
                continue
            return _course_to(own, abeam_n, abeam_e, leg_course)
        return None

    def _turning_course(self, own: OwnState, track: TrackedObstacle, extra_m: float
                        ) -> tuple[float, float] | None:
        """The track's centre within R + extra_m of the arc the aircraft flies at its present
        bank (turn rate g/V tan(phi)) over the time to reach it plus the TTC gate: the course
        from the aircraft to the arc's point nearest the centre and the course flown there
        (the way the aircraft passes the track); else None."""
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
        return math.atan2(float(pe[k]), float(pn[k])), float(heading[k])

    def _untracked_clipped(self, own: OwnState, tracks: list[TrackedObstacle]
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

    def _own(self, inputs: BehaviourInputs) -> OwnState | None:
        tel = inputs.telemetry
        att, pos, air = tel.attitude, tel.position, tel.air_data
        if att is None or pos is None or air is None or not air.airspeed_mps > 1.0:
            return None
        lat, lon = math.radians(pos.latitude_deg), math.radians(pos.longitude_deg)
        if self._origin is None:
            self._origin = GeodeticOrigin(lat, lon, 0.0)
        north, east, _ = ned_from_geodetic(self._origin, lat, lon, 0.0)
        vn, ve, _ = pos.velocity_ned_mps
        course = math.atan2(ve, vn) if math.hypot(vn, ve) > _MOVING_MPS else att.yaw_rad
        gamma = math.asin(max(-1.0, min(1.0, air.climb_rate_mps / air.airspeed_mps)))
        return OwnState(inputs.time_s, north, east, pos.relative_altitude_m, att.yaw_rad,
                        att.pitch_rad, course, air.airspeed_mps, gamma, (vn, ve))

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
        if tel.position is not None:
            # A static obstacle moves relative to the aircraft at minus its ground velocity,
            # which GPS measures: the model's Va (cos psi, sin psi) + wind equals it with
            # this "wind". Air data and the wind estimate miss the sideslip (the nose 20 deg
            # off the course in sweep run 001's moderate gusts), and the bearings drift.
            vn, ve, _ = tel.position.velocity_ned_mps
            wind_n = vn - air.airspeed_mps * math.cos(att.yaw_rad)
            wind_e = ve - air.airspeed_mps * math.sin(att.yaw_rad)
        self.tracker.add_inertial(InertialSample(
            att.time_boot_ms / 1000.0, air.airspeed_mps, att.roll_rad, heading_rad=att.yaw_rad,
            pitch_rad=att.pitch_rad, wind_north_mps=wind_n, wind_east_mps=wind_e))

    def _fresh(self, tracks: list[TrackedObstacle], now_s: float) -> list[TrackedObstacle]:
        """Tracks whose obstacle was in the image recently (the camera still sees it)."""
        limit = self.gains["sighting_timeout_s"]
        return [t for t in tracks if now_s - t.last_seen_s <= limit]

    def _threat_range_m(self, own: OwnState) -> float:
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

    def _track_alpha(self, own: OwnState) -> None:
        """Low-passed angle of attack, pitch - flight-path angle (1 s time constant: gusts)."""
        alpha = min(max(own.pitch_rad - own.flight_path_rad, -0.1), 0.3)
        if self._alpha_rad is None or self._alpha_time_s is None:
            self._alpha_rad = alpha
        else:
            dt = min(max(own.time_s - self._alpha_time_s, 0.0), 1.0)
            self._alpha_rad += (alpha - self._alpha_rad) * dt
        self._alpha_time_s = own.time_s

    def _pitch_for(self, own: OwnState, flight_path_rad: float) -> float:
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

    def _course(self, own: OwnState) -> float:
        if self._latched_course is None:
            return own.course_rad
        return self._latched_course

    def _reset_law(self) -> None:
        """Forget the law's latched state (subclasses)."""

    def _decide(self, own: OwnState, tracks: list[TrackedObstacle]
                ) -> tuple[AttitudeSetpoint | None, str]:
        raise ValueError(f"behaviour {self.name} has no decision rule")

    # -- helpers for the subclasses ------------------------------------------------

    def _on_path(self, own: OwnState, track: TrackedObstacle, course: float,
                 extra_m: float) -> bool:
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


def track_centre_ne(own: OwnState, track: TrackedObstacle) -> tuple[float, float]:
    """The track's centre (north_m, east_m) in the local frame."""
    b = own.yaw_rad + track.bearing_rad
    return own.north_m + track.range_m * math.cos(b), own.east_m + track.range_m * math.sin(b)


def _course_to(own: OwnState, north_m: float, east_m: float, near_course_rad: float) -> float:
    """The course from the aircraft to a point, or `near_course_rad` within 1 m of it."""
    dn, de = north_m - own.north_m, east_m - own.east_m
    return math.atan2(de, dn) if math.hypot(dn, de) > 1.0 else near_course_rad
