"""Flat-earth conversion between local NED metres and geodetic latitude, longitude, altitude.

The SITL flies in a local NED frame whose origin is the home point; MAVLink carries
positions as WGS-84 latitude/longitude (degE7) and altitude (mm). Over the few kilometres
a small UAV covers, the local tangent plane is accurate to centimetres, so both ends
(`sitl.video_sender` and `gcs.video_receiver`, and the MAVLink vehicle layer) share this
linearisation around the home point rather than a full ECEF round trip.

The scale factors are the WGS-84 meridian radius of curvature
``M = a (1 - e^2) / (1 - e^2 sin^2 lat0)^(3/2)`` for north and the prime-vertical radius
``N = a / sqrt(1 - e^2 sin^2 lat0)`` times ``cos(lat0)`` for east, both evaluated at the
home latitude and raised by the home altitude.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

WGS84_SEMI_MAJOR_AXIS_M = 6_378_137.0
WGS84_FLATTENING = 1.0 / 298.257223563
WGS84_ECCENTRICITY_SQ = WGS84_FLATTENING * (2.0 - WGS84_FLATTENING)

# Beyond this latitude cos(lat0) is so small that an east offset of a metre spans degrees
# of longitude: the linearisation stops being meaningful.
_MAX_ORIGIN_LATITUDE_RAD = math.radians(89.0)


@dataclass(frozen=True)
class GeodeticOrigin:
    """Home point of the local NED frame: WGS-84 latitude and longitude, altitude above MSL."""

    lat_rad: float
    lon_rad: float
    alt_m: float = 0.0

    def __post_init__(self) -> None:
        for name in ("lat_rad", "lon_rad", "alt_m"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"GeodeticOrigin.{name} must be finite, got {getattr(self, name)}")
        if abs(self.lat_rad) > _MAX_ORIGIN_LATITUDE_RAD:
            raise ValueError(
                f"GeodeticOrigin.lat_rad={self.lat_rad} is within 1 deg of a pole, where the "
                "flat-earth approximation breaks down"
            )
        if abs(self.lon_rad) > math.pi:
            raise ValueError(f"GeodeticOrigin.lon_rad={self.lon_rad} is outside [-pi, pi]")

    @classmethod
    def from_degrees(cls, lat_deg: float, lon_deg: float, alt_m: float = 0.0) -> GeodeticOrigin:
        """The origin from degrees (config files and MAVLink speak degrees)."""
        return cls(math.radians(lat_deg), math.radians(lon_deg), alt_m)

    @property
    def north_radius_m(self) -> float:
        """Metres per radian of latitude at the origin (meridian radius plus home altitude)."""
        s = math.sin(self.lat_rad)
        denom = 1.0 - WGS84_ECCENTRICITY_SQ * s * s
        meridian = WGS84_SEMI_MAJOR_AXIS_M * (1.0 - WGS84_ECCENTRICITY_SQ) / denom**1.5
        return float(meridian + self.alt_m)

    @property
    def east_radius_m(self) -> float:
        """Metres per radian of longitude at the origin (prime-vertical radius times cos lat)."""
        s = math.sin(self.lat_rad)
        prime_vertical = WGS84_SEMI_MAJOR_AXIS_M / math.sqrt(1.0 - WGS84_ECCENTRICITY_SQ * s * s)
        return (prime_vertical + self.alt_m) * math.cos(self.lat_rad)


def _wrap_lon(lon_rad: float) -> float:
    return (lon_rad + math.pi) % (2.0 * math.pi) - math.pi


def geodetic_from_ned(
    origin: GeodeticOrigin, north_m: float, east_m: float, down_m: float
) -> tuple[float, float, float]:
    """(lat_rad, lon_rad, alt_m above MSL) of a local NED point, tangent-plane approximation."""
    for name, value in (("north_m", north_m), ("east_m", east_m), ("down_m", down_m)):
        if not math.isfinite(value):
            raise ValueError(f"geodetic_from_ned: {name} must be finite, got {value}")
    lat = origin.lat_rad + north_m / origin.north_radius_m
    lon = _wrap_lon(origin.lon_rad + east_m / origin.east_radius_m)
    return lat, lon, origin.alt_m - down_m


def ned_from_geodetic(
    origin: GeodeticOrigin, lat_rad: float, lon_rad: float, alt_m: float
) -> tuple[float, float, float]:
    """(north_m, east_m, down_m) of a geodetic point: the exact inverse of `geodetic_from_ned`."""
    for name, value in (("lat_rad", lat_rad), ("lon_rad", lon_rad), ("alt_m", alt_m)):
        if not math.isfinite(value):
            raise ValueError(f"ned_from_geodetic: {name} must be finite, got {value}")
    north = (lat_rad - origin.lat_rad) * origin.north_radius_m
    # Wrapping the difference keeps points just across the antimeridian a few metres away.
    east = _wrap_lon(lon_rad - origin.lon_rad) * origin.east_radius_m
    return north, east, origin.alt_m - alt_m
