"""The 6-DOF derivative, RK4 step and inner loops of N aircraft over stacked (k, N) arrays.

The same equations as `sitl.dynamics` (Beard & McLain 1st ed. eq 2.8, 3.14-3.17, 4.9-4.11,
4.18-4.20, seed A.2/A.6 errata fixed) and `sitl.inner_loops.inner_loop_controls`, arranged for a
batch: the state is one (12, N) array (a row per state column), every intermediate has a
preallocated buffer written with `out=`, and the coefficient sums and the rotational
dynamics are small matrix products over stacked rows. For N in the hundreds numpy's fixed
cost per call dominates an elementwise expression, so the arrangement keeps the number of
calls per derivative low. It exists only for speed; tests/sitl/test_dynamics_batch.py
checks it against `sitl.dynamics` and `sitl.inner_loops.inner_loop_controls` to 1e-12.

One identity replaces the slowest calls (numpy's float64 sin and cos cost several times
its tan): sin x = 2t / (1 + t^2), cos x = (1 - t^2) / (1 + t^2) = 2 / (1 + t^2) - 1 with
t = tan(x / 2), for the three Euler angles in one call and for the angle of attack; it
agrees with the direct functions to a few ulps (tested), at x = +-pi too.
"""

from __future__ import annotations

import math

import numpy as np

from sitl.airframe import Airframe
from sitl.dynamics import MIN_AIRSPEED_FOR_AERO_MPS
from vision.frames import FloatArray


