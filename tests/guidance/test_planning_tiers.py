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


@pytest.mark.parametrize(("ttc", "active", "tier", "replan"), [
    (0.0, Tier.NONE, Tier.REACTIVE, True),
    (2.99, Tier.GLOBAL, Tier.REACTIVE, True),
    (3.0, Tier.NONE, Tier.LOCAL, True),
    (9.99, Tier.NONE, Tier.LOCAL, True),
    (10.0, Tier.NONE, Tier.GLOBAL, True),
    (10.2, Tier.LOCAL, Tier.LOCAL, True),
    (10.6, Tier.LOCAL, Tier.GLOBAL, True),
    (3.2, Tier.REACTIVE, Tier.REACTIVE, True),
    (3.6, Tier.REACTIVE, Tier.LOCAL, True),
    (math.inf, Tier.NONE, Tier.NONE, False),
    (math.inf, Tier.LOCAL, Tier.LOCAL, False),
    (math.inf, Tier.REACTIVE, Tier.REACTIVE, False),
])
def test_hand_over_table(ttc: float, active: Tier, tier: Tier, replan: bool) -> None:
    decision = select_tier(ttc, active, TH)
    assert decision.tier is tier
    assert decision.replan is replan
    assert decision.reason
    assert decision.time_to_collision_s == ttc


def test_failed_local_plan_escalates() -> None:
    assert select_tier(5.0, Tier.LOCAL, TH, local_plan_failed=True).tier is Tier.REACTIVE
    assert select_tier(20.0, Tier.LOCAL, TH, local_plan_failed=True).tier is Tier.GLOBAL
    assert select_tier(1.0, Tier.LOCAL, TH, local_plan_failed=True).tier is Tier.REACTIVE


@settings(max_examples=100, deadline=None)
@given(ttc=st.one_of(st.floats(0.0, 50.0), st.just(math.inf)),
       active=st.sampled_from(list(Tier)), failed=st.booleans())
def test_reactive_acts_exactly_inside_its_horizon(ttc: float, active: Tier,
                                                  failed: bool) -> None:
    decision = select_tier(ttc, active, TH, local_plan_failed=failed)
    horizon = TH.reactive_s + (TH.hysteresis_s if active is Tier.REACTIVE else 0.0)
    if ttc < horizon:
        assert decision.tier is Tier.REACTIVE and decision.replan
    if decision.tier is Tier.GLOBAL and decision.replan:
        assert ttc >= TH.local_s


@settings(max_examples=100, deadline=None)
@given(active=st.sampled_from(list(Tier)))
def test_a_plan_in_force_that_stays_clear_is_kept_by_whichever_tier_made_it(
        active: Tier) -> None:
    """The old rule released REACTIVE as soon as its own (clear by construction) plan showed
    an infinite TTC, and the "back onto the path" local plan that followed had nothing to do,
    counted as a failure and escalated to GLOBAL: an upper tier overrode the reactive
    manoeuvre before it was flown. A clear plan is now never replaced."""
    decision = select_tier(math.inf, active, TH)
    assert decision.tier is active and not decision.replan


def _acting_tiers(ttcs: list[float], start: Tier) -> list[Tier]:
    """The tiers that act on a run of blocked plans, each new plan by the tier that acted."""
    active, out = start, []
    for ttc in ttcs:
        active = select_tier(ttc, active, TH).tier
        out.append(active)
    return out


@settings(max_examples=100, deadline=None)
@given(data=st.data(), boundary=st.sampled_from(["reactive", "local"]))
def test_a_ttc_hovering_above_a_band_edge_keeps_the_tier_that_acted(
        data: st.DataObject, boundary: str) -> None:
    """Churn: as more of a wall is seen, each new plan is blocked again at about the same TTC.
    TTCs anywhere in [edge, edge + hysteresis) keep the tier of the band below the edge,
    however they jitter, so the hand-over does not alternate."""
    edge, tier = ((TH.reactive_s, Tier.REACTIVE) if boundary == "reactive"
                  else (TH.local_s, Tier.LOCAL))
    ttcs = data.draw(st.lists(st.floats(edge - 0.5 * TH.hysteresis_s,
                                        edge + TH.hysteresis_s, exclude_max=True),
                              min_size=1, max_size=30))
    tiers = _acting_tiers(ttcs, tier)
    assert tiers == [tier] * len(ttcs)
    # Without the hysteresis the same run alternates whenever it crosses the edge.
    flat = TierThresholds(hysteresis_s=0.0)
    active, changes = tier, 0
    for ttc in ttcs:
        nxt = select_tier(ttc, active, flat).tier
        changes += nxt is not active
        active = nxt
    assert changes == sum(1 for a, b in zip([edge - 1.0, *ttcs], ttcs, strict=False)
                          if (a < edge) != (b < edge))


def test_hysteresis_never_delays_the_reactive_tier() -> None:
    """Hysteresis only widens a band upwards while its tier is active: below 3 s the reactive
    tier acts whatever acted before."""
    for active in Tier:
        assert select_tier(TH.reactive_s - 1e-6, active, TH).tier is Tier.REACTIVE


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


def test_ttc_from_inside_the_margin_blocks_only_a_path_that_comes_closer() -> None:
    obstacle_map = ObstacleMap((Circle(0.0, 8.0, 2.0),), (-1e3, 1e3, -1e3, 1e3))
    away = np.array([[0.0, 0.0], [0.0, -200.0]])
    closer = np.array([[0.0, 0.0], [20.0, 60.0]])
    margin, speed = 12.0, 10.0
    assert path_time_to_collision_s(away, obstacle_map, margin, speed) == 0.0
    assert path_time_to_collision_s(away, obstacle_map, margin, speed,
                                    start_tolerance_m=1.0) == math.inf
    ttc = path_time_to_collision_s(closer, obstacle_map, margin, speed, spacing_m=0.1,
                                   start_tolerance_m=1.0)
    # Start clearance 6 m: blocked where the straight line is first 5 m from the circle.
    s = np.linspace(0.0, float(np.hypot(20.0, 60.0)), 200001)
    pts = s[:, None] * np.array([20.0, 60.0]) / np.hypot(20.0, 60.0)
    near = np.hypot(pts[:, 0], pts[:, 1] - 8.0) - 2.0 < 5.0
    assert near.any()
    first = s[np.argmax(near)]
    assert first / speed <= ttc <= (first + 0.1) / speed + 1e-9
    with pytest.raises(ValueError, match="start_tolerance_m"):
        path_time_to_collision_s(away, obstacle_map, margin, speed, start_tolerance_m=-1.0)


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
