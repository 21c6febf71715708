"""The ground circle a bank limit allows in wind, and the wind a planner can measure.

A planner that lays circles of radius R on the ground (loiters, scanning arcs, Dubins turns)
must size R for the wind, or the downwind half of every turn is flown wider than planned.
`flyable_radius_m` is that size (derived in its docstring); `WindTurnSizing` turns a
measured wind into the radius to plan with; `WindTracker` estimates the wind from the
telemetry a behaviour already receives (GPS ground velocity, heading, airspeed).
`ground_speed_on_course_mps` is the wind triangle along a straight course (the sweeps time
a mission's legs with it); `loiter_bulge_m` and `upwind_loiter_centre_ne` say where a loiter
too tight for the wind is blown, and where to centre it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from guidance.messages import require_finite, require_positive
from guidance.target_tracking import wind_from_velocity_triangle
from guidance.tracking_kinematics import GRAVITY_MPS2, WindNE


def ground_speed_on_course_mps(airspeed_mps: float, wind_mps: float,
                               wind_to_course_rad: float) -> float:
    """Ground speed along a course held in a steady wind (the wind triangle).

    The nose crabs by eta into the wind so that the crosswind is cancelled,
    V_a sin(eta) = w sin(theta), and the ground speed is V_g = V_a cos(eta) + w cos(theta),
    theta the angle from the course to where the wind blows (0: a tailwind, pi: a headwind).
    ValueError unless 0 <= w < V_a (beyond, some course cannot be held).
    """
    require_positive("airspeed_mps", airspeed_mps)
    require_finite("wind_to_course_rad", wind_to_course_rad)
    if not (math.isfinite(wind_mps) and 0.0 <= wind_mps < airspeed_mps):
        raise ValueError(f"wind_mps must lie in [0, airspeed), got {wind_mps!r}")
    eta = math.asin(wind_mps * math.sin(wind_to_course_rad) / airspeed_mps)
    return airspeed_mps * math.cos(eta) + wind_mps * math.cos(wind_to_course_rad)


def circle_bank_rad(airspeed_mps: float, wind_mps: float, radius_m: float,
                    wind_to_course_rad: float, gravity_mps2: float = GRAVITY_MPS2) -> float:
    """Bank needed at one point of a ground circle of radius R flown in a steady wind.

    Coordinated turn (seed eq 4.5): the air heading turns at psi_dot = g tan(phi) / V_a.
    The ground velocity is v_g = V_a e(psi) + w with w constant, so its derivative is
    V_a psi_dot e_perp(psi). On a circle the ground acceleration normal to the course chi is
    V_g^2 / R, and e_perp(psi) . n(chi) = cos(psi - chi), hence
    tan(phi) = V_g^2 / (g R cos(psi - chi)). `wind_to_course_rad` is the angle from the
    course to the direction the wind blows to (0: downwind); the crab eta solves
    V_a sin(eta) = w sin(theta) and V_g = V_a cos(eta) + w cos(theta).
    """
    require_positive("radius_m", radius_m)
    ground = ground_speed_on_course_mps(airspeed_mps, wind_mps, wind_to_course_rad)
    eta = math.asin(wind_mps * math.sin(wind_to_course_rad) / airspeed_mps)
    return math.atan(ground * ground / (gravity_mps2 * radius_m * math.cos(eta)))


def flyable_radius_m(airspeed_mps: float, wind_mps: float, roll_limit_rad: float,
                     gravity_mps2: float = GRAVITY_MPS2) -> float:
    """Smallest ground circle that can be held all the way round at the bank limit:
    R = (V_a + w)^2 / (g tan(phi_max)).

    Of `circle_bank_rad` over the circle, V_g^2 / cos(eta) is largest downwind (theta = 0:
    eta = 0, V_g = V_a + w; near it the value falls as
    (V_a + w) ((w - V_a) eta^2 / 2 - w theta^2) with eta = w theta / V_a, negative for
    w < V_a, and V_g only shrinks away from downwind). Setting tan(phi_max) there gives R.
    Seed 4.1 with w = 0 is the still-air V_a^2 / (g tan(phi_max)).
    """
    require_positive("airspeed_mps", airspeed_mps)
    if not (math.isfinite(wind_mps) and wind_mps >= 0.0):
        raise ValueError(f"wind_mps must be finite and >= 0, got {wind_mps!r}")
    if not 0.0 < roll_limit_rad < 0.5 * math.pi:
        raise ValueError(f"roll_limit_rad must lie in (0, pi/2), got {roll_limit_rad!r}")
    v = airspeed_mps + wind_mps
    return v * v / (gravity_mps2 * math.tan(roll_limit_rad))


def envelope_wind_mps(radius_m: float, airspeed_mps: float, roll_limit_rad: float,
                      gravity_mps2: float = GRAVITY_MPS2) -> float:
    """The strongest wind in which a circle of `radius_m` is flyable: the inverse of
    `flyable_radius_m`, sqrt(g R tan(phi_max)) - V_a (negative: not even in still air)."""
    require_positive("radius_m", radius_m)
    require_positive("airspeed_mps", airspeed_mps)
    return math.sqrt(gravity_mps2 * radius_m * math.tan(roll_limit_rad)) - airspeed_mps


LOITER_BULGE_GAIN = 1.5
"""Downwind excursion of the autopilot's loiter per metre its radius is short of the flyable
one (`loiter_bulge_m`): measured on the kinematic SITL's L1 loiter at 13 m/s, 40 deg, R = 35.7
m in steady wind of 5, 6, 7 and 8 m/s (6.0, 12.2, 19.0, 26.4 m against R_flyable - R = 3.7,
8.2, 12.9, 17.9 m: 1.47-1.62)."""


def loiter_bulge_m(airspeed_mps: float, wind_mps: float, roll_limit_rad: float,
                   radius_m: float, gain: float = LOITER_BULGE_GAIN) -> float:
    """How far beyond a ground circle of radius R, on its downwind side, a loiter about it
    is flown when R is below the flyable radius: gain * max(0, R_flyable - R).

    Where the circle's downwind arc needs more bank than phi_max (`circle_bank_rad`) the
    aircraft turns at phi_max and is carried outward until its course is tangent to a
    circle about the centre again. Integrating that max-bank arc (an air-mass circle of
    radius V_a^2 / (g tan phi_max) drifting at w) from where the needed bank first reaches
    the limit gives about R_flyable - R; the path follower's lag (it banks only once the
    track has left the circle) adds half as much again on the SITL (`LOITER_BULGE_GAIN`).
    Upwind and across the wind the circle is held: the bulge is all downwind. 0 when R is
    flyable (`flyable_radius_m`)."""
    require_positive("radius_m", radius_m)
    if not (math.isfinite(gain) and gain >= 0.0):
        raise ValueError(f"gain must be finite and >= 0, got {gain!r}")
    short = flyable_radius_m(airspeed_mps, wind_mps, roll_limit_rad) - radius_m
    return gain * max(short, 0.0)


def upwind_loiter_centre_ne(centre_ne: tuple[float, float], wind: WindNE,
                            airspeed_mps: float, roll_limit_rad: float,
                            radius_m: float) -> tuple[float, float]:
    """The centre to command for a loiter whose flown loop should stay nearest the circle
    about `centre_ne`: D / 2 upwind of it, D = `loiter_bulge_m` (`wind` blows to).

    The loop flown about a commanded centre c' is the circle on its upwind side and reaches
    R + D on its downwind side. Its farthest points from `centre_ne` are then s + R upwind
    and R + D - s downwind for a shift s upwind: the larger of the two is least, R + D / 2,
    at s = D / 2. Beyond the envelope no loop fits in the circle at all (the loop's extent
    along the wind does not depend on the radius commanded: 75 m at 5 m/s, 90 m at 7, 97 m
    at 8 on the SITL for R = 15-36 m), so halving the excursion is the most a loiter can do.
    The centre itself when the circle is flyable or there is no wind."""
    speed = math.hypot(wind.north_mps, wind.east_mps)
    if speed <= 0.0:
        return centre_ne
    shift = 0.5 * loiter_bulge_m(airspeed_mps, speed, roll_limit_rad, radius_m)
    return (centre_ne[0] - shift * wind.north_mps / speed,
            centre_ne[1] - shift * wind.east_mps / speed)


@dataclass(frozen=True)
class WindTurnSizing:
    """The radius a behaviour plans with: the configured one, or the flyable radius of the
    measured wind times `margin` when that is larger.

    The margin is a reserve of bank for the path follower: ArduPlane's navigation roll is
    clamped a little inside ROLL_LIMIT_DEG, the follower needs bank to correct a cross-track
    error on a circle, and gusts swing the ground speed about the mean. `material_change` is
    the relative change of radius worth a new plan.
    """

    design_radius_m: float
    roll_limit_rad: float
    margin: float = 1.25
    material_change: float = 0.1

    def __post_init__(self) -> None:
        require_positive("design_radius_m", self.design_radius_m)
        if not 0.0 < self.roll_limit_rad < 0.5 * math.pi:
            raise ValueError(f"roll_limit_rad must lie in (0, pi/2), got {self.roll_limit_rad!r}")
        if not (math.isfinite(self.margin) and self.margin >= 1.0):
            raise ValueError(f"margin must be >= 1, got {self.margin!r}")
        if not (math.isfinite(self.material_change) and self.material_change > 0.0):
            raise ValueError(f"material_change must be > 0, got {self.material_change!r}")

    def radius_m(self, airspeed_mps: float, wind_mps: float) -> float:
        """max(design R, margin (V_a + w)^2 / (g tan(phi_max)))."""
        return max(self.design_radius_m,
                   self.margin * flyable_radius_m(airspeed_mps, wind_mps, self.roll_limit_rad))

    def changed(self, planned_radius_m: float, radius_m: float) -> bool:
        """Is `radius_m` materially different from the radius a plan was made with?"""
        return abs(radius_m - planned_radius_m) > self.material_change * planned_radius_m


class WindTracker:
    """The horizontal wind from the velocity triangle of each telemetry sample
    (`wind_from_velocity_triangle`: w = v_g - V_a e(psi)), low-passed with time constant
    `time_constant_s` (a gust is not the wind a plan must hold through), and the airspeed
    likewise. No sample yet: no estimate."""

    def __init__(self, time_constant_s: float = 3.0) -> None:
        require_positive("time_constant_s", time_constant_s)
        self.time_constant_s = time_constant_s
        self.wind: WindNE | None = None
        self.airspeed_mps: float | None = None
        self._time_s: float | None = None

    def add(self, time_s: float, ground_velocity_ne_mps: tuple[float, float],
            heading_rad: float, airspeed_mps: float) -> None:
        """One sample: time (s), GPS ground velocity (north, east), heading, airspeed. A
        sample not newer than the last one is ignored."""
        require_finite("time_s", time_s)
        if self._time_s is not None and time_s <= self._time_s:
            return
        vn, ve = ground_velocity_ne_mps
        w = wind_from_velocity_triangle(math.hypot(vn, ve), math.atan2(ve, vn), airspeed_mps,
                                        heading_rad)
        if self.wind is None or self.airspeed_mps is None or self._time_s is None:
            self.wind, self.airspeed_mps = w, airspeed_mps
        else:
            a = min(1.0, (time_s - self._time_s) / self.time_constant_s)
            self.wind = WindNE(self.wind.north_mps + a * (w.north_mps - self.wind.north_mps),
                               self.wind.east_mps + a * (w.east_mps - self.wind.east_mps))
            self.airspeed_mps += a * (airspeed_mps - self.airspeed_mps)
        self._time_s = time_s

    @property
    def speed_mps(self) -> float | None:
        """|w| of the estimate, None before the first sample."""
        return None if self.wind is None else math.hypot(self.wind.north_mps,
                                                         self.wind.east_mps)


__all__ = ["LOITER_BULGE_GAIN", "WindTracker", "WindTurnSizing", "circle_bank_rad",
           "envelope_wind_mps", "flyable_radius_m", "ground_speed_on_course_mps",
           "loiter_bulge_m", "upwind_loiter_centre_ne"]
