"""The scan-line avoidance behaviours: ``avoid_2d`` (seed Algorithm 1 on the level scan line
of the tracked obstacles) and ``avoid_3d`` (Algorithm 2 over scan lines at several
elevations, with an overhead deck ranged by parallax); see `gcs.behaviours.avoidance`."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from gcs.behaviours.obstacle_tracks import (
    OverheadSolution,
    ParallaxRanger,
    TrackedObstacle,
    TrackerConfig,
    ray_circle_depth_m,
)
from gcs.behaviours.vision_avoidance import OwnState, VisionAvoidance
from gcs.config_schema import GcsConfig
from gcs.safety_floor import SafetyConfig
from guidance.decision_2d import DecisionMode, ScanLine, decide_2d
from guidance.decision_3d import (
    Decision3DConfig,
    course_hold_roll_rad,
    decide_3d,
    descent_distance_m,
    dive_airspeed_mps,
    floor_flight_path_rad,
    pitch_rate_radps,
)
from guidance.messages import AttitudeSetpoint
from vision.camera import CameraSpec
from vision.frames import wrap_pi
from vision.geodesy import ned_from_geodetic

FLOOR_MARGIN_M = 1.0
"""Height kept above the daemon's altitude floor by a dive (gusts, the pitch loop's error)."""
FLOOR_LAG_S = 2.0
"""Added to the floor's look-ahead in the descent law's time constant: the flight path
follows the commanded one late (about 1 s behind, and it overshoots the pull-out), and the
floor predicts from the sink actually flown; with 1 s the floor tripped at 26 m/s in a
moderate gust (overpass run 001)."""
DECK_MIN_PARALLAX_RAD = 0.01
"""A deck solution is flown on only once its bottom edge's elevation has changed this much
over the ranger's window (about 5 px of the 640 px, 60 deg camera): with less, (X, H) is
known only along the line tan(e) (X - s) = H - h and the fit lands anywhere on it (an early
solve of sweep run 000 put the deck 25 m ahead at the aircraft's height, and it dove)."""
FLIGHT_PATH_GAIN = 1.0
"""Pitch setpoint per radian of flight-path error in the dive under a deck."""
DECK_REACT_S = 1.5
"""Margin over the descent itself of the range a dive can still begin at: the pitch loop's
response."""
DIVE_REACT_S = 2.5
"""Margin over the expected descent of the range a dive begins at: the pitch loop's response
and the flight path's lag behind the command in the floor law's tail."""
DIVE_DEEPER_M = 1.0
"""Depth of the dive's target under that level: the altitude loop closes on the level at a
finite rate instead of slowing to nothing on it (`_dive_target_m`)."""
FP_KI_PER_S = 0.5
"""Integral gain on the flight-path error in the dive (`_fly_under`)."""
FP_BAND_RAD = math.radians(8.0)
"""Flight-path errors larger than this are not integrated: the dive's first pitch-over (the
flight path 13 deg behind the command) would wind the integral up."""
FP_I_LIMIT_RAD = math.radians(3.0)
"""Bound of the integral's pitch-down (it never pitches up: see `_fly_under`)."""
FLOOR_GUARD_M = 2.0
"""Height over the daemon's floor under which the floor's own prediction from the sink flown,
h + L V sin(gamma), levels the dive's command (`_fly_under`)."""
DIVE_COURSE_GAIN_PER_S = 0.5
"""Course-error decay rate of the dive under a deck (`course_hold_roll_rad`)."""
DIVE_ROLL_LIMIT_RAD = math.radians(15.0)
"""Bank allowed in the dive under a deck: enough to hold a course, little lift lost."""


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

    def _hold(self, own: OwnState, setpoint: AttitudeSetpoint | None, reason: str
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

    def _decide(self, own: OwnState, tracks: list[TrackedObstacle]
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

    def tracker_config(self) -> TrackerConfig:
        """The gains' tracker, but a deck cut at the top or bottom by the border of a banked
        image is not a post, and no patch's bottom is taken for a foot on the ground (a
        deck's underside is not one: `TrackerConfig.foot_range`)."""
        return dataclasses.replace(self.gains.tracker, cut_wide_is_post=False,
                                   foot_range=False)

    def __init__(self, config: GcsConfig) -> None:
        super().__init__(config)
        self._last_time_s: float | None = None
        self.ranger = ParallaxRanger()
        self._axis: tuple[float, float] | None = None
        self._own_now: OwnState | None = None
        self.deck: OverheadSolution | None = None
        self._gamma_cmd: float | None = None
        self._committed = False
        self._fp_integral = 0.0
        defaults = SafetyConfig()
        self.floor_m = defaults.min_altitude_m
        self.floor_lookahead_s = defaults.lookahead_s

    def safety_floor(self, min_altitude_m: float, lookahead_s: float) -> None:
        """The daemon's altitude floor (gcs.safety_floor: [safety] min_altitude_m,
        lookahead_s): the dive under a deck stays inside it (`floor_flight_path_rad`), since
        a trip hands the aircraft back to a mission that climbs into the deck."""
        self.floor_m = min_altitude_m
        self.floor_lookahead_s = lookahead_s

    def _floor_gamma(self, own: OwnState) -> float:
        """The steepest flight path the floor allows now (`floor_flight_path_rad`)."""
        return floor_flight_path_rad(own.altitude_m, self.floor_m + FLOOR_MARGIN_M,
                                     self.floor_lookahead_s + FLOOR_LAG_S, own.airspeed_mps)

    def _fly_under(self, own: OwnState, dt_s: float) -> tuple[AttitudeSetpoint | None, str]:
        """The dive under the deck: to its target (`_dive_target_m`) on altitude feedback
        (both ways: the pull-out of the dive leaves the aircraft climbing), no steeper than
        the dive limit and the floor's law (`floor_flight_path_rad`), levelled when the
        floor's prediction from the sink flown nears the floor, until a hold_s flight past
        its near face."""
        assert self.deck is not None
        self._committed = True
        target_m = self._dive_target_m()
        self._gamma_cmd = min(max(0.08 * (target_m - own.altitude_m),
                                  -self.gains.pitch.max_dive_rad, self._floor_gamma(own)), 0.05)
        # The floor law bounds the sink commanded; the floor trips on the sink flown. A gust
        # in the tail flew 5.3 deg at 27.7 m/s, 19.8 m up, for a 2 deg command: the floor
        # handed back and the mission climbed into the deck's bottom (sweep run 021, the
        # dive begun earlier). Its own prediction levels the command, and drops the
        # integral's pitch-down, before it trips.
        predicted_m = own.altitude_m + self.floor_lookahead_s * own.airspeed_mps * math.sin(
            own.flight_path_rad)
        if predicted_m < self.floor_m + FLOOR_GUARD_M:
            self._gamma_cmd = max(self._gamma_cmd, 0.0)
            self._fp_integral = max(self._fp_integral, 0.0)
        # The trim alpha alone leaves the flight path to the airframe: after the dive the
        # extra speed flew it 6 deg above the command for 3 s (overpass run 000), so the
        # flight-path error is fed back too (the trim alpha's low-pass: see _trim_alpha).
        # In the floor law's tail, 4-5 m/s faster than before the dive (GUIDED's energy
        # hold), the aircraft flew 2-4 deg above the command for seconds (sweep runs 050,
        # 016) under the proportional feedback alone: the error is integrated too, but only
        # while small (not the pitch-over) and only into a pitch-down, dropped as soon as the
        # flight path is below the command. The integral of session 6, both ways, wound up
        # nose-up in the dive's overshoot and climbed toward the deck as it unwound (runs 006,
        # 017, 019); unwound at its own rate, a pitch-down wound up in a gust flew the
        # aircraft under the command after it until the floor tripped 20 m up and the mission
        # climbed into the deck's bottom (runs 090, 061: 0.63 and 0.76 m).
        error = self._gamma_cmd - own.flight_path_rad
        if error > 0.0:
            self._fp_integral = 0.0
        elif error >= -FP_BAND_RAD:
            bound = FP_I_LIMIT_RAD / FP_KI_PER_S
            self._fp_integral = min(max(self._fp_integral + error * dt_s, -bound), 0.0)
        pitch = self._gamma_cmd + self._trim_alpha(own) + FLIGHT_PATH_GAIN * error \
            + FP_KI_PER_S * self._fp_integral
        # The course of the deck's axis (the leg, or the waypoint ahead), not wings level:
        # committed while still turning onto the leg, wings level kept the turn's course,
        # and the aircraft drifted 35 m off the leg under the deck, past its unseen pillar
        # at 1.9 m (overpass run 002).
        roll = 0.0 if self._axis is None else course_hold_roll_rad(
            own.course_rad, math.atan2(self._axis[1], self._axis[0]), own.airspeed_mps,
            DIVE_COURSE_GAIN_PER_S, DIVE_ROLL_LIMIT_RAD)
        return self._hold(own, AttitudeSetpoint(roll, min(max(pitch, -1.2), 1.2), own.time_s),
                          "committed under the overhead obstacle: holding the flight path")

    def _trim_alpha(self, own: OwnState) -> float:
        """The angle of attack added to a commanded flight path to make a pitch setpoint:
        the 1 s low-pass of pitch - flight path (`_track_alpha`). The instantaneous one made
        the setpoint pitch + (gamma_cmd - gamma), an integrator of the flight-path error at
        the control rate behind the pitch loop's and the flight path's lags: the sweep's
        dives swung the pitch setpoint between -19 and +22 deg and the altitude by +-4 m
        under the deck (runs 000 and 001 of the overpass variants)."""
        if self._alpha_rad is None:
            return own.pitch_rad - own.flight_path_rad
        return self._alpha_rad

    def _deck_engage_m(self, own: OwnState) -> float:
        """Range at which the deck must block the path: the distance the descent is expected
        to need (`_descent_needed_m` with expected=True); 0 without a deck or when no
        descent is due."""
        needed = self._descent_needed_m(own, expected=True)
        return 0.0 if needed in (0.0, math.inf) else needed

    def _descent_needed_m(self, own: OwnState, expected: bool = False) -> float:
        """Distance the floor-limited descent (`descent_distance_m`) needs from here, plus a
        reaction time of flight (inf: the target is under the floor; 0: no descent due).

        expected=False, whether a dive can still make it: in still air at the present
        airspeed, to 0.5 m above vertical_margin_m under the deck's bottom, plus
        DECK_REACT_S. expected=True, where the dive must begin: to that level itself, over
        the ground at the dive's speed (`dive_airspeed_mps` at the pass height plus the wind
        along the deck's axis), plus DIVE_REACT_S. A dive is begun on the
        second and given up only on the first: with the deck too tall to climb over, a dive
        begun late still passes lower than none."""
        if self.deck is None:
            return 0.0
        level = self.deck.bottom_m - self.gains["vertical_margin_m"]
        target = level if expected else level + 0.5
        floor = self.floor_m + FLOOR_MARGIN_M
        if target >= own.altitude_m:
            return 0.0
        speed, react = own.airspeed_mps, DECK_REACT_S
        if expected:
            speed = max(dive_airspeed_mps(own.airspeed_mps, own.altitude_m, target)
                        + self._wind_along_mps(own), 0.5 * own.airspeed_mps)
            react = DIVE_REACT_S
        return descent_distance_m(own.altitude_m, target, floor,
                                  self.floor_lookahead_s + FLOOR_LAG_S, own.airspeed_mps,
                                  self.gains.pitch.max_dive_rad, speed) + react * speed

    def _dive_target_m(self) -> float:
        """The dive's altitude target: DIVE_DEEPER_M under the level vertical_margin_m below
        the deck's bottom, but no lower than 0.5 m over the floor law's asymptote (the
        exponential reaches that in finite time) and never above that level."""
        assert self.deck is not None
        level = self.deck.bottom_m - self.gains["vertical_margin_m"]
        return min(level, max(level - DIVE_DEEPER_M, self.floor_m + FLOOR_MARGIN_M + 0.5))

    def _wind_along_mps(self, own: OwnState) -> float:
        """The wind along the deck's axis: the GPS ground velocity along it less the air
        velocity's (airspeed along the heading); 0 without either."""
        if own.ground_velocity_ne_mps is None or self._axis is None:
            return 0.0
        vn, ve = own.ground_velocity_ne_mps
        ground = vn * self._axis[0] + ve * self._axis[1]
        air = own.airspeed_mps * (math.cos(own.yaw_rad) * self._axis[0]
                                  + math.sin(own.yaw_rad) * self._axis[1])
        return ground - air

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
            self._axis = self._deck_axis(self._own_now)
        pos = frame.position
        north, east, _ = ned_from_geodetic(self._origin, pos.lat_rad, pos.lon_rad, 0.0)
        along = north * self._axis[0] + east * self._axis[1]
        self.ranger.add(ob.capture_time_s, along, pos.relative_alt_m, ob.bottom_elevation_rad,
                        None if ob.top_clipped else ob.top_elevation_rad)
        return True

    def _deck_axis(self, own: OwnState) -> tuple[float, float]:
        """The along-course axis of the deck's ranging: the mission leg the aircraft is on
        (where it will fly under the deck, even while still turning onto it), else its
        course. The ranger takes the axis as the edge's normal: a course 30 deg off the leg
        at first sight (the sweep's approach angles) would shorten every range by 13 %."""
        best: tuple[float, tuple[float, float]] | None = None
        for n0, e0, n1, e1 in self._mission_legs():
            length = math.hypot(n1 - n0, e1 - e0)
            un, ue = (n1 - n0) / length, (e1 - e0) / length
            along = (own.north_m - n0) * un + (own.east_m - e0) * ue
            lateral = abs((own.north_m - n0) * ue - (own.east_m - e0) * un)
            if 0.0 <= along <= length and (best is None or lateral < best[0]):
                best = (lateral, (un, ue))
        if best is not None:
            return best[1]
        if self._origin is not None:
            # A one-waypoint mission has no leg: the waypoint the course points nearest to.
            ahead: tuple[float, float] | None = None
            for lat, lon in self._mission_geo:
                n, e, _ = ned_from_geodetic(self._origin, lat, lon, 0.0)
                dn, de = float(n) - own.north_m, float(e) - own.east_m
                off = abs(wrap_pi(math.atan2(de, dn) - own.course_rad))
                if math.hypot(dn, de) > 50.0 and off < math.pi / 2 and (
                        ahead is None or off < ahead[0]):
                    ahead = (off, math.atan2(de, dn))
            if ahead is not None:
                return math.cos(ahead[1]), math.sin(ahead[1])
        return math.cos(own.course_rad), math.sin(own.course_rad)

    def _reset_law(self) -> None:
        super()._reset_law()
        self._gamma_cmd = None
        self._committed = False
        self._fp_integral = 0.0

    def _deck_range_m(self, own: OwnState) -> float | None:
        last = self.ranger.last_time_s
        stale = last is None or own.time_s - last > 2.0 * self.gains["hold_s"]
        # Committed under the deck, its edge may leave the view (or stop changing) close in:
        # the last solution still says where the deck is, and forgetting it would hand the
        # aircraft back to a mission that climbs into it.
        if self._axis is None or (stale and not (self._committed and self.deck is not None)):
            self.deck = None
            return None
        solution = self.ranger.solve()
        along = own.north_m * self._axis[0] + own.east_m * self._axis[1]
        if solution is not None and (self.deck is not None
                                     or self.ranger.bottom_elevation_span_rad()
                                     >= DECK_MIN_PARALLAX_RAD):
            self.deck = solution
        if self.deck is None:
            return None
        return self.deck.along_m - along

    def _lines(self, own: OwnState, fresh: list[TrackedObstacle]) -> list[ScanLine]:
        lines = [self._line(fresh, math.radians(e), own.altitude_m) for e in self.elevations_deg]
        deck_range = self._deck_range_m(own)
        if deck_range is None or self.deck is None or deck_range <= 0.0:
            return lines
        margin = self.gains["vertical_margin_m"]
        # A line under the deck the floor-limited descent cannot reach the height under it
        # by the deck's face on is as blocked as the deck itself: too far to turn (it spans
        # the view), Algorithm 2 then climbs over it instead.
        # (The descent itself, without DECK_REACT_S: the path is blocked from the range the
        # descent plus DECK_REACT_S needs, and the same figure here refused every dive line at
        # the moment the deck came to block it: overpass runs 002 and 003 hit its face.)
        under_reachable = (self._descent_needed_m(own) - DECK_REACT_S * own.airspeed_mps
                           <= deck_range)
        out = []
        for line in lines:
            up = own.altitude_m + deck_range * math.tan(line.elevation_rad)
            if (self.deck.bottom_m - margin <= up <= self.deck.top_m + margin
                    or (up < self.deck.bottom_m - margin and not under_reachable)):
                depth = np.minimum(line.depths_m, deck_range)
                line = ScanLine(line.bearings_rad, depth, line.elevation_rad)
            out.append(line)
        return out

    def _decide(self, own: OwnState, tracks: list[TrackedObstacle]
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
            # bottom within 3 s no climb clears its top either.
            return self._fly_under(own, dt)
        if (self._committed and self.deck is not None and deck_range is not None
                and deck_range > 0.0 and own.altitude_m < self.deck.top_m
                and math.isfinite(self._descent_needed_m(own))):
            # Committed to the dive and its target still above the floor: keep diving.
            # Algorithm 2 run again mid-dive finds the line under the deck "unreachable"
            # when the floor law's approach, slower near the floor, needs a few metres more
            # than the range left, and the climb from half-way down clears no top either:
            # overpass run 016 turned away at 40 deg bank, lost the deck, and flew back
            # into its face with the mission.
            return self._fly_under(own, dt)
        plane = self.gains.plane
        engage = self._deck_engage_m(own)
        if engage > plane.safe_distance_m:
            # At a higher airspeed, or lower floor room, the descent under the deck needs
            # more than safe_distance_m: the deck blocks the path from that far.
            plane = dataclasses.replace(plane, safe_distance_m=engage)
        config = Decision3DConfig(plane=plane, pitch=self.gains.pitch)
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
        if (self.deck is not None and deck_range is not None and deck_range > 0.0
                and decision.line_elevation_rad is not None and own.altitude_m
                + deck_range * math.tan(decision.line_elevation_rad) < self.deck.bottom_m):
            # Algorithm 2 chose to pass under the deck: fly the descent to its target now.
            # Eq 3.26 steers onto the ray of a scan line 2.5 deg apart from the next, not
            # to an altitude: its dives pulled up halfway as the chosen line changed and
            # reached the height under the deck only past its face (overpass run 000).
            return self._fly_under(own, dt)
        # Eq 3.26 is a pitch *rate*: integrate it into a commanded flight-path angle that
        # persists between ticks (integrating from the measured angle each tick would
        # leave the command within rate x dt of the aircraft and never get there).
        if self._gamma_cmd is None:
            self._gamma_cmd = own.flight_path_rad
        rate = pitch_rate_radps(decision.gap.midpoint_range_m, decision.eta_theta_rad,
                                own.airspeed_mps, self.gains.pitch)
        limits = self.gains.pitch
        self._gamma_cmd = min(max(self._gamma_cmd + rate * dt, -limits.max_dive_rad,
                                  self._floor_gamma(own)), limits.max_climb_rad)
        alpha = self._trim_alpha(own)
        pitch = min(max(self._gamma_cmd + alpha, -1.2), 1.2)
        return self._hold(own, AttitudeSetpoint(sp.roll_rad, pitch, own.time_s),
                          "flying the cheapest gap")



