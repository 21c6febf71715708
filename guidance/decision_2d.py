"""Constant-altitude decision layer: seed Algorithm 1 on the scan line of eq 3.23.

A scan line is the row of the depth map that looks at the aircraft's own altitude, with
roll and pitch removed; it arrives here as depths per bearing. Its image geometry and the
depth map it reads are vision's (`vision.scan.scan_line_rows`, `sample_scan_line`);
`scan_line_from_samples` turns vision's samples into this layer's `ScanLine`.

Algorithm 1: mark samples nearer than the safe distance d_min as obstacle, group them
into obstacles, and act only if one of them is on the current path. Then insert
pseudo-obstacles beside the outermost obstacles, and fly between the pair whose gap needs
the smallest heading change and is wider than delta_d_hmin. The pair is handed to the
two-obstacle law (seed 3.3).

Deviations from the printed algorithm: line 10 compares eta_mi < eta_m, which would
prefer any gap far to the left; the text asks for the smallest heading change, so the
comparison is on |eta_mi|. A gap whose midpoint lies beyond max_gap_bearing_rad cannot be
flown by the two-obstacle law (both points must stay in view), so it is not a candidate;
when no candidate remains (an obstacle wall filling the view) the layer returns the
stated fallback: maximum roll toward the nearer outer edge and a request to climb.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

from guidance.messages import EdgeEstimate, require_finite, require_positive
from guidance.two_obstacles import TwoObstacleGains, two_obstacle_command
from vision.frames import FloatArray
from vision.scan import SampledScanLine


@dataclass(frozen=True)
class ScanLine:
    """Depths (m) per bearing (rad, ascending, positive right) along one scan line.

    np.inf means no return; NaN (invalid depth pixels) is read as no return too. Negative
    depths are refused. elevation_rad is the line's angle above the horizontal (the 3-D
    layer's theta_mi; its eta_theta is elevation_rad - pitch); 0 for the level line.
    """

    bearings_rad: FloatArray
    depths_m: FloatArray
    elevation_rad: float = 0.0

    def __post_init__(self) -> None:
        b = np.asarray(self.bearings_rad, dtype=np.float64)
        d = np.asarray(self.depths_m, dtype=np.float64)
        if b.ndim != 1 or b.shape != d.shape or b.size < 2:
            raise ValueError(
                f"bearings_rad and depths_m must be 1-D of equal length >= 2, got "
                f"{b.shape} and {d.shape}"
            )
        if not np.all(np.isfinite(b)) or np.any(np.diff(b) <= 0.0):
            raise ValueError("bearings_rad must be finite and strictly ascending")
        if np.any(np.abs(b) >= math.pi / 2):
            raise ValueError("bearings_rad must lie in (-pi/2, pi/2)")
        if np.any(d < 0.0):
            raise ValueError("depths_m must be >= 0 (np.inf for no return)")
        require_finite("elevation_rad", self.elevation_rad)
        object.__setattr__(self, "bearings_rad", b)
        object.__setattr__(self, "depths_m", np.where(np.isnan(d), np.inf, d))


def scan_line_from_samples(samples: SampledScanLine) -> ScanLine:
    """This layer's `ScanLine` from the depths vision sampled along a scan line of the image.

    `vision.scan.sample_scan_line` reads a depth map along the exact eq 3.23 line and
    gives each sample's bearing; its elevation offset becomes elevation_rad. ScanLine's
    ValueError comes through when fewer than two samples lie in the frame, or when the
    bearings do not ascend left to right (a camera rolled past 90 deg).
    """
    return ScanLine(samples.bearing_rad, samples.depth_m, samples.elevation_offset_rad)


@dataclass(frozen=True)
class Obstacle:
    """A run of scan-line samples nearer than d_min: its edge points and nearest depth."""

    left: EdgeEstimate
    right: EdgeEstimate
    nearest_m: float
    pseudo: bool = False


@dataclass(frozen=True)
class Gap:
    """The space between two neighbouring obstacles' facing edges."""

    left: EdgeEstimate
    right: EdgeEstimate
    width_m: float
    midpoint_bearing_rad: float
    midpoint_range_m: float


