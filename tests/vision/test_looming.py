"""vision.looming: the radius and range of a cylinder from how its size grows as it is closed on."""

from __future__ import annotations

import math
import random

import pytest

from vision.looming import LoomingSample, fit_looming


def _sizes(radius_m: float, range_now_m: float, closed_m: list[float], std_rad: float,
           rng: random.Random | None = None) -> list[LoomingSample]:
    out = []
    for d in closed_m:
        size = 2.0 * math.asin(radius_m / (range_now_m + d))
        if rng is not None:
            size += rng.gauss(0.0, std_rad)
        out.append(LoomingSample(d, size, std_rad))
    return out


@pytest.mark.parametrize(("radius_m", "range_m"), [(5.0, 60.0), (9.0, 230.0), (2.0, 400.0)])
def test_exact_sizes_give_back_the_radius_and_the_range(radius_m: float, range_m: float) -> None:
    fit = fit_looming(_sizes(radius_m, range_m, [80.0 - 2.0 * k for k in range(41)], 2e-3))
    assert fit is not None
    assert fit.radius_m == pytest.approx(radius_m, rel=1e-9)
    assert fit.range_m == pytest.approx(range_m, rel=1e-9)
    assert fit.closed_span_m == pytest.approx(80.0)
    assert fit.samples == 41
    assert fit.radius_lower_m(2.0) < radius_m


def test_receding_too_few_or_degenerate_sizes_give_no_fit() -> None:
    # Flying away the sizes shrink with the distance "closed": the slope is negative.
    receding = [LoomingSample(d, 2.0 * math.asin(5.0 / (100.0 - d)), 1e-3)
                for d in (0.0, 10.0, 20.0, 30.0)]
    assert fit_looming(receding) is None
    assert fit_looming(_sizes(5.0, 100.0, [0.0, 10.0], 1e-3)) is None
    assert fit_looming(_sizes(5.0, 100.0, [10.0, 10.0, 10.0], 1e-3)) is None
    garbage = [LoomingSample(0.0, -1.0, 1e-3), LoomingSample(5.0, 4.0, 1e-3),
               LoomingSample(math.nan, 0.1, 1e-3), LoomingSample(1.0, 0.1, 0.0)]
    assert fit_looming(garbage) is None


def test_the_bound_at_two_standard_errors_holds_the_radius_as_often_as_it_should() -> None:
    # One-sided 2-sigma bound: below the true radius in about 97.7 % of noisy windows.
    rng = random.Random(7)
    trials, held = 400, 0
    for _ in range(trials):
        samples = _sizes(5.0, 150.0, [70.0 - 1.5 * k for k in range(47)], 2.2e-3, rng)
        fit = fit_looming(samples)
        if fit is None or fit.radius_lower_m(2.0) <= 5.0:
            held += 1
    assert held / trials > 0.95
