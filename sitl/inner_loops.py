"""The 6-DOF aircraft's inner loops (`sitl.sixdof.SixDofBatch` closes them): gains from the
transfer-function coefficients at trim, and the control law for one aircraft (floats) and for N
(preallocated arrays).

The inner loops follow the successive-loop-closure design of Beard & McLain 1st ed.
ch. 6, with gains computed from the transfer-function coefficients at trim (ch. 5.4):

* roll -> aileron, PID with roll-rate damping, on phi/delta_a = a_phi2 / (s (s + a_phi1)):
  kp = wn^2 / a_phi2, kd = (2 zeta wn - a_phi1) / a_phi2, small integrator;
* pitch -> elevator, PD on theta/delta_e = a_theta3 / (s^2 + a_theta1 s + a_theta2):
  kp = (wn^2 - a_theta2) / a_theta3, kd = (2 zeta wn - a_theta1) / a_theta3;
* airspeed -> throttle, PI on Va/delta_t = a_V2 / (s + a_V1):
  ki = wn^2 / a_V2, kp = (2 zeta wn - a_V1) / a_V2;
* yaw damper and sideslip -> rudder on the Dutch-roll approximation beta_dot = -r,
  r_dot = N_beta beta + N_r r + N_dr delta_r (N_* from C_r = Gamma4 C_l + Gamma8 C_n):
  delta_r = delta_r* - k_r (r - r_turn) + k_beta int(beta) dt, with
  k_r = (2 zeta wn_dr + N_r) / N_dr (wn_dr^2 = N_beta) and k_beta = lambda N_beta / N_dr,
  which adds a slow real pole near -lambda that trims the sideslip of a turn to zero.
  r_turn = g/Va sin(phi) cos(theta) is the yaw rate of a coordinated turn, so the damper
  does not fight steady turns; the pitch damper likewise acts on q - q_turn,
  q_turn = g/Va sin(phi) tan(phi) cos(theta).
Each loop adds its command to the trim control (feed-forward); integrators stop while
their actuator saturates.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sitl.airframe import Airframe
from sitl.dynamics import (
    MIN_AIRSPEED_FOR_AERO_MPS,
    drag_coefficient,
)
from sitl.elementwise import SCALAR_OPS, Field, Ops
from sitl.trim import TrimResult
from vision.frames import FloatArray

_MAX_BANK_FOR_TURN_RATE_RAD = math.radians(75.0)


@dataclass(frozen=True)
class InnerLoopDesign:
    """Closed-loop natural frequencies (rad/s), damping ratios and limits of the inner loops."""

    roll_wn_radps: float = 7.0
    roll_zeta: float = 1.0
    roll_integral_ratio: float = 0.05
    pitch_wn_radps: float = 6.0
    pitch_zeta: float = 0.8
    airspeed_wn_radps: float = 1.0
    airspeed_zeta: float = 1.0
    dutch_roll_zeta: float = 0.7
    sideslip_pole_per_s: float = 0.2
    roll_limit_rad: float = math.radians(45.0)
    pitch_limit_rad: float = math.radians(25.0)

    def __post_init__(self) -> None:
        for name in ("roll_wn_radps", "roll_zeta", "pitch_wn_radps", "pitch_zeta",
                     "airspeed_wn_radps", "airspeed_zeta", "dutch_roll_zeta",
                     "sideslip_pole_per_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"InnerLoopDesign.{name} must be positive, got {v}")
        if not (math.isfinite(self.roll_integral_ratio) and self.roll_integral_ratio >= 0.0):
            raise ValueError("InnerLoopDesign.roll_integral_ratio must be >= 0")
        for name in ("roll_limit_rad", "pitch_limit_rad"):
            v = getattr(self, name)
            if not 0.0 < v < math.pi / 2:
                raise ValueError(f"InnerLoopDesign.{name} must be in (0, pi/2), got {v}")


@dataclass(frozen=True)
class TransferCoefficients:
    """Beard & McLain 1st ed. ch. 5.4 coefficients at a trim, plus the Dutch-roll terms."""

    a_phi1: float
    a_phi2: float
    a_theta1: float
    a_theta2: float
    a_theta3: float
    a_v1: float
    a_v2: float
    n_beta: float
    n_r: float
    n_delta_r: float


@dataclass(frozen=True)
class InnerLoopGains:
    """Gains of the four inner loops and the actuator limits they respect."""

    kp_roll: float
    ki_roll: float
    kd_roll: float
    kp_pitch: float
    kd_pitch: float
    kp_airspeed: float
    ki_airspeed: float
    k_yaw_damper: float
    ki_sideslip: float
    elevator_limit_rad: float
    aileron_limit_rad: float
    rudder_limit_rad: float
    roll_limit_rad: float
    pitch_limit_rad: float
    gravity_mps2: float


def transfer_coefficients(af: Airframe, trimmed: TrimResult) -> TransferCoefficients:
    """The linearised coefficients a_phi1 .. a_V2 (Beard & McLain 1st ed. eq 5.26-5.45).

    a_V1 uses the drag of this model, C_D(alpha*) = C_D_p + C_L_lin^2 / (pi e AR), rather
    than the book's linear C_D0 + C_D_alpha alpha, so the design matches the simulation.
    """
    va = trimmed.airspeed_mps
    rho, s, b, c = af.air_density_kgpm3, af.wing_area_m2, af.span_m, af.chord_m
    _, _, g3, g4, _, _, _, g8 = af.gammas
    qsb = 0.5 * rho * va * va * s * b
    qsc_jy = rho * va * va * c * s / (2.0 * af.jy_kgm2)
    c_p_p = g3 * af.c_ell_p + g4 * af.c_n_p
    c_p_da = g3 * af.c_ell_delta_a + g4 * af.c_n_delta_a
    d_e, d_t = float(trimmed.delta[0]), float(trimmed.delta[3])
    c_d = float(drag_coefficient(trimmed.alpha_rad, af, SCALAR_OPS)) + af.c_d_delta_e * d_e
    rho_sprop = rho * af.prop_area_m2 * af.c_prop
    return TransferCoefficients(
        a_phi1=-qsb * c_p_p * b / (2.0 * va),
        a_phi2=qsb * c_p_da,
        a_theta1=-qsc_jy * af.c_m_q * c / (2.0 * va),
        a_theta2=-qsc_jy * af.c_m_alpha,
        a_theta3=qsc_jy * af.c_m_delta_e,
        a_v1=rho * va * s * c_d / af.mass_kg + rho_sprop * va / af.mass_kg,
        a_v2=rho_sprop * af.k_motor_mps**2 * d_t / af.mass_kg,
        n_beta=qsb * (g4 * af.c_ell_beta + g8 * af.c_n_beta),
        n_r=qsb * (g4 * af.c_ell_r + g8 * af.c_n_r) * b / (2.0 * va),
        n_delta_r=qsb * (g4 * af.c_ell_delta_r + g8 * af.c_n_delta_r),
    )


def design_inner_loops(
    af: Airframe, trimmed: TrimResult, design: InnerLoopDesign | None = None
) -> InnerLoopGains:
    """Successive-loop-closure gains from the transfer coefficients at `trimmed`."""
    dz = design if design is not None else InnerLoopDesign()
    tc = transfer_coefficients(af, trimmed)
    wn_r, wn_p, wn_v = dz.roll_wn_radps, dz.pitch_wn_radps, dz.airspeed_wn_radps
    kp_roll = wn_r**2 / tc.a_phi2
    kd_roll = max(0.0, (2.0 * dz.roll_zeta * wn_r - tc.a_phi1) / tc.a_phi2)
    wn_dr = math.sqrt(max(tc.n_beta, 1e-9))
    return InnerLoopGains(
        kp_roll=kp_roll,
        ki_roll=dz.roll_integral_ratio * wn_r * kp_roll,
        kd_roll=kd_roll,
        kp_pitch=(wn_p**2 - tc.a_theta2) / tc.a_theta3,
        kd_pitch=(2.0 * dz.pitch_zeta * wn_p - tc.a_theta1) / tc.a_theta3,
        kp_airspeed=(2.0 * dz.airspeed_zeta * wn_v - tc.a_v1) / tc.a_v2,
        ki_airspeed=wn_v**2 / tc.a_v2,
        k_yaw_damper=(2.0 * dz.dutch_roll_zeta * wn_dr + tc.n_r) / tc.n_delta_r,
        ki_sideslip=dz.sideslip_pole_per_s * tc.n_beta / tc.n_delta_r,
        elevator_limit_rad=af.elevator_limit_rad,
        aileron_limit_rad=af.aileron_limit_rad,
        rudder_limit_rad=af.rudder_limit_rad,
        roll_limit_rad=dz.roll_limit_rad,
        pitch_limit_rad=dz.pitch_limit_rad,
        gravity_mps2=af.gravity_mps2,
    )


def inner_loop_controls(
    x: tuple[Field, ...],
    air: tuple[Field, Field],
    command: tuple[Field, Field, Field],
    trim_delta: tuple[Field, Field, Field, Field],
    integrators: tuple[Field, Field, Field],
    gains: InnerLoopGains,
    h: float,
    ops: Ops,
    rudder_override: tuple[Field, Field] = (0.0, 0.0),
) -> tuple[tuple[Field, Field, Field, Field], tuple[Field, Field, Field]]:
    """One sample of the four inner loops.

    `air` is (Va, beta) now, `integrators` (roll error, airspeed error, sideslip) integrals;
    `rudder_override` (deflection, weight) replaces the yaw damper's rudder where the weight
    is 1 (a GUIDED yaw demand) and leaves it where it is 0;
    returns the (elevator, aileron, rudder, throttle) controls and the updated integrals.
    """
    g = gains
    phi, theta, p, q, r = x[6], x[7], x[9], x[10], x[11]
    va, beta = air
    roll_c, pitch_c, va_c = command
    i_roll, i_va, i_beta = integrators
    e_roll = ops.clip(roll_c, -g.roll_limit_rad, g.roll_limit_rad) - phi
    e_pitch = ops.clip(pitch_c, -g.pitch_limit_rad, g.pitch_limit_rad) - theta
    e_va = va_c - va
    va_safe = ops.clip(va, 1.0, math.inf)
    # Rates of a coordinated turn at the present bank; the bank is capped for q_turn so a
    # knife-edge excursion cannot ask for an unbounded pitch rate (tan(phi) -> inf).
    sphi_g_va = g.gravity_mps2 / va_safe * ops.sin(phi) * ops.cos(theta)
    r_turn = sphi_g_va
    q_turn = sphi_g_va * ops.tan(ops.clip(phi, -_MAX_BANK_FOR_TURN_RATE_RAD,
                                          _MAX_BANK_FOR_TURN_RATE_RAD))
    elevator = ops.clip(trim_delta[0] + g.kp_pitch * e_pitch - g.kd_pitch * (q - q_turn),
                        -g.elevator_limit_rad, g.elevator_limit_rad)
    r_damper = trim_delta[2] - g.k_yaw_damper * (r - r_turn) + g.ki_sideslip * i_beta
    r_value, r_weight = rudder_override
    r_raw = (1.0 - r_weight) * r_damper + r_weight * r_value
    rudder = ops.clip(r_raw, -g.rudder_limit_rad, g.rudder_limit_rad)
    a_raw = (trim_delta[1] + g.kp_roll * e_roll + g.ki_roll * i_roll - g.kd_roll * p)
    aileron = ops.clip(a_raw, -g.aileron_limit_rad, g.aileron_limit_rad)
    t_raw = trim_delta[3] + g.kp_airspeed * e_va + g.ki_airspeed * i_va
    throttle = ops.clip(t_raw, 0.0, 1.0)
    # Anti-windup: integrate only while the actuator is not saturated.
    i_roll = i_roll + h * e_roll * (aileron == a_raw)
    i_va = i_va + h * e_va * (throttle == t_raw)
    # The sideslip integrator rests while a direct rudder demand flies the rudder.
    i_beta = i_beta + h * beta * (rudder == r_raw) * (1.0 - r_weight)
    return (elevator, aileron, rudder, throttle), (i_roll, i_va, i_beta)


def _clip_into(a: FloatArray, lo: float, hi: float, out: FloatArray) -> None:
    """out = min(max(a, lo), hi), the clip of `sitl.elementwise.ARRAY_OPS`."""
    np.maximum(a, lo, out=out)
    np.minimum(out, hi, out=out)


class BatchInnerLoops:
    """`inner_loop_controls` (ARRAY_OPS) for N aircraft over preallocated (N,) buffers.

    The same expressions, evaluated with `out=` so a batch step allocates nothing; the
    air data and sin(phi), cos(theta) come from `sitl.dynamics_batch.BatchDynamics.air` of
    the same state. tests/sitl/test_dynamics_batch.py checks it against
    `inner_loop_controls`.
    """

    def __init__(self, gains: InnerLoopGains, trim_delta: tuple[float, float, float, float],
                 n: int) -> None:
        self.gains = gains
        self.trim_delta = trim_delta
        e = np.empty
        self._e_roll, self._e_pitch, self._e_va = e(n), e(n), e(n)
        self._sg, self._q_turn, self._tmp = e(n), e(n), e(n)
        self._a_raw, self._r_raw, self._t_raw = e(n), e(n), e(n)
        self._same = np.empty(n, dtype=bool)

    def __call__(
        self, x: FloatArray, sin_phi: FloatArray, cos_theta: FloatArray, va: FloatArray,
        beta: FloatArray, command: tuple[FloatArray, FloatArray, FloatArray],
        integrators: FloatArray, h: float, rudder: tuple[FloatArray, FloatArray] | None,
        out: FloatArray,
    ) -> None:
        """Controls (4, N) into `out` and the (3, N) `integrators` advanced in place, from
        x (12, N); `rudder` (deflection, weight) as in `inner_loop_controls`, None for none."""
        g = self.gains
        td0, td1, td2, td3 = self.trim_delta
        roll_c, pitch_c, va_c = command
        e_roll, e_pitch, e_va = self._e_roll, self._e_pitch, self._e_va
        sg, q_turn, tmp, same = self._sg, self._q_turn, self._tmp, self._same
        _clip_into(roll_c, -g.roll_limit_rad, g.roll_limit_rad, e_roll)
        e_roll -= x[6]
        _clip_into(pitch_c, -g.pitch_limit_rad, g.pitch_limit_rad, e_pitch)
        e_pitch -= x[7]
        np.subtract(va_c, va, e_va)
        np.maximum(va, 1.0, out=sg)
        np.divide(g.gravity_mps2, sg, sg)
        sg *= sin_phi
        sg *= cos_theta
        _clip_into(x[6], -_MAX_BANK_FOR_TURN_RATE_RAD, _MAX_BANK_FOR_TURN_RATE_RAD, q_turn)
        np.tan(q_turn, q_turn)
        q_turn *= sg
        elevator, aileron, rudder_out, throttle = out
        np.subtract(x[10], q_turn, tmp)
        tmp *= g.kd_pitch
        np.multiply(e_pitch, g.kp_pitch, elevator)
        elevator += td0
        elevator -= tmp
        _clip_into(elevator, -g.elevator_limit_rad, g.elevator_limit_rad, elevator)
        r_raw = self._r_raw
        np.subtract(x[11], sg, tmp)
        tmp *= g.k_yaw_damper
        np.subtract(td2, tmp, r_raw)
        np.multiply(integrators[2], g.ki_sideslip, tmp)
        r_raw += tmp
        if rudder is not None:
            r_value, r_weight = rudder
            np.subtract(1.0, r_weight, tmp)
            r_raw *= tmp
            np.multiply(r_weight, r_value, tmp)
            r_raw += tmp
        _clip_into(r_raw, -g.rudder_limit_rad, g.rudder_limit_rad, rudder_out)
        a_raw = self._a_raw
        np.multiply(e_roll, g.kp_roll, a_raw)
        a_raw += td1
        np.multiply(integrators[0], g.ki_roll, tmp)
        a_raw += tmp
        np.multiply(x[9], g.kd_roll, tmp)
        a_raw -= tmp
        _clip_into(a_raw, -g.aileron_limit_rad, g.aileron_limit_rad, aileron)
        t_raw = self._t_raw
        np.multiply(e_va, g.kp_airspeed, t_raw)
        t_raw += td3
        np.multiply(integrators[1], g.ki_airspeed, tmp)
        t_raw += tmp
        _clip_into(t_raw, 0.0, 1.0, throttle)
        # Anti-windup: integrate only while the actuator is not saturated.
        np.equal(aileron, a_raw, same)
        e_roll *= h
        e_roll *= same
        integrators[0] += e_roll
        np.equal(throttle, t_raw, same)
        e_va *= h
        e_va *= same
        integrators[1] += e_va
        # The sideslip integrator rests while a direct rudder demand flies the rudder.
        np.equal(rudder_out, r_raw, same)
        np.multiply(beta, h, tmp)
        tmp *= same
        if rudder is not None:
            np.subtract(1.0, rudder[1], e_roll)
            tmp *= e_roll
        integrators[2] += tmp


ScalarInnerLoops = Callable[
    [tuple[float, ...], tuple[float, float, float], tuple[float, float, float],
     tuple[float, float, float], tuple[float, float, float], float, tuple[float, float]],
    tuple[tuple[float, float, float, float], tuple[float, float, float]]]


def make_scalar_inner_loops(gains: InnerLoopGains,
                            trim_delta: tuple[float, float, float, float]) -> ScalarInnerLoops:
    """One aircraft's `scalar_airspeed_and_sideslip` + `inner_loop_controls` (SCALAR_OPS) as
    one closure over floats: loops(x, wind, gust, command, integrators, h, rudder_override)
    -> (controls, integrators), `rudder_override` (deflection, weight) as in
    `inner_loop_controls`. The same operations in the same order (so the same numbers), with the
    gains bound once and sin(phi), cos(theta) shared by the air data and the turn rates."""
    g = gains
    td0, td1, td2, td3 = trim_delta
    roll_lim, pitch_lim = g.roll_limit_rad, g.pitch_limit_rad
    elev_lim, ail_lim, rud_lim = g.elevator_limit_rad, g.aileron_limit_rad, g.rudder_limit_rad
    kp_pitch, kd_pitch, k_yaw, ki_beta = g.kp_pitch, g.kd_pitch, g.k_yaw_damper, g.ki_sideslip
    kp_roll, ki_roll, kd_roll = g.kp_roll, g.ki_roll, g.kd_roll
    kp_va, ki_va, grav = g.kp_airspeed, g.ki_airspeed, g.gravity_mps2
    max_bank, va_min = _MAX_BANK_FOR_TURN_RATE_RAD, MIN_AIRSPEED_FOR_AERO_MPS
    sin, cos, tan, sqrt, asin = math.sin, math.cos, math.tan, math.sqrt, math.asin

    def loops(
        x: tuple[float, ...], wind: tuple[float, float, float],
        gust: tuple[float, float, float], command: tuple[float, float, float],
        integrators: tuple[float, float, float], h: float,
        rudder_override: tuple[float, float] = (0.0, 0.0),
    ) -> tuple[tuple[float, float, float, float], tuple[float, float, float]]:
        _, _, _, u, v, w, phi, theta, psi, p, q, r = x
        cr, sr, cp, sp, cy, sy = cos(phi), sin(phi), cos(theta), sin(theta), cos(psi), sin(psi)
        wn, we, wd = wind
        ur = u - (cp * cy * wn + cp * sy * we - sp * wd) - gust[0]
        vr = v - ((sr * sp * cy - cr * sy) * wn + (sr * sp * sy + cr * cy) * we
                  + sr * cp * wd) - gust[1]
        wr = w - ((cr * sp * cy + sr * sy) * wn + (cr * sp * sy - sr * cy) * we
                  + cr * cp * wd) - gust[2]
        va = sqrt(ur * ur + vr * vr + wr * wr)
        sb = vr / (va if va > va_min else va_min)
        beta = asin(1.0 if sb > 1.0 else -1.0 if sb < -1.0 else sb)
        roll_c, pitch_c, va_c = command
        i_roll, i_va, i_beta = integrators
        e_roll = (-roll_lim if roll_c < -roll_lim else roll_lim if roll_c > roll_lim
                  else roll_c) - phi
        e_pitch = (-pitch_lim if pitch_c < -pitch_lim else pitch_lim if pitch_c > pitch_lim
                   else pitch_c) - theta
        e_va = va_c - va
        va_safe = 1.0 if va < 1.0 else va
        sphi_g_va = grav / va_safe * sr * cp
        bank = -max_bank if phi < -max_bank else max_bank if phi > max_bank else phi
        q_turn = sphi_g_va * tan(bank)
        e_raw = td0 + kp_pitch * e_pitch - kd_pitch * (q - q_turn)
        elevator = -elev_lim if e_raw < -elev_lim else elev_lim if e_raw > elev_lim else e_raw
        r_value, r_weight = rudder_override
        r_raw = ((1.0 - r_weight) * (td2 - k_yaw * (r - sphi_g_va) + ki_beta * i_beta)
                 + r_weight * r_value)
        rudder = -rud_lim if r_raw < -rud_lim else rud_lim if r_raw > rud_lim else r_raw
        a_raw = (td1 + kp_roll * e_roll + ki_roll * i_roll - kd_roll * p)
        aileron = -ail_lim if a_raw < -ail_lim else ail_lim if a_raw > ail_lim else a_raw
        t_raw = td3 + kp_va * e_va + ki_va * i_va
        throttle = 0.0 if t_raw < 0.0 else 1.0 if t_raw > 1.0 else t_raw
        return (elevator, aileron, rudder, throttle), (
            i_roll + h * e_roll * (aileron == a_raw), i_va + h * e_va * (throttle == t_raw),
            i_beta + h * beta * (rudder == r_raw) * (1.0 - r_weight))

    return loops
