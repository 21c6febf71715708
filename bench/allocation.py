"""Task allocation Monte Carlo of seed 5.5-5.6, checked against brute force and OR-Tools.

Each run draws 3 vehicles (position and heading) and 7 targets uniformly on a 3000 ft square
and solves it to optimality with the four costs of the seed: min-max (eq 5.1), collision
(eq 5.12, beta = 1e6 ft^3), arrival time (eq 5.13 with its erratum, gamma = 15000 ft^3 on gaps
in feet flown, see guidance.allocation_problem) and combined (eq 5.14).  Vehicles fly 13 m/s with a
30 m turn radius (the seed gives neither).  Printed beside the seed's figures:

* separation / arrival-gap increase and min-max increase of each cost over the min-max run,
  as the mean of the per-run percentages (the seed's "average increase") and the median;
* the anytime search at a 0.1 s budget (and stopped after its first node) as the gap to the
  optimum, for every cost;
* the branch and bound against exact enumeration (vectorised for min-max, pruned full-cost
  enumeration for the others): must agree on every run and cost;
* Google OR-Tools routing (guided local search, 0.1 s) on the min-max objective: time and gap;
* the same min-max comparison on 4 vehicles x 12 targets, where enumeration is out of reach and
  the unbounded branch and bound gives the optimum.

Runs are spread over Dask (flighttest/task_map.py): a local process cluster by default, an
existing scheduler with --scheduler ADDRESS, in-process with --workers 0.

    .venv/bin/python bench/allocation.py [--instances 100] [--large-instances 20] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flighttest.task_map import map_tasks
from gcs.progress import progress_bar
from guidance.allocation_bruteforce import bruteforce, minmax_bruteforce
from guidance.allocation_cost import AllocationModel
from guidance.allocation_problem import (
    FOOT_M,
    SEED_SPEED_MPS,
    AllocationProblem,
    CostWeights,
    Routes,
    Target,
    Vehicle,
)
from guidance.allocation_search import solve

COSTS = ("minmax", "collision", "arrival", "combined")
SEED = {
    "collision_separation": 90.0,
    "collision_minmax": 0.8,
    "arrival_gap": 133.0,
    "arrival_minmax": 0.06,
    "combined_minmax": 0.64,
}


def make_problem(spec: dict[str, Any]) -> AllocationProblem:
    """The run's instance: uniform positions and headings, seeded by (seed, kind, index)."""
    key = [spec["seed"], spec["n_vehicles"], spec["n_targets"], spec["index"]]
    rng = np.random.default_rng(key)
    side = spec["side_m"]
    vehicles = tuple(
        Vehicle(
            f"uav{i}",
            float(rng.uniform(0, side)),
            float(rng.uniform(0, side)),
            float(rng.uniform(-math.pi, math.pi)),
            spec["speed_mps"],
            spec["turn_radius_m"],
        )
        for i in range(spec["n_vehicles"])
    )
    targets = tuple(
        Target(f"tgt{j}", float(rng.uniform(0, side)), float(rng.uniform(0, side)))
        for j in range(spec["n_targets"])
    )
    return AllocationProblem(vehicles, targets)


def weights_for(cost: str, spec: dict[str, Any]) -> CostWeights:
    beta = spec["beta_m3"] if cost in ("collision", "combined") else 0.0
    gamma = spec["gamma_m_s2"] if cost in ("arrival", "combined") else 0.0
    return CostWeights(beta_m3=beta, gamma_m_s2=gamma)


