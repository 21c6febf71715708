"""The interface every SITL aircraft model offers: a batch of N aircraft stepped together.

Both the 6-DOF rigid-body model (`sitl.dynamics`) and the kinematic model
(`sitl.kinematic`, seed eq 4.1-4.5) implement `AircraftBatch`. Each model accepts
the same *stabilised* commands -- roll, pitch and airspeed -- so the autopilot's
outer loops (course, altitude, path following) and the GUIDED attitude setpoints sit
on top of either without knowing which it drives. The 6-DOF model closes its own
inner loops (roll -> aileron, pitch -> elevator, airspeed -> throttle, yaw damper);
the kinematic model answers them with first-order lags.

All arrays are float64 of shape (N,) unless said otherwise. NED position, radians.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from vision.frames import FloatArray


@dataclass(frozen=True)
class KinematicState:
    """What the rest of the SITL (autopilot, sensors, MAVLink) reads of N aircraft."""

    north_m: FloatArray
    east_m: FloatArray
    down_m: FloatArray
    velocity_ned_mps: FloatArray  # (N, 3) inertial velocity over the ground
    roll_rad: FloatArray
    pitch_rad: FloatArray
    yaw_rad: FloatArray
    p_radps: FloatArray  # body rates
    q_radps: FloatArray
    r_radps: FloatArray
    airspeed_mps: FloatArray
    alpha_rad: FloatArray
    beta_rad: FloatArray
    throttle: FloatArray  # 0..1

    @property
    def altitude_m(self) -> FloatArray:
        return -self.down_m

    @property
    def groundspeed_mps(self) -> FloatArray:
        return np.hypot(self.velocity_ned_mps[:, 0], self.velocity_ned_mps[:, 1])

    @property
    def course_rad(self) -> FloatArray:
        return np.arctan2(self.velocity_ned_mps[:, 1], self.velocity_ned_mps[:, 0])

    @property
    def climb_rate_mps(self) -> FloatArray:
        return -self.velocity_ned_mps[:, 2]


@dataclass(frozen=True)
class StabilisedCommand:
    """Commands to the inner loops of N aircraft.

    `rudder_fraction` (None, or NaN per aircraft: the model's own yaw damper) is a direct
    rudder demand in [-1, 1] of full deflection, ArduPlane's sign (+1 full right rudder,
    nose right); the kinematic model, which has no rudder, ignores it."""

    roll_rad: FloatArray
    pitch_rad: FloatArray
    airspeed_mps: FloatArray
    rudder_fraction: FloatArray | None = None


class AircraftBatch(Protocol):
    """N aircraft of one model, stepped together by one vectorised derivative."""

    @property
    def n(self) -> int: ...

    @property
    def state(self) -> KinematicState: ...

    def full_state(self) -> FloatArray:
        """(N, k) array of the model's whole state vector, for the truth log."""
        ...

    def state_names(self) -> tuple[str, ...]:
        """Names (with units) of the columns of `full_state`."""
        ...

    def step(self, command: StabilisedCommand, wind_ned_mps: FloatArray, dt_s: float) -> None:
        """Advance all N aircraft by dt_s under the commands and the (N, 3) wind (NED, to)."""
        ...
