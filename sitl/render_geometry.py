"""The geometry `sitl.render` draws with: obstacle meshes lit by a fixed sun, convex-polygon
clipping, exact pixel-centre polygon fills, and signed distances to every obstacle at once.

Split out of `sitl.render` (see its docstring for how a frame is drawn); pure functions
and small classes over numpy arrays, no cv2 state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from sitl.raycast import GROUND_HIT, cast_rays
from sitl.world import COLOR_RGB, Box, Cylinder, Obstacle, World
from vision.camera import CameraSpec, rotation_camera_from_ned
from vision.frames import FloatArray

UInt16Array = NDArray[np.uint16]

SKY_ID = 0
GROUND_ID = 1
FIRST_OBJECT_ID = 2
"""Mask ids: the sky, the ground, then obstacle i -> FIRST_OBJECT_ID + i and target j ->
FIRST_OBJECT_ID + len(obstacles) + j (sitl.render module docstring)."""

# Towards the sun: from the south-east, 55 deg up.
_SUN_AZIMUTH_RAD = math.radians(135.0)
_SUN_ELEVATION_RAD = math.radians(55.0)
_TO_SUN_NED = np.array(
    [
        math.cos(_SUN_ELEVATION_RAD) * math.cos(_SUN_AZIMUTH_RAD),
        math.cos(_SUN_ELEVATION_RAD) * math.sin(_SUN_AZIMUTH_RAD),
        -math.sin(_SUN_ELEVATION_RAD),
    ]
)
_AMBIENT = 0.35


@dataclass(frozen=True)
class Mesh:
    vertices: FloatArray  # (V, 3) NED
    faces: tuple[NDArray[np.int64], ...]
    normals: FloatArray  # (F, 3) outward
    anchors: FloatArray  # (F, 3) a point on each face
    colors_bgr: tuple[tuple[int, int, int], ...] = field(default=())


def shade_bgr(color: str, normal: FloatArray) -> tuple[int, int, int]:
    r, g, b = COLOR_RGB[color]
    k = _AMBIENT + (1.0 - _AMBIENT) * max(0.0, float(normal @ _TO_SUN_NED))
    return (round(b * k), round(g * k), round(r * k))


def mesh_from_parts(
    vertices: FloatArray, faces: list[NDArray[np.int64]], normals: FloatArray, color: str
) -> Mesh:
    anchors = np.array([vertices[f[0]] for f in faces])
    colors = tuple(shade_bgr(color, n) for n in normals)
    return Mesh(vertices, tuple(faces), normals, anchors, colors)


def cylinder_mesh(cyl: Cylinder, ground_down_m: float, segments: int) -> Mesh:
    """Prism of `segments` sides whose silhouette width averages the true diameter."""
    # Inscribed polygons look up to R (1 - cos(pi/n)) too thin; this radius splits the error.
    r = 2.0 * cyl.radius_m / (1.0 + math.cos(math.pi / segments))
    theta = 2.0 * math.pi * np.arange(segments) / segments
    ring_n = cyl.north_m + r * np.cos(theta)
    ring_e = cyl.east_m + r * np.sin(theta)
    bottom = np.column_stack([ring_n, ring_e, np.full(segments, ground_down_m - cyl.base_m)])
    top = np.column_stack([ring_n, ring_e, np.full(segments, ground_down_m - cyl.top_m)])
    vertices = np.vstack([bottom, top])
    k = np.arange(segments)
    k1 = (k + 1) % segments
    faces = [np.array([k[i], k1[i], k1[i] + segments, k[i] + segments]) for i in range(segments)]
    mid = theta + math.pi / segments
    normals = [np.column_stack([np.cos(mid), np.sin(mid), np.zeros(segments)])]
    faces.append(np.arange(segments, 2 * segments))
    faces.append(np.arange(segments))
    normals.append(np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]]))
    return mesh_from_parts(vertices, faces, np.vstack(normals), cyl.color)


def box_mesh(box: Box, ground_down_m: float) -> Mesh:
    """The six faces of a box."""
    corners = box.corners_ne()
    bottom = np.column_stack([corners, np.full(4, ground_down_m - box.base_m)])
    top = np.column_stack([corners, np.full(4, ground_down_m - box.top_m)])
    vertices = np.vstack([bottom, top])
    faces = []
    normals = []
    centre = np.array([box.north_m, box.east_m])
    for i in range(4):
        j = (i + 1) % 4
        faces.append(np.array([i, j, j + 4, i + 4]))
        outward = 0.5 * (corners[i] + corners[j]) - centre
        outward = outward / np.linalg.norm(outward)
        normals.append([outward[0], outward[1], 0.0])
    faces.append(np.arange(4, 8))
    faces.append(np.arange(4))
    normals.extend([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]])
    return mesh_from_parts(vertices, faces, np.array(normals), box.color)


def obstacle_mesh(ob: Obstacle, ground_down_m: float, segments: int) -> Mesh:
    if isinstance(ob, Cylinder):
        return cylinder_mesh(ob, ground_down_m, segments)
    return box_mesh(ob, ground_down_m)


def clip_polygon(poly: FloatArray, planes: FloatArray) -> FloatArray:
    """Sutherland-Hodgman: the part of a convex polygon (k, 3) where planes @ [p, 1] >= 0."""
    pts = clip_polygon_floats(poly.tolist(), planes.tolist())
    return np.array(pts, dtype=float).reshape(-1, 3)


def clip_polygon_floats(pts: list[list[float]],
                        planes: list[list[float]]) -> list[list[float]]:
    """`clip_polygon` on plain floats: the vertices [x, y, z] of the clipped polygon ([]
    when nothing is left; fewer than 3 when it degenerates)."""
    # Plain floats: the polygons are a handful of vertices, where numpy's per-call cost
    # would dominate.
    for nx, ny, nz, d in planes:
        if len(pts) < 3:
            break
        dist = [nx * x + ny * y + nz * z + d for x, y, z in pts]
        if min(dist) >= 0.0:
            continue
        if max(dist) < 0.0:
            return []
        out: list[list[float]] = []
        k = len(pts)
        for i in range(k):
            j = i + 1 if i + 1 < k else 0
            di, dj = dist[i], dist[j]
            if di >= 0.0:
                out.append(pts[i])
            if (di >= 0.0) != (dj >= 0.0):
                t = di / (di - dj)
                pi, pj = pts[i], pts[j]
                out.append([pi[0] + t * (pj[0] - pi[0]), pi[1] + t * (pj[1] - pi[1]),
                            pi[2] + t * (pj[2] - pi[2])])
        pts = out
    return pts


def fill_pixel_centres(mask: UInt16Array, poly_px: FloatArray, value: int) -> None:
    """Set `value` on the pixels whose centres lie in a convex polygon (k, 2) of pixel
    coordinates (boundary included): per pixel-centre row, the columns ceil(x_left) ..
    floor(x_right) of the polygon's exact span on that row.

    cv2.fillPoly cannot do this: it rounds the span ends, and a near-horizontal edge fills
    its whole run on the row its y rounds to.
    """
    h_px, w_px = mask.shape
    if len(poly_px) < 3:
        return
    y_lo = max(math.ceil(float(poly_px[:, 1].min())), 0)
    y_hi = min(math.floor(float(poly_px[:, 1].max())), h_px - 1)
    if y_lo > y_hi:
        return
    rows = np.arange(y_lo, y_hi + 1, dtype=float)[:, None]
    p0, p1 = poly_px, np.roll(poly_px, -1, axis=0)
    dy = p1[:, 1] - p0[:, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (rows - p0[:, 1]) / dy
    crossing = (t >= 0.0) & (t <= 1.0) & (dy != 0.0)
    x = p0[:, 0] + np.where(crossing, t, 0.0) * (p1[:, 0] - p0[:, 0])
    # A horizontal edge on a row contributes both its ends.
    flat = (dy == 0.0) & (p0[:, 1] == rows)
    lo_candidates = np.where(crossing, x, np.inf)
    hi_candidates = np.where(crossing, x, -np.inf)
    lo_candidates = np.minimum(lo_candidates, np.where(flat, np.minimum(p0[:, 0], p1[:, 0]),
                                                       np.inf))
    hi_candidates = np.maximum(hi_candidates, np.where(flat, np.maximum(p0[:, 0], p1[:, 0]),
                                                       -np.inf))
    left = np.maximum(np.ceil(lo_candidates.min(axis=1)), 0.0)
    right = np.minimum(np.floor(hi_candidates.max(axis=1)), w_px - 1.0)
    for row, c0, c1 in zip(range(y_lo, y_hi + 1), left.tolist(), right.tolist(), strict=True):
        if c0 <= c1:
            mask[row, int(c0) : int(c1) + 1] = value


class ObstacleDistances:
    """`World.obstacle_distances_m` from one point to every obstacle, vectorised over the
    obstacles (the same signed distances: negative inside)."""

    def __init__(self, world: World) -> None:
        obstacles = world.obstacles
        g = world.ground.down_m
        self._north = np.array([ob.north_m for ob in obstacles], dtype=float)
        self._east = np.array([ob.east_m for ob in obstacles], dtype=float)
        self._is_box = np.array([isinstance(ob, Box) for ob in obstacles], dtype=bool)
        yaw = np.array([ob.yaw_rad if isinstance(ob, Box) else 0.0 for ob in obstacles])
        self._cos, self._sin = np.cos(yaw), np.sin(yaw)
        # Half extents along / across the box (a cylinder: its radius, and no second axis).
        self._half_a = np.array([0.5 * ob.length_m if isinstance(ob, Box) else ob.radius_m
                                 for ob in obstacles], dtype=float)
        self._half_b = np.array([0.5 * ob.width_m if isinstance(ob, Box) else 0.0
                                 for ob in obstacles], dtype=float)
        self._mid_down = np.array([g - (ob.base_m + 0.5 * ob.height_m) for ob in obstacles],
                                  dtype=float)
        self._half_h = np.array([0.5 * ob.height_m for ob in obstacles], dtype=float)

    def signed_distance_m(self, point_ned: FloatArray) -> FloatArray:
        """(M,) signed distance from one NED point to each obstacle's surface."""
        dn = float(point_ned[0]) - self._north
        de = float(point_ned[1]) - self._east
        along = self._cos * dn + self._sin * de
        across = self._cos * de - self._sin * dn
        qa = np.where(self._is_box, np.abs(along), np.hypot(dn, de)) - self._half_a
        qb = np.where(self._is_box, np.abs(across) - self._half_b, -np.inf)
        qv = np.abs(self._mid_down - float(point_ned[2])) - self._half_h
        outside = np.sqrt(np.maximum(qa, 0.0) ** 2 + np.maximum(qb, 0.0) ** 2
                          + np.maximum(qv, 0.0) ** 2)
        inside = np.minimum(np.maximum(np.maximum(qa, qb), qv), 0.0)
        return np.asarray(outside + inside, dtype=float)


