"""Geometry of the SITL world: obstacles, ground targets and the ground plane.

Obstacles are vertical cylinders (poles, trees, the seed's red cloth columns of 3.6)
and yawed boxes (the seed's rectangular city buildings of 2.1.4, or an overpass when
raised off the ground, seed 3.3.1 / Fig 3.19). Heights are measured up from the
ground; `base_m` is the height of the bottom face (0 for a building, > 0 for an
overpass deck one can fly under). Positions are NED metres.

The aircraft is checked against the true geometry as a sphere (half its wing span),
with exact Euclidean distances: `signed_distance_m` of each shape is the distance
from a point to its surface, negative inside.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Literal, get_args

import numpy as np
from numpy.typing import NDArray

from vision.frames import FloatArray

ColorName = Literal[
    "red", "orange", "yellow", "green", "blue", "white", "gray", "black", "brown"
]
COLOR_NAMES: tuple[str, ...] = get_args(ColorName)

COLOR_RGB: Mapping[str, tuple[int, int, int]] = {
    "red": (200, 30, 30),
    "orange": (230, 120, 30),
    "yellow": (220, 200, 40),
    "green": (40, 150, 50),
    "blue": (40, 70, 200),
    "white": (235, 235, 235),
    "gray": (128, 128, 132),
    "black": (25, 25, 25),
    "brown": (120, 80, 45),
}


def _require_finite(owner: str, **values: float) -> None:
    for name, value in values.items():
        if not math.isfinite(value):
            raise ValueError(f"{owner}.{name} must be finite, got {value}")


def _require_positive(owner: str, **values: float) -> None:
    for name, value in values.items():
        if not value > 0.0:
            raise ValueError(f"{owner}.{name} must be > 0, got {value}")


def _require_color(owner: str, color: str) -> None:
    if color not in COLOR_RGB:
        raise ValueError(f"{owner}.color must be one of {sorted(COLOR_RGB)}, got {color!r}")


def _points(points_ned: FloatArray) -> FloatArray:
    if (isinstance(points_ned, np.ndarray) and points_ned.shape == (3,)
            and points_ned.dtype == np.float64):
        # One position (a flight step asks several times): the same checks on floats.
        if not all(map(math.isfinite, points_ned.tolist())):
            raise ValueError("points must be finite")
        return points_ned.reshape(1, 3)
    pts = np.atleast_2d(np.asarray(points_ned, dtype=float))
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {np.shape(points_ned)}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("points must be finite")
    return pts


@dataclass(frozen=True)
class Cylinder:
    """A vertical circular cylinder standing from `base_m` to `base_m + height_m` above ground."""

    north_m: float
    east_m: float
    radius_m: float
    height_m: float
    base_m: float = 0.0
    color: ColorName = "red"

    def __post_init__(self) -> None:
        _require_finite(
            "Cylinder", north_m=self.north_m, east_m=self.east_m, radius_m=self.radius_m,
            height_m=self.height_m, base_m=self.base_m,
        )
        _require_positive("Cylinder", radius_m=self.radius_m, height_m=self.height_m)
        if self.base_m < 0.0:
            raise ValueError(f"Cylinder.base_m must be >= 0, got {self.base_m}")
        _require_color("Cylinder", self.color)

    @property
    def top_m(self) -> float:
        return self.base_m + self.height_m

    def signed_distance_m(self, points_ned: FloatArray, ground_down_m: float = 0.0) -> FloatArray:
        """Euclidean distance from each of N points (N, 3) to the surface; negative inside."""
        pts = _points(points_ned)
        radial = np.hypot(pts[:, 0] - self.north_m, pts[:, 1] - self.east_m) - self.radius_m
        height = ground_down_m - pts[:, 2]
        mid = self.base_m + 0.5 * self.height_m
        vertical = np.abs(height - mid) - 0.5 * self.height_m
        outside = np.hypot(np.maximum(radial, 0.0), np.maximum(vertical, 0.0))
        inside = np.minimum(np.maximum(radial, vertical), 0.0)
        return np.asarray(outside + inside, dtype=float)


@dataclass(frozen=True)
class Box:
    """A box of `length_m` along heading `yaw_rad` (0 = north) by `width_m` across.

    It spans `base_m` to `base_m + height_m` above ground; base_m > 0 is an overpass.
    """

    north_m: float
    east_m: float
    length_m: float
    width_m: float
    yaw_rad: float
    height_m: float
    base_m: float = 0.0
    color: ColorName = "gray"

    def __post_init__(self) -> None:
        _require_finite(
            "Box", north_m=self.north_m, east_m=self.east_m, length_m=self.length_m,
            width_m=self.width_m, yaw_rad=self.yaw_rad, height_m=self.height_m,
            base_m=self.base_m,
        )
        _require_positive(
            "Box", length_m=self.length_m, width_m=self.width_m, height_m=self.height_m
        )
        if self.base_m < 0.0:
            raise ValueError(f"Box.base_m must be >= 0, got {self.base_m}")
        _require_color("Box", self.color)

    @property
    def top_m(self) -> float:
        return self.base_m + self.height_m

    def to_local(self, points_ned: FloatArray, ground_down_m: float = 0.0) -> FloatArray:
        """(N, 3) coordinates along length, across (to the right), and up from the box centre."""
        pts = _points(points_ned)
        dn = pts[:, 0] - self.north_m
        de = pts[:, 1] - self.east_m
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        up = ground_down_m - pts[:, 2] - (self.base_m + 0.5 * self.height_m)
        return np.column_stack([c * dn + s * de, -s * dn + c * de, up])

    def corners_ne(self) -> FloatArray:
        """(4, 2) north-east corners of the footprint in order around it (clockwise from above)."""
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        hl, hw = 0.5 * self.length_m, 0.5 * self.width_m
        local = np.array([[hl, -hw], [hl, hw], [-hl, hw], [-hl, -hw]])
        north = self.north_m + c * local[:, 0] - s * local[:, 1]
        east = self.east_m + s * local[:, 0] + c * local[:, 1]
        return np.column_stack([north, east])

    def signed_distance_m(self, points_ned: FloatArray, ground_down_m: float = 0.0) -> FloatArray:
        """Euclidean distance from each of N points (N, 3) to the surface; negative inside."""
        local = self.to_local(points_ned, ground_down_m)
        half = np.array([0.5 * self.length_m, 0.5 * self.width_m, 0.5 * self.height_m])
        q = np.abs(local) - half
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
        inside = np.minimum(q.max(axis=1), 0.0)
        return np.asarray(outside + inside, dtype=float)


Obstacle = Cylinder | Box


@dataclass(frozen=True)
class Target:
    """A ground target: a flat square of side `size_m` lying on the ground.

    Without waypoints it drives straight at (velocity_north_mps, velocity_east_mps).
    With waypoints it drives at the speed of that velocity from its start point through
    the waypoints, and back to the start if `loop` (else it stops at the last one).
    """

    north_m: float
    east_m: float
    size_m: float = 2.0
    color: ColorName = "red"
    velocity_north_mps: float = 0.0
    velocity_east_mps: float = 0.0
    waypoints_ne: tuple[tuple[float, float], ...] = ()
    loop: bool = True

    def __post_init__(self) -> None:
        _require_finite(
            "Target", north_m=self.north_m, east_m=self.east_m, size_m=self.size_m,
            velocity_north_mps=self.velocity_north_mps, velocity_east_mps=self.velocity_east_mps,
        )
        _require_positive("Target", size_m=self.size_m)
        _require_color("Target", self.color)
        for i, wp in enumerate(self.waypoints_ne):
            if len(wp) != 2 or not all(math.isfinite(v) for v in wp):
                raise ValueError(f"Target.waypoints_ne[{i}] must be a finite (north, east) pair")

    @property
    def speed_mps(self) -> float:
        return math.hypot(self.velocity_north_mps, self.velocity_east_mps)

    def _path(self) -> FloatArray:
        pts = [(self.north_m, self.east_m), *self.waypoints_ne]
        if self.loop:
            pts.append((self.north_m, self.east_m))
        return np.asarray(pts, dtype=float)

    def position_ne(self, time_s: float) -> tuple[float, float]:
        """(north_m, east_m) of the target's centre at sim time `time_s` (it starts at t = 0)."""
        if not math.isfinite(time_s):
            raise ValueError(f"time_s must be finite, got {time_s}")
        if not self.waypoints_ne:
            return (
                self.north_m + self.velocity_north_mps * time_s,
                self.east_m + self.velocity_east_mps * time_s,
            )
        path = self._path()
        seg = np.diff(path, axis=0)
        lengths = np.hypot(seg[:, 0], seg[:, 1])
        total = float(lengths.sum())
        travelled = self.speed_mps * max(time_s, 0.0)
        if total <= 0.0:
            return float(path[0, 0]), float(path[0, 1])
        travelled = travelled % total if self.loop else min(travelled, total)
        cumulative = np.concatenate([[0.0], np.cumsum(lengths)])
        i = int(np.clip(np.searchsorted(cumulative, travelled, side="right") - 1, 0, len(seg) - 1))
        frac = 0.0 if lengths[i] == 0.0 else (travelled - cumulative[i]) / lengths[i]
        p = path[i] + frac * seg[i]
        return float(p[0]), float(p[1])


