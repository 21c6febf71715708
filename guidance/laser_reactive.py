"""Laser-rangefinder reactive planner: waypoints around pop-up obstacles (seed 2.1.2-2.1.3).

A single-beam laser along body x returns ranges; each return, with the aircraft pose at that
instant, is a point in the world kept in memory (`locate_return`, `ObstacleMemory`). On every
plan the six steps of 2.1.2 run:

1. psi_d, the desired approach heading to the current waypoint path (the straight-line vector
   field of the seed's ref [38]: psi_d = chi_q - chi_inf (2/pi) atan(k e_y));
2. drop points behind the aircraft or farther than z_l + 2R (`prune_points`);
3. around each point an isosceles triangle with bisector along psi_d: apex z_l before the
   point, base through the point with corners z_w either side (`build_triangles`);
4. drop triangle sides that meet another triangle (`surviving_sides`). The seed drops sides
   that cross; a side that starts inside another triangle leaves it through that triangle's
   base without crossing a side, and it passes the other point closer than z_w, so it is
   dropped too (the seed's rule is the special case of a crossing);
5. the tracking point r of each side (`tracking_point`, Fig 2.3), with erratum 2.1/2.3: the line
   passes through the waypoint w2 (not the aircraft u) and R^2 stands under the root. Case one:
   the turn circle cuts the line at a point where the turn heads along the line, r is that
   point. Case two: turn until parallel, then the along-path distance of that turn plus 2R past
   the projection: a 90 deg turn towards the line and a 90 deg turn onto it advance exactly 2R;
6. keep sides whose r comes before the side's end (the base corner level of the obstacle) and
   take the one with the smallest |r - u| (`plan_reactive`).

The plan is the waypoint path r -> corner -> resume point on the original path z_l past the
farthest kept point -> w2, so the aircraft rejoins its original path after the obstacle.
Theorem 2.1.1 (z_l >= 3R makes the generated path trackable) is enforced by `ReactiveConfig`.

Frames: NED horizontal plane, points (north_m, east_m), heading from north, clockwise.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from enum import Enum

import numpy as np

from guidance.messages import require_finite, require_positive
from vision.frames import FloatArray, rotation_ned_from_body, wrap_pi

_TWO_PI = 2.0 * math.pi
# A range this close to the sensor's maximum is the sensor's "no return" value (DISTANCE_SENSOR
# reports max_distance when nothing is hit).
_MAX_RANGE_TOLERANCE_M = 0.01
# A beam direction whose norm is farther than this from 1 is refused.
_UNIT_TOLERANCE = 1e-6
# Orientation tests below this (m^2) count as touching, not crossing.
_CROSS_EPS = 1e-9


@dataclass(frozen=True)
class LaserSensorSpec:
    """Laser limits: max range (no return at or beyond it), minimum valid range, and the
    aircraft's own radius (a return inside it is the airframe or noise, not an obstacle).

    `ground_down_m`, when given, is the ground's NED down; points within `ground_margin_m` of
    it are ground returns (seed 2.1.5), not obstacles.
    """

    max_range_m: float
    min_range_m: float = 0.2
    aircraft_radius_m: float = 0.6
    ground_down_m: float | None = None
    ground_margin_m: float = 2.0

    def __post_init__(self) -> None:
        require_positive("max_range_m", self.max_range_m)
        require_finite("min_range_m", self.min_range_m)
        require_finite("aircraft_radius_m", self.aircraft_radius_m)
        if self.min_range_m < 0.0 or self.aircraft_radius_m < 0.0:
            raise ValueError("min_range_m and aircraft_radius_m must be >= 0")
        if max(self.min_range_m, self.aircraft_radius_m) >= self.max_range_m:
            raise ValueError("max_range_m must exceed min_range_m and aircraft_radius_m")
        if self.ground_down_m is not None:
            require_finite("ground_down_m", self.ground_down_m)
        require_finite("ground_margin_m", self.ground_margin_m)


@dataclass(frozen=True)
class LaserReturn:
    """One laser sample: range along the beam, the aircraft pose (NED, radians) at that time,
    and the beam's unit direction in the body frame (body x for a fixed forward laser; a
    gimbal's pointing otherwise)."""

    range_m: float
    north_m: float
    east_m: float
    down_m: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    beam_body: tuple[float, float, float] = (1.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        for name in ("range_m", "north_m", "east_m", "down_m", "roll_rad", "pitch_rad",
                     "yaw_rad"):
            require_finite(f"LaserReturn.{name}", getattr(self, name))
        b = self.beam_body
        if len(b) != 3 or not all(math.isfinite(v) for v in b) or \
                abs(math.sqrt(b[0] ** 2 + b[1] ** 2 + b[2] ** 2) - 1.0) > _UNIT_TOLERANCE:
            raise ValueError(f"LaserReturn.beam_body must be a finite unit vector, got {b!r}")


class ReturnStatus(Enum):
    """What a laser return turned out to be."""

    ACCEPTED = "obstacle point"
    NO_RETURN = "no return: range at or beyond the sensor's maximum"
    TOO_CLOSE = "range inside the aircraft or below the sensor's minimum range"
    GROUND = "ground return"


@dataclass(frozen=True)
class LocatedReturn:
    """A classified return: the world point (NED) when ACCEPTED, else None, and why."""

    status: ReturnStatus
    point_ned: tuple[float, float, float] | None

    @property
    def message(self) -> str:
        """Human-readable reason, for logs."""
        return self.status.value


def locate_return(ret: LaserReturn, sensor: LaserSensorSpec) -> LocatedReturn:
    """The detected point u + range * R(roll, pitch, yaw) b in NED (b the beam in the body
    frame, body x for a fixed laser), or why the return is not an obstacle."""
    if ret.range_m >= sensor.max_range_m - _MAX_RANGE_TOLERANCE_M:
        return LocatedReturn(ReturnStatus.NO_RETURN, None)
    if ret.range_m <= max(sensor.min_range_m, sensor.aircraft_radius_m):
        return LocatedReturn(ReturnStatus.TOO_CLOSE, None)
    beam = rotation_ned_from_body(ret.roll_rad, ret.pitch_rad, ret.yaw_rad) @ np.array(
        ret.beam_body)
    p = np.array([ret.north_m, ret.east_m, ret.down_m]) + ret.range_m * beam
    if (sensor.ground_down_m is not None
            and p[2] >= sensor.ground_down_m - sensor.ground_margin_m):
        return LocatedReturn(ReturnStatus.GROUND, None)
    return LocatedReturn(ReturnStatus.ACCEPTED, (float(p[0]), float(p[1]), float(p[2])))


class ObstacleMemory:
    """The stored obstacle points of 2.1.2 (the seed assumes memory for laser data).

    Keeps at most `capacity` points, oldest dropped first. `add` never raises on a return that
    is merely not an obstacle: it reports the status, so a sensor loop keeps running.
    """

    def __init__(self, sensor: LaserSensorSpec, capacity: int = 512) -> None:
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity!r}")
        self.sensor = sensor
        self._points: deque[tuple[float, float, float]] = deque(maxlen=capacity)

    def add(self, ret: LaserReturn) -> LocatedReturn:
        """Locate a return and keep its point if it is an obstacle point."""
        located = locate_return(ret, self.sensor)
        if located.point_ned is not None:
            self._points.append(located.point_ned)
        return located

    def points_ne(self) -> FloatArray:
        """(K, 2) stored points, north and east."""
        if not self._points:
            return np.empty((0, 2))
        out: FloatArray = np.array(self._points, dtype=np.float64)[:, :2]
        return out

    def __len__(self) -> int:
        return len(self._points)


