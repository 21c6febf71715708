"""Scan lines of a depth map (seed eq 3.23) and the gap-choosing decision layers of
Algorithm 1 (constant altitude) and Algorithm 2 (several altitudes).

Scan line (eq 3.23, derived again). The obstacles at the aircraft's altitude are those whose
rays lie in the level plane through the aircraft; at an elevation offset epsilon (a climb or
descent of the path), the plane tilted up by epsilon about the level lateral axis. A plane
through the camera centre images to a straight line: with its normal n_c in the camera frame,
n_c . ((u - cx)/f, (v - cy)/f, 1) = 0. For a forward camera this is

    v(u) = cy - tan(phi) (u - cx) + f tan(theta - epsilon) / cos(phi)        (rows down)

Errata to the printed eq 3.23, y = tan(phi)(x - S_x/2) + S_y/2 - theta S_y/phi_V cos(phi):
its y runs up from the bottom row (so the signs of both terms flip for image rows), theta
S_y/phi_V is the small-angle form of f tan(theta), and the pitch offset, a perpendicular
distance f tan(theta) from the centre, meets the vertical through the centre at
f tan(theta) / cos(phi): the printed cos(phi) multiplies where it must divide. The code uses
the plane-normal form, exact for any camera mount.

Depth is range along the ray (m). A depth or time-to-collision map is built from the
detections: every pixel of a blob carries that obstacle's range estimate; for static obstacles
a time to collision tau converts to range as rho = tau V cos(eta) (from eq 3.4).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

from vision.camera import CameraSpec
from vision.frames import FloatArray, rotation_ned_from_body
from vision.geometry import bearing_elevation_from_pixels
from vision.messages import Blob


def scan_line_rows(
    spec: CameraSpec, roll_rad: float, pitch_rad: float, elevation_offset_rad: float = 0.0
) -> FloatArray:
    """Row v (float, pixel-centre coordinates) of the scan line at every column u = 0..W-1."""
    ce, se = math.cos(elevation_offset_rad), math.sin(elevation_offset_rad)
    normal_level = np.array([se, 0.0, ce])
    normal_body = rotation_ned_from_body(roll_rad, pitch_rad, 0.0).T @ normal_level
    n_c = spec.rotation_camera_from_body() @ normal_body
    if abs(n_c[1]) < 1e-9:
        raise ValueError("scan plane is vertical in the image (roll near 90 deg): no scan line")
    cx, cy = spec.principal_point_px
    f = spec.focal_px
    cols = np.arange(spec.width_px, dtype=float)
    rows: FloatArray = cy - f * (n_c[0] * (cols - cx) / f + n_c[2]) / n_c[1]
    return rows


@dataclass(frozen=True)
class ScanLine:
    """Depth samples along one scan line; columns whose row falls off the image are dropped."""

    elevation_offset_rad: float
    cols: FloatArray
    rows: FloatArray
    depth_m: FloatArray
    bearing_rad: FloatArray


def sample_scan_line(
    depth_map_m: FloatArray,
    spec: CameraSpec,
    roll_rad: float,
    pitch_rad: float,
    elevation_offset_rad: float = 0.0,
) -> ScanLine:
    """Read the depth map along the scan line (nearest row), with each sample's bearing."""
    if depth_map_m.shape != (spec.height_px, spec.width_px):
        raise ValueError(
            f"depth map shape {depth_map_m.shape} != camera {(spec.height_px, spec.width_px)}"
        )
    rows = scan_line_rows(spec, roll_rad, pitch_rad, elevation_offset_rad)
    cols = np.arange(spec.width_px, dtype=float)
    r_int = np.rint(rows)
    inside = (r_int >= 0) & (r_int < spec.height_px)
    cols, rows, r_int = cols[inside], rows[inside], r_int[inside].astype(int)
    depth = depth_map_m[r_int, cols.astype(int)].astype(float)
    if cols.size:
        bearing, _ = bearing_elevation_from_pixels(
            spec, np.column_stack([cols, rows]), roll_rad, pitch_rad
        )
    else:
        bearing = np.zeros(0)
    return ScanLine(elevation_offset_rad, cols, rows, depth, bearing)


@dataclass(frozen=True)
class ScanObstacle:
    """A run of near samples on a scan line: edge bearings and the nearest depth."""

    left_bearing_rad: float
    right_bearing_rad: float
    range_m: float

    def edge_points(self) -> tuple[FloatArray, FloatArray]:
        """Left and right edge points (forward, right) in metres in the heading frame."""
        r = self.range_m
        left = np.array([r * math.cos(self.left_bearing_rad), r * math.sin(self.left_bearing_rad)])
        right = np.array(
            [r * math.cos(self.right_bearing_rad), r * math.sin(self.right_bearing_rad)]
        )
        return left, right


