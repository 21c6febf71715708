"""SixDofBatch: N Aerosonde-class 6-DOF aircraft with their inner loops, an `AircraftBatch`.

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
their actuator saturates. Physics and loops run at `max_substep_s` (100 Hz) or finer
whatever dt `step` receives.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sitl.aircraft import KinematicState, StabilisedCommand
from sitl.airframe import Airframe
from sitl.batch_input import as_batch_field, check_single_step_inputs, check_step_inputs
from sitl.dynamics import (
    MIN_AIRSPEED_FOR_AERO_MPS,
    STATE_NAMES,
    air_data,
    drag_coefficient,
)
from sitl.dynamics_batch import BatchDynamics
from sitl.dynamics_scalar import make_scalar_rk4
from sitl.elementwise import ARRAY_OPS, SCALAR_OPS, Field, Ops
from sitl.trim import TrimResult, trim
from sitl.wind import GustModel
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


_F3 = tuple[float, float, float]
_SingleState = tuple[tuple[float, ...], tuple[float, ...], _F3, _F3, _F3]
"""One aircraft's x (12), delta (4), integrators, gust and wind, as floats."""

def _rudder_override(fraction: FloatArray | None, limit_rad: float, n: int
                     ) -> tuple[FloatArray, FloatArray]:
    """(deflection, weight) arrays of a command's direct rudder demand: weight 1 where it is
    finite. ArduPlane's +1 (full right rudder, nose right) is Beard & McLain's -limit: their
    positive delta_r yaws the nose left (C_n_delta_r < 0)."""
    if fraction is None:
        return np.zeros(n), np.zeros(n)
    values = np.broadcast_to(np.asarray(fraction, dtype=np.float64), (n,))
    finite = np.isfinite(values)
    deflection = -np.clip(np.where(finite, values, 0.0), -1.0, 1.0) * limit_rad
    return deflection, finite.astype(np.float64)


def _rows_view(arr: FloatArray) -> FloatArray:
    """An (N, k) array as the transposed view of a C-contiguous (k, N) copy."""
    return np.ascontiguousarray(arr.T).T


CONTROL_COLUMNS: tuple[str, ...] = ("elevator_rad", "aileron_rad", "rudder_rad", "throttle")


