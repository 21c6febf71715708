""""rrt" (seed 2.1.1, A.4.2, Fig 3.1; gcs.behaviours.laser_avoidance): a priori RRT* through
the known map, then the tiers of Fig 3.1."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from gcs.behaviours.interface import DistanceObservation
from gcs.behaviours.laser_mission import (
    LaserMissionBehaviour,
    PolylineTrack,
    Pose2,
    checked_gains,
    cumulative_length_m,
    distance_to_polyline_m,
)
from gcs.config_schema import GcsConfig
from gcs.link import MissionItemInt
from guidance.dubins import DubinsChain, Pose
from guidance.laser_reactive import (
    LocatedReturn,
    ReactiveConfig,
    ReturnStatus,
    plan_reactive,
)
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
from vision.frames import FloatArray

# How many times a plan is made again with the lead its own item count needs.
_LEAD_FITS = 2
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
    cum = cumulative_length_m(polyline_ne)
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
        self._last_items = 0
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
        g = checked_gains(config.gains, _RRT_GAINS, cls.name)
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

    def _plan_delay_s(self, items: int = 0) -> float:
        """An upper bound of how long a plan of `items` mission items (home included) made
        now takes to reach the vehicle: first_lead_s before any upload; then the longest
        plan-and-upload delay measured (at least 1 s), plus what may be left of an upload
        still in flight, since the daemon uploads one mission at a time; and no less than
        the upload's own bound for that many items (`upload_bound_s`: a plan longer than
        any measured takes longer) plus the bound of what is left in flight. A first
        waypoint the aircraft has passed when the upload lands turns it back (AUTO flies
        item 1 from where it is), so the bound errs long."""
        if self.counters["missions_uploaded"] == 0:
            return self.gains["first_lead_s"]
        longest = max(self.upload_delay_max_s, self.upload_delay_s, 1.0)
        measured = longest
        if self._unacked_since_s is not None and self.last_time_s is not None:
            measured += max(longest - (self.last_time_s - self._unacked_since_s), 0.0)
        return max(measured, self.upload_bound_s(items) + self.upload_left_s())

    def queue_items(self, items: list[MissionItemInt], reason: str) -> None:
        super().queue_items(items, reason)
        self._last_items = len(items) + 1
        if self._unacked_since_s is None:
            self._unacked_since_s = self.last_time_s

    def mission_result(self, error: str | None) -> None:
        # The daemon takes the newest plan queued meanwhile as soon as this upload ends.
        super().mission_result(error)
        self._unacked_since_s = self.last_time_s if self._pending is not None else None

    def _lead_s(self, items: int, ttc_s: float = math.inf) -> float:
        """The time ahead a plan of `items` items starts at: `_plan_delay_s`, but never
        more than half the time to collision, so a replan starts before the threat it
        answers."""
        return min(self._plan_delay_s(items), 0.5 * ttc_s)

    def _lead(self, pose: Pose2, path_ne: FloatArray, lead_s: float) -> tuple[Pose, int]:
        """Where the aircraft will be on `path_ne` (first vertex = aircraft) `lead_s` ahead,
        and the index of the next vertex."""
        return point_along(path_ne, lead_s * max(pose.groundspeed_mps, 1.0))

    def _fitted(self, plan: Callable[[float], FloatArray | None], ttc_s: float = math.inf
                ) -> FloatArray | None:
        """`plan(lead_s)` (the mission's waypoints, or None) started far enough ahead for
        its own upload: a plan has more items than the last one when its path is longer,
        and its upload then takes longer than the lead it was made for, so the aircraft
        would pass its first waypoint before it lands. Planned again with the lead its
        item count needs, up to _LEAD_FITS times (the lead only grows). Each refit draws
        the same random samples as the first plan, so it moves the start and nothing else."""
        items = self._last_items
        lead = self._lead_s(items, ttc_s)
        draws = self.rng.bit_generator.state
        poly = plan(lead)
        for _ in range(_LEAD_FITS):
            if poly is None:
                return None
            items = max(items, poly.shape[0] + 1)  # + home
            needed = self._lead_s(items, ttc_s)
            if needed <= lead:
                break
            self.event("lead_refitted", f"{items} items need {needed:.1f} s ahead, "
                                        f"not {lead:.1f} s")
            lead = needed
            # A refit that finds no path leaves the plan made for the shorter lead.
            self.rng.bit_generator.state = draws
            refit = plan(lead)
            if refit is None:
                break
            poly = refit
        return poly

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
        world = self._map(tuple(self.popups))
        targets = self.original_ne[track.segment + 1:]
        tail = np.empty((0, 2))
        if self._track is not None and targets.shape[0] > 1:
            # A replan goes to the next waypoint only and keeps the plan beyond it: the
            # daemon plans inside its loop, and the aircraft flies on meanwhile.
            rest = self._track.remaining(pose.ne)
            near = int(np.argmin(np.hypot(*(rest - targets[0]).T)))
            tail = rest[near + 1:]
            targets = targets[:1]

        def plan(lead_s: float) -> FloatArray | None:
            start, _ = self._lead(pose, ahead, lead_s)
            pts: list[FloatArray] = [np.array([[start.north_m, start.east_m]])]
            at = start
            for k, wp in enumerate(targets):
                prev = pts[-1][-1]
                heading = math.atan2(float(wp[1] - prev[1]), float(wp[0] - prev[0]))
                goal = Pose(float(wp[0]), float(wp[1]), heading)
                try:
                    path = plan_path(world, at, goal, self.rrt, self.rng,
                                     int(self.gains["iterations"]))
                except ValueError as exc:
                    self.event("rrt_refused", f"leg to waypoint {track.segment + 1 + k}: {exc}")
                    return None
                if path is None:
                    self.event("rrt_failed", f"no path to waypoint {track.segment + 1 + k} "
                                             f"in {int(self.gains['iterations'])} iterations")
                    return None
                pts.append(self._sample(path.chain))
                at = goal
            return np.vstack([*pts, tail])

        poly = self._fitted(plan, ttc_s)
        if poly is None:
            return False
        self._track = PolylineTrack(np.vstack([pose.ne[None, :], poly]))
        self.planned_length_m = float(cumulative_length_m(poly)[-1])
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
            p = located.point_ned
            # The beam's horizontal direction: the heading for a fixed beam, not for a gimbal.
            self.popups.append(self._popup(p, math.atan2(p[1] - pose.east_m,
                                                         p[0] - pose.north_m)))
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
        detour_items = 0

        def plan(lead_s: float) -> FloatArray | None:
            nonlocal detour_items
            start, nxt = self._lead(pose, rest, lead_s)
            path = np.vstack([[start.north_m, start.east_m], rest[nxt:]])
            if path.shape[0] < 2:
                return None
            local = replan_local(start, path, self._map(), tuple(self.popups), self.local,
                                 self.rng)
            if local is None:
                return None
            detour = self._sample(local.detour.chain)
            after = np.array(local.waypoints_ne[len(local.detour.poses):]).reshape(-1, 2)
            detour_items = detour.shape[0]
            return np.vstack([[start.north_m, start.east_m], detour, after])

        poly = self._fitted(plan, ttc_s)
        if poly is None:
            return False
        self._track = PolylineTrack(np.vstack([pose.ne[None, :], poly]))
        self._manoeuvre_end = 1 + detour_items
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
        cum = cumulative_length_m(rest)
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
