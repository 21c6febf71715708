"""6-DOF rigid-body equations of motion of a fixed-wing UAV: forces, moments, derivative, RK4.

State, 12 columns (Beard & McLain ch. 3; seed Appendix A):
    pn, pe, pd (m, NED), u, v, w (m/s, inertial velocity in body axes),
    phi, theta, psi (rad, 3-2-1 Euler), p, q, r (rad/s, body rates).
Controls, 4 columns: [elevator, aileron, rudder (rad), throttle (0..1)].
Wind: steady wind in NED, blowing TO, plus gusts in body axes; the air-relative
velocity is (u, v, w) - R^T w_ned - gust_body (Beard & McLain eq 2.8).

Forces and moments follow Beard & McLain 1st ed. eq 4.18-4.20 with the seed's A.2
erratum fixed (moments use C_l b, C_m c_bar, C_n b); the lift blends the linear model
into a flat plate past stall through the sigmoid sigma(alpha) (eq 4.10), drag is the
parabolic C_D_p + C_L_lin^2 / (pi e AR) (eq 4.11). The rotational dynamics use the
Gamma coefficients of eq 3.13 with the seed's A.6 erratum fixed:
    p_dot = G1 p q - G2 q r + G3 l + G4 n
    q_dot = G5 p r - G6 (p^2 - r^2) + m / Jy
    r_dot = G7 p q - G1 q r + G4 l + G8 n.

Every function here is written once against `sitl.elementwise.Ops` so it runs on
floats (one aircraft, fast) or on (N,) arrays (a batch); the array wrappers at the
end take and return (N, k) arrays.
"""

from __future__ import annotations

import math

import numpy as np

from sitl.airframe import Airframe
from sitl.elementwise import ARRAY_OPS, Field, Ops
from vision.frames import FloatArray

STATE_NAMES: tuple[str, ...] = (
    "north_m", "east_m", "down_m", "u_mps", "v_mps", "w_mps",
    "roll_rad", "pitch_rad", "yaw_rad", "p_radps", "q_radps", "r_radps",
)
CONTROL_NAMES: tuple[str, ...] = ("elevator_rad", "aileron_rad", "rudder_rad", "throttle")

# Below this airspeed the rate-derivative terms (c q / 2 Va) are evaluated at it, so a
# tail-slide or a standing start cannot divide by zero.
MIN_AIRSPEED_FOR_AERO_MPS = 0.1

Fields12 = tuple[Field, ...]  # the 12 state columns
Fields6 = tuple[Field, Field, Field, Field, Field, Field]
Fields3 = tuple[Field, Field, Field]
Fields4 = tuple[Field, Field, Field, Field]


Attitude = tuple[Field, ...]  # cos/sin phi, cos/sin theta, R00, R01, ..., R22


def attitude(x: Fields12, ops: Ops) -> Attitude:
    """(cos phi, sin phi, cos theta, sin theta, R00 .. R22), R = body -> NED (3-2-1).

    Computed once per derivative and shared by the air data, gravity and kinematics.
    """
    cr, sr, cp, sp = ops.cos(x[6]), ops.sin(x[6]), ops.cos(x[7]), ops.sin(x[7])
    cy, sy = ops.cos(x[8]), ops.sin(x[8])
    sr_sp, cr_sp = sr * sp, cr * sp
    return (cr, sr, cp, sp,
            cp * cy, sr_sp * cy - cr * sy, cr_sp * cy + sr * sy,
            cp * sy, sr_sp * sy + cr * cy, cr_sp * sy - sr * cy,
            -sp, sr * cp, cr * cp)


def stall_blend(alpha: Field, af: Airframe, ops: Ops) -> Field:
    """sigma(alpha) of Beard & McLain eq 4.10: ~0 below the stall angle alpha0, ~1 beyond."""
    m, a0 = af.blend_m, af.alpha0_rad
    e_minus = ops.exp(-m * (alpha - a0))
    e_plus = ops.exp(m * (alpha + a0))
    return (1.0 + e_minus + e_plus) / ((1.0 + e_minus) * (1.0 + e_plus))


def lift_coefficient(alpha: Field, af: Airframe, ops: Ops) -> Field:
    """C_L(alpha): linear lift blended into flat-plate lift 2 sign(a) sin^2 a cos a (eq 4.9)."""
    sigma = stall_blend(alpha, af, ops)
    sa = ops.sin(alpha)
    flat_plate = 2.0 * ops.sign(alpha) * sa * sa * ops.cos(alpha)
    return (1.0 - sigma) * (af.c_l0 + af.c_l_alpha * alpha) + sigma * flat_plate


