""""scanning" (seed 2.2, Theorem 2.2.1; gcs.behaviours.laser_avoidance): scanning paths with
orbit and escape, and the detection guarantee with its vertical assumption."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from gcs.behaviours.interface import DistanceObservation
from gcs.behaviours.laser_mission import (
    WIND_SIZING_GAINS,
    LaserMissionBehaviour,
    Pose2,
    checked_gains,
    distance_to_polyline_m,
    wind_sizing,
)
from gcs.config_schema import GcsConfig
from gcs.link import MissionItemInt
from guidance.laser_reactive import (
    LocatedReturn,
    ReturnStatus,
)
from guidance.obstacle_map import PriorMap
from guidance.scanning_paths import (
    ScanArc,
    ScanBounds,
    ScanCircle,
    ScanningPath,
    ScanSpec,
    VerticalClearance,
    circle_clearance_m,
    free_escape_headings,
    guaranteed_radius_m,
    scan_bounds,
    scanning_path,
    tops_in_band,
)
from guidance.wind_turns import WindTurnSizing, loiter_bulge_m, upwind_loiter_centre_ne
from vision.frames import FloatArray, wrap_pi

_TWO_PI = 2.0 * math.pi
_SCANNING_GAINS = {"turn_radius_m": 30.0, "max_deviation_deg": 50.0, "circles_ahead": 2.0,
                   "laser_range_m": 150.0, "require_detection_guarantee": 1.0,
                   "threat_clearance_m": 12.0, "arc_step_deg": 15.0, "escape_length_m": 0.0,
                   "max_gap_deg": 12.0, "collision_radius_m": 1.5, "altitude_error_m": 1.0,
                   "beam_pitch_deg": 1.0, "roof_margin_m": 1.0, "return_depth_m": 20.0,
                   **WIND_SIZING_GAINS}
# Spacing of the points that stand for the solid behind a return (return_depth_m).
_DEPTH_STEP_M = 4.0
_MAX_DEPTH_POINTS = 8192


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
                 vertical: VerticalClearance | None = None,
                 return_depth_m: float = _SCANNING_GAINS["return_depth_m"],
                 sizing: WindTurnSizing | None = None) -> None:
        super().__init__()
        self.sizing = sizing if sizing is not None else WindTurnSizing(
            spec.turn_radius_m, math.radians(WIND_SIZING_GAINS["roll_limit_deg"]),
            WIND_SIZING_GAINS["wind_radius_margin"])
        self.design_spec = spec
        self.resizes = 0
        if not (math.isfinite(return_depth_m) and return_depth_m >= 0.0):
            raise ValueError(f"scanning: return_depth_m must be >= 0, got {return_depth_m!r}")
        self.return_depth_m = return_depth_m
        self._behind: list[tuple[float, float]] = []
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
        self._arc_step_rad = math.radians(arc_step_deg)
        self.step_m = spec.turn_radius_m * self._arc_step_rad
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
        self._orbit_centre: FloatArray = np.zeros(2)
        self._orbit_bulge_m = 0.0
        self._orbit_headings: list[float] = []
        self._orbit_ranges: list[float] = []
        self._orbit_swept = 0.0
        self._orbit_last_heading = 0.0
        self.escapes = 0
        self.orbits = 0
        self._no_free_orbit_reported = False

    @property
    def reason(self) -> str:
        """Why the path flown now was chosen ('' before the first path)."""
        return self._reason

    @classmethod
    def from_config(cls, config: GcsConfig) -> ScanningBehaviour:
        """From [gcs] gains turn_radius_m, max_deviation_deg, circles_ahead, laser_range_m,
        require_detection_guarantee (1: refuse a design outside Theorem 2.2.1's bounds),
        threat_clearance_m, arc_step_deg (threat-check sampling), escape_length_m,
        max_gap_deg (largest heading gap an orbit sweep may leave), and the vertical
        assumption's collision_radius_m, altitude_error_m, beam_pitch_deg, roof_margin_m
        (`VerticalClearance`), return_depth_m (how far behind each return along the beam the
        obstacle is taken to be solid: `_depth_points`), roll_limit_deg and
        wind_radius_margin (the radius sized for the wind: `wind_sizing`, `_resize`)."""
        if config.steps:
            raise ValueError("behaviour 'scanning' takes no steps")
        g = checked_gains(config.gains, _SCANNING_GAINS, cls.name)
        n = g["circles_ahead"]
        if n != int(n):
            raise ValueError(f"scanning: circles_ahead must be an integer, got {n}")
        spec = ScanSpec(g["turn_radius_m"], math.radians(g["max_deviation_deg"]), int(n),
                        g["laser_range_m"], require_detection_guarantee=bool(
                            g["require_detection_guarantee"]))
        vertical = VerticalClearance(g["collision_radius_m"], g["altitude_error_m"],
                                     math.radians(g["beam_pitch_deg"]), g["roof_margin_m"])
        return cls(spec, g["threat_clearance_m"], g["arc_step_deg"], g["escape_length_m"],
                   g["max_gap_deg"], vertical, g["return_depth_m"], wind_sizing(g, cls.name))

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
        depth = np.empty((0, 2))
        if located is not None and located.status is ReturnStatus.ACCEPTED \
                and located.point_ned is not None:
            depth = self._depth_points(pose, located.point_ned)
            self._behind.extend((float(n), float(e)) for n, e in depth)
            del self._behind[:-_MAX_DEPTH_POINTS]
        if self.state == "join":
            self._join(pose)
        elif self.state == "follow":
            self._advance(pose)
            if located is not None and located.status is ReturnStatus.ACCEPTED \
                    and located.point_ned is not None and self._threat(pose, located, depth):
                self._start_orbit(pose, located)
            elif any(0 <= c - self._arc_index <= 1 for c in self._corners):
                self._start_orbit(pose, None)
            elif not self._next_circle_free():
                self._start_orbit(pose, None, "the next circle is not a free escape")
        elif self.state == "orbit":
            self._orbit_step(obs, pose)
        elif self.state == "escape":
            self._escape_step(pose)

    def _resize(self, radius_m: float) -> None:
        """Fly circles of `radius_m` (the wind's flyable radius, `planning_radius_m`), but no
        larger than Theorem 2.2.1 allows with the configured n and the range flown
        (`guaranteed_radius_m`): the guarantee is what the behaviour is for, and circles of
        60 m (8 m/s) in a city of 50 m streets flew into buildings on the bench (city_laser
        runs 0009, 0011, with n reduced and no guarantee). A wind beyond that envelope is
        reported; the arcs' spacing and the threat sampling follow R."""
        design = self.design_spec
        # Just inside the bound, so that rounding does not break it.
        cap = (1.0 - 1e-9) * guaranteed_radius_m(design.max_deviation_rad,
                                                 design.circles_ahead, self._laser_range_m)
        radius = max(design.turn_radius_m, min(radius_m, cap))
        self.spec = dataclasses.replace(design, turn_radius_m=radius)
        self.bounds = scan_bounds(radius, self.spec.max_deviation_rad,
                                  self.spec.circles_ahead, self._laser_range_m)
        self.step_m = radius * self._arc_step_rad
        self._update_guarantee()
        self.resizes += 1
        self.event("turn_radius_for_wind",
                   f"R {radius:.1f} m for {self.wind.speed_mps or 0.0:.1f} m/s of wind "
                   f"(flyable {radius_m:.1f} m, Theorem 2.2.1 allows {cap:.1f} m)")
        if radius_m > cap:
            self.event("wind_beyond_scanning_envelope",
                       f"circles of {radius:.1f} m are flown wider than planned downwind")

    def _resize_for_wind(self) -> bool:
        """Resize (`_resize`) when the wind's radius differs materially from the one flown
        (`WindTurnSizing.changed`); True when it did. Only at the join, before any circle is
        flown: re-laying the path in flight put the aircraft on circles nobody had scanned
        (the invariant that the circle flown is a scanned escape went, and bench runs
        city_laser 0002, 0006, 0010 failed that way), and an escape leaves along the orbit
        circle, whose radius is the one it was flown with.
        """
        assert self.sizing is not None
        radius = self.planning_radius_m()
        if not self.sizing.changed(self.spec.turn_radius_m, radius):
            return False
        self._resize(radius)
        return True

    def _join(self, pose: Pose2) -> None:
        """Upload the path from the first arc starting at least R ahead of the aircraft,
        sized for the wind measured by then (`_resize_for_wind`)."""
        if self._resize_for_wind():
            self._set_path(self.original_ne, "scanning path of the mission, sized for the wind")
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

    def _depth_points(self, pose: Pose2, point_ned: tuple[float, float, float]) -> FloatArray:
        """Points every 4 m from the return to `return_depth_m` behind it along the beam's
        horizontal direction. A single beam sees the near face only: the obstacle is solid
        behind it (as the rrt behaviour's pop-ups are), so a path that passes a face's points
        by the threat clearance can still cross the unseen body behind them."""
        p = np.array(point_ned[:2])
        beam = p - pose.ne
        norm = float(np.hypot(*beam))
        if self.return_depth_m <= 0.0 or norm < 1e-6:
            return np.empty((0, 2))
        steps = np.arange(1, math.ceil(self.return_depth_m / _DEPTH_STEP_M) + 1) * _DEPTH_STEP_M
        steps = np.minimum(steps, self.return_depth_m)
        out: FloatArray = p + steps[:, None] * (beam / norm)
        return out

    def _obstacle_points(self) -> FloatArray:
        """Every return so far and the solid taken behind each (`_depth_points`)."""
        pts = self.memory.points_ne() if self.memory is not None else np.empty((0, 2))
        if not self._behind:
            return pts
        out: FloatArray = np.vstack([pts, np.array(self._behind)])
        return out

    def _threat(self, pose: Pose2, located: LocatedReturn, depth: FloatArray) -> bool:
        """Does the return, or the solid behind it, lie within the threat clearance of the
        path still to fly?"""
        assert located.point_ned is not None
        p = np.vstack([np.array(located.point_ned[:2])[None, :], depth])
        return bool(np.min(distance_to_polyline_m(p, self._remaining_path(pose)))
                    < self.threat_clearance_m + self._stray_m())

    def _stray_m(self) -> float:
        """How far beyond the circles the aircraft is flown in the wind measured: the
        loiter's downwind bulge (`loiter_bulge_m`; 0 inside the envelope). An arc whose
        course passes downwind is blown out as far as the orbit, so beyond the envelope a
        return threatens the path, and a circle is no free escape, only that much farther
        from it."""
        wind, airspeed = self.wind.speed_mps, self.wind.airspeed_mps
        if wind is None or airspeed is None or self.sizing is None:
            return 0.0
        return loiter_bulge_m(airspeed, wind, self.sizing.roll_limit_rad,
                              self.spec.turn_radius_m)

    def _circle_free(self, circle: ScanCircle) -> bool:
        """Is the whole circle at least threat_clearance_m from every return so far?

        Seed 2.2.1: the circles are the escape routes, scanned completely before they are
        flown; an orbit flies all 360 deg of one, not just the arc of the path, so a return
        inside a circle but far from its arc (a building the unflown 260 deg cut) makes it
        no escape at all."""
        if self.memory is None:
            return True
        # The orbit about the circle strays half its bulge beyond it (`_loiter_centre`).
        return circle_clearance_m(circle, self.spec.turn_radius_m, self._obstacle_points()) \
            >= self.threat_clearance_m + 0.5 * self._stray_m()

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
            pts = self._obstacle_points()
            choices = on or [int(np.argmin(errors))]
            clear = [circle_clearance_m(near[i].circle, self.spec.turn_radius_m, pts)
                     for i in choices]
            circle = near[choices[int(np.argmax(clear))]].circle
            self.event("orbit_not_free", f"no free circle to orbit: the best clears the "
                                         f"returns by {max(clear):.1f} m")
        self._no_free_orbit_reported = False
        self._orbit = circle
        self._orbit_centre, self._orbit_bulge_m = self._loiter_centre(circle)
        self._orbit_headings, self._orbit_ranges = [], []
        self._orbit_swept = 0.0
        self._orbit_last_heading = pose.yaw_rad
        self.orbits += 1
        if located is None or located.point_ned is None:
            self.event("corner_scan" if why.startswith("orbit-scan") else "circle_blocked", why)
        else:
            self.event("detection", f"return at ({located.point_ned[0]:.0f}, "
                                    f"{located.point_ned[1]:.0f}) m near the path ahead")
        centre = self._orbit_centre
        self.queue_items([self.loiter_item(float(centre[0]), float(centre[1]),
                                           self.original_alt_m[-1],
                                           circle.direction * self.spec.turn_radius_m)],
                         "orbit the current scanning circle")
        self.state = "orbit"

    def _loiter_centre(self, circle: ScanCircle) -> tuple[FloatArray, float]:
        """Where to centre the orbit of `circle`, and the downwind bulge of its loop.

        Beyond the wind its radius holds (`loiter_bulge_m` > 0), the loiter is blown D
        downwind of the scanned circle, onto ground no circle of the path covers (city_laser
        0057: 19 m in 7 m/s, onto a building 17 m outside the circle). Centred D / 2 upwind
        (`upwind_loiter_centre_ne`), its loop strays at most about D / 2 from the circle on
        either side. Theorem 2.2.1 covers the circle only: the orbit keeps no guarantee
        there, and the event says so. The circle's own centre inside that wind."""
        bulge = self._stray_m()
        wind, airspeed, speed = self.wind.wind, self.wind.airspeed_mps, self.wind.speed_mps
        if bulge <= 0.0 or wind is None or airspeed is None or speed is None:
            return circle.centre, 0.0
        assert self.sizing is not None
        radius = self.spec.turn_radius_m
        centre = np.array(upwind_loiter_centre_ne((circle.north_m, circle.east_m), wind,
                                                  airspeed, self.sizing.roll_limit_rad,
                                                  radius))
        self.event("orbit_beyond_envelope",
                   f"{speed:.1f} m/s of wind blows the {radius:.1f} m orbit {bulge:.1f} m "
                   f"downwind: centred {0.5 * bulge:.1f} m upwind; no guarantee off the "
                   f"circle")
        return centre, bulge

    def _orbit_step(self, obs: DistanceObservation, pose: Pose2) -> None:
        assert self._orbit is not None
        circle = self._orbit
        radial = float(np.hypot(*(pose.ne - self._orbit_centre)))
        if abs(radial - self.spec.turn_radius_m) > \
                0.3 * self.spec.turn_radius_m + self._orbit_bulge_m:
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
                "turn_radius_m": self.spec.turn_radius_m, "wind_resizes": self.resizes,
                "scan_escapes": self.escapes, "scan_state": self.state}