class BatchDynamics:
    """Buffers and constants for the derivative of N aircraft of one airframe.

    `set_air` holds the wind (3, N) NED and gust (3, N) body, `set_controls` the controls
    (4, N) of the next RK4 step; `air(x)` evaluates the attitude and air data of a (12, N)
    state into the buffers, which `rk4` reuses for its first stage (the inner loops read
    them in between).
    """

    def __init__(self, af: Airframe, n: int) -> None:
        self.af = af
        self.n = n
        e = np.empty
        self.sin = e((3, n))  # sin phi, sin theta, sin psi
        self.cos = e((3, n))  # cos phi, cos theta, cos psi
        self._a = e((3, n))
        self._e = np.zeros((3, n))
        self.rot = e((3, 3, n))  # body -> NED, rot[i, j]
        self._tmp3 = e((3, n))
        self.vrel = e((3, n))  # u_r, v_r, w_r
        self._sq = e((3, n))
        self.va2 = e(n)
        self.va = e(n)
        self._vs = e(n)
        self._inv = e(n)
        # Rows of the coefficient sums: p b/2Va, q c/2Va, r b/2Va, beta, alpha, d_e, d_a, d_r, 1.
        self.terms = np.ones((9, n))
        self._coef = e((6, n))
        self._ca = e(n)
        self._sa = e(n)
        self._sigma = e(n)
        self._den = e(n)
        self._cl_lin = e(n)
        self._flat = e(n)
        self._c_l = e(n)
        self._c_d = e(n)
        self._qs = e(n)
        self._w4 = e((4, n))
        self._fx = e(n)
        self._fz = e(n)
        self._r1 = e(n)
        self._r2 = e(n)
        self._qr = e(n)
        self._rates = e((7, n))  # p q, q r, p r, p^2 - r^2, l, m, n
        self._stage = e((12, n))
        self._k1 = e((12, n))
        self._k2 = e((12, n))
        self._k3 = e((12, n))
        self._wind = np.zeros((3, n))
        self._gust = np.zeros((3, n))
        self._ell_prop = e(n)
        self._thrust_c = e(n)
        self._air_of: FloatArray | None = None
        g1, g2, g3, g4, g5, g6, g7, g8 = af.gammas
        self._gamma = np.array([
            [g1, -g2, 0.0, 0.0, g3, 0.0, g4],
            [0.0, 0.0, g5, -g6, 0.0, 1.0 / af.jy_kgm2, 0.0],
            [g7, -g1, 0.0, 0.0, g4, 0.0, g8],
        ])
        # Rows: C_L, C_D (the parts beyond C_L(alpha), C_D(alpha)), C_Y, C_l, C_m, C_n.
        self._coef_matrix = np.array([
            [0.0, af.c_l_q, 0.0, 0.0, 0.0, af.c_l_delta_e, 0.0, 0.0, 0.0],
            [0.0, af.c_d_q, 0.0, 0.0, 0.0, af.c_d_delta_e, 0.0, 0.0, 0.0],
            [af.c_y_p, 0.0, af.c_y_r, af.c_y_beta, 0.0, 0.0, af.c_y_delta_a, af.c_y_delta_r,
             af.c_y0],
            [af.c_ell_p, 0.0, af.c_ell_r, af.c_ell_beta, 0.0, 0.0, af.c_ell_delta_a,
             af.c_ell_delta_r, af.c_ell0],
            [0.0, af.c_m_q, 0.0, 0.0, af.c_m_alpha, af.c_m_delta_e, 0.0, 0.0, af.c_m0],
            [af.c_n_p, 0.0, af.c_n_r, af.c_n_beta, 0.0, 0.0, af.c_n_delta_a, af.c_n_delta_r,
             af.c_n0],
        ])
        self._half_len = np.array([[af.span_m / 2.0], [af.chord_m / 2.0], [af.span_m / 2.0]])
        m = af.mass_kg
        self._moment_len = np.array([[m * af.span_m], [m * af.chord_m], [m * af.span_m]])
        self._blend_2k = 2.0 * math.exp(af.blend_m * af.alpha0_rad)
        self._blend_k2 = math.exp(2.0 * af.blend_m * af.alpha0_rad)
        self._k_induced = 1.0 / (math.pi * af.oswald_efficiency * af.aspect_ratio)
        self._half_rho_s_m = 0.5 * af.air_density_kgpm3 * af.wing_area_m2 / m
        self._half_rho_sprop_m = 0.5 * af.air_density_kgpm3 * af.prop_area_m2 * af.c_prop / m
        self._g = af.gravity_mps2

    def set_air(self, wind: FloatArray, gust: FloatArray) -> None:
        """Hold the wind (3, N) NED, blowing TO, and the gust (3, N) in body axes."""
        self._wind[...] = wind
        self._gust[...] = gust
        self._air_of = None

    def set_controls(self, delta: FloatArray) -> None:
        """Hold the controls (4, N) [d_e, d_a, d_r, d_t] for the next step."""
        af = self.af
        self.terms[5:8] = delta[0:3]
        np.multiply(delta[3], af.k_motor_mps, self._thrust_c)
        np.square(self._thrust_c, self._thrust_c)
        self._thrust_c *= self._half_rho_sprop_m
        np.multiply(delta[3], af.k_omega, self._ell_prop)
        np.square(self._ell_prop, self._ell_prop)
        self._ell_prop *= -af.k_tp

    def air(self, x: FloatArray) -> None:
        """Attitude (sin, cos, rot) and air data (vrel, va, alpha, beta) of x (12, N)."""
        sn, cs = self.sin, self.cos
        # t = tan(x / 2) in sn, 2 / (1 + t^2) in cs, then sin = t cs, cos = cs - 1.
        np.multiply(x[6:9], 0.5, sn)
        np.tan(sn, sn)
        np.multiply(sn, sn, cs)
        cs += 1.0
        np.divide(2.0, cs, cs)
        sn *= cs
        cs -= 1.0
        sr, sp, sy = sn
        cr, cp, cy = cs
        a, e, rot, tmp = self._a, self._e, self.rot, self._tmp3
        a[0] = cp
        np.multiply(sr, sp, a[1])
        np.multiply(cr, sp, a[2])
        np.negative(cr, e[1])
        e[2] = sr
        np.multiply(a, cy, rot[0])
        np.multiply(e, sy, tmp)
        rot[0] += tmp
        np.multiply(a, sy, rot[1])
        np.multiply(e, cy, tmp)
        rot[1] -= tmp
        np.negative(sp, rot[2, 0])
        np.multiply(sr, cp, rot[2, 1])
        np.multiply(cr, cp, rot[2, 2])
        # Air-relative velocity (Beard & McLain eq 2.8): (u, v, w) - R^T w_ned - gust.
        w, vrel = self._wind, self.vrel
        np.multiply(rot[0], w[0], vrel)
        np.multiply(rot[1], w[1], tmp)
        vrel += tmp
        np.multiply(rot[2], w[2], tmp)
        vrel += tmp
        np.subtract(x[3:6], vrel, vrel)
        vrel -= self._gust
        sq, va2 = self._sq, self.va2
        np.multiply(vrel, vrel, sq)
        np.add(sq[0], sq[1], va2)
        va2 += sq[2]
        np.sqrt(va2, self.va)
        np.maximum(self.va, MIN_AIRSPEED_FOR_AERO_MPS, out=self._vs)
        terms = self.terms
        np.arctan2(vrel[2], vrel[0], terms[4])
        np.divide(vrel[1], self._vs, terms[3])
        np.minimum(terms[3], 1.0, out=terms[3])
        np.maximum(terms[3], -1.0, out=terms[3])
        np.arcsin(terms[3], terms[3])
        self._air_of = x

    @property
    def alpha(self) -> FloatArray:
        alpha: FloatArray = self.terms[4]
        return alpha

    @property
    def beta(self) -> FloatArray:
        beta: FloatArray = self.terms[3]
        return beta

    def rates(self, x: FloatArray, out: FloatArray) -> None:
        """x_dot (12, N) into `out`, from the buffers `air(x)` filled."""
        terms = self.terms
        alpha = terms[4]
        sa, ca = self._sa, self._ca
        np.multiply(alpha, 0.5, sa)
        np.tan(sa, sa)
        np.multiply(sa, sa, ca)
        ca += 1.0
        np.divide(2.0, ca, ca)
        sa *= ca
        ca -= 1.0
        # sigma(alpha), eq 4.10: with e_- e_+ = exp(2 M alpha0) = K^2 and
        # e_- + e_+ = 2 K cosh(M alpha), sigma = (1 + 2 K cosh) / (1 + 2 K cosh + K^2).
        sigma, den = self._sigma, self._den
        np.multiply(alpha, self.af.blend_m, sigma)
        np.cosh(sigma, sigma)
        sigma *= self._blend_2k
        sigma += 1.0
        np.add(sigma, self._blend_k2, den)
        sigma /= den
        af = self.af
        cl_lin, flat, c_l, c_d = self._cl_lin, self._flat, self._c_l, self._c_d
        np.multiply(alpha, af.c_l_alpha, cl_lin)
        cl_lin += af.c_l0
        # 2 sign(alpha) sin^2 alpha cos alpha: sign(alpha) sin alpha = |sin alpha|.
        np.abs(sa, flat)
        flat *= sa
        flat *= ca
        flat *= 2.0
        flat -= cl_lin
        flat *= sigma
        np.add(cl_lin, flat, c_l)
        np.multiply(cl_lin, cl_lin, c_d)
        c_d *= self._k_induced
        c_d += af.c_d_p
        np.divide(1.0, self._vs, self._inv)
        np.multiply(x[9:12], self._half_len, terms[0:3])
        terms[0:3] *= self._inv
        coef = self._coef
        np.matmul(self._coef_matrix, terms, coef)
        coef[0] += c_l
        coef[1] += c_d
        # Forces per unit mass: qS/m, g, thrust/m; the moments scale qS/m back by m.
        qs, w4, fx, fz, tmp = self._qs, self._w4, self._fx, self._fz, self._r1
        np.multiply(self.va2, self._half_rho_s_m, qs)
        # fx/m = qS/m (C_L sa - C_D ca) - g sin(theta) + thrust/m, thrust = k (kt^2 - Va^2).
        np.multiply(coef[0], sa, fx)
        np.multiply(coef[1], ca, tmp)
        fx -= tmp
        fx *= qs
        rot = self.rot
        np.multiply(rot[2, 0], self._g, tmp)
        fx += tmp
        fx += self._thrust_c
        np.multiply(self.va2, self._half_rho_sprop_m, tmp)
        fx -= tmp
        np.multiply(coef[1], sa, fz)
        np.multiply(coef[0], ca, tmp)
        fz += tmp
        fz *= qs
        np.multiply(rot[2, 2], self._g, tmp)
        np.subtract(tmp, fz, fz)
        np.multiply(coef[2:6], qs, w4)
        rates = self._rates
        np.multiply(w4[1:4], self._moment_len, rates[4:7])
        rates[4] += self._ell_prop
        # fy/m = qS/m C_Y + g cos(theta) sin(phi)
        fy = w4[0]
        np.multiply(rot[2, 1], self._g, tmp)
        fy += tmp
        u, v, w = x[3], x[4], x[5]
        p, q, r = x[9], x[10], x[11]
        # Position: R (u, v, w).
        pos = out[0:3]
        np.multiply(rot[:, 0], u, pos)
        t3 = self._tmp3
        np.multiply(rot[:, 1], v, t3)
        pos += t3
        np.multiply(rot[:, 2], w, t3)
        pos += t3
        # Velocity: (u, v, w) x (p, q, r) + F / m.
        r2 = self._r2
        np.multiply(r, v, out[3])
        np.multiply(q, w, r2)
        out[3] -= r2
        out[3] += fx
        np.multiply(p, w, out[4])
        np.multiply(r, u, r2)
        out[4] -= r2
        out[4] += fy
        np.multiply(q, u, out[5])
        np.multiply(p, v, r2)
        out[5] -= r2
        out[5] += fz
        # Euler angle kinematics.
        sr, sp, _ = self.sin
        cr, cp, _ = self.cos
        qr = self._qr
        np.multiply(q, sr, qr)
        np.multiply(r, cr, r2)
        qr += r2
        np.divide(qr, cp, out[8])
        np.multiply(out[8], sp, out[6])
        out[6] += p
        np.multiply(q, cr, out[7])
        np.multiply(r, sr, r2)
        out[7] -= r2
        # Rotational dynamics: Gamma terms (eq 3.13, seed A.6 erratum) as one product.
        np.multiply(p, q, rates[0])
        np.multiply(q, r, rates[1])
        np.multiply(p, r, rates[2])
        np.multiply(p, p, rates[3])
        np.multiply(r, r, r2)
        rates[3] -= r2
        np.matmul(self._gamma, rates, out[9:12])

    def derivative(self, x: FloatArray, out: FloatArray) -> None:
        """x_dot (12, N) of x (12, N) at the held inputs."""
        if self._air_of is not x:
            self.air(x)
        self.rates(x, out)

    def rk4(self, x: FloatArray, h: float, out: FloatArray) -> None:
        """One classical RK4 step of length h from x (12, N) into `out` (may be x)."""
        k1, k2, k3, stage = self._k1, self._k2, self._k3, self._stage
        self.derivative(x, k1)
        np.multiply(k1, 0.5 * h, stage)
        stage += x
        self.air(stage)
        self.rates(stage, k2)
        np.multiply(k2, 0.5 * h, stage)
        stage += x
        self.air(stage)
        self.rates(stage, k3)
        np.multiply(k3, h, stage)
        stage += x
        k2 += k3
        self.air(stage)
        self.rates(stage, k3)  # k4
        k2 *= 2.0
        k2 += k1
        k2 += k3
        k2 *= h / 6.0
        np.add(x, k2, out)
        self._air_of = None
