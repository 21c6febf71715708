"""Planning tiers of seed Fig 3.1: TTC along a path, the hand-over decision, and the local
replanner around newly seen obstacles."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from guidance.dubins import Pose
from guidance.obstacle_map import Circle, ObstacleMap
from guidance.planning_tiers import (
    LocalPlannerConfig,
    Tier,
    TierThresholds,
    path_time_to_collision_s,
    replan_local,
    select_tier,
)
from guidance.rrt import RRTConfig

TH = TierThresholds()


@pytest.mark.parametrize(("ttc", "active", "tier"), [
    (0.0, Tier.NONE, Tier.REACTIVE),
    (2.99, Tier.GLOBAL, Tier.REACTIVE),
    (3.0, Tier.NONE, Tier.LOCAL),
    (9.99, Tier.NONE, Tier.LOCAL),
    (10.0, Tier.NONE, Tier.GLOBAL),
    (10.0, Tier.LOCAL, Tier.GLOBAL),
    (math.inf, Tier.NONE, Tier.NONE),
    (math.inf, Tier.LOCAL, Tier.NONE),
    (3.2, Tier.REACTIVE, Tier.REACTIVE),
    (3.6, Tier.REACTIVE, Tier.LOCAL),
    (math.inf, Tier.REACTIVE, Tier.LOCAL),
])
def test_hand_over_table(ttc: float, active: Tier, tier: Tier) -> None:
    decision = select_tier(ttc, active, TH)
    assert decision.tier is tier
    assert decision.reason
    assert decision.time_to_collision_s == ttc


def test_failed_local_plan_escalates() -> None:
    assert select_tier(5.0, Tier.LOCAL, TH, local_plan_failed=True).tier is Tier.REACTIVE
    assert select_tier(20.0, Tier.LOCAL, TH, local_plan_failed=True).tier is Tier.GLOBAL
    assert select_tier(1.0, Tier.LOCAL, TH, local_plan_failed=True).tier is Tier.REACTIVE


@settings(max_examples=100, deadline=None)
@given(ttc=st.one_of(st.floats(0.0, 50.0), st.just(math.inf)),
       active=st.sampled_from(list(Tier)))
def test_reactive_holds_exactly_inside_its_horizon(ttc: float, active: Tier) -> None:
    tier = select_tier(ttc, active, TH).tier
    horizon = TH.reactive_s + (TH.hysteresis_s if active is Tier.REACTIVE else 0.0)
    assert (tier is Tier.REACTIVE) == (ttc < horizon)
    if tier is Tier.GLOBAL:
        assert TH.local_s <= ttc < math.inf
    if tier is Tier.NONE:
        assert ttc == math.inf and active is not Tier.REACTIVE


def test_bad_ttc_and_thresholds_are_refused() -> None:
    with pytest.raises(ValueError, match="time_to_collision_s"):
        select_tier(float("nan"), Tier.NONE, TH)
    with pytest.raises(ValueError, match="time_to_collision_s"):
        select_tier(-1.0, Tier.NONE, TH)
    with pytest.raises(ValueError, match="local_s"):
        TierThresholds(reactive_s=5.0, local_s=4.0)


@settings(max_examples=50, deadline=None)
@given(dist=st.floats(20.0, 400.0), radius=st.floats(1.0, 15.0), speed=st.floats(5.0, 30.0))
def test_ttc_along_a_straight_path_matches_geometry(dist: float, radius: float,
                                                    speed: float) -> None:
    obstacle_map = ObstacleMap((Circle(dist, 0.0, radius),), (-1e3, 1e3, -1e3, 1e3))
    margin = 3.0
    ttc = path_time_to_collision_s(np.array([[0.0, 0.0], [1000.0, 0.0]]), obstacle_map,
                                   margin, speed, spacing_m=0.5)
    want = max(dist - radius - margin, 0.0) / speed
    assert want <= ttc + 1e-9 <= want + 0.5 / speed + 1e-6
    clear = path_time_to_collision_s(np.array([[0.0, 50.0], [1000.0, 50.0]]), obstacle_map,
                                     margin, speed)
    assert clear == math.inf


def test_local_replan_detours_around_a_new_obstacle_and_rejoins() -> None:
    known = ObstacleMap((Circle(150.0, 120.0, 20.0),), (-100.0, 600.0, -300.0, 300.0))
    new = (Circle(200.0, 0.0, 25.0),)
    path = np.array([[0.0, 0.0], [400.0, 0.0], [500.0, 100.0]])
    cfg = LocalPlannerConfig(RRTConfig(turn_radius_m=15.0, margin_m=5.0, step_m=30.0),
                             iterations=300)
    start = Pose(0.0, 0.0, 0.0)
    plan = replan_local(start, path, known, new, cfg, np.random.default_rng(4))
    assert plan is not None
    world = known.with_obstacles(new)
    s = np.linspace(0.0, plan.detour.length_m, 5000)
    pts = plan.detour.chain.poses_at_distances(s)[:, :2]
    assert world.clearance_m(pts).min() >= 5.0 - 1e-9
    assert plan.rejoin_ne[1] == pytest.approx(0.0, abs=1e-9)
    assert plan.rejoin_ne[0] > 200.0 + 25.0
    assert plan.waypoints_ne[-2:] == ((400.0, 0.0), (500.0, 100.0))
    rest = np.array(plan.waypoints_ne[len(plan.detour.poses):])
    assert path_time_to_collision_s(np.vstack([plan.rejoin_ne, rest]), world, 5.0, 15.0) \
        == math.inf


def test_local_replan_has_nothing_to_do_on_a_clear_path() -> None:
    known = ObstacleMap((), (-100.0, 600.0, -300.0, 300.0))
    cfg = LocalPlannerConfig(RRTConfig(turn_radius_m=15.0, margin_m=5.0, step_m=30.0))
    path = np.array([[0.0, 0.0], [400.0, 0.0]])
    assert replan_local(Pose(0.0, 0.0, 0.0), path, known, (), cfg,
                        np.random.default_rng(0)) is None


def test_local_replan_reports_no_rejoin_when_the_path_ends_blocked() -> None:
    known = ObstacleMap((), (-100.0, 600.0, -300.0, 300.0))
    cfg = LocalPlannerConfig(RRTConfig(turn_radius_m=15.0, margin_m=5.0, step_m=30.0))
    path = np.array([[0.0, 0.0], [400.0, 0.0]])
    assert replan_local(Pose(0.0, 0.0, 0.0), path, known, (Circle(390.0, 0.0, 30.0),), cfg,
                        np.random.default_rng(0)) is None