def ortools_minmax(model: AllocationModel, time_limit_s: float) -> Routes:
    """OR-Tools routing on the min-max distance: open routes from each start, span cost."""
    from ortools.constraint_solver import pywrapcp, routing_enums_pb2

    n_t, n_v = model.n_targets, model.n_vehicles
    end = n_t + n_v
    scale = 1000.0  # millimetres: OR-Tools wants integer arc costs
    dist = np.zeros((end + 1, end + 1))
    dist[:n_t, :n_t] = model.dist_tt
    dist[n_t:end, :n_t] = model.dist_vt
    dist[:n_t, n_t:end] = 1e9  # never fly back to a start
    dist[n_t:end, n_t:end] = 1e9
    arc = np.rint(dist * scale).astype(np.int64).tolist()
    manager = pywrapcp.RoutingIndexManager(end + 1, n_v, [n_t + v for v in range(n_v)], [end] * n_v)
    routing = pywrapcp.RoutingModel(manager)

    def transit(i: int, j: int) -> int:
        return int(arc[manager.IndexToNode(i)][manager.IndexToNode(j)])

    cb = routing.RegisterTransitCallback(transit)
    routing.SetArcCostEvaluatorOfAllVehicles(cb)
    routing.AddDimension(cb, 0, int(1e12), True, "distance")
    routing.GetDimensionOrDie("distance").SetGlobalSpanCostCoefficient(100)
    params = pywrapcp.DefaultRoutingSearchParameters()
    params.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PATH_CHEAPEST_ARC
    params.local_search_metaheuristic = (
        routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH
    )
    params.time_limit.FromMilliseconds(round(time_limit_s * 1000))
    solution = routing.SolveWithParameters(params)
    if solution is None:
        raise RuntimeError("OR-Tools found no solution")
    routes = []
    for v in range(n_v):
        idx, route = routing.Start(v), []
        while not routing.IsEnd(idx):
            node = manager.IndexToNode(idx)
            if node < n_t:
                route.append(node)
            idx = solution.Value(routing.NextVar(idx))
        routes.append(tuple(route))
    return tuple(routes)


def pct(new: float, base: float) -> float | None:
    if not (math.isfinite(new) and math.isfinite(base)) or base <= 0.0:
        return None
    return 100.0 * (new / base - 1.0)


def run_small(spec: dict[str, Any]) -> dict[str, Any]:
    """One seed-size run: every cost exact, checked, time-limited; OR-Tools on min-max."""
    base = make_problem(spec)
    out: dict[str, Any] = {"costs": {}}
    for cost in COSTS:
        problem = replace(base, weights=weights_for(cost, spec))
        t0 = time.perf_counter()
        exact = solve(problem, metrics=True)
        solve_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        if cost == "minmax":
            reference = minmax_bruteforce(problem)[0]
            agrees = math.isclose(reference, exact.cost.minmax_m, rel_tol=1e-9)
        else:
            reference = bruteforce(problem, stop_at_minmax=True)[1].total_m
            agrees = math.isclose(reference, exact.cost.total_m, rel_tol=1e-9)
        bf_s = time.perf_counter() - t0
        timed = solve(problem, time_limit_s=spec["budget_s"])
        timed_cpu = solve(problem, time_limit_s=spec["budget_s"], clock=time.process_time)
        first = solve(problem, max_nodes=1)
        out["costs"][cost] = {
            "minmax_m": exact.cost.minmax_m,
            "total_m": exact.cost.total_m,
            "separation_m": exact.cost.min_separation_m,
            "gap_s": exact.cost.min_arrival_gap_s,
            "solve_s": solve_s,
            "nodes": exact.nodes_expanded,
            "optimal": exact.optimal,
            "bruteforce_s": bf_s,
            "agrees": agrees,
            "timed_gap_pct": pct(timed.cost.total_m, exact.cost.total_m),
            "timed_cpu_gap_pct": pct(timed_cpu.cost.total_m, exact.cost.total_m),
            "first_node_gap_pct": pct(first.cost.total_m, exact.cost.total_m),
        }
    out["sweep"] = {}
    for label, beta, gamma in spec["sweep"]:
        r = solve(replace(base, weights=CostWeights(beta, gamma)), metrics=True)
        out["sweep"][label] = {
            "minmax_m": r.cost.minmax_m,
            "separation_m": r.cost.min_separation_m,
            "gap_s": r.cost.min_arrival_gap_s,
        }
    out.update(_ortools_figures(base, spec, out["costs"]["minmax"]["minmax_m"]))
    return out


def run_large(spec: dict[str, Any]) -> dict[str, Any]:
    """One larger run on the min-max cost: exact, time-limited, first node, OR-Tools."""
    problem = make_problem(spec)
    t0 = time.perf_counter()
    exact = solve(problem)
    solve_s = time.perf_counter() - t0
    timed = solve(problem, time_limit_s=spec["budget_s"])
    timed_cpu = solve(problem, time_limit_s=spec["budget_s"], clock=time.process_time)
    first = solve(problem, max_nodes=1)
    out = {
        "solve_s": solve_s,
        "nodes": exact.nodes_expanded,
        "timed_gap_pct": pct(timed.cost.minmax_m, exact.cost.minmax_m),
        "timed_cpu_gap_pct": pct(timed_cpu.cost.minmax_m, exact.cost.minmax_m),
        "first_node_gap_pct": pct(first.cost.minmax_m, exact.cost.minmax_m),
    }
    out.update(_ortools_figures(problem, spec, exact.cost.minmax_m))
    return out