class SixDofBatch:
    """N 6-DOF aircraft started trimmed in level flight, closing their own inner loops."""

    def __init__(
        self,
        n: int,
        airframe: Airframe | None = None,
        *,
        north_m: float | FloatArray = 0.0,
        east_m: float | FloatArray = 0.0,
        altitude_m: float | FloatArray = 100.0,
        yaw_rad: float | FloatArray = 0.0,
        airspeed_mps: float = 25.0,
        initial_wind_ned_mps: FloatArray | None = None,
        gusts: GustModel | None = None,
        design: InnerLoopDesign | None = None,
        max_substep_s: float = 0.01,
    ) -> None:
        if not isinstance(n, int) or n < 1:
            raise ValueError(f"n must be a positive integer, got {n!r}")
        if not (math.isfinite(max_substep_s) and 0.0 < max_substep_s <= 0.01):
            raise ValueError(f"max_substep_s must be in (0, 0.01] s, got {max_substep_s}")
        if gusts is not None and gusts.n != n:
            raise ValueError(f"gusts model is for {gusts.n} aircraft, batch has {n}")
        self._n = n
        self.airframe = airframe if airframe is not None else Airframe.aerosonde()
        self.trim = trim(self.airframe, float(airspeed_mps))
        self.gains = design_inner_loops(self.airframe, self.trim, design)
        self.max_substep_s = max_substep_s
        self._gusts = gusts
        wind = np.zeros((n, 3)) if initial_wind_ned_mps is None else np.broadcast_to(
            np.asarray(initial_wind_ned_mps, dtype=np.float64), (n, 3)).copy()
        if not np.all(np.isfinite(wind)):
            raise ValueError("initial_wind_ned_mps must be finite")
        yaw = as_batch_field(yaw_rad, n, "yaw_rad")
        x = np.tile(self.trim.state, (n, 1))
        x[:, 0] = as_batch_field(north_m, n, "north_m")
        x[:, 1] = as_batch_field(east_m, n, "east_m")
        x[:, 2] = -as_batch_field(altitude_m, n, "altitude_m")
        x[:, 8] = yaw
        # Body velocity over the ground = air-relative trim velocity + wind in body axes.
        theta = self.trim.state[7]
        ct, st, cy, sy = math.cos(theta), math.sin(theta), np.cos(yaw), np.sin(yaw)
        x[:, 3] += ct * (cy * wind[:, 0] + sy * wind[:, 1]) - st * wind[:, 2]
        x[:, 4] += -sy * wind[:, 0] + cy * wind[:, 1]
        x[:, 5] += st * (cy * wind[:, 0] + sy * wind[:, 1]) + ct * wind[:, 2]
        # The arrays are (N, k) views of (k, N) rows, the layout the batch step works on.
        self._x = _rows_view(x)
        self._delta = _rows_view(np.tile(self.trim.delta, (n, 1)))
        self._integrators = _rows_view(np.zeros((n, 3)))
        self._wind = wind
        self._gust = np.zeros((n, 3)) if gusts is None else gusts.current()
        self._batch: tuple[BatchDynamics, BatchInnerLoops] | None = None
        self._scalar_rk4 = make_scalar_rk4(self.airframe)
        d = self.trim.delta
        self._trim_delta = (float(d[0]), float(d[1]), float(d[2]), float(d[3]))
        self._scalar_loops = make_scalar_inner_loops(self.gains, self._trim_delta)
        # `state` is read several times per step (autopilot, wind, telemetry, sensors): it is
        # built once after each step and handed out read-only.
        self._state_cache: KinematicState | None = None
        # One aircraft steps on floats: its (x, delta, integrators, gust, wind) tuples after
        # the last step, written back into the arrays above only when they are read.
        self._single: _SingleState | None = None

    @property
    def n(self) -> int:
        return self._n

    def state_names(self) -> tuple[str, ...]:
        return STATE_NAMES + CONTROL_COLUMNS

    def _flush(self) -> None:
        """Write one aircraft's float state of the last steps into the arrays."""
        if self._single is not None:
            x, delta, integ, gust, wind = self._single
            self._x[0, :] = x
            self._delta[0, :] = delta
            self._integrators[0, :] = integ
            self._gust[0, :] = gust
            self._wind[0, :] = wind
            self._single = None

    def full_state(self) -> FloatArray:
        self._flush()
        return np.hstack([self._x, self._delta])

    @property
    def controls(self) -> FloatArray:
        """(N, 4) last controls applied: elevator, aileron, rudder (rad), throttle."""
        self._flush()
        return self._delta.copy()

    @property
    def state(self) -> KinematicState:
        """The aircraft's state now; its arrays are read-only (shared until the next step)."""
        if self._state_cache is None:
            self._state_cache = self._build_state()
        return self._state_cache

    def _build_state_single(self) -> KinematicState:
        """`_build_state` of one aircraft on floats: the same operations in the same order
        (math.cos / math.sin give numpy's values; arctan2 and arcsin, whose numpy results
        differ from the math module's in the last bit, stay numpy's), one backing array."""
        if self._single is not None:
            x, delta, _, (g0, g1, g2), (wn, we, wd) = self._single
            throttle = delta[3]
        else:
            x = tuple(self._x[0].tolist())
            wn, we, wd = self._wind[0].tolist()
            g0, g1, g2 = self._gust[0].tolist()
            throttle = float(self._delta[0, 3])
        _, _, _, u, v, w, phi, theta, psi, _, _, _ = x
        cr, sr, cp, sp = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta)
        cy, sy = math.cos(psi), math.sin(psi)
        sr_sp, cr_sp = sr * sp, cr * sp
        r00, r01, r02 = cp * cy, sr_sp * cy - cr * sy, cr_sp * cy + sr * sy
        r10, r11, r12 = cp * sy, sr_sp * sy + cr * cy, cr_sp * sy - sr * cy
        r20, r21, r22 = -sp, sr * cp, cr * cp
        ur = u - (r00 * wn + r10 * we + r20 * wd) - g0
        vr = v - (r01 * wn + r11 * we + r21 * wd) - g1
        wr = w - (r02 * wn + r12 * we + r22 * wd) - g2
        va = math.sqrt(ur * ur + vr * vr + wr * wr)
        va_safe = min(max(va, MIN_AIRSPEED_FOR_AERO_MPS), math.inf)
        angles = np.arctan2(np.array([wr, sy]), np.array([ur, cy]))
        beta = np.arcsin(np.array([min(max(vr / va_safe, -1.0), 1.0)]))
        buf = np.array([
            x[0], x[1], x[2],
            cp * cy * u + (sr * sp * cy - cr * sy) * v + (cr * sp * cy + sr * sy) * w,
            cp * sy * u + (sr * sp * sy + cr * cy) * v + (cr * sp * sy - sr * cy) * w,
            -sp * u + sr * cp * v + cr * cp * w,
            phi, theta, float(angles[1]), x[9], x[10], x[11], va, float(angles[0]),
            float(beta[0]), throttle,
        ])
        buf.setflags(write=False)
        return KinematicState(
            buf[0:1], buf[1:2], buf[2:3], buf[3:6].reshape(1, 3), buf[6:7], buf[7:8],
            buf[8:9], buf[9:10], buf[10:11], buf[11:12], buf[12:13], buf[13:14], buf[14:15],
            buf[15:16])

    def _build_state(self) -> KinematicState:
        if self._n == 1:
            return self._build_state_single()
        self._flush()
        x = self._x
        cols = tuple(x[:, i] for i in range(12))
        va, alpha, beta, _, _, _ = air_data(
            cols, (self._wind[:, 0], self._wind[:, 1], self._wind[:, 2]),
            (self._gust[:, 0], self._gust[:, 1], self._gust[:, 2]), ARRAY_OPS)
        u, v, w = x[:, 3], x[:, 4], x[:, 5]
        cr, sr, cp, sp = np.cos(x[:, 6]), np.sin(x[:, 6]), np.cos(x[:, 7]), np.sin(x[:, 7])
        cy, sy = np.cos(x[:, 8]), np.sin(x[:, 8])
        vel = np.column_stack([
            cp * cy * u + (sr * sp * cy - cr * sy) * v + (cr * sp * cy + sr * sy) * w,
            cp * sy * u + (sr * sp * sy + cr * cy) * v + (cr * sp * sy - sr * cy) * w,
            -sp * u + sr * cp * v + cr * cp * w,
        ])
        fields = [x[:, 0].copy(), x[:, 1].copy(), x[:, 2].copy(), vel, x[:, 6].copy(),
                  x[:, 7].copy(), np.arctan2(sy, cy), x[:, 9].copy(), x[:, 10].copy(),
                  x[:, 11].copy(), np.array(va), np.array(alpha), np.array(beta),
                  self._delta[:, 3].copy()]
        for arr in fields:
            arr.setflags(write=False)
        return KinematicState(*fields)

    def step(self, command: StabilisedCommand, wind_ned_mps: FloatArray, dt_s: float) -> None:
        self._state_cache = None
        if self._n == 1:
            self._step_scalar(*check_single_step_inputs(command, wind_ned_mps, dt_s), dt_s,
                              _rudder_override(command.rudder_fraction,
                                               self.gains.rudder_limit_rad, 1))
            return
        roll_c, pitch_c, va_c, wind = check_step_inputs(command, wind_ned_mps, dt_s, self._n)
        if np.any(va_c <= 0.0):
            raise ValueError(f"command.airspeed_mps must be positive, got {va_c}")
        substeps = max(1, math.ceil(dt_s / self.max_substep_s - 1e-9))
        rudder = (None if command.rudder_fraction is None else _rudder_override(
            command.rudder_fraction, self.gains.rudder_limit_rad, self._n))
        self._step_array(roll_c, pitch_c, va_c, wind, dt_s / substeps, substeps, rudder)
        self._wind = wind
        if not np.isfinite(self._x).all():
            bad = np.flatnonzero(~np.all(np.isfinite(self._x), axis=1))
            raise ValueError(f"aircraft {bad.tolist()} left the valid flight envelope")

    def _step_scalar(self, roll_c: float, pitch_c: float, va_c: float,
                     w: tuple[float, float, float], dt_s: float,
                     rudder: tuple[FloatArray, FloatArray]) -> None:
        if va_c <= 0.0:
            raise ValueError(f"command.airspeed_mps must be positive, got {va_c}")
        substeps = max(1, math.ceil(dt_s / self.max_substep_s - 1e-9))
        h = dt_s / substeps
        cmd = (roll_c, pitch_c, va_c)
        override = (float(rudder[0][0]), float(rudder[1][0]))
        if self._single is not None:
            x, delta, integ3, gust, _ = self._single
        else:
            x = tuple(self._x[0].tolist())
            g0, g1, g2 = self._gust[0].tolist()
            gust = (g0, g1, g2)
            i0, i1, i2 = self._integrators[0].tolist()
            integ3 = (i0, i1, i2)
            delta = tuple(self._delta[0].tolist())
        integ = integ3
        loops, rk4 = self._scalar_loops, self._scalar_rk4
        for _ in range(substeps):
            delta, integ = loops(x, w, gust, cmd, integ, h, override)
            x = rk4(x, delta, w, gust, h)
            if self._gusts is not None:
                g = self._gusts.step(h)
                gust = (float(g[0, 0]), float(g[0, 1]), float(g[0, 2]))
        if not all(map(math.isfinite, x)):
            raise ValueError("aircraft [0] left the valid flight envelope")
        self._single = (tuple(x), tuple(delta), integ, gust, w)

    def _step_array(self, roll_c: FloatArray, pitch_c: FloatArray, va_c: FloatArray,
                    wind: FloatArray, h: float, substeps: int,
                    rudder: tuple[FloatArray, FloatArray] | None) -> None:
        if self._batch is None:
            self._batch = (BatchDynamics(self.airframe, self._n),
                           BatchInnerLoops(self.gains, self._trim_delta, self._n))
        dyn, loops = self._batch
        x, delta, integ = self._x.T, self._delta.T, self._integrators.T
        cmd = (roll_c, pitch_c, va_c)
        wind_rows = wind.T
        dyn.set_air(wind_rows, self._gust.T)
        sin, cos = dyn.sin, dyn.cos
        for _ in range(substeps):
            dyn.air(x)
            loops(x, sin[0], cos[1], dyn.va, dyn.beta, cmd, integ, h, rudder, delta)
            dyn.set_controls(delta)
            dyn.rk4(x, h, x)
            if self._gusts is not None:
                self._gust = self._gusts.step(h)
                dyn.set_air(wind_rows, self._gust.T)
