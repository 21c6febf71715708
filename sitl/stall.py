"""The stall speed of an airframe from its own lift model, and the default minimum airspeed.

Level flight at load factor n needs L = n m g = 1/2 rho Va^2 S C_L, so the slowest airspeed at
which the wing can carry it is the one where C_L reaches its maximum:

    V_s(n) = sqrt(2 n m g / (rho S C_Lmax)),   V_s(n) = sqrt(n) V_s(1).

C_Lmax is the maximum over alpha of the *trimmed* lift coefficient of `sitl.dynamics`, the
linear lift blended into the flat plate (Beard & McLain eq 4.9) plus the elevator's lift
C_L_delta_e delta_e at the elevator that zeroes the pitching moment at that alpha with no
pitch rate: delta_e = -(C_m0 + C_m_alpha alpha) / C_m_delta_e. The propeller's thrust, which
would lower the power-on stall, is left out: the figure is the (higher, safer) power-off one.

ArduPlane's stall prevention keeps the load factor within (Va / AIRSPEED_MIN)^2; with
AIRSPEED_MIN = k V_s(1) that keeps C_L <= C_Lmax / k^2 at every airspeed, in every turn it
allows. `STALL_MARGIN` k = 1.2 (C_L at most 69 % of C_Lmax) leaves room for a light gust's
+-1.5 m/s and the airspeed loop's overshoot; the default is rounded up to a whole m/s, the
unit ArduPlane's integer AIRSPEED_MIN has.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from scipy.optimize import minimize_scalar

from sitl.airframe import Airframe
from sitl.dynamics import lift_coefficient
from sitl.elementwise import ARRAY_OPS
from vision.frames import FloatArray

STALL_MARGIN = 1.2
"""AIRSPEED_MIN's default as a multiple of the 1 g stall speed (see the module docstring)."""


def trimmed_lift_coefficient(alpha_rad: FloatArray, airframe: Airframe) -> FloatArray:
    """C_L(alpha) + C_L_delta_e delta_e(alpha) with the elevator that trims the pitching moment."""
    wing = np.asarray(lift_coefficient(alpha_rad, airframe, ARRAY_OPS), dtype=np.float64)
    elevator = -(airframe.c_m0 + airframe.c_m_alpha * alpha_rad) / airframe.c_m_delta_e
    return wing + airframe.c_l_delta_e * elevator


def _trimmed_lift(alpha_rad: float, airframe: Airframe) -> float:
    return float(trimmed_lift_coefficient(np.array([alpha_rad]), airframe)[0])


@lru_cache(maxsize=16)
def max_lift_coefficient(airframe: Airframe) -> tuple[float, float]:
    """(alpha at C_Lmax in rad, C_Lmax) of the trimmed lift over 0 <= alpha < pi/2.

    A 1 mrad grid brackets the peak (the blend makes C_L(alpha) unimodal near alpha0 but
    not concave far from it), then a bounded scalar search refines it."""
    grid = np.arange(0.0, math.pi / 2, 1e-3)
    i = int(np.argmax(trimmed_lift_coefficient(grid, airframe)))
    low, high = float(grid[max(i - 1, 0)]), float(grid[min(i + 1, len(grid) - 1)])
    result = minimize_scalar(lambda a: -_trimmed_lift(float(a), airframe),
                             bounds=(low, high), method="bounded",
                             options={"xatol": 1e-9})
    alpha = float(result.x)
    return alpha, _trimmed_lift(alpha, airframe)


def stall_speed_mps(airframe: Airframe, load_factor: float = 1.0) -> float:
    """V_s(n) = sqrt(2 n m g / (rho S C_Lmax)) (module docstring)."""
    if not (math.isfinite(load_factor) and load_factor > 0.0):
        raise ValueError(f"load_factor must be positive and finite, got {load_factor}")
    _, cl_max = max_lift_coefficient(airframe)
    weight = airframe.mass_kg * airframe.gravity_mps2
    return math.sqrt(2.0 * load_factor * weight
                     / (airframe.air_density_kgpm3 * airframe.wing_area_m2 * cl_max))


def airspeed_min_for_stall_speed(stall_speed: float) -> float:
    """AIRSPEED_MIN's default for a 1 g stall speed: STALL_MARGIN V_s, rounded up to a whole m/s."""
    if not (math.isfinite(stall_speed) and stall_speed > 0.0):
        raise ValueError(f"stall speed must be positive and finite, got {stall_speed}")
    return float(math.ceil(STALL_MARGIN * stall_speed - 1e-9))


def default_airspeed_min_mps(airframe: Airframe) -> float:
    """AIRSPEED_MIN's default for `airframe` (`airspeed_min_for_stall_speed` of its V_s(1))."""
    return airspeed_min_for_stall_speed(stall_speed_mps(airframe))
