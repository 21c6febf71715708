"""Reference implementations of the SITL's 6-DOF Aerosonde for bench/sitl_speed.py.

The peers the project's `sitl.sixdof.SixDofBatch` is measured against, written the way one
would write them without tuning: the same equations (Beard & McLain 1st ed. eq 3.14-3.17,
4.9-4.11, 4.18-4.20 with the seed's A.2 / A.6 errata fixed, as `sitl.dynamics`), the same
successive-loop-closure inner loops (the gains of `sitl.inner_loops.design_inner_loops`) and
the same classical RK4 at 100 Hz:

* `PlainRk4Aircraft`: one aircraft in plain Python, the state a list, the derivative built
  from small functions (rotation matrix, air data, coefficients, forces, rigid body) and an
  RK4 over lists;
* `PlainNumpyBatch`: N aircraft as an (N, 12) numpy array, the same functions on columns.

Both are checked against `sitl.dynamics.derivative` in tests/bench/test_plain_sixdof.py, so
the speed ratios compare like with like.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from sitl.airframe import Airframe
from sitl.inner_loops import InnerLoopGains
from sitl.trim import TrimResult

Vector = list[float]


def _rotation(phi: float, theta: float, psi: float) -> list[Vector]:
    """Body -> NED rotation of the 3-2-1 Euler angles (Beard & McLain eq 2.5)."""
    cr, sr = math.cos(phi), math.sin(phi)
    cp, sp = math.cos(theta), math.sin(theta)
    cy, sy = math.cos(psi), math.sin(psi)
    return [
        [cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy],
        [cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy],
        [-sp, sr * cp, cr * cp],
    ]


def _air_data(x: Vector, wind: Vector, gust: Vector,
              rot: list[Vector] | None = None) -> tuple[float, float, float]:
    """(Va, alpha, beta) from the air-relative body velocity (eq 2.8)."""
    if rot is None:
        rot = _rotation(x[6], x[7], x[8])
    rel = [x[3 + i] - (rot[0][i] * wind[0] + rot[1][i] * wind[1] + rot[2][i] * wind[2])
           - gust[i] for i in range(3)]
    va = math.sqrt(rel[0] ** 2 + rel[1] ** 2 + rel[2] ** 2)
    vs = max(va, 0.1)
    return va, math.atan2(rel[2], rel[0]), math.asin(min(1.0, max(-1.0, rel[1] / vs)))


def _lift_drag(alpha: float, af: Airframe) -> tuple[float, float]:
    """C_L (linear blended into a flat plate, eq 4.9-4.10) and the parabolic C_D (eq 4.11)."""
    e_minus = math.exp(-af.blend_m * (alpha - af.alpha0_rad))
    e_plus = math.exp(af.blend_m * (alpha + af.alpha0_rad))
    sigma = (1.0 + e_minus + e_plus) / ((1.0 + e_minus) * (1.0 + e_plus))
    flat = 2.0 * math.copysign(1.0, alpha) * math.sin(alpha) ** 2 * math.cos(alpha)
    c_l = (1.0 - sigma) * (af.c_l0 + af.c_l_alpha * alpha) + sigma * flat
    c_d = af.c_d_p + (af.c_l0 + af.c_l_alpha * alpha) ** 2 / (
        math.pi * af.oswald_efficiency * af.aspect_ratio)
    return c_l, c_d


def _forces_moments(x: Vector, delta: Vector, wind: Vector, gust: Vector, af: Airframe,
                    rot: list[Vector]) -> Vector:
    """Gravity, aerodynamic and propeller forces and moments in body axes (eq 4.18-4.20)."""
    d_e, d_a, d_r, d_t = delta
    p, q, r = x[9], x[10], x[11]
    va, alpha, beta = _air_data(x, wind, gust, rot)
    vs = max(va, 0.1)
    qbar_s = 0.5 * af.air_density_kgpm3 * va * va * af.wing_area_m2
    c_l, c_d = _lift_drag(alpha, af)
    qn, pn, rn = q * af.chord_m / (2 * vs), p * af.span_m / (2 * vs), r * af.span_m / (2 * vs)
    c_lift = c_l + af.c_l_q * qn + af.c_l_delta_e * d_e
    c_drag = c_d + af.c_d_q * qn + af.c_d_delta_e * d_e
    ca, sa = math.cos(alpha), math.sin(alpha)
    mg = af.mass_kg * af.gravity_mps2
    thrust = 0.5 * af.air_density_kgpm3 * af.prop_area_m2 * af.c_prop * (
        (af.k_motor_mps * d_t) ** 2 - va * va)
    # Gravity in body axes is the last row of the rotation: (-s theta, c theta s phi, c c).
    fx = mg * rot[2][0] + qbar_s * (-c_drag * ca + c_lift * sa) + thrust
    fy = mg * rot[2][1] + qbar_s * (
        af.c_y0 + af.c_y_beta * beta + af.c_y_p * pn + af.c_y_r * rn + af.c_y_delta_a * d_a
        + af.c_y_delta_r * d_r)
    fz = mg * rot[2][2] + qbar_s * (-c_drag * sa - c_lift * ca)
    ell = qbar_s * af.span_m * (
        af.c_ell0 + af.c_ell_beta * beta + af.c_ell_p * pn + af.c_ell_r * rn
        + af.c_ell_delta_a * d_a + af.c_ell_delta_r * d_r) - af.k_tp * (af.k_omega * d_t) ** 2
    em = qbar_s * af.chord_m * (af.c_m0 + af.c_m_alpha * alpha + af.c_m_q * qn
                                + af.c_m_delta_e * d_e)
    en = qbar_s * af.span_m * (
        af.c_n0 + af.c_n_beta * beta + af.c_n_p * pn + af.c_n_r * rn + af.c_n_delta_a * d_a
        + af.c_n_delta_r * d_r)
    return [fx, fy, fz, ell, em, en]


def plain_derivative(x: Vector, delta: Vector, wind: Vector, gust: Vector,
                     af: Airframe) -> Vector:
    """The 12-state derivative (eq 3.14-3.17) of one aircraft, plain Python."""
    u, v, w, phi, theta, psi, p, q, r = x[3:12]
    rot = _rotation(phi, theta, psi)
    fx, fy, fz, ell, em, en = _forces_moments(x, delta, wind, gust, af, rot)
    pos_dot = [rot[i][0] * u + rot[i][1] * v + rot[i][2] * w for i in range(3)]
    g1, g2, g3, g4, g5, g6, g7, g8 = af.gammas
    sr, cr = math.sin(phi), math.cos(phi)
    return [
        *pos_dot,
        r * v - q * w + fx / af.mass_kg,
        p * w - r * u + fy / af.mass_kg,
        q * u - p * v + fz / af.mass_kg,
        p + (q * sr + r * cr) * math.tan(theta),
        q * cr - r * sr,
        (q * sr + r * cr) / math.cos(theta),
        g1 * p * q - g2 * q * r + g3 * ell + g4 * en,
        g5 * p * r - g6 * (p * p - r * r) + em / af.jy_kgm2,
        g7 * p * q - g1 * q * r + g4 * ell + g8 * en,
    ]


def _clip(value: Any, lo: float, hi: float) -> Any:
    return np.minimum(np.maximum(value, lo), hi) if isinstance(value, np.ndarray) else (
        min(max(value, lo), hi))


class PlainRk4Aircraft:
    """One aircraft: the SITL's inner loops, then one RK4 step of `plain_derivative`."""

    def __init__(self, af: Airframe, trimmed: TrimResult, gains: InnerLoopGains) -> None:
        self.af, self.gains = af, gains
        self.x = [float(v) for v in trimmed.state]
        self.trim_delta = [float(v) for v in trimmed.delta]
        self.delta = list(self.trim_delta)
        self.integrators = [0.0, 0.0, 0.0]

    def controls(self, command: Vector, wind: Vector, gust: Vector, h: float) -> Vector:
        """Roll, pitch, airspeed and yaw-damper loops (sitl.sixdof module docstring)."""
        g, x, td = self.gains, self.x, self.trim_delta
        va, _, beta = _air_data(x, wind, gust)
        phi, theta, p, q, r = x[6], x[7], x[9], x[10], x[11]
        e_roll = _clip(command[0], -g.roll_limit_rad, g.roll_limit_rad) - phi
        e_pitch = _clip(command[1], -g.pitch_limit_rad, g.pitch_limit_rad) - theta
        e_va = command[2] - va
        turn = g.gravity_mps2 / max(va, 1.0) * math.sin(phi) * math.cos(theta)
        q_turn = turn * math.tan(_clip(phi, -math.radians(75.0), math.radians(75.0)))
        elevator = _clip(td[0] + g.kp_pitch * e_pitch - g.kd_pitch * (q - q_turn),
                         -g.elevator_limit_rad, g.elevator_limit_rad)
        i_roll, i_va, i_beta = self.integrators
        r_raw = td[2] - g.k_yaw_damper * (r - turn) + g.ki_sideslip * i_beta
        a_raw = td[1] + g.kp_roll * e_roll + g.ki_roll * i_roll - g.kd_roll * p
        t_raw = td[3] + g.kp_airspeed * e_va + g.ki_airspeed * i_va
        rudder = _clip(r_raw, -g.rudder_limit_rad, g.rudder_limit_rad)
        aileron = _clip(a_raw, -g.aileron_limit_rad, g.aileron_limit_rad)
        throttle = _clip(t_raw, 0.0, 1.0)
        self.integrators = [i_roll + h * e_roll * (aileron == a_raw),
                            i_va + h * e_va * (throttle == t_raw),
                            i_beta + h * beta * (rudder == r_raw)]
        return [elevator, aileron, rudder, throttle]

    def step(self, command: Vector, wind: Vector, h: float) -> None:
        gust = [0.0, 0.0, 0.0]
        self.delta = self.controls(command, wind, gust, h)
        x, d, af = self.x, self.delta, self.af
        k1 = plain_derivative(x, d, wind, gust, af)
        k2 = plain_derivative([a + 0.5 * h * b for a, b in zip(x, k1, strict=True)], d, wind,
                              gust, af)
        k3 = plain_derivative([a + 0.5 * h * b for a, b in zip(x, k2, strict=True)], d, wind,
                              gust, af)
        k4 = plain_derivative([a + h * b for a, b in zip(x, k3, strict=True)], d, wind, gust, af)
        self.x = [a + h / 6.0 * (b1 + 2 * b2 + 2 * b3 + b4)
                  for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4, strict=True)]


