"""Kinematic fixed-wing model in wind (seed eq 4.1-4.5), extended with a pitch channel.

States, per aircraft: north, east, down (m), yaw psi, airspeed Va (m/s), roll phi,
pitch theta (rad). With wind (w_n, w_e, w_d) blowing TO, in NED:

    n_dot     = Va cos(theta) cos(psi) + w_n          seed (4.1)
    e_dot     = Va cos(theta) sin(psi) + w_e          seed (4.2)
    d_dot     = -Va sin(theta) + w_d                  extension: flight path = pitch
    psi_dot   = g / Va tan(phi)                       seed (4.3), coordinated turn
    Va_dot    = alpha_V (Va_c - Va)                   seed (4.4)
    phi_dot   = alpha_phi (phi_c - phi)               seed (4.5)
    theta_dot = alpha_theta (theta_c - theta)         extension

The seed writes n_dot = Va cos(psi) + ...: a planar model. The cos(theta) factor keeps
the air-relative speed equal to Va when the extension climbs; at theta = 0 the two are
the same. Angle of attack and sideslip are zero by construction (the body x axis is the
air-relative velocity). The model has no engine; `throttle` reports where Va sits
between the airspeed limits, a stand-in for telemetry only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sitl.aircraft import KinematicState, StabilisedCommand
from sitl.batch_input import as_batch_field, check_single_step_inputs, check_step_inputs
from sitl.elementwise import ARRAY_OPS, SCALAR_OPS, Field, Ops
from vision.frames import FloatArray

GRAVITY_MPS2 = 9.80665

STATE_NAMES: tuple[str, ...] = (
    "north_m",
    "east_m",
    "down_m",
    "yaw_rad",
    "airspeed_mps",
    "roll_rad",
    "pitch_rad",
)


@dataclass(frozen=True)
class KinematicParams:
    """Time constants and limits of the kinematic model.

    alpha_phi = 10 1/s gives a first-order roll response with the 10-90 % rise time
    (2.2 / alpha_phi = 0.22 s) and settling time (4 / alpha_phi = 0.4 s) of the 6-DOF
    model's roll loop, measured 0.20 s and 0.28 s on a 30 deg step (docs/aircraft-model.md).
    """

    alpha_phi_per_s: float = 10.0
    alpha_theta_per_s: float = 3.0
    alpha_v_per_s: float = 0.5
    roll_limit_rad: float = math.radians(45.0)
    pitch_limit_rad: float = math.radians(20.0)
    airspeed_min_mps: float = 12.0
    airspeed_max_mps: float = 35.0
    max_substep_s: float = 0.01
    gravity_mps2: float = GRAVITY_MPS2

    def __post_init__(self) -> None:
        for name in ("alpha_phi_per_s", "alpha_theta_per_s", "alpha_v_per_s", "max_substep_s",
                     "gravity_mps2"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be positive and finite, got {value}")
        if not 0.0 < self.roll_limit_rad < math.pi / 2:
            raise ValueError(f"roll_limit_rad must be in (0, pi/2), got {self.roll_limit_rad}")
        if not 0.0 < self.pitch_limit_rad < math.pi / 2:
            raise ValueError(f"pitch_limit_rad must be in (0, pi/2), got {self.pitch_limit_rad}")
        if not 0.0 < self.airspeed_min_mps < self.airspeed_max_mps:
            raise ValueError(
                "need 0 < airspeed_min_mps < airspeed_max_mps, got "
                f"{self.airspeed_min_mps}, {self.airspeed_max_mps}"
            )


def kinematic_derivative(
    x: tuple[Field, ...],
    command: tuple[Field, Field, Field],
    wind_ned_mps: tuple[Field, Field, Field],
    params: KinematicParams,
    ops: Ops,
) -> tuple[Field, ...]:
    """Time derivative of the kinematic state (seed eq 4.1-4.5 plus pitch), one column a field.

    `x` is (north, east, down, yaw, airspeed, roll, pitch); `command` is the already
    limited (roll_c, pitch_c, airspeed_c); the wind blows TO.
    """
    _, _, _, psi, va, phi, theta = x
    roll_c, pitch_c, va_c = command
    horizontal = va * ops.cos(theta)
    return (
        horizontal * ops.cos(psi) + wind_ned_mps[0],
        horizontal * ops.sin(psi) + wind_ned_mps[1],
        -va * ops.sin(theta) + wind_ned_mps[2],
        params.gravity_mps2 / va * ops.tan(phi),
        params.alpha_v_per_s * (va_c - va),
        params.alpha_phi_per_s * (roll_c - phi),
        params.alpha_theta_per_s * (pitch_c - theta),
    )


def _rk4(
    x: tuple[Field, ...],
    command: tuple[Field, Field, Field],
    wind: tuple[Field, Field, Field],
    params: KinematicParams,
    ops: Ops,
    h: float,
) -> tuple[Field, ...]:
    k1 = kinematic_derivative(x, command, wind, params, ops)
    x2 = tuple(xi + 0.5 * h * ki for xi, ki in zip(x, k1, strict=True))
    k2 = kinematic_derivative(x2, command, wind, params, ops)
    x3 = tuple(xi + 0.5 * h * ki for xi, ki in zip(x, k2, strict=True))
    k3 = kinematic_derivative(x3, command, wind, params, ops)
    x4 = tuple(xi + h * ki for xi, ki in zip(x, k3, strict=True))
    k4 = kinematic_derivative(x4, command, wind, params, ops)
    return tuple(
        xi + h / 6.0 * (a + 2.0 * b + 2.0 * c + d)
        for xi, a, b, c, d in zip(x, k1, k2, k3, k4, strict=True)
    )


class KinematicBatch:
    """N kinematic aircraft (seed eq 4.1-4.5 + pitch) stepped together; an `AircraftBatch`.

    Integrates with RK4 at `params.max_substep_s` or finer whatever dt `step` is given.
    Commands are limited to the roll, pitch and airspeed limits before they act.
    """

    def __init__(
        self,
        n: int,
        *,
        north_m: float | FloatArray = 0.0,
        east_m: float | FloatArray = 0.0,
        altitude_m: float | FloatArray = 100.0,
        yaw_rad: float | FloatArray = 0.0,
        airspeed_mps: float | FloatArray = 25.0,
        params: KinematicParams | None = None,
    ) -> None:
        if not isinstance(n, int) or n < 1:
            raise ValueError(f"n must be a positive integer, got {n!r}")
        self._n = n
        self.params = params if params is not None else KinematicParams()
        va = as_batch_field(airspeed_mps, n, "airspeed_mps")
        if np.any(va < self.params.airspeed_min_mps) or np.any(va > self.params.airspeed_max_mps):
            raise ValueError(
                f"airspeed_mps must lie in [{self.params.airspeed_min_mps}, "
                f"{self.params.airspeed_max_mps}], got {va}"
            )
        self._x = np.column_stack(
            [
                as_batch_field(north_m, n, "north_m"),
                as_batch_field(east_m, n, "east_m"),
                -as_batch_field(altitude_m, n, "altitude_m"),
                as_batch_field(yaw_rad, n, "yaw_rad"),
                va,
                np.zeros(n),
                np.zeros(n),
            ]
        )
        self._wind = np.zeros((n, 3))
        self._rates = np.zeros((n, 3))  # Euler-angle rates of the last derivative

    @property
    def n(self) -> int:
        return self._n

    def state_names(self) -> tuple[str, ...]:
        return STATE_NAMES

    def full_state(self) -> FloatArray:
        return self._x.copy()

    @property
    def state(self) -> KinematicState:
        x = self._x
        psi, va, phi, theta = x[:, 3], x[:, 4], x[:, 5], x[:, 6]
        horizontal = va * np.cos(theta)
        velocity = np.column_stack(
            [horizontal * np.cos(psi), horizontal * np.sin(psi), -va * np.sin(theta)]
        ) + self._wind
        phi_dot, theta_dot, psi_dot = self._rates[:, 0], self._rates[:, 1], self._rates[:, 2]
        # Body rates from Euler rates (Beard & McLain eq 3.2 inverted).
        p = phi_dot - psi_dot * np.sin(theta)
        q = theta_dot * np.cos(phi) + psi_dot * np.sin(phi) * np.cos(theta)
        r = -theta_dot * np.sin(phi) + psi_dot * np.cos(phi) * np.cos(theta)
        span = self.params.airspeed_max_mps - self.params.airspeed_min_mps
        throttle = np.clip((va - self.params.airspeed_min_mps) / span, 0.0, 1.0)
        zeros = np.zeros(self._n)
        return KinematicState(
            north_m=x[:, 0].copy(),
            east_m=x[:, 1].copy(),
            down_m=x[:, 2].copy(),
            velocity_ned_mps=velocity,
            roll_rad=phi.copy(),
            pitch_rad=theta.copy(),
            yaw_rad=np.arctan2(np.sin(psi), np.cos(psi)),
            p_radps=p,
            q_radps=q,
            r_radps=r,
            airspeed_mps=va.copy(),
            alpha_rad=zeros,
            beta_rad=zeros.copy(),
            throttle=throttle,
        )

    def step(self, command: StabilisedCommand, wind_ned_mps: FloatArray, dt_s: float) -> None:
        p = self.params
        substeps = max(1, math.ceil(dt_s / p.max_substep_s - 1e-9))
        h = dt_s / substeps
        ops = SCALAR_OPS if self._n == 1 else ARRAY_OPS
        limited: tuple[Field, Field, Field]
        w: tuple[Field, Field, Field]
        if self._n == 1:
            roll1, pitch1, va1, w = check_single_step_inputs(command, wind_ned_mps, dt_s)
            x: tuple[Field, ...] = tuple(self._x[0].tolist())
            limited = (roll1, pitch1, va1)
            wind = np.array([w])
        else:
            roll_c, pitch_c, va_c, wind = check_step_inputs(command, wind_ned_mps, dt_s,
                                                            self._n)
            x = tuple(self._x[:, i] for i in range(self._x.shape[1]))
            limited = (roll_c, pitch_c, va_c)
            w = (wind[:, 0], wind[:, 1], wind[:, 2])
        cmd = (
            ops.clip(limited[0], -p.roll_limit_rad, p.roll_limit_rad),
            ops.clip(limited[1], -p.pitch_limit_rad, p.pitch_limit_rad),
            ops.clip(limited[2], p.airspeed_min_mps, p.airspeed_max_mps),
        )
        for _ in range(substeps):
            x = _rk4(x, cmd, w, p, ops, h)
        d = kinematic_derivative(x, cmd, w, p, ops)
        if self._n == 1:
            self._x[0, :] = x
            self._rates[0, :] = (d[5], d[6], d[3])
        else:
            self._x = np.column_stack(x)
            self._rates = np.column_stack([d[5], d[6], d[3]])
        self._wind = wind
