"""Minimum separation of two vehicles flying their paths over time (seed 5.4.1, eq 5.2-5.5).

Two straight legs: each vehicle flies r_i(t) = w_i + V_i t m_i (eq 5.2).  The squared distance
|r_1 - r_2|^2 (eq 5.3) is a quadratic in t whose stationary point is eq 5.4,

    t* = -(dw . dv) / (dv . dv),   dw = w_1 - w_2,  dv = V_1 m_1 - V_2 m_2,

which is the seed's numerator V_1 m_1.(w_2 - w_1) + V_2 m_2.(w_1 - w_2) over its denominator
V_1^2 + V_2^2 - 2 V_1 V_2 m_1.m_2 (unit m_i).  The seed stops there; the minimum over the legs'
common time window needs t* clipped to [0, duration] (and t* = 0 when dv = 0, parallel equal
velocities), which is what `straight_closest_approach` does.

Turns: the seed bounds a turn-versus-line by circle/line intersection with an error up to 2R and
turn-versus-turn by circle distance with up to 4R.  Here the distance d(t) between any two
constant-speed paths (arcs included) is Lipschitz with constant L = V_1 + V_2, so sampling it
every h seconds certifies, on each sample interval [t_k, t_k + h],

    d(t) >= (d_k + d_{k+1} - L h) / 2,

because d lies above both cones d_k - L (t - t_k) and d_{k+1} - L (t_k + h - t).  The minimum of
these per-interval bounds is a certified lower bound; the smallest sampled distance (refined by a
second, finer sampling around it) is an attained distance, hence an upper bound.  The true
minimum lies between them and the gap is at most L h / 2 (1.3 m for two 13 m/s aircraft sampled
at 0.1 s, against the seed's 2R-4R).  Vehicles are compared only while both fly: a vehicle that
has finished its route is out of the picture (the seed's planner removes idle vehicles).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from guidance.dubins import DubinsChain
from vision.frames import FloatArray

# Samples of the refinement around the coarse minimum: 64 sub-intervals shrink the coarse gap
# L h / 2 by 32 near the minimum for one extra vectorised evaluation.
_REFINE_SAMPLES = 65


@dataclass(frozen=True)
class SeparationResult:
    """Minimum separation over a time window.

    distance_m: an attained distance (upper bound of the true minimum); time_s: when;
    lower_bound_m: a certified lower bound; window_s: the common flying time examined.
    """

    distance_m: float
    time_s: float
    lower_bound_m: float
    window_s: float

    @property
    def error_bound_m(self) -> float:
        """Width of the certified bracket [lower_bound_m, distance_m] around the true minimum."""
        return self.distance_m - self.lower_bound_m


def straight_closest_approach(
    start_a: FloatArray,
    velocity_a: FloatArray,
    start_b: FloatArray,
    velocity_b: FloatArray,
    duration_s: FloatArray | float,
) -> tuple[FloatArray, FloatArray]:
    """Time and distance of closest approach of two straight legs within [0, duration_s].

    Vectorised over leading axes: positions and velocities are (..., D) arrays (D = 2 or 3),
    `velocity = V m` (eq 5.2).  Implements eq 5.4 with the clipping to the window the seed
    omits, and t = 0 for equal velocities (the distance is then constant).
    """
    wa = np.asarray(start_a, dtype=np.float64)
    wb = np.asarray(start_b, dtype=np.float64)
    va = np.asarray(velocity_a, dtype=np.float64)
    vb = np.asarray(velocity_b, dtype=np.float64)
    dur = np.asarray(duration_s, dtype=np.float64)
    for name, arr in (("start_a", wa), ("start_b", wb), ("velocity_a", va), ("velocity_b", vb)):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be finite")
    if not np.all(np.isfinite(dur)) or np.any(dur < 0.0):
        raise ValueError("duration_s must be finite and non-negative")
    dw = wa - wb
    dv = va - vb
    dvdv = np.sum(dv * dv, axis=-1)
    moving = dvdv > 0.0
    t_star = np.where(moving, -np.sum(dw * dv, axis=-1) / np.where(moving, dvdv, 1.0), 0.0)
    t = np.clip(t_star, 0.0, dur)
    gap = dw + dv * t[..., None]
    d: FloatArray = np.sqrt(np.sum(gap * gap, axis=-1))
    t_out: FloatArray = np.asarray(t, dtype=np.float64)
    return t_out, d


def certified_min_distance(
    distances_m: FloatArray, step_s: float, lipschitz_mps: float
) -> tuple[int, float]:
    """Index of the smallest sample and the certified lower bound of a sampled distance.

    `distances_m[k]` is d(k step_s); d is Lipschitz with `lipschitz_mps`.  The bound is the
    minimum over sample intervals of (d_k + d_{k+1} - L h) / 2, floored at zero.
    """
    d = np.asarray(distances_m, dtype=np.float64)
    if d.ndim != 1 or d.size == 0:
        raise ValueError("distances_m must be a non-empty 1-D array")
    k = int(np.argmin(d))
    if d.size == 1:
        return k, float(d[0])
    lb = float(np.min(0.5 * (d[:-1] + d[1:] - lipschitz_mps * step_s)))
    return k, max(0.0, min(lb, float(d[k])))


def min_separation(
    path_a: DubinsChain,
    speed_a_mps: float,
    path_b: DubinsChain,
    speed_b_mps: float,
    step_s: float = 0.1,
) -> SeparationResult:
    """Minimum distance between two vehicles flying `path_a` and `path_b` from t = 0.

    The window is the time both are flying, [0, min(duration_a, duration_b)].  Sampled every
    `step_s` with the Lipschitz certificate described in the module docstring, then refined by
    a finer sampling of the two intervals around the coarse minimum.
    """
    for name, v in (("speed_a_mps", speed_a_mps), ("speed_b_mps", speed_b_mps)):
        if not (math.isfinite(v) and v > 0.0):
            raise ValueError(f"{name} must be finite and positive, got {v!r}")
    if not (math.isfinite(step_s) and step_s > 0.0):
        raise ValueError(f"step_s must be finite and positive, got {step_s!r}")
    window = min(path_a.length_m / speed_a_mps, path_b.length_m / speed_b_mps)
    lipschitz = speed_a_mps + speed_b_mps
    n = max(2, math.ceil(window / step_s) + 1)
    times = np.linspace(0.0, window, n)
    h = float(times[1] - times[0])

    def distances(t: FloatArray) -> FloatArray:
        diff = path_a.positions_at_times(t, speed_a_mps) - path_b.positions_at_times(
            t, speed_b_mps
        )
        out: FloatArray = np.hypot(diff[:, 0], diff[:, 1])
        return out

    d = distances(times)
    k, lower = certified_min_distance(d, h, lipschitz)
    fine = np.linspace(times[max(k - 1, 0)], times[min(k + 1, n - 1)], _REFINE_SAMPLES)
    d_fine = distances(fine)
    j = int(np.argmin(d_fine))
    if d_fine[j] < d[k]:
        best_d, best_t = float(d_fine[j]), float(fine[j])
    else:
        best_d, best_t = float(d[k]), float(times[k])
    return SeparationResult(
        distance_m=best_d, time_s=best_t, lower_bound_m=min(lower, best_d), window_s=window
    )