class PlainNumpyBatch(PlainRk4Aircraft):
    """N aircraft: the same functions with every field an (N,) numpy column."""

    def __init__(self, n: int, af: Airframe, trimmed: TrimResult, gains: InnerLoopGains,
                 yaw_rad: np.ndarray) -> None:
        super().__init__(af, trimmed, gains)
        state = np.tile(np.asarray(trimmed.state, dtype=float), (n, 1))
        state[:, 8] = yaw_rad
        self.x = list(state.T.copy())
        self.trim_delta = [float(v) for v in trimmed.delta]
        self.integrators = [np.zeros(n), np.zeros(n), np.zeros(n)]

    def controls(self, command: Vector, wind: Vector, gust: Vector, h: float) -> Vector:
        g, x, td = self.gains, self.x, self.trim_delta
        va, _, beta = _numpy_air_data(x, wind, gust)
        phi, theta, p, q, r = x[6], x[7], x[9], x[10], x[11]
        e_roll = _clip(command[0], -g.roll_limit_rad, g.roll_limit_rad) - phi
        e_pitch = _clip(command[1], -g.pitch_limit_rad, g.pitch_limit_rad) - theta
        e_va = command[2] - va
        turn = g.gravity_mps2 / np.maximum(va, 1.0) * np.sin(phi) * np.cos(theta)
        q_turn = turn * np.tan(_clip(phi, -math.radians(75.0), math.radians(75.0)))
        elevator = _clip(td[0] + g.kp_pitch * e_pitch - g.kd_pitch * (q - q_turn),
                         -g.elevator_limit_rad, g.elevator_limit_rad)
        i_roll, i_va, i_beta = self.integrators
        r_raw = td[2] - g.k_yaw_damper * (r - turn) + g.ki_sideslip * i_beta
        a_raw = td[1] + g.kp_roll * e_roll + g.ki_roll * i_roll - g.kd_roll * p
        t_raw = td[3] + g.kp_airspeed * e_va + g.ki_airspeed * i_va
        rudder = _clip(r_raw, -g.rudder_limit_rad, g.rudder_limit_rad)
        aileron = _clip(a_raw, -g.aileron_limit_rad, g.aileron_limit_rad)
        throttle = _clip(t_raw, 0.0, 1.0)
        self.integrators = [i_roll + h * e_roll * (aileron == a_raw),
                            i_va + h * e_va * (throttle == t_raw),
                            i_beta + h * beta * (rudder == r_raw)]
        return [elevator, aileron, rudder, throttle]

    def step(self, command: Vector, wind: Vector, h: float) -> None:
        gust = [0.0, 0.0, 0.0]
        self.delta = self.controls(command, wind, gust, h)
        x0 = np.array(self.x)
        d, af = self.delta, self.af

        def f(state: np.ndarray) -> np.ndarray:
            return np.array(numpy_derivative(list(state), d, wind, gust, af))

        k1 = f(x0)
        k2 = f(x0 + 0.5 * h * k1)
        k3 = f(x0 + 0.5 * h * k2)
        k4 = f(x0 + h * k3)
        self.x = list(x0 + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4))