@dataclass(frozen=True)
class ReactiveConfig:
    """Planner parameters: turn radius R, triangle height z_l and half-width z_w (seed 2.1.2),
    and the path-following vector field (chi_inf, k) that defines psi_d.

    Theorem 2.1.1: z_l >= 3R, otherwise the worst case (a 180 deg turn then a 90 deg turn,
    up to 3R of travel) may not reach the generated path before the obstacle.
    """

    turn_radius_m: float
    z_l_m: float
    z_w_m: float
    approach_angle_rad: float = math.radians(60.0)
    path_gain_per_m: float = 0.02

    def __post_init__(self) -> None:
        require_positive("turn_radius_m", self.turn_radius_m)
        require_positive("z_l_m", self.z_l_m)
        require_positive("z_w_m", self.z_w_m)
        require_positive("path_gain_per_m", self.path_gain_per_m)
        if not 0.0 < self.approach_angle_rad <= 0.5 * math.pi:
            raise ValueError(f"approach_angle_rad must lie in (0, pi/2], "
                             f"got {self.approach_angle_rad!r}")
        if self.z_l_m < 3.0 * self.turn_radius_m:
            raise ValueError(f"z_l_m = {self.z_l_m} < 3 * turn_radius_m = "
                             f"{3.0 * self.turn_radius_m}: Theorem 2.1.1 needs z_l >= 3R")

    @property
    def prune_range_m(self) -> float:
        """Points farther than z_l + 2R are dropped (step 2)."""
        return self.z_l_m + 2.0 * self.turn_radius_m


