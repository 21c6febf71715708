"""Dubins RRT / RRT* (seed A.4.2): paths clear the map by the margin, never turn tighter than
R, are no shorter than the Dubins optimum, and are reproducible from the seed."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from guidance.dubins import Pose, shortest_dubins_path
from guidance.obstacle_map import Circle, ObstacleMap, Rect
from guidance.rrt import DubinsRRT, PlannedPath, RRTConfig, plan_path

R = 15.0
BOUNDS = (-50.0, 350.0, -50.0, 350.0)
START = Pose(-20.0, -20.0, math.radians(45.0))
GOAL = Pose(320.0, 320.0, math.radians(45.0))


def _random_map(seed: int) -> ObstacleMap:
    rng = np.random.default_rng(seed)
    obs: list[Circle | Rect] = []
    while len(obs) < 8:
        n, e = rng.uniform(30.0, 270.0, 2)
        ob: Circle | Rect
        if rng.random() < 0.5:
            ob = Circle(float(n), float(e), float(rng.uniform(10.0, 35.0)))
        else:
            ob = Rect(float(n), float(e), float(rng.uniform(20.0, 60.0)),
                      float(rng.uniform(20.0, 60.0)), float(rng.uniform(-1.0, 1.0)))
        obs.append(ob)
    return ObstacleMap(tuple(obs), BOUNDS)


def _check_flyable(path: PlannedPath, obstacle_map: ObstacleMap, margin_m: float) -> None:
    s = np.linspace(0.0, path.length_m, max(2000, int(path.length_m / 0.1)))
    poses = path.chain.poses_at_distances(s)
    assert obstacle_map.clearance_m(poses[:, :2]).min() >= margin_m - 1e-9
    step = s[1] - s[0]
    rate = np.abs(np.angle(np.exp(1j * np.diff(poses[:, 2])))) / step
    assert rate.max() <= (1.0 + 1e-6) / R
    jumps = np.hypot(*np.diff(poses[:, :2], axis=0).T)
    assert jumps.max() <= step + 1e-9
    assert np.allclose(poses[0], START.as_array(), atol=1e-9)
    assert math.dist(poses[-1, :2], (GOAL.north_m, GOAL.east_m)) < 1e-6
    assert math.remainder(poses[-1, 2] - GOAL.heading_rad, 2 * math.pi) == pytest.approx(
        0.0, abs=1e-6)


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 10_000), rewire=st.booleans())
def test_paths_are_collision_free_and_curvature_bounded(seed: int, rewire: bool) -> None:
    obstacle_map = _random_map(seed)
    if obstacle_map.clearance_m(np.array([[START.north_m, START.east_m],
                                          [GOAL.north_m, GOAL.east_m]])).min() < 8.0:
        return
    cfg = RRTConfig(turn_radius_m=R, margin_m=5.0, step_m=40.0, rewire=rewire)
    path = plan_path(obstacle_map, START, GOAL, cfg, np.random.default_rng(seed), 250)
    if path is None:
        return
    _check_flyable(path, obstacle_map, cfg.margin_m)
    direct = shortest_dubins_path(START, GOAL, R)
    # The Dubins path is the shortest curvature-bounded path: no planner beats it.
    assert path.length_m >= direct.length_m - 1e-6


def test_empty_map_gives_the_direct_dubins_path() -> None:
    obstacle_map = ObstacleMap((), BOUNDS)
    cfg = RRTConfig(turn_radius_m=R, margin_m=5.0, step_m=40.0)
    path = plan_path(obstacle_map, START, GOAL, cfg, np.random.default_rng(0), 0)
    assert path is not None
    assert path.length_m == pytest.approx(shortest_dubins_path(START, GOAL, R).length_m)


def test_wall_across_the_direct_path_is_flown_around() -> None:
    wall = Rect(150.0, 150.0, 260.0, 20.0, math.radians(-45.0))
    obstacle_map = ObstacleMap((wall,), BOUNDS)
    cfg = RRTConfig(turn_radius_m=R, margin_m=5.0, step_m=40.0)
    planner = DubinsRRT(obstacle_map, START, GOAL, cfg, np.random.default_rng(3))
    planner.step(600)
    path = planner.best_path()
    assert path is not None
    _check_flyable(path, obstacle_map, cfg.margin_m)
    assert path.length_m > shortest_dubins_path(START, GOAL, R).length_m + 20.0
    costs = [c for _, c in planner.cost_history]
    assert all(b < a for a, b in itertools.pairwise(costs))
    assert planner.best_cost_m == pytest.approx(path.length_m)


def test_same_seed_gives_the_same_path() -> None:
    obstacle_map = _random_map(7)
    cfg = RRTConfig(turn_radius_m=R, margin_m=5.0, step_m=40.0)
    a = plan_path(obstacle_map, START, GOAL, cfg, np.random.default_rng(11), 200)
    b = plan_path(obstacle_map, START, GOAL, cfg, np.random.default_rng(11), 200)
    assert (a is None) == (b is None)
    if a is not None and b is not None:
        assert a.waypoints_ne == b.waypoints_ne


def test_rrt_star_costs_in_the_tree_match_their_edges_after_rewiring() -> None:
    obstacle_map = _random_map(5)
    cfg = RRTConfig(turn_radius_m=R, margin_m=5.0, step_m=40.0)
    planner = DubinsRRT(obstacle_map, START, GOAL, cfg, np.random.default_rng(2))
    planner.step(300)
    n = planner.node_count
    parent, cost, segs = planner._parent[:n], planner._cost[:n], planner._segs[:n]
    for j in range(1, n):
        assert cost[j] == pytest.approx(cost[parent[j]] + segs[j].sum(), abs=1e-6)


def test_start_inside_an_obstacle_is_refused() -> None:
    obstacle_map = ObstacleMap((Circle(START.north_m, START.east_m, 5.0),), BOUNDS)
    cfg = RRTConfig(turn_radius_m=R, margin_m=5.0, step_m=40.0)
    with pytest.raises(ValueError, match="start"):
        DubinsRRT(obstacle_map, START, GOAL, cfg, np.random.default_rng(0))


@pytest.mark.parametrize("kwargs", [
    {"turn_radius_m": 0.0}, {"margin_m": -1.0}, {"step_m": float("nan")},
    {"goal_bias": 1.0}, {"max_nodes": 1},
])
def test_config_rejects_bad_numbers(kwargs: dict[str, float]) -> None:
    base: dict[str, float] = {"turn_radius_m": R, "margin_m": 5.0, "step_m": 40.0}
    base.update(kwargs)
    with pytest.raises(ValueError):
        RRTConfig(**base)  # type: ignore[arg-type]


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_map_clearance_matches_each_shape(seed: int) -> None:
    obstacle_map = _random_map(seed)
    pts = np.random.default_rng(seed).uniform(-60.0, 360.0, (200, 2))
    each = np.column_stack([ob.signed_distance_m(pts) for ob in obstacle_map.obstacles])
    assert np.allclose(obstacle_map.clearance_m(pts), each.min(axis=1))


def test_map_rejects_bad_geometry() -> None:
    with pytest.raises(ValueError, match="radius_m"):
        Circle(0.0, 0.0, -1.0)
    with pytest.raises(ValueError, match="bounds_ne"):
        ObstacleMap((), (0.0, -1.0, 0.0, 1.0))
    with pytest.raises(ValueError, match="finite"):
        ObstacleMap((), BOUNDS).clearance_m(np.array([[np.nan, 0.0]]))
