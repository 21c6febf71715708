"""Tests of the steady wind helper and the Dryden gust model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl.wind import DrydenParams, GustModel, wind_ned_from_meteo


def test_meteorological_direction_converts_to_a_blowing_to_vector() -> None:
    np.testing.assert_allclose(wind_ned_from_meteo(5.0, 0.0), [-5.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(wind_ned_from_meteo(5.0, math.pi / 2), [0.0, -5.0, 0.0],
                               atol=1e-12)
    np.testing.assert_allclose(wind_ned_from_meteo(2.0, math.radians(225.0)),
                               [math.sqrt(2), math.sqrt(2), 0.0], atol=1e-12)
    with pytest.raises(ValueError, match="speed_mps"):
        wind_ned_from_meteo(-1.0, 0.0)


@pytest.mark.parametrize("intensity", ["light", "moderate"])
@pytest.mark.parametrize("dt", [0.01, 0.1])
def test_gust_std_dev_matches_the_dryden_spec(intensity: str, dt: float) -> None:
    params = DrydenParams.from_intensity(intensity)
    gusts = GustModel(params, n=200, airspeed_mps=25.0, seed=11)
    samples = np.array([gusts.step(dt) for _ in range(round(60.0 / dt))]).reshape(-1, 3)
    std = samples.std(axis=0)
    np.testing.assert_allclose(std, [params.sigma_u_mps, params.sigma_v_mps,
                                     params.sigma_w_mps], rtol=0.06)
    np.testing.assert_allclose(samples.mean(axis=0), 0.0, atol=0.1 * params.sigma_u_mps)


def test_no_gusts_for_none() -> None:
    gusts = GustModel.from_intensity("none", n=4, airspeed_mps=25.0)
    assert np.all(gusts.current() == 0.0)
    assert np.all(np.array([gusts.step(0.01) for _ in range(100)]) == 0.0)


def test_longitudinal_gust_autocorrelation_is_exp_minus_va_tau_over_l() -> None:
    params = DrydenParams.from_intensity("moderate")
    va, dt, lag = 25.0, 0.1, 8
    gusts = GustModel(params, n=400, airspeed_mps=va, seed=5)
    u = np.array([gusts.step(dt)[:, 0] for _ in range(400)])  # (time, aircraft)
    corr = np.mean(u[lag:] * u[:-lag]) / np.mean(u * u)
    assert corr == pytest.approx(math.exp(-va * lag * dt / params.length_u_m), abs=0.05)


def test_gusts_are_seeded_and_independent_between_aircraft() -> None:
    a = GustModel.from_intensity("light", 50, 25.0, seed=9)
    b = GustModel.from_intensity("light", 50, 25.0, seed=9)
    sa = np.array([a.step(0.5) for _ in range(3000)])
    sb = np.array([b.step(0.5) for _ in range(3000)])
    np.testing.assert_array_equal(sa, sb)
    cross = np.corrcoef(sa[:, :, 0].T)[np.triu_indices(50, 1)]
    assert np.abs(cross).mean() < 0.15


def test_bad_gust_inputs_raise_value_errors() -> None:
    with pytest.raises(ValueError, match="intensity"):
        DrydenParams.from_intensity("severe-ish")
    with pytest.raises(ValueError, match="sigma_u"):
        DrydenParams(-1.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="airspeed"):
        GustModel.from_intensity("light", 1, 0.0)
    with pytest.raises(ValueError, match="dt_s"):
        GustModel.from_intensity("light", 1, 20.0).step(0.0)


def test_jittered_elapsed_time_steps_keep_the_filter_cache_bounded() -> None:
    gusts = GustModel.from_intensity("light", 1, 25.0, seed=2)
    # Elapsed clock times differ from the nominal period in the last bits: one entry.
    for k in range(200):
        gusts.step(0.02 + (k % 7 - 3) * 1e-15)
    assert len(gusts._cache) == 1
    for k in range(40):
        gusts.step(0.01 + 1e-4 * k)
    assert len(gusts._cache) <= 32
    assert np.all(np.isfinite(gusts.current()))