def _vec2(name: str, v: FloatArray | tuple[float, float]) -> FloatArray:
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    if a.shape != (2,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be a finite (north, east) pair, got {v!r}")
    return a


def _points2(points_ne: FloatArray) -> FloatArray:
    pts = np.asarray(points_ne, dtype=np.float64)
    if pts.size == 0:
        return np.empty((0, 2))
    pts = np.atleast_2d(pts)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"points_ne must be (K, 2), got {np.shape(points_ne)}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("points_ne must be finite")
    return pts


def _heading_unit(h: float) -> FloatArray:
    return np.array([math.cos(h), math.sin(h)])


def _right_unit(h: float) -> FloatArray:
    return np.array([-math.sin(h), math.cos(h)])


def desired_heading(position_ne: FloatArray, w1_ne: FloatArray, w2_ne: FloatArray,
                    config: ReactiveConfig) -> float:
    """psi_d: chi_q - chi_inf (2/pi) atan(k e_y), e_y the signed cross-track error (right +)."""
    u, w1, w2 = _vec2("position_ne", position_ne), _vec2("w1_ne", w1_ne), _vec2("w2_ne", w2_ne)
    q = w2 - w1
    if float(np.hypot(*q)) <= 1e-9:
        raise ValueError("w1_ne and w2_ne coincide: the waypoint path has no direction")
    chi_q = math.atan2(float(q[1]), float(q[0]))
    e_y = float((u - w1) @ _right_unit(chi_q))
    return wrap_pi(chi_q - config.approach_angle_rad * (2.0 / math.pi)
                   * math.atan(config.path_gain_per_m * e_y))


def prune_points(points_ne: FloatArray, position_ne: FloatArray, heading_rad: float,
                 config: ReactiveConfig) -> FloatArray:
    """Step 2: the points ahead of the aircraft (positive along its heading) within z_l + 2R."""
    pts = _points2(points_ne)
    u = _vec2("position_ne", position_ne)
    require_finite("heading_rad", heading_rad)
    rel = pts - u
    ahead = rel @ _heading_unit(heading_rad) > 0.0
    near = np.hypot(rel[:, 0], rel[:, 1]) <= config.prune_range_m
    out: FloatArray = pts[ahead & near]
    return out


@dataclass(frozen=True)
class Triangles:
    """K avoidance triangles: apex z_l before each point along psi_d, corners z_w either side."""

    points_ne: FloatArray
    apex_ne: FloatArray
    left_ne: FloatArray
    right_ne: FloatArray

    @property
    def vertices(self) -> FloatArray:
        """(K, 3, 2) vertices apex, right corner, left corner."""
        out: FloatArray = np.stack([self.apex_ne, self.right_ne, self.left_ne], axis=1)
        return out


def build_triangles(points_ne: FloatArray, psi_d_rad: float, config: ReactiveConfig
                    ) -> Triangles:
    """Step 3: one isosceles triangle per point, bisector along psi_d (seed Fig 2.2)."""
    pts = _points2(points_ne)
    require_finite("psi_d_rad", psi_d_rad)
    d, r = _heading_unit(psi_d_rad), _right_unit(psi_d_rad)
    return Triangles(pts, pts - config.z_l_m * d, pts - config.z_w_m * r,
                     pts + config.z_w_m * r)


@dataclass(frozen=True)
class CandidateSide:
    """A surviving triangle side as a waypoint path from the apex to a base corner.

    `side` is -1 for the left side (passing left of the point) and +1 for the right.
    """

    triangle_index: int
    side: int
    start_ne: tuple[float, float]
    end_ne: tuple[float, float]


def _orient(a: FloatArray, b: FloatArray, c: FloatArray) -> FloatArray:
    """Signed area (b - a) x (c - a) over broadcast arrays of points (..., 2)."""
    out: FloatArray = ((b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1])
                       - (b[..., 1] - a[..., 1]) * (c[..., 0] - a[..., 0]))
    return out


