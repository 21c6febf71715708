"""Dubins paths between planar poses with a minimum turn radius (seed 5.4.1, ref [77]).

A Dubins path is the shortest curve of bounded curvature joining two poses; it is one of six
words made of turns of radius R (L = left, R = right) and a straight (S): LSL, LSR, RSL, RSR,
RLR, LRL.  The seed assumes "all paths flown by MAVs between targets are Dubins paths" and
treats each turn and each line as a separate waypoint segment; that is what `DubinsChain`
represents: a route of several Dubins paths flown at constant speed, sampled in time.

Frames: NED, horizontal plane only.  A pose is (north_m, east_m, heading_rad), heading measured
from north, positive clockwise (towards east).  A right turn increases the heading, so its
signed curvature is +1/R; a left turn has -1/R.  The word formulas are derived in a
"math" frame (x = east, y = north, angle theta = pi/2 - heading, counter-clockwise), in which a
left turn is counter-clockwise; the mapping is exact and done in one place (`_to_math`).

Derivation of the word lengths (normalised by R, d = distance / R, alpha and beta the start and
end angles relative to the chord): each CSC word follows from the tangent between the two turn
circles, each CCC word from the triangle of the three circle centres (law of cosines: the
middle arc is 2 pi - acos((6 - d^2 + 2 cos(alpha - beta) +- 2 d (sin alpha - sin beta)) / 8)).
Every formula is checked in the tests by integrating the segments and comparing the endpoint
with the requested pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

import numpy as np
from numpy.typing import NDArray

from vision.frames import FloatArray

_TWO_PI = 2.0 * math.pi
# A word whose squared straight length or acos argument is off by less than this is accepted:
# it is the tangent case where two circles touch, and rounding must not discard it.
_FEASIBILITY_TOL = 1e-10
_ANGLE_SNAP = 1e-9


class DubinsWord(Enum):
    """The six Dubins words; the value is the segment types (L, S, R) in flight order."""

    LSL = "LSL"
    LSR = "LSR"
    RSL = "RSL"
    RSR = "RSR"
    RLR = "RLR"
    LRL = "LRL"

    @property
    def curvature_signs(self) -> tuple[float, float, float]:
        """Signed unit curvature of each segment in NED: right +1, left -1, straight 0."""
        sign = {"L": -1.0, "S": 0.0, "R": 1.0}
        return (sign[self.value[0]], sign[self.value[1]], sign[self.value[2]])


WORDS: tuple[DubinsWord, ...] = tuple(DubinsWord)


@dataclass(frozen=True)
class Pose:
    """A planar NED pose: position (north_m, east_m) and heading_rad (from north, clockwise)."""

    north_m: float
    east_m: float
    heading_rad: float

    def __post_init__(self) -> None:
        for name in ("north_m", "east_m", "heading_rad"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"Pose.{name} must be finite, got {getattr(self, name)!r}")

    def as_array(self) -> FloatArray:
        """The pose as a float array [north_m, east_m, heading_rad]."""
        return np.array([self.north_m, self.east_m, self.heading_rad], dtype=np.float64)


def _check_radius(turn_radius_m: float) -> None:
    if not (math.isfinite(turn_radius_m) and turn_radius_m > 0.0):
        raise ValueError(f"turn_radius_m must be finite and positive, got {turn_radius_m!r}")


def _mod2pi(angle: FloatArray) -> FloatArray:
    # An angle a rounding error below zero must read as no turn, not as a full circle.
    out: FloatArray = np.mod(angle, _TWO_PI)
    out = np.where(out > _TWO_PI - _ANGLE_SNAP, 0.0, out)
    return out


def _to_math(
    start: FloatArray, end: FloatArray, turn_radius_m: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Normalised chord length d and chord-relative start/end angles (alpha, beta)."""
    dx = end[:, 1] - start[:, 1]
    dy = end[:, 0] - start[:, 0]
    d = np.hypot(dx, dy) / turn_radius_m
    chord = np.arctan2(dy, dx)
    alpha = _mod2pi((0.5 * math.pi - start[:, 2]) - chord)
    beta = _mod2pi((0.5 * math.pi - end[:, 2]) - chord)
    return d, alpha, beta