@dataclass(frozen=True)
class DecisionConfig:
    """Data of Algorithm 1 plus the limits the law needs.

    safe_distance_m (d_min): nearer samples are obstacles. min_gap_m (delta_d_hmin): the
    narrowest gap worth flying. path_clearance_m: the current path is blocked when it
    passes an obstacle sample closer than this. pseudo_offset_m: how far beside the
    outermost obstacle edge a pseudo-obstacle is placed (> min_gap_m, so the outer gaps
    qualify on width). max_gap_bearing_rad: the widest midpoint bearing the law may fly.
    """

    safe_distance_m: float = 60.0
    min_gap_m: float = 8.0
    path_clearance_m: float = 6.0
    pseudo_offset_m: float = 20.0
    max_gap_bearing_rad: float = math.radians(30.0)
    roll_limit_rad: float = math.radians(35.0)

    def __post_init__(self) -> None:
        for name in (
            "safe_distance_m",
            "min_gap_m",
            "path_clearance_m",
            "pseudo_offset_m",
            "max_gap_bearing_rad",
            "roll_limit_rad",
        ):
            require_positive(name, getattr(self, name))
        if self.pseudo_offset_m <= self.min_gap_m:
            raise ValueError(
                f"pseudo_offset_m ({self.pseudo_offset_m}) must exceed min_gap_m "
                f"({self.min_gap_m}), or the outer gaps could never be chosen"
            )
        if self.max_gap_bearing_rad >= math.pi / 2 or self.roll_limit_rad >= math.pi / 2:
            raise ValueError("max_gap_bearing_rad and roll_limit_rad must be < pi/2")


def _point(edge: EdgeEstimate) -> tuple[float, float]:
    return edge.range_m * math.cos(edge.bearing_rad), edge.range_m * math.sin(edge.bearing_rad)


def _edge_from_point(x_m: float, y_m: float) -> EdgeEstimate:
    return EdgeEstimate(math.hypot(x_m, y_m), math.atan2(y_m, x_m))


def find_obstacles(line: ScanLine, safe_distance_m: float) -> list[Obstacle]:
    """Runs of consecutive samples with depth <= safe_distance_m, left to right."""
    near = line.depths_m <= safe_distance_m
    obstacles: list[Obstacle] = []
    i, n = 0, near.size
    while i < n:
        if not near[i]:
            i += 1
            continue
        j = i
        while j + 1 < n and near[j + 1]:
            j += 1
        obstacles.append(
            Obstacle(
                EdgeEstimate(float(line.depths_m[i]), float(line.bearings_rad[i])),
                EdgeEstimate(float(line.depths_m[j]), float(line.bearings_rad[j])),
                float(np.min(line.depths_m[i : j + 1])),
            )
        )
        i = j + 1
    return obstacles


def path_blocked(
    line: ScanLine, safe_distance_m: float, path_bearing_rad: float, clearance_m: float
) -> bool:
    """Whether the ray along path_bearing_rad passes within clearance_m of a near sample."""
    near = line.depths_m <= safe_distance_m
    rel = line.bearings_rad[near] - path_bearing_rad
    depth = line.depths_m[near]
    along = depth * np.cos(rel)
    lateral = np.abs(depth * np.sin(rel))
    return bool(np.any((along > 0.0) & (lateral < clearance_m)))


def with_pseudo_obstacles(obstacles: list[Obstacle], offset_m: float) -> list[Obstacle]:
    """Obstacles with a pseudo-obstacle offset_m beside the outer edge of each outermost one.

    The pseudo point sits at the outer edge's depth, offset_m perpendicular to its line of
    sight (Algorithm 1 line 6: "to the left of and depth of leftmost obstacle").
    """
    if not obstacles:
        return []

    def beside(edge: EdgeEstimate, sign: float) -> EdgeEstimate:
        x, y = _point(edge)
        nx, ny = -math.sin(edge.bearing_rad), math.cos(edge.bearing_rad)
        p = _edge_from_point(x + sign * offset_m * nx, y + sign * offset_m * ny)
        return p

    left_pseudo = beside(obstacles[0].left, -1.0)
    right_pseudo = beside(obstacles[-1].right, 1.0)
    return [
        Obstacle(left_pseudo, left_pseudo, left_pseudo.range_m, pseudo=True),
        *obstacles,
        Obstacle(right_pseudo, right_pseudo, right_pseudo.range_m, pseudo=True),
    ]


