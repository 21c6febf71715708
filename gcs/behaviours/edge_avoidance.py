"""The edge-holding avoidance behaviours: ``single_obstacle`` (seed 3.2, eq 3.10/3.11,
under `guidance.single_obstacle.SingleObstacleSupervisor`) and ``two_obstacles`` (seed 3.3,
eq 3.20, between the nearest posts left and right); see `gcs.behaviours.avoidance`."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from gcs.behaviours.obstacle_tracks import TrackedObstacle
from gcs.behaviours.vision_avoidance import OwnState, VisionAvoidance, track_centre_ne
from gcs.config_schema import GcsConfig
from guidance.messages import AttitudeSetpoint, EdgeEstimate, PassSide
from guidance.single_obstacle import (
    GRAVITY_MPS2,
    AvoidanceMode,
    ObstacleSighting,
    SingleObstacleSupervisor,
    SupervisorInput,
    SupervisorState,
)
from guidance.two_obstacles import two_obstacle_command
from vision.frames import wrap_pi

_SIDE_MEMORY_S = 10.0
"""How long a handed-back obstacle's pass side is kept for taking it on again."""

_NEIGHBOUR_MEMORY_S = 20.0
"""How long the side chosen to clear a neighbour is kept for taking that neighbour on: it
stands within two turn radii beyond the threat, reached well inside this at cruise."""

_BORDER_MEMORY_S = 10.0
"""How long a post answered by the border turn is remembered for judging the mission's way
back: the turn lasts sighting_timeout_s, and the way back reaches the post within seconds."""

_UNSEEN_MEMORY_S = 10.0
"""How long a post that left the view before it was ever taken on is remembered: at the
video's range (about 200 m) the aircraft reaches it well inside this."""

_LOST_MEMORY_S = 10.0
"""How long a post handed back lost (beyond the coast timeout) is held off the mission's way
back: at cruise the aircraft flies two turn radii past it well inside this."""