def drag_coefficient(alpha: Field, af: Airframe, ops: Ops) -> Field:
    """C_D(alpha) = C_D_p + (C_L0 + C_L_alpha alpha)^2 / (pi e AR), Beard & McLain eq 4.11."""
    cl_lin = af.c_l0 + af.c_l_alpha * alpha
    return af.c_d_p + cl_lin * cl_lin / (math.pi * af.oswald_efficiency * af.aspect_ratio)


def air_data(
    x: Fields12, wind_ned: Fields3, gust_body: Fields3, ops: Ops, att: Attitude | None = None
) -> tuple[Field, Field, Field, Field, Field, Field]:
    """(Va, alpha, beta, u_r, v_r, w_r): airspeed, angles and air-relative body velocity.

    Beard & McLain eq 2.8: (u_r, v_r, w_r) = (u, v, w) - R^T w_ned - gust_body,
    Va = |.|, alpha = atan2(w_r, u_r), beta = asin(v_r / Va).
    """
    u, v, w = x[3], x[4], x[5]
    _, _, _, _, r00, r01, r02, r10, r11, r12, r20, r21, r22 = (
        attitude(x, ops) if att is None else att)
    wn, we, wd = wind_ned
    wbx = r00 * wn + r10 * we + r20 * wd  # R^T w_ned
    wby = r01 * wn + r11 * we + r21 * wd
    wbz = r02 * wn + r12 * we + r22 * wd
    ur = u - wbx - gust_body[0]
    vr = v - wby - gust_body[1]
    wr = w - wbz - gust_body[2]
    va = ops.sqrt(ur * ur + vr * vr + wr * wr)
    va_safe = ops.clip(va, MIN_AIRSPEED_FOR_AERO_MPS, math.inf)
    alpha = ops.atan2(wr, ur)
    beta = ops.asin(ops.clip(vr / va_safe, -1.0, 1.0))
    return va, alpha, beta, ur, vr, wr


def gravity_force(x: Fields12, af: Airframe, ops: Ops, att: Attitude | None = None) -> Fields3:
    """Gravity in body axes, m g (-sin theta, cos theta sin phi, cos theta cos phi) (eq 4.18)."""
    mg = af.mass_kg * af.gravity_mps2
    a = attitude(x, ops) if att is None else att
    return (mg * a[10], mg * a[11], mg * a[12])


def _linear(constant: Field, terms: tuple[tuple[float, Field], ...]) -> Field:
    """constant + sum(coefficient * term), skipping zero coefficients (many are, and each
    product costs an array allocation in the batch path)."""
    acc = constant
    for coefficient, term in terms:
        if coefficient != 0.0:
            acc = acc + coefficient * term
    return acc


def aero_forces_moments(
    x: Fields12, delta: Fields4, va: Field, alpha: Field, beta: Field, af: Airframe, ops: Ops
) -> Fields6:
    """Aerodynamic forces (fx, fy, fz) in body axes and moments (l, m, n), eq 4.18-4.20.

    Lift and drag act in the stability frame and are rotated to body axes by alpha:
    C_X = -C_D cos a + C_L sin a, C_Z = -C_D sin a - C_L cos a (Beard & McLain eq 4.19).
    """
    d_e, d_a, d_r = delta[0], delta[1], delta[2]
    p, q, r = x[9], x[10], x[11]
    va_safe = ops.clip(va, MIN_AIRSPEED_FOR_AERO_MPS, math.inf)
    qbar_s = 0.5 * af.air_density_kgpm3 * va * va * af.wing_area_m2
    ca, sa = ops.cos(alpha), ops.sin(alpha)
    c_l = lift_coefficient(alpha, af, ops)
    c_d = drag_coefficient(alpha, af, ops)
    c_half_va = af.chord_m / (2.0 * va_safe)
    b_half_va = af.span_m / (2.0 * va_safe)
    qn = q * c_half_va
    pn = p * b_half_va
    rn = r * b_half_va
    c_lift = _linear(c_l, ((af.c_l_q, qn), (af.c_l_delta_e, d_e)))
    c_drag = _linear(c_d, ((af.c_d_q, qn), (af.c_d_delta_e, d_e)))
    fx = qbar_s * (c_lift * sa - c_drag * ca)
    fz = qbar_s * (-c_drag * sa - c_lift * ca)
    fy = qbar_s * _linear(af.c_y0, ((af.c_y_beta, beta), (af.c_y_p, pn), (af.c_y_r, rn),
                                    (af.c_y_delta_a, d_a), (af.c_y_delta_r, d_r)))
    ell = (qbar_s * af.span_m) * _linear(af.c_ell0, (
        (af.c_ell_beta, beta), (af.c_ell_p, pn), (af.c_ell_r, rn), (af.c_ell_delta_a, d_a),
        (af.c_ell_delta_r, d_r)))
    em = (qbar_s * af.chord_m) * _linear(af.c_m0, (
        (af.c_m_alpha, alpha), (af.c_m_q, qn), (af.c_m_delta_e, d_e)))
    en = (qbar_s * af.span_m) * _linear(af.c_n0, (
        (af.c_n_beta, beta), (af.c_n_p, pn), (af.c_n_r, rn), (af.c_n_delta_a, d_a),
        (af.c_n_delta_r, d_r)))
    return fx, fy, fz, ell, em, en


