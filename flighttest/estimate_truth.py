"""The avoidance behaviour's range and bearing estimates against the SITL's truth: the
errors a flight test reports (range_rmse_m, bearing_rmse_rad) and the truth its plots draw."""

from __future__ import annotations

import math

import numpy as np

from sitl.world import Cylinder, World
from vision.frames import wrap_pi

RMSE_MAX_RANGE_M = 100.0
"""The estimate errors are reported within this range: the engage range and below, where
the laws use them (seed 3.5 reports its errors over the avoidance manoeuvre)."""


def truth_for_estimates(estimates: np.ndarray, truth: dict[str, np.ndarray], world: World,
                         max_range_m: float = RMSE_MAX_RANGE_M
                         ) -> tuple[float | None, float | None, np.ndarray]:
    """RMSE of (range, bearing) estimates vs the obstacle each one most likely refers to,
    over the estimates whose true range is at most max_range_m (where the laws act); the
    per-estimate truth (time, range, bearing) of every estimate is returned for the plots.

    estimates rows: (time_s, range_m, bearing_rad) of the tracker's nearest obstacle centre.
    The true obstacle is the cylinder whose true bearing is closest to the estimate (a wrong
    association would show as a large error, not be hidden).
    """
    cylinders = [o for o in world.obstacles if isinstance(o, Cylinder)]
    if estimates.size == 0 or not cylinders:
        return None, None, np.empty((0, 3))
    t = truth["time_s"]
    idx = np.clip(np.searchsorted(t, estimates[:, 0]), 0, len(t) - 1)
    n, e, yaw = truth["north_m"][idx], truth["east_m"][idx], truth["yaw_rad"][idx]
    rows = []
    for k in range(len(estimates)):
        best = None
        for c in cylinders:
            dn, de = c.north_m - n[k], c.east_m - e[k]
            rng = math.hypot(dn, de)
            brg = wrap_pi(math.atan2(de, dn) - yaw[k])
            err = abs(wrap_pi(brg - estimates[k, 2]))
            if best is None or err < best[0]:
                best = (err, rng, brg)
        assert best is not None
        rows.append((estimates[k, 0], best[1], best[2]))
    true = np.asarray(rows)
    near = true[:, 1] <= max_range_m
    if not np.any(near):
        return None, None, true
    range_rmse = float(np.sqrt(np.mean((estimates[near, 1] - true[near, 1]) ** 2)))
    bearing_err = np.array([wrap_pi(a - b) for a, b in zip(estimates[near, 2], true[near, 2],
                                                           strict=True)])
    return range_rmse, float(np.sqrt(np.mean(bearing_err**2))), true