def gaps_between(obstacles: list[Obstacle]) -> list[Gap]:
    """Every gap between neighbouring obstacles: width and midpoint (Alg 1 lines 8-10)."""
    gaps = []
    for a, b in itertools.pairwise(obstacles):
        xa, ya = _point(a.right)
        xb, yb = _point(b.left)
        mid = _edge_from_point(0.5 * (xa + xb), 0.5 * (ya + yb))
        width = math.hypot(xb - xa, yb - ya)
        gaps.append(Gap(a.right, b.left, width, mid.bearing_rad, mid.range_m))
    return gaps


def choose_gap(gaps: list[Gap], config: DecisionConfig) -> Gap | None:
    """The gap wider than min_gap_m with the smallest |midpoint bearing| that can be flown."""
    best: Gap | None = None
    for gap in gaps:
        if gap.width_m <= config.min_gap_m:
            continue
        if abs(gap.midpoint_bearing_rad) > config.max_gap_bearing_rad:
            continue
        if best is None or abs(gap.midpoint_bearing_rad) < abs(best.midpoint_bearing_rad):
            best = gap
    return best


class DecisionMode(Enum):
    """MISSION: path clear, follow the waypoints. GAP: fly the chosen gap. NO_GAP: fallback."""

    MISSION = "mission"
    GAP = "gap"
    NO_GAP = "no_gap"


@dataclass(frozen=True)
class Decision2D:
    """Outcome of Algorithm 1. roll_rad is None in MISSION; climb is requested in NO_GAP."""

    mode: DecisionMode
    roll_rad: float | None
    gap: Gap | None
    obstacles: tuple[Obstacle, ...]
    climb_requested: bool
    acos_clamped: bool = False


def fallback_roll_rad(obstacles: list[Obstacle], roll_limit_rad: float) -> float:
    """Maximum roll toward the outer edge nearer the optical axis (ties turn right)."""
    left_edge = obstacles[0].left.bearing_rad
    right_edge = obstacles[-1].right.bearing_rad
    return -roll_limit_rad if abs(left_edge) < abs(right_edge) else roll_limit_rad


def decide_2d(
    line: ScanLine,
    path_bearing_rad: float,
    config: DecisionConfig,
    law_gains: TwoObstacleGains,
) -> Decision2D:
    """Seed Algorithm 1 on one level scan line; roll from the two-obstacle law (3.20).

    path_bearing_rad is the direction the mission wants to fly, relative to the optical
    axis (0 when the waypoint tracker is flying straight at its target).
    """
    require_finite("path_bearing_rad", path_bearing_rad)
    obstacles = find_obstacles(line, config.safe_distance_m)
    if not obstacles or not path_blocked(
        line, config.safe_distance_m, path_bearing_rad, config.path_clearance_m
    ):
        return Decision2D(DecisionMode.MISSION, None, None, tuple(obstacles), False)
    gap = choose_gap(gaps_between(with_pseudo_obstacles(obstacles, config.pseudo_offset_m)), config)
    if gap is None:
        roll = fallback_roll_rad(obstacles, config.roll_limit_rad)
        return Decision2D(DecisionMode.NO_GAP, roll, None, tuple(obstacles), True)
    cmd = two_obstacle_command(gap.left, gap.right, law_gains)
    roll = min(max(cmd.roll_rad, -config.roll_limit_rad), config.roll_limit_rad)
    return Decision2D(
        DecisionMode.GAP, roll, gap, tuple(obstacles), False, acos_clamped=cmd.acos_clamped
    )