def obstacles_on_line(scan: ScanLine, safe_distance_m: float) -> list[ScanObstacle]:
    """Alg. 1 line 4: contiguous runs of samples nearer than safe_distance_m, left to right."""
    near = np.isfinite(scan.depth_m) & (scan.depth_m > 0) & (scan.depth_m < safe_distance_m)
    out: list[ScanObstacle] = []
    i, n = 0, len(near)
    while i < n:
        if not near[i]:
            i += 1
            continue
        j = i
        while j + 1 < n and near[j + 1] and scan.cols[j + 1] == scan.cols[j] + 1:
            j += 1
        out.append(
            ScanObstacle(
                float(scan.bearing_rad[i]),
                float(scan.bearing_rad[j]),
                float(np.min(scan.depth_m[i : j + 1])),
            )
        )
        i = j + 1
    return out


class DecisionKind(Enum):
    CLEAR = "clear"  # nothing in the path: keep following the waypoint path (Alg. 1 line 14)
    AVOID = "avoid"  # fly through the chosen gap
    NO_GAP = "no_gap"  # Alg. 2 line 27: maximum roll and maximum climb


@dataclass(frozen=True)
class Gap:
    """The chosen midpoint m between two (pseudo-)obstacles and the edges that bound it."""

    midpoint_bearing_rad: float
    midpoint_range_m: float
    width_m: float
    elevation_offset_rad: float
    left: ScanObstacle
    right: ScanObstacle
    cost: float


@dataclass(frozen=True)
class Decision:
    kind: DecisionKind
    gap: Gap | None = None


@dataclass(frozen=True)
class GapConfig:
    """Alg. 1 data: minimum horizontal separation delta_d_hmin, safe distance d_min, the half
    width of the swept corridor, and where pseudo obstacles go (lateral offset beyond the
    outermost edges, so the gap next to them is pseudo_offset_m wide)."""

    min_separation_m: float = 8.0
    safe_distance_m: float = 70.0
    corridor_half_width_m: float = 3.0
    pseudo_offset_m: float = 16.0
    max_pitch_change_rad: float = math.radians(15.0)

    def __post_init__(self) -> None:
        for name in ("min_separation_m", "safe_distance_m", "corridor_half_width_m",
                     "pseudo_offset_m", "max_pitch_change_rad"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"GapConfig.{name} must be finite and > 0, got {value}")


def blocks_path(obstacle: ScanObstacle, corridor_half_width_m: float) -> bool:
    """Alg. 1 line 5: does the obstacle's lateral extent overlap the corridor ahead?"""
    left, right = obstacle.edge_points()
    ahead = left[0] > 0 or right[0] > 0
    return bool(ahead and left[1] < corridor_half_width_m and right[1] > -corridor_half_width_m)


def _pseudo(obstacle: ScanObstacle, lateral_m: float, left_side: bool) -> ScanObstacle:
    left, right = obstacle.edge_points()
    edge = left if left_side else right
    point = edge + np.array([0.0, lateral_m])
    bearing = math.atan2(point[1], point[0])
    rng = float(np.hypot(point[0], point[1]))
    return ScanObstacle(bearing, bearing, rng)


def candidate_gaps(
    obstacles: list[ScanObstacle], config: GapConfig, elevation_offset_rad: float = 0.0
) -> list[Gap]:
    """Alg. 1 lines 6-10: gaps between consecutive obstacles, pseudo obstacles at both ends.

    Cost is 2 |theta_m| + |eta_m| (Alg. 2 line 18) with theta_m the elevation offset of the
    line; Alg. 1's "eta_mi < eta_m" compares magnitudes (the smallest heading change).
    """
    if not obstacles:
        return []
    ordered = sorted(obstacles, key=lambda o: o.left_bearing_rad)
    ordered = [
        _pseudo(ordered[0], -config.pseudo_offset_m, left_side=True),
        *ordered,
        _pseudo(ordered[-1], config.pseudo_offset_m, left_side=False),
    ]
    gaps: list[Gap] = []
    for a, b in itertools.pairwise(ordered):
        _, a_right = a.edge_points()
        b_left, _ = b.edge_points()
        width = float(np.hypot(*(b_left - a_right)))
        mid = (a_right + b_left) / 2.0
        eta_m = math.atan2(mid[1], mid[0])
        gaps.append(
            Gap(
                midpoint_bearing_rad=eta_m,
                midpoint_range_m=float(np.hypot(mid[0], mid[1])),
                width_m=width,
                elevation_offset_rad=elevation_offset_rad,
                left=a,
                right=b,
                cost=2.0 * abs(elevation_offset_rad) + abs(eta_m),
            )
        )
    return gaps


