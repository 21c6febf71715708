"""Single-obstacle law (seed 3.2, Thm 3.2.1) and its take-command supervisor."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from guidance.messages import AttitudeSetpoint, EdgeEstimate, PassSide
from guidance.single_obstacle import (
    GRAVITY_MPS2,
    AvoidanceMode,
    ObstacleSighting,
    SingleObstacleGains,
    SingleObstacleSupervisor,
    SupervisorConfig,
    SupervisorInput,
    SupervisorState,
    edge_rates,
    limit_cycle_radius_m,
    single_obstacle_roll,
    single_obstacle_roll_in_wind,
)

V = 13.0


def _rk4_step(f: Callable[[np.ndarray], np.ndarray], x: np.ndarray,
              dt_s: float) -> np.ndarray:
    """One classical Runge-Kutta step of x_dot = f(x)."""
    k1 = f(x)
    k2 = f(x + 0.5 * dt_s * k1)
    k3 = f(x + 0.5 * dt_s * k2)
    k4 = f(x + dt_s * k3)
    return x + dt_s / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def _edge(state: np.ndarray, radius_m: float, side: PassSide) -> EdgeEstimate:
    """Tangent point of a cylinder at the origin seen from (n, e, psi)."""
    n, e, psi = state
    rho = math.hypot(n, e)
    eta = math.atan2(-e, -n) - psi
    eta = (eta + math.pi) % (2 * math.pi) - math.pi
    half = math.asin(min(radius_m / rho, 1.0))
    return EdgeEstimate(math.sqrt(max(rho**2 - radius_m**2, 0.0)), eta - side.sign * half)


def _simulate(
    start: tuple[float, float, float],
    radius_m: float,
    gains: SingleObstacleGains,
    side: PassSide,
    t_end_s: float,
    dt_s: float = 0.02,
) -> tuple[np.ndarray, list[EdgeEstimate], list[float]]:
    """RK4 on the kinematics 3.1-3.3 with the law of 3.11 closed around the true edge."""

    def f(x: np.ndarray) -> np.ndarray:
        roll = single_obstacle_roll(_edge(x, radius_m, side), V, side, gains)
        return np.array([V * math.cos(x[2]), V * math.sin(x[2]), GRAVITY_MPS2 / V * math.tan(roll)])

    x = np.array(start, dtype=float)
    states, edges, rolls = [x.copy()], [_edge(x, radius_m, side)], []
    for _ in range(int(t_end_s / dt_s)):
        rolls.append(single_obstacle_roll(_edge(x, radius_m, side), V, side, gains))
        x = _rk4_step(f, x, dt_s)
        states.append(x.copy())
        edges.append(_edge(x, radius_m, side))
    return np.array(states), edges, rolls


WIDE = SingleObstacleGains(
    k_per_s=0.8,
    edge_bearing_rad=math.radians(30.0),
    half_fov_rad=math.radians(40.0),
    roll_limit_rad=math.radians(70.0),
)


@pytest.mark.parametrize("side", [PassSide.LEFT, PassSide.RIGHT])
def test_limit_cycle_radius_matches_theorem(side: PassSide) -> None:
    radius = 25.0
    states, edges, _ = _simulate((-80.0, 3.0, 0.0), radius, WIDE, side, t_end_s=90.0)
    tail = np.hypot(states[-1500:, 0], states[-1500:, 1])
    expected = limit_cycle_radius_m(radius, WIDE.edge_bearing_rad)
    assert expected == pytest.approx(radius / math.cos(WIDE.edge_bearing_rad))
    assert np.max(np.abs(tail / expected - 1.0)) < 0.05
    assert edges[-1].range_m == pytest.approx(radius * math.tan(WIDE.edge_bearing_rad), rel=0.05)
    # the orbit goes round the obstacle on the side the law was told to pass
    assert math.copysign(1.0, states[-1, 2] - states[0, 2]) == side.sign


def test_lyapunov_decreases_at_rate_minus_2k_w() -> None:
    _, edges, rolls = _simulate((-90.0, 6.0, 0.1), 20.0, WIDE, PassSide.LEFT, 20.0)
    w = np.array([0.5 * (e.bearing_rad - WIDE.edge_bearing_rad) ** 2 for e in edges])
    unsaturated = np.abs(np.array(rolls)) < WIDE.roll_limit_rad - 1e-9
    assert unsaturated.mean() > 0.9
    dw = np.diff(w)
    assert np.all(dw[unsaturated] <= 1e-12)
    # W_dot = -k (eta_hat - eta_d)^2 = -2 k W: W decays like exp(-2 k t) when unsaturated
    t_half = np.argmax(w < 0.5 * w[0]) * 0.02
    assert t_half == pytest.approx(math.log(2.0) / (2 * WIDE.k_per_s), rel=0.05)


def test_edge_rates_match_finite_differences_of_geometry() -> None:
    radius, roll = 15.0, 0.3
    x = np.array([-60.0, 8.0, 0.2])
    h = 1e-6
    xdot = np.array([V * math.cos(x[2]), V * math.sin(x[2]), GRAVITY_MPS2 / V * math.tan(roll)])
    e0 = _edge(x - h * xdot, radius, PassSide.LEFT)
    e1 = _edge(x + h * xdot, radius, PassSide.LEFT)
    rho_dot, eta_dot = edge_rates(_edge(x, radius, PassSide.LEFT), radius, V, roll)
    assert rho_dot == pytest.approx((e1.range_m - e0.range_m) / (2 * h), rel=1e-5)
    assert eta_dot == pytest.approx((e1.bearing_rad - e0.bearing_rad) / (2 * h), rel=1e-5)


def test_roll_saturates_at_limit_and_never_nan_at_zero_range() -> None:
    gains = SingleObstacleGains()
    for bearing in (-math.pi / 2, -0.3, 0.0, 0.3, math.pi / 2):
        roll = single_obstacle_roll(EdgeEstimate(0.0, bearing), V, PassSide.LEFT, gains)
        assert math.isfinite(roll)
        assert abs(roll) <= gains.roll_limit_rad
    far_left = single_obstacle_roll(EdgeEstimate(5.0, -1.5), V, PassSide.LEFT, gains)
    assert far_left == -gains.roll_limit_rad


@settings(max_examples=100, deadline=None)
@given(
    rho=st.floats(0.0, 1e5),
    eta=st.floats(-math.pi, math.pi),
    airspeed=st.floats(0.5, 60.0),
    side=st.sampled_from(list(PassSide)),
)
def test_roll_always_finite_and_within_limit(
    rho: float, eta: float, airspeed: float, side: PassSide
) -> None:
    gains = SingleObstacleGains()
    roll = single_obstacle_roll(EdgeEstimate(rho, eta), airspeed, side, gains)
    assert math.isfinite(roll)
    assert abs(roll) <= gains.roll_limit_rad


def test_law_is_mirror_symmetric_between_sides() -> None:
    gains = SingleObstacleGains()
    left = single_obstacle_roll(EdgeEstimate(40.0, 0.1), V, PassSide.LEFT, gains)
    right = single_obstacle_roll(EdgeEstimate(40.0, -0.1), V, PassSide.RIGHT, gains)
    assert left == pytest.approx(-right)


@pytest.mark.parametrize(
    ("kwargs", "word"),
    [
        ({"edge_bearing_rad": math.radians(35.0), "half_fov_rad": math.radians(30.0)}, "eta_d"),
        ({"k_per_s": 0.0}, "k_per_s"),
        ({"roll_limit_rad": 2.0}, "roll_limit_rad"),
        ({"k_per_s": math.nan}, "k_per_s"),
    ],
)
def test_bad_gains_are_refused_with_message(kwargs: dict[str, float], word: str) -> None:
    with pytest.raises(ValueError, match=word):
        SingleObstacleGains(**kwargs)


def test_bad_inputs_raise_value_error() -> None:
    with pytest.raises(ValueError, match="range_m"):
        EdgeEstimate(math.nan, 0.0)
    with pytest.raises(ValueError, match="roll_rad"):
        AttitudeSetpoint(math.inf, 0.0)
    with pytest.raises(ValueError, match="airspeed_mps"):
        single_obstacle_roll(EdgeEstimate(10.0, 0.0), -1.0, PassSide.LEFT, SingleObstacleGains())


# --- supervisor -------------------------------------------------------------------------

FOV = math.radians(30.0)


def _sighting(x: np.ndarray, centre: tuple[float, float], radius: float) -> ObstacleSighting | None:
    """What an ideal forward camera with half FOV `FOV` reports of the cylinder."""
    dn, de = centre[0] - x[0], centre[1] - x[1]
    rho = math.hypot(dn, de)
    eta = (math.atan2(de, dn) - x[2] + math.pi) % (2 * math.pi) - math.pi
    half = math.asin(min(radius / rho, 1.0))
    lo, hi = eta - half, eta + half
    if hi < -FOV or lo > FOV:
        return None
    return ObstacleSighting(
        math.sqrt(max(rho**2 - radius**2, 1e-6)),
        max(lo, -FOV),
        min(hi, FOV),
        left_clipped=lo < -FOV,
        right_clipped=hi > FOV,
    )


def _fly_mission(
    centre: tuple[float, float],
    radius: float,
    drop_every: int = 0,
    t_end_s: float = 40.0,
) -> tuple[np.ndarray, list[AvoidanceMode], float, list[str]]:
    """Fly north along e = 0 with a crude course-hold tracker, supervisor in the loop."""
    config = SupervisorConfig(
        gains=SingleObstacleGains(half_fov_rad=FOV, edge_bearing_rad=math.radians(22.0))
    )
    sup = SingleObstacleSupervisor(config)
    state = SupervisorState()
    x = np.array([0.0, 0.0, 0.0])
    dt = 0.05
    modes: list[AvoidanceMode] = []
    reasons: list[str] = []
    traj = [x.copy()]
    min_gap = math.inf
    for i in range(int(t_end_s / dt)):
        course = -math.atan2(0.005 * x[1], 1.0)  # back to e = 0, heading north
        sighting = _sighting(x, centre, radius)
        if drop_every and i % drop_every != 0:
            sighting = None
        inp = SupervisorInput(i * dt, x[0], x[1], x[2], V, course, sighting)
        state, out = sup.step(state, inp)
        modes.append(out.mode)
        reasons.append(out.reason)
        if out.setpoint is None:
            err = (course - x[2] + math.pi) % (2 * math.pi) - math.pi
            roll = max(-0.6, min(0.6, 1.5 * err))
        else:
            roll = out.setpoint.roll_rad
            assert math.isfinite(roll) and abs(roll) <= config.gains.roll_limit_rad + 1e-12
        x = x + dt * np.array(
            [V * math.cos(x[2]), V * math.sin(x[2]), GRAVITY_MPS2 / V * math.tan(roll)]
        )
        traj.append(x.copy())
        min_gap = min(min_gap, math.hypot(x[0] - centre[0], x[1] - centre[1]) - radius)
    return np.array(traj), modes, min_gap, reasons


@pytest.mark.parametrize("offset_e", [-4.0, 0.0, 4.0])
def test_supervisor_takes_command_avoids_and_hands_back(offset_e: float) -> None:
    centre, radius = (150.0, offset_e), 12.0
    traj, modes, min_gap, reasons = _fly_mission(centre, radius)
    first = modes.index(AvoidanceMode.AVOIDING)
    assert 150.0 - traj[first, 0] <= 70.0 + radius + 1.0  # engaged within ~70 m
    assert min_gap > 0.0
    assert modes[-1] is AvoidanceMode.MISSION
    handback = next(i for i in range(first, len(modes)) if modes[i] is AvoidanceMode.MISSION)
    assert reasons[handback] == "passed the obstacle"
    assert traj[handback, 0] > centre[0]
    # the law held the inflated edge: clearance near the safety margin, not R(1/cos - 1)
    assert min_gap > 0.8 * SupervisorConfig().safety_margin_m
    assert traj[-1, 0] > centre[0] + radius
    # the side chosen is the one needing the smaller deviation from the mission course
    side_east = traj[np.argmin(np.abs(traj[:, 0] - centre[0])), 1] - centre[1]
    if offset_e > 0:
        assert side_east < 0
    elif offset_e < 0:
        assert side_east > 0


def test_supervisor_leaves_clear_path_to_mission() -> None:
    _, modes, _, _ = _fly_mission((150.0, 60.0), 10.0)
    assert set(modes) == {AvoidanceMode.MISSION}


def test_flickering_detection_coasts_on_remembered_obstacle() -> None:
    _, modes, min_gap, _ = _fly_mission((150.0, 2.0), 12.0, drop_every=3)
    assert AvoidanceMode.COASTING in modes
    assert min_gap > 0.0
    assert modes[-1] is AvoidanceMode.MISSION


def test_obstacle_filling_view_turns_away_and_climbs() -> None:
    config = SupervisorConfig(gains=SingleObstacleGains(half_fov_rad=FOV))
    sup = SingleObstacleSupervisor(config)
    huge = ObstacleSighting(20.0, -FOV, FOV, left_clipped=True, right_clipped=True)
    state, out = sup.step(SupervisorState(), SupervisorInput(0.0, 0.0, 0.0, 0.0, V, 0.0, huge))
    assert out.mode is AvoidanceMode.FILLS_VIEW
    assert out.setpoint is not None
    assert abs(out.setpoint.roll_rad) == config.gains.roll_limit_rad
    assert out.setpoint.pitch_rad == config.climb_pitch_rad
    assert state.side is not None


def test_lost_obstacle_is_handed_back_after_coast_timeout() -> None:
    config = SupervisorConfig()
    sup = SingleObstacleSupervisor(config)
    seen = ObstacleSighting(40.0, -0.1, 0.1)
    state, out = sup.step(SupervisorState(), SupervisorInput(0.0, 0.0, 0.0, 0.0, V, 0.0, seen))
    assert out.mode is AvoidanceMode.AVOIDING
    state, out = sup.step(state, SupervisorInput(1.0, 13.0, 0.0, 0.0, V, 0.0, None))
    assert out.mode is AvoidanceMode.COASTING
    _, out = sup.step(state, SupervisorInput(config.coast_timeout_s + 0.5, 20.0, 0.0, 0.0, V, 0.0))
    assert out.mode is AvoidanceMode.MISSION
    assert "lost" in out.reason


sightings = st.one_of(
    st.none(),
    st.builds(
        lambda rng, lo, width, lc, rc: ObstacleSighting(rng, lo, min(lo + width, 1.5), lc, rc),
        st.floats(0.01, 500.0),
        st.floats(-1.5, 1.4),
        st.floats(0.0, 1.5),
        st.booleans(),
        st.booleans(),
    ),
)


@settings(max_examples=100, deadline=None)
@given(
    steps=st.lists(
        st.tuples(
            sightings,
            st.floats(-200.0, 200.0),
            st.floats(-200.0, 200.0),
            st.floats(-math.pi, math.pi),
            st.floats(-math.pi, math.pi),
        ),
        min_size=1,
        max_size=30,
    )
)
def test_supervisor_output_always_finite_and_within_limits(
    steps: list[tuple[ObstacleSighting | None, float, float, float, float]],
) -> None:
    config = SupervisorConfig()
    sup = SingleObstacleSupervisor(config)
    state = SupervisorState()
    for i, (sighting, n, e, yaw, course) in enumerate(steps):
        state, out = sup.step(state, SupervisorInput(0.1 * i, n, e, yaw, V, course, sighting))
        if out.setpoint is None:
            assert out.mode is AvoidanceMode.MISSION
            continue
        assert math.isfinite(out.setpoint.roll_rad) and math.isfinite(out.setpoint.pitch_rad)
        assert abs(out.setpoint.roll_rad) <= config.gains.roll_limit_rad
        assert out.setpoint.pitch_rad in (config.cruise_pitch_rad, config.climb_pitch_rad)


@pytest.mark.parametrize("side", [PassSide.LEFT, PassSide.RIGHT])
def test_a_given_pass_side_is_the_one_taken(side: PassSide) -> None:
    # Dead ahead, the choice itself is a tie; the caller's side (an obstacle taken on
    # again after a hand-back) wins, and its roll turns that way.
    sup = SingleObstacleSupervisor(SupervisorConfig())
    seen = ObstacleSighting(40.0, -0.1, 0.1)
    state, out = sup.step(SupervisorState(), SupervisorInput(0.0, 0.0, 0.0, 0.0, V, 0.0, seen,
                                                             pass_side=side))
    assert state.side is side and out.setpoint is not None
    assert math.copysign(1.0, out.setpoint.roll_rad) == -side.sign


def test_the_side_is_the_smaller_turn_from_the_nose_not_from_a_course_at_the_post() -> None:
    # Sweep run 039 at take-command (25.3 m/s, 6 m/s crosswind, turning back onto the leg):
    # the post 89 m ahead, 8 deg left of the nose; the course predicted along the turn
    # (93.8 deg) points at the post. Passing it on the left asks for a 36 deg turn left,
    # on the right for a 20 deg turn right: the right it is (the left flew into the post).
    sup = SingleObstacleSupervisor(SupervisorConfig(engage_range_m=100.0))
    seen = ObstacleSighting(88.87, -0.19684, -0.08443)
    inp = SupervisorInput(35.48, 502.0, 170.0, math.radians(101.9), 25.3, math.radians(93.8),
                          seen)
    state, out = sup.step(SupervisorState(), inp)
    assert state.side is PassSide.RIGHT and out.setpoint is not None
    assert out.setpoint.roll_rad > 0.0


@pytest.mark.parametrize(("ground", "side"), [(True, PassSide.RIGHT), (False, PassSide.LEFT)])
def test_in_a_crab_the_side_is_the_smaller_turn_from_the_ground_track(
        ground: bool, side: PassSide) -> None:
    # single_obstacles seed-1 run 013 at take-command (20.9 m/s, 3.9 m/s of wind): the nose
    # 16.5 deg left of the ground track, the post 87 m out 1 deg right of the nose, on the
    # leg being rejoined; the track passes 20 m right of it. From the nose the left pass is
    # the smaller turn by 2 deg; the law is flown on the ground track, from which it is
    # 49 deg against 18 (the left pass crossed the post's front at 2.88 m). Without a ground
    # course the law is flown on the nose, and the nose's choice stands.
    sup = SingleObstacleSupervisor(SupervisorConfig(engage_range_m=90.0))
    yaw = math.radians(-14.1)
    half = math.asin(5.0 / 87.0)
    seen = ObstacleSighting(87.0 * math.cos(half), math.radians(1.0) - half,
                            math.radians(1.0) + half)
    inp = SupervisorInput(5.28, 141.4, -3.6, yaw, 20.9, yaw + math.radians(1.0), seen,
                          ground_course_rad=math.radians(2.4) if ground else None,
                          ground_speed_mps=24.0 if ground else None)
    state, out = sup.step(SupervisorState(), inp)
    assert state.side is side and out.setpoint is not None


@given(st.floats(-0.4, 0.4).filter(lambda b: abs(b) > 0.01), st.floats(-1.0, 1.0))
def test_a_post_off_the_nose_is_passed_on_the_side_away_from_it(bearing: float,
                                                                course: float) -> None:
    # Whatever course the path is judged along: a post left of the nose is passed on its
    # right (held-edge turn |b| - half - eta_d against |b| + half + eta_d), and vice versa.
    sup = SingleObstacleSupervisor(SupervisorConfig(clearance_m=1e3))
    seen = ObstacleSighting(50.0, bearing - 0.1, bearing + 0.1)
    state, _ = sup.step(SupervisorState(), SupervisorInput(0.0, 0.0, 0.0, 0.0, V, course, seen))
    assert state.side is (PassSide.RIGHT if bearing < 0.0 else PassSide.LEFT)


def _simulate_in_wind(start: tuple[float, float, float], radius_m: float,
                      gains: SingleObstacleGains, airspeed_mps: float,
                      wind_ne_mps: tuple[float, float], along_ground: bool,
                      t_end_s: float, dt_s: float = 0.02) -> np.ndarray:
    """RK4 on the kinematics in a steady wind (ground velocity Va u(psi) + w, psi_dot =
    g/Va tan(phi)), the law closed around the true edge: from the ground course with
    `single_obstacle_roll_in_wind`, or from the nose with 3.11 (`single_obstacle_roll`)."""
    wn, we = wind_ne_mps
    side = PassSide.LEFT

    def roll_of(x: np.ndarray) -> float:
        gn, ge = airspeed_mps * math.cos(x[2]) + wn, airspeed_mps * math.sin(x[2]) + we
        if not along_ground:
            return single_obstacle_roll(_edge(x, radius_m, side), airspeed_mps, side, gains)
        course = math.atan2(ge, gn)
        crab = (x[2] - course + math.pi) % (2 * math.pi) - math.pi
        edge = _edge(np.array([x[0], x[1], course]), radius_m, side)
        return single_obstacle_roll_in_wind(edge, math.hypot(gn, ge), crab, side, gains)

    def f(x: np.ndarray) -> np.ndarray:
        return np.array([airspeed_mps * math.cos(x[2]) + wn, airspeed_mps * math.sin(x[2]) + we,
                         GRAVITY_MPS2 / airspeed_mps * math.tan(roll_of(x))])

    x = np.array(start, dtype=float)
    states = [x.copy()]
    for _ in range(int(t_end_s / dt_s)):
        x = _rk4_step(f, x, dt_s)
        states.append(x.copy())
    return np.array(states)


def test_the_law_along_the_ground_course_keeps_the_theorems_orbit_in_a_steady_wind() -> None:
    # Theorem 3.2.1 is geometric: held at eta_d from the ground velocity, the track circles
    # the centre at R / cos(eta_d) whatever the wind. Held from the nose (3.11 as written),
    # the crab angle adds to eta_d and the orbit is no circle: it dips to 0.6 of it here.
    radius, wind = 25.0, (0.0, 4.0)
    expected = limit_cycle_radius_m(radius, WIDE.edge_bearing_rad)
    ground = _simulate_in_wind((-150.0, 3.0, 0.0), radius, WIDE, V, wind, True, 150.0)
    tail = np.hypot(ground[-3000:, 0], ground[-3000:, 1])
    assert np.max(np.abs(tail / expected - 1.0)) < 1e-3
    nose = _simulate_in_wind((-150.0, 3.0, 0.0), radius, WIDE, V, wind, False, 150.0)
    tail = np.hypot(nose[-3000:, 0], nose[-3000:, 1])
    assert np.min(tail) / expected < 0.7


@given(st.floats(1.0, 300.0), st.floats(-1.4, 1.4), st.floats(5.0, 40.0),
       st.sampled_from([PassSide.LEFT, PassSide.RIGHT]))
@settings(max_examples=200, deadline=None)
def test_the_law_in_wind_without_crab_is_3_11(rho: float, eta: float, speed: float,
                                                side: PassSide) -> None:
    edge = EdgeEstimate(rho, eta)
    assert single_obstacle_roll_in_wind(edge, speed, 0.0, side, WIDE) == \
        single_obstacle_roll(edge, speed, side, WIDE)


def _pass_in_crosswind(along_ground: bool, east_wind_mps: float, offset_m: float) -> float:
    """Clearance (m) of a 1.5 m sphere passing a 5 m post 200 m north, flown by the
    supervisor with the single_obstacles example's gains (eta_d 25 deg, 40 deg roll limit,
    8 m margin) at 22.6 m/s in a steady east wind, roll lagging its command by 0.3 s:
    sweep run 077's pass (7.8 m/s across the leg, the nose 20-25 deg off the course)."""
    config = SupervisorConfig(
        gains=SingleObstacleGains(k_per_s=0.6, edge_bearing_rad=math.radians(25.0),
                                  half_fov_rad=FOV, roll_limit_rad=math.radians(40.0)),
        engage_range_m=90.0, clearance_m=10.0, safety_margin_m=8.0, default_radius_m=5.0)
    sup, state = SingleObstacleSupervisor(config), SupervisorState()
    airspeed, dt, roll = 22.6, 0.02, 0.0
    hold = -math.asin(east_wind_mps / airspeed)  # the yaw that tracks the leg north
    x = np.array([0.0, 0.0, hold])
    centre, gap = (200.0, offset_m), math.inf
    for i in range(int(25.0 / dt)):
        gn = airspeed * math.cos(x[2])
        ge = airspeed * math.sin(x[2]) + east_wind_mps
        course, speed = math.atan2(ge, gn), math.hypot(gn, ge)
        inp = SupervisorInput(i * dt, x[0], x[1], x[2], airspeed, 0.0,
                              _sighting(x, centre, 5.0), None,
                              course if along_ground else None,
                              speed if along_ground else None)
        state, out = sup.step(state, inp)
        if out.setpoint is None:
            command = max(-0.6, min(0.6, 1.5 * (hold - x[2] - 0.01 * x[1])))
        else:
            command = out.setpoint.roll_rad
        roll += (command - roll) * dt / 0.3
        x = x + dt * np.array([gn, ge, GRAVITY_MPS2 / airspeed * math.tan(roll)])
        gap = min(gap, math.hypot(x[0] - centre[0], x[1] - centre[1]) - 5.0 - 1.5)
    return gap


@pytest.mark.parametrize("east_wind_mps", [-7.8, 7.8])
@pytest.mark.parametrize("offset_m", [-3.0, 0.0, 3.0])
def test_a_pass_in_a_crosswind_keeps_the_margin_when_the_law_flies_the_ground_course(
        east_wind_mps: float, offset_m: float) -> None:
    # Held from the nose, the crab toward the post eats the margin: about 3 m of the 8
    # (the 4 m criterion fails), as in run 077 (0.59 m).
    assert _pass_in_crosswind(False, east_wind_mps, offset_m) < 4.0
    assert _pass_in_crosswind(True, east_wind_mps, offset_m) > 10.0


def test_a_ground_course_without_its_speed_is_refused() -> None:
    with pytest.raises(ValueError, match="together"):
        SupervisorInput(0.0, 0.0, 0.0, 0.0, 20.0, 0.0, None, None, 0.1, None)