def dubins_word_segments(
    start: FloatArray, end: FloatArray, turn_radius_m: float
) -> FloatArray:
    """Segment lengths in metres of all six words for N pose pairs, shape (N, 6, 3).

    `start` and `end` are (N, 3) arrays of [north_m, east_m, heading_rad].  An infeasible word
    has all three lengths set to +inf.  Words are in the order of `WORDS`.
    """
    _check_radius(turn_radius_m)
    start = np.atleast_2d(np.asarray(start, dtype=np.float64))
    end = np.atleast_2d(np.asarray(end, dtype=np.float64))
    if start.shape != end.shape or start.shape[-1] != 3:
        raise ValueError(f"start and end must both be (N, 3), got {start.shape} and {end.shape}")
    if not (np.all(np.isfinite(start)) and np.all(np.isfinite(end))):
        raise ValueError("start and end poses must be finite")
    d, a, b = _to_math(start, end, turn_radius_m)
    sa, ca, sb, cb = np.sin(a), np.cos(a), np.sin(b), np.cos(b)
    cab = np.cos(a - b)
    n = d.shape[0]
    out = np.full((n, 6, 3), np.inf)

    with np.errstate(invalid="ignore"):
        # LSL
        p2 = 2.0 + d * d - 2.0 * cab + 2.0 * d * (sa - sb)
        ok = p2 >= -_FEASIBILITY_TOL
        tmp = np.arctan2(cb - ca, d + sa - sb)
        seg = np.stack([_mod2pi(tmp - a), np.sqrt(np.maximum(p2, 0.0)), _mod2pi(b - tmp)], -1)
        out[ok, 0] = seg[ok]
        # LSR
        p2 = -2.0 + d * d + 2.0 * cab + 2.0 * d * (sa + sb)
        ok = p2 >= -_FEASIBILITY_TOL
        p = np.sqrt(np.maximum(p2, 0.0))
        tmp = np.arctan2(-ca - cb, d + sa + sb) - np.arctan2(-2.0, p)
        seg = np.stack([_mod2pi(tmp - a), p, _mod2pi(tmp - b)], -1)
        out[ok, 1] = seg[ok]
        # RSL
        p2 = -2.0 + d * d + 2.0 * cab - 2.0 * d * (sa + sb)
        ok = p2 >= -_FEASIBILITY_TOL
        p = np.sqrt(np.maximum(p2, 0.0))
        tmp = np.arctan2(ca + cb, d - sa - sb) - np.arctan2(2.0, p)
        seg = np.stack([_mod2pi(a - tmp), p, _mod2pi(b - tmp)], -1)
        out[ok, 2] = seg[ok]
        # RSR
        p2 = 2.0 + d * d - 2.0 * cab + 2.0 * d * (sb - sa)
        ok = p2 >= -_FEASIBILITY_TOL
        tmp = np.arctan2(ca - cb, d - sa + sb)
        seg = np.stack([_mod2pi(a - tmp), np.sqrt(np.maximum(p2, 0.0)), _mod2pi(tmp - b)], -1)
        out[ok, 3] = seg[ok]
        # RLR
        c = (6.0 - d * d + 2.0 * cab + 2.0 * d * (sa - sb)) / 8.0
        ok = np.abs(c) <= 1.0 + _FEASIBILITY_TOL
        p = _mod2pi(_TWO_PI - np.arccos(np.clip(c, -1.0, 1.0)))
        t = _mod2pi(a - np.arctan2(ca - cb, d - sa + sb) + 0.5 * p)
        seg = np.stack([t, p, _mod2pi(a - b - t + p)], -1)
        out[ok, 4] = seg[ok]
        # LRL
        c = (6.0 - d * d + 2.0 * cab + 2.0 * d * (sb - sa)) / 8.0
        ok = np.abs(c) <= 1.0 + _FEASIBILITY_TOL
        p = _mod2pi(_TWO_PI - np.arccos(np.clip(c, -1.0, 1.0)))
        t = _mod2pi(-a + np.arctan2(-ca + cb, d + sa - sb) + 0.5 * p)
        seg = np.stack([t, p, _mod2pi(b - a - t + p)], -1)
        out[ok, 5] = seg[ok]
    # Angles in [0, 2 pi) times R are arc lengths; the straight is already normalised by R.
    result: FloatArray = out * turn_radius_m
    return result


