"""Vector-field following of straight lines and orbits (Beard & McLain, *Small Unmanned
Aircraft*, ch. 10), the waypoint follower the seed's simulator uses (seed A.4.2, ref. [38]).

Both laws turn the aircraft's ground position and course into a commanded *ground* course
and altitude; the course loop of `sitl.autopilot` turns that into roll. Derivations, with
the course tracked perfectly (chi = chi_c) at groundspeed V:

* Line through r with horizontal direction chi_q. Cross-track error
  e = -sin(chi_q) (p_n - r_n) + cos(chi_q) (p_e - r_e) (positive right of the line).
  chi_c = chi_q - chi_inf (2/pi) atan(k e) gives e_dot = V sin(chi_c - chi_q)
  = -V sin(chi_inf (2/pi) atan(k e)), so W = e^2 / 2 has W_dot = -V e sin(...) < 0 for
  e != 0 and 0 < chi_inf <= pi/2: the line is globally attractive.
* Orbit of centre c, radius rho, direction lam (+1 clockwise seen from above). With d the
  distance to c and varphi the bearing from c, chi_c = varphi + lam (pi/2 + atan(k (d - rho)
  / rho)) gives d_dot = V cos(chi_c - varphi) = -V sin(atan(k (d - rho) / rho)), so
  W = (d - rho)^2 / 2 decreases until d = rho.

The orbit also yields the coordinated-turn roll feed-forward atan(V^2 / (g rho)), which the
course loop adds so that its integrator need not carry the whole bank of the orbit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from vision.frames import wrap_pi

GRAVITY_MPS2 = 9.80665


def _finite(name: str, *values: float) -> None:
    for value in values:
        if not math.isfinite(value):
            raise ValueError(f"{name}: expected finite numbers, got {values}")


@dataclass(frozen=True)
class LinePath:
    """Straight line from (origin_n, origin_e, origin_alt) towards (end_n, end_e, end_alt)."""

    origin_north_m: float
    origin_east_m: float
    origin_altitude_m: float
    end_north_m: float
    end_east_m: float
    end_altitude_m: float

    def __post_init__(self) -> None:
        _finite("LinePath", self.origin_north_m, self.origin_east_m, self.origin_altitude_m,
                self.end_north_m, self.end_east_m, self.end_altitude_m)
        if self.length_m < 1e-6:
            raise ValueError("LinePath: origin and end coincide; the direction is undefined")

    @property
    def length_m(self) -> float:
        return math.hypot(self.end_north_m - self.origin_north_m,
                          self.end_east_m - self.origin_east_m)

    @property
    def course_rad(self) -> float:
        """chi_q, the direction of the line."""
        return math.atan2(self.end_east_m - self.origin_east_m,
                          self.end_north_m - self.origin_north_m)


@dataclass(frozen=True)
class OrbitPath:
    """Circle of `radius_m` around (centre_n, centre_e) at `altitude_m`; direction +1 = CW."""

    centre_north_m: float
    centre_east_m: float
    altitude_m: float
    radius_m: float
    direction: int

    def __post_init__(self) -> None:
        _finite("OrbitPath", self.centre_north_m, self.centre_east_m, self.altitude_m,
                self.radius_m)
        if self.radius_m <= 0.0:
            raise ValueError(f"OrbitPath: radius_m must be positive, got {self.radius_m}")
        if self.direction not in (1, -1):
            raise ValueError(f"OrbitPath: direction must be +1 or -1, got {self.direction}")


Path = LinePath | OrbitPath


@dataclass(frozen=True)
class VectorFieldGains:
    """chi_inf in (0, pi/2], k_line in 1/m, k_orbit nondimensional."""

    chi_inf_rad: float
    k_line_per_m: float
    k_orbit: float

    def __post_init__(self) -> None:
        _finite("VectorFieldGains", self.chi_inf_rad, self.k_line_per_m, self.k_orbit)
        if not (0.0 < self.chi_inf_rad <= math.pi / 2):
            raise ValueError(f"chi_inf_rad must lie in (0, pi/2], got {self.chi_inf_rad}")
        if self.k_line_per_m <= 0.0 or self.k_orbit <= 0.0:
            raise ValueError("vector-field gains k_line_per_m and k_orbit must be positive")


@dataclass(frozen=True)
class GuidanceCommand:
    """What a path asks of the outer loops."""

    course_rad: float
    altitude_m: float
    roll_feedforward_rad: float
    cross_track_m: float  # signed distance from the path, positive right of it / outside it


def line_cross_track_m(path: LinePath, north_m: float, east_m: float) -> float:
    """Signed cross-track error e (positive right of the direction of travel)."""
    chi_q = path.course_rad
    return (-math.sin(chi_q) * (north_m - path.origin_north_m)
            + math.cos(chi_q) * (east_m - path.origin_east_m))


def follow_line(path: LinePath, north_m: float, east_m: float, gains: VectorFieldGains
                ) -> GuidanceCommand:
    """Course and altitude commands of the straight-line vector field (B&M eq 10.8).

    The altitude command interpolates linearly between the ends along the track (clamped),
    which is B&M's h_c for a line with a vertical component, written in along-track form.
    """
    _finite("follow_line position", north_m, east_m)
    chi_q = path.course_rad
    error_m = line_cross_track_m(path, north_m, east_m)
    course = chi_q - gains.chi_inf_rad * (2.0 / math.pi) * math.atan(gains.k_line_per_m * error_m)
    along_m = (math.cos(chi_q) * (north_m - path.origin_north_m)
               + math.sin(chi_q) * (east_m - path.origin_east_m))
    fraction = min(max(along_m / path.length_m, 0.0), 1.0)
    altitude = path.origin_altitude_m + fraction * (path.end_altitude_m - path.origin_altitude_m)
    return GuidanceCommand(float(wrap_pi(course)), altitude, 0.0, error_m)


def follow_orbit(path: OrbitPath, north_m: float, east_m: float, groundspeed_mps: float,
                 gains: VectorFieldGains) -> GuidanceCommand:
    """Course and altitude commands of the orbit vector field (B&M eq 10.13) plus feed-forward.

    The roll feed-forward lam atan(V^2 / (g rho)) is the bank of a coordinated turn on the
    circle; it fades out with distance from the circle (weight 1 / (1 + ((d - rho)/rho)^2))
    so that it does not fight the approach from far away.
    """
    _finite("follow_orbit inputs", north_m, east_m, groundspeed_mps)
    dn = north_m - path.centre_north_m
    de = east_m - path.centre_east_m
    distance_m = math.hypot(dn, de)
    varphi = math.atan2(de, dn)
    offset = (distance_m - path.radius_m) / path.radius_m
    course = varphi + path.direction * (math.pi / 2 + math.atan(gains.k_orbit * offset))
    bank = math.atan(groundspeed_mps**2 / (GRAVITY_MPS2 * path.radius_m))
    feedforward = path.direction * bank / (1.0 + offset * offset)
    return GuidanceCommand(float(wrap_pi(course)), path.altitude_m, feedforward,
                           distance_m - path.radius_m)


def follow(path: Path, north_m: float, east_m: float, groundspeed_mps: float,
           gains: VectorFieldGains) -> GuidanceCommand:
    """Dispatch to `follow_line` or `follow_orbit`."""
    if isinstance(path, LinePath):
        return follow_line(path, north_m, east_m, gains)
    return follow_orbit(path, north_m, east_m, groundspeed_mps, gains)
