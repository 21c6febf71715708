"""Guaranteed-detection circular scanning paths around a waypoint path (seed 2.2).

A fixed forward laser only sees along the flight path, so the aircraft weaves: it flies arcs of
circles of radius R laid alternately right and left of the waypoint path, each circle touching
the next at one point on the path where the heading is psi_d +/- psi_m (seed Fig 2.8-2.9).
Consecutive centres are 2R apart (the circles touch), so they sit R cos(psi_m) either side of
the path and 2R sin(psi_m) apart along it; a centre n circles ahead is 2nR sin(psi_m) ahead.
A right-hand circle is flown clockwise (a right turn, heading increasing) and a left-hand one
anticlockwise, each over an arc of 2 psi_m: the heading never leaves psi_d +/- psi_m.

Theorem 2.2.1 (checked by `scan_bounds`): if psi_m > atan(1/sqrt(n)) and the laser range
L >= sqrt(c^2 + 2Rc) with c = 2R sqrt(n^2 sin^2 psi_m + cos^2 psi_m), a circle n circles ahead
is completely scanned while the circle before it is flown, so each circle is a proven
obstacle-free escape. The angle bound holds as printed for odd n only; see `scan_bounds`.

Theorem 2.2.2 (corners): the transition circle b of the new leg touches the last circle a of the
old leg that has not passed the corner. In a's frame (a at the origin, u along the old path, v
towards it, the corner at (x, R cos psi_m), the new leg at angle theta) b's centre lies on
b_y = b_x tan(theta) + q (2.28) with q of 2.19, and |b| = 2R. Erratum 2.17/2.28: the distance
is sqrt((b_x tan theta + q)^2 + b_x^2) and the quadratic (tan^2 theta + 1) b_x^2
+ 2 q tan(theta) b_x + (q^2 - 4R^2) = 0 (the printed linear coefficient 2(tan theta + q) is
wrong). Expanding 2.19, q = -x tan(theta) + R cos(psi_m) + R cos(psi_m) / cos(theta): b's
centre line is the new path offset by R cos(psi_m) to b's side, as the construction demands.
`transition_circle_seed` evaluates the seed's form; the path generator solves the same
circle-line intersection in world coordinates, which has no singularity at theta = 90 deg.

Escapes on a detection (end of 2.2.2): back-track on the circle being flown (`backtrack_escape`)
or fly it through 360 deg while the laser sweeps every heading and leave along the free
direction nearest the desired one (`orbit_scan_arc`, `choose_escape_heading`, `escape_path`).

Frames: NED horizontal plane, heading from north, clockwise positive.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from guidance.dubins import poses_on_segments
from guidance.messages import require_finite, require_positive
from vision.frames import FloatArray, wrap_pi

_TWO_PI = 2.0 * math.pi
_SWEEP_SNAP = 1e-9
# A corner transition tries the seed's circle a, the next one, then this many before a.
_TRANSITION_CANDIDATES = 3


@dataclass(frozen=True)
class ScanBounds:
    """The two sufficient conditions of Theorem 2.2.1 and whether the given design meets them."""

    min_deviation_rad: float
    min_laser_range_m: float
    deviation_ok: bool
    range_ok: bool

    @property
    def ok(self) -> bool:
        """Both bounds hold."""
        return self.deviation_ok and self.range_ok

    @property
    def failures(self) -> tuple[str, ...]:
        """One message per failed bound, naming it and the value it needs."""
        out = []
        if not self.deviation_ok:
            out.append(
                f"max_deviation_rad must exceed {self.min_deviation_rad:.4f} rad (Theorem 2.2.1 "
                f"angle bound atan(1/sqrt(n)), n rounded down to odd)"
            )
        if not self.range_ok:
            out.append(
                f"laser_range_m must be >= sqrt(c^2 + 2Rc) = {self.min_laser_range_m:.2f} m "
                f"(Theorem 2.2.1 range bound)"
            )
        return tuple(out)


def scan_bounds(
    turn_radius_m: float, max_deviation_rad: float, circles_ahead: int, laser_range_m: float
) -> ScanBounds:
    """Evaluate Theorem 2.2.1: psi_m > atan(1/sqrt(n)) and L >= sqrt(c^2 + 2Rc) (eq 2.10-2.16).

    Correction for even n: the proof's triangle def puts the circle n ahead on the other side
    of the path (lateral offset 2R cos psi_m), which holds only for odd n. For even n the circle
    lies on the aircraft's own side and ray casting shows the seed's angle bound is not enough
    (n = 2, psi_m = 40 deg > atan(1/sqrt 2) = 35.3 deg scans only 73 % of the circle); the
    bound that holds is that of n - 1, so the angle bound here is atan(1/sqrt(n_odd)) with
    n_odd = n for odd n and n - 1 for even n. The range bound is the seed's, and ray casting
    shows it tight: 5 % less range leaves part of the circle unscanned.
    """
    require_positive("turn_radius_m", turn_radius_m)
    require_finite("max_deviation_rad", max_deviation_rad)
    require_positive("laser_range_m", laser_range_m)
    if isinstance(circles_ahead, bool) or not isinstance(circles_ahead, int) or circles_ahead < 1:
        raise ValueError(f"circles_ahead must be an integer >= 1, got {circles_ahead!r}")
    n, psi, r = circles_ahead, max_deviation_rad, turn_radius_m
    min_dev = math.atan(1.0 / math.sqrt(n if n % 2 == 1 else n - 1))
    c = 2.0 * r * math.sqrt(n * n * math.sin(psi) ** 2 + math.cos(psi) ** 2)
    min_range = math.sqrt(c * c + 2.0 * r * c)
    return ScanBounds(min_dev, min_range, psi > min_dev, laser_range_m >= min_range)


def guaranteed_radius_m(max_deviation_rad: float, circles_ahead: int,
                        laser_range_m: float) -> float:
    """The largest R for which Theorem 2.2.1's range bound (`scan_bounds`) holds: with
    c = 2Rk, k = sqrt(n^2 sin^2 psi_m + cos^2 psi_m), L^2 >= c^2 + 2Rc = 4R^2 k (k + 1), so
    R <= L / (2 sqrt(k (k + 1)))."""
    k = math.sqrt(circles_ahead ** 2 * math.sin(max_deviation_rad) ** 2
                  + math.cos(max_deviation_rad) ** 2)
    return laser_range_m / (2.0 * math.sqrt(k * (k + 1.0)))


@dataclass(frozen=True)
class ScanSpec:
    """Design of a scanning path: radius R, deviation psi_m, lookahead n circles, laser range L.

    Construction fails with a ValueError naming each Theorem 2.2.1 bound that does not hold.
    `require_detection_guarantee=False` skips that check (for studying designs outside the
    theorem, e.g. to show what a too-short laser misses); a flown path must keep it True.
    """

    turn_radius_m: float
    max_deviation_rad: float
    circles_ahead: int
    laser_range_m: float
    require_detection_guarantee: bool = True

    def __post_init__(self) -> None:
        if not 0.0 < self.max_deviation_rad <= 0.5 * math.pi:
            raise ValueError(
                f"max_deviation_rad must lie in (0, pi/2], got {self.max_deviation_rad!r}"
            )
        bounds = scan_bounds(
            self.turn_radius_m, self.max_deviation_rad, self.circles_ahead, self.laser_range_m
        )
        if self.require_detection_guarantee and not bounds.ok:
            raise ValueError("scanning path cannot guarantee detection: "
                             + "; ".join(bounds.failures))

    @property
    def centre_spacing_m(self) -> float:
        """Along-path distance between consecutive circle centres, 2R sin(psi_m)."""
        return 2.0 * self.turn_radius_m * math.sin(self.max_deviation_rad)

    @property
    def cross_offset_m(self) -> float:
        """Distance of every regular circle centre from the waypoint path, R cos(psi_m)."""
        return self.turn_radius_m * math.cos(self.max_deviation_rad)


@dataclass(frozen=True)
class ScanCircle:
    """One circle of the path: centre, and direction +1 (right turn, clockwise) or -1 (left)."""

    north_m: float
    east_m: float
    direction: int

    def __post_init__(self) -> None:
        require_finite("ScanCircle.north_m", self.north_m)
        require_finite("ScanCircle.east_m", self.east_m)
        if self.direction not in (1, -1):
            raise ValueError(f"ScanCircle.direction must be +1 or -1, got {self.direction!r}")

    @property
    def centre(self) -> FloatArray:
        """Centre as a float array [north_m, east_m]."""
        return np.array([self.north_m, self.east_m], dtype=np.float64)


@dataclass(frozen=True)
class ScanArc:
    """The part of a circle flown: from `start_ne`, sweeping `sweep_rad` >= 0 in its direction."""

    circle: ScanCircle
    start_ne: tuple[float, float]
    sweep_rad: float
    radius_m: float

    def __post_init__(self) -> None:
        require_positive("ScanArc.radius_m", self.radius_m)
        require_finite("ScanArc.sweep_rad", self.sweep_rad)
        if not 0.0 <= self.sweep_rad <= _TWO_PI + _SWEEP_SNAP:
            raise ValueError(f"ScanArc.sweep_rad must lie in [0, 2 pi], got {self.sweep_rad!r}")

    @property
    def start_heading_rad(self) -> float:
        """Heading at the start: the bearing from the centre plus direction * 90 deg."""
        bearing = math.atan2(self.start_ne[1] - self.circle.east_m,
                             self.start_ne[0] - self.circle.north_m)
        return wrap_pi(bearing + self.circle.direction * 0.5 * math.pi)

    @property
    def length_m(self) -> float:
        """Arc length flown on this circle."""
        return self.sweep_rad * self.radius_m

    @property
    def end_ne(self) -> tuple[float, float]:
        """Where the arc ends."""
        bearing = math.atan2(self.start_ne[1] - self.circle.east_m,
                             self.start_ne[0] - self.circle.north_m)
        b = bearing + self.circle.direction * self.sweep_rad
        return (self.circle.north_m + self.radius_m * math.cos(b),
                self.circle.east_m + self.radius_m * math.sin(b))


@dataclass(frozen=True)
class ScanningPath:
    """A flyable sequence of arcs; `poses_at_distances` samples it (vectorised)."""

    spec: ScanSpec
    arcs: tuple[ScanArc, ...]
    _starts: FloatArray = field(init=False, repr=False, compare=False)
    _curvature: FloatArray = field(init=False, repr=False, compare=False)
    _cum: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.arcs:
            raise ValueError("a ScanningPath needs at least one arc")
        starts = np.array([[a.start_ne[0], a.start_ne[1], a.start_heading_rad] for a in self.arcs])
        curvature = np.array([a.circle.direction / a.radius_m for a in self.arcs])
        lengths = np.array([a.length_m for a in self.arcs])
        object.__setattr__(self, "_starts", starts)
        object.__setattr__(self, "_curvature", curvature)
        object.__setattr__(self, "_cum", np.concatenate([[0.0], np.cumsum(lengths)]))

    @property
    def circles(self) -> tuple[ScanCircle, ...]:
        """The circles in flight order."""
        return tuple(a.circle for a in self.arcs)

    @property
    def length_m(self) -> float:
        """Total flown length."""
        return float(self._cum[-1])

    @property
    def arc_start_distances_m(self) -> FloatArray:
        """Distance along the path at which each arc starts."""
        out: FloatArray = self._cum[:-1].copy()
        return out

    def poses_at_distances(self, distances_m: FloatArray) -> FloatArray:
        """(N, 3) poses [north, east, heading] at arc lengths along the path (clipped to it)."""
        return poses_on_segments(self._starts, self._curvature, self._cum,
                                 np.asarray(distances_m, dtype=np.float64))


def _unit(heading_rad: float) -> tuple[FloatArray, FloatArray]:
    """Unit vectors along the heading and to its right, in (north, east)."""
    d = np.array([math.cos(heading_rad), math.sin(heading_rad)])
    right = np.array([-math.sin(heading_rad), math.cos(heading_rad)])
    return d, right


def _sweep(circle: ScanCircle, start: FloatArray, end: FloatArray) -> float:
    """Angle swept from `start` to `end` flying the circle in its direction, in [0, 2 pi)."""
    b0 = math.atan2(start[1] - circle.east_m, start[0] - circle.north_m)
    b1 = math.atan2(end[1] - circle.east_m, end[0] - circle.north_m)
    s = (circle.direction * (b1 - b0)) % _TWO_PI
    return 0.0 if s > _TWO_PI - _SWEEP_SNAP else s


def _next_circle(circle: ScanCircle, heading_rad: float, spec: ScanSpec) -> ScanCircle:
    """The following circle of the pattern along `heading_rad`: 2R sin ahead, other side."""
    d, right = _unit(heading_rad)
    c = (circle.centre + spec.centre_spacing_m * d
         - 2.0 * circle.direction * spec.cross_offset_m * right)
    return ScanCircle(float(c[0]), float(c[1]), -circle.direction)


def _tangent_point(a: ScanCircle, b: ScanCircle) -> FloatArray:
    out: FloatArray = 0.5 * (a.centre + b.centre)
    return out


def leg_start_circle(start_ne: FloatArray, heading_rad: float, spec: ScanSpec,
                     direction: int) -> ScanCircle:
    """First circle of a leg entered at `start_ne` on the path with heading psi_d - dir psi_m."""
    d, right = _unit(heading_rad)
    c = (np.asarray(start_ne, dtype=np.float64)
         + 0.5 * spec.centre_spacing_m * d + direction * spec.cross_offset_m * right)
    return ScanCircle(float(c[0]), float(c[1]), direction)


def transition_circle_seed(
    x_m: float, theta_rad: float, turn_radius_m: float, max_deviation_rad: float
) -> tuple[tuple[float, float], ...]:
    """Centres (b_x, b_y) of the transition circle in circle a's frame (Thm 2.2.2, eq 2.17-2.19).

    Frame: a at the origin, b_x along the old path, b_y towards it; the corner is at
    (x_m, R cos psi_m) and the new leg leaves at theta_rad (|theta| < pi/2, positive towards
    +b_y). Uses the corrected quadratic of erratum 2.17/2.28; q of 2.19 is evaluated with
    tan(theta) * (R sin(.)/tan(theta)) written as R sin(.) so theta = 0 is regular. Returns the
    real roots (zero, one or two), larger b_x first.
    """
    require_finite("x_m", x_m)
    require_finite("theta_rad", theta_rad)
    require_positive("turn_radius_m", turn_radius_m)
    require_finite("max_deviation_rad", max_deviation_rad)
    if abs(theta_rad) >= 0.5 * math.pi:
        raise ValueError(f"theta_rad must satisfy |theta| < pi/2 in the seed's frame, "
                         f"got {theta_rad!r}")
    r, psi, t = turn_radius_m, max_deviation_rad, math.tan(theta_rad)
    ang = 0.5 * math.pi - theta_rad + psi
    q = t * (-x_m + r * math.cos(ang)) + r * math.sin(ang) + r * math.cos(psi)
    a2 = t * t + 1.0
    a1 = 2.0 * q * t
    a0 = q * q - 4.0 * r * r
    disc = a1 * a1 - 4.0 * a2 * a0
    if disc < 0.0:
        return ()
    root = math.sqrt(disc)
    xs = sorted({(-a1 + root) / (2.0 * a2), (-a1 - root) / (2.0 * a2)}, reverse=True)
    return tuple((bx, bx * t + q) for bx in xs)


def transition_candidates(
    a: ScanCircle, corner_ne: FloatArray, new_heading_rad: float, spec: ScanSpec
) -> tuple[ScanCircle, ...]:
    """Every circle b of the new leg's pattern touching circle a (the roots of Thm 2.2.2).

    b turns the other way from a and lies on its side of the new path, R cos(psi_m) off it;
    |b - a| = 2R is solved as a quadratic in the distance along the new leg.
    """
    d, right = _unit(new_heading_rad)
    side = -a.direction
    p = np.asarray(corner_ne, dtype=np.float64) + side * spec.cross_offset_m * right - a.centre
    pd = float(p @ d)
    disc = pd * pd - (float(p @ p) - 4.0 * spec.turn_radius_m ** 2)
    if disc < 0.0:
        return ()
    root = math.sqrt(disc)
    out = []
    for t in sorted({-pd + root, -pd - root}, reverse=True):
        c = a.centre + p + t * d
        out.append(ScanCircle(float(c[0]), float(c[1]), side))
    return tuple(out)


def _arc(circle: ScanCircle, start: FloatArray, end: FloatArray, spec: ScanSpec) -> ScanArc:
    return ScanArc(circle, (float(start[0]), float(start[1])), _sweep(circle, start, end),
                   spec.turn_radius_m)


def _pattern_until(first: ScanCircle, entry: FloatArray, heading_rad: float, spec: ScanSpec,
                   end_ne: FloatArray) -> list[tuple[ScanCircle, FloatArray]]:
    """Circles (with entry points) of a leg from `first` until an exit passes `end_ne`."""
    d, _ = _unit(heading_rad)
    out = [(first, entry)]
    current = first
    while True:
        nxt = _next_circle(current, heading_rad, spec)
        exit_pt = _tangent_point(current, nxt)
        out.append((nxt, exit_pt))
        if float((exit_pt - end_ne) @ d) >= 0.0:
            return out
        current = nxt


def _arcs_from(circles: list[tuple[ScanCircle, FloatArray]], spec: ScanSpec) -> list[ScanArc]:
    """Arcs between consecutive entries; the last circle entered ends the list."""
    arcs = []
    for (c, entry), (_, nxt_entry) in itertools.pairwise(circles):
        arcs.append(_arc(c, entry, nxt_entry, spec))
    return arcs


def scanning_path(waypoints_ne: FloatArray, spec: ScanSpec, first_direction: int = 1
                  ) -> ScanningPath:
    """The oscillating circular path along a waypoint polyline (seed 2.2.1-2.2.3).

    Starts at the first waypoint on the path, ends where a tangent point passes the last
    waypoint. At each corner the transition circle of Theorem 2.2.2 joins the legs: circle a
    is the last one whose centre has not passed the corner (the seed's choice). Near a 90 deg
    turn towards a's own side, a can be more than 2R from every circle of the new leg; then the
    circle just past the corner is tried, then the ones before a. Of the two roots, the one
    with the shorter flown arcs on a and b is taken.
    """
    wps = np.asarray(waypoints_ne, dtype=np.float64)
    if wps.ndim != 2 or wps.shape[1] != 2 or wps.shape[0] < 2:
        raise ValueError(f"waypoints_ne must be (K >= 2, 2), got {np.shape(waypoints_ne)}")
    if not np.all(np.isfinite(wps)):
        raise ValueError("waypoints_ne must be finite")
    legs = np.diff(wps, axis=0)
    lengths = np.hypot(legs[:, 0], legs[:, 1])
    if np.any(lengths <= 1e-9):
        raise ValueError("waypoints_ne has two consecutive identical waypoints")
    if first_direction not in (1, -1):
        raise ValueError(f"first_direction must be +1 or -1, got {first_direction!r}")
    headings = [math.atan2(float(v[1]), float(v[0])) for v in legs]

    entry = wps[0]
    first = leg_start_circle(wps[0], headings[0], spec, first_direction)
    arcs: list[ScanArc] = []
    for j, heading in enumerate(headings):
        d, _ = _unit(heading)
        if j == len(headings) - 1:
            arcs.extend(_arcs_from(_pattern_until(first, entry, heading, spec, wps[j + 1]),
                                   spec))
            break
        # Two spacings past the corner, so the circle after the seed's circle a exists.
        circles = _pattern_until(first, entry, heading, spec,
                                 wps[j + 1] + 2.0 * spec.centre_spacing_m * d)
        corner = wps[j + 1]
        ahead = [float((corner - c.centre) @ d) for c, _ in circles]
        seed_a = max(i for i, x in enumerate(ahead) if x >= 0.0) if ahead[0] >= 0.0 else 0
        chosen = None
        order = [seed_a, seed_a + 1, *range(seed_a - 1, max(seed_a - _TRANSITION_CANDIDATES, -1),
                                             -1)]
        for k in order:
            a, a_entry = circles[k]
            best = None
            for b in transition_candidates(a, corner, headings[j + 1], spec):
                t_ab = _tangent_point(a, b)
                b_exit = _tangent_point(b, _next_circle(b, headings[j + 1], spec))
                cost = _sweep(a, a_entry, t_ab) + _sweep(b, t_ab, b_exit)
                if best is None or cost < best[0]:
                    best = (cost, b, t_ab)
            if best is not None:
                chosen = (k, best[1], best[2])
                break
        if chosen is None:
            raise ValueError(
                f"no transition circle joins leg {j} to leg {j + 1}: the corner at waypoint "
                f"{j + 1} (legs {lengths[j]:.0f} m and {lengths[j + 1]:.0f} m) is too tight "
                f"for R = {spec.turn_radius_m} m and psi_m = {spec.max_deviation_rad:.3f} rad")
        k, b, t_ab = chosen
        arcs.extend(_arcs_from([*circles[: k + 1], (b, t_ab)], spec))
        first, entry = b, t_ab
    return ScanningPath(spec, tuple(arcs))


def escape_path(circle: ScanCircle, position_ne: FloatArray, heading_rad: float,
                spec: ScanSpec, length_m: float) -> ScanningPath:
    """Keep flying `circle` from `position_ne`, then weave along a new direction `heading_rad`.

    The circle being flown is itself scanned and free (Theorem 2.2.1), so it is the escape: the
    new leg is laid so that `circle` is its first pattern circle (on the side its direction
    requires), and the pattern continues for about `length_m` along the new heading.
    """
    require_finite("heading_rad", heading_rad)
    require_positive("length_m", length_m)
    pos = np.asarray(position_ne, dtype=np.float64).reshape(2)
    radial = float(np.hypot(*(pos - circle.centre)))
    if abs(radial - spec.turn_radius_m) > 1e-6 * max(1.0, spec.turn_radius_m):
        raise ValueError(f"position_ne is {radial:.3f} m from the circle centre, "
                         f"not on the circle of radius {spec.turn_radius_m}")
    d, right = _unit(heading_rad)
    line_point = circle.centre - circle.direction * spec.cross_offset_m * right
    end = line_point + length_m * d
    circles = _pattern_until(circle, pos, heading_rad, spec, end)
    return ScanningPath(spec, tuple(_arcs_from(circles, spec)))


def backtrack_escape(circle: ScanCircle, position_ne: FloatArray, path_heading_rad: float,
                     spec: ScanSpec, length_m: float) -> ScanningPath:
    """First escape of 2.2.2: turn around on the circle being flown and weave back the way
    the aircraft came (heading psi_d + pi) over ground it has already scanned."""
    return escape_path(circle, position_ne, wrap_pi(path_heading_rad + math.pi), spec, length_m)


def orbit_scan_arc(circle: ScanCircle, position_ne: FloatArray, spec: ScanSpec) -> ScanArc:
    """Second escape of 2.2.2: the full 360 deg orbit of the current circle from `position_ne`,
    during which the forward laser points along every heading once."""
    pos = np.asarray(position_ne, dtype=np.float64).reshape(2)
    return ScanArc(circle, (float(pos[0]), float(pos[1])), _TWO_PI, spec.turn_radius_m)


def choose_escape_heading(
    headings_rad: FloatArray,
    ranges_m: FloatArray,
    laser_range_m: float,
    desired_heading_rad: float,
    half_width_rad: float,
    max_gap_rad: float = math.radians(10.0),
) -> float | None:
    """The free heading nearest the desired one after a 360 deg orbit scan, or None: the
    first of `free_escape_headings`."""
    free = free_escape_headings(headings_rad, ranges_m, laser_range_m, desired_heading_rad,
                                half_width_rad, max_gap_rad)
    return free[0] if free else None


def free_escape_headings(
    headings_rad: FloatArray,
    ranges_m: FloatArray,
    laser_range_m: float,
    desired_heading_rad: float,
    half_width_rad: float,
    max_gap_rad: float = math.radians(10.0),
) -> list[float]:
    """Every free heading after a 360 deg orbit scan, nearest the desired one first.

    `ranges_m` holds each return (NaN or >= laser_range_m: no return). A candidate heading h
    (one of the swept headings) is free when no return lies within +/- `half_width_rad` of it:
    a scanning leg along h weaves +/- psi_m, so pass psi_m. The sweep must cover the circle
    with no gap wider than `max_gap_rad`, otherwise the answer would rest on unseen directions.
    """
    h = np.asarray(headings_rad, dtype=np.float64).reshape(-1)
    r = np.asarray(ranges_m, dtype=np.float64).reshape(-1)
    if h.shape != r.shape or h.size == 0:
        raise ValueError(f"headings_rad and ranges_m must be equal non-empty 1-D arrays, "
                         f"got {h.shape} and {r.shape}")
    if not np.all(np.isfinite(h)):
        raise ValueError("headings_rad must be finite")
    require_positive("laser_range_m", laser_range_m)
    require_finite("desired_heading_rad", desired_heading_rad)
    require_positive("half_width_rad", half_width_rad)
    wrapped = np.sort(np.mod(h, _TWO_PI))
    gaps = np.diff(np.concatenate([wrapped, [wrapped[0] + _TWO_PI]]))
    if float(gaps.max()) > max_gap_rad:
        raise ValueError(f"the orbit sweep leaves a {float(gaps.max()):.3f} rad gap in "
                         f"heading (max_gap_rad = {max_gap_rad:.3f}); fly the full orbit")
    blocked = np.isfinite(r) & (r < laser_range_m)
    if np.any(r[np.isfinite(r)] < 0.0):
        raise ValueError("ranges_m must be >= 0 (NaN for no return)")
    diff = np.abs(np.angle(np.exp(1j * (h[:, None] - h[None, :]))))
    window_blocked = np.any((diff <= half_width_rad) & blocked[None, :], axis=1)
    free = ~window_blocked
    off = np.abs(np.angle(np.exp(1j * (h - desired_heading_rad))))
    order = [int(i) for i in np.argsort(off, kind="stable") if free[i]]
    return [float(wrap_pi(float(h[i]))) for i in order]


def circle_clearance_m(circle: ScanCircle, radius_m: float, points_ne: FloatArray) -> float:
    """Least distance from the points to the whole circle (inf for no points).

    Seed 2.2.1 uses each circle of the path as an escape route, so the whole circle, not only
    the arc of 2 psi_m the path flies, must be clear: an orbit escape flies all 360 deg. The
    distance from p to a circle is | |p - centre| - R |."""
    require_positive("radius_m", radius_m)
    pts = np.asarray(points_ne, dtype=np.float64).reshape(-1, 2)
    if pts.shape[0] == 0:
        return math.inf
    if not np.all(np.isfinite(pts)):
        raise ValueError("points_ne must be finite")
    d = np.abs(np.hypot(*(pts - circle.centre).T) - radius_m)
    return float(d.min())


@dataclass(frozen=True)
class VerticalClearance:
    """The vertical assumption under Theorem 2.2.1, which is a statement about the flight plane.

    A horizontal beam passes over a roof just below the flight level that the airframe still
    touches, and a beam pitched up by theta passes over a roof up to d sin(theta) above the
    flight level at range d, which it then sees late. So the guarantee needs every obstacle top
    outside the band [level - below, level + above] (`band_m`): below = collision radius +
    altitude-hold error + margin; above = L sin(beam pitch excursion) + altitude-hold error +
    margin. A top above the band is cut by the beam at every range up to L; one below it
    stays clear of the airframe."""

    collision_radius_m: float
    altitude_error_m: float
    beam_pitch_rad: float
    margin_m: float

    def __post_init__(self) -> None:
        require_positive("VerticalClearance.collision_radius_m", self.collision_radius_m)
        for name in ("altitude_error_m", "beam_pitch_rad", "margin_m"):
            value = getattr(self, name)
            require_finite(f"VerticalClearance.{name}", value)
            if value < 0.0:
                raise ValueError(f"VerticalClearance.{name} must be >= 0, got {value}")
        if self.beam_pitch_rad >= 0.5 * math.pi:
            raise ValueError(f"VerticalClearance.beam_pitch_rad must be < pi/2, got "
                             f"{self.beam_pitch_rad}")

    def below_m(self) -> float:
        """Depth of the band under the flight level."""
        return self.collision_radius_m + self.altitude_error_m + self.margin_m

    def above_m(self, laser_range_m: float) -> float:
        """Height of the band over the flight level for a laser of range L."""
        require_positive("laser_range_m", laser_range_m)
        return laser_range_m * math.sin(self.beam_pitch_rad) + self.altitude_error_m + \
            self.margin_m

    def band_m(self, low_level_m: float, high_level_m: float, laser_range_m: float
               ) -> tuple[float, float]:
        """The heights no obstacle top may take for flight levels in [low, high] (up)."""
        require_finite("low_level_m", low_level_m)
        require_finite("high_level_m", high_level_m)
        if high_level_m < low_level_m:
            raise ValueError(f"high_level_m {high_level_m} is below low_level_m {low_level_m}")
        return low_level_m - self.below_m(), high_level_m + self.above_m(laser_range_m)


def tops_in_band(tops_m: FloatArray, band_m: tuple[float, float]) -> list[int]:
    """Indices of the obstacle tops (heights up) inside the closed band."""
    tops = np.asarray(tops_m, dtype=np.float64).reshape(-1)
    if not np.all(np.isfinite(tops)):
        raise ValueError("tops_m must be finite")
    low, high = band_m
    return [int(i) for i in np.flatnonzero((tops >= low) & (tops <= high))]