def propeller_force_moment(throttle: Field, va: Field, af: Airframe) -> tuple[Field, Field]:
    """(thrust along body x, rolling moment): the 1st-edition model, Beard & McLain eq 4.18-4.20.

    F = 0.5 rho S_prop C_prop ((k_motor delta_t)^2 - Va^2), l = -k_Tp (k_Omega delta_t)^2.
    """
    kt = af.k_motor_mps * throttle
    thrust = 0.5 * af.air_density_kgpm3 * af.prop_area_m2 * af.c_prop * (kt * kt - va * va)
    ko = af.k_omega * throttle
    return thrust, -af.k_tp * ko * ko


def rigid_body_derivative(
    x: Fields12, fm: Fields6, af: Airframe, ops: Ops, att: Attitude | None = None
) -> Fields12:
    """Beard & McLain eq 3.14-3.17 given total body forces and moments `fm` = (fx..n).

    Position: R(phi, theta, psi) (u, v, w); velocity: Coriolis + F/m; Euler angle
    kinematics; rotational dynamics with the corrected Gamma terms (seed A.6 erratum).
    """
    u, v, w, p, q, r = x[3], x[4], x[5], x[9], x[10], x[11]
    fx, fy, fz, ell, em, en = fm
    cr, sr, cp, sp, r00, r01, r02, r10, r11, r12, r20, r21, r22 = (
        attitude(x, ops) if att is None else att)
    pn_dot = r00 * u + r01 * v + r02 * w
    pe_dot = r10 * u + r11 * v + r12 * w
    pd_dot = r20 * u + r21 * v + r22 * w
    inv_m = 1.0 / af.mass_kg
    u_dot = r * v - q * w + fx * inv_m
    v_dot = p * w - r * u + fy * inv_m
    w_dot = q * u - p * v + fz * inv_m
    qs_rc = q * sr + r * cr
    phi_dot = p + qs_rc * sp / cp
    theta_dot = q * cr - r * sr
    psi_dot = qs_rc / cp
    g1, g2, g3, g4, g5, g6, g7, g8 = af.gammas
    p_dot = g1 * p * q - g2 * q * r + g3 * ell + g4 * en
    q_dot = g5 * p * r - g6 * (p * p - r * r) + em / af.jy_kgm2
    r_dot = g7 * p * q - g1 * q * r + g4 * ell + g8 * en
    return (pn_dot, pe_dot, pd_dot, u_dot, v_dot, w_dot, phi_dot, theta_dot, psi_dot,
            p_dot, q_dot, r_dot)


def total_forces_moments(
    x: Fields12, delta: Fields4, wind_ned: Fields3, gust_body: Fields3, af: Airframe, ops: Ops,
    att: Attitude | None = None,
) -> tuple[Fields6, Fields3]:
    """(gravity + aero + propeller forces and moments, (Va, alpha, beta)) at a state."""
    att = attitude(x, ops) if att is None else att
    va, alpha, beta, _, _, _ = air_data(x, wind_ned, gust_body, ops, att)
    gx, gy, gz = gravity_force(x, af, ops, att)
    fx, fy, fz, ell, em, en = aero_forces_moments(x, delta, va, alpha, beta, af, ops)
    thrust, ell_prop = propeller_force_moment(delta[3], va, af)
    return (fx + gx + thrust, fy + gy, fz + gz, ell + ell_prop, em, en), (va, alpha, beta)


def derivative_fields(
    x: Fields12, delta: Fields4, wind_ned: Fields3, gust_body: Fields3, af: Airframe, ops: Ops
) -> Fields12:
    """The full 6-DOF state derivative, one field per state column."""
    att = attitude(x, ops)
    fm, _ = total_forces_moments(x, delta, wind_ned, gust_body, af, ops, att)
    return rigid_body_derivative(x, fm, af, ops, att)


