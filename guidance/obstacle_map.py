"""Guidance-side map of known obstacles: planar circles and yawed rectangles (NED, metres).

The a priori planner (seed 2.1.1, A.4.2) works on a terrain map of obstacles; at the fixed
flight altitude of the seed's planners a building is its footprint, so the map is 2-D. The
flight test (`flighttest.prior_map`) converts SITL geometry into these types, relative to home;
guidance never sees `sitl`.

`clearance_m` is the exact Euclidean signed distance from points to the nearest footprint
(negative inside). It is 1-Lipschitz in the point, which is what lets `segment_is_clear`
certify a whole sampled curve: if samples are at most `ds` apart along the curve and each has
clearance >= margin + ds / 2, every point between them has clearance >= margin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from guidance.messages import require_finite, require_positive
from vision.frames import FloatArray


@dataclass(frozen=True)
class Circle:
    """A circular footprint (a pole, a tree, a round tower) centred at (north_m, east_m)."""

    north_m: float
    east_m: float
    radius_m: float

    def __post_init__(self) -> None:
        require_finite("Circle.north_m", self.north_m)
        require_finite("Circle.east_m", self.east_m)
        require_positive("Circle.radius_m", self.radius_m)

    def signed_distance_m(self, points_ne: FloatArray) -> FloatArray:
        """(N,) distance from each (north, east) point to the circle, negative inside."""
        d = np.hypot(points_ne[:, 0] - self.north_m, points_ne[:, 1] - self.east_m)
        out: FloatArray = d - self.radius_m
        return out


@dataclass(frozen=True)
class Rect:
    """A rectangle `length_m` along heading `yaw_rad` (0 = north) by `width_m` across."""

    north_m: float
    east_m: float
    length_m: float
    width_m: float
    yaw_rad: float = 0.0

    def __post_init__(self) -> None:
        require_finite("Rect.north_m", self.north_m)
        require_finite("Rect.east_m", self.east_m)
        require_positive("Rect.length_m", self.length_m)
        require_positive("Rect.width_m", self.width_m)
        require_finite("Rect.yaw_rad", self.yaw_rad)

    def signed_distance_m(self, points_ne: FloatArray) -> FloatArray:
        """(N,) exact distance from each (north, east) point to the rectangle, negative inside."""
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        dn = points_ne[:, 0] - self.north_m
        de = points_ne[:, 1] - self.east_m
        local = np.column_stack([c * dn + s * de, -s * dn + c * de])
        q = np.abs(local) - np.array([0.5 * self.length_m, 0.5 * self.width_m])
        outside = np.hypot(np.maximum(q[:, 0], 0.0), np.maximum(q[:, 1], 0.0))
        inside = np.minimum(np.maximum(q[:, 0], q[:, 1]), 0.0)
        out: FloatArray = outside + inside
        return out


MapObstacle = Circle | Rect


def _points(points_ne: FloatArray) -> FloatArray:
    pts = np.atleast_2d(np.asarray(points_ne, dtype=np.float64))
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"points must have shape (N, 2) [north, east], got {np.shape(points_ne)}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("points must be finite")
    return pts


@dataclass(frozen=True)
class ObstacleMap:
    """Known obstacles and the rectangle of airspace a planner may sample in.

    `bounds_ne` is (north_min, north_max, east_min, east_max).
    """

    obstacles: tuple[MapObstacle, ...]
    bounds_ne: tuple[float, float, float, float]
    _circles: FloatArray = field(init=False, repr=False, compare=False)
    _rects: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for i, ob in enumerate(self.obstacles):
            if not isinstance(ob, Circle | Rect):
                raise ValueError(f"ObstacleMap.obstacles[{i}] must be a Circle or Rect, got {ob!r}")
        if len(self.bounds_ne) != 4 or not all(math.isfinite(b) for b in self.bounds_ne):
            raise ValueError(f"bounds_ne must be four finite numbers, got {self.bounds_ne!r}")
        n0, n1, e0, e1 = self.bounds_ne
        if not (n1 > n0 and e1 > e0):
            raise ValueError(f"bounds_ne must have north_max > north_min and east_max > "
                             f"east_min, got {self.bounds_ne!r}")
        circles = [(o.north_m, o.east_m, o.radius_m) for o in self.obstacles
                   if isinstance(o, Circle)]
        rects = [(o.north_m, o.east_m, math.cos(o.yaw_rad), math.sin(o.yaw_rad),
                  0.5 * o.length_m, 0.5 * o.width_m) for o in self.obstacles
                 if isinstance(o, Rect)]
        object.__setattr__(self, "_circles", np.array(circles, dtype=np.float64).reshape(-1, 3))
        object.__setattr__(self, "_rects", np.array(rects, dtype=np.float64).reshape(-1, 6))

    def clearance_m(self, points_ne: FloatArray) -> FloatArray:
        """(N,) signed distance from each point to the nearest obstacle (+inf with none)."""
        pts = _points(points_ne)
        out: FloatArray = np.full(pts.shape[0], np.inf)
        # All shapes of a kind in one broadcast (N, M) evaluation; same formulas as the
        # shapes' own signed_distance_m.
        if self._circles.shape[0]:
            c = self._circles
            d = np.hypot(pts[:, 0:1] - c[None, :, 0], pts[:, 1:2] - c[None, :, 1]) - c[None, :, 2]
            out = np.minimum(out, d.min(axis=1))
        if self._rects.shape[0]:
            r = self._rects
            dn = pts[:, 0:1] - r[None, :, 0]
            de = pts[:, 1:2] - r[None, :, 1]
            qx = np.abs(r[None, :, 2] * dn + r[None, :, 3] * de) - r[None, :, 4]
            qy = np.abs(-r[None, :, 3] * dn + r[None, :, 2] * de) - r[None, :, 5]
            d = (np.hypot(np.maximum(qx, 0.0), np.maximum(qy, 0.0))
                 + np.minimum(np.maximum(qx, qy), 0.0))
            out = np.minimum(out, d.min(axis=1))
        return out

    def inside_bounds(self, points_ne: FloatArray) -> NDArray[np.bool_]:
        """(N,) bool: is each point inside the planning rectangle?"""
        pts = _points(points_ne)
        n0, n1, e0, e1 = self.bounds_ne
        out: NDArray[np.bool_] = (
            (pts[:, 0] >= n0) & (pts[:, 0] <= n1) & (pts[:, 1] >= e0) & (pts[:, 1] <= e1)
        )
        return out

    def with_obstacles(self, extra: tuple[MapObstacle, ...]) -> ObstacleMap:
        """A copy of the map with `extra` obstacles added (newly seen pop-up obstacles)."""
        return ObstacleMap(self.obstacles + tuple(extra), self.bounds_ne)


def samples_are_clear(
    obstacle_map: ObstacleMap, points_ne: FloatArray, margin_m: float, spacing_m: float
) -> bool:
    """True if a curve sampled every <= `spacing_m` keeps `margin_m` from all obstacles.

    Each sample must clear margin + spacing / 2: by the 1-Lipschitz property of the distance,
    no point between two samples can then come closer than the margin.
    """
    pts = _points(points_ne)
    clear = obstacle_map.clearance_m(pts) >= margin_m + 0.5 * spacing_m
    return bool(np.all(clear) and np.all(obstacle_map.inside_bounds(pts)))


@dataclass(frozen=True)
class KnownObstacle:
    """One mapped obstacle: its footprint (NED metres from home) and its vertical extent,
    `base_m` to `top_m` above home."""

    footprint: MapObstacle
    base_m: float
    top_m: float

    def __post_init__(self) -> None:
        require_finite("KnownObstacle.base_m", self.base_m)
        require_finite("KnownObstacle.top_m", self.top_m)
        if self.top_m < self.base_m:
            raise ValueError(f"KnownObstacle.top_m {self.top_m} below base_m {self.base_m}")

    def reaches(self, altitude_m: float, margin_m: float) -> bool:
        """Does the obstacle's extent come within `margin_m` of `altitude_m`?"""
        return not (self.top_m < altitude_m - margin_m or self.base_m > altitude_m + margin_m)


