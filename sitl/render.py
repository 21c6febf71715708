"""Camera frames of the SITL world from the true aircraft pose (the seed's App. A camera view).

The pinhole model is `vision.camera` (intrinsics from the field of view and image
size, extrinsics from the mount azimuth and depression), so the renderer and the
ground-station vision share one geometry. A frame is drawn as:

1. background: sky gradient above the horizon; below it a tileable procedural ground
   texture warped by the ground-plane homography H = K [r1 r2 t], fading into the
   horizon haze with distance. Each pixel is warped once (cv2.warpPerspective, bilinear),
   from one of four tiled levels of the texture chosen per band of rows by the pixel
   footprint on the ground (fine near the camera, pre-filtered and small far away, so
   the warps stay in cache); sky and haze are smooth, so they are computed on a coarse
   grid, upsampled, and blended as image = texture x weight + base in 8-bit arithmetic;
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
its centre hits it first): each silhouette (and the ground's half-plane) is filled by its
exact span on every pixel-centre row (`fill_pixel_centres`), not by cv2.fillPoly, which
rounds span ends and smears near-horizontal edges along a row. The image's faces are
filled by cv2's rule, about half a pixel wider on each side.

Painter's order comes from the separating plane of each pair of overlapping convex
objects (exact for objects that do not touch); objects that interpenetrate fall back to
the distance from the camera and can be drawn in the wrong order. A camera inside an
obstacle draws nothing of it.

The meshes, clipping, fills and obstacle distances live in `sitl.render_geometry`, the
ground texture in `sitl.render_ground`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from sitl.render_geometry import (
    FIRST_OBJECT_ID,
    GROUND_ID,
    ObstacleDistances,
    clip_polygon,
    clip_polygon_floats,
    fill_pixel_centres,
    obstacle_mesh,
    shade_bgr,
)
from sitl.render_ground import COARSE_FACTOR, ground_levels, ground_texture
from sitl.world import Target, World
from vision.camera import CameraSpec
from vision.frames import FloatArray, rotation_ned_from_body

UInt8Array = NDArray[np.uint8]
UInt16Array = NDArray[np.uint16]


_SHIFT = 4  # cv2 fixed-point bits: vertices placed to 1/16 px
_SCALE = float(1 << _SHIFT)
# Faces are clipped to the image grown by this many pixels: cv2.fillPoly misplaces the
# edges of polygons that reach far outside the image (by ~1.5 px at 40 px outside).
_CLIP_MARGIN_PX = 1.0
# A level is used on the frame rows where a pixel's footprint on the ground (geometric
# mean of its steps along and across the line of sight) is under this many of its texels
# (finer levels first), and that stay on its tiles.
_MAX_FOOTPRINT_TEXELS = 2.0
# Sky and haze are sampled every this many pixels and upsampled.
_LOW_RES_STEP_PX = 8

_HORIZON_BGR = np.array([214.0, 204.0, 196.0])
_ZENITH_BGR = np.array([185.0, 135.0, 95.0])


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
    # Seed of the ground texture (None: `seed`); the cameras of one world share one so they
    # see the same ground, each with its own sensor noise from `seed`.
    texture_seed: int | None = None

    def __post_init__(self) -> None:
        for name in ("near_m", "far_m", "haze_distance_m", "ground_m_per_px"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"RenderOptions.{name} must be finite and > 0, got {value}")
        if self.far_m <= self.near_m:
            raise ValueError("RenderOptions.far_m must be greater than near_m")
        if self.ground_texture_px < 64 or self.ground_texture_px % COARSE_FACTOR:
            raise ValueError(f"RenderOptions.ground_texture_px must be >= 64 and a multiple "
                             f"of {COARSE_FACTOR}, got {self.ground_texture_px}")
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
class _MeshView:
    """One obstacle as this frame sees it."""

    cam_verts: FloatArray  # (V, 3) camera frame
    outside: NDArray[np.bool_]  # (V, planes): vertex outside each plane of the view volume
    vertex_inside: NDArray[np.bool_]  # (V,) inside them all
    projected: NDArray[np.int32]  # (V, 2) fixed point (valid where vertex_inside)
    facing: list[int]  # faces turned to the camera
    box: tuple[float, float, float, float]  # screen box (infinite if it crosses the near plane)
    distance_m: float


class CameraRenderer:
    """Renders one camera of the world; build once per camera, call `render` per frame.

    It keeps per-frame scratch buffers, so one renderer is used by one thread at a time;
    every returned image is a new array.
    """

    def __init__(self, world: World, spec: CameraSpec, options: RenderOptions | None = None):
        self.world = world
        self.spec = spec
        self.options = options or RenderOptions()
        opts = self.options
        g = world.ground.down_m
        self._meshes = [obstacle_mesh(ob, g, opts.cylinder_segments) for ob in world.obstacles]
        self._distances = ObstacleDistances(world)
        counts = [len(m.vertices) for m in self._meshes]
        self._vertex_ends = np.cumsum(counts, dtype=np.int64)
        self._vertex_starts = self._vertex_ends - np.asarray(counts, dtype=np.int64)
        self._all_vertices = (np.vstack([m.vertices for m in self._meshes]) if self._meshes
                              else np.empty((0, 3)))
        # Each mesh's faces as rows of vertex indices (padded by repeating the last one).
        self._face_padded = [
            np.array([np.pad(face, (0, max(len(g) for g in m.faces) - len(face)), mode="edge")
                      for face in m.faces]) for m in self._meshes
        ]
        self._face_lists = [[face.tolist() for face in m.faces] for m in self._meshes]
        face_counts = [len(m.faces) for m in self._meshes]
        self._face_ends = np.cumsum(face_counts, dtype=np.int64)
        self._face_starts = self._face_ends - np.asarray(face_counts, dtype=np.int64)
        self._all_normals = (np.vstack([m.normals for m in self._meshes]) if self._meshes
                             else np.empty((0, 3)))
        self._all_anchors = (np.vstack([m.anchors for m in self._meshes]) if self._meshes
                             else np.empty((0, 3)))
        self._r_cb = spec.rotation_camera_from_body()
        self._planes_between: dict[tuple[int, int], tuple[FloatArray, float] | None] = {}
        texture_seed = opts.seed if opts.texture_seed is None else opts.texture_seed
        self._levels = ground_levels(opts.ground_texture_px, texture_seed, opts.ground_m_per_px)
        self._fine_texel_m = opts.ground_m_per_px
        self._period_m = opts.ground_texture_px * opts.ground_m_per_px
        mean = ground_texture(opts.ground_texture_px, texture_seed).reshape(-1, 3).mean(axis=0)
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
        rays = np.stack(np.broadcast_arrays(x_low[None, :], y_low[:, None], 1.0), axis=-1)
        self._rays_low = (rays / np.linalg.norm(rays, axis=-1, keepdims=True)).reshape(-1, 3)
        self._low_shape = (h_low, w_low, 3)
        # base = (1 - w) horizon + level (zenith - horizon), one product per frame. The sky
        # level ~ (-s)^(1/4) is softened over the first pixels above the horizon, where its
        # infinite slope would make the interpolated horizon band wavy.
        self._sky_softening = 0.25 * _LOW_RES_STEP_PX / f
        self._haze_terms = np.zeros((h_low * w_low, 2))
        self._haze_colours = np.vstack([_HORIZON_BGR, _ZENITH_BGR - _HORIZON_BGR])
        self._texture_buffer = np.empty((h, w, 3), dtype=np.uint8)
        self._row_end_inv_norm = 1.0 / np.sqrt(float(self._xn[0]) ** 2 + self._yn ** 2 + 1.0)
        self._weight_buffer = np.empty((h, w), dtype=np.uint8)
        self._weight3_buffer = np.empty((h, w, 3), dtype=np.uint8)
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
        visible = self._visible_meshes(cam, r_cn)
        for i in self._paint_order(cam, visible):
            self._draw_mesh(image, mask, i, visible[i])
        if self.options.exposure_s > 0.0 and body_rates_radps is not None:
            image = self._motion_blur(image, roll_rad, pitch_rad, yaw_rad, body_rates_radps)
        if self._noise_bank:
            pos, neg = self._noise_bank[int(self._rng.integers(len(self._noise_bank)))]
            cv2.add(image, pos, dst=image)
            cv2.subtract(image, neg, dst=image)
        return RenderedFrame(image_bgr=image, mask=mask, time_s=time_s)

    def _visible_meshes(self, cam: FloatArray, r_cn: FloatArray) -> dict[int, _MeshView]:
        """The obstacles to draw (not all outside one plane of the view volume, nearer than
        far_m), with their vertices in the camera frame and projected, from one product
        over every obstacle's vertices and faces."""
        if not self._meshes:
            return {}
        distances = self._distances.signed_distance_m(cam)
        cam_verts = (self._all_vertices - cam) @ r_cn.T
        side = cam_verts @ self._planes[:, :3].T + self._planes[:, 3]
        outside = side < 0.0
        culled = np.logical_and.reduceat(outside, self._vertex_starts, axis=0).any(axis=1)
        drawn = np.flatnonzero(~culled & (distances <= self.options.far_m))
        if len(drawn) == 0:
            return {}
        vertex_inside = ~outside.any(axis=1)
        in_front = ~outside[:, 0]
        f = self.spec.focal_px
        cx, cy = self.spec.principal_point_px
        depth = np.where(in_front, cam_verts[:, 2], 1.0)
        uv = np.column_stack([cx + f * cam_verts[:, 0] / depth, cy + f * cam_verts[:, 1] / depth])
        projected = np.round(uv * _SCALE).astype(np.int32)
        facing = np.einsum("ij,ij->i", self._all_normals, self._all_anchors - cam) < 0.0
        views = {}
        for i in drawn.tolist():
            lo, hi = int(self._vertex_starts[i]), int(self._vertex_ends[i])
            if in_front[lo:hi].all():
                box = (float(uv[lo:hi, 0].min()), float(uv[lo:hi, 1].min()),
                       float(uv[lo:hi, 0].max()), float(uv[lo:hi, 1].max()))
            else:
                box = (-math.inf, -math.inf, math.inf, math.inf)
            f_lo, f_hi = int(self._face_starts[i]), int(self._face_ends[i])
            views[i] = _MeshView(
                cam_verts=cam_verts[lo:hi], outside=outside[lo:hi],
                vertex_inside=vertex_inside[lo:hi], projected=projected[lo:hi],
                facing=np.flatnonzero(facing[f_lo:f_hi]).tolist(), box=box,
                distance_m=float(distances[i]),
            )
        return views

    def _background(
        self, cam: FloatArray, r_cn: FloatArray, with_mask: bool
    ) -> tuple[UInt8Array, UInt16Array | None]:
        """Sky, hazy ground and (if asked) the ground/sky mask.

        With s the NED down-component of a pixel's unit ray and d = h / s the distance to
        the ground along it, the frame is G w + B: G the warped ground texture, w =
        exp(-d / haze_distance_m) on ground nearer than far_m (0 elsewhere) and B the
        horizon colour times 1 - w on the ground and the sky gradient (horizon to zenith
        with about (-s)^(1/4), pale only near the horizon) above it. w and B are smooth, so they
        come from a coarse grid (cv2.resize); only the rows that see ground are warped and
        blended.
        """
        spec, opts = self.spec, self.options
        w_px, h_px = spec.width_px, spec.height_px
        height_m = max(self.world.ground.down_m - float(cam[2]), 1e-3)
        a, b, c = (float(v) for v in r_cn[:, 2])
        s = self._rays_low @ r_cn[:, 2]
        # Sky samples (s <= 0) get an infinite distance, hence no ground weight.
        distance = height_m / np.maximum(s, 1e-12)
        weight = np.exp(distance * (-1.0 / opts.haze_distance_m)) * (distance < opts.far_m)
        self._haze_terms[:, 0] = 1.0 - weight
        eps = self._sky_softening
        self._haze_terms[:, 1] = ((np.maximum(-s, 0.0) + eps) ** 0.25 - eps ** 0.25) / (
            (1.0 + eps) ** 0.25 - eps ** 0.25)
        base = (self._haze_terms @ self._haze_colours + 0.5).astype(np.uint8)
        image = cv2.resize(base.reshape(self._low_shape), (w_px, h_px),
                           interpolation=cv2.INTER_LINEAR)
        # Row v sees ground iff the down-component a x + b y + c is > 0 at an end of the row.
        row_max = max(a * float(self._xn[0]), a * float(self._xn[-1])) + b * self._yn + c
        ground_rows = np.flatnonzero(row_max > 0.0)
        if len(ground_rows):
            top, bottom = int(ground_rows[0]), int(ground_rows[-1]) + 1
            texture_rows = self._texture_buffer[top:bottom]
            self._warp_ground(texture_rows, top, bottom, cam, r_cn, height_m)
            weight_u8 = (255.0 * weight + 0.5).astype(np.uint8).reshape(self._low_shape[:2])
            cv2.resize(weight_u8, (w_px, h_px), dst=self._weight_buffer,
                       interpolation=cv2.INTER_LINEAR)
            weight_rows = self._weight3_buffer[top:bottom]
            cv2.merge([self._weight_buffer[top:bottom]] * 3, dst=weight_rows)
            cv2.multiply(texture_rows, weight_rows, dst=texture_rows, scale=1.0 / 255.0)
            roi = image[top:bottom]
            cv2.add(texture_rows, roi, dst=roi)
        mask = self._ground_mask(a, b, c) if with_mask else None
        return np.asarray(image, dtype=np.uint8), mask

    def _warp_ground(
        self, out: UInt8Array, top: int, bottom: int, cam: FloatArray, r_cn: FloatArray,
        height_m: float,
    ) -> None:
        """The ground texture in frame rows top..bottom-1, by the ground-plane homography
        H = K [r1 r2 t], in bands of rows: level k (fine first, from the bottom of the frame
        up) on the rows whose farthest pixel is nearer than the edge of its tiles and than
        d_k = (n T_k f sqrt(h))^(2/3), where the pixel footprint reaches n texels: at slant
        distance d a pixel steps d / f across the line of sight and d^2 / (f h) along it.
        """
        spec = self.spec
        f = spec.focal_px
        a, b, c = (float(v) for v in r_cn[:, 2])
        yn = self._yn[top:bottom]
        # Down-component of the unit rays at both ends of each row: the row's farthest pixel.
        s_far = np.minimum(
            (a * float(self._xn[0]) + b * yn + c) * self._row_end_inv_norm[top:bottom],
            (a * float(self._xn[-1]) + b * yn + c) * self._row_end_inv_norm[top:bottom],
        )
        period = self._period_m
        ground_down_m = self.world.ground.down_m
        r1 = bottom
        for k, level in enumerate(self._levels):
            if r1 <= top:
                break
            if k == len(self._levels) - 1:
                r0 = top
            else:
                d_max = min((_MAX_FOOTPRINT_TEXELS * level.texel_m * f * math.sqrt(height_m))
                            ** (2.0 / 3.0), level.reach_m)
                too_far = np.flatnonzero(s_far[: r1 - top] * d_max <= height_m)
                r0 = top + (int(too_far[-1]) + 1 if len(too_far) else 0)
                if r0 >= r1:
                    continue
            tiles = level.tiles
            # Texture origin on the period grid with the camera in the middle of the tiles.
            n0 = math.floor(float(cam[0]) / period - 0.5 * tiles + 0.5) * period
            e0 = math.floor(float(cam[1]) / period - 0.5 * tiles + 0.5) * period
            offset = level.centre_offset_texels * self._fine_texel_m
            t = r_cn @ (np.array([n0 + offset, e0 + offset, ground_down_m]) - cam)
            shift_rows = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, -float(r0)], [0.0, 0.0, 1.0]])
            homography = shift_rows @ self._intrinsics @ np.column_stack(
                [r_cn[:, 1] * level.texel_m, r_cn[:, 0] * level.texel_m, t]
            )
            cv2.warpPerspective(
                level.texture, homography, (spec.width_px, r1 - r0),
                dst=out[r0 - top : r1 - top], flags=cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_CONSTANT, borderValue=self._ground_mean,
            )
            r1 = r0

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
        poly = clip_polygon(frame, half_plane)
        fill_pixel_centres(mask, poly[:, :2], GROUND_ID)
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

    def _paint_order(self, cam: FloatArray, visible: dict[int, _MeshView]) -> list[int]:
        """Far-to-near order of the visible obstacles.

        Two separated convex objects are ordered by the side of their separating plane the
        camera is on (exact, unlike sorting by distance, for a long wall beside a pole);
        only pairs whose screen boxes overlap are compared, and cycles or touching objects
        fall back to the distance order.
        """
        ids = sorted(visible, key=lambda k: -visible[k].distance_m)
        if len(ids) < 2:
            return ids
        behind: dict[int, set[int]] = {i: set() for i in ids}  # i -> objects in front of i
        b = np.array([visible[i].box for i in ids])
        apart = ((b[:, None, 2] < b[None, :, 0]) | (b[None, :, 2] < b[:, None, 0])
                 | (b[:, None, 3] < b[None, :, 1]) | (b[None, :, 3] < b[:, None, 1]))
        for x, y in np.argwhere(np.triu(~apart, 1)).tolist():
            i, j = ids[x], ids[y]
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

    def _project_floats(self, pts_cam: list[list[float]]) -> NDArray[np.int32]:
        """`_project` on plain floats: the same IEEE operations in the same order (and
        round-half-even rounding), so the same fixed-point vertices."""
        f = self.spec.focal_px
        cx, cy = self.spec.principal_point_px
        return np.array([[round((cx + f * x / z) * _SCALE), round((cy + f * y / z) * _SCALE)]
                         for x, y, z in pts_cam], dtype=np.int32)

    def _draw_mesh(
        self,
        image: UInt8Array,
        mask: UInt16Array | None,
        index: int,
        view: _MeshView,
    ) -> None:
        mesh = self._meshes[index]
        # Only the planes some vertex is outside of can cut a face; a face with all its
        # vertices inside is drawn from the projected vertices as it is. The cut faces
        # (most of a post whose top leaves the frame) are clipped and projected on floats.
        cutting = self._planes[view.outside.any(axis=0)].tolist()
        outline = []
        face_inside = view.vertex_inside[self._face_padded[index]]
        whole = face_inside.all(axis=1).tolist()
        verts: list[list[float]] | None = None
        faces = self._face_lists[index]
        for k in view.facing:
            if whole[k]:
                pts = view.projected[mesh.faces[k]]
            else:
                if verts is None:
                    verts = view.cam_verts.tolist()
                poly = clip_polygon_floats([verts[v] for v in faces[k]], cutting)
                if len(poly) < 3:
                    continue
                pts = self._project_floats(poly)
            cv2.fillPoly(image, [pts], mesh.colors_bgr[k], cv2.LINE_8, _SHIFT)
            outline.append(pts)
        if mask is not None and outline:
            hull = np.asarray(cv2.convexHull(np.vstack(outline)), dtype=float).reshape(-1, 2)
            fill_pixel_centres(mask, hull / _SCALE, self.obstacle_id(index))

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
        poly = clip_polygon((corners - cam) @ r_cn.T, self._planes)
        if len(poly) < 3:
            return
        pts = self._project(poly)
        color = shade_bgr(target.color, np.array([0.0, 0.0, -1.0]))
        cv2.fillPoly(image, [pts], color, cv2.LINE_8, _SHIFT)
        if mask is not None:
            fill_pixel_centres(mask, pts.astype(float) / _SCALE, self.target_id(index))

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


def camera_position_ned(position_ned: FloatArray, roll_rad: float, pitch_rad: float,
                        yaw_rad: float, offset_body_m: FloatArray) -> FloatArray:
    """NED position of a camera mounted at `offset_body_m` (body frame) from the aircraft CG."""
    r_nb = rotation_ned_from_body(roll_rad, pitch_rad, yaw_rad)
    return np.asarray(np.asarray(position_ned, dtype=float) + r_nb @ np.asarray(offset_body_m),
                      dtype=float)
