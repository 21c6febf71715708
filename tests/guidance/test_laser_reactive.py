"""Laser reactive planner (seed 2.1.2-2.1.3): returns to points, pruning, triangles, side
elimination, tracking point vs a numerically flown bounded-turn-rate aircraft, Theorem 2.1.1."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from guidance.laser_reactive import (
    LaserReturn,
    LaserSensorSpec,
    ObstacleMemory,
    ReactiveConfig,
    ReturnStatus,
    TrackingCase,
    build_triangles,
    desired_heading,
    line_circle_intersection_x_eq_2_3,
    locate_return,
    plan_reactive,
    prune_points,
    surviving_sides,
    tracking_point,
)
from vision.frames import rotation_ned_from_body

R = 30.0
CFG = ReactiveConfig(turn_radius_m=R, z_l_m=3.0 * R, z_w_m=35.0)
SENSOR = LaserSensorSpec(max_range_m=150.0, aircraft_radius_m=0.6, ground_down_m=0.0)


def _ret(range_m: float, pitch: float = 0.0, yaw: float = 0.3) -> LaserReturn:
    return LaserReturn(range_m, 10.0, -5.0, -40.0, 0.1, pitch, yaw)


def test_return_is_placed_along_body_x_in_the_world() -> None:
    ret = _ret(80.0, pitch=-0.2)
    got = locate_return(ret, SENSOR)
    assert got.status is ReturnStatus.ACCEPTED
    assert got.point_ned is not None
    beam = rotation_ned_from_body(0.1, -0.2, 0.3) @ np.array([1.0, 0.0, 0.0])
    assert np.allclose(got.point_ned, np.array([10.0, -5.0, -40.0]) + 80.0 * beam)


@pytest.mark.parametrize(("range_m", "pitch", "status"), [
    (150.0, 0.0, ReturnStatus.NO_RETURN),
    (400.0, 0.0, ReturnStatus.NO_RETURN),
    (0.0, 0.0, ReturnStatus.TOO_CLOSE),
    (0.4, 0.0, ReturnStatus.TOO_CLOSE),
    (60.0, -math.radians(60.0), ReturnStatus.GROUND),
])
def test_non_obstacle_returns_are_classified(range_m: float, pitch: float,
                                             status: ReturnStatus) -> None:
    got = locate_return(_ret(range_m, pitch), SENSOR)
    assert got.status is status and got.point_ned is None
    assert got.message


def test_nan_range_is_refused_with_its_name() -> None:
    with pytest.raises(ValueError, match="range_m"):
        LaserReturn(float("nan"), 0.0, 0.0, -40.0, 0.0, 0.0, 0.0)


def test_memory_keeps_only_obstacle_points_and_keeps_running() -> None:
    mem = ObstacleMemory(SENSOR, capacity=3)
    statuses = [mem.add(_ret(r)).status for r in (0.0, 150.0, 50.0, 60.0, 70.0, 80.0)]
    assert statuses[:2] == [ReturnStatus.TOO_CLOSE, ReturnStatus.NO_RETURN]
    assert len(mem) == 3
    pts = mem.points_ne()
    assert pts.shape == (3, 2)
    assert math.hypot(pts[-1, 0] - 10.0, pts[-1, 1] + 5.0) == pytest.approx(80.0, rel=1e-6)


def test_config_refuses_z_l_below_three_turn_radii() -> None:
    with pytest.raises(ValueError, match=r"Theorem 2\.1\.1"):
        ReactiveConfig(turn_radius_m=R, z_l_m=2.9 * R, z_w_m=35.0)
    with pytest.raises(ValueError, match="z_w_m"):
        ReactiveConfig(turn_radius_m=R, z_l_m=3 * R, z_w_m=float("nan"))


def test_prune_drops_points_behind_and_beyond_z_l_plus_2r() -> None:
    pts = np.array([[50.0, 0.0], [-5.0, 0.0], [CFG.prune_range_m + 1.0, 0.0],
                    [CFG.prune_range_m - 1.0, 0.0], [1.0, -160.0], [-1.0, 30.0]])
    kept = prune_points(pts, np.zeros(2), 0.0, CFG)
    assert kept.tolist() == [[50.0, 0.0], [CFG.prune_range_m - 1.0, 0.0]]
    assert prune_points(np.empty((0, 2)), np.zeros(2), 0.0, CFG).shape == (0, 2)
    with pytest.raises(ValueError, match="finite"):
        prune_points(np.array([[np.nan, 0.0]]), np.zeros(2), 0.0, CFG)


def test_triangles_are_isosceles_with_bisector_along_psi_d() -> None:
    psi = 0.7
    tri = build_triangles(np.array([[100.0, 20.0]]), psi, CFG)
    apex, left, right = tri.apex_ne[0], tri.left_ne[0], tri.right_ne[0]
    d = np.array([math.cos(psi), math.sin(psi)])
    assert np.allclose(np.array([100.0, 20.0]) - apex, CFG.z_l_m * d)
    assert math.dist(apex, left) == pytest.approx(math.dist(apex, right))
    assert math.dist(left, right) == pytest.approx(2.0 * CFG.z_w_m)
    # Left corner is left of the heading: cross(d, left - apex) < 0 in NED.
    rel = left - apex
    assert d[0] * rel[1] - d[1] * rel[0] < 0.0


def _sides(points: list[list[float]]) -> set[tuple[int, int]]:
    tri = build_triangles(np.array(points), 0.0, CFG)
    return {(s.triangle_index, s.side) for s in surviving_sides(tri)}


def test_overlapping_neighbours_keep_only_their_outer_sides() -> None:
    assert _sides([[100.0, 0.0], [100.0, 20.0]]) == {(0, -1), (1, 1)}
    assert _sides([[100.0, 0.0], [100.0, 20.0], [100.0, 40.0]]) == {(0, -1), (2, 1)}


def test_points_farther_apart_than_two_buffers_keep_every_side() -> None:
    assert _sides([[100.0, 0.0], [100.0, 2.0 * CFG.z_w_m + 1.0]]) == {
        (0, -1), (0, 1), (1, -1), (1, 1)}


def test_side_starting_inside_another_triangle_is_dropped() -> None:
    # The second point is 30 m behind the first along psi_d: its apex lies inside the first
    # triangle and its sides leave through that triangle's base, crossing no side.
    assert _sides([[100.0, 0.0], [130.0, 0.0]]) == {(0, -1), (0, 1)}


@settings(max_examples=100, deadline=None)
@given(
    m=st.floats(-20.0, 20.0),
    w2x=st.floats(-80.0, 80.0),
    w2y=st.floats(-80.0, 80.0),
)
def test_corrected_eq_2_3_matches_the_circle_line_intersection(m: float, w2x: float,
                                                               w2y: float) -> None:
    xs = line_circle_intersection_x_eq_2_3(m, w2x, w2y, R)
    # Reference: distance from the centre to the line through w2 with slope m.
    dist = abs(m * w2x - w2y) / math.sqrt(1.0 + m * m)
    assert (len(xs) > 0) == (dist <= R)
    for x in xs:
        y = m * (x - w2x) + w2y
        assert math.hypot(x, y) == pytest.approx(R, rel=1e-7)


def _fly(pose: np.ndarray, rate_sign: float, stop: Callable[[np.ndarray], bool],
         v: float = 15.0, dt: float = 0.002, t_max: float = 120.0) -> np.ndarray:
    """Integrate n' = V cos psi, e' = V sin psi, psi' = sign V / R (bounded turn rate),
    with the exact arc per step, until stop(pose) is true."""
    p = pose.astype(float).copy()
    omega = rate_sign * v / R
    for _ in range(int(t_max / dt)):
        if stop(p):
            return p
        h0, h1 = p[2], p[2] + omega * dt
        if omega == 0.0:
            p[:2] += v * dt * np.array([math.cos(h0), math.sin(h0)])
        else:
            p[0] += v / omega * (math.sin(h1) - math.sin(h0))
            p[1] += v / omega * (math.cos(h0) - math.cos(h1))
        p[2] = h1
    raise AssertionError("flight did not reach its stop condition")


def _cross(a: np.ndarray, b: np.ndarray) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


@settings(max_examples=40, deadline=None)
@given(offset=st.floats(-25.0, 25.0), angle=st.floats(-1.0, 1.0),
       heading=st.floats(-0.6, 0.6))
def test_case_one_tracking_point_is_where_a_full_rate_turn_meets_the_line(
    offset: float, angle: float, heading: float
) -> None:
    if abs(offset) < 1.0:
        return
    d = np.array([math.cos(angle), math.sin(angle)])
    w1 = np.array([0.0, offset]) - 200.0 * d
    w2 = np.array([0.0, offset]) + 200.0 * d
    est = tracking_point(np.zeros(2), heading, w1, w2, R)
    if est.case is not TrackingCase.INTERSECT:
        return
    turn = 1.0 if _cross(np.array([math.cos(heading), math.sin(heading)]), w2) >= 0 else -1.0
    assert est.turn_direction == turn
    side0 = _cross(d, -w1)

    def crossed(p: np.ndarray) -> bool:
        vel = np.array([math.cos(p[2]), math.sin(p[2])])
        return _cross(d, p[:2] - w1) * side0 <= 0.0 and float(vel @ d) >= 0.0

    flown = _fly(np.array([0.0, 0.0, heading]), turn, crossed)
    assert math.dist(flown[:2], est.point_ne) < 0.1


def _fly_case_two(u: np.ndarray, heading: float, w1: np.ndarray, d: np.ndarray, turn: float
                  ) -> tuple[np.ndarray, float]:
    """The manoeuvre behind case two: full-rate turn until parallel to the line, then an
    S-turn onto it (90 deg in, straight, 90 deg out; smaller symmetric turns when close)."""
    chi_l = math.atan2(d[1], d[0])

    def parallel(p: np.ndarray) -> bool:
        return abs(math.remainder(p[2] - chi_l, 2 * math.pi)) < 0.002 * 15.0 / R

    p = _fly(np.array([u[0], u[1], heading]), turn, parallel)
    p[2] = chi_l
    lateral = _cross(d, p[:2] - w1)
    toward = -1.0 if lateral > 0 else 1.0
    e = abs(lateral)
    if e >= 2.0 * R:
        p = _fly(p, toward, lambda q: abs(math.remainder(q[2] - chi_l - toward * math.pi / 2,
                                                         2 * math.pi)) < 4e-4)
        p = _fly(p, 0.0, lambda q: abs(_cross(d, q[:2] - w1)) <= R)
        p = _fly(p, -toward, lambda q: abs(math.remainder(q[2] - chi_l, 2 * math.pi)) < 4e-4)
    else:
        p = _fly(p, toward, lambda q: abs(_cross(d, q[:2] - w1)) <= e / 2.0)
        p = _fly(p, -toward, lambda q: abs(math.remainder(q[2] - chi_l, 2 * math.pi)) < 4e-4)
    return p, e


@pytest.mark.parametrize(("offset", "heading"), [(100.0, 0.0), (-140.0, 0.4), (150.0, -0.8),
                                                 (-190.0, -2.5)])
def test_case_two_far_line_matches_the_flown_90_degree_s_turn(offset: float,
                                                              heading: float) -> None:
    d = np.array([1.0, 0.0])
    w1, w2 = np.array([-300.0, offset]), np.array([300.0, offset])
    est = tracking_point(np.zeros(2), heading, w1, w2, R)
    assert est.case is TrackingCase.PROJECT
    flown, e = _fly_case_two(np.zeros(2), heading, w1, d, est.turn_direction)
    assert e >= 2.0 * R
    assert math.dist(flown[:2], est.point_ne) < 0.2
    assert est.cost_m == pytest.approx(math.hypot(*est.point_ne))


@pytest.mark.parametrize(("offset", "heading"), [(40.0, 0.0), (-45.0, -0.1), (50.0, 0.1)])
def test_case_two_near_line_estimate_is_conservative(offset: float, heading: float) -> None:
    d = np.array([1.0, 0.0])
    w1, w2 = np.array([-300.0, offset]), np.array([300.0, offset])
    est = tracking_point(np.zeros(2), heading, w1, w2, R)
    assert est.case is TrackingCase.PROJECT
    flown, e = _fly_case_two(np.zeros(2), heading, w1, d, est.turn_direction)
    assert e < 2.0 * R
    assert abs(flown[1] - offset) < 0.1
    assert flown[0] <= est.point_ne[0] + 0.1
    assert est.point_ne[0] - flown[0] <= 2.0 * R


def test_plan_around_a_wall_resumes_the_original_path() -> None:
    w1, w2 = np.array([-500.0, 0.0]), np.array([1000.0, 0.0])
    wall = np.array([[100.0, e] for e in np.linspace(-15.0, 15.0, 7)])
    plan = plan_reactive(np.zeros(2), 0.0, w1, w2, wall, CFG)
    assert plan is not None
    corner = np.array(plan.waypoints_ne[1])
    assert corner[0] == pytest.approx(100.0)
    assert abs(corner[1]) == pytest.approx(15.0 + CFG.z_w_m)
    assert plan.waypoints_ne[-1] == (1000.0, 0.0)
    resume = plan.waypoints_ne[-2]
    assert resume == pytest.approx((100.0 + CFG.z_l_m, 0.0))
    # r is on the chosen side's line, before its end.
    start, end = np.array(plan.side.start_ne), np.array(plan.side.end_ne)
    r = np.array(plan.estimate.point_ne)
    assert abs(_cross(end - start, r - start)) < 1e-6 * float(np.hypot(*(end - start))) ** 2
    assert float((r - start) @ (end - start)) <= float((end - start) @ (end - start))


def test_no_points_ahead_means_no_plan() -> None:
    w1, w2 = np.array([-500.0, 0.0]), np.array([1000.0, 0.0])
    assert plan_reactive(np.zeros(2), 0.0, w1, w2, np.array([[-50.0, 0.0]]), CFG) is None
    assert plan_reactive(np.zeros(2), 0.0, w1, w2, np.empty((0, 2)), CFG) is None


def test_desired_heading_turns_towards_the_path() -> None:
    w1, w2 = np.array([0.0, 0.0]), np.array([100.0, 0.0])
    assert desired_heading(np.array([0.0, 50.0]), w1, w2, CFG) < 0.0
    assert desired_heading(np.array([0.0, -50.0]), w1, w2, CFG) > 0.0
    assert desired_heading(np.array([10.0, 0.0]), w1, w2, CFG) == pytest.approx(0.0)
    with pytest.raises(ValueError, match="coincide"):
        desired_heading(np.zeros(2), w1, w1, CFG)


@settings(max_examples=100, deadline=None)
@given(
    heading=st.floats(-math.pi, math.pi),
    path_heading=st.floats(-math.pi, math.pi),
    bearing=st.floats(-1.5, 1.5),
    frac=st.floats(0.0, 0.999),
    cross=st.floats(-60.0, 60.0),
)
def test_theorem_2_1_1_point_at_least_z_l_ahead_always_gets_a_trackable_path(
    heading: float, path_heading: float, bearing: float, frac: float, cross: float
) -> None:
    dist = CFG.z_l_m + frac * 2.0 * R
    p = dist * np.array([math.cos(heading + bearing), math.sin(heading + bearing)])
    d = np.array([math.cos(path_heading), math.sin(path_heading)])
    w1 = p - 300.0 * d + cross * np.array([-d[1], d[0]])
    w2 = w1 + 900.0 * d
    psi_d = desired_heading(np.zeros(2), w1, w2, CFG)
    ahead = float(p @ np.array([math.cos(psi_d), math.sin(psi_d)]))
    if ahead < CFG.z_l_m:
        return
    plan = plan_reactive(np.zeros(2), heading, w1, w2, p[None, :], CFG)
    assert plan is not None
    start, end = np.array(plan.side.start_ne), np.array(plan.side.end_ne)
    r = np.array(plan.estimate.point_ne)
    assert float((r - start) @ (end - start)) <= float((end - start) @ (end - start)) + 1e-9
