"""Vector-field path following: Lyapunov decrease, convergence to the line and to the orbit's
radius, feed-forward sign and size, and refusal of degenerate paths."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sitl.path_follower import (
    GRAVITY_MPS2,
    LinePath,
    OrbitPath,
    VectorFieldGains,
    follow_line,
    follow_orbit,
    line_cross_track_m,
)

GAINS = VectorFieldGains(math.radians(60.0), 0.01, 2.0)
coord = st.floats(-2000.0, 2000.0)


def _fly(path: LinePath | OrbitPath, north: float, east: float, speed: float,
         gains: VectorFieldGains, seconds: float, dt: float = 0.01) -> tuple[float, float]:
    """Integrate n' = V cos chi_c, e' = V sin chi_c (the course tracked perfectly)."""
    for _ in range(int(seconds / dt)):
        if isinstance(path, LinePath):
            chi = follow_line(path, north, east, gains).course_rad
        else:
            chi = follow_orbit(path, north, east, speed, gains).course_rad
        north += speed * math.cos(chi) * dt
        east += speed * math.sin(chi) * dt
    return north, east


@settings(max_examples=100, deadline=None)
@given(n=coord, e=coord, chi_q=st.floats(-math.pi, math.pi),
       chi_inf=st.floats(0.05, math.pi / 2), k=st.floats(1e-4, 0.5), v=st.floats(5.0, 40.0))
def test_line_field_decreases_squared_cross_track(n: float, e: float, chi_q: float,
                                                  chi_inf: float, k: float, v: float) -> None:
    path = LinePath(0.0, 0.0, 100.0, 1000.0 * math.cos(chi_q), 1000.0 * math.sin(chi_q), 100.0)
    gains = VectorFieldGains(chi_inf, k, 1.0)
    err = line_cross_track_m(path, n, e)
    chi_c = follow_line(path, n, e, gains).course_rad
    # W = e^2/2, W_dot = e * e_dot with e_dot = V sin(chi_c - chi_q) (module docstring).
    w_dot = err * v * math.sin(chi_c - path.course_rad)
    if abs(err) > 1e-6:
        assert w_dot < 0.0
    assert w_dot == pytest.approx(-v * err * math.sin(chi_inf * 2 / math.pi * math.atan(k * err)),
                                  abs=1e-6 * (1.0 + abs(err) * v))


@settings(max_examples=100, deadline=None)
@given(n=coord, e=coord, radius=st.floats(20.0, 500.0), direction=st.sampled_from([1, -1]),
       k=st.floats(0.1, 10.0), v=st.floats(5.0, 40.0))
def test_orbit_field_decreases_squared_radius_error(n: float, e: float, radius: float,
                                                    direction: int, k: float, v: float) -> None:
    path = OrbitPath(0.0, 0.0, 100.0, radius, direction)
    d = math.hypot(n, e)
    if d < 1e-3:
        return
    out = follow_orbit(path, n, e, v, VectorFieldGains(1.0, 0.01, k))
    varphi = math.atan2(e, n)
    d_dot = v * math.cos(out.course_rad - varphi)
    if abs(d - radius) > 1e-6:
        assert (d - radius) * d_dot < 0.0
    assert out.cross_track_m == pytest.approx(d - radius)


def test_line_is_reached_from_far_off_and_held() -> None:
    path = LinePath(0.0, 0.0, 50.0, 3000.0, 3000.0, 50.0)
    n, e = _fly(path, 0.0, 800.0, 20.0, GAINS, 200.0)
    assert abs(line_cross_track_m(path, n, e)) < 0.5
    # and it travels along the line, not against it
    assert n > 500.0 and e > 500.0


@pytest.mark.parametrize("direction", [1, -1])
@pytest.mark.parametrize("start", [(0.0, 10.0), (0.0, 900.0)])
def test_orbit_limit_cycle_has_the_commanded_radius(direction: int,
                                                    start: tuple[float, float]) -> None:
    path = OrbitPath(100.0, -50.0, 80.0, 120.0, direction)
    n, e = _fly(path, path.centre_north_m + start[0], path.centre_east_m + start[1], 15.0,
                GAINS, 150.0)
    assert math.hypot(n - path.centre_north_m, e - path.centre_east_m) == pytest.approx(120.0,
                                                                                       abs=0.5)
    # Circulation: clockwise (seen from above, north up) means the bearing from the centre
    # grows.
    chi = follow_orbit(path, n, e, 15.0, GAINS).course_rad
    bearing = math.atan2(e - path.centre_east_m, n - path.centre_north_m)
    assert math.sin(chi - bearing) == pytest.approx(direction, abs=0.05)


def test_orbit_feedforward_is_the_coordinated_turn_bank_with_the_turn_sign() -> None:
    for direction in (1, -1):
        path = OrbitPath(0.0, 0.0, 80.0, 60.0, direction)
        out = follow_orbit(path, 60.0, 0.0, 13.0, GAINS)
        assert out.roll_feedforward_rad == pytest.approx(
            direction * math.atan(13.0**2 / (GRAVITY_MPS2 * 60.0)))
        far = follow_orbit(path, 600.0, 0.0, 13.0, GAINS)
        assert abs(far.roll_feedforward_rad) < 0.02 * abs(out.roll_feedforward_rad)


def test_line_altitude_interpolates_along_track_and_clamps() -> None:
    path = LinePath(0.0, 0.0, 100.0, 200.0, 0.0, 140.0)
    assert follow_line(path, 100.0, 30.0, GAINS).altitude_m == pytest.approx(120.0)
    assert follow_line(path, -50.0, 0.0, GAINS).altitude_m == pytest.approx(100.0)
    assert follow_line(path, 400.0, 0.0, GAINS).altitude_m == pytest.approx(140.0)


def test_cross_track_is_positive_right_of_the_line() -> None:
    north_line = LinePath(0.0, 0.0, 0.0, 100.0, 0.0, 0.0)
    assert line_cross_track_m(north_line, 50.0, 10.0) == pytest.approx(10.0)
    # Right of the line, the field steers left (course below the line's).
    assert follow_line(north_line, 50.0, 10.0, GAINS).course_rad < 0.0


def test_degenerate_paths_and_gains_are_refused() -> None:
    with pytest.raises(ValueError, match="coincide"):
        LinePath(1.0, 2.0, 3.0, 1.0, 2.0, 9.0)
    with pytest.raises(ValueError, match="radius"):
        OrbitPath(0.0, 0.0, 10.0, 0.0, 1)
    with pytest.raises(ValueError, match="direction"):
        OrbitPath(0.0, 0.0, 10.0, 5.0, 0)
    with pytest.raises(ValueError, match="finite"):
        LinePath(math.nan, 0.0, 0.0, 1.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="chi_inf"):
        VectorFieldGains(2.0, 0.01, 1.0)
    with pytest.raises(ValueError, match="finite"):
        follow_line(LinePath(0.0, 0.0, 0.0, 1.0, 0.0, 0.0), math.inf, 0.0, GAINS)
