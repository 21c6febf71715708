"""Airframe parameters of a small fixed-wing UAV (Beard & McLain, *Small Unmanned Aircraft*).

`Airframe.aerosonde()` gives the Aerosonde of the book's FIRST edition (2012),
Appendix E: mass 13.5 kg, the propeller model F = 0.5 rho S_prop C_prop ((k_motor
delta_t)^2 - Va^2) and its torque k_Tp (k_Omega delta_t)^2, and the aerodynamic
coefficients of that edition's table. The table's C_L_delta_e = -0.36 is kept as
published (a trailing-edge-down elevator losing lift is physically odd; at trim, where
delta_e ~ -0.11, it adds ~6 % of the lift, which the trim solver accounts for). The
Gamma coefficients are the inertia combinations of Beard & McLain eq 3.13 (seed A.6
mixes their indices).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from functools import cached_property


@dataclass(frozen=True)
class Airframe:
    """Mass, geometry, propeller and aerodynamic coefficients; SI units, radians."""

    mass_kg: float
    jx_kgm2: float
    jy_kgm2: float
    jz_kgm2: float
    jxz_kgm2: float
    wing_area_m2: float
    span_m: float
    chord_m: float
    air_density_kgpm3: float
    oswald_efficiency: float
    # propeller (1st edition model)
    prop_area_m2: float
    c_prop: float
    k_motor_mps: float
    k_tp: float
    k_omega: float
    # longitudinal
    c_l0: float
    c_l_alpha: float
    c_l_q: float
    c_l_delta_e: float
    c_d0: float
    c_d_alpha: float
    c_d_p: float
    c_d_q: float
    c_d_delta_e: float
    c_m0: float
    c_m_alpha: float
    c_m_q: float
    c_m_delta_e: float
    blend_m: float
    alpha0_rad: float
    # lateral
    c_y0: float
    c_y_beta: float
    c_y_p: float
    c_y_r: float
    c_y_delta_a: float
    c_y_delta_r: float
    c_ell0: float
    c_ell_beta: float
    c_ell_p: float
    c_ell_r: float
    c_ell_delta_a: float
    c_ell_delta_r: float
    c_n0: float
    c_n_beta: float
    c_n_p: float
    c_n_r: float
    c_n_delta_a: float
    c_n_delta_r: float
    # control surface and throttle limits
    elevator_limit_rad: float = math.radians(45.0)
    aileron_limit_rad: float = math.radians(45.0)
    rudder_limit_rad: float = math.radians(45.0)
    gravity_mps2: float = 9.80665

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not math.isfinite(value):
                raise ValueError(f"Airframe.{f.name} must be finite, got {value}")
        for name in ("mass_kg", "jx_kgm2", "jy_kgm2", "jz_kgm2", "wing_area_m2", "span_m",
                     "chord_m", "air_density_kgpm3", "oswald_efficiency", "gravity_mps2",
                     "elevator_limit_rad", "aileron_limit_rad", "rudder_limit_rad"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"Airframe.{name} must be positive, got {getattr(self, name)}")
        if self.jx_kgm2 * self.jz_kgm2 - self.jxz_kgm2**2 <= 0.0:
            raise ValueError("inertia tensor not positive definite: need Jx Jz > Jxz^2")

    @cached_property
    def aspect_ratio(self) -> float:
        return self.span_m**2 / self.wing_area_m2

    @cached_property
    def gammas(self) -> tuple[float, float, float, float, float, float, float, float]:
        """Gamma_1..Gamma_8 of Beard & McLain eq 3.13 (the seed's A.6, indices corrected)."""
        jx, jy, jz, jxz = self.jx_kgm2, self.jy_kgm2, self.jz_kgm2, self.jxz_kgm2
        g = jx * jz - jxz**2
        return (
            jxz * (jx - jy + jz) / g,
            (jz * (jz - jy) + jxz**2) / g,
            jz / g,
            jxz / g,
            (jz - jx) / jy,
            jxz / jy,
            ((jx - jy) * jx + jxz**2) / g,
            jx / g,
        )

    @staticmethod
    def aerosonde() -> Airframe:
        """The Aerosonde UAV, Beard & McLain 1st edition (2012), Appendix E."""
        return Airframe(
            mass_kg=13.5, jx_kgm2=0.8244, jy_kgm2=1.135, jz_kgm2=1.759, jxz_kgm2=0.1204,
            wing_area_m2=0.55, span_m=2.8956, chord_m=0.18994, air_density_kgpm3=1.2682,
            oswald_efficiency=0.9,
            prop_area_m2=0.2027, c_prop=1.0, k_motor_mps=80.0, k_tp=0.0, k_omega=0.0,
            c_l0=0.28, c_l_alpha=3.45, c_l_q=0.0, c_l_delta_e=-0.36,
            c_d0=0.03, c_d_alpha=0.30, c_d_p=0.0437, c_d_q=0.0, c_d_delta_e=0.0,
            c_m0=-0.02338, c_m_alpha=-0.38, c_m_q=-3.6, c_m_delta_e=-0.5,
            blend_m=50.0, alpha0_rad=0.4712,
            c_y0=0.0, c_y_beta=-0.98, c_y_p=0.0, c_y_r=0.0, c_y_delta_a=0.0, c_y_delta_r=-0.17,
            c_ell0=0.0, c_ell_beta=-0.12, c_ell_p=-0.26, c_ell_r=0.14, c_ell_delta_a=0.08,
            c_ell_delta_r=0.105,
            c_n0=0.0, c_n_beta=0.25, c_n_p=0.022, c_n_r=-0.35, c_n_delta_a=0.06,
            c_n_delta_r=-0.032,
        )