def decide_constant_altitude(
    depth_map_m: FloatArray, spec: CameraSpec, roll_rad: float, pitch_rad: float,
    config: GapConfig,
) -> Decision:
    """Seed Algorithm 1 on the level scan line."""
    scan = sample_scan_line(depth_map_m, spec, roll_rad, pitch_rad)
    obstacles = obstacles_on_line(scan, config.safe_distance_m)
    if not any(blocks_path(o, config.corridor_half_width_m) for o in obstacles):
        return Decision(DecisionKind.CLEAR)
    feasible = [g for g in candidate_gaps(obstacles, config) if g.width_m > config.min_separation_m]
    if not feasible:
        return Decision(DecisionKind.NO_GAP)
    return Decision(DecisionKind.AVOID, min(feasible, key=lambda g: g.cost))


def decide_variable_altitude(
    depth_map_m: FloatArray,
    spec: CameraSpec,
    roll_rad: float,
    pitch_rad: float,
    elevation_offsets_rad: tuple[float, ...],
    config: GapConfig,
) -> Decision:
    """Seed Algorithm 2: scan lines at several elevation offsets, cost 2 theta_m + eta_m.

    A line with nothing in its path offers the straight-ahead midpoint at cost 2 |theta_m|.
    No feasible midpoint on any line within max_pitch_change_rad -> NO_GAP (max roll and
    max climb, line 27).
    """
    if 0.0 not in elevation_offsets_rad:
        elevation_offsets_rad = (0.0, *elevation_offsets_rad)
    lines = [
        sample_scan_line(depth_map_m, spec, roll_rad, pitch_rad, e) for e in elevation_offsets_rad
    ]
    per_line = [obstacles_on_line(s, config.safe_distance_m) for s in lines]
    level = per_line[elevation_offsets_rad.index(0.0)]
    if not any(blocks_path(o, config.corridor_half_width_m) for o in level):
        return Decision(DecisionKind.CLEAR)
    best: Gap | None = None
    for scan, obstacles in zip(lines, per_line, strict=True):
        e = scan.elevation_offset_rad
        if abs(e) >= config.max_pitch_change_rad:
            continue
        if not any(blocks_path(o, config.corridor_half_width_m) for o in obstacles):
            free = ScanObstacle(0.0, 0.0, config.safe_distance_m)
            candidates = [Gap(0.0, config.safe_distance_m, math.inf, e, free, free, 2.0 * abs(e))]
        else:
            candidates = [
                g for g in candidate_gaps(obstacles, config, e)
                if g.width_m > config.min_separation_m
            ]
        for g in candidates:
            if best is None or g.cost < best.cost:
                best = g
    if best is None:
        return Decision(DecisionKind.NO_GAP)
    return Decision(DecisionKind.AVOID, best)


def depth_map_from_blobs(
    spec: CameraSpec, blobs: tuple[Blob, ...], ranges_m: tuple[float, ...]
) -> FloatArray:
    """Depth map (H, W): +inf everywhere but the blobs' pixels, which carry their range."""
    if len(blobs) != len(ranges_m):
        raise ValueError(f"{len(blobs)} blobs but {len(ranges_m)} ranges")
    depth = np.full((spec.height_px, spec.width_px), np.inf)
    for blob, rng in zip(blobs, ranges_m, strict=True):
        if not (math.isfinite(rng) and rng > 0):
            raise ValueError(f"obstacle range must be finite and > 0, got {rng}")
        px = blob.pixels_uv.astype(int)
        inside = (px[:, 0] >= 0) & (px[:, 0] < spec.width_px) & (px[:, 1] >= 0) & (
            px[:, 1] < spec.height_px
        )
        px = px[inside]
        depth[px[:, 1], px[:, 0]] = np.minimum(depth[px[:, 1], px[:, 0]], rng)
    return depth


def depth_from_time_to_collision(
    ttc_map_s: FloatArray, airspeed_mps: float, spec: CameraSpec, roll_rad: float,
    pitch_rad: float,
) -> FloatArray:
    """Depth map from a time-to-collision map for static obstacles: rho = tau V cos(eta)."""
    if ttc_map_s.shape != (spec.height_px, spec.width_px):
        raise ValueError("time-to-collision map does not match the camera size")
    if not (math.isfinite(airspeed_mps) and airspeed_mps > 0):
        raise ValueError(f"airspeed must be finite and > 0, got {airspeed_mps}")
    vv, uu = np.mgrid[0 : spec.height_px, 0 : spec.width_px]
    bearing, _ = bearing_elevation_from_pixels(
        spec, np.column_stack([uu.ravel(), vv.ravel()]).astype(float), roll_rad, pitch_rad
    )
    closing = airspeed_mps * np.cos(bearing.reshape(ttc_map_s.shape))
    with np.errstate(invalid="ignore"):
        depth = np.where(
            np.isfinite(ttc_map_s) & (ttc_map_s > 0) & (closing > 0), ttc_map_s * closing, np.inf
        )
    return np.asarray(depth, dtype=np.float64)