def rk4_fields(
    x: Fields12, delta: Fields4, wind_ned: Fields3, gust_body: Fields3, af: Airframe, ops: Ops,
    h: float,
) -> Fields12:
    """One classical Runge-Kutta step of length h with controls and wind held constant."""
    if ops is ARRAY_OPS:
        return _rk4_stacked(x, delta, wind_ned, gust_body, af, h)
    k1 = derivative_fields(x, delta, wind_ned, gust_body, af, ops)
    hh = 0.5 * h
    x2 = tuple([a + hh * b for a, b in zip(x, k1, strict=True)])
    k2 = derivative_fields(x2, delta, wind_ned, gust_body, af, ops)
    x3 = tuple([a + hh * b for a, b in zip(x, k2, strict=True)])
    k3 = derivative_fields(x3, delta, wind_ned, gust_body, af, ops)
    x4 = tuple([a + h * b for a, b in zip(x, k3, strict=True)])
    k4 = derivative_fields(x4, delta, wind_ned, gust_body, af, ops)
    h6 = h / 6.0
    return tuple([
        a + h6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
        for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4, strict=True)
    ])


def _rk4_stacked(
    x: Fields12, delta: Fields4, wind_ned: Fields3, gust_body: Fields3, af: Airframe, h: float
) -> Fields12:
    """`rk4_fields` for arrays: the stage sums run on one (12, N) array instead of 12 rows,
    which saves ~100 small numpy calls a step."""
    x0 = np.stack(x)
    k1 = np.stack(derivative_fields(x, delta, wind_ned, gust_body, af, ARRAY_OPS))
    k2 = np.stack(derivative_fields(tuple(x0 + (0.5 * h) * k1), delta, wind_ned, gust_body, af,
                                    ARRAY_OPS))
    k3 = np.stack(derivative_fields(tuple(x0 + (0.5 * h) * k2), delta, wind_ned, gust_body, af,
                                    ARRAY_OPS))
    k4 = np.stack(derivative_fields(tuple(x0 + h * k3), delta, wind_ned, gust_body, af,
                                    ARRAY_OPS))
    k2 += k3
    k2 *= 2.0
    k2 += k1
    k2 += k4
    return tuple(x0 + (h / 6.0) * k2)


def _columns(arr: FloatArray, k: int, name: str, n: int | None = None) -> tuple[Field, ...]:
    a = np.asarray(arr, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != k or (n is not None and a.shape[0] != n):
        want = f"({n if n is not None else 'N'}, {k})"
        raise ValueError(f"{name} must have shape {want}, got {a.shape}")
    return tuple(a[:, i] for i in range(k))


def _array_inputs(
    state: FloatArray, delta: FloatArray, wind_ned_mps: FloatArray,
    gust_body_mps: FloatArray | None,
) -> tuple[Fields12, Fields4, Fields3, Fields3]:
    x = _columns(state, 12, "state")
    n = len(x[0])
    d = _columns(delta, 4, "delta", n)
    w = _columns(wind_ned_mps, 3, "wind_ned_mps", n)
    g = _columns(np.zeros((n, 3)) if gust_body_mps is None else gust_body_mps, 3,
                 "gust_body_mps", n)
    return x, d, w, g


def derivative(
    state: FloatArray, delta: FloatArray, wind_ned_mps: FloatArray, airframe: Airframe,
    gust_body_mps: FloatArray | None = None,
) -> FloatArray:
    """f(state (N,12), delta (N,4), wind (N,3) NED blowing TO, airframe[, gust (N,3) body]).

    Returns the (N, 12) time derivative of the state (see the module docstring).
    """
    x, d, w, g = _array_inputs(state, delta, wind_ned_mps, gust_body_mps)
    return np.column_stack(derivative_fields(x, d, w, g, airframe, ARRAY_OPS))


def rk4_step(
    state: FloatArray, delta: FloatArray, wind_ned_mps: FloatArray, airframe: Airframe,
    dt_s: float, gust_body_mps: FloatArray | None = None,
) -> FloatArray:
    """One RK4 step of `derivative` over dt_s with the inputs held: (N, 12) -> (N, 12)."""
    if not (math.isfinite(dt_s) and dt_s > 0.0):
        raise ValueError(f"dt_s must be positive and finite, got {dt_s}")
    x, d, w, g = _array_inputs(state, delta, wind_ned_mps, gust_body_mps)
    return np.column_stack(rk4_fields(x, d, w, g, airframe, ARRAY_OPS, dt_s))


def forces_moments(
    state: FloatArray, delta: FloatArray, wind_ned_mps: FloatArray, airframe: Airframe,
    gust_body_mps: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray]:
    """((N, 6) total [fx, fy, fz, l, m, n] in body axes, (N, 3) [Va, alpha, beta])."""
    x, d, w, g = _array_inputs(state, delta, wind_ned_mps, gust_body_mps)
    fm, air = total_forces_moments(x, d, w, g, airframe, ARRAY_OPS)
    return np.column_stack(fm), np.column_stack(air)
