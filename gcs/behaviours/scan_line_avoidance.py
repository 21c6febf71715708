"""The scan-line avoidance behaviours: ``avoid_2d`` (seed Algorithm 1 on the level scan line
of the tracked obstacles) and ``avoid_3d`` (Algorithm 2 over scan lines at several
elevations, with an overhead deck ranged by parallax); see `gcs.behaviours.avoidance`."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from gcs.behaviours.obstacle_tracks import (
    OverheadSolution,
    ParallaxRanger,
    TrackedObstacle,
    ray_circle_depth_m,
)
from gcs.behaviours.vision_avoidance import OwnState, VisionAvoidance
from gcs.config_schema import GcsConfig
from guidance.decision_2d import DecisionMode, ScanLine, decide_2d
from guidance.decision_3d import Decision3DConfig, decide_3d, pitch_rate_radps
from guidance.messages import AttitudeSetpoint
from vision.camera import CameraSpec
from vision.frames import wrap_pi
from vision.geodesy import ned_from_geodetic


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

    def __init__(self, config: GcsConfig) -> None:
        super().__init__(config)
        self._last_time_s: float | None = None
        self.ranger = ParallaxRanger()
        self._axis: tuple[float, float] | None = None
        self._own_now: OwnState | None = None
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
        if solution is not None:
            self.deck = solution
        if self.deck is None:
            return None
        along = own.north_m * self._axis[0] + own.east_m * self._axis[1]
        return self.deck.along_m - along

    def _lines(self, own: OwnState, fresh: list[TrackedObstacle]) -> list[ScanLine]:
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


