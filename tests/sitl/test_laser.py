"""Laser rangefinder: true range within noise, no return past max range, ground returns, and
the gimballed mount's geometry (level along the ground course within its limits)."""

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
    gimbal_angles_rad,
    gimbal_beam_body,
    gimbal_quaternion,
    measure_range,
    sweep_offset_rad,
)
from sitl.raycast import GROUND_HIT
from sitl.world import Box, World
from vision.frames import euler_from_quaternion, rotation_ned_from_body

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


@pytest.mark.parametrize("seed", range(5))
def test_gimbal_holds_the_beam_level_along_the_course_whatever_the_attitude(seed: int) -> None:
    """Inside its limits the gimballed beam R(attitude) b(pan, tilt) is (cos chi, sin chi, 0)
    for any bank, pitch and crab, and the quaternion it reports turns body x into b."""
    rng = np.random.default_rng(seed)
    for _ in range(200):
        roll, pitch = rng.uniform(-0.7, 0.7), rng.uniform(-0.3, 0.3)
        yaw, crab = rng.uniform(-math.pi, math.pi), rng.uniform(-0.6, 0.6)
        course = yaw + crab
        pan, tilt = gimbal_angles_rad(roll, pitch, yaw, course, math.radians(89.0),
                                      math.radians(89.0))
        b = gimbal_beam_body(pan, tilt)
        beam = rotation_ned_from_body(roll, pitch, yaw) @ b
        assert np.allclose(beam, [math.cos(course), math.sin(course), 0.0], atol=1e-12)
        q = np.array(gimbal_quaternion(pan, tilt))
        assert np.linalg.norm(q) == pytest.approx(1.0)
        assert np.allclose(rotation_ned_from_body(*euler_from_quaternion(q))[:, 0], b,
                           atol=1e-12)


def test_gimbal_stops_at_its_pan_and_tilt_limits() -> None:
    limit = math.radians(30.0)
    pan, tilt = gimbal_angles_rad(0.0, 0.0, 0.0, math.radians(50.0), limit, limit)
    assert pan == pytest.approx(limit) and tilt == pytest.approx(0.0)
    pan, tilt = gimbal_angles_rad(0.0, math.radians(-40.0), 0.0, 0.0, limit, limit)
    assert pan == pytest.approx(0.0) and tilt == pytest.approx(limit)  # nose down 40 deg


def test_a_gimballed_beam_returns_the_face_on_the_course_that_the_crabbed_fixed_beam_misses(
        ) -> None:
    """Crabbing 15 deg left into a crosswind (heading -15 deg, course 0), banked and pitched
    up: a 20 m wide face 100 m ahead on the course. The fixed beam along the heading passes
    26 m left of its centre; the gimbal returns it at 95 m."""
    face = World(obstacles=(Box(100.0, 0.0, 10.0, 20.0, 0.0, 80.0),))
    pos = np.array([0.0, 0.0, -30.0])
    velocity = np.array([13.0, 0.0, 0.0])
    attitude = (math.radians(10.0), math.radians(6.0), math.radians(-15.0))
    fixed = measure_range(face, LaserSpec(noise_m=0.0), pos, *attitude,
                          np.random.default_rng(0), velocity_ned_mps=velocity)
    assert fixed.range_m is None and fixed.quaternion is None
    gimbal = measure_range(face, LaserSpec(noise_m=0.0, mount="gimbal"), pos, *attitude,
                           np.random.default_rng(0), velocity_ned_mps=velocity)
    assert gimbal.range_m == pytest.approx(95.0)
    assert gimbal.quaternion is not None
    # The quaternion reported, with the attitude, gives the beam along the course: north.
    sensor = rotation_ned_from_body(*euler_from_quaternion(np.array(gimbal.quaternion)))
    assert np.allclose(rotation_ned_from_body(*attitude) @ sensor[:, 0], [1.0, 0.0, 0.0],
                       atol=1e-9)


def test_a_gimbal_without_a_course_points_along_the_heading() -> None:
    spec = LaserSpec(noise_m=0.0, mount="gimbal")
    pos = np.array([0.0, 0.0, -30.0])
    for velocity in (None, np.array([0.3, 0.2, 0.0])):  # no velocity, or below 1 m/s
        r = measure_range(WALL, spec, pos, 0.0, 0.0, 0.0, np.random.default_rng(0),
                          velocity_ned_mps=velocity)
        assert r.range_m == pytest.approx(95.0)


def test_bad_mount_is_refused_by_name() -> None:
    with pytest.raises(ValueError, match="mount"):
        LaserSpec(mount="tripod")
    with pytest.raises(ValueError, match="pan_limit_rad"):
        LaserSpec(mount="gimbal", pan_limit_rad=2.0)
    with pytest.raises(ValueError, match="sweep_rad"):
        LaserSpec(mount="gimbal", sweep_rad=-0.1)


def test_the_sweep_visits_the_course_and_either_side_of_it_over_four_samples() -> None:
    spec = LaserSpec(mount="gimbal", rate_hz=3.0, sweep_rad=math.radians(8.0))
    offsets = [sweep_offset_rad(spec, k / 3.0) for k in range(8)]
    a = math.radians(8.0)
    assert offsets == pytest.approx([0.0, a, 0.0, -a] * 2, abs=1e-12)
    assert sweep_offset_rad(LaserSpec(mount="gimbal"), 1.0 / 3.0) == 0.0


def test_a_swept_gimbal_returns_a_face_beside_the_course_that_a_beam_along_it_never_sees(
        ) -> None:
    """A face 100 m ahead from 3 m to 38 m right of the course: the beam along the course
    passes beside it at every sample; swept 8 deg, the +8 deg samples return it (14 m
    right at 100 m) at 100 / cos 8 deg."""
    face = World(obstacles=(Box(105.0, 20.5, 10.0, 35.0, 0.0, 80.0),))
    pos = np.array([0.0, 0.0, -30.0])
    velocity = np.array([13.0, 0.0, 0.0])
    times = [k / 3.0 for k in range(8)]
    along = [measure_range(face, LaserSpec(noise_m=0.0, mount="gimbal"), pos, 0.0, 0.0, 0.0,
                           np.random.default_rng(0), t, velocity).range_m for t in times]
    assert along == [None] * 8
    swept = LaserSpec(noise_m=0.0, mount="gimbal", sweep_rad=math.radians(8.0))
    ranges = [measure_range(face, swept, pos, 0.0, 0.0, 0.0, np.random.default_rng(0), t,
                            velocity).range_m for t in times]
    assert ranges[1] == pytest.approx(100.0 / math.cos(math.radians(8.0)))
    assert ranges[5] == ranges[1]
    assert [ranges[k] for k in (0, 2, 3, 4, 6, 7)] == [None] * 6
