"""The ground circle a bank limit allows in wind: the bank along a circle is largest downwind
and equals the limit at `flyable_radius_m`; the envelope is its inverse; the wind estimate
recovers a steady wind from the velocity triangle; a circle flown in the SITL at the sized
radius stays inside its bank limit, and one at the still-air radius does not hold."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from guidance.tracking_kinematics import GRAVITY_MPS2, WindNE
from guidance.wind_turns import (
    LOITER_BULGE_GAIN,
    WindTracker,
    WindTurnSizing,
    circle_bank_rad,
    envelope_wind_mps,
    flyable_radius_m,
    ground_speed_on_course_mps,
    loiter_bulge_m,
    upwind_loiter_centre_ne,
)
from sitl.mission import Mission, NavLoiterUnlimited
from sitl.scenario import AircraftConfig, MissionConfig, Scenario, WaypointConfig, WindConfig
from sitl.simulation import Simulation

ROLL_LIMIT = math.radians(40.0)


@pytest.mark.parametrize("airspeed,wind", [(13.0, 0.0), (13.0, 2.7), (13.0, 8.0),
                                           (22.0, 5.0), (18.0, 12.0)])
def test_a_circle_of_the_flyable_radius_needs_the_bank_limit_downwind_and_less_elsewhere(
        airspeed: float, wind: float) -> None:
    radius = flyable_radius_m(airspeed, wind, ROLL_LIMIT)
    assert radius == pytest.approx((airspeed + wind) ** 2 / (GRAVITY_MPS2 * math.tan(ROLL_LIMIT)))
    theta = np.linspace(-math.pi, math.pi, 3601)
    bank = np.array([circle_bank_rad(airspeed, wind, radius, t) for t in theta])
    assert float(bank.max()) == pytest.approx(ROLL_LIMIT, abs=1e-12)
    if wind > 0.0:
        assert abs(float(theta[int(np.argmax(bank))])) < 1e-9  # downwind
    # Any smaller circle exceeds the limit somewhere; any larger one never reaches it.
    assert circle_bank_rad(airspeed, wind, 0.99 * radius, 0.0) > ROLL_LIMIT
    assert max(circle_bank_rad(airspeed, wind, 1.01 * radius, t) for t in theta) < ROLL_LIMIT


def test_in_still_air_the_bank_is_the_same_all_round() -> None:
    bank = {round(circle_bank_rad(13.0, 0.0, 30.0, t), 12) for t in np.linspace(-3, 3, 13)}
    assert bank == {round(math.atan(13.0**2 / (GRAVITY_MPS2 * 30.0)), 12)}


def test_the_envelope_is_the_inverse_of_the_flyable_radius() -> None:
    # The examples' R = 30 m at 13 m/s with 40 deg of bank: about 2.7 m/s of wind.
    assert envelope_wind_mps(30.0, 13.0, ROLL_LIMIT) == pytest.approx(2.71, abs=0.01)
    for w in (0.0, 1.5, 4.0, 8.0):
        assert envelope_wind_mps(flyable_radius_m(13.0, w, ROLL_LIMIT), 13.0,
                                 ROLL_LIMIT) == pytest.approx(w)


def test_the_sizing_keeps_the_design_radius_until_the_wind_needs_more() -> None:
    sizing = WindTurnSizing(30.0, ROLL_LIMIT, margin=1.25)
    assert sizing.radius_m(13.0, 0.0) == 30.0
    assert sizing.radius_m(13.0, 8.0) == pytest.approx(1.25 * 21.0**2
                                                      / (GRAVITY_MPS2 * math.tan(ROLL_LIMIT)))
    assert not sizing.changed(30.0, 32.9)
    assert sizing.changed(30.0, 33.1)
    with pytest.raises(ValueError, match="margin"):
        WindTurnSizing(30.0, ROLL_LIMIT, margin=0.9)
    with pytest.raises(ValueError, match="wind_mps"):
        flyable_radius_m(13.0, -1.0, ROLL_LIMIT)


def test_the_wind_tracker_recovers_a_steady_wind_and_low_passes_a_gust() -> None:
    tracker = WindTracker(time_constant_s=3.0)
    assert tracker.speed_mps is None
    wind = np.array([-4.0, 5.0])
    airspeed = 13.0
    for k in range(60):
        heading = 0.1 * k  # turning: the triangle needs no turn, but must hold through one
        vg = airspeed * np.array([math.cos(heading), math.sin(heading)]) + wind
        tracker.add(0.1 * k, (float(vg[0]), float(vg[1])), heading, airspeed)
    assert tracker.wind is not None
    assert tracker.wind.north_mps == pytest.approx(-4.0, abs=1e-9)
    assert tracker.wind.east_mps == pytest.approx(5.0, abs=1e-9)
    # A 0.1 s gust of 6 m/s moves the estimate by 1/30 of it.
    vg = airspeed * np.array([1.0, 0.0]) + wind + np.array([6.0, 0.0])
    tracker.add(6.0, (float(vg[0]), float(vg[1])), 0.0, airspeed)
    assert tracker.wind.north_mps == pytest.approx(-4.0 + 6.0 / 30.0, abs=1e-9)
    tracker.add(5.95, (0.0, 0.0), 0.0, airspeed)  # older than the last: ignored
    assert tracker.wind.north_mps == pytest.approx(-4.0 + 6.0 / 30.0, abs=1e-9)


def _loiter_sim(radius_m: float, wind_mps: float, centre_ne: tuple[float, float]
                ) -> Simulation:
    """The kinematic SITL (13 m/s, ROLL_LIMIT_DEG 40, 60 m) entered heading north on the
    circle of `radius_m` about the origin, in a steady wind from the west, loitering with
    that radius about `centre_ne`."""
    scenario = Scenario(
        name="loiter", duration_s=200.0, seed=1,
        aircraft=AircraftConfig(airspeed_mps=13.0, altitude_m=60.0, model="kinematic",
                                north_m=0.0, east_m=-radius_m, heading_deg=0.0),
        waypoints=[WaypointConfig(500.0, 0.0, 60.0)], wind=WindConfig(
            speed_mps=wind_mps, from_deg=270.0, gusts="none"),
        mission=MissionConfig("loiter"), parameters={"ROLL_LIMIT_DEG": 40.0})
    sim = Simulation.from_scenario(scenario)
    sim.set_mission(Mission((NavLoiterUnlimited(centre_ne[0], centre_ne[1], 60.0,
                                                radius_m),), "loiter"))
    return sim


def _loiter_in_wind(radius_m: float, wind_mps: float) -> tuple[float, float]:
    """Fly a loiter of `radius_m` in a steady wind in the kinematic SITL (13 m/s,
    ROLL_LIMIT_DEG 40), entered on the circle: over one lap after 3/4 of a lap to settle,
    the largest bank and the largest radial error from the circle (m)."""
    sim = _loiter_sim(radius_m, wind_mps, (0.0, 0.0))
    lap_s = 2.0 * math.pi * radius_m / 13.0 * 1.2
    bank, radial = 0.0, 0.0
    while sim.time_s < 1.75 * lap_s:
        sim.step()
        if sim.time_s > 0.75 * lap_s:
            s = sim.state
            bank = max(bank, abs(float(s.roll_rad[0])))
            radial = max(radial, abs(math.hypot(float(s.north_m[0]), float(s.east_m[0]))
                                     - radius_m))
    return bank, radial


def test_a_circle_flown_at_the_sized_radius_in_wind_stays_inside_the_bank_limit() -> None:
    wind = 8.0
    sized = WindTurnSizing(30.0, ROLL_LIMIT, margin=1.25).radius_m(13.0, wind)
    bank, radial = _loiter_in_wind(sized, wind)
    assert bank < ROLL_LIMIT
    assert radial < 0.1 * sized
    # The still-air design radius in the same wind is not held: the downwind side is blown
    # out beyond the clearance margins the behaviours plan with (10-12 m; 21 m measured).
    _, radial30 = _loiter_in_wind(30.0, wind)
    assert radial30 > 12.0


@given(st.floats(10.0, 40.0), st.floats(0.0, 0.95), st.floats(-math.pi, math.pi),
       st.floats(-math.pi, math.pi))
def test_the_ground_speed_on_a_course_is_the_wind_triangle_s(
        airspeed: float, wind_fraction: float, course: float, wind_to_course: float) -> None:
    # V_a e(psi) + w, with the nose crabbed so that it lies along the course, has the length
    # returned; a tailwind adds, a headwind subtracts, and a crosswind only crabs.
    wind = wind_fraction * airspeed
    speed = ground_speed_on_course_mps(airspeed, wind, wind_to_course)
    wind_to = course + wind_to_course
    eta = math.asin(wind * math.sin(wind_to_course) / airspeed)
    psi = course - eta
    vn = airspeed * math.cos(psi) + wind * math.cos(wind_to)
    ve = airspeed * math.sin(psi) + wind * math.sin(wind_to)
    assert abs(vn * math.sin(course) - ve * math.cos(course)) < 1e-9 * airspeed  # on course
    assert vn * math.cos(course) + ve * math.sin(course) == pytest.approx(speed, abs=1e-9)


def test_the_ground_speed_in_a_head_tail_and_crosswind() -> None:
    assert ground_speed_on_course_mps(22.0, 5.0, 0.0) == pytest.approx(27.0)
    assert ground_speed_on_course_mps(22.0, 5.0, math.pi) == pytest.approx(17.0)
    assert ground_speed_on_course_mps(22.0, 5.0, math.pi / 2) == pytest.approx(
        math.sqrt(22.0**2 - 5.0**2))
    with pytest.raises(ValueError, match="wind_mps"):
        ground_speed_on_course_mps(22.0, 22.0, 0.0)


def test_a_loiter_bulges_downwind_only_once_its_circle_needs_more_than_the_bank_limit() -> None:
    radius = 35.7
    for wind in (0.0, 2.0, 4.0, envelope_wind_mps(radius, 13.0, ROLL_LIMIT)):
        assert loiter_bulge_m(13.0, wind, ROLL_LIMIT, radius) == 0.0
    for wind in (5.0, 7.0, 8.0):
        short = flyable_radius_m(13.0, wind, ROLL_LIMIT) - radius
        assert short > 0.0
        assert loiter_bulge_m(13.0, wind, ROLL_LIMIT, radius) == pytest.approx(
            LOITER_BULGE_GAIN * short)
    assert loiter_bulge_m(13.0, 7.0, ROLL_LIMIT, 60.0) == 0.0  # flyable: 48.6 m


@pytest.mark.parametrize("wind_from_deg", [0.0, 61.0, 155.0, -104.0])
def test_the_upwind_centre_puts_the_loop_nearest_the_circle_it_stands_for(
        wind_from_deg: float) -> None:
    """Shifted s upwind, the loop (the circle upwind, R + D downwind of the commanded
    centre) reaches s + R upwind and R + D - s downwind of the circle's centre: the larger
    is least, R + D / 2, at s = D / 2, against the wind."""
    radius, airspeed = 35.7, 13.0
    wind = WindNE.from_meteorological(7.0, math.radians(wind_from_deg))
    bulge = loiter_bulge_m(airspeed, 7.0, ROLL_LIMIT, radius)
    n, e = upwind_loiter_centre_ne((100.0, -40.0), wind, airspeed, ROLL_LIMIT, radius)
    shift = np.array([n - 100.0, e + 40.0])
    assert float(np.hypot(*shift)) == pytest.approx(0.5 * bulge)
    to = np.array([wind.north_mps, wind.east_mps]) / 7.0
    assert float(shift @ to) == pytest.approx(-0.5 * bulge)  # straight upwind

    def farthest(s: float) -> float:
        return max(s + radius, radius + bulge - s)

    assert farthest(0.5 * bulge) == pytest.approx(radius + 0.5 * bulge)
    assert all(farthest(s) > farthest(0.5 * bulge) for s in np.linspace(0.0, bulge, 11)
               if abs(s - 0.5 * bulge) > 1e-9)
    calm = upwind_loiter_centre_ne((1.0, 2.0), WindNE(0.0, 0.0), airspeed, ROLL_LIMIT, radius)
    assert calm == (1.0, 2.0)


def _farthest_from_circle_m(radius_m: float, wind_mps: float, centre_ne: tuple[float, float]
                            ) -> float:
    """Loiter of `radius_m` about `centre_ne` in the kinematic SITL (13 m/s, ROLL_LIMIT_DEG
    40, wind from the west), entered on the circle about the origin: over 30 s after 20 s to
    settle, how far beyond that circle the aircraft goes."""
    sim = _loiter_sim(radius_m, wind_mps, centre_ne)
    farthest = 0.0
    while sim.time_s < 50.0:
        sim.step()
        if sim.time_s > 20.0:
            s = sim.state
            farthest = max(farthest, math.hypot(float(s.north_m[0]), float(s.east_m[0])))
    return farthest - radius_m


def test_an_orbit_beyond_its_envelope_strays_half_as_far_from_its_circle_centred_upwind(
        ) -> None:
    """city_laser's capped 35.7 m circles in 7 m/s: the loiter about the circle's own centre
    is blown D = 19 m downwind of it (the SITL's L1 loiter, ArduPlane's law); centred D / 2
    upwind its loop strays about D / 2 on either side."""
    radius, wind = 35.7, 7.0
    bulge = loiter_bulge_m(13.0, wind, ROLL_LIMIT, radius)
    plain = _farthest_from_circle_m(radius, wind, (0.0, 0.0))
    assert plain == pytest.approx(bulge, abs=1.5)
    centre = upwind_loiter_centre_ne((0.0, 0.0), WindNE.from_meteorological(
        wind, math.radians(270.0)), 13.0, ROLL_LIMIT, radius)
    shifted = _farthest_from_circle_m(radius, wind, centre)
    assert shifted == pytest.approx(0.5 * bulge, abs=1.5)
    assert shifted < 0.6 * plain
