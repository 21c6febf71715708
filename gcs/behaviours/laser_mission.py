"""The part the laser planners share (gcs.behaviours.laser_avoidance): the mission they fly
and replace by uploads, the polyline track along it, laser returns located on the pose at
their time, counters and events."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.behaviours.interface import BehaviourInputs, DistanceObservation
from gcs.link import MissionItemInt
from guidance.laser_reactive import (
    LaserReturn,
    LaserSensorSpec,
    LocatedReturn,
    ObstacleMemory,
    ReturnStatus,
)
from guidance.messages import AttitudeSetpoint
from guidance.wind_turns import WindTracker, WindTurnSizing
from vision.frames import FloatArray
from vision.geodesy import GeodeticOrigin, geodetic_from_ned, ned_from_geodetic

_MAX_EVENTS = 200
# A pose older than this (vehicle clock) is not used to place a laser return.
_MAX_POSE_AGE_S = 0.5


@dataclass(frozen=True)
class Pose2:
    """The aircraft in the behaviour's home NED frame at a reading's time."""

    north_m: float
    east_m: float
    down_m: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    course_rad: float
    groundspeed_mps: float

    @property
    def ne(self) -> FloatArray:
        return np.array([self.north_m, self.east_m])


WIND_SIZING_GAINS = {"roll_limit_deg": 40.0, "wind_radius_margin": 1.25}
"""The gains laser_reactive and scanning take to size their turn radius for the wind measured:
the autopilot's bank limit (ROLL_LIMIT_DEG) and the margin on the flyable radius."""


def wind_sizing(gains: Mapping[str, float], behaviour: str) -> WindTurnSizing:
    """The `WindTurnSizing` of a behaviour's turn_radius_m, roll_limit_deg and
    wind_radius_margin; ValueError naming the behaviour when they are out of range."""
    try:
        return WindTurnSizing(gains["turn_radius_m"], math.radians(gains["roll_limit_deg"]),
                              gains["wind_radius_margin"])
    except ValueError as exc:
        raise ValueError(f"behaviour {behaviour!r}: {exc}") from exc


def checked_gains(gains: Mapping[str, float], known: dict[str, float],
                  behaviour: str) -> dict[str, float]:
    """`known` (name -> default) overridden by `gains`; ValueError naming an unknown gain."""
    unknown = sorted(set(gains) - set(known))
    if unknown:
        raise ValueError(f"behaviour {behaviour!r}: unknown gains {', '.join(unknown)}; "
                         f"known: {', '.join(sorted(known))}")
    out = dict(known)
    for k, v in gains.items():
        if not math.isfinite(float(v)):
            raise ValueError(f"behaviour {behaviour!r}: gain {k} must be finite, got {v!r}")
        out[k] = float(v)
    return out


def cumulative_length_m(points: FloatArray) -> FloatArray:
    """Cumulative length at each vertex of an (K, 2) polyline."""
    if points.shape[0] < 2:
        return np.zeros(points.shape[0])
    seg = np.hypot(*np.diff(points, axis=0).T)
    out: FloatArray = np.concatenate([[0.0], np.cumsum(seg)])
    return out


def distance_to_polyline_m(points_ne: FloatArray, polyline_ne: FloatArray) -> FloatArray:
    """(N,) distance from each point to the nearest point of the polyline (K >= 1 vertices)."""
    pts = np.atleast_2d(np.asarray(points_ne, dtype=np.float64))
    poly = np.atleast_2d(np.asarray(polyline_ne, dtype=np.float64))
    if poly.shape[0] == 1:
        out1: FloatArray = np.hypot(*(pts - poly[0]).T)
        return out1
    a, b = poly[:-1], poly[1:]
    ab = b - a
    len2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12)
    rel = pts[:, None, :] - a[None, :, :]
    t = np.clip(np.einsum("nkj,kj->nk", rel, ab) / len2[None, :], 0.0, 1.0)
    closest = a[None, :, :] + t[..., None] * ab[None, :, :]
    out: FloatArray = np.min(np.hypot(*(pts[:, None, :] - closest).transpose(2, 0, 1)), axis=1)
    return out