def _ortools_figures(
    problem: AllocationProblem, spec: dict[str, Any], optimum: float
) -> dict[str, Any]:
    model = AllocationModel(problem)
    t0 = time.perf_counter()
    routes = ortools_minmax(model, spec["budget_s"])
    return {
        "ortools_s": time.perf_counter() - t0,
        "ortools_gap_pct": pct(model.minmax_m(routes), optimum),
    }


def _mean(values: list[float | None]) -> float | None:
    """Mean of the defined values; None (JSON null, never NaN) when there are none."""
    vals = [v for v in values if v is not None]
    return float(statistics.fmean(vals)) if vals else None


def _median(values: list[float | None]) -> float | None:
    vals = [v for v in values if v is not None]
    return float(statistics.median(vals)) if vals else None


def _f(value: float | None, spec: str) -> str:
    return "n/a" if value is None else format(value, spec)


def _ms(seconds: float | None) -> float | None:
    return None if seconds is None else 1e3 * seconds


def _increase(runs: list[dict[str, Any]], cost: str, field: str) -> list[float | None]:
    return [pct(r["costs"][cost][field], r["costs"]["minmax"][field]) for r in runs]


def summarise(small: list[dict[str, Any]], large: list[dict[str, Any]]) -> dict[str, Any]:
    def inc(cost: str, field: str) -> tuple[float | None, float | None]:
        values = _increase(small, cost, field)
        return _mean(values), _median(values)

    def per_cost(key: str, agg: Any) -> dict[str, float | None]:
        return {c: agg([r["costs"][c][key] for r in small]) for c in COSTS}

    figures: dict[str, Any] = {
        "instances": len(small),
        "collision": {
            "separation_increase_pct": inc("collision", "separation_m")[0],
            "separation_increase_median_pct": inc("collision", "separation_m")[1],
            "minmax_increase_pct": inc("collision", "minmax_m")[0],
        },
        "arrival": {
            "gap_increase_pct": inc("arrival", "gap_s")[0],
            "gap_increase_median_pct": inc("arrival", "gap_s")[1],
            "minmax_increase_pct": inc("arrival", "minmax_m")[0],
        },
        "combined": {
            "separation_increase_pct": inc("combined", "separation_m")[0],
            "gap_increase_pct": inc("combined", "gap_s")[0],
            "minmax_increase_pct": inc("combined", "minmax_m")[0],
        },
        "anytime_0_1s": {
            "gap_to_optimum_pct": _mean(
                [r["costs"][c]["timed_gap_pct"] for r in small for c in COSTS]
            ),
            "max_gap_to_optimum_pct": max(
                (r["costs"][c]["timed_gap_pct"] or 0.0) for r in small for c in COSTS
            ),
            "cpu_clock_gap_to_optimum_pct": _mean(
                [r["costs"][c]["timed_cpu_gap_pct"] for r in small for c in COSTS]
            ),
            "by_cost_gap_pct": per_cost("timed_gap_pct", _mean),
            "first_node_gap_pct": per_cost("first_node_gap_pct", _mean),
        },
        "bruteforce_agrees": all(r["costs"][c]["agrees"] for r in small for c in COSTS),
        "ortools": {
            "time_s": _mean([r["ortools_s"] for r in small]),
            "gap_pct": _mean([r["ortools_gap_pct"] for r in small]),
            "max_gap_pct": max(r["ortools_gap_pct"] or 0.0 for r in small),
        },
        "bnb_exact_median_ms": {c: _ms(v) for c, v in per_cost("solve_s", _median).items()},
        "bnb_exact_max_ms": {c: _ms(v) for c, v in per_cost("solve_s", max).items()},
        "bnb_nodes_median": per_cost("nodes", _median),
        "bruteforce_median_ms": {
            c: _ms(v) for c, v in per_cost("bruteforce_s", _median).items()
        },
    }
    figures["weight_sweep"] = {}
    for label in small[0]["sweep"]:
        entry = {}
        for field, name in (
            ("separation_m", "separation"),
            ("gap_s", "gap"),
            ("minmax_m", "minmax"),
        ):
            values = [pct(r["sweep"][label][field], r["costs"]["minmax"][field]) for r in small]
            entry[f"{name}_increase_pct"] = _mean(values)
            entry[f"{name}_increase_median_pct"] = _median(values)
        figures["weight_sweep"][label] = entry
    if large:
        figures["large_4x12"] = {
            "instances": len(large),
            "bnb_exact_median_ms": _ms(_median([r["solve_s"] for r in large])),
            "bnb_exact_max_ms": 1e3 * max(r["solve_s"] for r in large),
            "bnb_nodes_median": _median([r["nodes"] for r in large]),
            "bnb_0_1s_gap_pct": _mean([r["timed_gap_pct"] for r in large]),
            "bnb_0_1s_max_gap_pct": max(r["timed_gap_pct"] or 0.0 for r in large),
            "bnb_0_1s_cpu_clock_gap_pct": _mean([r["timed_cpu_gap_pct"] for r in large]),
            "bnb_first_node_gap_pct": _mean([r["first_node_gap_pct"] for r in large]),
            "ortools": {
                "time_s": _mean([r["ortools_s"] for r in large]),
                "gap_pct": _mean([r["ortools_gap_pct"] for r in large]),
                "max_gap_pct": max(r["ortools_gap_pct"] or 0.0 for r in large),
            },
        }
    return figures