def shortest_dubins_batch(
    start: FloatArray, end: FloatArray, turn_radius_m: float
) -> tuple[NDArray[np.int64], FloatArray]:
    """Shortest word index (into `WORDS`) and its (N, 3) segment lengths for N pose pairs."""
    segs = dubins_word_segments(start, end, turn_radius_m)
    total = segs.sum(axis=2)
    best = np.argmin(total, axis=1).astype(np.int64)
    return best, segs[np.arange(segs.shape[0]), best]


@dataclass(frozen=True)
class DubinsPath:
    """One Dubins path: a start pose, a word, three segment lengths (m) and the turn radius."""

    start: Pose
    word: DubinsWord
    segment_lengths_m: tuple[float, float, float]
    turn_radius_m: float

    def __post_init__(self) -> None:
        _check_radius(self.turn_radius_m)
        if len(self.segment_lengths_m) != 3 or not all(
            math.isfinite(s) and s >= 0.0 for s in self.segment_lengths_m
        ):
            raise ValueError(
                f"segment_lengths_m must be three finite non-negative lengths, "
                f"got {self.segment_lengths_m!r}"
            )

    @property
    def length_m(self) -> float:
        """Total path length in metres."""
        return float(sum(self.segment_lengths_m))

    def poses_at_distances(self, distances_m: FloatArray) -> FloatArray:
        """Poses (N, 3) [north, east, heading] at arc lengths along the path (clipped to it)."""
        return DubinsChain((self,)).poses_at_distances(distances_m)

    @property
    def end_pose(self) -> Pose:
        """The pose reached at the end of the path."""
        n, e, h = self.poses_at_distances(np.array([self.length_m]))[0]
        return Pose(float(n), float(e), float(math.remainder(h, _TWO_PI)))


def _as_pose_arrays(start: Pose, end: Pose) -> tuple[FloatArray, FloatArray]:
    return start.as_array()[None, :], end.as_array()[None, :]


def dubins_path(
    start: Pose, end: Pose, turn_radius_m: float, word: DubinsWord
) -> DubinsPath | None:
    """The path of the given word from `start` to `end`, or None when that word is infeasible."""
    s, e = _as_pose_arrays(start, end)
    segs = dubins_word_segments(s, e, turn_radius_m)[0, WORDS.index(word)]
    if not np.all(np.isfinite(segs)):
        return None
    return DubinsPath(start, word, (float(segs[0]), float(segs[1]), float(segs[2])), turn_radius_m)


def all_dubins_paths(start: Pose, end: Pose, turn_radius_m: float) -> list[DubinsPath]:
    """Every feasible word's path from `start` to `end` (between four and six of them)."""
    paths = [dubins_path(start, end, turn_radius_m, w) for w in WORDS]
    return [p for p in paths if p is not None]


def shortest_dubins_path(start: Pose, end: Pose, turn_radius_m: float) -> DubinsPath:
    """The shortest of the six Dubins words from `start` to `end`."""
    s, e = _as_pose_arrays(start, end)
    best, segs = shortest_dubins_batch(s, e, turn_radius_m)
    seg = segs[0]
    return DubinsPath(
        start, WORDS[int(best[0])], (float(seg[0]), float(seg[1]), float(seg[2])), turn_radius_m
    )