def raycast_mask(
    world: World,
    spec: CameraSpec,
    position_ned: FloatArray,
    roll_rad: float,
    pitch_rad: float,
    yaw_rad: float,
    time_s: float = 0.0,
    far_m: float = math.inf,
) -> UInt16Array:
    """The object-id mask by casting one ray per pixel centre: exact, slow, for tests.

    Targets (flat on the ground) cover a ground pixel whose ground point lies in their square.
    """
    cam = np.asarray(position_ned, dtype=float).reshape(3)
    r_nc = rotation_camera_from_ned(spec, roll_rad, pitch_rad, yaw_rad).T
    f = spec.focal_px
    cx, cy = spec.principal_point_px
    uu, vv = np.meshgrid(np.arange(spec.width_px), np.arange(spec.height_px))
    rays_cam = np.column_stack([(uu.ravel() - cx) / f, (vv.ravel() - cy) / f,
                                np.ones(uu.size)])
    rays = rays_cam @ r_nc.T
    hits = cast_rays(world, cam, rays, max_range_m=far_m)
    ids = np.where(hits.hit_index >= 0, hits.hit_index + FIRST_OBJECT_ID, SKY_ID)
    ids = np.where(hits.hit_index == GROUND_HIT, GROUND_ID, ids)
    unit = rays / np.linalg.norm(rays, axis=1)[:, None]
    ground = hits.hit_index == GROUND_HIT
    point = cam[None, :] + unit * np.where(ground, hits.distance_m, 0.0)[:, None]
    for j, target in enumerate(world.targets):
        north, east = target.position_ne(time_s)
        half = 0.5 * target.size_m
        inside = (
            ground & (np.abs(point[:, 0] - north) <= half) & (np.abs(point[:, 1] - east) <= half)
        )
        ids = np.where(inside, FIRST_OBJECT_ID + len(world.obstacles) + j, ids)
    return np.asarray(ids.reshape(spec.height_px, spec.width_px).astype(np.uint16))