def print_table(f: dict[str, Any]) -> None:
    rows = [
        ("collision: separation increase %", SEED["collision_separation"],
         f["collision"]["separation_increase_pct"],
         f["collision"]["separation_increase_median_pct"]),
        ("collision: min-max increase %", SEED["collision_minmax"],
         f["collision"]["minmax_increase_pct"], None),
        ("arrival: gap increase %", SEED["arrival_gap"], f["arrival"]["gap_increase_pct"],
         f["arrival"]["gap_increase_median_pct"]),
        ("arrival: min-max increase %", SEED["arrival_minmax"],
         f["arrival"]["minmax_increase_pct"], None),
        ("combined: separation increase %", None, f["combined"]["separation_increase_pct"], None),
        ("combined: gap increase %", None, f["combined"]["gap_increase_pct"], None),
        ("combined: min-max increase %", SEED["combined_minmax"],
         f["combined"]["minmax_increase_pct"], None),
        ("anytime 0.1 s: gap to optimum %", None, f["anytime_0_1s"]["gap_to_optimum_pct"], None),
    ]
    print(f"{f['instances']} runs, 3 vehicles x 7 targets, 3000 ft square")
    print(f"{'figure':36s} {'seed':>8s} {'ours':>10s} {'median':>10s}")
    for name, seed, ours, med in rows:
        seed_s = "-" if seed is None else f"{seed:+.2f}"
        med_s = "" if med is None else _f(med, "+.2f")
        print(f"{name:36s} {seed_s:>8s} {_f(ours, '+.2f'):>10s} {med_s:>10s}")
    for label, e in f["weight_sweep"].items():
        print(
            f"sweep {label:24s} separation {_f(e['separation_increase_pct'], '+8.2f')} % "
            f"(median {_f(e['separation_increase_median_pct'], '+.2f')}), gap "
            f"{_f(e['gap_increase_pct'], '+8.2f')} % (median "
            f"{_f(e['gap_increase_median_pct'], '+.2f')}), min-max "
            f"{_f(e['minmax_increase_pct'], '+.3f')} %"
        )
    a = f["anytime_0_1s"]
    print(
        f"anytime 0.1 s wall clock: mean gap {_f(a['gap_to_optimum_pct'], '.4f')} % (max "
        f"{a['max_gap_to_optimum_pct']:.3f} %); 0.1 s of CPU: "
        f"{_f(a['cpu_clock_gap_to_optimum_pct'], '.4f')} %"
    )
    print(f"first-node (initial incumbent) gap %: {a['first_node_gap_pct']}")
    print(f"branch and bound == brute force on every run and cost: {f['bruteforce_agrees']}")
    print(f"B&B exact median ms: {f['bnb_exact_median_ms']}")
    print(f"B&B exact max ms:    {f['bnb_exact_max_ms']}")
    print(f"brute force median ms: {f['bruteforce_median_ms']}")
    o = f["ortools"]
    print(f"OR-Tools 0.1 s min-max 3x7: time {_f(o['time_s'], '.3f')} s, mean gap "
          f"{_f(o['gap_pct'], '.2f')} %, max {o['max_gap_pct']:.2f} %")
    if "large_4x12" in f:
        g = f["large_4x12"]
        print(f"4x12 ({g['instances']} runs): B&B exact median "
              f"{_f(g['bnb_exact_median_ms'], '.1f')} ms (max {g['bnb_exact_max_ms']:.1f}), "
              f"0.1 s gap {_f(g['bnb_0_1s_gap_pct'], '.3f')} % (max "
              f"{g['bnb_0_1s_max_gap_pct']:.3f} %, CPU clock "
              f"{_f(g['bnb_0_1s_cpu_clock_gap_pct'], '.3f')} %), first node gap "
              f"{_f(g['bnb_first_node_gap_pct'], '.2f')} %; OR-Tools 0.1 s gap "
              f"{_f(g['ortools']['gap_pct'], '.2f')} % (max {g['ortools']['max_gap_pct']:.2f} %)")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--instances", type=int, default=100, help="3x7 runs (seed: 100)")
    parser.add_argument("--large-instances", type=int, default=20, help="4x12 runs (0: none)")
    parser.add_argument("--seed", type=int, default=2009)
    parser.add_argument("--beta-ft3", type=float, default=1.0e6, help="seed eq 5.12 beta")
    parser.add_argument("--gamma-ft3", type=float, default=15000.0, help="seed eq 5.13 gamma")
    parser.add_argument("--map-ft", type=float, default=3000.0, help="side of the square map")
    parser.add_argument("--speed-mps", type=float, default=SEED_SPEED_MPS)
    parser.add_argument("--turn-radius-m", type=float, default=30.0)
    parser.add_argument("--budget-s", type=float, default=0.1, help="anytime / OR-Tools budget")
    parser.add_argument(
        "--sweep",
        default="10,100",
        help="extra runs with beta and gamma scaled by these factors, one cost at a time",
    )
    parser.add_argument("--scheduler", default=None, help="existing Dask scheduler address")
    parser.add_argument("--workers", type=int, default=2, help="local workers (0: in-process)")
    parser.add_argument("--json", action="store_true", help="print one JSON object last")
    args = parser.parse_args(argv)
    if args.instances < 1 or args.large_instances < 0:
        parser.error("--instances must be >= 1 and --large-instances >= 0")
    common: dict[str, Any] = {
        "seed": args.seed,
        "side_m": args.map_ft * FOOT_M,
        "speed_mps": args.speed_mps,
        "turn_radius_m": args.turn_radius_m,
        "beta_m3": args.beta_ft3 * FOOT_M**3,
        # Gaps in feet flown -> gaps in seconds: gamma / (V dt)^2 = (gamma / V^2) / dt^2.
        "gamma_m_s2": args.gamma_ft3 * FOOT_M**3 / args.speed_mps**2,
        "budget_s": args.budget_s,
    }
    factors = [float(x) for x in args.sweep.split(",") if x.strip()]
    common["sweep"] = [
        (f"beta x{k:g}", k * common["beta_m3"], 0.0) for k in factors
    ] + [(f"gamma x{k:g}", 0.0, k * common["gamma_m_s2"]) for k in factors]
    small_specs = [
        {**common, "index": i, "n_vehicles": 3, "n_targets": 7} for i in range(args.instances)
    ]
    large_specs = [
        {**common, "index": i, "n_vehicles": 4, "n_targets": 12}
        for i in range(args.large_instances)
    ]
    tasks = [("small", s) for s in small_specs] + [("large", s) for s in large_specs]
    with progress_bar(len(tasks), "allocation", args.json) as bar:
        results = map_tasks(_run_task, tasks, scheduler=args.scheduler, workers=args.workers,
                            on_result=lambda _i, _r: bar.update(1))
    small = [r for (kind, _), r in zip(tasks, results, strict=True) if kind == "small"]
    large = [r for (kind, _), r in zip(tasks, results, strict=True) if kind == "large"]
    figures = summarise(small, large)
    print_table(figures)
    if args.json:
        print(json.dumps(figures))


def _run_task(task: tuple[str, dict[str, Any]]) -> dict[str, Any]:
    kind, spec = task
    return run_small(spec) if kind == "small" else run_large(spec)


if __name__ == "__main__":
    main()
