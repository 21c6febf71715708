"""Kinematics of a fixed-wing aircraft orbiting a ground target seen by a side camera (seed 4.2).

The aircraft flies at constant altitude ``h`` above the target with a strap-down camera out of
the right wing (azimuth +pi/2), its optical axis depressed ``alpha_e`` below the body x-y plane.
The relative state is the horizontal range ``rho`` from the aircraft to the target and the
bearing ``eta`` of the target from the camera's optical axis, measured in the horizontal plane.

Sign of the bearing
-------------------
House rule: ``eta`` is positive to the RIGHT of the optical axis in the image. For a camera out
of the right wing, image-right is body-aft, so a positive ``eta`` puts the target behind the
wing line. The seed's Fig 4.1 measures its bearing the other way (positive towards the nose):
``eta_seed = -eta``. Every equation below is the seed's with that substitution made, and was
re-derived from the geometry (the line of sight to the target points along the NED angle
``psi + pi/2 + eta``); the tests check them against finite differences of positions.

Wind and moving targets
-----------------------
Wind is a vector the air mass moves TO (kinematics), ``WindNE(north_mps, east_mps)``; use
``WindNE.from_meteorological`` at the edge for "5 m/s from the North". The seed writes it as a
speed ``V_w`` and angle ``chi_w``. A target moving with ground velocity ``v_t`` enters the
relative kinematics exactly as a wind of ``-v_t`` would: only ``wind - v_t`` matters.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from guidance.messages import require_finite, require_positive

GRAVITY_MPS2 = 9.80665
MAX_SPEED_MPS = 200.0


@dataclass(frozen=True)
class VelocityNE:
    """A horizontal ground velocity in m/s along North and East (e.g. a moving target's)."""

    north_mps: float = 0.0
    east_mps: float = 0.0

    def __post_init__(self) -> None:
        require_finite("velocity north_mps", self.north_mps)
        require_finite("velocity east_mps", self.east_mps)
        if math.hypot(self.north_mps, self.east_mps) > MAX_SPEED_MPS:
            raise ValueError(
                f"horizontal speed {math.hypot(self.north_mps, self.east_mps)!r} m/s exceeds"
                f" {MAX_SPEED_MPS} m/s: not a small-UAV wind or ground target"
            )

    @property
    def speed_mps(self) -> float:
        """The magnitude of the velocity."""
        return math.hypot(self.north_mps, self.east_mps)


@dataclass(frozen=True)
class WindNE(VelocityNE):
    """Horizontal wind velocity, the direction the air moves TO, in m/s along North and East."""

    @classmethod
    def from_meteorological(cls, speed_mps: float, from_direction_rad: float) -> WindNE:
        """Wind of ``speed_mps`` blowing FROM ``from_direction_rad`` (0 = from the North)."""
        require_finite("wind speed_mps", speed_mps)
        require_finite("wind from_direction_rad", from_direction_rad)
        if speed_mps < 0.0:
            raise ValueError(f"wind speed_mps must be >= 0, got {speed_mps!r}")
        to_rad = from_direction_rad + math.pi
        return cls(speed_mps * math.cos(to_rad), speed_mps * math.sin(to_rad))

    @property
    def to_direction_rad(self) -> float:
        """The seed's ``chi_w``: the NED angle the wind blows TO (0 when calm)."""
        return math.atan2(self.east_mps, self.north_mps)

    def relative_to(self, target_velocity: VelocityNE) -> WindNE:
        """The wind seen from a target moving at ``target_velocity``: ``wind - v_t``."""
        return WindNE(
            self.north_mps - target_velocity.north_mps, self.east_mps - target_velocity.east_mps
        )


CALM = WindNE()
STILL = VelocityNE()


def _wind_along_and_across(
    wind: WindNE, bearing_rad: float, heading_rad: float
) -> tuple[float, float]:
    """Components of the wind along the line of sight and along its right-hand normal.

    The line of sight points along NED angle ``psi + pi/2 + eta``. In the seed's notation the
    two components are ``-V_w sin(eta_s + chi_w - psi)`` and ``-V_w cos(eta_s + chi_w - psi)``
    with ``eta_s = -eta``.
    """
    los_rad = heading_rad + 0.5 * math.pi + bearing_rad
    c, s = math.cos(los_rad), math.sin(los_rad)
    along = wind.north_mps * c + wind.east_mps * s
    across = -wind.north_mps * s + wind.east_mps * c
    return along, across


def range_rate_mps(
    airspeed_mps: float, bearing_rad: float, heading_rad: float, wind: WindNE = CALM
) -> float:
    """Rate of change of the horizontal range to a fixed target, seed eq 4.7.

    ``rho_dot = Va sin(eta) - (wind along the line of sight)``, which is the seed's
    ``-Va sin(eta_s) - Vw sin(eta_s + chi_w - psi)`` with ``eta_s = -eta``.
    """
    along, _ = _wind_along_and_across(wind, bearing_rad, heading_rad)
    return airspeed_mps * math.sin(bearing_rad) - along


def line_of_sight_rate_radps(
    range_m: float, airspeed_mps: float, bearing_rad: float, heading_rad: float, wind: WindNE = CALM
) -> float:
    """Rate at which the line of sight to a fixed target turns (NED, clockwise positive).

    ``(Va cos(eta) + Vw cos(eta_s + chi_w - psi)) / rho``: the part of seed eq 4.8 that does not
    depend on the heading rate. It is the heading rate that holds the bearing still.
    """
    require_positive("range_m", range_m)
    _, across = _wind_along_and_across(wind, bearing_rad, heading_rad)
    return (airspeed_mps * math.cos(bearing_rad) - across) / range_m


def bearing_rate_radps(
    range_m: float,
    airspeed_mps: float,
    bearing_rad: float,
    heading_rad: float,
    heading_rate_radps: float,
    wind: WindNE = CALM,
) -> float:
    """Rate of change of the bearing from the optical axis, seed eq 4.8 in the house sign.

    ``eta_dot = (Va cos(eta) + Vw cos(eta_s + chi_w - psi)) / rho - psi_dot``; the seed's
    ``eta_s_dot = psi_dot - (...) / rho`` is the same equation for ``eta_s = -eta``.
    """
    return (
        line_of_sight_rate_radps(range_m, airspeed_mps, bearing_rad, heading_rad, wind)
        - heading_rate_radps
    )


def longitudinal_offset_rad(
    altitude_m: float, range_m: float, roll_rad: float, depression_rad: float
) -> float:
    """Angle of the target below the optical axis in the camera's vertical plane, seed eq 4.9.

    ``varphi = atan(h / rho) - phi - alpha_e``: the target is ``atan(h / rho)`` below the
    horizon; rolling right by ``phi`` tips the right-wing camera down by ``phi`` in addition to
    its mount depression ``alpha_e``. Exact when the target lies in the camera's vertical plane
    (eta = 0) and the pitch is zero; a first-order approximation otherwise.
    """
    require_positive("range_m", range_m)
    return math.atan2(altitude_m, range_m) - roll_rad - depression_rad


def relative_state_from_positions(
    aircraft_north_m: float,
    aircraft_east_m: float,
    heading_rad: float,
    target_north_m: float,
    target_east_m: float,
) -> tuple[float, float]:
    """Horizontal range (m) and house-sign bearing (rad, in [-pi, pi)) of a target from a right
    wing camera; the inverse of the geometry behind eq 4.7-4.8."""
    dn = target_north_m - aircraft_north_m
    de = target_east_m - aircraft_east_m
    range_m = math.hypot(dn, de)
    los_rad = math.atan2(de, dn)
    bearing = (los_rad - heading_rad - 0.5 * math.pi + math.pi) % (2.0 * math.pi) - math.pi
    return range_m, bearing


def coordinated_turn_rate_radps(
    roll_rad: float, airspeed_mps: float, gravity_mps2: float = GRAVITY_MPS2
) -> float:
    """Heading rate of a coordinated turn, seed eq 4.3: ``psi_dot = g / Va tan(phi)``."""
    require_positive("airspeed_mps", airspeed_mps)
    return gravity_mps2 / airspeed_mps * math.tan(roll_rad)


def angle_of_attack_rad(roll_rad: float, pitch_rad: float, flight_path_rad: float) -> float:
    """Angle of attack of a flight without sideslip, from its attitude and air-relative
    flight-path angle (the ATTITUDE and VFR_HUD fields a ground station has).

    With no sideslip the air velocity is ``Va (cos a, 0, sin a)`` in body axes, whose NED down
    component gives ``sin(gamma) = A cos(a) - B sin(a)`` with ``A = sin(theta)`` and
    ``B = cos(phi) cos(theta)``; as ``A cos(a) - B sin(a) = R cos(a + d)``, ``R = hypot(A, B)``,
    ``d = atan2(B, A)``: ``a = acos(sin(gamma) / R) - d`` (wings level: ``a = theta - gamma``).
    Raises ValueError where the attitude does not determine it (near knife-edge flight).
    """
    for name, value in (("roll_rad", roll_rad), ("pitch_rad", pitch_rad),
                        ("flight_path_rad", flight_path_rad)):
        require_finite(name, value)
    a = math.sin(pitch_rad)
    b = math.cos(roll_rad) * math.cos(pitch_rad)
    r = math.hypot(a, b)
    ratio = math.sin(flight_path_rad) / r if r > 0.0 else math.inf
    if r < 0.1 or abs(ratio) > 1.0:
        raise ValueError(
            f"roll {roll_rad!r} rad and pitch {pitch_rad!r} rad with flight path"
            f" {flight_path_rad!r} rad admit no angle of attack without sideslip"
        )
    alpha = math.acos(ratio) - math.atan2(b, a)
    return (alpha + math.pi) % (2.0 * math.pi) - math.pi


def air_velocity_heading_rad(
    roll_rad: float, pitch_rad: float, yaw_rad: float, alpha_rad: float
) -> float:
    """Direction over the ground of the air-relative velocity (no sideslip): the heading
    ``psi`` of the seed's kinematics (eq 4.1), which is not the body yaw of a real airframe.

    The velocity ``(cos a, 0, sin a)`` in body axes, taken to the yaw-aligned level frame, is
    ``(cos a cos theta + sin a cos phi sin theta, -sin a sin phi, .)``, so the heading trails
    the yaw by about ``alpha sin(phi)`` in a banked turn: 2 deg for the Aerosonde at 18 m/s
    (alpha 13 deg) in a 10 deg bank. A strap-down camera is fixed to the body, so a law that
    holds the body's bearing at zero flies that much away from the target, and the orbit
    spirals out.
    """
    for name, value in (("roll_rad", roll_rad), ("pitch_rad", pitch_rad),
                        ("yaw_rad", yaw_rad), ("alpha_rad", alpha_rad)):
        require_finite(name, value)
    forward = (math.cos(alpha_rad) * math.cos(pitch_rad)
               + math.sin(alpha_rad) * math.cos(roll_rad) * math.sin(pitch_rad))
    right = -math.sin(alpha_rad) * math.sin(roll_rad)
    heading = yaw_rad + math.atan2(right, forward)
    return (heading + math.pi) % (2.0 * math.pi) - math.pi
