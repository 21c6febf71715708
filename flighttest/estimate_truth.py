"""The avoidance behaviour's range and bearing estimates against the SITL's truth: the
errors a flight test reports (range_rmse_m, bearing_rmse_rad) and the truth its plots draw."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sitl.world import Cylinder, World

RMSE_MAX_RANGE_M = 100.0
"""The estimate errors are reported within this range: the engage range and below, where
the laws use them (seed 3.5 reports its errors over the avoidance manoeuvre)."""


def truth_for_estimates(estimates: np.ndarray, truth: dict[str, np.ndarray], world: World,
                        max_range_m: float = RMSE_MAX_RANGE_M
                        ) -> tuple[float | None, float | None, np.ndarray]:
    """RMSE of (range, bearing) estimates against the obstacle each refers to, over the
    estimates whose true range is at most max_range_m (where the laws act); the per-estimate
    truth (time, range, bearing) of every estimate is returned for the plots.

    estimates rows: (time_s, range_m, bearing_rad[, track_id, range_std_m, bearing_std_rad])
    of the tracker's nearest obstacle. With a track id, every estimate of one track is
    compared with the one cylinder that track is associated with (`associate_tracks`): a
    track that jumped to another post, or a wrong range, shows as a large error. Without
    one, each estimate is compared with the cylinder nearest in bearing.
    """
    stats = estimate_consistency(estimates, truth, world, max_range_m)
    return stats.range_rmse_m, stats.bearing_rmse_rad, stats.truth


@dataclass(frozen=True)
class EstimateConsistency:
    """The estimator's figures over one flight against the associated true obstacles.

    range_rmse_m / bearing_rmse_rad: over the estimates within max_range_m of their post;
    nees_mean: mean normalised estimation error squared (dr/sigma_r)^2 + (db/sigma_b)^2
    (the marginal variances; 2 on average for a consistent filter) over the same estimates;
    truth: (time, range, bearing) of the associated post at every estimate.
    """

    range_rmse_m: float | None
    bearing_rmse_rad: float | None
    nees_mean: float | None
    truth: np.ndarray


def _estimate_positions(estimates: np.ndarray, truth: dict[str, np.ndarray]
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    t = truth["time_s"]
    idx = np.clip(np.searchsorted(t, estimates[:, 0]), 0, len(t) - 1)
    n, e, yaw = truth["north_m"][idx], truth["east_m"][idx], truth["yaw_rad"][idx]
    b = yaw + estimates[:, 2]
    return n, e, yaw, n + estimates[:, 1] * np.cos(b), e + estimates[:, 1] * np.sin(b)


def associate_tracks(estimates: np.ndarray, truth: dict[str, np.ndarray],
                     cylinders: list[Cylinder]) -> np.ndarray:
    """Index into `cylinders` of the true post of every estimate: per track id (column 3),
    the cylinder nearest the track's estimated positions in the median; per estimate (nearest
    in bearing) when the rows carry no track id."""
    n, e, yaw, en, ee = _estimate_positions(estimates, truth)
    cn = np.array([c.north_m for c in cylinders])
    ce = np.array([c.east_m for c in cylinders])
    if estimates.shape[1] < 4:
        brg = np.arctan2(ce[None, :] - e[:, None], cn[None, :] - n[:, None]) - yaw[:, None]
        err = np.abs(np.angle(np.exp(1j * (brg - estimates[:, 2:3]))))
        return np.asarray(np.argmin(err, axis=1))
    out = np.zeros(len(estimates), dtype=int)
    for track in np.unique(estimates[:, 3]):
        rows = estimates[:, 3] == track
        miss = np.hypot(en[rows, None] - cn[None, :], ee[rows, None] - ce[None, :])
        out[rows] = int(np.argmin(np.median(miss, axis=0)))
    return out


def estimate_consistency(estimates: np.ndarray, truth: dict[str, np.ndarray], world: World,
                         max_range_m: float = RMSE_MAX_RANGE_M) -> EstimateConsistency:
    """`EstimateConsistency` of a flight's estimates (rows as in `truth_for_estimates`)."""
    cylinders = [o for o in world.obstacles if isinstance(o, Cylinder)]
    if estimates.size == 0 or not cylinders:
        return EstimateConsistency(None, None, None, np.empty((0, 3)))
    n, e, yaw, _, _ = _estimate_positions(estimates, truth)
    which = associate_tracks(estimates, truth, cylinders)
    cn = np.array([c.north_m for c in cylinders])[which]
    ce = np.array([c.east_m for c in cylinders])[which]
    true_range = np.hypot(cn - n, ce - e)
    true_bearing = np.angle(np.exp(1j * (np.arctan2(ce - e, cn - n) - yaw)))
    true = np.column_stack([estimates[:, 0], true_range, true_bearing])
    near = true_range <= max_range_m
    if not np.any(near):
        return EstimateConsistency(None, None, None, true)
    dr = estimates[near, 1] - true_range[near]
    db = np.angle(np.exp(1j * (estimates[near, 2] - true_bearing[near])))
    nees = None
    if estimates.shape[1] >= 6:
        sr, sb = estimates[near, 4], estimates[near, 5]
        ok = np.isfinite(sr) & np.isfinite(sb) & (sr > 0.0) & (sb > 0.0)
        if np.any(ok):
            nees = float(np.mean((dr[ok] / sr[ok]) ** 2 + (db[ok] / sb[ok]) ** 2))
    return EstimateConsistency(float(np.sqrt(np.mean(dr**2))), float(np.sqrt(np.mean(db**2))),
                               nees, true)


