"""Single-beam laser rangefinder along the body x axis (seed 2.1: 2-3 Hz, fixed forward).

The beam is cast from the aircraft position along body x (rotated by the true attitude),
so when the aircraft pitches down it returns the ground at h / sin(-theta). A return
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
from vision.frames import FloatArray, rotation_ned_from_body


@dataclass(frozen=True)
class LaserSpec:
    """Beam range limits, range noise (1-sigma) and sample rate."""

    range_m: float = 150.0
    noise_m: float = 0.1
    rate_hz: float = 3.0
    min_range_m: float = 0.2

    def __post_init__(self) -> None:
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
    """One sample: measured range (None: no return within range), truth, and what was hit."""

    time_s: float
    range_m: float | None
    true_range_m: float | None
    hit_index: int


def beam_direction_ned(roll_rad: float, pitch_rad: float, yaw_rad: float) -> FloatArray:
    """Unit vector of body x in NED for the attitude (the beam axis)."""
    return np.asarray(rotation_ned_from_body(roll_rad, pitch_rad, yaw_rad)[:, 0], dtype=float)


def measure_range(
    world: World,
    spec: LaserSpec,
    position_ned: FloatArray,
    roll_rad: float,
    pitch_rad: float,
    yaw_rad: float,
    rng: np.random.Generator,
    time_s: float = 0.0,
) -> LaserReading:
    """Cast the beam and return a noisy reading; beyond `spec.range_m` there is no return."""
    pos = np.asarray(position_ned, dtype=float).reshape(3)
    hits = cast_rays(world, pos, beam_direction_ned(roll_rad, pitch_rad, yaw_rad)[None, :])
    true_range = float(hits.distance_m[0])
    index = int(hits.hit_index[0])
    if index == NO_HIT or true_range > spec.range_m:
        return LaserReading(time_s=time_s, range_m=None, true_range_m=None, hit_index=NO_HIT)
    measured = true_range + (spec.noise_m * float(rng.standard_normal()) if spec.noise_m else 0.0)
    measured = max(measured, 0.0)
    if measured > spec.range_m:
        return LaserReading(time_s, None, true_range, index)
    return LaserReading(time_s=time_s, range_m=measured, true_range_m=true_range, hit_index=index)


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
    ) -> LaserReading | None:
        if not self._sampler.poll(time_s):
            return None
        return measure_range(
            self.world, self.spec, position_ned, roll_rad, pitch_rad, yaw_rad, self._rng, time_s
        )
