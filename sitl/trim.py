"""Trim of the 6-DOF model: wings-level or coordinated-turn flight at (Va, gamma, R).

Beard & McLain 1st ed. ch. 5.3: a trim is a state and control at which
    pd_dot = -Va sin(gamma), psi_dot = Va cos(gamma) / R
and every other derivative of (u, v, w, phi, theta, p, q, r) vanishes. Trimmed flight is
coordinated: beta = 0 (without it the trims form a one-parameter family of steady
sideslips). The unknowns are (alpha, theta, phi, delta_e, delta_a, delta_r, delta_t);
the body velocity is built from (Va, alpha) and the body rates from the turn rate, so
the 10 conditions are solved by nonlinear least squares (scipy.optimize.least_squares) on
the scalar derivative of `sitl.dynamics_scalar`. Theta is solved for rather than set to
alpha + gamma, which holds only for beta = 0 and wings level. Trim is in still air:
the aircraft trims with respect to the air mass.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from sitl.airframe import Airframe
from sitl.dynamics_scalar import make_scalar_derivative
from vision.frames import FloatArray

RESIDUAL_TOLERANCE = 1e-8


@dataclass(frozen=True)
class TrimResult:
    """A trimmed state (12,), controls (4,) [e, a, r, t], and what they were solved for."""

    state: FloatArray
    delta: FloatArray
    airspeed_mps: float
    gamma_rad: float
    turn_radius_m: float
    alpha_rad: float
    beta_rad: float
    residual_norm: float


def _trim_state(unknowns: FloatArray, va: float, turn_rate: float) -> tuple[float, ...]:
    alpha, theta, phi = unknowns[:3]
    u = va * math.cos(alpha)
    v = 0.0
    w = va * math.sin(alpha)
    p = -turn_rate * math.sin(theta)
    q = turn_rate * math.sin(phi) * math.cos(theta)
    r = turn_rate * math.cos(phi) * math.cos(theta)
    return (0.0, 0.0, 0.0, u, v, w, phi, theta, 0.0, p, q, r)


def trim(
    airframe: Airframe,
    airspeed_mps: float,
    gamma_rad: float = 0.0,
    turn_radius_m: float = math.inf,
) -> TrimResult:
    """Solve the trim at airspeed Va, flight-path angle gamma and turn radius R.

    R = inf is wings-level; R > 0 turns right (yaw increasing), R < 0 turns left.
    Raises ValueError for impossible inputs, no convergence, or controls outside limits.
    """
    if not (math.isfinite(airspeed_mps) and airspeed_mps > 0.0):
        raise ValueError(f"airspeed_mps must be positive and finite, got {airspeed_mps}")
    if not (math.isfinite(gamma_rad) and abs(gamma_rad) < math.pi / 2):
        raise ValueError(f"gamma_rad must lie in (-pi/2, pi/2), got {gamma_rad}")
    if math.isnan(turn_radius_m) or turn_radius_m == 0.0:
        raise ValueError(f"turn_radius_m must be nonzero (inf for straight), got {turn_radius_m}")
    va = float(airspeed_mps)
    turn_rate = 0.0 if math.isinf(turn_radius_m) else va * math.cos(gamma_rad) / turn_radius_m
    f = make_scalar_derivative(airframe)
    zero3 = (0.0, 0.0, 0.0)
    target = np.zeros(10)
    target[0] = -va * math.sin(gamma_rad)
    target[6] = turn_rate

    def residual(z: FloatArray) -> FloatArray:
        x = _trim_state(z, va, turn_rate)
        d = f(x, (float(z[3]), float(z[4]), float(z[5]), float(z[6])), zero3, zero3)
        return np.asarray(d[2:], dtype=np.float64) - target

    phi0 = math.atan(va * turn_rate / airframe.gravity_mps2)
    z0 = np.array([0.05, gamma_rad + 0.05, phi0, -0.1, 0.0, 0.0, 0.5])
    sol = least_squares(residual, z0, xtol=1e-14, ftol=1e-14, gtol=1e-14, method="lm")
    res = float(np.linalg.norm(residual(sol.x)))
    if not np.isfinite(res) or res > RESIDUAL_TOLERANCE:
        raise ValueError(
            f"trim did not converge for Va={va} m/s, gamma={gamma_rad} rad, R={turn_radius_m} m "
            f"(residual {res:.3g}): the airframe cannot hold this flight condition "
            "(below its stall speed, or a turn too tight)"
        )
    z = sol.x
    limits = (airframe.elevator_limit_rad, airframe.aileron_limit_rad, airframe.rudder_limit_rad)
    for name, value, limit in zip(("elevator", "aileron", "rudder"), z[3:6], limits, strict=True):
        if abs(value) > limit:
            raise ValueError(f"trim needs {name} {value:.3f} rad, beyond its limit {limit:.3f}")
    if not 0.0 <= z[6] <= 1.0:
        raise ValueError(f"trim needs throttle {z[6]:.3f}, outside [0, 1]")
    if abs(z[0]) >= airframe.alpha0_rad:
        raise ValueError(f"trim angle of attack {z[0]:.3f} rad is past stall")
    return TrimResult(
        state=np.array(_trim_state(z, va, turn_rate)),
        delta=np.array(z[3:7], dtype=np.float64),
        airspeed_mps=va,
        gamma_rad=float(gamma_rad),
        turn_radius_m=float(turn_radius_m),
        alpha_rad=float(z[0]),
        beta_rad=0.0,
        residual_norm=res,
    )
