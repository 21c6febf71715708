"""Single-beam laser rangefinder (seed 2.1: 2-3 Hz), fixed forward or on a gimbal.

Two mounts (`LaserSpec.mount`):
- ``"fixed"``: the beam is body x (rotated by the true attitude), so when the aircraft
  pitches down it returns the ground at h / sin(-theta), and in a crosswind it points along
  the heading, off the ground course by the crab angle;
- ``"gimbal"``: a pan-tilt gimbal (pan about body z, then tilt about the panned y) holds the
  beam level along the ground course (`gimbal_angles_rad`), within its pan and tilt limits.
  With `sweep_rad` > 0 it also pans the beam about the course, sweep * sin(2 pi f t / 4)
  with f the sample rate: the samples fall on 0, +sweep, 0, -sweep of the course in turn,
  so a face beside the track, which a beam along the course never returns, is sampled
  (`sweep_offset_rad`).
  The reading carries the beam's orientation in the body frame as a quaternion (w, x, y, z)
  of the sensor frame, whose x axis is the beam, for DISTANCE_SENSOR's `quaternion` field
  with orientation MAV_SENSOR_ROTATION_CUSTOM. The gimbal is taken to settle within one
  sample (no lag modelled).

A return
beyond `range_m` is no return: `LaserReading.range_m` is None, and the DISTANCE_SENSOR
encoding (`distance_sensor_fields`) reports current_distance = max_distance with
signal_quality = 1 ("invalid signal" in MAVLink's common.xml) so a consumer that ignores
the quality still sees "nothing nearer than max range". Noise is Gaussian on the range,
clipped at 0. The sampler is driven by sim time: no clocks here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sitl.raycast import NO_HIT, cast_rays
from sitl.world import World
from vision.frames import FloatArray, quaternion_from_euler, rotation_ned_from_body

LASER_MOUNTS = ("fixed", "gimbal")
"""`LaserSpec.mount`: body-fixed along body x, or a gimbal holding the beam level along the
ground course."""
# Below this ground speed the course is undefined: the gimbal points along the heading.
_MIN_COURSE_SPEED_MPS = 1.0


@dataclass(frozen=True)
class LaserSpec:
    """Beam range limits, range noise (1-sigma), sample rate, and the mount: ``"fixed"``
    (body x) or ``"gimbal"`` (level along the ground course, pan and tilt within
    +-`pan_limit_rad` and +-`tilt_limit_rad` of body x, swept +-`sweep_rad` about the
    course: `sweep_offset_rad`)."""

    range_m: float = 150.0
    noise_m: float = 0.1
    rate_hz: float = 3.0
    min_range_m: float = 0.2
    mount: str = "fixed"
    pan_limit_rad: float = math.radians(60.0)
    tilt_limit_rad: float = math.radians(45.0)
    sweep_rad: float = 0.0

    def __post_init__(self) -> None:
        if self.mount not in LASER_MOUNTS:
            raise ValueError(f"LaserSpec.mount must be one of {', '.join(LASER_MOUNTS)}, "
                             f"got {self.mount!r}")
        for name in ("pan_limit_rad", "tilt_limit_rad", "sweep_rad"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value <= 0.5 * math.pi):
                raise ValueError(f"LaserSpec.{name} must be in [0, pi/2], got {value!r}")
        for name in ("range_m", "noise_m", "rate_hz", "min_range_m"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"LaserSpec.{name} must be finite")
        if not self.range_m > 0.0:
            raise ValueError(f"LaserSpec.range_m must be > 0, got {self.range_m}")
        if self.noise_m < 0.0:
            raise ValueError(f"LaserSpec.noise_m must be >= 0, got {self.noise_m}")
        if not self.rate_hz > 0.0:
            raise ValueError(f"LaserSpec.rate_hz must be > 0, got {self.rate_hz}")
        if not 0.0 <= self.min_range_m < self.range_m:
            raise ValueError(
                f"LaserSpec.min_range_m must be in [0, range_m), got {self.min_range_m}"
            )


@dataclass(frozen=True)
class LaserReading:
    """One sample: measured range (None: no return within range), truth, what was hit, and
    the sensor's orientation in the body frame as a unit quaternion (w, x, y, z), None for
    the fixed mount (the beam is body x)."""

    time_s: float
    range_m: float | None
    true_range_m: float | None
    hit_index: int
    quaternion: tuple[float, float, float, float] | None = None


def beam_direction_ned(roll_rad: float, pitch_rad: float, yaw_rad: float) -> FloatArray:
    """Unit vector of body x in NED for the attitude (the fixed mount's beam axis)."""
    return np.asarray(rotation_ned_from_body(roll_rad, pitch_rad, yaw_rad)[:, 0], dtype=float)


def gimbal_angles_rad(roll_rad: float, pitch_rad: float, yaw_rad: float, course_rad: float,
                      pan_limit_rad: float, tilt_limit_rad: float) -> tuple[float, float]:
    """(pan, tilt) of the gimbal that points the beam level along the course chi.

    The wanted beam in NED is d = (cos chi, sin chi, 0); in the body frame b = R^T d with R
    the attitude's NED-from-body rotation. A pan psi_g about body z then a tilt theta_g about
    the panned y turn body x into (cos theta_g cos psi_g, cos theta_g sin psi_g, -sin theta_g),
    so psi_g = atan2(b_y, b_x) and theta_g = atan2(-b_z, |b_xy|), each clamped to its limit.
    Inside the limits the beam is d whatever the attitude."""
    d = np.array([math.cos(course_rad), math.sin(course_rad), 0.0])
    b = rotation_ned_from_body(roll_rad, pitch_rad, yaw_rad).T @ d
    pan = math.atan2(float(b[1]), float(b[0]))
    tilt = math.atan2(-float(b[2]), math.hypot(float(b[0]), float(b[1])))
    return (min(max(pan, -pan_limit_rad), pan_limit_rad),
            min(max(tilt, -tilt_limit_rad), tilt_limit_rad))


def gimbal_beam_body(pan_rad: float, tilt_rad: float) -> FloatArray:
    """The beam in the body frame after a pan then a tilt (`gimbal_angles_rad`)."""
    return np.array([math.cos(tilt_rad) * math.cos(pan_rad),
                     math.cos(tilt_rad) * math.sin(pan_rad), -math.sin(tilt_rad)])


def gimbal_quaternion(pan_rad: float, tilt_rad: float) -> tuple[float, float, float, float]:
    """The sensor frame in the body frame (w, x, y, z): the 3-2-1 rotation with yaw = pan,
    pitch = tilt and no roll (a single beam has no roll about itself)."""
    q = quaternion_from_euler(0.0, tilt_rad, pan_rad)
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def sweep_offset_rad(spec: LaserSpec, time_s: float) -> float:
    """The gimbal's pan sweep about the course at sim time t: sweep * sin(pi rate t / 2),
    a period of four samples (0, +sweep, 0, -sweep at t = k / rate)."""
    if spec.sweep_rad == 0.0:
        return 0.0
    return spec.sweep_rad * math.sin(0.5 * math.pi * spec.rate_hz * time_s)


def ground_course_rad(velocity_ned_mps: FloatArray | None, yaw_rad: float) -> float:
    """The ground course of the velocity; the heading when it is missing or below 1 m/s."""
    if velocity_ned_mps is None:
        return yaw_rad
    vn, ve = float(velocity_ned_mps[0]), float(velocity_ned_mps[1])
    if not math.hypot(vn, ve) >= _MIN_COURSE_SPEED_MPS:
        return yaw_rad
    return math.atan2(ve, vn)


def measure_range(
    world: World,
    spec: LaserSpec,
    position_ned: FloatArray,
    roll_rad: float,
    pitch_rad: float,
    yaw_rad: float,
    rng: np.random.Generator,
    time_s: float = 0.0,
    velocity_ned_mps: FloatArray | None = None,
) -> LaserReading:
    """Cast the beam of the spec's mount and return a noisy reading; beyond `spec.range_m`
    there is no return. The gimbal points along the course of `velocity_ned_mps`."""
    pos = np.asarray(position_ned, dtype=float).reshape(3)
    quaternion: tuple[float, float, float, float] | None = None
    if spec.mount == "gimbal":
        pan, tilt = gimbal_angles_rad(roll_rad, pitch_rad, yaw_rad,
                                      ground_course_rad(velocity_ned_mps, yaw_rad)
                                      + sweep_offset_rad(spec, time_s),
                                      spec.pan_limit_rad, spec.tilt_limit_rad)
        quaternion = gimbal_quaternion(pan, tilt)
        beam = rotation_ned_from_body(roll_rad, pitch_rad, yaw_rad) @ gimbal_beam_body(pan, tilt)
    else:
        beam = beam_direction_ned(roll_rad, pitch_rad, yaw_rad)
    hits = cast_rays(world, pos, beam[None, :])
    true_range = float(hits.distance_m[0])
    index = int(hits.hit_index[0])
    if index == NO_HIT or true_range > spec.range_m:
        return LaserReading(time_s, None, None, NO_HIT, quaternion)
    measured = true_range + (spec.noise_m * float(rng.standard_normal()) if spec.noise_m else 0.0)
    measured = max(measured, 0.0)
    if measured > spec.range_m:
        return LaserReading(time_s, None, true_range, index, quaternion)
    return LaserReading(time_s, measured, true_range, index, quaternion)


def distance_sensor_fields(reading: LaserReading, spec: LaserSpec) -> dict[str, int]:
    """MAVLink DISTANCE_SENSOR fields in centimetres (current, min, max, signal_quality)."""
    max_cm = round(spec.range_m * 100.0)
    min_cm = round(spec.min_range_m * 100.0)
    if reading.range_m is None:
        return {"current_distance": max_cm, "min_distance": min_cm, "max_distance": max_cm,
                "signal_quality": 1}
    current = round(reading.range_m * 100.0)
    return {"current_distance": min(max(current, 0), 65535), "min_distance": min_cm,
            "max_distance": max_cm, "signal_quality": 100}


class RateSampler:
    """Fires at t0, t0 + 1/rate, t0 + 2/rate, ... of sim time, without drift.

    `poll(t)` returns True once per scheduled instant that `t` has reached; if the sim
    steps over several instants at once it fires once and skips to the next future one.
    """

    def __init__(self, rate_hz: float, start_s: float = 0.0) -> None:
        if not (rate_hz > 0.0 and math.isfinite(rate_hz)):
            raise ValueError(f"rate_hz must be finite and > 0, got {rate_hz}")
        if not math.isfinite(start_s):
            raise ValueError(f"start_s must be finite, got {start_s}")
        self.period_s = 1.0 / rate_hz
        self._start_s = start_s
        self._next_k = 0

    @property
    def next_time_s(self) -> float:
        return self._start_s + self._next_k * self.period_s

    def poll(self, time_s: float) -> bool:
        """True if a sample is due at sim time `time_s`."""
        # A nanosecond of tolerance keeps float round-off of t += dt from skipping an instant.
        if time_s + 1e-9 < self.next_time_s:
            return False
        self._next_k = math.floor((time_s - self._start_s) / self.period_s + 1e-9) + 1
        return True


class LaserRangefinder:
    """The sensor in the sim loop: `step(t, pose)` gives a reading when one is due, else None."""

    def __init__(self, world: World, spec: LaserSpec, seed: int = 0, start_s: float = 0.0):
        self.world = world
        self.spec = spec
        self._rng = np.random.default_rng(seed)
        self._sampler = RateSampler(spec.rate_hz, start_s)

    def step(
        self,
        time_s: float,
        position_ned: FloatArray,
        roll_rad: float,
        pitch_rad: float,
        yaw_rad: float,
        velocity_ned_mps: FloatArray | None = None,
    ) -> LaserReading | None:
        if not self._sampler.poll(time_s):
            return None
        return measure_range(self.world, self.spec, position_ned, roll_rad, pitch_rad, yaw_rad,
                             self._rng, time_s, velocity_ned_mps)