class PolylineTrack:
    """Progress along a waypoint polyline, switched like the autopilot's half-plane rule:
    the target vertex i + 1 is passed when the aircraft's projection on segment i passes it."""

    def __init__(self, points_ne: FloatArray) -> None:
        pts = np.asarray(points_ne, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 2:
            raise ValueError(f"a track needs (K >= 2, 2) points, got {np.shape(points_ne)}")
        self.points = pts
        self.segment = 0

    def advance(self, position_ne: FloatArray) -> int:
        """Move past every vertex the aircraft has passed; the current segment index."""
        while self.segment < self.points.shape[0] - 2:
            a, b = self.points[self.segment], self.points[self.segment + 1]
            ab = b - a
            if float((position_ne - a) @ ab) < float(ab @ ab):
                break
            self.segment += 1
        return self.segment

    @property
    def finished(self) -> bool:
        return bool(self.segment >= self.points.shape[0] - 2)

    def along_m(self, position_ne: FloatArray) -> float:
        """Along-track distance of the projection on the current segment."""
        a, b = self.points[self.segment], self.points[self.segment + 1]
        ab = b - a
        return float((position_ne - a) @ ab) / max(float(np.hypot(*ab)), 1e-9)

    def cross_track_m(self, position_ne: FloatArray) -> float:
        """Signed distance from the current segment's line (right of it positive)."""
        a, b = self.points[self.segment], self.points[self.segment + 1]
        ab = b - a
        n = np.array([-ab[1], ab[0]]) / max(float(np.hypot(*ab)), 1e-9)
        return float((position_ne - a) @ n)

    def remaining(self, position_ne: FloatArray) -> FloatArray:
        """The aircraft's position followed by the vertices still to reach."""
        out: FloatArray = np.vstack([position_ne[None, :], self.points[self.segment + 1:]])
        return out


class LaserMissionBehaviour:
    """What the three behaviours share: no attitude command, the mission download and
    uploads, laser returns located with the pose at the reading, events and the report."""

    name = "laser_mission"

    def __init__(self, ground_margin_m: float = 2.0) -> None:
        self.origin: GeodeticOrigin | None = None
        self.home_item: MissionItemInt | None = None
        self.original_ne: FloatArray = np.empty((0, 2))
        self.original_alt_m: list[float] = []
        self.memory: ObstacleMemory | None = None
        self.ground_margin_m = ground_margin_m
        self.events: list[dict[str, object]] = []
        self.events_dropped = 0
        self.counters: dict[str, int] = {
            "distance_readings": 0, "laser_returns": 0, "obstacle_points": 0,
            "ground_returns": 0, "too_close": 0, "readings_without_pose": 0,
            "plans": 0, "missions_uploaded": 0, "mission_upload_failures": 0}
        self.last_time_s: float | None = None
        self.last_pose: Pose2 | None = None
        self._pending: list[MissionItemInt] | None = None
        self._original_track: PolylineTrack | None = None
        self.max_cross_track_m = 0.0
        self.laser_max_range_m: float | None = None
        self.upload_delay_s = 0.5
        self.upload_delay_max_s = 0.0
        # The upload itself, from the daemon taking the mission to the first reading after
        # its ACK: the longest measured, and the longest per item sent (home included).
        self.upload_own_max_s = 0.0
        self.upload_s_per_item_max = 0.0
        self.upload_started_s: float | None = None
        self.upload_items_in_flight = 0
        self._measure_own: tuple[float, int] | None = None
        self._queued_at_s: float | None = None
        self._measure_delay = False
        self.wind = WindTracker()
        self.sizing: WindTurnSizing | None = None
        self.radius_max_m = 0.0

    # -- the Behaviour protocol: never in attitude command ----------------------------------

    def wants_command(self, state: BehaviourInputs) -> bool:
        return False

    def step(self, inputs: BehaviourInputs) -> AttitudeSetpoint | None:
        return None

    def hand_back(self, inputs: BehaviourInputs, reason: str) -> None:
        return None

    # -- mission traffic (polled by gcs.daemon) ---------------------------------------------

    def mission_downloaded(self, items: list[MissionItemInt]) -> None:
        """The vehicle's mission: item 0 is home (the frame's origin), NAV_WAYPOINTs follow."""
        if not items:
            self.event("mission_refused", "the vehicle has no home item")
            return
        home = items[0]
        self.home_item = home
        self.origin = GeodeticOrigin.from_degrees(home.x * 1e-7, home.y * 1e-7, home.z)
        ne = [(0.0, 0.0)]
        alt = [items[1].z if len(items) > 1 else 0.0]
        for it in items[1:]:
            if it.command != mavlink2.MAV_CMD_NAV_WAYPOINT:
                continue
            n, e, _ = ned_from_geodetic(self.origin, math.radians(it.x * 1e-7),
                                        math.radians(it.y * 1e-7), self.origin.alt_m)
            ne.append((n, e))
            alt.append(it.z)
        self.original_ne = np.array(ne)
        self.original_alt_m = alt
        if len(ne) >= 2:
            self._original_track = PolylineTrack(self.original_ne)
        self.event("mission_downloaded", f"{len(ne) - 1} waypoints")
        self.on_mission()

    def take_mission(self) -> list[MissionItemInt] | None:
        """The newest mission waiting for upload (item 0 = home), or None."""
        plan, self._pending = self._pending, None
        if plan is not None:
            self.upload_started_s = self.last_time_s
            self.upload_items_in_flight = len(plan)
        return plan

    def mission_result(self, error: str | None) -> None:
        if self.upload_started_s is not None and error is None:
            self._measure_own = (self.upload_started_s, self.upload_items_in_flight)
        self.upload_started_s = None
        self.upload_items_in_flight = 0
        if error is None:
            self.counters["missions_uploaded"] += 1
            self._measure_delay = self._queued_at_s is not None
        else:
            self.counters["mission_upload_failures"] += 1
            self.event("mission_upload_failed", error)

    def upload_bound_s(self, items: int) -> float:
        """An upper bound of how long the upload of a mission of `items` items (home
        included) takes, from the uploads measured: max(T_max, r_max n), with T_max the
        longest upload and r_max the largest T_i / n_i. For uploads that take a + b n
        (a, b >= 0: a round trip and an ACK, one round trip per item) it holds for every n:
        no shorter than the n_i measured, T(n) <= T(n_i) <= T_max; longer, a + b n <=
        (a + b n_i) n / n_i = r_i n. 0 before any upload is measured."""
        return max(self.upload_own_max_s, self.upload_s_per_item_max * items)

    def upload_left_s(self) -> float:
        """An upper bound of what is left of the upload in flight (`upload_bound_s` of its
        items less the time since the daemon took it); 0 with none in flight."""
        if self.upload_started_s is None or self.last_time_s is None:
            return 0.0
        spent = self.last_time_s - self.upload_started_s
        return max(self.upload_bound_s(self.upload_items_in_flight) - spent, 0.0)

    def waypoint_item(self, north_m: float, east_m: float, altitude_m: float) -> MissionItemInt:
        """A NAV_WAYPOINT at a home-NED point, altitude above home."""
        assert self.origin is not None
        lat, lon, _ = geodetic_from_ned(self.origin, north_m, east_m, 0.0)
        return MissionItemInt.waypoint(math.degrees(lat), math.degrees(lon), altitude_m)

    def loiter_item(self, north_m: float, east_m: float, altitude_m: float,
                    signed_radius_m: float, turns: float | None = None) -> MissionItemInt:
        """NAV_LOITER_TURNS (`turns` given) or NAV_LOITER_UNLIM about a home-NED centre;
        the radius is signed as ArduPlane's param3: positive clockwise (a right turn)."""
        assert self.origin is not None
        lat, lon, _ = geodetic_from_ned(self.origin, north_m, east_m, 0.0)
        command = (mavlink2.MAV_CMD_NAV_LOITER_UNLIM if turns is None
                   else mavlink2.MAV_CMD_NAV_LOITER_TURNS)
        return MissionItemInt(command, param1=0.0 if turns is None else turns,
                              param3=signed_radius_m, x=round(math.degrees(lat) * 1e7),
                              y=round(math.degrees(lon) * 1e7), z=altitude_m)

    def queue_items(self, items: list[MissionItemInt], reason: str) -> None:
        """Queue a mission (home is put in front) for the daemon to upload."""
        assert self.home_item is not None
        if not items:
            return
        self._pending = [self.home_item, *items]
        self._queued_at_s = self.last_time_s
        self.counters["plans"] += 1
        self.event("plan", f"{reason}: {len(items)} items")

    def queue_mission(self, points_ne: FloatArray, altitude_m: float, reason: str) -> None:
        """Queue waypoints (home NED) at one altitude."""
        self.queue_items([self.waypoint_item(float(n), float(e), altitude_m)
                          for n, e in np.asarray(points_ne, dtype=np.float64).reshape(-1, 2)],
                         reason)

    # -- laser readings ---------------------------------------------------------------------

    def pose_at(self, obs: DistanceObservation) -> Pose2 | None:
        """The pose at the reading: the latest position extrapolated with its velocity to
        the reading's time, and the latest attitude; None when either is missing or old."""
        tel = obs.telemetry
        pos, att = tel.position, tel.attitude
        if self.origin is None or pos is None or att is None:
            return None
        dt = obs.time_s - pos.time_boot_ms / 1000.0
        if abs(dt) > _MAX_POSE_AGE_S or abs(obs.time_s - att.time_boot_ms / 1000.0) > \
                _MAX_POSE_AGE_S:
            return None
        n, e, _ = ned_from_geodetic(self.origin, math.radians(pos.latitude_deg),
                                    math.radians(pos.longitude_deg), self.origin.alt_m)
        vn, ve, _vd = pos.velocity_ned_mps
        gs = math.hypot(vn, ve)
        course = math.atan2(ve, vn) if gs > 1.0 else att.yaw_rad
        return Pose2(n + vn * dt, e + ve * dt, -pos.relative_altitude_m, att.roll_rad,
                     att.pitch_rad, att.yaw_rad, course, gs)

    def observe_distance(self, obs: DistanceObservation) -> None:
        """One DISTANCE_SENSOR reading (called by the pipeline)."""
        self.counters["distance_readings"] += 1
        beam_body = obs.beam_body
        if beam_body is None:
            # Not a forward laser (another MAV_SENSOR_ORIENTATION) or a CUSTOM one without a
            # valid quaternion: no direction to place the return on.
            if self.counters.get("readings_unknown_direction", 0) == 0:
                self.event("reading_refused", f"DISTANCE_SENSOR orientation "
                           f"{obs.orientation} quaternion {obs.quaternion}: beam direction "
                           "unknown")
            self.counters["readings_unknown_direction"] = \
                self.counters.get("readings_unknown_direction", 0) + 1
            return
        if self.memory is None or self.laser_max_range_m != obs.max_range_m:
            self.laser_max_range_m = obs.max_range_m
            self.on_laser_range(obs.max_range_m)
            sensor = LaserSensorSpec(max_range_m=obs.max_range_m,
                                     min_range_m=min(obs.min_range_m, 0.5 * obs.max_range_m),
                                     ground_down_m=0.0, ground_margin_m=self.ground_margin_m)
            self.memory = ObstacleMemory(sensor, capacity=2048)
        pose = self.pose_at(obs)
        if pose is None:
            self.counters["readings_without_pose"] += 1
            return
        self.last_time_s = obs.time_s
        self.last_pose = pose
        self._note_wind(obs)
        if self._measure_delay and self._queued_at_s is not None:
            # Vehicle time from planning to the first reading after the upload's ACK: an
            # upper bound of when the vehicle started flying the new mission.
            delay = obs.time_s - self._queued_at_s
            self.upload_delay_s = delay if self.counters["missions_uploaded"] <= 1 else \
                0.5 * (self.upload_delay_s + delay)
            self.upload_delay_max_s = max(self.upload_delay_max_s, delay)
            self._measure_delay = False
        if self._measure_own is not None:
            started, items = self._measure_own
            own = obs.time_s - started
            self.upload_own_max_s = max(self.upload_own_max_s, own)
            self.upload_s_per_item_max = max(self.upload_s_per_item_max, own / max(items, 1))
            self._measure_own = None
        if self._original_track is not None:
            self._original_track.advance(pose.ne)
            self.max_cross_track_m = max(self.max_cross_track_m,
                                         abs(self._original_track.cross_track_m(pose.ne)))
        located: LocatedReturn | None = None
        if obs.range_m is not None:
            self.counters["laser_returns"] += 1
            located = self.memory.add(LaserReturn(obs.range_m, pose.north_m, pose.east_m,
                                                  pose.down_m, pose.roll_rad, pose.pitch_rad,
                                                  pose.yaw_rad, beam_body))
            key = {ReturnStatus.ACCEPTED: "obstacle_points", ReturnStatus.GROUND:
                   "ground_returns", ReturnStatus.TOO_CLOSE: "too_close"}.get(located.status)
            if key is not None:
                self.counters[key] += 1
        if self.origin is not None and self.original_ne.shape[0] >= 2:
            self.on_reading(obs, pose, located)

    def _note_wind(self, obs: DistanceObservation) -> None:
        """Feed the wind estimate with the reading's telemetry: GPS ground velocity, heading
        and the VFR_HUD airspeed (without VFR_HUD there is no estimate, and the configured
        radius stands)."""
        tel = obs.telemetry
        pos, att, air = tel.position, tel.attitude, tel.air_data
        if pos is None or att is None or air is None or not air.airspeed_mps > 1.0:
            return
        vn, ve, _ = pos.velocity_ned_mps
        try:
            self.wind.add(pos.time_boot_ms / 1000.0, (vn, ve), att.yaw_rad, air.airspeed_mps)
        except ValueError:
            self.counters["bad_wind_samples"] = self.counters.get("bad_wind_samples", 0) + 1

    def planning_radius_m(self) -> float:
        """The turn radius to plan with now: the configured one, or the radius a circle
        needs in the wind measured (`WindTurnSizing.radius_m`) when that is larger."""
        assert self.sizing is not None
        speed, airspeed = self.wind.speed_mps, self.wind.airspeed_mps
        if speed is None or airspeed is None:
            return self.sizing.design_radius_m
        radius = self.sizing.radius_m(airspeed, speed)
        self.radius_max_m = max(self.radius_max_m, radius)
        return radius

    def wind_fields(self) -> dict[str, object]:
        """The wind estimate and the radius it sized, for the report."""
        w = self.wind.wind
        return {"wind_estimate_ne_mps": None if w is None else [w.north_mps, w.east_mps],
                "planning_radius_max_m": self.radius_max_m or None}

    # -- hooks of the concrete behaviours ---------------------------------------------------

    def on_mission(self) -> None:
        return None

    def on_laser_range(self, max_range_m: float) -> None:
        return None

    def on_reading(self, obs: DistanceObservation, pose: Pose2,
                   located: LocatedReturn | None) -> None:
        return None

    # -- report -----------------------------------------------------------------------------

    def event(self, kind: str, detail: str) -> None:
        if len(self.events) >= _MAX_EVENTS:
            self.events_dropped += 1
            return
        self.events.append({"time_s": self.last_time_s, "kind": kind, "detail": detail})

    def final_cross_track_m(self) -> float | None:
        """Distance from the original path (its current leg) at the last reading."""
        if self._original_track is None or self.last_pose is None:
            return None
        return abs(self._original_track.cross_track_m(self.last_pose.ne))

    def extra_fields(self) -> dict[str, object]:
        return {}

    def report(self) -> dict[str, object]:
        fields: dict[str, object] = {
            "laser_readings": self.counters["distance_readings"],
            "laser_returns_received": self.counters["laser_returns"],
            "planner_events": list(self.events),
            "final_cross_track_m": self.final_cross_track_m(),
            "max_cross_track_m": self.max_cross_track_m,
            "original_leg": None if self._original_track is None
            else self._original_track.segment,
            "mission_upload_delay_s": self.upload_delay_s,
            **self.wind_fields(),
        }
        fields.update(self.extra_fields())
        return {"counters": dict(self.counters), "events_dropped": self.events_dropped,
                "report_fields": fields}