class SingleObstacleBehaviour(VisionAvoidance):
    """``single_obstacle``: seed 3.2 under its take-command supervisor (the take-command and
    hand-back rules: `gcs.behaviours.avoidance`)."""

    name = "single_obstacle"

    def __init__(self, config: GcsConfig) -> None:
        super().__init__(config)
        self.supervisor = SingleObstacleSupervisor(self.gains.supervisor)
        self.state = SupervisorState()
        self._border_turn: tuple[float, float] | None = None  # (until_s, roll sign)
        # (time_s, north_m, east_m, side) of the last post the border turn answered, its
        # centre at the farthest range its visible width allows
        self._border_post: tuple[float, float, float, PassSide] | None = None
        # (time_s, north_m, east_m, side) of the last obstacle handed back
        self._released: tuple[float, float, float, PassSide] | None = None
        # (time_s, north_m, east_m, side) of the neighbours a pass side was chosen to clear
        self._neighbour_sides: list[tuple[float, float, float, PassSide]] = []
        # (time_s, north_m, east_m, radius_m, side) of the last obstacle handed back lost
        self._lost_post: tuple[float, float, float, float, PassSide] | None = None
        # track id -> (time_s, north_m, east_m, outside the view) at its last decision
        self._track_centres: dict[int, tuple[float, float, float, bool]] = {}
        # (time_s, north_m, east_m) of the posts that left the view before being taken on
        self._unseen_posts: list[tuple[float, float, float]] = []

    def _reset_law(self) -> None:
        self.state = SupervisorState()
        self._border_turn = None
        self._lost_post = None

    def _primary(self, own: OwnState, tracks: list[TrackedObstacle]
                 ) -> tuple[ObstacleSighting | None, float, TrackedObstacle | None, float]:
        """The sighting the supervisor answers, the course it judges the path along,
        (taking command) the threat it comes from, and the way the aircraft would pass that
        threat: the course, the course flown on the turn where it comes nearest, or the
        mission leg it stands on (`_side_clear_of_neighbours` judges neighbours across it)."""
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
                n, e = track_centre_ne(own, t)
                return math.hypot(n - self.state.obstacle_north_m, e - self.state.obstacle_east_m)

            near = [t for t in fresh if miss(t) < _same_post_m(t.radius_m)]
            if near:
                return self._sighting(min(near, key=miss)), course, None, course
            return self._fills_view_sighting(own.time_s), course, None, course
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
            into = self._way_into(own, t, course, extra)
            if into is not None:
                return self._sighting(t), into[0], t, into[1]
        return self._fills_view_sighting(own.time_s), course, None, course

    def _way_into(self, own: OwnState, t: TrackedObstacle, course_rad: float, extra_m: float
                  ) -> tuple[float, float] | None:
        """Whether the aircraft's way runs within R + extra_m of the track: along
        `course_rad`, on the arc its bank flies, or on the mission leg it is on or turning
        onto. Then the course the supervisor judges the path along (a ray that runs into
        the track) and the way the aircraft would pass it; else None."""
        if self._on_path(own, t, course_rad, extra_m):
            return course_rad, course_rad
        for predicted in (self._turning_course(own, t, extra_m),
                          self._leg_course(own, t, extra_m)):
            if predicted is not None:
                return predicted
        return None

    def _decide(self, own: OwnState, tracks: list[TrackedObstacle]
                ) -> tuple[AttitudeSetpoint | None, str]:
        self._note_unseen_posts(own, tracks)
        sighting, course, threat, way = self._primary(own, tracks)
        border_side: PassSide | None = None
        unseen: tuple[float, float, float] | None = None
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
                # Cut by the left border, the post is on the aircraft's left: passed on
                # its right.
                side = PassSide.RIGHT if sign > 0.0 else PassSide.LEFT
                self._border_post = (own.time_s, *track_centre_ne(own, threat), side)
            if self._border_turn is not None and own.time_s <= self._border_turn[0]:
                roll = self._border_turn[1] * math.radians(self.gains["roll_limit_deg"])
                return (AttitudeSetpoint(roll, 0.0, own.time_s),
                        "post cut by the image border: turning away at the roll limit")
            self._border_turn = None
            if sighting is None:
                remembered = self._remembered_border_post(own)
                if remembered is not None:
                    sighting, course, border_side = remembered
            if sighting is None:
                for entry in self._unseen_posts:
                    from_memory = self._memory_sighting(own, entry[1], entry[2])
                    if from_memory is not None:
                        (sighting, course), unseen = from_memory, entry
                        break
        # The supervisor's engage gate is engage_range_m; widen it to the TTC gate.
        cfg = self.supervisor.config
        gate = self._threat_range_m(own)
        if abs(cfg.engage_range_m - gate) > 1.0:
            self.supervisor = SingleObstacleSupervisor(replace(cfg, engage_range_m=gate))
        held_side: PassSide | None = None
        if self.state.mode is not AvoidanceMode.MISSION:
            other = self._other_threat(own, tracks)
            other_course = own.course_rad
            if other is None:
                neighbour = self._neighbour_on_held_side(own, tracks)
                if neighbour is not None:
                    other, other_course = neighbour
            if other is not None:
                # The held post no longer stands on the way flown, another does: answer
                # that one as a new take-command, not the held one until it is passed and
                # the other is too close to turn from (sweep run 036: the second post of a
                # pair, 30 m beyond the first on the side it was passed on, taken on at
                # 30 m when the first was handed back). It is passed on the held post's
                # side: the other side threads between the two (sweep run 025, the law
                # flown on the ground course: the smaller turn passed the second post on
                # its right, toward the first, which was then passed at 3.5 m).
                held_side = self.state.side
                self.state = SupervisorState()
                sighting, course, threat = self._sighting(other), other_course, other
                way = course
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
            back = self._return_turn_course(own, course, st.obstacle_north_m,
                                            st.obstacle_east_m, st.obstacle_radius_m)
            if back is not None:
                course = back
        pass_side: PassSide | None = None
        neighbours: list[tuple[float, float]] = []
        if was_mission:
            pass_side = held_side or border_side or self._remembered_side(own, threat)
            if pass_side is None:
                pass_side, neighbours = self._side_clear_of_neighbours(own, threat, tracks,
                                                                       way)
        inp = SupervisorInput(own.time_s, own.north_m, own.east_m, own.yaw_rad,
                              own.airspeed_mps, course, sighting, pass_side,
                              None if own.ground_speed_mps is None else own.course_rad,
                              own.ground_speed_mps)
        before = self.state
        self.state, out = self.supervisor.step(self.state, inp)
        if out.setpoint is None:
            if before.side is not None:
                self._released = (own.time_s, before.obstacle_north_m, before.obstacle_east_m,
                                  before.side)
                if (sighting is None and own.time_s - before.last_seen_s
                        > self.supervisor.config.coast_timeout_s):
                    self._lost_post = (own.time_s, before.obstacle_north_m,
                                       before.obstacle_east_m, before.obstacle_radius_m,
                                       before.side)
            self._latched_course = None
            hold = self._lost_post_hold(own)
            if hold is not None:
                return (AttitudeSetpoint(hold, 0.0, own.time_s),
                        "post lost on the way back: holding a course clear of it")
            return None, out.reason
        if was_mission:
            self._latched_course = course
            if border_side is not None:
                self._border_post = None  # the supervisor remembers it from here on
            if unseen is not None:
                self._unseen_posts.remove(unseen)
            if pass_side is not None and neighbours:
                self._neighbour_sides = [(own.time_s, n, e, pass_side) for n, e in neighbours]
        return out.setpoint, out.reason

    def _turn_radius_m(self, speed_mps: float) -> float:
        """The radius of a coordinated turn at the roll limit, V^2 / (g tan(phi_max))."""
        return speed_mps**2 / (GRAVITY_MPS2 * math.tan(math.radians(self.gains["roll_limit_deg"])))

    def _return_turn_course(self, own: OwnState, mission_course_rad: float, north_m: float,
                            east_m: float, radius_m: float) -> float | None:
        """The mission, handed back, turns from the ground course onto `mission_course_rad`
        at up to the roll limit: when that turn passes within radius_m + clearance_m +
        release_margin_m of a disc (the held post's remembered one), the course from the
        aircraft to the turn's point nearest it (a ray the supervisor's path tests see
        blocked); else None.

        Single_obstacles seed-2 run 057: the post passed and out of view beside the
        aircraft, 41 m beyond the corner it overshot; along the leg's course the ray from
        the aircraft cleared it by 30 m, and the mission's 85 deg turn back onto the leg,
        handed back, swept the aircraft 1.4 m past it."""
        turn = wrap_pi(mission_course_rad - own.course_rad)
        if abs(turn) < 0.05:
            return None
        speed = own.ground_speed_mps or own.airspeed_mps
        radius = self._turn_radius_m(speed)
        heading = own.course_rad + np.linspace(0.0, turn, 48)
        sign = math.copysign(1.0, turn)
        pn = sign * radius * (np.sin(heading) - math.sin(own.course_rad))
        pe = -sign * radius * (np.cos(heading) - math.cos(own.course_rad))
        miss = np.hypot(pn - (north_m - own.north_m), pe - (east_m - own.east_m))
        k = int(np.argmin(miss))
        limit = radius_m + self.gains["clearance_m"] + self.gains["release_margin_m"]
        if k == 0 or miss[k] >= limit:
            return None
        return math.atan2(float(pe[k]), float(pn[k]))

    def _lost_post_hold(self, own: OwnState) -> float | None:
        """The roll that keeps the mission off a post handed back lost less than
        `_LOST_MEMORY_S` ago, while the mission's way back still runs within R + clearance_m
        of its remembered disc: the ray to the leg abeam it, or the turn onto that leg at
        the roll limit (`_return_turn_course`). Wings level while the ground course clears
        the disc (straight ahead is in the camera's view, so a post there is seen and
        answered); the roll limit away from it while the ground course runs into it. None
        once the way back is clear (the mission flies on).

        The law holding the lost post's disc turns toward it to keep the edge at eta_d
        (Theorem 3.2.1's orbit), and the mission handed back turns further: single_obstacles
        seed-2 run 088, a post 3 m off the leg lost 65 m out at 39 deg off the nose, handed
        back after the coast timeout 46 m from it, passed at 3.5 m on the mission's turn
        toward the next waypoint. Holding the lost disc longer instead flew it round toward
        the leg into the next post on it (seed-1 run 015)."""
        if self._lost_post is None:
            return None
        time_s, north_m, east_m, radius_m, side = self._lost_post
        if own.time_s - time_s > _LOST_MEMORY_S:
            self._lost_post = None
            return None
        reach_m = radius_m + self.gains["clearance_m"]
        ahead = _course_runs_into(own, north_m, east_m, reach_m)
        leg = self._leg_course_to(own, north_m, east_m, radius_m, self.gains["clearance_m"],
                                  past_course=True)
        mission = own.course_rad if leg is None else leg
        blocked = (ahead or _course_runs_into(own, north_m, east_m, reach_m, mission)
                   or self._return_turn_course(own, mission, north_m, east_m, radius_m)
                   is not None)
        if not blocked:
            self._lost_post = None
            return None
        if not ahead:
            return 0.0
        # Passed on its RIGHT, the post is on the aircraft's left: turn right, away from it.
        return -side.sign * math.radians(self.gains["roll_limit_deg"])

    def _remembered_border_post(self, own: OwnState
                                ) -> tuple[ObstacleSighting, float, PassSide] | None:
        """The post the border turn last answered, remembered less than `_BORDER_MEMORY_S`
        ago at the farthest range its visible width allowed, when the mission's way runs
        within R + clearance_m of it: the ground course, the leg abeam it, or the turn back
        onto that leg. Then its sighting from the memory, the course the supervisor judges
        the path along, and the side away from the border it was cut by; else None.

        Single_obstacles seed-1 run 086: a post 4 m off the leg being joined, hidden from
        the view by a 22 deg crab, was seen cut by the left border 84 m out (its bound
        89 m). The border turn swung it out of the view; 1.2 s later the mission turned
        back onto the leg and passed it at 1.2 m, never having seen it whole."""
        if self._border_post is None or own.time_s - self._border_post[0] > _BORDER_MEMORY_S:
            return None
        _, north_m, east_m, side = self._border_post
        from_memory = self._memory_sighting(own, north_m, east_m)
        return None if from_memory is None else (*from_memory, side)

    def _memory_sighting(self, own: OwnState, north_m: float, east_m: float
                         ) -> tuple[ObstacleSighting, float] | None:
        """A post remembered at (north_m, east_m), out of the view, within the take-command
        gate and with an edge less than 90 deg off the nose (a sighting's bearings), when
        the mission's way runs within R + clearance_m of it: the ground course, the leg
        abeam it, or the turn back onto that leg. Then its sighting from the memory and the
        course the supervisor judges the path along; else None."""
        radius = self.gains["obstacle_radius_m"]
        dn, de = north_m - own.north_m, east_m - own.east_m
        range_m = math.hypot(dn, de)
        if not radius + 1.0 < range_m <= self._threat_range_m(own) + radius:
            return None
        extra = self.gains["clearance_m"]
        course: float | None = None
        if _course_runs_into(own, north_m, east_m, radius + extra):
            course = own.course_rad
        leg = self._leg_course_to(own, north_m, east_m, radius, extra)
        if course is None and leg is not None:
            back = self._return_turn_course(own, leg, north_m, east_m, radius)
            course = leg if back is None else back
        if course is None:
            return None
        half = 0.5 * self.gains.spec.hfov_rad
        centre = wrap_pi(math.atan2(de, dn) - own.yaw_rad)
        width = math.asin(radius / range_m)
        lim = math.pi / 2 - 1e-3
        left, right = max(centre - width, -lim), min(centre + width, lim)
        if left > right:
            return None
        sighting = ObstacleSighting(math.sqrt(range_m**2 - radius**2), left, right,
                                    left <= -half, right >= half)
        return sighting, course

    def _note_unseen_posts(self, own: OwnState, tracks: list[TrackedObstacle]) -> None:
        """Remember, for `_UNSEEN_MEMORY_S`, the centre of a track dropped while the whole
        post was outside the view and the aircraft flew the mission, unless it is the post
        last handed back (the supervisor's memory and `_lost_post_hold` answer for that
        one); forget a remembered post once a track stands near it or the view holds it
        whole with none (it is not where it was remembered).

        Single_obstacles seed-2 run 053: crabbing 33 deg in an 8 m/s crosswind, the post
        on the ground track stood beyond the half view; tracked from 216 m while the
        aircraft turned onto the leg, it left the view at 150 m and was hit at 12.7 s,
        never answered."""
        half = 0.5 * self.gains.spec.hfov_rad
        radius = self.gains["obstacle_radius_m"]
        live = {t.track_id for t in tracks}
        for track_id, (time_s, north_m, east_m, outside) in list(self._track_centres.items()):
            if track_id in live:
                continue
            del self._track_centres[track_id]
            released = self._released is not None and math.hypot(
                north_m - self._released[1], east_m - self._released[2]) < _same_post_m(radius)
            if outside and self.state.mode is AvoidanceMode.MISSION and not released:
                self._unseen_posts.append((time_s, north_m, east_m))
        for t in tracks:
            if t.track_id >= 0 and t.range_std_m < 0.25 * t.range_m:
                outside = abs(t.bearing_rad) - t.half_angle_rad > half
                self._track_centres[t.track_id] = (own.time_s, *track_centre_ne(own, t), outside)
        fresh_centres = [track_centre_ne(own, t) for t in self._fresh(tracks, own.time_s)]

        def forgotten(entry: tuple[float, float, float]) -> bool:
            time_s, north_m, east_m = entry
            dn, de = north_m - own.north_m, east_m - own.east_m
            range_m = math.hypot(dn, de)
            in_view = range_m > radius and (abs(wrap_pi(math.atan2(de, dn) - own.yaw_rad))
                                            + math.asin(radius / range_m) < half)
            near_track = any(math.hypot(n - north_m, e - east_m) < _same_post_m(radius)
                             for n, e in fresh_centres)
            return own.time_s - time_s > _UNSEEN_MEMORY_S or in_view or near_track

        self._unseen_posts = [p for p in self._unseen_posts if not forgotten(p)]

    def _other_threat(self, own: OwnState, tracks: list[TrackedObstacle]
                      ) -> TrackedObstacle | None:
        """While avoiding: the nearest fresh track, not the held post (its centre farther
        than 3 R + 10 m from the remembered one), within the take-command gate and on the
        present ground course (within R + clearance_m), when the held post's remembered
        disc is not (the course ray misses it by R + clearance_m, or it is behind)."""
        st = self.state
        extra = self.gains["clearance_m"]
        if _course_runs_into(own, st.obstacle_north_m, st.obstacle_east_m,
                             st.obstacle_radius_m + extra):
            return None
        half = 0.5 * self.gains.spec.hfov_rad
        gate = self._threat_range_m(own)
        for t in self._fresh(tracks, own.time_s):
            n, e = track_centre_ne(own, t)
            miss = math.hypot(n - st.obstacle_north_m, e - st.obstacle_east_m)
            if (abs(t.bearing_rad) < half + 0.2 and miss >= _same_post_m(t.radius_m)
                    and t.tangent_range_m <= gate
                    and self._on_path(own, t, own.course_rad, extra)):
                return t
        return None

    def _neighbour_on_held_side(self, own: OwnState, tracks: list[TrackedObstacle]
                                ) -> tuple[TrackedObstacle, float] | None:
        """While avoiding: a fresh track, not the held post, within the take-command gate,
        standing on the side the held post is passed on and closer to it across the line of
        sight than `pair_gap_m` between the surfaces, within two turn radii before or beyond
        it, and on the aircraft's way (`_way_into`): the way round the held post is a slot.
        The latch moves to it on the same side, round both (`_side_clear_of_neighbours` at
        take-command, for a neighbour seen late). Returned with the course that runs into
        it: along one that missed it, the supervisor handed it back at once as clear and the
        held post was forgotten with it (single_obstacles seed-1 run 047, a contact).

        Two_obstacles seed-3 run 084: two posts 14 m apart along the leg and 9 m across, the
        farther one tracked only when the nearer was being passed on the side toward it;
        holding the nearer's edge turned the aircraft into the farther (a contact at 14.5 s)."""
        st = self.state
        if st.side is None:
            return None
        dn, de = st.obstacle_north_m - own.north_m, st.obstacle_east_m - own.east_m
        sight = math.atan2(de, dn)
        un, ue = math.cos(sight), math.sin(sight)
        reach_m = 2.0 * self._turn_radius_m(own.airspeed_mps)
        gate = self._threat_range_m(own)
        fresh = self._fresh(tracks, own.time_s)

        def offset(t: TrackedObstacle) -> tuple[float, float]:
            n, e = track_centre_ne(own, t)
            return n - st.obstacle_north_m, e - st.obstacle_east_m

        # The held post is the track nearest its remembered centre; a neighbour may stand
        # closer to it than the 3 R + 10 m that tells the held post elsewhere (084: 16 m).
        held = min(fresh, key=lambda t: math.hypot(*offset(t)), default=None)
        for t in sorted(fresh, key=lambda t: t.range_m):
            rn, re = offset(t)
            if (t is held or math.hypot(rn, re) < t.radius_m + st.obstacle_radius_m
                    or t.tangent_range_m > gate):
                continue
            along, across = rn * un + re * ue, rn * -ue + re * un
            # Passed on its LEFT, the post is on the aircraft's right: the way is left of it.
            on_held_side = across < 0.0 if st.side is PassSide.LEFT else across > 0.0
            if (on_held_side and abs(along) <= reach_m
                    and abs(across) - t.radius_m - st.obstacle_radius_m < self.gains["pair_gap_m"]):
                into = self._way_into(own, t, own.course_rad, self.gains["clearance_m"])
                if into is not None:
                    return t, into[0]
        return None

    def _side_clear_of_neighbours(self, own: OwnState, threat: TrackedObstacle | None,
                                  tracks: list[TrackedObstacle], way_rad: float
                                  ) -> tuple[PassSide | None, list[tuple[float, float]]]:
        """The side to pass `threat` on so as not to turn toward a neighbour: another fresh
        track standing before, beside or beyond it, within two turn radii at the roll limit
        along the way it is passed (where a turn cannot be reversed in time), and closer to
        it across that way than `pair_gap_m` between the surfaces (too narrow to fly
        between). The aircraft goes round both on the side away from the neighbour: that
        side and the neighbours' centres (remembered with it at take-command,
        `_remembered_side`). None when there is no such neighbour, or there are neighbours on
        both sides (a pair's law decides).

        `way_rad` is the course flown past the threat (`_primary`): the mission leg it
        stands on, or the course on the predicted turn where the turn comes nearest it. The
        course predicted to that point is a chord of the turn, and across a chord posts in
        line along the way look staggered (two_obstacles seed-2 run 057: three posts in
        line on a turn, the second taken for a neighbour 15 m right of the first, which was
        then passed across its front on the left). A neighbour behind the threat's own disc
        (across the way by no more than its radius) is cleared on either side, and chooses
        none.

        Sweep run 025 (single_obstacles): two posts 15 m apart across the course and 30 m
        along it; the nearer was passed on the side of the smaller turn, toward the other,
        which then lay on the nose inside the turn radius and was passed at 1.2 m. Seed-3
        run 019 (two_obstacles): the farther of two posts, on the leg, was passed on the side
        of a nearer one 21 m across, threading between them."""
        if threat is None:
            return None, []
        reach_m = 2.0 * self._turn_radius_m(own.airspeed_mps)
        threat_along = _along_m(own, way_rad, threat)
        threat_across = _across_m(own, way_rad, threat)
        sides: set[PassSide] = set()
        neighbours: list[tuple[float, float]] = []
        for t in self._fresh(tracks, own.time_s):
            if t.track_id == threat.track_id:
                continue
            along = _along_m(own, way_rad, t) - threat_along
            across = _across_m(own, way_rad, t) - threat_across
            if not -reach_m <= along <= reach_m or abs(across) <= threat.radius_m:
                continue
            if abs(across) - t.radius_m - threat.radius_m >= self.gains["pair_gap_m"]:
                continue
            # A neighbour to the left (across < 0) is cleared by passing right of both.
            sides.add(PassSide.RIGHT if across < 0.0 else PassSide.LEFT)
            neighbours.append(track_centre_ne(own, t))
        return (sides.pop(), neighbours) if len(sides) == 1 else (None, [])

    def _remembered_side(self, own: OwnState, threat: TrackedObstacle | None) -> PassSide | None:
        """The side an obstacle handed back less than `_SIDE_MEMORY_S` ago was passed on, or
        the side chosen less than `_NEIGHBOUR_MEMORY_S` ago to clear it as a neighbour, if
        `threat` is that obstacle (its centre within 3 R + 10 m of where it was).

        Two_obstacles seed-4 run 075: the first of two posts 17 m apart across was passed on
        the side away from the second; taken on afresh at the hand-back, dead ahead at 57 m,
        the second was passed on the other side, across its front, and hit."""
        if threat is None:
            return None
        remembered = [] if self._released is None else [(self._released, _SIDE_MEMORY_S)]
        remembered += [(entry, _NEIGHBOUR_MEMORY_S) for entry in self._neighbour_sides]
        threat_n, threat_e = track_centre_ne(own, threat)
        for (time_s, north_m, east_m, side), memory_s in remembered:
            if (own.time_s - time_s <= memory_s
                    and math.hypot(threat_n - north_m, threat_e - east_m)
                    < _same_post_m(threat.radius_m)):
                return side
        return None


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

    def _pair_tracks(self, own: OwnState, tracks: list[TrackedObstacle]
                     ) -> tuple[TrackedObstacle, TrackedObstacle] | None:
        # A pair held is judged along the course latched at its take-command; a new one
        # along the course flown now. A course latched by a single post's pass is stale for
        # the next two (two_obstacles seed-4 run 046: 30 deg off the track, it showed posts
        # 15 m apart across the track as a 47 m opening, and the law turned into the far one).
        course = self._course(own) if self._memory is not None else own.course_rad
        gate = self._threat_range_m(own)
        live = tracks if self._memory is not None else self._fresh(tracks, own.time_s)
        near = [t for t in live if t.range_m <= gate]
        left = [t for t in near if wrap_pi(own.yaw_rad + t.bearing_rad - course) < 0.0]
        right = [t for t in near if wrap_pi(own.yaw_rad + t.bearing_rad - course) >= 0.0]
        if not left or not right:
            return None
        a, b = left[0], right[0]
        # The opening the aircraft flies through is the one across its course, not the
        # distance between the posts: staggered along the course, two posts 22 m apart
        # leave 12 m between them on the diagonal and none across it (sweep run 034: three
        # posts nearly in line, the pair threaded at an acute angle, a contact; run 002,
        # 15.6 m at an acute angle, 1.63 m).
        gap = abs(_across_m(own, course, a) - _across_m(own, course, b)) - a.radius_m - b.radius_m
        if gap < self.gains["pair_gap_m"]:
            return None
        return a, b

    def _past(self, own: OwnState) -> bool:
        """Beyond both remembered posts (plus their radius and 5 m) along the latched course."""
        if self._memory is None:
            return False
        c = self._course(own)
        un, ue = math.cos(c), math.sin(c)
        radius = self.gains["obstacle_radius_m"]
        ahead = max((n - own.north_m) * un + (e - own.east_m) * ue for n, e in self._memory)
        return ahead < -(radius + 5.0)

    def _law(self, own: OwnState, left: EdgeEstimate, right: EdgeEstimate, note: str
             ) -> tuple[AttitudeSetpoint, str]:
        cmd = two_obstacle_command(left, right, self.gains.two)
        self.last_two_command = cmd
        reason = f"between two obstacles{note}" + (" (3.22 clamp active)" if cmd.acos_clamped
                                                   else "")
        return AttitudeSetpoint(cmd.roll_rad, 0.0, own.time_s), reason

    def _remembered_edges(self, own: OwnState) -> tuple[EdgeEstimate, EdgeEstimate] | None:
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

    def _decide(self, own: OwnState, tracks: list[TrackedObstacle]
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
            self._memory = (track_centre_ne(own, pair[0]), track_centre_ne(own, pair[1]))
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


def _same_post_m(radius_m: float) -> float:
    """How near (m) two estimates of a post's centre are taken for the same post: 3 R + 10 m,
    the one rule of the held post's track, the released side, and the unseen memory."""
    return 3.0 * radius_m + 10.0


def _course_runs_into(own: OwnState, north_m: float, east_m: float, reach_m: float,
                      course_rad: float | None = None) -> bool:
    """A point (north_m, east_m) ahead along `course_rad` (default: the ground course),
    within reach_m of the ray from the aircraft."""
    dn, de = north_m - own.north_m, east_m - own.east_m
    course = own.course_rad if course_rad is None else course_rad
    un, ue = math.cos(course), math.sin(course)
    return dn * un + de * ue > 0.0 and abs(dn * ue - de * un) < reach_m


def _along_m(own: OwnState, course_rad: float, t: TrackedObstacle) -> float:
    """The track's centre along `course_rad` from the aircraft (m, positive ahead)."""
    return t.range_m * math.cos(wrap_pi(own.yaw_rad + t.bearing_rad - course_rad))


def _across_m(own: OwnState, course_rad: float, t: TrackedObstacle) -> float:
    """The track's centre across `course_rad` from the aircraft (m, positive right)."""
    return t.range_m * math.sin(wrap_pi(own.yaw_rad + t.bearing_rad - course_rad))