def _segments_meet_triangles(seg_a: FloatArray, seg_b: FloatArray, tri: FloatArray
                             ) -> FloatArray:
    """(S, T) bool: does segment s cross an edge of triangle t or start/end strictly inside?"""
    a = seg_a[:, None, :]
    b = seg_b[:, None, :]
    hit = np.zeros((seg_a.shape[0], tri.shape[0]), dtype=bool)
    for i in range(3):
        p = tri[None, :, i, :]
        q = tri[None, :, (i + 1) % 3, :]
        d1, d2 = _orient(a, b, p), _orient(a, b, q)
        d3, d4 = _orient(p, q, a), _orient(p, q, b)
        hit |= ((d1 * d2 < -_CROSS_EPS) & (d3 * d4 < -_CROSS_EPS))
    # Strictly on the same side of all three edges is strictly inside, whatever the winding.
    for end in (a, b):
        signs = np.stack([_orient(tri[None, :, i, :], tri[None, :, (i + 1) % 3, :], end)
                          for i in range(3)], axis=-1)
        hit |= np.all(signs > _CROSS_EPS, axis=-1) | np.all(signs < -_CROSS_EPS, axis=-1)
    return hit


def surviving_sides(triangles: Triangles) -> tuple[CandidateSide, ...]:
    """Step 4: the triangle sides that meet no other triangle (seed Fig 2.1(e))."""
    k = triangles.apex_ne.shape[0]
    if k == 0:
        return ()
    starts = np.concatenate([triangles.apex_ne, triangles.apex_ne])
    ends = np.concatenate([triangles.left_ne, triangles.right_ne])
    owner = np.concatenate([np.arange(k), np.arange(k)])
    hit = _segments_meet_triangles(starts, ends, triangles.vertices)
    hit[np.arange(2 * k), owner] = False
    keep = ~np.any(hit, axis=1)
    out = []
    for i in np.flatnonzero(keep):
        out.append(CandidateSide(int(owner[i]), -1 if i < k else 1,
                                 (float(starts[i, 0]), float(starts[i, 1])),
                                 (float(ends[i, 0]), float(ends[i, 1]))))
    return tuple(out)


def line_circle_intersection_x_eq_2_3(slope: float, w2x: float, w2y: float,
                                      turn_radius_m: float) -> tuple[float, ...]:
    """x of the intersections of y = m (x - w2x) + w2y with x^2 + y^2 = R^2 (eq 2.1-2.3).

    Erratum: the line goes through the waypoint w2 (the text writes the aircraft position u)
    and R^2, not R, stands under the root:
    x = (m^2 w2x - m w2y +/- sqrt(R^2 (1 + m^2) - (m w2x - w2y)^2)) / (1 + m^2).
    Coordinates are relative to the turn-circle centre, in any right-handed planar frame.
    Returns () when the root is imaginary (case two), else the roots, larger first.
    """
    for name, v in (("slope", slope), ("w2x", w2x), ("w2y", w2y)):
        require_finite(name, v)
    require_positive("turn_radius_m", turn_radius_m)
    m = slope
    disc = turn_radius_m ** 2 * (1.0 + m * m) - (m * w2x - w2y) ** 2
    if disc < 0.0:
        return ()
    root = math.sqrt(disc)
    base = m * m * w2x - m * w2y
    return tuple(sorted({(base + root) / (1.0 + m * m), (base - root) / (1.0 + m * m)},
                        reverse=True))


class TrackingCase(Enum):
    """Which estimate of Fig 2.3 gave the tracking point."""

    INTERSECT = 1
    PROJECT = 2


@dataclass(frozen=True)
class TrackingEstimate:
    """Where the aircraft is estimated to start tracking a line (r), the case, the turn
    direction (+1 right, -1 left), and the cost |r - u|."""

    point_ne: tuple[float, float]
    case: TrackingCase
    turn_direction: int
    cost_m: float


