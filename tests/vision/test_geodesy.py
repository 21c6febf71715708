"""Flat-earth NED <-> geodetic conversion: exact inverse, WGS-84 radii, agreement with geodesy."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vision.geodesy import (
    WGS84_ECCENTRICITY_SQ,
    WGS84_SEMI_MAJOR_AXIS_M,
    GeodeticOrigin,
    geodetic_from_ned,
    ned_from_geodetic,
)


@settings(max_examples=100, deadline=None)
@given(
    lat_deg=st.floats(-85.0, 85.0),
    lon_deg=st.floats(-180.0, 180.0),
    north_m=st.floats(-5000.0, 5000.0),
    east_m=st.floats(-5000.0, 5000.0),
    down_m=st.floats(-3000.0, 100.0),
)
def test_ned_from_geodetic_inverts_geodetic_from_ned(
    lat_deg: float, lon_deg: float, north_m: float, east_m: float, down_m: float
) -> None:
    origin = GeodeticOrigin.from_degrees(lat_deg, lon_deg, 1400.0)
    lat, lon, alt = geodetic_from_ned(origin, north_m, east_m, down_m)
    assert -math.pi <= lon < math.pi
    back = ned_from_geodetic(origin, lat, lon, alt)
    assert back == pytest.approx((north_m, east_m, down_m), abs=1e-6)


def test_radii_at_the_equator_are_the_wgs84_closed_forms() -> None:
    origin = GeodeticOrigin(0.0, 0.0, 0.0)
    assert origin.north_radius_m == pytest.approx(
        WGS84_SEMI_MAJOR_AXIS_M * (1.0 - WGS84_ECCENTRICITY_SQ), rel=1e-12
    )
    assert origin.east_radius_m == pytest.approx(WGS84_SEMI_MAJOR_AXIS_M, rel=1e-12)


def test_one_minute_of_latitude_near_45_deg_is_about_a_nautical_mile() -> None:
    origin = GeodeticOrigin.from_degrees(45.0, 0.0)
    lat, _, _ = geodetic_from_ned(origin, 1852.0, 0.0, 0.0)
    # The international nautical mile was chosen as the arc-minute near 45 deg latitude.
    assert math.degrees(lat - origin.lat_rad) * 60.0 == pytest.approx(1.0, rel=2e-3)


def test_short_offsets_agree_with_great_circle_distance() -> None:
    origin = GeodeticOrigin.from_degrees(40.2338, -111.6585)
    lat, lon, _ = geodetic_from_ned(origin, 600.0, 800.0, 0.0)
    # Haversine on the local mean radius sqrt(M N): a different model, so a loose 0.5 %.
    r = math.sqrt(origin.north_radius_m * origin.east_radius_m / math.cos(origin.lat_rad))
    dlat, dlon = lat - origin.lat_rad, lon - origin.lon_rad
    h = math.sin(dlat / 2) ** 2 + math.cos(origin.lat_rad) * math.cos(lat) * math.sin(dlon / 2) ** 2
    assert 2 * r * math.asin(math.sqrt(h)) == pytest.approx(1000.0, rel=5e-3)


def test_points_across_the_antimeridian_stay_close_in_ned() -> None:
    origin = GeodeticOrigin.from_degrees(10.0, 179.9999)
    lat, lon, alt = geodetic_from_ned(origin, 0.0, 50.0, 0.0)
    assert lon < 0.0
    north, east, _ = ned_from_geodetic(origin, lat, lon, alt)
    assert east == pytest.approx(50.0, abs=1e-6) and north == pytest.approx(0.0, abs=1e-9)


def test_bad_origins_and_points_are_refused_by_name() -> None:
    with pytest.raises(ValueError, match="pole"):
        GeodeticOrigin.from_degrees(89.5, 0.0)
    with pytest.raises(ValueError, match="lat_rad"):
        GeodeticOrigin(math.nan, 0.0)
    with pytest.raises(ValueError, match="lon_rad"):
        GeodeticOrigin(0.0, 4.0)
    with pytest.raises(ValueError, match="east_m"):
        geodetic_from_ned(GeodeticOrigin(0.0, 0.0), 0.0, math.inf, 0.0)
    with pytest.raises(ValueError, match="alt_m"):
        ned_from_geodetic(GeodeticOrigin(0.0, 0.0), 0.0, 0.0, math.nan)
