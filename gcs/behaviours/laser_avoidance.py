"""Laser-era planners flown by the daemon: reactive avoidance, scanning paths, RRT with tiers.

Three behaviours fly the pure planners of `guidance` (docs/laser-planning.md) against a
vehicle that reports a forward laser as DISTANCE_SENSOR. None of them takes attitude
command: each *uploads waypoint missions* with the mission protocol and leaves the autopilot
in AUTO (the choice over GUIDED: the autopilot's own path follower, waypoint switching and
end-of-mission action keep working, a lost ground station leaves a flyable mission on board,
and the plans of seed 2.1-2.2 are waypoint paths already). An upload replaces the mission and
AUTO flies item 1 from where the aircraft is, so every plan is "the avoidance, then the rest
of the original path" and the aircraft rejoins its original route after the obstacle.

* ``laser_reactive`` (seed 2.1.2): every laser return, with the aircraft pose at the
  reading, goes into `ObstacleMemory`; with no plan active, `plan_reactive` is run on the
  current leg of the original mission and its waypoints (r, corner, resume point, w2) plus
  the remaining original waypoints are uploaded. A plan is replaced only when a point seen
  after it lies within `replan_clearance_m` of its remaining path; it ends when the aircraft
  passes the resume point on the original leg. z_l >= 3R (Theorem 2.1.1) is checked when
  the behaviour is built (`ReactiveConfig`).
* ``scanning`` (seed 2.2): the oscillating circular path of the whole mission
  (`scanning_path`) is uploaded arc by arc as NAV_LOITER_TURNS about each circle's centre
  (`ScanningBehaviour`). Theorem 2.2.1's bounds (with the even-n angle bound of
  `scan_bounds`) are checked when the behaviour is built and reported as
  ``detection_guarantee`` with the failing bound named; unless
  ``require_detection_guarantee = 0`` a design outside them is refused. When a return lies
  within `threat_clearance_m` of the path still to fly, the escape of 2.2.2 runs: the
  aircraft orbits the circle it is on (scanned, so free) as NAV_LOITER_UNLIM while the laser
  sweeps every heading; after a full turn `free_escape_headings` lists the free headings,
  nearest the next waypoint first, the first whose leg has its first n circles free is taken,
  and a scanning leg along it (its first circle the orbit circle) then on to the remaining
  waypoints is uploaded. With no free heading it keeps orbiting.
  The circles are the escape routes, so a circle is entered only when no return lies within
  `threat_clearance_m` of the whole of it (otherwise the aircraft orbits the free one it is
  on), and an escape leaves only onto free circles. The guarantee also states its vertical
  assumption (`VerticalClearance`: no obstacle top in the band around the flight level),
  checked against an a priori map when one is handed over (`use_prior_map`; `gcs fly` hands
  the scenario's whole truth, `flighttest.prior_map`).
* ``rrt`` (seed 2.1.1, A.4.2, Fig 3.1): a Dubins RRT* plans through the known map (the
  buildings, and the first ``known_obstacles`` surveyed obstacles; `use_prior_map`)
  through each mission waypoint in turn and uploads the sampled path. Laser returns the map
  does not explain become pop-up obstacles. The plan in force is kept while it clears every
  known point by the margin; once blocked, the time to collision along it, less the
  plan-and-upload delay, picks the tier that replaces it (`select_tier`): LOCAL replans a
  detour with `replan_local`, REACTIVE uploads the `plan_reactive` waypoints on the
  remaining path (planned from where the aircraft will be when the upload lands), GLOBAL
  replans to the next waypoint.

Frames: the behaviours work in NED metres about the mission's home (item 0 of the downloaded
mission), as the a priori map (`guidance.obstacle_map.PriorMap`) is.
`gcs replay` cannot reproduce these flights: mission traffic is not in the tlog.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.behaviours.interface import BehaviourInputs, DistanceObservation
from gcs.config_schema import GcsConfig
from gcs.link import MissionItemInt
from guidance.dubins import DubinsChain, Pose
from guidance.laser_reactive import (
    LaserReturn,
    LaserSensorSpec,
    LocatedReturn,
    ObstacleMemory,
    ReactiveConfig,
    ReturnStatus,
    plan_reactive,
)
from guidance.messages import AttitudeSetpoint
from guidance.obstacle_map import Circle, MapObstacle, ObstacleMap, PriorMap, Rect
from guidance.planning_tiers import (
    LocalPlannerConfig,
    Tier,
    TierThresholds,
    path_time_to_collision_s,
    replan_local,
    select_tier,
)
from guidance.rrt import RRTConfig, plan_path
from guidance.scanning_paths import (
    ScanArc,
    ScanBounds,
    ScanCircle,
    ScanningPath,
    ScanSpec,
    VerticalClearance,
    circle_clearance_m,
    free_escape_headings,
    scan_bounds,
    scanning_path,
    tops_in_band,
)
from vision.frames import FloatArray, wrap_pi
from vision.geodesy import GeodeticOrigin, geodetic_from_ned, ned_from_geodetic

_MAX_EVENTS = 200
# A pose older than this (vehicle clock) is not used to place a laser return.
_MAX_POSE_AGE_S = 0.5
_TWO_PI = 2.0 * math.pi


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


def _gain(gains: Mapping[str, float], known: dict[str, float], behaviour: str) -> dict[str, float]:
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


def _polyline_length(points: FloatArray) -> FloatArray:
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
        self._queued_at_s: float | None = None
        self._measure_delay = False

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
        return plan

    def mission_result(self, error: str | None) -> None:
        if error is None:
            self.counters["missions_uploaded"] += 1
            self._measure_delay = self._queued_at_s is not None
        else:
            self.counters["mission_upload_failures"] += 1
            self.event("mission_upload_failed", error)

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
        if obs.orientation != mavlink2.MAV_SENSOR_ROTATION_NONE:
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
        if self._measure_delay and self._queued_at_s is not None:
            # Vehicle time from planning to the first reading after the upload's ACK: an
            # upper bound of when the vehicle started flying the new mission.
            delay = obs.time_s - self._queued_at_s
            self.upload_delay_s = delay if self.counters["missions_uploaded"] <= 1 else \
                0.5 * (self.upload_delay_s + delay)
            self.upload_delay_max_s = max(self.upload_delay_max_s, delay)
            self._measure_delay = False
        if self._original_track is not None:
            self._original_track.advance(pose.ne)
            self.max_cross_track_m = max(self.max_cross_track_m,
                                         abs(self._original_track.cross_track_m(pose.ne)))
        located: LocatedReturn | None = None
        if obs.range_m is not None:
            self.counters["laser_returns"] += 1
            located = self.memory.add(LaserReturn(obs.range_m, pose.north_m, pose.east_m,
                                                  pose.down_m, pose.roll_rad, pose.pitch_rad,
                                                  pose.yaw_rad))
            key = {ReturnStatus.ACCEPTED: "obstacle_points", ReturnStatus.GROUND:
                   "ground_returns", ReturnStatus.TOO_CLOSE: "too_close"}.get(located.status)
            if key is not None:
                self.counters[key] += 1
        if self.origin is not None and self.original_ne.shape[0] >= 2:
            self.on_reading(obs, pose, located)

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
        }
        fields.update(self.extra_fields())
        return {"counters": dict(self.counters), "events_dropped": self.events_dropped,
                "report_fields": fields}


# ---------------------------------------------------------------------------------------------
# laser_reactive


_REACTIVE_GAINS = {"turn_radius_m": 30.0, "z_l_m": 90.0, "z_w_m": 55.0,
                   "replan_clearance_m": 10.0, "approach_angle_deg": 60.0,
                   "path_gain_per_m": 0.02}


class LaserReactiveBehaviour(LaserMissionBehaviour):
    """"laser_reactive": seed 2.1.2 waypoints around laser-detected obstacles (module doc)."""

    name = "laser_reactive"

    def __init__(self, config: ReactiveConfig, replan_clearance_m: float) -> None:
        super().__init__()
        if not (math.isfinite(replan_clearance_m) and replan_clearance_m > 0.0):
            raise ValueError(f"replan_clearance_m must be > 0, got {replan_clearance_m!r}")
        self.config = config
        self.replan_clearance_m = replan_clearance_m
        self._plan_track: PolylineTrack | None = None
        self._plan_resume_along_m = 0.0
        self._plan_leg = 0
        self._plan_points = 0
        self.avoidances = 0
        self.rejoined = 0

    @classmethod
    def from_config(cls, config: GcsConfig) -> LaserReactiveBehaviour:
        """From [gcs] gains turn_radius_m, z_l_m, z_w_m (Theorem 2.1.1: z_l >= 3R),
        replan_clearance_m, approach_angle_deg, path_gain_per_m."""
        if config.steps:
            raise ValueError("behaviour 'laser_reactive' takes no steps")
        g = _gain(config.gains, _REACTIVE_GAINS, cls.name)
        reactive = ReactiveConfig(g["turn_radius_m"], g["z_l_m"], g["z_w_m"],
                                  math.radians(g["approach_angle_deg"]), g["path_gain_per_m"])
        return cls(reactive, g["replan_clearance_m"])

    def on_reading(self, obs: DistanceObservation, pose: Pose2,
                   located: LocatedReturn | None) -> None:
        track = self._original_track
        assert track is not None and self.memory is not None
        leg = track.segment
        if self._plan_track is not None:
            self._plan_track.advance(pose.ne)
            if leg > self._plan_leg or (leg == self._plan_leg
                                        and track.along_m(pose.ne) >= self._plan_resume_along_m):
                self._plan_track = None
                self.rejoined += 1
                self.event("rejoined", f"back on original leg {leg}")
        if located is None or located.status is not ReturnStatus.ACCEPTED:
            return
        if self._plan_track is not None and not self._threatened(pose):
            return
        w1, w2 = self.original_ne[leg], self.original_ne[leg + 1]
        plan = plan_reactive(pose.ne, pose.course_rad, w1, w2, self.memory.points_ne(),
                             self.config)
        if plan is None:
            self.counters["no_trackable_side"] = self.counters.get("no_trackable_side", 0) + 1
            return
        rest = self.original_ne[leg + 2:]
        points = np.vstack([np.array(plan.waypoints_ne), rest]) if rest.size else \
            np.array(plan.waypoints_ne)
        self._plan_track = PolylineTrack(np.vstack([pose.ne[None, :], points]))
        self._plan_leg = leg
        resume = np.array(plan.waypoints_ne[-2]) if len(plan.waypoints_ne) >= 3 else w2
        self._plan_resume_along_m = float((resume - w1) @ (w2 - w1)) / max(
            float(np.hypot(*(w2 - w1))), 1e-9)
        self._plan_points = self.counters["obstacle_points"]
        self.avoidances += 1
        side = "left" if plan.side.side < 0 else "right"
        self.queue_mission(points, self.original_alt_m[leg + 1],
                           f"reactive {side} side, tracking case {plan.estimate.case.value}")

    def _threatened(self, pose: Pose2) -> bool:
        """Does a point seen since the plan lie within replan_clearance_m of its rest?"""
        assert self.memory is not None and self._plan_track is not None
        new = self.counters["obstacle_points"] - self._plan_points
        if new <= 0:
            return False
        pts = self.memory.points_ne()[-new:]
        rest = self._plan_track.remaining(pose.ne)
        return bool(np.any(distance_to_polyline_m(pts, rest) < self.replan_clearance_m))

    def extra_fields(self) -> dict[str, object]:
        return {"avoidances": self.avoidances, "rejoined_original_path": self.rejoined,
                "reactive_config": {"turn_radius_m": self.config.turn_radius_m,
                                    "z_l_m": self.config.z_l_m, "z_w_m": self.config.z_w_m}}


# ---------------------------------------------------------------------------------------------
# scanning


_SCANNING_GAINS = {"turn_radius_m": 30.0, "max_deviation_deg": 50.0, "circles_ahead": 2.0,
                   "laser_range_m": 150.0, "require_detection_guarantee": 1.0,
                   "threat_clearance_m": 12.0, "arc_step_deg": 15.0, "escape_length_m": 0.0,
                   "max_gap_deg": 12.0, "collision_radius_m": 1.5, "altitude_error_m": 1.0,
                   "beam_pitch_deg": 1.0, "roof_margin_m": 1.0}


def vertical_report(vertical: VerticalClearance, band_m: tuple[float, float],
                    laser_range_m: float, violations: list[str] | None) -> dict[str, object]:
    """The vertical assumption of the guarantee: no obstacle top in `band_m`; `violations`
    None when there is no map to check it against (a flight over unknown ground)."""
    low, high = band_m
    assumption = (f"no obstacle top between {low:.1f} m and {high:.1f} m (flight level - "
                  f"{vertical.below_m():.1f} m to + {vertical.above_m(laser_range_m):.1f} m: "
                  f"collision radius {vertical.collision_radius_m:.1f} m, altitude error "
                  f"{vertical.altitude_error_m:.1f} m, beam pitch "
                  f"{math.degrees(vertical.beam_pitch_rad):.1f} deg, margin "
                  f"{vertical.margin_m:.1f} m)")
    return {"band_m": [low, high], "assumption": assumption,
            "verified": None if violations is None else not violations,
            "violations": [] if violations is None else list(violations)}


def guarantee_report(bounds: ScanBounds, spec_n: int, psi_m_rad: float, laser_range_m: float,
                     vertical: dict[str, object] | None = None) -> dict[str, object]:
    """The detection guarantee in force, for the flight report (Theorem 2.2.1 and, when
    given, its vertical assumption: `vertical_report`)."""
    failures = list(bounds.failures)
    vertical_ok = vertical is None or vertical["verified"] is not False
    if vertical is not None and not vertical_ok:
        violations = vertical["violations"]
        assert isinstance(violations, list)
        failures.append(f"vertical assumption fails ({vertical['assumption']}): "
                        + "; ".join(str(v) for v in violations))
    holds = bounds.ok and vertical_ok
    if holds:
        statement = (f"Theorem 2.2.1 holds: the circle {spec_n} ahead is fully scanned while "
                     f"the current one is flown, so each circle flown is a scanned, "
                     f"obstacle-free escape")
        if vertical is not None:
            how = "checked against the map" if vertical["verified"] else \
                "assumed, no map to check it"
            statement += f"; in the flight plane, given {vertical['assumption']} ({how})"
    else:
        statement = "no detection guarantee: " + "; ".join(failures)
    return {"holds": holds, "circles_ahead": spec_n,
            "max_deviation_deg": math.degrees(psi_m_rad),
            "min_deviation_deg": math.degrees(bounds.min_deviation_rad),
            "laser_range_m": laser_range_m, "min_laser_range_m": bounds.min_laser_range_m,
            "angle_bound_ok": bounds.deviation_ok, "range_bound_ok": bounds.range_ok,
            "vertical": vertical, "failures": failures, "statement": statement}


def sample_scanning_path(path: ScanningPath, step_m: float) -> tuple[FloatArray, FloatArray]:
    """Waypoints along the path every <= step_m (both ends), and the arc index of each."""
    starts = path.arc_start_distances_m
    count = max(2, math.ceil(path.length_m / step_m) + 1)
    s = np.linspace(0.0, path.length_m, count)
    poses = path.poses_at_distances(s)
    arc: FloatArray = np.clip(np.searchsorted(starts, s, side="right") - 1, 0,
                              len(path.arcs) - 1).astype(np.float64)
    return poses[:, :2], arc


class ScanningBehaviour(LaserMissionBehaviour):
    """"scanning": the seed 2.2 guaranteed-detection path with its escapes (module doc).

    Each arc of the path is uploaded as NAV_LOITER_TURNS about its circle's centre (radius
    +/- R by turn direction, turns = sweep / 2 pi): consecutive circles touch at the switch
    point, so the aircraft is on the next circle when an arc's angle is complete. (Dense
    waypoints do not work: a straight-line follower with half-plane switching on 8 m legs
    flies straight through the weave and the laser never sweeps.)
    """

    name = "scanning"

    def __init__(self, spec: ScanSpec, threat_clearance_m: float, arc_step_deg: float,
                 escape_length_m: float, max_gap_deg: float,
                 vertical: VerticalClearance | None = None) -> None:
        super().__init__()
        for name, v in (("threat_clearance_m", threat_clearance_m),
                        ("arc_step_deg", arc_step_deg), ("max_gap_deg", max_gap_deg)):
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"scanning: {name} must be > 0, got {v!r}")
        self.spec = spec
        self.bounds = scan_bounds(spec.turn_radius_m, spec.max_deviation_rad,
                                  spec.circles_ahead, spec.laser_range_m)
        self.vertical = vertical if vertical is not None else VerticalClearance(
            _SCANNING_GAINS["collision_radius_m"], _SCANNING_GAINS["altitude_error_m"],
            math.radians(_SCANNING_GAINS["beam_pitch_deg"]), _SCANNING_GAINS["roof_margin_m"])
        self._laser_range_m = spec.laser_range_m
        self._prior: PriorMap | None = None
        self.guarantee: dict[str, object] = {}
        self._update_guarantee()
        self.threat_clearance_m = threat_clearance_m
        self.step_m = spec.turn_radius_m * math.radians(arc_step_deg)
        self.escape_length_m = escape_length_m if escape_length_m > 0.0 else spec.laser_range_m
        self.max_gap_rad = math.radians(max_gap_deg)
        self.state = "waiting"
        self._arcs: list[ScanArc] = []
        self._path_ne: FloatArray = np.empty((0, 2))
        self._path_arc: FloatArray = np.empty(0)
        self._reason = ""
        self._final_ne: FloatArray = np.zeros(2)
        self._arc_index = 0
        self._corners: list[int] = []
        self._orbit: ScanCircle | None = None
        self._orbit_headings: list[float] = []
        self._orbit_ranges: list[float] = []
        self._orbit_swept = 0.0
        self._orbit_last_heading = 0.0
        self.escapes = 0
        self.orbits = 0
        self._no_free_orbit_reported = False

    @classmethod
    def from_config(cls, config: GcsConfig) -> ScanningBehaviour:
        """From [gcs] gains turn_radius_m, max_deviation_deg, circles_ahead, laser_range_m,
        require_detection_guarantee (1: refuse a design outside Theorem 2.2.1's bounds),
        threat_clearance_m, arc_step_deg (threat-check sampling), escape_length_m,
        max_gap_deg (largest heading gap an orbit sweep may leave), and the vertical
        assumption's collision_radius_m, altitude_error_m, beam_pitch_deg, roof_margin_m
        (`VerticalClearance`)."""
        if config.steps:
            raise ValueError("behaviour 'scanning' takes no steps")
        g = _gain(config.gains, _SCANNING_GAINS, cls.name)
        n = g["circles_ahead"]
        if n != int(n):
            raise ValueError(f"scanning: circles_ahead must be an integer, got {n}")
        spec = ScanSpec(g["turn_radius_m"], math.radians(g["max_deviation_deg"]), int(n),
                        g["laser_range_m"], require_detection_guarantee=bool(
                            g["require_detection_guarantee"]))
        vertical = VerticalClearance(g["collision_radius_m"], g["altitude_error_m"],
                                     math.radians(g["beam_pitch_deg"]), g["roof_margin_m"])
        return cls(spec, g["threat_clearance_m"], g["arc_step_deg"], g["escape_length_m"],
                   g["max_gap_deg"], vertical)

    def _update_guarantee(self) -> None:
        """Theorem 2.2.1's bounds with the range flown, and the vertical assumption: checked
        against the map when there is one (`use_prior_map`: every obstacle top, surveyed and
        buildings, outside the band around the map's flight levels), otherwise stated as
        assumed for the mission's levels (none yet: not stated)."""
        prior = self._prior
        violations: list[str] | None = None
        if prior is not None:
            levels = list(prior.flight_levels_m)
        elif self.original_alt_m:
            levels = list(self.original_alt_m)
        else:
            levels = []
        vertical = None
        if levels:
            band = self.vertical.band_m(min(levels), max(levels), self._laser_range_m)
            if prior is not None:
                obstacles = prior.all_obstacles()
                tops = np.array([ob.top_m for ob in obstacles])
                violations = [f"top {tops[i]:.1f} m at ({obstacles[i].footprint.north_m:.0f}"
                              f", {obstacles[i].footprint.east_m:.0f}) m from the start"
                              for i in tops_in_band(tops, band)]
            vertical = vertical_report(self.vertical, band, self._laser_range_m, violations)
        self.guarantee = guarantee_report(self.bounds, self.spec.circles_ahead,
                                          self.spec.max_deviation_rad, self._laser_range_m,
                                          vertical)

    def use_prior_map(self, prior: PriorMap) -> None:
        """The map the vertical assumption is checked against (`_update_guarantee`)."""
        self._prior = prior
        self._update_guarantee()

    def on_laser_range(self, max_range_m: float) -> None:
        """The sensor's own maximum range replaces the configured one when it is shorter:
        the guarantee is re-evaluated with the range actually flown."""
        if max_range_m < self.spec.laser_range_m - 1e-6:
            self.bounds = scan_bounds(self.spec.turn_radius_m, self.spec.max_deviation_rad,
                                      self.spec.circles_ahead, max_range_m)
            self._laser_range_m = max_range_m
            self._update_guarantee()
            self.event("laser_shorter_than_configured",
                       f"DISTANCE_SENSOR max {max_range_m:.1f} m < laser_range_m "
                       f"{self.spec.laser_range_m:.1f} m; guarantee holds: {self.bounds.ok}")

    def on_mission(self) -> None:
        self._update_guarantee()
        if self._set_path(self.original_ne, "scanning path of the mission"):
            self.state = "join"

    def _set_path(self, waypoints_ne: FloatArray, reason: str) -> bool:
        """The arcs to fly: the scanning path of `waypoints_ne`."""
        try:
            path = scanning_path(waypoints_ne, self.spec)
        except ValueError as exc:
            self.event("scanning_path_refused", str(exc))
            return False
        self._arcs = [a for a in path.arcs if a.sweep_rad > 1e-3]
        self._mark_corners()
        whole = ScanningPath(self.spec, tuple(self._arcs))
        self._path_ne, self._path_arc = sample_scanning_path(whole, self.step_m)
        self._reason = reason
        self._final_ne = np.asarray(waypoints_ne, dtype=np.float64)[-1]
        return True

    def _mark_corners(self) -> None:
        """Arcs (after the first) whose sweep is not the regular 2 psi_m: the corner
        transitions of Theorem 2.2.2. Theorem 2.2.1 covers straight legs only: flying the
        old leg does not scan the transition circle and the new leg's first circles (the
        beam looks along the old heading), so the aircraft orbit-scans before each corner."""
        regular = 2.0 * self.spec.max_deviation_rad
        self._corners = sorted(k for k, a in enumerate(self._arcs)
                               if k >= 1 and abs(a.sweep_rad - regular) > 1e-6
                               and k < len(self._arcs) - 1)

    def _arc_items(self, first: int, lead_in: bool) -> list[MissionItemInt]:
        alt = self.original_alt_m[-1]
        items = []
        if lead_in:
            a0 = self._arcs[first]
            items.append(self.waypoint_item(a0.start_ne[0], a0.start_ne[1], alt))
        for a in self._arcs[first:]:
            items.append(self.loiter_item(a.circle.north_m, a.circle.east_m, alt,
                                          a.circle.direction * a.radius_m,
                                          turns=a.sweep_rad / _TWO_PI))
        items.append(self.waypoint_item(float(self._final_ne[0]), float(self._final_ne[1]),
                                        alt))
        return items

    def on_reading(self, obs: DistanceObservation, pose: Pose2,
                   located: LocatedReturn | None) -> None:
        if self.state == "join":
            self._join(pose)
        elif self.state == "follow":
            self._advance(pose)
            if located is not None and located.status is ReturnStatus.ACCEPTED \
                    and located.point_ned is not None and self._threat(pose, located):
                self._start_orbit(pose, located)
            elif any(0 <= c - self._arc_index <= 1 for c in self._corners):
                self._start_orbit(pose, None)
            elif not self._next_circle_free():
                self._start_orbit(pose, None, "the next circle is not a free escape")
        elif self.state == "orbit":
            self._orbit_step(obs, pose)
        elif self.state == "escape":
            self._escape_step(pose)

    def _join(self, pose: Pose2) -> None:
        """Upload the path from the first arc starting at least R ahead of the aircraft."""
        d = np.array([math.cos(pose.course_rad), math.sin(pose.course_rad)])
        first = next((k for k, a in enumerate(self._arcs)
                      if float((np.array(a.start_ne) - pose.ne) @ d) >= self.spec.turn_radius_m),
                     len(self._arcs) - 1)
        self._arc_index = first
        self.queue_items(self._arc_items(first, lead_in=True), self._reason)
        self.state = "follow"

    def _advance(self, pose: Pose2) -> None:
        """Move to the next arc once the aircraft has passed the current one's end."""
        while self._arc_index < len(self._arcs) - 1:
            a = self._arcs[self._arc_index]
            end = np.array(a.end_ne)
            heading = a.start_heading_rad + a.circle.direction * a.sweep_rad
            d = np.array([math.cos(heading), math.sin(heading)])
            rel = pose.ne - end
            if float(rel @ d) < 0.0 or float(np.hypot(*rel)) > self.spec.turn_radius_m:
                return
            self._arc_index += 1

    def _remaining_path(self, pose: Pose2) -> FloatArray:
        rest = self._path_ne[self._path_arc >= self._arc_index]
        out: FloatArray = np.vstack([pose.ne[None, :], rest])
        return out

    def _threat(self, pose: Pose2, located: LocatedReturn) -> bool:
        assert located.point_ned is not None
        p = np.array(located.point_ned[:2])[None, :]
        return bool(distance_to_polyline_m(p, self._remaining_path(pose))[0]
                    < self.threat_clearance_m)

    def _circle_free(self, circle: ScanCircle) -> bool:
        """Is the whole circle at least threat_clearance_m from every return so far?

        Seed 2.2.1: the circles are the escape routes, scanned completely before they are
        flown; an orbit flies all 360 deg of one, not just the arc of the path, so a return
        inside a circle but far from its arc (a building the unflown 260 deg cut) makes it
        no escape at all."""
        if self.memory is None:
            return True
        return circle_clearance_m(circle, self.spec.turn_radius_m, self.memory.points_ne()) \
            >= self.threat_clearance_m

    def _next_circle_free(self) -> bool:
        """The invariant that keeps an escape at hand: the aircraft enters a circle only when
        it is a free escape, so the circle it is on always is. Circle k + 1 was completely
        scanned while circle k + 1 - n was flown (n >= 2), so the check rests on complete
        returns; the aircraft otherwise orbits circle k, free by the same rule."""
        k = self._arc_index + 1
        if k >= len(self._arcs) - 1:
            return True
        return self._circle_free(self._arcs[k].circle)

    def _start_orbit(self, pose: Pose2, located: LocatedReturn | None,
                     why: str = "orbit-scan before the corner transition") -> None:
        """Escape of 2.2.2: keep flying the current (scanned, free) circle all the way round.

        The circle is the one the aircraft is on: of the arcs around the tracked one, the
        free one (`_circle_free`) with the smallest radial error (the tracked index can be
        one arc off near a switch point, and loitering on a circle the aircraft is not on
        would fly it across unscanned ground). With no free one near, a detection still
        orbits (the circle of greatest clearance, reported); any other reason does not."""
        lo = max(self._arc_index - 1, 0)
        near = self._arcs[lo:self._arc_index + 2]
        errors = [abs(float(np.hypot(*(pose.ne - a.circle.centre))) - a.radius_m) for a in near]
        on = [i for i in np.argsort(errors) if errors[i] < 0.3 * self.spec.turn_radius_m]
        free = [i for i in on if self._circle_free(near[i].circle)]
        if free:
            circle = near[free[0]].circle
        elif located is None:
            if not self._no_free_orbit_reported:
                self.event("no_free_orbit", f"{why}, but no circle the aircraft is on is free: "
                                            f"following the path")
                self._no_free_orbit_reported = True
            return
        else:
            pts = self.memory.points_ne() if self.memory is not None else np.empty((0, 2))
            choices = on or [int(np.argmin(errors))]
            clear = [circle_clearance_m(near[i].circle, self.spec.turn_radius_m, pts)
                     for i in choices]
            circle = near[choices[int(np.argmax(clear))]].circle
            self.event("orbit_not_free", f"no free circle to orbit: the best clears the "
                                         f"returns by {max(clear):.1f} m")
        self._no_free_orbit_reported = False
        self._orbit = circle
        self._orbit_headings, self._orbit_ranges = [], []
        self._orbit_swept = 0.0
        self._orbit_last_heading = pose.yaw_rad
        self.orbits += 1
        if located is None or located.point_ned is None:
            self.event("corner_scan" if why.startswith("orbit-scan") else "circle_blocked", why)
        else:
            self.event("detection", f"return at ({located.point_ned[0]:.0f}, "
                                    f"{located.point_ned[1]:.0f}) m near the path ahead")
        self.queue_items([self.loiter_item(circle.north_m, circle.east_m,
                                           self.original_alt_m[-1],
                                           circle.direction * self.spec.turn_radius_m)],
                         "orbit the current scanning circle")
        self.state = "orbit"

    def _orbit_step(self, obs: DistanceObservation, pose: Pose2) -> None:
        assert self._orbit is not None
        circle = self._orbit
        radial = float(np.hypot(*(pose.ne - circle.centre)))
        if abs(radial - self.spec.turn_radius_m) > 0.3 * self.spec.turn_radius_m:
            self._orbit_last_heading = pose.yaw_rad
            return
        self._orbit_swept += abs(wrap_pi(pose.yaw_rad - self._orbit_last_heading))
        self._orbit_last_heading = pose.yaw_rad
        self._orbit_headings.append(pose.yaw_rad)
        self._orbit_ranges.append(math.nan if obs.range_m is None else obs.range_m)
        if self._orbit_swept < _TWO_PI:
            return
        desired = self._desired_heading(pose)
        # A heading is free when nothing answers within the range the theorem needs to have
        # scanned the new leg's next n circles (sqrt(c^2 + 2Rc)).
        clear_m = min(self.bounds.min_laser_range_m,
                      self.laser_max_range_m or self.spec.laser_range_m)
        try:
            headings = free_escape_headings(np.array(self._orbit_headings),
                                            np.array(self._orbit_ranges), clear_m, desired,
                                            self.spec.max_deviation_rad, self.max_gap_rad)
        except ValueError:
            return  # the sweep has gaps: keep orbiting, the next lap fills them
        heading = next((h for h in headings if self._escape_along(pose, circle, h)), None)
        if heading is None:
            self.event("no_free_heading" if not headings else "escape_refused",
                       "orbiting on" if not headings else
                       f"no scanning path with free circles along {len(headings)} free "
                       f"headings: orbiting on")
            self._orbit_headings, self._orbit_ranges = [], []
            self._orbit_swept = 0.0
            return
        self.escapes += 1
        self.event("escape", f"heading {math.degrees(heading):.0f} deg "
                             f"(desired {math.degrees(desired):.0f} deg)")
        self.state = "escape"

    def _escape_step(self, pose: Pose2) -> None:
        """Upload the escape when the orbit is 15-75 deg (after the upload delay) before the
        point where it leaves the circle: the first item is a waypoint there (a chord a few
        metres inside the arc), so the loiter arcs that follow start where they should."""
        assert self._orbit is not None
        circle = self._orbit
        exit_ne = np.array(self._arcs[0].end_ne)
        b_now = math.atan2(pose.east_m - circle.east_m, pose.north_m - circle.north_m)
        b_exit = math.atan2(exit_ne[1] - circle.east_m, exit_ne[0] - circle.north_m)
        remaining = (circle.direction * (b_exit - b_now)) % _TWO_PI
        lag = self.upload_delay_s * max(pose.groundspeed_mps, 1.0) / self.spec.turn_radius_m
        if not math.radians(15.0) <= remaining - lag <= math.radians(75.0):
            return
        self._arc_index = 0
        alt = self.original_alt_m[-1]
        items = [self.waypoint_item(float(exit_ne[0]), float(exit_ne[1]), alt),
                 *self._arc_items(1, lead_in=False)]
        self.queue_items(items, self._reason)
        self.state = "follow"

    def _escape_along(self, pose: Pose2, circle: ScanCircle, heading: float) -> bool:
        """The path from the orbit: a scanning leg along `heading` whose first circle is the
        orbit circle (`escape_path`'s construction), escape_length_m long, then on to the
        remaining waypoints with a Theorem 2.2.2 transition at the corner. Its first arc is
        cut to start where the aircraft is on the circle."""
        r = self.spec
        d = np.array([math.cos(heading), math.sin(heading)])
        right = np.array([-math.sin(heading), math.cos(heading)])
        start = (circle.centre - 0.5 * r.centre_spacing_m * d
                 - circle.direction * r.cross_offset_m * right)
        mid = start + self.escape_length_m * d
        goal = self._remaining_waypoints(mid)
        to_goal = goal[0] - start
        candidates = [np.vstack([start, mid, goal]), np.vstack([start, mid])]
        if abs(wrap_pi(math.atan2(float(to_goal[1]), float(to_goal[0])) - heading)) < \
                math.radians(10.0) and float(np.hypot(*to_goal)) > self.escape_length_m:
            # The free heading points at the goal: one straight leg, no corner to scan.
            candidates.insert(0, np.vstack([start, goal]))
        for wps in candidates:
            try:
                path = scanning_path(wps, r, first_direction=circle.direction)
            except ValueError:
                continue
            # The orbit scanned the new leg's first circles (everything within
            # sqrt(R^2 + L^2) of its centre): enter the leg only onto free circles.
            if not all(self._circle_free(a.circle)
                       for a in path.arcs[1:1 + r.circles_ahead]):
                continue
            first = path.arcs[0]
            bearing = math.atan2(pose.east_m - circle.east_m, pose.north_m - circle.north_m)
            on = circle.centre + r.turn_radius_m * np.array([math.cos(bearing),
                                                             math.sin(bearing)])
            end_bearing = math.atan2(first.end_ne[1] - circle.east_m,
                                     first.end_ne[0] - circle.north_m)
            sweep = (circle.direction * (end_bearing - bearing)) % _TWO_PI
            cut = ScanArc(first.circle, (float(on[0]), float(on[1])), sweep, r.turn_radius_m)
            self._arcs = [a for a in (cut, *path.arcs[1:]) if a.sweep_rad > 1e-3]
            self._mark_corners()
            whole = ScanningPath(r, tuple(self._arcs))
            self._path_ne, self._path_arc = sample_scanning_path(whole, self.step_m)
            self._final_ne = wps[-1]
            self._reason = "escape, then scan to the goal"
            self._arc_index = 0
            return True
        return False

    def _remaining_waypoints(self, from_ne: FloatArray) -> FloatArray:
        """The original waypoints still ahead of `from_ne` (at least the last one)."""
        wps = self.original_ne[1:]
        leg = self._original_track.segment if self._original_track is not None else 0
        rest = wps[leg:]
        if rest.shape[0] > 1 and float(np.hypot(*(rest[0] - from_ne))) < \
                2.0 * self.spec.turn_radius_m:
            rest = rest[1:]
        return rest

    def _desired_heading(self, pose: Pose2) -> float:
        target = self._remaining_waypoints(pose.ne)[0]
        return math.atan2(float(target[1] - pose.east_m), float(target[0] - pose.north_m))

    def extra_fields(self) -> dict[str, object]:
        return {"detection_guarantee": self.guarantee, "scan_orbits": self.orbits,
                "scan_escapes": self.escapes, "scan_state": self.state}


# ---------------------------------------------------------------------------------------------
# rrt


# Inside the margin of a point already, a plan is blocked only where it comes this much closer.
_INSIDE_MARGIN_TOLERANCE_M = 1.0
_RRT_GAINS = {"turn_radius_m": 30.0, "margin_m": 12.0, "step_m": 60.0, "iterations": 200.0,
              "local_iterations": 150.0, "known_obstacles": 0.0, "vertical_margin_m": 5.0,
              "popup_radius_m": 4.0, "popup_depth_m": 20.0, "sample_step_m": 10.0,
              "z_l_m": 90.0, "z_w_m": 55.0, "map_margin_m": 150.0, "first_lead_s": 6.0,
              "seed": 1.0}


def simplify_polyline(points_ne: FloatArray, tolerance_m: float) -> FloatArray:
    """Ramer-Douglas-Peucker: the fewest vertices (ends kept) within tolerance_m of all."""
    pts = np.asarray(points_ne, dtype=np.float64)
    if pts.shape[0] <= 2:
        return pts
    keep = np.zeros(pts.shape[0], dtype=bool)
    keep[[0, -1]] = True
    stack = [(0, pts.shape[0] - 1)]
    while stack:
        i, j = stack.pop()
        if j <= i + 1:
            continue
        d = distance_to_polyline_m(pts[i + 1:j], pts[[i, j]])
        k = int(np.argmax(d))
        if d[k] > tolerance_m:
            m = i + 1 + k
            keep[m] = True
            stack.extend([(i, m), (m, j)])
    out: FloatArray = pts[keep]
    return out


def point_along(polyline_ne: FloatArray, distance_m: float) -> tuple[Pose, int]:
    """The pose `distance_m` along a polyline (clipped to its end) and the index of the
    first vertex after it."""
    cum = _polyline_length(polyline_ne)
    s = min(max(distance_m, 0.0), float(cum[-1]))
    i = int(np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(cum) - 2))
    a, b = polyline_ne[i], polyline_ne[i + 1]
    seg = max(float(cum[i + 1] - cum[i]), 1e-9)
    p = a + (s - float(cum[i])) / seg * (b - a)
    return Pose(float(p[0]), float(p[1]), math.atan2(float(b[1] - a[1]),
                                                     float(b[0] - a[0]))), i + 1


class RRTBehaviour(LaserMissionBehaviour):
    """"rrt": a priori RRT* through the known map, then the tiers of Fig 3.1 (module doc).

    Planning runs inside the daemon's loop and the upload takes a few round trips, so every
    global or local plan starts where the aircraft will be when the plan reaches it: the
    point of the path being flown the measured plan-and-upload delay ahead (first_lead_s
    before anything is measured), which is also the new mission's first waypoint.
    """

    name = "rrt"

    def __init__(self, gains: dict[str, float]) -> None:
        super().__init__()
        self.gains = gains
        self.rrt = RRTConfig(gains["turn_radius_m"], gains["margin_m"], gains["step_m"])
        self.local = LocalPlannerConfig(self.rrt, iterations=int(gains["local_iterations"]))
        self.reactive = ReactiveConfig(gains["turn_radius_m"], gains["z_l_m"], gains["z_w_m"])
        self.thresholds = TierThresholds()
        self.rng = np.random.default_rng(int(gains["seed"]))
        self.prior: PriorMap | None = None
        self.known: tuple[MapObstacle, ...] = ()
        self.popups: list[MapObstacle] = []
        self._track: PolylineTrack | None = None
        self._altitude_m = 0.0
        self._tier = Tier.NONE
        self._need_plan = False
        self.tier_counts: dict[str, int] = {t.value: 0 for t in Tier if t is not Tier.NONE}
        self._manoeuvre_end = 0
        self._unacked_since_s: float | None = None
        self._last_acting: Tier | None = None
        self.handovers = 0
        self.plans_kept = 0
        self.first_threat: dict[str, object] | None = None
        self.planned_length_m: float | None = None
        self.planned_min_clearance_m: float | None = None

    @classmethod
    def from_config(cls, config: GcsConfig) -> RRTBehaviour:
        """From [gcs] gains turn_radius_m, margin_m, step_m, iterations, local_iterations,
        known_obstacles, vertical_margin_m, popup_radius_m, popup_depth_m, sample_step_m,
        z_l_m, z_w_m
        (reactive tier; z_l >= 3R), map_margin_m, first_lead_s, seed."""
        if config.steps:
            raise ValueError("behaviour 'rrt' takes no steps")
        g = _gain(config.gains, _RRT_GAINS, cls.name)
        for k in ("iterations", "local_iterations", "known_obstacles", "seed"):
            if g[k] != int(g[k]) or g[k] < 0:
                raise ValueError(f"rrt: {k} must be an integer >= 0, got {g[k]}")
        for k in ("popup_radius_m", "sample_step_m", "first_lead_s"):
            if not g[k] > 0.0:
                raise ValueError(f"rrt: {k} must be > 0, got {g[k]}")
        if g["popup_depth_m"] < 0.0:
            raise ValueError(f"rrt: popup_depth_m must be >= 0, got {g['popup_depth_m']}")
        return cls(g)

    def use_prior_map(self, prior: PriorMap) -> None:
        """The known map: the buildings and the first ``known_obstacles`` surveyed obstacles
        of `prior` (`PriorMap.footprints_at`)."""
        self.prior = prior

    def _map(self, extra: tuple[MapObstacle, ...] = ()) -> ObstacleMap:
        pts = self.original_ne
        m = self.gains["map_margin_m"]
        bounds = (float(pts[:, 0].min()) - m, float(pts[:, 0].max()) + m,
                  float(pts[:, 1].min()) - m, float(pts[:, 1].max()) + m)
        return ObstacleMap(self.known + extra, bounds)

    def on_mission(self) -> None:
        self._altitude_m = max(self.original_alt_m)
        if self.prior is None:
            self.event("no_map", "no scenario map: planning around laser returns only")
        else:
            self.known = self.prior.footprints_at(self._altitude_m,
                                                  self.gains["vertical_margin_m"],
                                                  int(self.gains["known_obstacles"]))
        self._need_plan = True

    def _plan_delay_s(self) -> float:
        """An upper bound of how long a plan made now takes to reach the vehicle:
        first_lead_s before any upload; then the longest plan-and-upload delay measured
        (at least 1 s), plus what may be left of an upload still in flight, since the daemon
        uploads one mission at a time. A first waypoint the aircraft has passed when the
        upload lands turns it back (AUTO flies item 1 from where it is), so the bound errs
        long."""
        if self.counters["missions_uploaded"] == 0:
            return self.gains["first_lead_s"]
        longest = max(self.upload_delay_max_s, self.upload_delay_s, 1.0)
        if self._unacked_since_s is not None and self.last_time_s is not None:
            return longest + max(longest - (self.last_time_s - self._unacked_since_s), 0.0)
        return longest

    def queue_items(self, items: list[MissionItemInt], reason: str) -> None:
        super().queue_items(items, reason)
        if self._unacked_since_s is None:
            self._unacked_since_s = self.last_time_s

    def mission_result(self, error: str | None) -> None:
        # The daemon takes the newest plan queued meanwhile as soon as this upload ends.
        super().mission_result(error)
        self._unacked_since_s = self.last_time_s if self._pending is not None else None

    def _lead(self, pose: Pose2, path_ne: FloatArray, ttc_s: float = math.inf
              ) -> tuple[Pose, int]:
        """Where the aircraft will be on `path_ne` (first vertex = aircraft) when the plan
        reaches it, and the index of the next vertex (`_plan_delay_s` of travel: a first
        waypoint the aircraft has already passed would turn it back), but never more than
        half the time to collision, so a replan starts before the threat it answers."""
        v = max(pose.groundspeed_mps, 1.0)
        return point_along(path_ne, min(self._plan_delay_s(), 0.5 * ttc_s) * v)

    def _plan_global(self, pose: Pose2, why: str, ttc_s: float = math.inf) -> bool:
        """RRT* from the lead point through the original waypoints still ahead."""
        track = self._original_track
        assert track is not None
        if self._track is not None:
            ahead = self._track.remaining(pose.ne)
        else:
            ahead = track.remaining(pose.ne)
            if ahead.shape[0] < 2:
                return False
            # Straight on along the course first: the aircraft flies its old mission meanwhile.
            d = np.array([math.cos(pose.course_rad), math.sin(pose.course_rad)])
            ahead = np.vstack([pose.ne, pose.ne + 1000.0 * d])
        start, _ = self._lead(pose, ahead, ttc_s)
        world = self._map(tuple(self.popups))
        pts: list[FloatArray] = [np.array([[start.north_m, start.east_m]])]
        at = start
        targets = self.original_ne[track.segment + 1:]
        tail = np.empty((0, 2))
        if self._track is not None and targets.shape[0] > 1:
            # A replan goes to the next waypoint only and keeps the plan beyond it: the
            # daemon plans inside its loop, and the aircraft flies on meanwhile.
            rest = self._track.remaining(pose.ne)
            near = int(np.argmin(np.hypot(*(rest - targets[0]).T)))
            tail = rest[near + 1:]
            targets = targets[:1]
        for k, wp in enumerate(targets):
            prev = pts[-1][-1]
            heading = math.atan2(float(wp[1] - prev[1]), float(wp[0] - prev[0]))
            goal = Pose(float(wp[0]), float(wp[1]), heading)
            try:
                path = plan_path(world, at, goal, self.rrt, self.rng,
                                 int(self.gains["iterations"]))
            except ValueError as exc:
                self.event("rrt_refused", f"leg to waypoint {track.segment + 1 + k}: {exc}")
                return False
            if path is None:
                self.event("rrt_failed", f"no path to waypoint {track.segment + 1 + k} in "
                                         f"{int(self.gains['iterations'])} iterations")
                return False
            pts.append(self._sample(path.chain))
            at = goal
        poly = np.vstack([*pts, tail])
        self._track = PolylineTrack(np.vstack([pose.ne[None, :], poly]))
        self.planned_length_m = float(_polyline_length(poly)[-1])
        if self.known or self.popups:
            self.planned_min_clearance_m = float(world.clearance_m(poly).min())
        self.queue_mission(poly, self._altitude_m, f"{why} RRT* path")
        return True

    def _sample(self, chain: DubinsChain) -> FloatArray:
        """Waypoints along a Dubins chain, its start excluded: samples every <= sample_step_m,
        thinned where the path is straight (`simplify_polyline`, 0.5 m), so a mission carries
        arcs and not the vertices of long straight legs (each item costs an upload round
        trip)."""
        n = max(2, math.ceil(chain.length_m / self.gains["sample_step_m"]) + 1)
        dense = chain.poses_at_distances(np.linspace(0.0, chain.length_m, n))[:, :2]
        out: FloatArray = simplify_polyline(dense, 0.5)[1:]
        return out

    def on_reading(self, obs: DistanceObservation, pose: Pose2,
                   located: LocatedReturn | None) -> None:
        if self._need_plan:
            self._need_plan = False
            self._plan_global(pose, "a priori")
            return
        if self._track is None:
            return
        self._track.advance(pose.ne)
        popup = (located is not None and located.status is ReturnStatus.ACCEPTED
                 and located.point_ned is not None and self._is_popup(located.point_ned))
        if popup:
            assert located is not None and located.point_ned is not None
            self.popups.append(self._popup(located.point_ned, pose.yaw_rad))
        if popup or self._tier is not Tier.NONE:
            self._tiers(pose)

    def _popup(self, point: tuple[float, float, float], beam_rad: float) -> MapObstacle:
        """A return says "a surface here, and solid behind it": a `popup_radius_m` wide
        strip from the return `popup_depth_m` on along the beam (a circle of the radius with
        no depth). A single beam cannot see how deep the obstacle is; a plan that treats the
        return as a point turns back across the obstacle's unseen far corner."""
        r, depth = self.gains["popup_radius_m"], self.gains["popup_depth_m"]
        if depth <= 0.0:
            return Circle(point[0], point[1], r)
        c, s = math.cos(beam_rad), math.sin(beam_rad)
        half = 0.5 * depth
        return Rect(point[0] + half * c, point[1] + half * s, depth + 2.0 * r, 2.0 * r, beam_rad)

    def _is_popup(self, point: tuple[float, float, float]) -> bool:
        """A return the known map does not explain (farther than a few metres from it)."""
        if not self.known:
            return True
        near = float(self._map().clearance_m(np.array([point[:2]]))[0])
        return near > 3.0

    def _tiers(self, pose: Pose2) -> None:
        """One hand-over decision (`select_tier`) on the plan in force, and the plan of the
        tier that must act. A plan in force is kept while it clears every known point by the
        margin; a tier's label lasts until the aircraft has flown its manoeuvre (reactive:
        past the corner and resume point; local: past the rejoin point)."""
        assert self._track is not None
        if self._tier is not Tier.NONE and self._track.segment >= self._manoeuvre_end:
            self._tier = Tier.NONE
        rest = self._track.remaining(pose.ne)
        world = self._map(tuple(self.popups))
        ttc = path_time_to_collision_s(rest, world, self.rrt.margin_m,
                                       max(pose.groundspeed_mps, 1.0),
                                       start_tolerance_m=_INSIDE_MARGIN_TOLERANCE_M)
        # The bands of Fig 3.1 are times the tier has to act in; a plan acts only once it
        # is on board, so the band is chosen by the TTC left when the upload lands.
        delay = self._plan_delay_s()
        ttc_on_board = max(ttc - delay, 0.0)
        decision = select_tier(ttc_on_board, self._tier, self.thresholds)
        if not decision.replan:
            self.plans_kept += 1
            return
        if self.first_threat is None:
            self.first_threat = {"tier": decision.tier.value, "time_to_collision_s": ttc,
                                 "time_on_board_s": ttc_on_board, "time_s": self.last_time_s}
        self.event(f"tier_{decision.tier.value}", f"{decision.reason}, TTC {ttc:.1f} s "
                                                  f"({ttc_on_board:.1f} s once on board)")
        reactive_tried = decision.tier is Tier.REACTIVE
        if reactive_tried:
            if self._reactive(pose, rest):
                self._acted(Tier.REACTIVE)
                return
            self.event("reactive_failed", "no trackable side: the local planner tries")
        if decision.tier in (Tier.LOCAL, Tier.REACTIVE):
            if self._local(pose, rest, ttc):
                self._acted(Tier.LOCAL)
                return
            decision = select_tier(ttc_on_board, self._tier, self.thresholds,
                                   local_plan_failed=True)
            self.event("local_failed", decision.reason)
            if decision.tier is Tier.REACTIVE:
                if not reactive_tried and self._reactive(pose, rest):
                    self._acted(Tier.REACTIVE)
                return
        if self._plan_global(pose, "global replan", ttc):
            self._manoeuvre_end = 1
            self._acted(Tier.GLOBAL)

    def _acted(self, tier: Tier) -> None:
        self.tier_counts[tier.value] += 1
        if self._last_acting is not None and self._last_acting is not tier:
            self.handovers += 1
        self._last_acting = tier
        self._tier = tier

    def _local(self, pose: Pose2, rest: FloatArray, ttc_s: float) -> bool:
        """Tier two: `replan_local` from the lead point on the plan in force."""
        start, nxt = self._lead(pose, rest, ttc_s)
        path = np.vstack([[start.north_m, start.east_m], rest[nxt:]])
        if path.shape[0] < 2:
            return False
        plan = replan_local(start, path, self._map(), tuple(self.popups), self.local, self.rng)
        if plan is None:
            return False
        detour = self._sample(plan.detour.chain)
        after = np.array(plan.waypoints_ne[len(plan.detour.poses):]).reshape(-1, 2)
        poly = np.vstack([[start.north_m, start.east_m], detour, after])
        self._track = PolylineTrack(np.vstack([pose.ne[None, :], poly]))
        self._manoeuvre_end = 1 + detour.shape[0]
        self.queue_mission(poly, self._altitude_m, "local RRT* detour")
        return True

    def _reactive(self, pose: Pose2, rest: FloatArray) -> bool:
        """Seed 2.1.2 on the chord of the remaining path z_l + 2R ahead; False when it has
        no trackable side.

        The aircraft flies on along the plan in force until the upload lands, so the
        manoeuvre is planned from there first (from the aircraft it would turn late by the
        delay). From there the point may already be too close for a side to be trackable
        (Theorem 2.1.1 wants it z_l ahead); the plan from the aircraft itself is the second
        choice, since a late turn still beats none.
        """
        assert self.memory is not None
        world = self._map(tuple(self.popups))
        lead, _ = point_along(rest, self._plan_delay_s() * max(pose.groundspeed_mps, 1.0))
        cum = _polyline_length(rest)
        for u, heading in ((np.array([lead.north_m, lead.east_m]), lead.heading_rad),
                           (pose.ne, pose.course_rad)):
            ahead_m = float(np.hypot(*(u - pose.ne)))
            i = int(np.searchsorted(cum, self.reactive.prune_range_m + ahead_m))
            w2 = rest[min(i, rest.shape[0] - 1)]
            if float(np.hypot(*(w2 - u))) < 1.0:
                continue
            plan = plan_reactive(u, heading, u, w2, self.memory.points_ne(), self.reactive)
            if plan is None:
                continue
            after = rest[min(i + 1, rest.shape[0]):]
            poly = np.vstack([np.array(plan.waypoints_ne), after]) if after.size else \
                np.array(plan.waypoints_ne)
            track = np.vstack([pose.ne[None, :], poly])
            # The triangles of 2.1.2 stand on the points; the plan must also clear the
            # pop-ups' depth by the margin, or the next reading would find it blocked.
            if math.isfinite(path_time_to_collision_s(
                    track, world, self.rrt.margin_m, max(pose.groundspeed_mps, 1.0),
                    start_tolerance_m=_INSIDE_MARGIN_TOLERANCE_M)):
                continue
            self._track = PolylineTrack(track)
            self._manoeuvre_end = 3
            self.queue_mission(poly, self._altitude_m, "reactive tier")
            return True
        return False

    def extra_fields(self) -> dict[str, object]:
        return {"known_obstacles_in_map": len(self.known), "popup_points": len(self.popups),
                "tier_decisions": dict(self.tier_counts),
                "tier_handovers": self.handovers, "plans_kept": self.plans_kept,
                "first_threat": self.first_threat,
                "planned_length_m": self.planned_length_m,
                "planned_min_clearance_m": self.planned_min_clearance_m}


LASER_BEHAVIOURS = {"laser_reactive": LaserReactiveBehaviour.from_config,
                    "scanning": ScanningBehaviour.from_config,
                    "rrt": RRTBehaviour.from_config}
"""The three behaviours, by name, for gcs.behaviours' registry."""


__all__ = [
    "LASER_BEHAVIOURS",
    "LaserMissionBehaviour",
    "LaserReactiveBehaviour",
    "PolylineTrack",
    "RRTBehaviour",
    "ScanningBehaviour",
    "distance_to_polyline_m",
    "guarantee_report",
    "sample_scanning_path",
]