def tracking_point(position_ne: FloatArray, heading_rad: float, line_start_ne: FloatArray,
                   line_end_ne: FloatArray, turn_radius_m: float) -> TrackingEstimate:
    """Step 5: the tracking point r of the line w1 -> w2 for an aircraft at u on heading chi.

    The turn is towards the side of w2 (the seed's sign of v x (w2 - u)); its circle of radius
    R is centred R to that side. Case one when the circle meets the line at a point where the
    turn heads along the line (positive component along w2 - w1), r the first such point in the
    turn; otherwise case two: r = projection of the end of the turn to parallel, plus 2R.
    """
    u = _vec2("position_ne", position_ne)
    w1, w2 = _vec2("line_start_ne", line_start_ne), _vec2("line_end_ne", line_end_ne)
    require_finite("heading_rad", heading_rad)
    require_positive("turn_radius_m", turn_radius_m)
    r_turn = turn_radius_m
    seg = w2 - w1
    length = float(np.hypot(*seg))
    if length <= 1e-9:
        raise ValueError("line_start_ne and line_end_ne coincide")
    dl = seg / length
    v = _heading_unit(heading_rad)
    to_w2 = w2 - u
    s = 1 if v[0] * to_w2[1] - v[1] * to_w2[0] >= 0.0 else -1
    c = u + s * r_turn * _right_unit(heading_rad)
    # Line w2 + t dl against the circle |p - c| = R (eq 2.1-2.3 in parametric form).
    p0 = w2 - c
    b = float(p0 @ dl)
    disc = b * b - (float(p0 @ p0) - r_turn * r_turn)
    best: tuple[float, FloatArray] | None = None
    if disc >= 0.0:
        for t in (-b + math.sqrt(disc), -b - math.sqrt(disc)):
            p = w2 + t * dl
            rel = p - c
            vel = s * np.array([-rel[1], rel[0]]) / r_turn
            if float(vel @ dl) < 0.0:
                continue
            b0 = math.atan2(float(u[1] - c[1]), float(u[0] - c[0]))
            b1 = math.atan2(float(rel[1]), float(rel[0]))
            sweep = (s * (b1 - b0)) % _TWO_PI
            if best is None or sweep < best[0]:
                best = (sweep, p)
    if best is not None:
        r_pt, case = best[1], TrackingCase.INTERSECT
    else:
        chi_l = math.atan2(float(dl[1]), float(dl[0]))
        end = c + s * r_turn * np.array([math.sin(chi_l), -math.cos(chi_l)])
        proj = w1 + float((end - w1) @ dl) * dl
        r_pt, case = proj + 2.0 * r_turn * dl, TrackingCase.PROJECT
    return TrackingEstimate((float(r_pt[0]), float(r_pt[1])), case, s,
                            float(np.hypot(*(r_pt - u))))


@dataclass(frozen=True)
class ReactivePlan:
    """The chosen avoidance: side, tracking estimate, psi_d, and the waypoints to fly."""

    side: CandidateSide
    estimate: TrackingEstimate
    psi_d_rad: float
    waypoints_ne: tuple[tuple[float, float], ...]


def plan_reactive(
    position_ne: FloatArray,
    heading_rad: float,
    w1_ne: FloatArray,
    w2_ne: FloatArray,
    points_ne: FloatArray,
    config: ReactiveConfig,
) -> ReactivePlan | None:
    """Steps 1-6 of 2.1.2: the cheapest trackable side around the detected points, or None.

    None means no point is ahead within z_l + 2R (nothing to avoid) or no side survives with
    its tracking point before its end (the caller keeps its path and defers to another tier).
    """
    u = _vec2("position_ne", position_ne)
    w1, w2 = _vec2("w1_ne", w1_ne), _vec2("w2_ne", w2_ne)
    psi_d = desired_heading(u, w1, w2, config)
    kept = prune_points(points_ne, u, heading_rad, config)
    if kept.shape[0] == 0:
        return None
    tri = build_triangles(kept, psi_d, config)
    best: tuple[CandidateSide, TrackingEstimate] | None = None
    for side in surviving_sides(tri):
        start, end = np.array(side.start_ne), np.array(side.end_ne)
        est = tracking_point(u, heading_rad, start, end, config.turn_radius_m)
        along = float((np.array(est.point_ne) - start) @ (end - start)) / float(
            (end - start) @ (end - start))
        if along > 1.0:
            continue
        if best is None or est.cost_m < best[1].cost_m:
            best = (side, est)
    if best is None:
        return None
    side, est = best
    q = w2 - w1
    dq = q / float(np.hypot(*q))
    far = float(np.max((kept - w1) @ dq)) + config.z_l_m
    waypoints: list[tuple[float, float]] = [est.point_ne, side.end_ne]
    if far < float(q @ dq):
        resume = w1 + far * dq
        waypoints.append((float(resume[0]), float(resume[1])))
    waypoints.append((float(w2[0]), float(w2[1])))
    return ReactivePlan(side, est, psi_d, tuple(waypoints))
