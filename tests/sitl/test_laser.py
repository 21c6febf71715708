"""Laser rangefinder: true range within noise, no return past max range, ground returns."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl.laser import (
    LaserRangefinder,
    LaserReading,
    LaserSpec,
    RateSampler,
    distance_sensor_fields,
    measure_range,
)
from sitl.raycast import GROUND_HIT
from sitl.world import Box, World

WALL = World(obstacles=(Box(100.0, 0.0, 10.0, 200.0, 0.0, 80.0),))


def test_returns_match_true_range_within_noise_statistically() -> None:
    spec = LaserSpec(range_m=150.0, noise_m=0.5)
    rng = np.random.default_rng(42)
    pos = np.array([0.0, 0.0, -30.0])
    r = np.array([measure_range(WALL, spec, pos, 0.0, 0.0, 0.0, rng).range_m for _ in range(2000)])
    err = r - 95.0
    # 2000 draws: mean within 4 standard errors, spread within 10%.
    assert abs(err.mean()) < 4 * 0.5 / math.sqrt(2000)
    assert err.std() == pytest.approx(0.5, rel=0.1)


def test_beyond_max_range_is_no_return_reported_as_max_distance() -> None:
    spec = LaserSpec(range_m=80.0, noise_m=0.0)
    reading = measure_range(WALL, spec, np.array([0.0, 0.0, -30.0]), 0.0, 0.0, 0.0,
                            np.random.default_rng(0))
    assert reading.range_m is None
    fields = distance_sensor_fields(reading, spec)
    assert fields["current_distance"] == fields["max_distance"] == 8000
    assert fields["signal_quality"] == 1


@pytest.mark.parametrize("pitch_deg", [-10.0, -30.0, -70.0])
def test_pitched_down_beam_returns_ground_at_h_over_sin(pitch_deg: float) -> None:
    spec = LaserSpec(range_m=500.0, noise_m=0.0)
    pitch = math.radians(pitch_deg)
    reading = measure_range(World(), spec, np.array([0.0, 0.0, -50.0]), 0.3, pitch, 1.0,
                            np.random.default_rng(0))
    assert reading.hit_index == GROUND_HIT
    assert reading.range_m == pytest.approx(50.0 / math.sin(-pitch))


def test_beam_follows_yaw() -> None:
    spec = LaserSpec(noise_m=0.0)
    east = measure_range(WALL, spec, np.array([0.0, 0.0, -30.0]), 0.0, 0.0, math.pi / 2,
                         np.random.default_rng(0))
    assert east.range_m is None


def test_sampler_fires_at_rate_without_drift() -> None:
    sampler = RateSampler(3.0)
    dt = 0.01
    fired = [k * dt for k in range(1001) if sampler.poll(k * dt)]
    assert len(fired) == 31
    assert np.diff(fired) == pytest.approx(np.full(30, 1 / 3), abs=dt)


def test_rangefinder_reports_only_when_due() -> None:
    laser = LaserRangefinder(WALL, LaserSpec(rate_hz=2.0, noise_m=0.0), seed=1)
    out = [laser.step(k * 0.05, np.array([0.0, 0.0, -30.0]), 0.0, 0.0, 0.0) for k in range(41)]
    readings = [r for r in out if r is not None]
    assert len(readings) == 5
    assert all(isinstance(r, LaserReading) and r.range_m == pytest.approx(95.0) for r in readings)


def test_bad_laser_spec_is_refused_by_name() -> None:
    with pytest.raises(ValueError, match="rate_hz"):
        LaserSpec(rate_hz=0.0)
    with pytest.raises(ValueError, match="noise_m"):
        LaserSpec(noise_m=-1.0)
