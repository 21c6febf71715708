"""The ground start: one aircraft held on the runway until its lift exceeds its weight.

`GroundStartAircraft` is an `AircraftBatch` of one aircraft that begins at rest on the
ground at home. While on the ground the state is a point on the runway (altitude 0, wings
level, on its heading) and only the speed along the runway integrates:

    m dV/dt = F_prop(delta_t, V) - D(V, alpha) - mu (m g - L(V, alpha))      (ground roll)

with the airframe's own propeller F = 0.5 rho S_prop C_prop ((k_motor delta_t)^2 - V^2),
drag D = 0.5 rho V^2 S (C_D0 + C_D_alpha alpha), lift L = 0.5 rho V^2 S (C_L0 + C_L_alpha
alpha) and rolling friction mu = `ROLLING_FRICTION`. The body pitches up to the commanded
pitch, at most `MAX_ROTATION_RAD` (the tail on the runway), so alpha is that pitch. The
throttle is zero while disarmed (`set_armed`), else the airspeed command's demand,
delta_t = clamp((V_cmd - V) / `THROTTLE_SPEED_BAND_MPS`, 0, 1). Lift-off is the first step
with L >= m g: the airborne model (`factory`) takes over at that point, speed and heading,
and flies from then on. The ground is a floor: an airborne aircraft that comes down to
altitude 0 is on the ground again, rolling out at its ground speed (a landing; a crash if
it came down fast, reported as such by `touchdown_sink_mps`).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from sitl.aircraft import AircraftBatch, KinematicState, StabilisedCommand
from sitl.airframe import Airframe
from vision.frames import FloatArray

ROLLING_FRICTION = 0.04
"""Rolling friction coefficient of wheels on a paved runway."""

BRAKING_FRICTION = 0.3
"""Friction once landed with the throttle closed (wheel brakes)."""

MAX_ROTATION_RAD = math.radians(12.0)
"""Highest pitch the aircraft can take on its wheels before the tail strikes."""

THROTTLE_SPEED_BAND_MPS = 2.0
"""Airspeed error over which the ground-roll throttle goes from 0 to full."""

AirborneFactory = Callable[[float, float, float, float, float], AircraftBatch]
"""(north_m, east_m, altitude_m, yaw_rad, airspeed_mps) -> the airborne model there."""


def ground_forces_n(airframe: Airframe, speed_mps: float, alpha_rad: float,
                    throttle: float) -> tuple[float, float]:
    """(net force along the runway, lift) in newtons for the ground-roll equation above."""
    a = airframe
    q_s = 0.5 * a.air_density_kgpm3 * speed_mps**2 * a.wing_area_m2
    thrust = (0.5 * a.air_density_kgpm3 * a.prop_area_m2 * a.c_prop
              * ((a.k_motor_mps * throttle) ** 2 - speed_mps**2))
    drag = q_s * (a.c_d0 + a.c_d_alpha * alpha_rad)
    lift = q_s * (a.c_l0 + a.c_l_alpha * alpha_rad)
    weight = a.mass_kg * a.gravity_mps2
    friction = ROLLING_FRICTION if throttle > 0.0 else BRAKING_FRICTION
    rolling = friction * max(weight - lift, 0.0) if speed_mps > 0.0 else 0.0
    return thrust - drag - rolling, lift


def liftoff_speed_mps(airframe: Airframe, alpha_rad: float = MAX_ROTATION_RAD) -> float:
    """Speed at which lift equals weight at `alpha_rad`: sqrt(2 m g / (rho S C_L))."""
    a = airframe
    c_l = a.c_l0 + a.c_l_alpha * alpha_rad
    return math.sqrt(2.0 * a.mass_kg * a.gravity_mps2 / (a.air_density_kgpm3 * a.wing_area_m2
                                                          * c_l))


def _one(value: float) -> FloatArray:
    return np.array([float(value)])


class GroundStartAircraft:
    """An `AircraftBatch` of one aircraft starting at rest on the runway; see the module."""

    def __init__(self, factory: AirborneFactory, airframe: Airframe, north_m: float,
                 east_m: float, yaw_rad: float) -> None:
        if not all(math.isfinite(v) for v in (north_m, east_m, yaw_rad)):
            raise ValueError("GroundStartAircraft: position and heading must be finite")
        self.factory = factory
        self.airframe = airframe
        self.north_m = north_m
        self.east_m = east_m
        self.yaw_rad = yaw_rad
        self.speed_mps = 0.0
        self.pitch_rad = 0.0
        self.throttle = 0.0
        self.armed = False
        self.airborne: AircraftBatch | None = None
        self.liftoffs = 0
        self.touchdown_sink_mps: float | None = None
        # The airborne model's column names, for a truth log started on the ground.
        self._names = factory(north_m, east_m, 1.0, yaw_rad,
                              liftoff_speed_mps(airframe)).state_names()

    @property
    def n(self) -> int:
        return 1

    @property
    def on_ground(self) -> bool:
        return self.airborne is None

    def set_armed(self, armed: bool) -> None:
        self.armed = bool(armed)

    @property
    def state(self) -> KinematicState:
        if self.airborne is not None:
            return self.airborne.state
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        return KinematicState(
            north_m=_one(self.north_m), east_m=_one(self.east_m), down_m=_one(0.0),
            velocity_ned_mps=np.array([[self.speed_mps * c, self.speed_mps * s, 0.0]]),
            roll_rad=_one(0.0), pitch_rad=_one(self.pitch_rad), yaw_rad=_one(self.yaw_rad),
            p_radps=_one(0.0), q_radps=_one(0.0), r_radps=_one(0.0),
            airspeed_mps=_one(self.speed_mps), alpha_rad=_one(self.pitch_rad),
            beta_rad=_one(0.0), throttle=_one(self.throttle))

    def full_state(self) -> FloatArray:
        if self.airborne is not None:
            return self.airborne.full_state()
        return np.full((1, len(self._names)), np.nan)

    def state_names(self) -> tuple[str, ...]:
        return self._names

    def step(self, command: StabilisedCommand, wind_ned_mps: FloatArray, dt_s: float) -> None:
        if self.airborne is not None:
            self.airborne.step(command, wind_ned_mps, dt_s)
            s = self.airborne.state
            if float(s.down_m[0]) >= 0.0:
                self._touch_down(s)
            return
        self.pitch_rad = min(max(float(command.pitch_rad[0]), 0.0), MAX_ROTATION_RAD)
        demand = float(command.airspeed_mps[0]) - self.speed_mps
        self.throttle = (min(max(demand / THROTTLE_SPEED_BAND_MPS, 0.0), 1.0)
                         if self.armed else 0.0)
        force, lift = ground_forces_n(self.airframe, self.speed_mps, self.pitch_rad,
                                      self.throttle)
        self.speed_mps = max(self.speed_mps + force / self.airframe.mass_kg * dt_s, 0.0)
        self.north_m += self.speed_mps * math.cos(self.yaw_rad) * dt_s
        self.east_m += self.speed_mps * math.sin(self.yaw_rad) * dt_s
        if lift >= self.airframe.mass_kg * self.airframe.gravity_mps2:
            self.airborne = self.factory(self.north_m, self.east_m, 0.05, self.yaw_rad,
                                         self.speed_mps)
            self.liftoffs += 1

    def _touch_down(self, s: KinematicState) -> None:
        self.touchdown_sink_mps = float(s.velocity_ned_mps[0, 2])
        self.north_m, self.east_m = float(s.north_m[0]), float(s.east_m[0])
        self.yaw_rad = float(s.yaw_rad[0])
        self.speed_mps = float(s.groundspeed_mps[0])
        self.pitch_rad = 0.0
        self.airborne = None


def ground_start(factory: AirborneFactory, airframe: Airframe, north_m: float, east_m: float,
                 yaw_rad: float) -> GroundStartAircraft:
    """The ground-start aircraft at (north_m, east_m) on the runway heading `yaw_rad`."""
    return GroundStartAircraft(factory, airframe, north_m, east_m, yaw_rad)
