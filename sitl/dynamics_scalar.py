"""A one-aircraft fast path of `sitl.dynamics`: the same equations on plain floats.

For N = 1 numpy's per-call overhead dominates and the generic field functions pay for
their attribute lookups and calls; this closure binds every airframe constant once and
inlines forces, moments and the rigid-body equations (Beard & McLain eq 3.14-3.17,
4.9-4.11, 4.18-4.20, seed A.2/A.6 errata fixed as in `sitl.dynamics`). It exists only for
speed: tests/sitl/test_dynamics.py checks it against `sitl.dynamics.derivative` to 1e-12.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

from sitl.airframe import Airframe
from sitl.dynamics import MIN_AIRSPEED_FOR_AERO_MPS

Vec12 = tuple[float, ...]
ScalarDerivative = Callable[[Sequence[float], tuple[float, float, float, float],
                             tuple[float, float, float], tuple[float, float, float]], Vec12]
ScalarRk4 = Callable[[Vec12, tuple[float, float, float, float], tuple[float, float, float],
                      tuple[float, float, float], float], Vec12]


def make_scalar_derivative(af: Airframe) -> ScalarDerivative:
    """Return f(x, delta, wind_ned, gust_body) -> x_dot for one aircraft as float tuples."""
    sin, cos, exp, sqrt = math.sin, math.cos, math.exp, math.sqrt
    atan2, asin = math.atan2, math.asin
    mass, mg, jy = af.mass_kg, af.mass_kg * af.gravity_mps2, af.jy_kgm2
    half_rho_s = 0.5 * af.air_density_kgpm3 * af.wing_area_m2
    half_rho_sprop = 0.5 * af.air_density_kgpm3 * af.prop_area_m2 * af.c_prop
    k_motor, k_tp, k_omega = af.k_motor_mps, af.k_tp, af.k_omega
    b, c = af.span_m, af.chord_m
    bm, a0 = af.blend_m, af.alpha0_rad
    cl0, cla, clq, clde = af.c_l0, af.c_l_alpha, af.c_l_q, af.c_l_delta_e
    cdp, cdq, cdde = af.c_d_p, af.c_d_q, af.c_d_delta_e
    k_induced = 1.0 / (math.pi * af.oswald_efficiency * af.aspect_ratio)
    cm0, cma, cmq, cmde = af.c_m0, af.c_m_alpha, af.c_m_q, af.c_m_delta_e
    cy0, cyb, cyp, cyr, cyda, cydr = (af.c_y0, af.c_y_beta, af.c_y_p, af.c_y_r, af.c_y_delta_a,
                                      af.c_y_delta_r)
    cl_0, clb, clp, clr, clda, cldr = (af.c_ell0, af.c_ell_beta, af.c_ell_p, af.c_ell_r,
                                       af.c_ell_delta_a, af.c_ell_delta_r)
    cn0, cnb, cnp, cnr, cnda, cndr = (af.c_n0, af.c_n_beta, af.c_n_p, af.c_n_r, af.c_n_delta_a,
                                      af.c_n_delta_r)
    g1, g2, g3, g4, g5, g6, g7, g8 = af.gammas
    va_min = MIN_AIRSPEED_FOR_AERO_MPS

    def f(
        x: Sequence[float],
        delta: tuple[float, float, float, float],
        wind: tuple[float, float, float],
        gust: tuple[float, float, float],
    ) -> Vec12:
        _, _, _, u, v, w, phi, theta, psi, p, q, r = x
        d_e, d_a, d_r, d_t = delta
        cr, sr, cp, sp, cy, sy = cos(phi), sin(phi), cos(theta), sin(theta), cos(psi), sin(psi)
        r00, r01, r02 = cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy
        r10, r11, r12 = cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy
        r20, r21, r22 = -sp, sr * cp, cr * cp
        wn, we, wd = wind
        ur = u - (r00 * wn + r10 * we + r20 * wd) - gust[0]
        vr = v - (r01 * wn + r11 * we + r21 * wd) - gust[1]
        wr = w - (r02 * wn + r12 * we + r22 * wd) - gust[2]
        va2 = ur * ur + vr * vr + wr * wr
        va = sqrt(va2)
        vs = va if va > va_min else va_min
        alpha = atan2(wr, ur)
        sb = vr / vs
        beta = asin(1.0 if sb > 1.0 else -1.0 if sb < -1.0 else sb)
        e_minus = exp(-bm * (alpha - a0))
        e_plus = exp(bm * (alpha + a0))
        sigma = (1.0 + e_minus + e_plus) / ((1.0 + e_minus) * (1.0 + e_plus))
        ca, sa = cos(alpha), sin(alpha)
        sign_a = 1.0 if alpha > 0.0 else -1.0 if alpha < 0.0 else 0.0
        cl_lin = cl0 + cla * alpha
        qn = q * c / (2.0 * vs)
        pn = p * b / (2.0 * vs)
        rn = r * b / (2.0 * vs)
        c_lift = ((1.0 - sigma) * cl_lin + sigma * 2.0 * sign_a * sa * sa * ca
                  + clq * qn + clde * d_e)
        c_drag = cdp + cl_lin * cl_lin * k_induced + cdq * qn + cdde * d_e
        qbs = half_rho_s * va2
        kt = k_motor * d_t
        thrust = half_rho_sprop * (kt * kt - va2)
        fx = qbs * (-c_drag * ca + c_lift * sa) - mg * sp + thrust
        fz = qbs * (-c_drag * sa - c_lift * ca) + mg * cp * cr
        fy = qbs * (cy0 + cyb * beta + cyp * pn + cyr * rn + cyda * d_a + cydr * d_r) + mg * cp * sr
        ko = k_omega * d_t
        ell = (qbs * b * (cl_0 + clb * beta + clp * pn + clr * rn + clda * d_a + cldr * d_r)
               - k_tp * ko * ko)
        em = qbs * c * (cm0 + cma * alpha + cmq * qn + cmde * d_e)
        en = qbs * b * (cn0 + cnb * beta + cnp * pn + cnr * rn + cnda * d_a + cndr * d_r)
        qs_rc = q * sr + r * cr
        return (
            r00 * u + r01 * v + r02 * w,
            r10 * u + r11 * v + r12 * w,
            r20 * u + r21 * v + r22 * w,
            r * v - q * w + fx / mass,
            p * w - r * u + fy / mass,
            q * u - p * v + fz / mass,
            p + qs_rc * sp / cp,
            q * cr - r * sr,
            qs_rc / cp,
            g1 * p * q - g2 * q * r + g3 * ell + g4 * en,
            g5 * p * r - g6 * (p * p - r * r) + em / jy,
            g7 * p * q - g1 * q * r + g4 * ell + g8 * en,
        )

    return f


def make_scalar_rk4(af: Airframe) -> ScalarRk4:
    """Return one RK4 step rk4(x, delta, wind_ned, gust_body, h) for one aircraft."""
    f = make_scalar_derivative(af)

    def rk4(
        x: Vec12,
        delta: tuple[float, float, float, float],
        wind: tuple[float, float, float],
        gust: tuple[float, float, float],
        h: float,
    ) -> Vec12:
        hh = 0.5 * h
        # The stages stay lists: f only unpacks them (a tuple() per stage is pure cost).
        k1 = f(x, delta, wind, gust)
        k2 = f([a + hh * d for a, d in zip(x, k1)], delta, wind, gust)  # noqa: B905
        k3 = f([a + hh * d for a, d in zip(x, k2)], delta, wind, gust)  # noqa: B905
        k4 = f([a + h * d for a, d in zip(x, k3)], delta, wind, gust)  # noqa: B905
        h6 = h / 6.0
        return tuple([
            a + h6 * (d1 + 2.0 * d2 + 2.0 * d3 + d4)
            for a, d1, d2, d3, d4 in zip(x, k1, k2, k3, k4)  # noqa: B905
        ])

    return rk4


def scalar_airspeed_and_sideslip(
    x: Vec12, wind: tuple[float, float, float], gust: tuple[float, float, float]
) -> tuple[float, float]:
    """(Va, beta) of one aircraft: `sitl.dynamics.air_data` inlined for the inner loops."""
    cr, sr = math.cos(x[6]), math.sin(x[6])
    cp, sp = math.cos(x[7]), math.sin(x[7])
    cy, sy = math.cos(x[8]), math.sin(x[8])
    wn, we, wd = wind
    ur = x[3] - (cp * cy * wn + cp * sy * we - sp * wd) - gust[0]
    vr = x[4] - ((sr * sp * cy - cr * sy) * wn + (sr * sp * sy + cr * cy) * we
                 + sr * cp * wd) - gust[1]
    wr = x[5] - ((cr * sp * cy + sr * sy) * wn + (cr * sp * sy - sr * cy) * we
                 + cr * cp * wd) - gust[2]
    va = math.sqrt(ur * ur + vr * vr + wr * wr)
    sb = vr / (va if va > MIN_AIRSPEED_FOR_AERO_MPS else MIN_AIRSPEED_FOR_AERO_MPS)
    return va, math.asin(1.0 if sb > 1.0 else -1.0 if sb < -1.0 else sb)
