"""Radius and range of a static cylinder from how its angular size grows as the aircraft
closes on it (looming), with no assumption on the radius.

A cylinder of radius R at range rho subtends w = 2 asin(R / rho) (seed Fig 3.3), so

    y = 1 / sin(w / 2) = rho / R.

A size seen d metres of closing (along the line of sight) before the newest one was seen
from rho = rho_now + d, hence y_i = rho_now / R + d_i / R: a straight line in d whose slope
is 1 / R and whose intercept is rho_now / R. A weighted least-squares line through the sizes
of a few seconds gives both, with the slope's standard error.

The seed's filter (eq 3.30-3.33) takes R as known and reads range from size alone. Two or
three posts nearly in line, segmented as one patch, look like one wider cylinder: the
known-R range is (R / R') of the truth and shrinks at (R / R') of the closing speed, which a
size-only filter cannot see but this line can (docs/avoidance-laws.md, two_obstacles run
034: three posts in one patch read 144 m for 262 m).

Pure: no clock, no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class LoomingSample:
    """One angular size: closed_m is the distance flown toward the object along the newest
    line of sight between this size's capture and the newest's (>= 0 when closing)."""

    closed_m: float
    size_rad: float
    size_std_rad: float


@dataclass(frozen=True)
class LoomingFit:
    """The line y = rho_now / R + d / R through the sizes.

    inverse_radius_std: standard error of the slope 1 / R (the larger of the one the size
    std implies and the one the residuals show).
    """

    radius_m: float
    range_m: float
    inverse_radius_std: float
    samples: int
    closed_span_m: float

    def radius_lower_m(self, sigmas: float) -> float:
        """The radius at slope + sigmas standard errors: R is at least this at that level."""
        return 1.0 / (1.0 / self.radius_m + sigmas * self.inverse_radius_std)


def fit_looming(samples: Sequence[LoomingSample]) -> LoomingFit | None:
    """Weighted least-squares fit of 1 / sin(w_i / 2) = rho_now / R + d_i / R.

    Each y_i is weighted by 1 / sigma_y^2, sigma_y = sigma_w cos(w / 2) / (2 sin^2(w / 2))
    (first-order propagation of the size std). None with fewer than three usable sizes, no
    spread in d, or a slope that is not positive (not closing on it, or only noise).
    """
    pts = [s for s in samples
           if 0.0 < s.size_rad < math.pi and s.size_std_rad > 0.0
           and math.isfinite(s.closed_m)]
    if len(pts) < 3:
        return None
    s0 = sx = sy = sxx = sxy = 0.0
    rows: list[tuple[float, float, float]] = []
    for p in pts:
        half = 0.5 * p.size_rad
        sin_half = math.sin(half)
        y = 1.0 / sin_half
        sigma_y = p.size_std_rad * math.cos(half) / (2.0 * sin_half * sin_half)
        weight = 1.0 / (sigma_y * sigma_y)
        rows.append((p.closed_m, y, weight))
        s0 += weight
        sx += weight * p.closed_m
        sy += weight * y
        sxx += weight * p.closed_m * p.closed_m
        sxy += weight * p.closed_m * y
    det = s0 * sxx - sx * sx
    if det <= 0.0:
        return None
    slope = (s0 * sxy - sx * sy) / det
    intercept = (sxx * sy - sx * sxy) / det
    if slope <= 0.0 or intercept <= 0.0:
        return None
    chi2 = sum(w * (y - intercept - slope * d) ** 2 for d, y, w in rows)
    # Scatter beyond the stated size std (segmentation, JPEG) widens the error, never narrows.
    scale = max(1.0, chi2 / (len(rows) - 2)) if len(rows) > 2 else 1.0
    slope_std = math.sqrt(scale * s0 / det)
    closed = [d for d, _, _ in rows]
    return LoomingFit(radius_m=1.0 / slope, range_m=intercept / slope,
                      inverse_radius_std=slope_std, samples=len(rows),
                      closed_span_m=max(closed) - min(closed))