@dataclass(frozen=True)
class PriorMap:
    """What the ground station knows before a flight, relative to home: the surveyed
    `obstacles` (in survey order, so a planner may trust only the first few), the
    `buildings` of the built-up area, and the altitudes above home the flight plans to fly
    (`flight_levels_m`: the start and the waypoints)."""

    obstacles: tuple[KnownObstacle, ...] = ()
    buildings: tuple[KnownObstacle, ...] = ()
    flight_levels_m: tuple[float, ...] = ()

    def all_obstacles(self) -> tuple[KnownObstacle, ...]:
        """Every mapped obstacle: the surveyed ones, then the buildings."""
        return self.obstacles + self.buildings

    def footprints_at(self, altitude_m: float, margin_m: float,
                      surveyed: int | None = None) -> tuple[MapObstacle, ...]:
        """The footprints a planner at `altitude_m` must avoid: the first `surveyed`
        obstacles (None: all) and the buildings, those reaching within `margin_m` of it."""
        if surveyed is not None and surveyed < 0:
            raise ValueError(f"surveyed must be >= 0, got {surveyed}")
        surveyed_obstacles = self.obstacles if surveyed is None else self.obstacles[:surveyed]
        chosen = surveyed_obstacles + self.buildings
        return tuple(ob.footprint for ob in chosen if ob.reaches(altitude_m, margin_m))