def _numpy_air_data(x: Vector, wind: Vector, gust: Vector) -> tuple[Any, Any, Any]:
    cr, sr, cp, sp = np.cos(x[6]), np.sin(x[6]), np.cos(x[7]), np.sin(x[7])
    cy, sy = np.cos(x[8]), np.sin(x[8])
    rot = [[cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy],
           [cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy],
           [-sp, sr * cp, cr * cp]]
    rel = [x[3 + i] - (rot[0][i] * wind[0] + rot[1][i] * wind[1] + rot[2][i] * wind[2])
           - gust[i] for i in range(3)]
    va = np.sqrt(rel[0] ** 2 + rel[1] ** 2 + rel[2] ** 2)
    vs = np.maximum(va, 0.1)
    return va, np.arctan2(rel[2], rel[0]), np.arcsin(np.clip(rel[1] / vs, -1.0, 1.0))


def numpy_derivative(x: Vector, delta: Vector, wind: Vector, gust: Vector,
                     af: Airframe) -> Vector:
    """`plain_derivative` on (N,) columns."""
    u, v, w, phi, theta, psi, p, q, r = x[3:12]
    d_e, d_a, d_r, d_t = delta
    va, alpha, beta = _numpy_air_data(x, wind, gust)
    vs = np.maximum(va, 0.1)
    qbar_s = 0.5 * af.air_density_kgpm3 * va * va * af.wing_area_m2
    e_minus = np.exp(-af.blend_m * (alpha - af.alpha0_rad))
    e_plus = np.exp(af.blend_m * (alpha + af.alpha0_rad))
    sigma = (1.0 + e_minus + e_plus) / ((1.0 + e_minus) * (1.0 + e_plus))
    flat = 2.0 * np.sign(alpha) * np.sin(alpha) ** 2 * np.cos(alpha)
    cl_lin = af.c_l0 + af.c_l_alpha * alpha
    c_l = (1.0 - sigma) * cl_lin + sigma * flat
    c_d = af.c_d_p + cl_lin ** 2 / (math.pi * af.oswald_efficiency * af.aspect_ratio)
    qn, pn, rn = q * af.chord_m / (2 * vs), p * af.span_m / (2 * vs), r * af.span_m / (2 * vs)
    c_lift = c_l + af.c_l_q * qn + af.c_l_delta_e * d_e
    c_drag = c_d + af.c_d_q * qn + af.c_d_delta_e * d_e
    ca, sa = np.cos(alpha), np.sin(alpha)
    mg = af.mass_kg * af.gravity_mps2
    cr, sr, cp, sp = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta)
    cy, sy = np.cos(psi), np.sin(psi)
    thrust = 0.5 * af.air_density_kgpm3 * af.prop_area_m2 * af.c_prop * (
        (af.k_motor_mps * d_t) ** 2 - va * va)
    fx = -mg * sp + qbar_s * (-c_drag * ca + c_lift * sa) + thrust
    fy = mg * cp * sr + qbar_s * (
        af.c_y0 + af.c_y_beta * beta + af.c_y_p * pn + af.c_y_r * rn + af.c_y_delta_a * d_a
        + af.c_y_delta_r * d_r)
    fz = mg * cp * cr + qbar_s * (-c_drag * sa - c_lift * ca)
    ell = qbar_s * af.span_m * (
        af.c_ell0 + af.c_ell_beta * beta + af.c_ell_p * pn + af.c_ell_r * rn
        + af.c_ell_delta_a * d_a + af.c_ell_delta_r * d_r) - af.k_tp * (af.k_omega * d_t) ** 2
    em = qbar_s * af.chord_m * (af.c_m0 + af.c_m_alpha * alpha + af.c_m_q * qn
                                + af.c_m_delta_e * d_e)
    en = qbar_s * af.span_m * (
        af.c_n0 + af.c_n_beta * beta + af.c_n_p * pn + af.c_n_r * rn + af.c_n_delta_a * d_a
        + af.c_n_delta_r * d_r)
    g1, g2, g3, g4, g5, g6, g7, g8 = af.gammas
    return [
        cp * cy * u + (sr * sp * cy - cr * sy) * v + (cr * sp * cy + sr * sy) * w,
        cp * sy * u + (sr * sp * sy + cr * cy) * v + (cr * sp * sy - sr * cy) * w,
        -sp * u + sr * cp * v + cr * cp * w,
        r * v - q * w + fx / af.mass_kg,
        p * w - r * u + fy / af.mass_kg,
        q * u - p * v + fz / af.mass_kg,
        p + (q * sr + r * cr) * np.tan(theta),
        q * cr - r * sr,
        (q * sr + r * cr) / cp,
        g1 * p * q - g2 * q * r + g3 * ell + g4 * en,
        g5 * p * r - g6 * (p * p - r * r) + em / af.jy_kgm2,
        g7 * p * q - g1 * q * r + g4 * ell + g8 * en,
    ]