@dataclass(frozen=True)
class DubinsChain:
    """Consecutive Dubins paths flown end to end; positions by arc length or by time.

    Internally the chain is flattened into straight/arc segments, each with its start pose,
    signed curvature and cumulative start distance, so that sampling at many times is one
    vectorised evaluation (no Python loop over samples).
    """

    paths: tuple[DubinsPath, ...]
    _starts: FloatArray = field(init=False, repr=False, compare=False)
    _curvature: FloatArray = field(init=False, repr=False, compare=False)
    _cum: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.paths:
            raise ValueError("a DubinsChain needs at least one path")
        radius = np.array([p.turn_radius_m for p in self.paths])
        starts = np.array([p.start.as_array() for p in self.paths])
        words = np.array([WORDS.index(p.word) for p in self.paths], dtype=np.int64)
        lengths = np.array([p.segment_lengths_m for p in self.paths], dtype=np.float64)
        seg_starts, curvature = segment_table(starts, words, lengths, radius)
        object.__setattr__(self, "_starts", seg_starts.reshape(-1, 3))
        object.__setattr__(self, "_curvature", curvature.reshape(-1))
        object.__setattr__(
            self, "_cum", np.concatenate([[0.0], np.cumsum(lengths.reshape(-1))])
        )

    @property
    def length_m(self) -> float:
        """Total length of the chain in metres."""
        return float(self._cum[-1])

    def poses_at_distances(self, distances_m: FloatArray) -> FloatArray:
        """Poses (N, 3) at arc lengths `distances_m`, clipped to [0, length_m]."""
        return poses_on_segments(self._starts, self._curvature, self._cum, distances_m)

    def positions_at_times(self, times_s: FloatArray, speed_mps: float) -> FloatArray:
        """Positions (N, 2) [north, east] at times from the chain start flown at `speed_mps`."""
        if not (math.isfinite(speed_mps) and speed_mps > 0.0):
            raise ValueError(f"speed_mps must be finite and positive, got {speed_mps!r}")
        poses = self.poses_at_distances(np.asarray(times_s, dtype=np.float64) * speed_mps)
        out: FloatArray = poses[:, :2]
        return out


def _advance(pose: FloatArray, kappa: FloatArray, s: FloatArray) -> FloatArray:
    """Poses after flying arc length s with signed curvature kappa (NED, right turn > 0)."""
    n0, e0, h0 = pose[:, 0], pose[:, 1], pose[:, 2]
    turning = np.abs(kappa) > 0.0
    k = np.where(turning, kappa, 1.0)
    h = h0 + kappa * s
    n_arc = (np.sin(h) - np.sin(h0)) / k
    e_arc = (np.cos(h0) - np.cos(h)) / k
    n = n0 + np.where(turning, n_arc, s * np.cos(h0))
    e = e0 + np.where(turning, e_arc, s * np.sin(h0))
    out: FloatArray = np.stack([n, e, h], axis=-1)
    return out


_CURVATURE_SIGNS = np.array([w.curvature_signs for w in WORDS], dtype=np.float64)


def segment_table(
    start_poses: FloatArray,
    word_index: NDArray[np.int64],
    segment_lengths_m: FloatArray,
    turn_radius_m: FloatArray | float,
) -> tuple[FloatArray, FloatArray]:
    """Start pose (N, 3, 3) and signed curvature (N, 3) of each segment of N Dubins paths.

    Vectorised over paths: the second and third segment start where the previous one ends.
    """
    start_poses = np.asarray(start_poses, dtype=np.float64).reshape(-1, 3)
    radius = np.broadcast_to(np.asarray(turn_radius_m, dtype=np.float64), (start_poses.shape[0],))
    curvature = _CURVATURE_SIGNS[word_index] / radius[:, None]
    lengths = np.asarray(segment_lengths_m, dtype=np.float64).reshape(-1, 3)
    p1 = _advance(start_poses, curvature[:, 0], lengths[:, 0])
    p2 = _advance(p1, curvature[:, 1], lengths[:, 1])
    starts: FloatArray = np.stack([start_poses, p1, p2], axis=1)
    return starts, curvature


def poses_on_segments(
    seg_starts: FloatArray, curvature: FloatArray, cum_m: FloatArray, distances_m: FloatArray
) -> FloatArray:
    """Poses (K, 3) at arc lengths along flattened segments (M, 3)/(M,) with cumulative
    start distances `cum_m` (M + 1,); distances are clipped to the chain."""
    s = np.clip(np.asarray(distances_m, dtype=np.float64), 0.0, float(cum_m[-1]))
    idx = np.clip(np.searchsorted(cum_m, s, side="right") - 1, 0, len(cum_m) - 2)
    return _advance(seg_starts[idx], curvature[idx], s - cum_m[idx])
