"""Branch and bound allocation (seed 5.3-5.4): brute-force equality, anytime, costs, bad input."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from guidance.allocation_bruteforce import (
    all_assignments,
    bruteforce,
    count_assignments,
    minmax_bruteforce,
)
from guidance.allocation_cost import AllocationModel
from guidance.allocation_problem import (
    SEED_MAP_SIDE_M,
    AllocationProblem,
    CostWeights,
    Target,
    Vehicle,
)
from guidance.allocation_search import solve
from guidance.separation import min_separation

# Strong weights so that the collision and arrival terms move the optimum away from the min-max
# one on these small instances (checked by test_weights_used_here_change_the_optimum).
WEIGHTS = {
    "minmax": CostWeights.minmax(),
    "collision": CostWeights.collision(1.0e8),
    "arrival": CostWeights.arrival(2.0e4),
    "combined": CostWeights.combined(1.0e8, 2.0e4),
}


def random_problem(
    seed: int, n_vehicles: int, n_targets: int, weights: CostWeights | None = None
) -> AllocationProblem:
    rng = np.random.default_rng(seed)
    side = SEED_MAP_SIDE_M
    vehicles = tuple(
        Vehicle(f"uav{i}", *rng.uniform(0, side, 2), rng.uniform(-math.pi, math.pi), 13.0)
        for i in range(n_vehicles)
    )
    targets = tuple(Target(f"tgt{j}", *rng.uniform(0, side, 2)) for j in range(n_targets))
    return AllocationProblem(vehicles, targets, weights or CostWeights())


@pytest.mark.parametrize("cost", list(WEIGHTS))
@pytest.mark.parametrize(("seed", "n_vehicles", "n_targets"), [(1, 2, 4), (2, 3, 4), (3, 2, 5)])
def test_branch_and_bound_equals_full_enumeration_for_every_cost(cost, seed, n_vehicles, n_targets):
    problem = random_problem(seed, n_vehicles, n_targets, WEIGHTS[cost])
    model = AllocationModel(problem)
    _, bf_parts = bruteforce(problem, model)
    result = solve(problem, model=model)
    assert result.optimal and result.stop_reason == "optimal"
    assert result.cost.total_m == pytest.approx(bf_parts.total_m, rel=1e-9)
    assert result.lower_bound_m == pytest.approx(result.cost.total_m)
    # The pruned enumeration (sorted by J2, stop when J2 alone is too big) agrees as well.
    _, pruned = bruteforce(problem, model, stop_at_minmax=True)
    assert pruned.total_m == pytest.approx(bf_parts.total_m, rel=1e-9)


@settings(max_examples=40, deadline=None)
@given(
    st.integers(0, 10_000),
    st.sampled_from([(1, 3), (2, 3), (3, 3), (2, 4), (4, 2)]),
    st.sampled_from(list(WEIGHTS)),
    st.sampled_from([10.0, 40.0, 120.0]),
)
def test_branch_and_bound_equals_enumeration_on_random_instances(seed, size, cost, radius):
    base = random_problem(seed, size[0], size[1], WEIGHTS[cost])
    vehicles = tuple(
        Vehicle(v.id, v.north_m, v.east_m, v.heading_rad, v.speed_mps, radius)
        for v in base.vehicles
    )
    problem = AllocationProblem(vehicles, base.targets, base.weights)
    model = AllocationModel(problem)
    _, parts = bruteforce(problem, model)
    result = solve(problem, model=model)
    assert result.cost.total_m == pytest.approx(parts.total_m, rel=1e-9)


@pytest.mark.parametrize("cost", ["collision", "arrival"])
def test_weights_used_here_change_the_optimum(cost):
    changed = [
        solve(random_problem(seed, nv, nt, WEIGHTS[cost])).route_indices
        != solve(random_problem(seed, nv, nt)).route_indices
        for seed, nv, nt in [(1, 2, 4), (2, 3, 4), (3, 2, 5)]
    ]
    assert all(changed)


@pytest.mark.parametrize("seed", range(8))
def test_minmax_branch_and_bound_equals_vectorised_enumeration_on_3x7(seed):
    problem = random_problem(100 + seed, 3, 7)
    j2, routes = minmax_bruteforce(problem)
    result = solve(problem)
    assert result.optimal
    assert result.cost.minmax_m == pytest.approx(j2, rel=1e-12)
    assert AllocationModel(problem).minmax_m(routes) == pytest.approx(j2, rel=1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_weighted_branch_and_bound_equals_pruned_enumeration_on_3x6(seed):
    problem = random_problem(200 + seed, 3, 6, CostWeights.combined())
    model = AllocationModel(problem)
    _, parts = bruteforce(problem, model, stop_at_minmax=True)
    assert solve(problem, model=model).cost.total_m == pytest.approx(parts.total_m, rel=1e-9)


def test_vectorised_and_generic_enumerations_agree_and_count_every_assignment():
    problem = random_problem(9, 3, 4)
    model = AllocationModel(problem)
    assignments = list(all_assignments(3, 4))
    assert len(assignments) == count_assignments(3, 4) == len(set(assignments)) == 360
    generic = min(model.minmax_m(r) for r in assignments)
    assert minmax_bruteforce(problem, model)[0] == pytest.approx(generic, rel=1e-12)
    assert count_assignments(3, 7) == 181_440


@pytest.mark.parametrize("cost", ["minmax", "combined"])
def test_anytime_search_never_gets_worse_with_more_nodes(cost):
    weights = CostWeights.combined() if cost == "combined" else CostWeights()
    problem = random_problem(42, 4, 9 if cost == "minmax" else 7, weights)
    model = AllocationModel(problem)
    optimum = solve(problem, model=model)
    previous = math.inf
    for budget in (1, 2, 4, 8, 16, 64, 256, 4096):
        r = solve(problem, max_nodes=budget, model=model)
        assert r.cost.total_m <= previous + 1e-9
        assert r.lower_bound_m <= optimum.cost.total_m + 1e-9 <= r.cost.total_m + 2e-9
        if not r.optimal:
            assert r.stop_reason == "node_limit"
        previous = r.cost.total_m
    assert previous == pytest.approx(optimum.cost.total_m)


def test_time_limit_uses_the_injected_clock_and_returns_a_stated_partial_answer():
    problem = random_problem(5, 4, 12)
    ticks = itertools.count()

    def fake_clock() -> float:
        return float(next(ticks))  # one "second" per reading: the limit hits at once

    r = solve(problem, time_limit_s=1.5, clock=fake_clock)
    assert r.stop_reason == "time_limit" and not r.optimal
    assert r.lower_bound_m <= r.cost.total_m
    assert sorted(t for route in r.routes for t in route) == sorted(t.id for t in problem.targets)


def test_more_time_on_the_injected_clock_never_gives_a_worse_answer():
    # A clock that ticks once per reading makes "time" a deterministic count of checks.
    # Seed 56: the incumbent improves three times before the optimum is proven.
    problem = random_problem(56, 4, 12)
    optimum = solve(problem).cost.total_m
    costs = []
    for limit in (0.5, 1.5, 2.5, 3.5, 4.5, 6.5, 8.5, 1e6):
        ticks = itertools.count()
        r = solve(problem, time_limit_s=limit, clock=lambda t=ticks: float(next(t)))
        costs.append(r.cost.total_m)
        assert r.lower_bound_m <= optimum + 1e-9 <= r.cost.total_m + 2e-9
    assert all(b <= a + 1e-9 for a, b in itertools.pairwise(costs))
    assert len(set(costs)) >= 3, costs
    assert r.optimal and costs[-1] == pytest.approx(optimum)


def test_lower_bound_is_admissible_when_stopped_early():
    problem = random_problem(8, 3, 7, CostWeights.combined())
    optimum = solve(problem).cost.total_m
    for budget in (1, 3, 10, 30):
        r = solve(problem, max_nodes=budget)
        assert r.lower_bound_m <= optimum + 1e-9
        assert r.gap_pct >= 0.0


def test_arrival_gap_compares_targets_of_different_vehicles():
    # Mirror-image vehicles and targets: both arrive at the same instant, so the per-vehicle
    # reading of eq 5.13 would see no conflict; the erratum's all-target gap is zero.
    vehicles = (Vehicle("a", 0.0, -100.0, 0.0, 13.0), Vehicle("b", 0.0, 100.0, 0.0, 13.0))
    targets = (Target("ta", 400.0, -150.0), Target("tb", 400.0, 150.0))
    model = AllocationModel(AllocationProblem(vehicles, targets, CostWeights.arrival()))
    parts = model.evaluate(((0,), (1,)))
    assert parts.min_arrival_gap_s == pytest.approx(0.0, abs=1e-9)
    assert parts.arrival_m == math.inf
    best = solve(AllocationProblem(vehicles, targets, CostWeights.arrival()))
    assert math.isfinite(best.cost.total_m) and best.cost.min_arrival_gap_s > 1.0


def test_collision_cost_grounds_one_of_two_coincident_vehicles():
    # The seed: "if the MAVs have similar starting positions, the planner will remove one of
    # them from flight".  Two vehicles at the same spot can only both fly at zero separation.
    vehicles = (Vehicle("a", 0.0, 0.0, 0.0, 13.0), Vehicle("b", 0.0, 0.0, 0.0, 13.0))
    targets = (Target("t1", 500.0, -300.0), Target("t2", 500.0, 300.0), Target("t3", 800, 0))
    r = solve(AllocationProblem(vehicles, targets, CostWeights.collision()))
    assert math.isfinite(r.cost.total_m)
    assert sum(1 for route in r.routes if route) == 1


def test_partial_routes_are_not_prefix_stable_so_only_j2_is_bounded():
    # Appending a target turns the heading at the previous last target: its arrival time
    # changes, which is why J_AT and J_CC are evaluated at leaves only.
    problem = random_problem(11, 1, 3)
    model = AllocationModel(problem)
    alone = model.arrival_times_s(0, (0,))[0]
    extended = model.arrival_times_s(0, (0, 1))[0]
    assert alone != pytest.approx(extended)
    # J2 on the other hand only grows along the tree.
    assert model.route_length_m(0, (0, 1)) >= model.route_length_m(0, (0,))


def test_flown_chain_reaches_each_target_at_its_arrival_time():
    problem = random_problem(13, 2, 5, CostWeights.combined())
    r = solve(problem)
    model = AllocationModel(problem)
    for v, route in enumerate(r.route_indices):
        if not route:
            continue
        chain = model.route_chain(v, route)
        times = np.array(model.arrival_times_s(v, route))
        pos = chain.positions_at_times(times, problem.vehicles[v].speed_mps)
        np.testing.assert_allclose(pos, model.target_xy[list(route)], atol=1e-6)


def test_result_reports_routes_by_id_and_every_target_once():
    problem = random_problem(21, 3, 7, CostWeights.combined())
    r = solve(problem, metrics=True)
    assert r.vehicle_ids == ("uav0", "uav1", "uav2")
    visited = [t for v in r.vehicle_ids for t in r.route_of(v)]
    assert sorted(visited) == sorted(t.id for t in problem.targets)
    assert r.cost.min_separation_m is not None and r.cost.min_arrival_gap_s is not None
    assert r.cost.total_m == pytest.approx(
        r.cost.minmax_m + r.cost.collision_m + r.cost.arrival_m
    )
    with pytest.raises(ValueError, match="unknown vehicle"):
        r.route_of("nobody")


# ----- bad input -----

V = Vehicle("v", 0.0, 0.0, 0.0, 13.0)
T = Target("t", 100.0, 100.0)


def test_no_vehicles_or_no_targets_is_an_error():
    with pytest.raises(ValueError, match="at least one vehicle"):
        AllocationProblem((), (T,))
    with pytest.raises(ValueError, match="at least one target"):
        AllocationProblem((V,), ())


def test_duplicate_ids_are_named():
    with pytest.raises(ValueError, match=r"duplicate vehicle ids: \['v'\]"):
        AllocationProblem((V, Vehicle("v", 5.0, 5.0, 0.0, 13.0)), (T,))
    with pytest.raises(ValueError, match=r"duplicate target ids: \['t'\]"):
        AllocationProblem((V,), (T, Target("t", 9.0, 9.0)))


@pytest.mark.parametrize("field", ["north_m", "east_m", "heading_rad", "speed_mps"])
def test_nan_vehicle_pose_is_rejected(field):
    kwargs = {"id": "v", "north_m": 0.0, "east_m": 0.0, "heading_rad": 0.0, "speed_mps": 13.0}
    kwargs[field] = math.nan
    with pytest.raises(ValueError, match=field):
        Vehicle(**kwargs)
    with pytest.raises(ValueError, match="north_m"):
        Target("t", math.nan, 0.0)


@pytest.mark.parametrize("limit", [0.0, -1.0, math.nan, math.inf])
def test_time_limit_must_be_positive_and_finite(limit):
    with pytest.raises(ValueError, match="time_limit_s"):
        solve(AllocationProblem((V,), (T,)), time_limit_s=limit)
    with pytest.raises(ValueError, match="max_nodes"):
        solve(AllocationProblem((V,), (T,)), max_nodes=0)


def test_unreachable_target_is_named():
    short = Vehicle("v", 0.0, 0.0, 0.0, 13.0, max_range_m=50.0)
    with pytest.raises(ValueError, match=r"target 't'.*max_range_m"):
        AllocationProblem((short,), (T,))


def test_no_assignment_within_range_is_an_error_not_a_hang():
    # Each target alone is reachable, but one vehicle cannot chain both within its range.
    short = Vehicle("v", 0.0, 0.0, 0.0, 13.0, max_range_m=160.0)
    targets = (Target("a", 150.0, 0.0), Target("b", -150.0, 0.0))
    with pytest.raises(ValueError, match="no assignment"):
        solve(AllocationProblem((short,), targets))


def test_range_limit_is_respected_by_the_optimum():
    vehicles = (
        Vehicle("near", 0.0, 0.0, 0.0, 13.0, max_range_m=400.0),
        Vehicle("far", 2000.0, 0.0, 0.0, 13.0),
    )
    targets = tuple(Target(f"t{k}", 300.0 * k, 10.0) for k in range(1, 5))
    problem = AllocationProblem(vehicles, targets)
    r = solve(problem)
    assert AllocationModel(problem).route_length_m(0, r.route_indices[0]) <= 400.0
    assert r.cost.minmax_m == pytest.approx(minmax_bruteforce(problem)[0])


def test_coincident_targets_and_too_many_targets_are_rejected():
    with pytest.raises(ValueError, match="coincide"):
        AllocationProblem((V,), (T, Target("u", 100.0, 100.0)))
    many = tuple(Target(f"t{k}", float(k), 0.0) for k in range(17))
    with pytest.raises(ValueError, match="at most 16"):
        AllocationProblem((V,), many)


def test_model_of_another_problem_is_refused():
    a = AllocationProblem((V,), (T,))
    b = AllocationProblem((V,), (Target("x", 5.0, 5.0),))
    with pytest.raises(ValueError, match="different problem"):
        solve(a, model=AllocationModel(b))


def test_weighted_costs_cap_route_length_and_say_so():
    one = (Vehicle("v", 0.0, 0.0, 0.0, 13.0),)
    targets = tuple(Target(f"t{k}", 100.0 * k, 50.0 * (k % 3)) for k in range(1, 11))
    with pytest.raises(ValueError, match="at most 9 targets"):
        solve(AllocationProblem(one, targets, CostWeights.combined()))
    # Min-max alone has no such cap; with two vehicles every route stays within 9.
    assert solve(AllocationProblem(one, targets)).optimal
    # A far second vehicle: unconstrained min-max would give all 10 to the near one.
    two = (*one, Vehicle("w", 20_000.0, 0.0, 0.0, 13.0))
    assert max(len(route) for route in solve(AllocationProblem(two, targets)).routes) == 10
    for budget in (1, None):
        r = solve(AllocationProblem(two, targets, CostWeights.combined()), max_nodes=budget)
        assert max(len(route) for route in r.routes) == 9


@pytest.mark.parametrize("cost", ["arrival", "combined"])
def test_mixed_speeds_and_turn_radii_match_enumeration(cost):
    rng = np.random.default_rng(31)
    vehicles = tuple(
        Vehicle(f"m{i}", *rng.uniform(0, 600, 2), rng.uniform(-3, 3), speed, radius)
        for i, (speed, radius) in enumerate([(9.0, 15.0), (16.0, 60.0), (13.0, 30.0)])
    )
    targets = tuple(Target(f"t{j}", *rng.uniform(0, 600, 2)) for j in range(4))
    problem = AllocationProblem(vehicles, targets, WEIGHTS[cost])
    model = AllocationModel(problem)
    _, parts = bruteforce(problem, model)
    assert solve(problem, model=model).cost.total_m == pytest.approx(parts.total_m, rel=1e-9)
    # The flown chains honour each vehicle's own radius and speed.
    for v, route in enumerate(solve(problem).route_indices):
        if route:
            chain = model.route_chain(v, route)
            assert all(p.turn_radius_m == vehicles[v].turn_radius_m for p in chain.paths)
            times = np.array(model.arrival_times_s(v, route))
            np.testing.assert_allclose(
                chain.positions_at_times(times, vehicles[v].speed_mps),
                model.target_xy[list(route)],
                atol=1e-6,
            )


def test_single_target_has_no_arrival_pair_and_single_flyer_no_collision_pair():
    problem = random_problem(3, 3, 1, CostWeights.combined())
    r = solve(problem, metrics=True)
    assert r.optimal and r.cost.arrival_m == 0.0 and r.cost.collision_m == 0.0
    assert r.cost.min_arrival_gap_s == math.inf and r.cost.min_separation_m == math.inf
    assert r.cost.minmax_m == pytest.approx(float(AllocationModel(problem).dist_vt.min()))


def test_model_separation_lies_in_the_certified_bracket_of_the_flown_chains():
    problem = random_problem(17, 3, 6, CostWeights.collision(1.0e8))
    model = AllocationModel(problem)
    routes = solve(problem, model=model).route_indices
    flying = [v for v, r in enumerate(routes) if r]
    brackets = []
    for a, b in itertools.combinations(flying, 2):
        res = min_separation(
            model.route_chain(a, routes[a]), problem.vehicles[a].speed_mps,
            model.route_chain(b, routes[b]), problem.vehicles[b].speed_mps,
            step_s=problem.separation_step_s,
        )
        brackets.append(res)
    assert len(brackets) >= 1
    lower = min(r.lower_bound_m for r in brackets)
    upper = min(r.distance_m for r in brackets)
    sampled = model.min_separation_m(routes)
    speed_sum = 2 * 13.0
    assert lower - 1e-9 <= sampled <= upper + speed_sum * problem.separation_step_s / 2 + 1e-9
