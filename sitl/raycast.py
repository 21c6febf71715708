"""Vectorised ray casting against the SITL world: first-hit distance along N rays.

Each convex shape is the intersection of slabs: a box of three (length, width,
height, in its own yawed frame), a vertical cylinder of one infinite circular tube and
one height slab. A ray enters a convex shape at the latest of its slab entries and
leaves at the earliest exit, so all N rays x M shapes are solved as (N, M) arrays
without a Python loop over shapes. The ground is the plane down = ground.down_m.

A ray starting inside a shape (or below the ground) hits it at distance 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sitl.world import Box, Cylinder, World
from vision.frames import FloatArray

IntArray = NDArray[np.int64]

NO_HIT = -1
GROUND_HIT = -2

_PARALLEL_EPS = 1e-12


@dataclass(frozen=True)
class RayHits:
    """First hits of N rays: distance (inf where nothing is hit within range) and what was hit.

    `hit_index` is the index into `World.obstacles`, `GROUND_HIT` for the ground, `NO_HIT`.
    """

    distance_m: FloatArray
    hit_index: IntArray


def _slab(origin: FloatArray, direction: FloatArray, lo: FloatArray, hi: FloatArray) -> tuple[
    FloatArray, FloatArray
]:
    """Entry and exit parameters of rays o + t d through the slab lo <= x <= hi (broadcast)."""
    parallel = np.abs(direction) < _PARALLEL_EPS
    safe = np.where(parallel, 1.0, direction)
    t1 = (lo - origin) / safe
    t2 = (hi - origin) / safe
    inside = (origin >= lo) & (origin <= hi)
    t_in = np.where(parallel, np.where(inside, -np.inf, np.inf), np.minimum(t1, t2))
    t_out = np.where(parallel, np.where(inside, np.inf, -np.inf), np.maximum(t1, t2))
    return t_in, t_out


def _first_entry(t_in: FloatArray, t_out: FloatArray) -> FloatArray:
    """Distance to the first point of [t_in, t_out] at t >= 0, inf if the ray misses."""
    hit = (t_in <= t_out) & (t_out >= 0.0)
    return np.where(hit, np.maximum(t_in, 0.0), np.inf)


def _cylinders(
    cylinders: list[Cylinder], o: FloatArray, d: FloatArray, ground_down_m: float
) -> FloatArray:
    cn = np.array([c.north_m for c in cylinders])[None, :]
    ce = np.array([c.east_m for c in cylinders])[None, :]
    r = np.array([c.radius_m for c in cylinders])[None, :]
    top_down = ground_down_m - np.array([c.top_m for c in cylinders])[None, :]
    base_down = ground_down_m - np.array([c.base_m for c in cylinders])[None, :]
    on = o[:, 0:1] - cn
    oe = o[:, 1:2] - ce
    dn, de = d[:, 0:1], d[:, 1:2]
    a = dn * dn + de * de
    b = on * dn + oe * de
    c = on * on + oe * oe - r * r
    disc = b * b - a * c
    vertical = a < _PARALLEL_EPS
    safe_a = np.where(vertical, 1.0, a)
    root = np.sqrt(np.maximum(disc, 0.0))
    tube_in = np.where(disc >= 0.0, (-b - root) / safe_a, np.inf)
    tube_out = np.where(disc >= 0.0, (-b + root) / safe_a, -np.inf)
    tube_in = np.where(vertical, np.where(c <= 0.0, -np.inf, np.inf), tube_in)
    tube_out = np.where(vertical, np.where(c <= 0.0, np.inf, -np.inf), tube_out)
    slab_in, slab_out = _slab(o[:, 2:3], d[:, 2:3], top_down, base_down)
    return _first_entry(np.maximum(tube_in, slab_in), np.minimum(tube_out, slab_out))


def _boxes(boxes: list[Box], o: FloatArray, d: FloatArray, ground_down_m: float) -> FloatArray:
    cn = np.array([b.north_m for b in boxes])[None, :]
    ce = np.array([b.east_m for b in boxes])[None, :]
    cy = np.cos(np.array([b.yaw_rad for b in boxes]))[None, :]
    sy = np.sin(np.array([b.yaw_rad for b in boxes]))[None, :]
    half_l = 0.5 * np.array([b.length_m for b in boxes])[None, :]
    half_w = 0.5 * np.array([b.width_m for b in boxes])[None, :]
    top_down = ground_down_m - np.array([b.top_m for b in boxes])[None, :]
    base_down = ground_down_m - np.array([b.base_m for b in boxes])[None, :]
    on = o[:, 0:1] - cn
    oe = o[:, 1:2] - ce
    ox = cy * on + sy * oe
    oy = -sy * on + cy * oe
    dx = cy * d[:, 0:1] + sy * d[:, 1:2]
    dy = -sy * d[:, 0:1] + cy * d[:, 1:2]
    x_in, x_out = _slab(ox, dx, -half_l, half_l)
    y_in, y_out = _slab(oy, dy, -half_w, half_w)
    z_in, z_out = _slab(o[:, 2:3], d[:, 2:3], top_down, base_down)
    t_in = np.maximum(np.maximum(x_in, y_in), z_in)
    t_out = np.minimum(np.minimum(x_out, y_out), z_out)
    return _first_entry(t_in, t_out)


def obstacle_ray_distances(
    world: World, origins_ned: FloatArray, directions_ned: FloatArray
) -> FloatArray:
    """(N, M) distance along each of N rays to each of the M obstacles (inf: missed).

    Directions are normalised here, so distances are metres.
    """
    o, d = _rays(origins_ned, directions_ned)
    out = np.full((o.shape[0], len(world.obstacles)), np.inf)
    cyl_idx = [i for i, ob in enumerate(world.obstacles) if isinstance(ob, Cylinder)]
    box_idx = [i for i, ob in enumerate(world.obstacles) if isinstance(ob, Box)]
    g = world.ground.down_m
    if cyl_idx:
        cyls = [world.obstacles[i] for i in cyl_idx]
        out[:, cyl_idx] = _cylinders([c for c in cyls if isinstance(c, Cylinder)], o, d, g)
    if box_idx:
        boxes = [world.obstacles[i] for i in box_idx]
        out[:, box_idx] = _boxes([b for b in boxes if isinstance(b, Box)], o, d, g)
    return out


def ground_ray_distances(
    world: World, origins_ned: FloatArray, directions_ned: FloatArray
) -> FloatArray:
    """(N,) distance along each ray to the ground plane (0 below it, inf if it never gets there)."""
    o, d = _rays(origins_ned, directions_ned)
    below = o[:, 2] >= world.ground.down_m
    descending = d[:, 2] > _PARALLEL_EPS
    safe = np.where(descending, d[:, 2], 1.0)
    t = np.where(descending, (world.ground.down_m - o[:, 2]) / safe, np.inf)
    return np.asarray(np.where(below, 0.0, t), dtype=float)


def cast_rays(
    world: World,
    origins_ned: FloatArray,
    directions_ned: FloatArray,
    max_range_m: float = math.inf,
    include_ground: bool = True,
) -> RayHits:
    """First hit of each of N rays (origins (N, 3) or (3,), directions (N, 3)) within max range."""
    if not max_range_m > 0.0:
        raise ValueError(f"max_range_m must be > 0, got {max_range_m}")
    o, d = _rays(origins_ned, directions_ned)
    n = o.shape[0]
    best = np.full(n, np.inf)
    index = np.full(n, NO_HIT, dtype=np.int64)
    if world.obstacles:
        dist = obstacle_ray_distances(world, o, d)
        index = np.where(np.isfinite(dist.min(axis=1)), dist.argmin(axis=1), NO_HIT)
        best = dist.min(axis=1)
    if include_ground:
        ground = ground_ray_distances(world, o, d)
        closer = ground < best
        best = np.where(closer, ground, best)
        index = np.where(closer, GROUND_HIT, index)
    beyond = best > max_range_m
    best = np.where(beyond, np.inf, best)
    index = np.where(beyond, NO_HIT, index)
    return RayHits(distance_m=np.asarray(best, dtype=float), hit_index=index.astype(np.int64))


def _rays(origins_ned: FloatArray, directions_ned: FloatArray) -> tuple[FloatArray, FloatArray]:
    d = np.atleast_2d(np.asarray(directions_ned, dtype=float))
    o = np.atleast_2d(np.asarray(origins_ned, dtype=float))
    if d.ndim != 2 or d.shape[1] != 3:
        raise ValueError(f"directions must have shape (N, 3), got {np.shape(directions_ned)}")
    if o.shape == (1, 3):
        o = np.broadcast_to(o, d.shape)
    if o.shape != d.shape:
        raise ValueError(f"origins {o.shape} and directions {d.shape} do not match")
    if not (np.all(np.isfinite(o)) and np.all(np.isfinite(d))):
        raise ValueError("ray origins and directions must be finite")
    norm = np.linalg.norm(d, axis=1)
    if np.any(norm < 1e-12):
        raise ValueError("ray directions must be non-zero")
    return o, d / norm[:, None]
