"""Camera frames of the SITL world from the true aircraft pose (the seed's App. A camera view).

The pinhole model is `vision.camera` (intrinsics from the field of view and image
size, extrinsics from the mount azimuth and depression), so the renderer and the
ground-station vision share one geometry. A frame is drawn as:

1. background: sky gradient above the horizon; below it a tileable procedural ground
   texture warped by the ground-plane homography H = K [r1 r2 t] (cv2.warpPerspective
   of a fine level near the camera over a coarse pre-filtered level), fading into the
   horizon haze with distance;
2. ground targets (flat squares on the ground), then obstacles far to near (painter's
   algorithm, see below); each obstacle is a convex polygon mesh whose front faces
   are filled with a shade set by a fixed sun, so neighbouring faces differ;
3. optional motion blur (from the body rates over the exposure) and sensor noise.

Faces are clipped in the camera frame against the near plane and the four sides of
the frustum, one pixel outside the image (Sutherland-Hodgman), so an object half behind
the camera is drawn correctly and cv2 never rasterises far outside the image; objects
whose nearest surface is beyond the far plane are dropped.

The ground-truth mask gives, for each pixel, which object covers it: SKY_ID, GROUND_ID,
then obstacle i -> FIRST_OBJECT_ID + i and target j -> FIRST_OBJECT_ID + len(obstacles) + j.
For convex objects the silhouette is the convex hull of the projected clipped front
faces. `raycast_mask` computes the same mask exactly, pixel by pixel (slow: for tests).
The mask follows the pixel-centre rule (a pixel belongs to an object if the ray through
its centre hits it first): cv2.fillPoly fills from round(left edge) to round(right edge),
so each silhouette is eroded by half a pixel sideways and clipped to its pixel-centre
rows before it is filled (`_pixel_centre_polygon`). The image's faces are filled by
cv2's rule, about half a pixel wider on each side.

Painter's order comes from the separating plane of each pair of overlapping convex
objects (exact for objects that do not touch); objects that interpenetrate fall back to
the distance from the camera and can be drawn in the wrong order. A camera inside an
obstacle draws nothing of it.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

from sitl.raycast import GROUND_HIT, cast_rays
from sitl.world import COLOR_RGB, Box, Cylinder, Obstacle, Target, World
from vision.camera import CameraSpec, rotation_camera_from_ned
from vision.frames import FloatArray, rotation_ned_from_body

UInt8Array = NDArray[np.uint8]
UInt16Array = NDArray[np.uint16]

SKY_ID = 0
GROUND_ID = 1
FIRST_OBJECT_ID = 2

_SHIFT = 4  # cv2 fixed-point bits: vertices placed to 1/16 px
_SCALE = float(1 << _SHIFT)
# Faces are clipped to the image grown by this many pixels: cv2.fillPoly misplaces the
# edges of polygons that reach far outside the image (by ~1.5 px at 40 px outside).
_CLIP_MARGIN_PX = 1.0
# Ground texture levels: the fine one spans 3 x 3 texture periods around the camera, the
# coarse one is 4x coarser and spans 8 x 8 periods.
_FINE_TILES = 3
_COARSE_FACTOR = 4
_COARSE_TILES = 8
# The fine level is used where a pixel's step along the ground is under this many fine
# texels, and at most this fraction of a texture period away (so it stays on the tiles).
_FINE_MAX_STEP_TEXELS = 3.0
_FINE_MAX_RANGE_PERIODS = 0.5
# Sky and haze are sampled every this many pixels and upsampled.
_LOW_RES_STEP_PX = 8

_HORIZON_BGR = np.array([214.0, 204.0, 196.0])
_ZENITH_BGR = np.array([185.0, 135.0, 95.0])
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
class RenderOptions:
    """Renderer settings: clip planes, ground look, noise and blur."""

    near_m: float = 0.2
    far_m: float = 2000.0
    haze_distance_m: float = 700.0
    ground_m_per_px: float = 0.25
    ground_texture_px: int = 1024
    cylinder_segments: int = 48
    noise_std: float = 0.0
    exposure_s: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("near_m", "far_m", "haze_distance_m", "ground_m_per_px"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"RenderOptions.{name} must be finite and > 0, got {value}")
        if self.far_m <= self.near_m:
            raise ValueError("RenderOptions.far_m must be greater than near_m")
        if self.ground_texture_px < 64 or self.ground_texture_px % _COARSE_FACTOR:
            raise ValueError(f"RenderOptions.ground_texture_px must be >= 64 and a multiple "
                             f"of {_COARSE_FACTOR}, got {self.ground_texture_px}")
        if self.cylinder_segments < 8:
            raise ValueError(f"RenderOptions.cylinder_segments must be >= 8, got "
                             f"{self.cylinder_segments}")
        for name in ("noise_std", "exposure_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"RenderOptions.{name} must be finite and >= 0, got {value}")


@dataclass(frozen=True)
class RenderedFrame:
    """A BGR image (H, W, 3) and, if asked for, the object-id mask (H, W)."""

    image_bgr: UInt8Array
    mask: UInt16Array | None
    time_s: float


@dataclass(frozen=True)
class _Mesh:
    vertices: FloatArray  # (V, 3) NED
    faces: tuple[NDArray[np.int64], ...]
    normals: FloatArray  # (F, 3) outward
    anchors: FloatArray  # (F, 3) a point on each face
    colors_bgr: tuple[tuple[int, int, int], ...] = field(default=())


def _shade_bgr(color: str, normal: FloatArray) -> tuple[int, int, int]:
    r, g, b = COLOR_RGB[color]
    k = _AMBIENT + (1.0 - _AMBIENT) * max(0.0, float(normal @ _TO_SUN_NED))
    return (round(b * k), round(g * k), round(r * k))


def _mesh_from_parts(
    vertices: FloatArray, faces: list[NDArray[np.int64]], normals: FloatArray, color: str
) -> _Mesh:
    anchors = np.array([vertices[f[0]] for f in faces])
    colors = tuple(_shade_bgr(color, n) for n in normals)
    return _Mesh(vertices, tuple(faces), normals, anchors, colors)


def cylinder_mesh(cyl: Cylinder, ground_down_m: float, segments: int) -> _Mesh:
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
    return _mesh_from_parts(vertices, faces, np.vstack(normals), cyl.color)


def box_mesh(box: Box, ground_down_m: float) -> _Mesh:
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
    return _mesh_from_parts(vertices, faces, np.array(normals), box.color)


def _obstacle_mesh(ob: Obstacle, ground_down_m: float, segments: int) -> _Mesh:
    if isinstance(ob, Cylinder):
        return cylinder_mesh(ob, ground_down_m, segments)
    return box_mesh(ob, ground_down_m)


@functools.lru_cache(maxsize=4)
def ground_texture(size_px: int, seed: int) -> UInt8Array:
    """A tileable BGR texture of grass and soil with fine grain (periodic 1/f noise by FFT).

    Pure in (size, seed) and read-only, so renderers of one scenario share one copy.
    """
    rng = np.random.default_rng(seed)
    freq = np.fft.fftfreq(size_px)
    k = np.hypot(freq[:, None], freq[None, :])
    k[0, 0] = 1.0

    def field(beta: float) -> FloatArray:
        spectrum = np.fft.fft2(rng.standard_normal((size_px, size_px))) / k**beta
        spectrum[0, 0] = 0.0
        x = np.fft.ifft2(spectrum).real
        return np.asarray((x - x.mean()) / (x.std() + 1e-12), dtype=float)

    soil_mix = 1.0 / (1.0 + np.exp(-2.0 * field(2.2)))
    brightness = 1.0 + 0.12 * field(1.3) + 0.07 * rng.standard_normal((size_px, size_px))
    grass = np.array([55.0, 115.0, 80.0])
    soil = np.array([60.0, 95.0, 125.0])
    bgr = grass * (1.0 - soil_mix[..., None]) + soil * soil_mix[..., None]
    bgr = bgr * brightness[..., None]
    texture = np.clip(bgr, 0.0, 255.0).astype(np.uint8)
    texture.setflags(write=False)
    return texture


@functools.lru_cache(maxsize=4)
def _ground_levels(size_px: int, seed: int) -> tuple[UInt8Array, UInt8Array]:
    """The two tiled levels of `ground_texture` the renderer warps: fine (_FINE_TILES
    periods across) and coarse (pre-filtered by INTER_AREA, _COARSE_TILES periods across).

    cv2 warps fast only inside the source image (BORDER_WRAP is ~8x slower), hence the
    pre-tiling; shared, read-only, by every renderer of one texture.
    """
    texture = ground_texture(size_px, seed)
    coarse = cv2.resize(texture, (size_px // _COARSE_FACTOR,) * 2, interpolation=cv2.INTER_AREA)
    fine_tiled = np.ascontiguousarray(np.tile(texture, (_FINE_TILES, _FINE_TILES, 1)))
    coarse_tiled = np.ascontiguousarray(np.tile(coarse, (_COARSE_TILES, _COARSE_TILES, 1)))
    fine_tiled.setflags(write=False)
    coarse_tiled.setflags(write=False)
    return fine_tiled, coarse_tiled


def _clip_polygon(poly: FloatArray, planes: FloatArray) -> FloatArray:
    """Sutherland-Hodgman: the part of a convex polygon (k, 3) where planes @ [p, 1] >= 0."""
    for plane in planes:
        if len(poly) < 3:
            break
        dist = poly @ plane[:3] + plane[3]
        inside = dist >= 0.0
        if inside.all():
            continue
        if not inside.any():
            return np.empty((0, 3))
        out = []
        for i in range(len(poly)):
            j = (i + 1) % len(poly)
            if inside[i]:
                out.append(poly[i])
            if inside[i] != inside[j]:
                t = dist[i] / (dist[i] - dist[j])
                out.append(poly[i] + t * (poly[j] - poly[i]))
        poly = np.asarray(out)
    return poly


def _pixel_centre_polygon(
    pts_fixed: NDArray[np.int32], width_px: int, height_px: int
) -> NDArray[np.int32] | None:
    """A convex polygon (fixed point, 1/16 px) that cv2.fillPoly fills exactly where the
    original covers pixel centres (None: it covers none, or is under a pixel wide).

    cv2.fillPoly fills rows round(y_min)..round(y_max) and, on each, columns
    round(x_left)..round(x_right). Eroding the polygon by half a pixel sideways (each edge
    moved in by 0.5 |n_x|) turns that into ceil(x_left)..floor(x_right), and clipping it to
    the rows between its first and last pixel-centre row fixes the rows. It is also clipped
    to the box of pixel centres, which changes no coverage but keeps cv2 inside the image.
    """
    p = pts_fixed.astype(float) / _SCALE
    keep = np.any(p != np.roll(p, -1, axis=0), axis=1)
    p = p[keep]
    if len(p) < 3:
        return None
    nxt = np.roll(p, -1, axis=0)
    area = 0.5 * float(np.sum(p[:, 0] * nxt[:, 1] - nxt[:, 0] * p[:, 1]))
    if abs(area) < 1e-9:
        return None
    edge = nxt - p
    sign = 1.0 if area > 0.0 else -1.0
    normal = sign * np.column_stack([edge[:, 1], -edge[:, 0]])
    normal /= np.linalg.norm(normal, axis=1)[:, None]
    offset = np.einsum("ij,ij->i", normal, p) - 0.5 * np.abs(normal[:, 0])
    # The eroded polygon is the intersection of the moved edge half-planes. Its vertex i
    # joins moved lines i-1 and i; an edge that comes out reversed has been eaten by its
    # neighbours, so its line is dropped and the vertices recomputed.
    for _ in range(len(normal)):
        if len(normal) < 3:
            return None
        n0, c0 = np.roll(normal, 1, axis=0), np.roll(offset, 1)
        det = n0[:, 0] * normal[:, 1] - n0[:, 1] * normal[:, 0]
        parallel = np.abs(det) < 1e-9
        if parallel.any():
            keep = ~parallel
            normal, offset = normal[keep], offset[keep]
            continue
        x = (c0 * normal[:, 1] - offset * n0[:, 1]) / det
        y = (n0[:, 0] * offset - normal[:, 0] * c0) / det
        q = np.column_stack([x, y])
        direction = sign * np.column_stack([-normal[:, 1], normal[:, 0]])
        reversed_edge = np.einsum("ij,ij->i", np.roll(q, -1, axis=0) - q, direction) < 0.0
        if not reversed_edge.any():
            break
        normal, offset = normal[~reversed_edge], offset[~reversed_edge]
    else:
        return None
    top = max(math.ceil(float(q[:, 1].min())), 0)
    bottom = min(math.floor(float(q[:, 1].max())), height_px - 1)
    if top > bottom:
        return None
    planes = np.array(
        [[0.0, 1.0, 0.0, -float(top)], [0.0, -1.0, 0.0, float(bottom)],
         [1.0, 0.0, 0.0, 0.0], [-1.0, 0.0, 0.0, float(width_px - 1)]]
    )
    band = _clip_polygon(np.column_stack([q, np.zeros(len(q))]), planes)
    if len(band) == 0:
        return None
    if len(band) < 3:
        # One row of pixel centres: the clipped polygon is its span on that row.
        lo, hi = float(band[:, 0].min()), float(band[:, 0].max())
        band = np.array([[lo, top, 0.0], [hi, top, 0.0], [hi, top, 0.0]])
    return np.round(band[:, :2] * _SCALE).astype(np.int32)


class CameraRenderer:
    """Renders one camera of the world; build once per camera, call `render` per frame."""

    def __init__(self, world: World, spec: CameraSpec, options: RenderOptions | None = None):
        self.world = world
        self.spec = spec
        self.options = options or RenderOptions()
        opts = self.options
        g = world.ground.down_m
        self._meshes = [_obstacle_mesh(ob, g, opts.cylinder_segments) for ob in world.obstacles]
        self._r_cb = spec.rotation_camera_from_body()
        self._planes_between: dict[tuple[int, int], tuple[FloatArray, float] | None] = {}
        fine, coarse = _ground_levels(opts.ground_texture_px, opts.seed)
        self._fine_texel_m = opts.ground_m_per_px
        self._period_m = opts.ground_texture_px * opts.ground_m_per_px
        # Each level: tiled texture, metres per texel, tiles across, and the texel-centre
        # offset (in fine texels) that keeps the coarse texels on the fine ones.
        self._levels = (
            (fine, opts.ground_m_per_px, _FINE_TILES, 0.0),
            (coarse, opts.ground_m_per_px * _COARSE_FACTOR, _COARSE_TILES,
             0.5 * (_COARSE_FACTOR - 1)),
        )
        mean = ground_texture(opts.ground_texture_px, opts.seed).reshape(-1, 3).mean(axis=0)
        self._ground_mean = (float(mean[0]), float(mean[1]), float(mean[2]))
        w, h = spec.width_px, spec.height_px
        f = spec.focal_px
        cx, cy = spec.principal_point_px
        self._intrinsics = spec.intrinsics()
        self._xn = ((np.arange(w) - cx) / f).astype(float)
        self._yn = ((np.arange(h) - cy) / f).astype(float)
        # The sky and the haze are smooth in the image: they are computed on a grid of about
        # one sample per _LOW_RES_STEP_PX pixels and upsampled by cv2.resize (INTER_LINEAR),
        # whose sample i sits at full-resolution coordinate (i + 0.5) W / w_low - 0.5.
        w_low = max(2, math.ceil(w / _LOW_RES_STEP_PX))
        h_low = max(2, math.ceil(h / _LOW_RES_STEP_PX))
        x_low = ((np.arange(w_low) + 0.5) * (w / w_low) - 0.5 - cx) / f
        y_low = ((np.arange(h_low) + 0.5) * (h / h_low) - 0.5 - cy) / f
        inv_norm = 1.0 / np.sqrt(x_low[None, :] ** 2 + y_low[:, None] ** 2 + 1.0)
        self._x_low = x_low[None, :] * inv_norm
        self._y_low = y_low[:, None] * inv_norm
        self._z_low = inv_norm
        self._ground_rows_buffer = np.empty((h, w, 3), dtype=np.uint8)
        gx = ((w - 1) / 2.0 + _CLIP_MARGIN_PX) / f
        gy = ((h - 1) / 2.0 + _CLIP_MARGIN_PX) / f
        self._planes = np.array(
            [
                [0.0, 0.0, 1.0, -opts.near_m],
                [-1.0, 0.0, gx, 0.0],
                [1.0, 0.0, gx, 0.0],
                [0.0, -1.0, gy, 0.0],
                [0.0, 1.0, gy, 0.0],
            ]
        )
        self._noise_bank: list[tuple[UInt8Array, UInt8Array]] = []
        self._rng = np.random.default_rng(opts.seed)
        if opts.noise_std > 0.0:
            for _ in range(4):
                noise = self._rng.normal(0.0, opts.noise_std, (h, w, 3))
                pos = np.clip(noise, 0, 255).astype(np.uint8)
                neg = np.clip(-noise, 0, 255).astype(np.uint8)
                self._noise_bank.append((pos, neg))

    def obstacle_id(self, index: int) -> int:
        """Mask value of obstacle `index` of the world."""
        return FIRST_OBJECT_ID + index

    def target_id(self, index: int) -> int:
        """Mask value of target `index` of the world."""
        return FIRST_OBJECT_ID + len(self.world.obstacles) + index

    def render(
        self,
        position_ned: FloatArray,
        roll_rad: float,
        pitch_rad: float,
        yaw_rad: float,
        time_s: float = 0.0,
        body_rates_radps: FloatArray | None = None,
        with_mask: bool = True,
    ) -> RenderedFrame:
        """Draw the frame seen from the aircraft pose (NED position, Euler 3-2-1 attitude)."""
        cam = np.asarray(position_ned, dtype=float).reshape(3)
        if not (np.all(np.isfinite(cam)) and all(
            math.isfinite(a) for a in (roll_rad, pitch_rad, yaw_rad, time_s)
        )):
            raise ValueError("camera pose and time must be finite")
        r_cn = self._r_cb @ rotation_ned_from_body(roll_rad, pitch_rad, yaw_rad).T
        image, mask = self._background(cam, r_cn, with_mask)
        for j, target in enumerate(self.world.targets):
            self._draw_target(image, mask, j, target, cam, r_cn, time_s)
        visible: dict[int, tuple[FloatArray, FloatArray]] = {}
        distances = self.world.obstacle_distances_m(cam)[0] if self.world.obstacles else []
        for i, mesh in enumerate(self._meshes):
            if distances[i] > self.options.far_m:
                continue
            cam_verts = (mesh.vertices - cam) @ r_cn.T
            side = cam_verts @ self._planes[:, :3].T + self._planes[:, 3]
            if not np.any(np.all(side < 0.0, axis=0)):
                visible[i] = (cam_verts, side)
        for i in self._paint_order(cam, visible, distances):
            cam_verts, side = visible[i]
            self._draw_mesh(image, mask, self.obstacle_id(i), self._meshes[i], cam, cam_verts,
                            side)
        if self.options.exposure_s > 0.0 and body_rates_radps is not None:
            image = self._motion_blur(image, roll_rad, pitch_rad, yaw_rad, body_rates_radps)
        if self._noise_bank:
            pos, neg = self._noise_bank[int(self._rng.integers(len(self._noise_bank)))]
            image = np.asarray(cv2.subtract(cv2.add(image, pos), neg), dtype=np.uint8)
        return RenderedFrame(image_bgr=image, mask=mask, time_s=time_s)

    def _background(
        self, cam: FloatArray, r_cn: FloatArray, with_mask: bool
    ) -> tuple[UInt8Array, UInt16Array | None]:
        """Sky, hazy ground and (if asked) the ground/sky mask.

        With s the NED down-component of a pixel's unit ray and d = h / s the distance to
        the ground along it, the frame is G w + B: G the warped ground texture, w =
        exp(-d / haze_distance_m) on ground nearer than far_m (0 elsewhere) and B the
        horizon colour times 1 - w on the ground and the sky gradient (horizon to zenith
        with sqrt(-s)) above the horizon. w and B are smooth, so they come from a coarse
        grid (cv2.resize); only the frame's rows that see ground are warped and blended.
        """
        spec, opts = self.spec, self.options
        w_px, h_px = spec.width_px, spec.height_px
        ground_down_m = self.world.ground.down_m
        height_m = max(ground_down_m - float(cam[2]), 1e-3)
        a, b, c = (float(v) for v in r_cn[:, 2])
        s = a * self._x_low + b * self._y_low + c * self._z_low
        ground = s > 0.0
        distance = height_m / np.where(ground, s, 1.0)
        weight = np.where(ground & (distance < opts.far_m),
                          np.exp(-distance / opts.haze_distance_m), 0.0)
        sky_level = np.sqrt(np.maximum(-s, 0.0))[..., None]
        base = np.where(
            ground[..., None],
            _HORIZON_BGR * (1.0 - weight[..., None]),
            _HORIZON_BGR + (_ZENITH_BGR - _HORIZON_BGR) * sky_level,
        )
        image = cv2.resize(np.round(base).astype(np.uint8), (w_px, h_px),
                           interpolation=cv2.INTER_LINEAR)
        # Row v sees ground iff the down-component a x + b y + c is > 0 at an end of the row.
        row_max = max(a * float(self._xn[0]), a * float(self._xn[-1])) + b * self._yn + c
        ground_rows = np.flatnonzero(row_max > 0.0)
        if len(ground_rows):
            top, bottom = int(ground_rows[0]), int(ground_rows[-1]) + 1
            texture_rows = self._ground_rows_buffer[top:bottom]
            self._warp_ground(texture_rows, top, bottom, cam, r_cn, height_m)
            weight_full = cv2.resize(np.round(255.0 * weight).astype(np.uint8), (w_px, h_px),
                                     interpolation=cv2.INTER_LINEAR)[top:bottom]
            hazed = cv2.multiply(texture_rows, cv2.merge([weight_full] * 3), scale=1.0 / 255.0)
            roi = image[top:bottom]
            cv2.add(hazed, roi, dst=roi)
        mask = self._ground_mask(a, b, c) if with_mask else None
        return np.asarray(image, dtype=np.uint8), mask

    def _warp_ground(
        self, out: UInt8Array, top: int, bottom: int, cam: FloatArray, r_cn: FloatArray,
        height_m: float,
    ) -> None:
        """The ground texture in frame rows top..bottom-1, by the ground-plane homography
        H = K [r1 r2 t]: the fine level on the rows below the one whose centre pixel is
        where a pixel step reaches _FINE_MAX_STEP_TEXELS fine texels, the coarse level above.

        Along the centre column the ground step of a pixel grows as d^2 / (f h), so the fine
        level ends at d = sqrt(step f h) (and within _FINE_MAX_RANGE_PERIODS of a period).
        """
        spec = self.spec
        f = spec.focal_px
        d_fine = min(math.sqrt(_FINE_MAX_STEP_TEXELS * self._fine_texel_m * f * height_m),
                     _FINE_MAX_RANGE_PERIODS * self._period_m)
        # Down-component of the centre column's unit rays; fine rows are those nearer than
        # d_fine, from the bottom of the frame up.
        b, c = float(r_cn[1, 2]), float(r_cn[2, 2])
        yn = self._yn[top:bottom]
        s_centre = (b * yn + c) / np.sqrt(yn * yn + 1.0)
        far_rows = np.flatnonzero(s_centre * d_fine <= height_m)
        split = top + (int(far_rows[-1]) + 1 if len(far_rows) else 0)
        period = self._period_m
        ground_down_m = self.world.ground.down_m
        bands = ((self._levels[1], top, split), (self._levels[0], split, bottom))
        for (texture, texel_m, tiles, centre_offset), r0, r1 in bands:
            if r1 <= r0:
                continue
            # Texture origin on the period grid with the camera in the middle of the tiles.
            n0 = math.floor(float(cam[0]) / period - 0.5 * tiles + 0.5) * period
            e0 = math.floor(float(cam[1]) / period - 0.5 * tiles + 0.5) * period
            offset = centre_offset * self._fine_texel_m
            t = r_cn @ (np.array([n0 + offset, e0 + offset, ground_down_m]) - cam)
            shift_rows = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, -float(r0)], [0.0, 0.0, 1.0]])
            homography = shift_rows @ self._intrinsics @ np.column_stack(
                [r_cn[:, 1] * texel_m, r_cn[:, 0] * texel_m, t]
            )
            cv2.warpPerspective(
                texture, homography, (spec.width_px, r1 - r0), dst=out[r0 - top : r1 - top],
                flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                borderValue=self._ground_mean,
            )

    def _ground_mask(self, a: float, b: float, c: float) -> UInt16Array:
        """SKY_ID / GROUND_ID by pixel centre: ground where the ray's down-component
        a x + b y + c > 0, a half-plane of the image filled as one polygon."""
        spec = self.spec
        w_px, h_px = spec.width_px, spec.height_px
        mask = np.zeros((h_px, w_px), dtype=np.uint16)
        f = spec.focal_px
        cx, cy = spec.principal_point_px
        frame = np.array([[-0.5, -0.5, 0.0], [w_px - 0.5, -0.5, 0.0],
                          [w_px - 0.5, h_px - 0.5, 0.0], [-0.5, h_px - 0.5, 0.0]])
        half_plane = np.array([[a, b, 0.0, c * f - a * cx - b * cy]])
        poly = _clip_polygon(frame, half_plane)
        if len(poly) >= 3:
            pts = np.round(poly[:, :2] * _SCALE).astype(np.int32)
            exact = _pixel_centre_polygon(pts, w_px, h_px)
            if exact is not None:
                cv2.fillPoly(mask, [exact], GROUND_ID, cv2.LINE_8, _SHIFT)
        return mask

    def _separating_plane(self, a: int, b: int) -> tuple[FloatArray, float] | None:
        """A plane n.p = d with obstacle a on the side n.p <= d and b beyond (None: they touch)."""
        key = (a, b)
        if key in self._planes_between:
            return self._planes_between[key]
        va, vb = self._meshes[a].vertices, self._meshes[b].vertices
        plane: tuple[FloatArray, float] | None = None
        if va[:, 2].max() <= vb[:, 2].min():
            plane = (np.array([0.0, 0.0, 1.0]), 0.5 * (va[:, 2].max() + vb[:, 2].min()))
        elif vb[:, 2].max() <= va[:, 2].min():
            plane = (np.array([0.0, 0.0, -1.0]), -0.5 * (vb[:, 2].max() + va[:, 2].min()))
        else:
            # Vertical prisms: separating axis among the footprint edge normals (2-D SAT).
            axes = []
            for pts in (va[:, :2], vb[:, :2]):
                ring = pts[: len(pts) // 2]
                edges = np.roll(ring, -1, axis=0) - ring
                axes.append(np.column_stack([-edges[:, 1], edges[:, 0]]))
            ax = np.vstack(axes)
            ax = ax / np.linalg.norm(ax, axis=1)[:, None]
            pa = va[:, :2] @ ax.T
            pb = vb[:, :2] @ ax.T
            a_below = pa.max(axis=0) <= pb.min(axis=0)
            b_below = pb.max(axis=0) <= pa.min(axis=0)
            if a_below.any():
                k = int(np.argmax(a_below))
                offset = 0.5 * (pa[:, k].max() + pb[:, k].min())
                plane = (np.array([ax[k, 0], ax[k, 1], 0.0]), float(offset))
            elif b_below.any():
                k = int(np.argmax(b_below))
                offset = 0.5 * (pb[:, k].max() + pa[:, k].min())
                plane = (np.array([-ax[k, 0], -ax[k, 1], 0.0]), float(-offset))
        self._planes_between[key] = plane
        return plane

    def _paint_order(
        self,
        cam: FloatArray,
        visible: dict[int, tuple[FloatArray, FloatArray]],
        distances: FloatArray | list[float],
    ) -> list[int]:
        """Far-to-near order of the visible obstacles.

        Two separated convex objects are ordered by the side of their separating plane the
        camera is on (exact, unlike sorting by distance, for a long wall beside a pole);
        only pairs whose screen boxes overlap are compared, and cycles or touching objects
        fall back to the distance order.
        """
        ids = sorted(visible, key=lambda k: -float(distances[k]))
        if len(ids) < 2:
            return ids
        f = self.spec.focal_px
        cx, cy = self.spec.principal_point_px
        boxes = {}
        for i in ids:
            verts, side = visible[i]
            if np.any(side[:, 0] < 0.0):
                boxes[i] = (-np.inf, -np.inf, np.inf, np.inf)
                continue
            u = cx + f * verts[:, 0] / verts[:, 2]
            v = cy + f * verts[:, 1] / verts[:, 2]
            boxes[i] = (float(u.min()), float(v.min()), float(u.max()), float(v.max()))
        behind: dict[int, set[int]] = {i: set() for i in ids}  # i -> objects in front of i
        for x, i in enumerate(ids):
            bi = boxes[i]
            for j in ids[x + 1 :]:
                bj = boxes[j]
                if bi[2] < bj[0] or bj[2] < bi[0] or bi[3] < bj[1] or bj[3] < bi[1]:
                    continue
                plane = self._separating_plane(i, j)
                if plane is None:
                    continue
                i_in_front = float(plane[0] @ cam) < plane[1]
                if i_in_front:
                    behind[j].add(i)
                else:
                    behind[i].add(j)
        blockers = {i: 0 for i in ids}  # number of objects i must be drawn after
        for i in ids:
            for j in behind[i]:
                blockers[j] += 1
        order: list[int] = []
        remaining = list(ids)
        while remaining:
            ready = [i for i in remaining if blockers[i] == 0]
            pick = ready[0] if ready else remaining[0]
            remaining.remove(pick)
            order.append(pick)
            for j in behind[pick]:
                blockers[j] -= 1
        return order

    def _project(self, pts_cam: FloatArray) -> NDArray[np.int32]:
        f = self.spec.focal_px
        cx, cy = self.spec.principal_point_px
        u = cx + f * pts_cam[:, 0] / pts_cam[:, 2]
        v = cy + f * pts_cam[:, 1] / pts_cam[:, 2]
        return np.round(np.column_stack([u, v]) * _SCALE).astype(np.int32)

    def _draw_mesh(
        self,
        image: UInt8Array,
        mask: UInt16Array | None,
        object_id: int,
        mesh: _Mesh,
        cam: FloatArray,
        cam_verts: FloatArray,
        side: FloatArray,
    ) -> None:
        needs_clip = bool(np.any(side < 0.0))
        facing = np.einsum("ij,ij->i", mesh.normals, mesh.anchors - cam) < 0.0
        projected = None if needs_clip else self._project(cam_verts)
        outline = []
        for k in np.flatnonzero(facing):
            if projected is not None:
                pts = projected[mesh.faces[k]]
            else:
                poly = _clip_polygon(cam_verts[mesh.faces[k]], self._planes)
                if len(poly) < 3:
                    continue
                pts = self._project(poly)
            cv2.fillPoly(image, [pts], mesh.colors_bgr[k], cv2.LINE_8, _SHIFT)
            outline.append(pts)
        if mask is not None and outline:
            hull = _pixel_centre_polygon(
                np.asarray(cv2.convexHull(np.vstack(outline)), dtype=np.int32).reshape(-1, 2),
                self.spec.width_px, self.spec.height_px,
            )
            if hull is not None:
                cv2.fillPoly(mask, [hull], object_id, cv2.LINE_8, _SHIFT)

    def _draw_target(
        self,
        image: UInt8Array,
        mask: UInt16Array | None,
        index: int,
        target: Target,
        cam: FloatArray,
        r_cn: FloatArray,
        time_s: float,
    ) -> None:
        north, east = target.position_ne(time_s)
        half = 0.5 * target.size_m
        g = self.world.ground.down_m
        if cam[2] >= g:
            return
        corners = np.array(
            [[north - half, east - half, g], [north - half, east + half, g],
             [north + half, east + half, g], [north + half, east - half, g]]
        )
        poly = _clip_polygon((corners - cam) @ r_cn.T, self._planes)
        if len(poly) < 3:
            return
        pts = self._project(poly)
        color = _shade_bgr(target.color, np.array([0.0, 0.0, -1.0]))
        cv2.fillPoly(image, [pts], color, cv2.LINE_8, _SHIFT)
        exact = (
            _pixel_centre_polygon(pts, self.spec.width_px, self.spec.height_px)
            if mask is not None else None
        )
        if mask is not None and exact is not None:
            cv2.fillPoly(mask, [exact], self.target_id(index), cv2.LINE_8, _SHIFT)

    def _motion_blur(
        self,
        image: UInt8Array,
        roll_rad: float,
        pitch_rad: float,
        yaw_rad: float,
        body_rates_radps: FloatArray,
    ) -> UInt8Array:
        rates = np.asarray(body_rates_radps, dtype=float).reshape(3)
        omega_cam = self._r_cb @ rates
        f = self.spec.focal_px
        # A fixed direction on the optical axis drifts as -omega x z_hat = (-w_y, w_x, 0).
        du = -f * omega_cam[1] * self.options.exposure_s
        dv = f * omega_cam[0] * self.options.exposure_s
        length = math.hypot(du, dv)
        if length < 1.0:
            return image
        size = 2 * math.ceil(length / 2.0) + 1
        kernel = np.zeros((size, size), dtype=np.float32)
        c = size // 2
        p0 = (round(c - du / 2), round(c - dv / 2))
        p1 = (round(c + du / 2), round(c + dv / 2))
        cv2.line(kernel, p0, p1, 1.0, 1)
        kernel /= kernel.sum()
        return np.asarray(cv2.filter2D(image, -1, kernel), dtype=np.uint8)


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


def camera_position_ned(position_ned: FloatArray, roll_rad: float, pitch_rad: float,
                        yaw_rad: float, offset_body_m: FloatArray) -> FloatArray:
    """NED position of a camera mounted at `offset_body_m` (body frame) from the aircraft CG."""
    r_nb = rotation_ned_from_body(roll_rad, pitch_rad, yaw_rad)
    return np.asarray(np.asarray(position_ned, dtype=float) + r_nb @ np.asarray(offset_body_m),
                      dtype=float)
