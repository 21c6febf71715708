"""Variable-altitude decision layer (seed Algorithm 2) and pitch law (eq 3.24-3.27)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from guidance.decision_2d import DecisionMode, ScanLine, scan_line_from_samples
from guidance.decision_3d import (
    GRAVITY_MPS2,
    Decision3DConfig,
    PitchGains,
    course_hold_roll_rad,
    decide_3d,
    descent_distance_m,
    floor_flight_path_rad,
    gap_cost,
    pitch_rate_radps,
    pitch_setpoint_rad,
)
from guidance.two_obstacles import TwoObstacleGains
from vision.camera import CameraSpec
from vision.geometry import bearing_elevation_from_pixels
from vision.scan import sample_scan_line

V = 13.0
GAINS = PitchGains(k3_per_s=0.8, max_climb_rad=math.radians(60.0), max_dive_rad=math.radians(60.0))
BEARINGS = np.linspace(-0.5, 0.5, 201)
CONFIG = Decision3DConfig()
LAW = TwoObstacleGains()


def _eta_theta(x: np.ndarray, target: tuple[float, float]) -> float:
    return float(math.atan2(target[1] - x[1], target[0] - x[0]) - x[2])


def _rhs(x: np.ndarray, target: tuple[float, float]) -> np.ndarray:
    """Vertical plane (along-track, height, pitch), alpha ~ 0, pitch rate from eq 3.26."""
    rho = math.hypot(target[0] - x[0], target[1] - x[1])
    theta_dot = pitch_rate_radps(rho, _eta_theta(x, target), V, GAINS)
    return np.array([V * math.cos(x[2]), V * math.sin(x[2]), theta_dot])


@pytest.mark.parametrize("height_m", [-12.0, 8.0, 20.0])
def test_eta_theta_converges_with_w_dot_minus_k3_eta_squared(height_m: float) -> None:
    target = (120.0, height_m)
    x = np.array([0.0, 0.0, 0.0])
    dt, h = 0.01, 1e-6
    etas = [_eta_theta(x, target)]
    for step in range(int(5.0 / dt)):
        if step % 50 == 0:
            xdot = _rhs(x, target)
            w_plus = 0.5 * _eta_theta(x + h * xdot, target) ** 2
            w_minus = 0.5 * _eta_theta(x - h * xdot, target) ** 2
            expected = -GAINS.k3_per_s * _eta_theta(x, target) ** 2
            assert (w_plus - w_minus) / (2 * h) == pytest.approx(expected, rel=1e-5, abs=1e-12)
        k1 = _rhs(x, target)
        k2 = _rhs(x + 0.5 * dt * k1, target)
        k3 = _rhs(x + 0.5 * dt * k2, target)
        k4 = _rhs(x + dt * k3, target)
        x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        etas.append(_eta_theta(x, target))
    w = 0.5 * np.array(etas) ** 2
    assert np.all(np.diff(w) <= 0.0)
    # W = W0 exp(-2 k3 t)
    assert w[-1] == pytest.approx(w[0] * math.exp(-2 * GAINS.k3_per_s * 5.0), rel=1e-3)


def test_pitch_setpoint_is_clipped_to_limits() -> None:
    gains = PitchGains()
    up = pitch_setpoint_rad(0.2, 5.0, 1.0, V, 1.0, gains)
    down = pitch_setpoint_rad(-0.1, 5.0, -1.0, V, 1.0, gains)
    assert up == gains.max_climb_rad
    assert down == -gains.max_dive_rad


@settings(max_examples=100, deadline=None)
@given(
    pitch=st.floats(-1.0, 1.0),
    rho=st.floats(0.0, 1e4),
    eta=st.floats(-math.pi, math.pi),
    dt=st.floats(1e-3, 1.0),
)
def test_pitch_setpoint_always_finite_and_within_limits(
    pitch: float, rho: float, eta: float, dt: float
) -> None:
    gains = PitchGains()
    cmd = pitch_setpoint_rad(pitch, rho, eta, V, dt, gains)
    assert math.isfinite(cmd)
    assert -gains.max_dive_rad <= cmd <= gains.max_climb_rad


def _line(elevation_deg: float, blocked: list[tuple[float, float]], depth_m: float) -> ScanLine:
    """A scan line with depth_m over the bearing intervals in `blocked`, open elsewhere."""
    depths = np.full(BEARINGS.shape, np.inf)
    for lo, hi in blocked:
        depths[np.logical_and(lo <= BEARINGS, hi >= BEARINGS)] = depth_m
    return ScanLine(BEARINGS, depths, math.radians(elevation_deg))


def test_clear_path_stays_on_mission() -> None:
    lines = [_line(0.0, [(0.3, 0.5)], 30.0), _line(5.0, [], 30.0)]
    decision = decide_3d(lines, 0.0, 0.0, V, 0.1, CONFIG, LAW)
    assert decision.mode is DecisionMode.MISSION
    assert decision.setpoint is None


def test_wall_at_own_altitude_with_open_line_above_climbs_over() -> None:
    lines = [_line(0.0, [(-0.5, 0.5)], 30.0), _line(6.0, [], 30.0), _line(12.0, [], 30.0)]
    decision = decide_3d(lines, 0.0, 0.0, V, 0.1, CONFIG, LAW)
    assert decision.mode is DecisionMode.GAP
    assert decision.line_elevation_rad == pytest.approx(math.radians(6.0))
    assert decision.setpoint is not None
    assert decision.setpoint.pitch_rad > 0.0
    assert decision.setpoint.roll_rad == 0.0


def test_cost_prefers_small_climb_over_large_turn() -> None:
    # level: only a gap far right (~0.33 rad); 4 deg up: a gap dead ahead
    level = _line(0.0, [(-0.5, 0.15), (0.48, 0.5)], 30.0)
    above = _line(4.0, [(-0.5, -0.2), (0.2, 0.5)], 30.0)
    level_only = decide_3d([level], 0.0, 0.0, V, 0.1, CONFIG, LAW)
    assert level_only.mode is DecisionMode.GAP  # the turn was available
    assert level_only.cost is not None and level_only.cost > 0.25
    decision = decide_3d([level, above], 0.0, 0.0, V, 0.1, CONFIG, LAW)
    assert decision.line_elevation_rad == pytest.approx(math.radians(4.0))
    assert decision.cost == pytest.approx(gap_cost(math.radians(4.0), 0.0), abs=0.01)


def test_cost_prefers_small_turn_over_large_climb() -> None:
    level = _line(0.0, [(-0.5, -0.05), (0.25, 0.5)], 30.0)  # gap near +0.1 rad
    above = _line(14.0, [], 30.0)
    decision = decide_3d([level, above], 0.0, 0.0, V, 0.1, CONFIG, LAW)
    assert decision.line_elevation_rad == 0.0
    assert decision.gap is not None
    assert 0.0 < decision.gap.midpoint_bearing_rad < 0.2
    assert decision.setpoint is not None
    assert decision.setpoint.roll_rad > 0.0  # turn right into the gap


def test_no_feasible_gap_returns_max_roll_and_max_climb() -> None:
    # open only above the climb limit
    lines = [_line(0.0, [(-0.5, 0.5)], 25.0), _line(25.0, [], 25.0)]
    decision = decide_3d(lines, 0.0, 0.05, V, 0.1, CONFIG, LAW)
    assert decision.mode is DecisionMode.NO_GAP
    assert decision.setpoint is not None
    assert decision.setpoint.pitch_rad == CONFIG.pitch.max_climb_rad
    assert abs(decision.setpoint.roll_rad) == CONFIG.plane.roll_limit_rad


def test_low_wall_in_the_depth_map_is_climbed_unless_the_climb_limit_forces_a_detour() -> None:
    spec = CameraSpec(640, 480, math.radians(60.0))
    vv, uu = np.mgrid[0 : spec.height_px, 0 : spec.width_px]
    pixels = np.column_stack([uu.ravel(), vv.ravel()]).astype(float)
    bearing, elevation = (a.reshape(vv.shape) for a in bearing_elevation_from_pixels(
        spec, pixels, 0.0, 0.0))
    # 40 m away, 0.2 rad either side of the axis, its top 3 deg above the horizon
    depth = np.where((np.abs(bearing) < 0.2) & (elevation < math.radians(3.0)), 40.0, np.inf)
    lines = [
        scan_line_from_samples(sample_scan_line(depth, spec, 0.0, 0.0, math.radians(e)))
        for e in (-5.0, 0.0, 5.0, 10.0)
    ]
    climb = decide_3d(lines, 0.0, 0.0, V, 0.1, CONFIG, LAW)
    assert climb.mode is DecisionMode.GAP and climb.setpoint is not None
    assert climb.line_elevation_rad == pytest.approx(math.radians(5.0))
    assert climb.cost == pytest.approx(2 * math.radians(5.0))
    assert climb.setpoint.pitch_rad > 0.0
    limited = Decision3DConfig(pitch=PitchGains(max_climb_rad=math.radians(4.0)))
    detour = decide_3d(lines, 0.0, 0.0, V, 0.1, limited, LAW)
    assert detour.mode is DecisionMode.GAP and detour.gap is not None
    assert detour.line_elevation_rad == 0.0
    assert abs(detour.gap.midpoint_bearing_rad) > 0.2  # round the wall's side


def test_bad_pitch_gains_and_empty_input_are_refused() -> None:
    with pytest.raises(ValueError, match="k3_per_s"):
        PitchGains(k3_per_s=0.0)
    with pytest.raises(ValueError, match="max_climb_rad"):
        PitchGains(max_climb_rad=2.0)
    with pytest.raises(ValueError, match="scan line"):
        decide_3d([], 0.0, 0.0, V, 0.1, CONFIG, LAW)


@settings(max_examples=60, deadline=None)
@given(
    walls=st.lists(
        st.lists(
            st.tuples(st.floats(-0.5, 0.5), st.floats(0.0, 0.4), st.floats(2.0, 80.0)),
            max_size=4,
        ),
        min_size=1,
        max_size=4,
    ),
    pitch=st.floats(-0.3, 0.3),
)
def test_setpoints_always_finite_and_within_limits(
    walls: list[list[tuple[float, float, float]]], pitch: float
) -> None:
    lines = []
    for j, line_walls in enumerate(walls):
        depths = np.full(BEARINGS.shape, np.inf)
        for start, width, depth in line_walls:
            mask = np.logical_and(start <= BEARINGS, start + width >= BEARINGS)
            depths[mask] = np.minimum(depths[mask], depth)
        lines.append(ScanLine(BEARINGS, depths, math.radians(4.0 * j)))
    decision = decide_3d(lines, 0.0, pitch, V, 0.1, CONFIG, LAW)
    if decision.setpoint is None:
        assert decision.mode is DecisionMode.MISSION
        return
    sp = decision.setpoint
    assert math.isfinite(sp.roll_rad) and math.isfinite(sp.pitch_rad)
    assert abs(sp.roll_rad) <= CONFIG.plane.roll_limit_rad
    assert -CONFIG.pitch.max_dive_rad <= sp.pitch_rad <= CONFIG.pitch.max_climb_rad


@settings(max_examples=40, deadline=None)
@given(st.floats(18.0, 80.0), st.floats(15.0, 30.0), st.floats(0.5, 4.0), st.floats(0.0, 2.0))
def test_the_floor_descent_never_trips_a_look_ahead_floor(altitude_m: float, airspeed_mps: float,
                                                         lookahead_s: float, lag_s: float) -> None:
    # h_dot = -(h - f) / T with T >= L keeps h + L h_dot >= f all the way down (theorem in
    # floor_flight_path_rad), and the aircraft still closes on a target above the floor.
    floor_m, dt = 15.0, 0.01
    h, t_s = altitude_m, 0.0
    while t_s < 30.0:
        gamma = floor_flight_path_rad(h, floor_m, lookahead_s + lag_s, airspeed_mps)
        climb = airspeed_mps * math.sin(gamma)
        assert h + lookahead_s * climb >= floor_m - 1e-9
        h += climb * dt
        t_s += dt
    assert floor_m <= h < floor_m + 0.1 * (altitude_m - floor_m) + 0.5
    assert floor_flight_path_rad(floor_m - 3.0, floor_m, 2.0, 22.0) == 0.0


def _floor_descent_flown_m(altitude_m: float, target_m: float, floor_m: float, tau_s: float,
                          airspeed_mps: float, dive_rad: float, ground_mps: float) -> float:
    """The ground distance flown down to `target_m` by Euler integration of the floor law's
    descent: the sink from the airspeed, the distance from the ground speed."""
    h, x, dt = altitude_m, 0.0, 0.002
    while h > target_m:
        gamma = max(-dive_rad, floor_flight_path_rad(h, floor_m, tau_s, airspeed_mps))
        h += airspeed_mps * math.sin(gamma) * dt
        x += ground_mps * dt
    return x


@settings(max_examples=40, deadline=None)
@given(st.floats(20.0, 80.0), st.floats(0.05, 0.95), st.floats(15.0, 30.0),
       st.floats(math.radians(5.0), math.radians(20.0)))
def test_descent_distance_is_the_distance_the_floor_descent_flies(
        altitude_m: float, fraction: float, airspeed_mps: float, dive_rad: float) -> None:
    floor_m, tau = 15.0, 3.0
    target_m = floor_m + 0.2 + fraction * (altitude_m - floor_m - 0.2)
    x = _floor_descent_flown_m(altitude_m, target_m, floor_m, tau, airspeed_mps, dive_rad,
                               airspeed_mps)
    assert descent_distance_m(altitude_m, target_m, floor_m, tau, airspeed_mps,
                              dive_rad) == pytest.approx(x, rel=1e-2, abs=0.2)
    assert descent_distance_m(altitude_m, altitude_m + 1.0, floor_m, tau, airspeed_mps,
                              dive_rad) == 0.0
    assert descent_distance_m(altitude_m, floor_m, floor_m, tau, airspeed_mps,
                              dive_rad) == math.inf


@settings(max_examples=40, deadline=None)
@given(st.floats(20.0, 80.0), st.floats(0.05, 0.95), st.floats(15.0, 30.0),
       st.floats(-8.0, 8.0))
def test_descent_distance_in_a_wind_is_the_ground_distance_the_floor_descent_flies(
        altitude_m: float, fraction: float, airspeed_mps: float, tailwind_mps: float) -> None:
    # The sink follows the airspeed, the distance to the deck the ground speed: a tailwind
    # stretches the descent over the ground by (V + w) / V (underpass sweep run 097: 7.5 m/s
    # of tailwind at 20.4 m/s, the dive begun 37 % too late for the model in still air).
    floor_m, tau, dive_rad = 15.0, 4.0, math.radians(14.0)
    ground_mps = airspeed_mps + tailwind_mps
    target_m = floor_m + 0.2 + fraction * (altitude_m - floor_m - 0.2)
    x = _floor_descent_flown_m(altitude_m, target_m, floor_m, tau, airspeed_mps, dive_rad,
                               ground_mps)
    flown = descent_distance_m(altitude_m, target_m, floor_m, tau, airspeed_mps, dive_rad,
                               ground_speed_mps=ground_mps)
    assert flown == pytest.approx(x, rel=1e-2, abs=0.2)
    still = descent_distance_m(altitude_m, target_m, floor_m, tau, airspeed_mps, dive_rad)
    assert flown == pytest.approx(still * ground_mps / airspeed_mps, rel=1e-9)


@settings(max_examples=40, deadline=None)
@given(st.floats(-3.0, 3.0), st.floats(15.0, 30.0), st.floats(0.2, 1.0))
def test_course_hold_roll_decays_the_course_error_as_exp_minus_k_t(
        error_rad: float, airspeed_mps: float, gain_per_s: float) -> None:
    # chi_dot = g tan(phi) / V with phi = atan(V k e / g): e_dot = -k e, unclamped; clamped at
    # the limit the course turns toward the command at g tan(limit) / V.
    limit, dt = math.radians(15.0), 0.001
    course, t_s = 0.0, 0.0
    clamped_rate = GRAVITY_MPS2 * math.tan(limit) / airspeed_mps
    while t_s < 10.0:
        roll = course_hold_roll_rad(course, error_rad, airspeed_mps, gain_per_s, limit)
        assert abs(roll) <= limit
        remaining = error_rad - course
        if abs(roll) < limit - 1e-9:
            assert roll == pytest.approx(math.atan(airspeed_mps * gain_per_s * remaining
                                                   / GRAVITY_MPS2))
        else:
            assert math.copysign(1.0, roll) == math.copysign(1.0, remaining)
        course += GRAVITY_MPS2 * math.tan(roll) / airspeed_mps * dt
        t_s += dt
    # Past the clamped phase (at most |e| / rate), the error decays at exp(-k t).
    clamped_s = abs(error_rad) / clamped_rate
    bound = abs(error_rad) * math.exp(-gain_per_s * max(10.0 - clamped_s, 0.0)) + 1e-3
    assert abs(error_rad - course) <= bound
    # The shorter way round: a command 350 deg to the left is 10 deg to the right.
    assert course_hold_roll_rad(0.0, math.radians(-350.0), 22.0, 0.5, limit) > 0.0