@dataclass(frozen=True)
class Ground:
    """The flat terrain: a horizontal plane at NED down = `down_m` (0: the home altitude)."""

    down_m: float = 0.0

    def __post_init__(self) -> None:
        _require_finite("Ground", down_m=self.down_m)


@dataclass(frozen=True)
class World:
    """Everything the SITL sensors see and the aircraft can hit."""

    obstacles: tuple[Obstacle, ...] = ()
    targets: tuple[Target, ...] = ()
    ground: Ground = field(default_factory=Ground)

    def __post_init__(self) -> None:
        for i, obstacle in enumerate(self.obstacles):
            if not isinstance(obstacle, Cylinder | Box):
                raise ValueError(
                    f"World.obstacles[{i}] must be a Cylinder or Box, got {obstacle!r}"
                )
        for i, target in enumerate(self.targets):
            if not isinstance(target, Target):
                raise ValueError(f"World.targets[{i}] must be a Target, got {target!r}")

    @functools.cached_property
    def _cylinder_columns(self) -> tuple[NDArray[np.intp], FloatArray]:
        """Indices of the cylinders among the obstacles and their (5, C) parameters: north,
        east, radius, mid-height above ground, half height."""
        cylinders = [(i, ob) for i, ob in enumerate(self.obstacles) if isinstance(ob, Cylinder)]
        rows = [[c.north_m, c.east_m, c.radius_m, c.base_m + 0.5 * c.height_m, 0.5 * c.height_m]
                for _, c in cylinders]
        table: FloatArray = np.array(rows, dtype=np.float64).reshape(-1, 5).T.copy()
        index = [i for i, _ in cylinders]
        return np.array(index, dtype=np.intp), table

    @functools.cached_property
    def _last_distances(self) -> list[tuple[bytes, FloatArray]]:
        """The last single point asked about and its distances: a flight step asks for the
        clearance and then the collision of the same position."""
        return []

    def obstacle_distances_m(self, points_ned: FloatArray) -> FloatArray:
        """(N, M) signed distance from each of N points to each of the M obstacles."""
        pts = _points(points_ned)
        if not self.obstacles:
            return np.empty((pts.shape[0], 0))
        if len(pts) != 1:
            return self._distances(pts)
        key = pts.tobytes()
        memo = self._last_distances
        if memo and memo[0][0] == key:
            return memo[0][1].copy()
        out = self._distances(pts)
        memo[:] = [(key, out.copy())]
        return out

    def _distances(self, pts: FloatArray) -> FloatArray:
        index, (north, east, radius, mid, half_h) = self._cylinder_columns
        if len(index) < len(self.obstacles):
            out = np.column_stack(
                [np.zeros(len(pts)) if isinstance(ob, Cylinder)
                 else ob.signed_distance_m(pts, self.ground.down_m) for ob in self.obstacles])
        else:
            out = np.empty((len(pts), len(index)))
        if len(index):
            # Cylinder.signed_distance_m for every cylinder at once: the same operations
            # element by element, so the same values to the last bit.
            radial = np.hypot(pts[:, :1] - north, pts[:, 1:2] - east) - radius
            height = self.ground.down_m - pts[:, 2:3]
            vertical = np.abs(height - mid) - half_h
            outside = np.hypot(np.maximum(radial, 0.0), np.maximum(vertical, 0.0))
            inside = np.minimum(np.maximum(radial, vertical), 0.0)
            out[:, index] = outside + inside
        return out

    def clearance_m(self, points_ned: FloatArray) -> FloatArray:
        """(N,) distance from each point to the nearest obstacle surface (negative inside one).

        The ground is not an obstacle here (see `height_above_ground_m`); +inf with no obstacles.
        """
        d = self.obstacle_distances_m(points_ned)
        if d.shape[1] == 0:
            return np.full(d.shape[0], np.inf)
        return np.asarray(d.min(axis=1), dtype=float)

    def height_above_ground_m(self, points_ned: FloatArray) -> FloatArray:
        """(N,) height of each point above the ground plane."""
        return np.asarray(self.ground.down_m - _points(points_ned)[:, 2], dtype=float)

    def sphere_collisions(
        self, centres_ned: FloatArray, radius_m: float, include_ground: bool = True
    ) -> FloatArray:
        """(N,) bool: does a sphere of `radius_m` at each centre touch an obstacle (or the ground)?

        The aircraft is taken as a sphere of half its wing span; a sphere passing under an
        overpass deck (base_m > 0) with room to spare does not collide.
        """
        if not (radius_m >= 0.0 and math.isfinite(radius_m)):
            raise ValueError(f"radius_m must be finite and >= 0, got {radius_m}")
        pts = _points(centres_ned)
        hit = self.clearance_m(pts) < radius_m
        if include_ground:
            hit |= self.height_above_ground_m(pts) < radius_m
        return np.asarray(hit)

    def collides(
        self, position_ned: FloatArray, radius_m: float, include_ground: bool = True
    ) -> bool:
        """Does one sphere of `radius_m` at `position_ned` (3,) touch the world?"""
        return bool(self.sphere_collisions(position_ned, radius_m, include_ground)[0])

    def target_positions_ne(self, time_s: float) -> FloatArray:
        """(K, 2) north-east centres of the K targets at `time_s`."""
        if not self.targets:
            return np.empty((0, 2))
        return np.asarray([t.position_ne(time_s) for t in self.targets], dtype=float)
