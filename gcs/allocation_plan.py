"""The task allocation's planning: a validated request solved by the branch and bound
(`guidance.allocation_search.solve`, seed eq 5.14) within its time limit, and the reply
payload of the plan.

Targets beyond every vehicle's ``max_range_m`` give a *partial* plan: they are listed under
``unassigned`` with the reason and the rest is allocated; if none is reachable the request is
refused.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from gcs.allocation_request import AllocationRequest
from guidance.allocation_cost import AllocationModel
from guidance.allocation_problem import AllocationProblem, AllocationResult
from guidance.allocation_search import solve
from vision.geodesy import GeodeticOrigin


@dataclass(frozen=True)
class PlannedRoute:
    """One vehicle's share: target ids in visiting order, straight (J2) and Dubins lengths,
    planned arrival times (s from the plan's start)."""

    system_id: int
    target_ids: tuple[str, ...]
    straight_m: float
    dubins_m: float
    arrival_s: tuple[float, ...]


@dataclass(frozen=True)
class AllocationPlan:
    """The answer to a request: routes, targets left out (id -> reason), solver result."""

    request: AllocationRequest
    routes: tuple[PlannedRoute, ...]
    unassigned: Mapping[str, str]
    result: AllocationResult

    @property
    def partial(self) -> bool:
        return bool(self.unassigned)

    def route_of(self, system_id: int) -> PlannedRoute:
        for route in self.routes:
            if route.system_id == system_id:
                return route
        raise ValueError(f"vehicle {system_id} is not in the plan")


def plan_allocation(request: AllocationRequest) -> AllocationPlan:
    """Solve `request` (seed eq 5.14 by branch and bound, `guidance.allocation_search.solve`) within
    its time limit. Targets no vehicle can reach within max_range_m are left out and listed;
    ValueError (naming the problem) when nothing can be allocated."""
    vehicles = tuple(v.as_vehicle() for v in request.vehicles)
    unassigned: dict[str, str] = {}
    reachable = []
    for target in request.targets:
        if any(math.hypot(target.north_m - v.north_m, target.east_m - v.east_m)
               <= v.max_range_m for v in vehicles):
            reachable.append(target)
        else:
            unassigned[target.id] = "beyond every vehicle's max_range_m"
    if not reachable:
        raise ValueError(f"no target is within any vehicle's max_range_m "
                         f"({len(request.targets)} targets unreachable)")
    problem = AllocationProblem(vehicles, tuple(reachable), request.weights)
    model = AllocationModel(problem)
    result = solve(problem, time_limit_s=request.time_limit_s, model=model, metrics=True)
    routes = []
    for index, pose in enumerate(request.vehicles):
        indices = result.route_indices[index]
        dubins = model.route_chain(index, indices).length_m if indices else 0.0
        routes.append(PlannedRoute(pose.system_id, result.routes[index],
                                   model.route_length_m(index, indices), float(dubins),
                                   model.arrival_times_s(index, indices)))
    return AllocationPlan(request, tuple(routes), unassigned, result)


def _finite_or_none(value: float | None) -> float | None:
    return value if value is not None and math.isfinite(value) else None


def plan_payload(plan: AllocationPlan) -> dict[str, Any]:
    """The reply's ``result`` object for a plan (JSON-ready: inf and NaN become None)."""
    r = plan.result
    return {
        "assignment": [{"system_id": p.system_id, "targets": list(p.target_ids),
                        "straight_m": p.straight_m, "dubins_m": p.dubins_m,
                        "arrival_s": list(p.arrival_s)} for p in plan.routes],
        "unassigned": [{"target": t, "reason": why} for t, why in plan.unassigned.items()],
        "partial": plan.partial,
        "optimal": r.optimal,
        "stop_reason": r.stop_reason,
        "cost_m": _finite_or_none(r.cost.total_m),
        "minmax_m": _finite_or_none(r.cost.minmax_m),
        "lower_bound_m": _finite_or_none(r.lower_bound_m),
        "gap_pct": _finite_or_none(r.gap_pct),
        "planned_min_separation_m": _finite_or_none(r.cost.min_separation_m),
        "planned_min_arrival_gap_s": _finite_or_none(r.cost.min_arrival_gap_s),
        "nodes_expanded": r.nodes_expanded,
        "solve_s": r.elapsed_s,
        "weights": {"beta_m3": plan.request.weights.beta_m3,
                    "gamma_m_s2": plan.request.weights.gamma_m_s2},
    }


def origin_payload(origin: GeodeticOrigin | None) -> dict[str, float] | None:
    """The reply's ``origin`` object: the frame's geodetic origin in degrees, or None."""
    if origin is None:
        return None
    return {"latitude_deg": math.degrees(origin.lat_rad),
            "longitude_deg": math.degrees(origin.lon_rad), "altitude_m": origin.alt_m}
