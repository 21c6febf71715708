"""Multi-UAV target allocation: the problem, its cost weights and its answer (seed 5.3-5.4,
eq 5.1-5.14).

Problem.  V vehicles (pose, speed, turn radius) and T targets.  An assignment gives each
vehicle an ordered route of targets; every target is visited once.  The cost is

    J = J2 + J_CC + J_AT                                                     (eq 5.14)
    J2   = max_i R_i, R_i the route length of vehicle i                       (eq 5.1)
    J_CC = beta / min_{i != j} d_ij^2, d_ij the closest approach of i and j   (eq 5.12)
    J_AT = gamma / min_{a != b} |t_a - t_b|^2 over all target arrival times   (eq 5.13)

with the 5.13 erratum applied: t_ab is the gap between the arrival times at any two targets,
whichever vehicles visit them.  Costs are in metres, so beta is in m^3 and gamma in m s^2; the
seed's beta = 1e6 and gamma = 15000 are in feet and converted (`SEED_BETA_M3`,
`SEED_GAMMA_M_S2`).  A vehicle with an empty route does not fly and takes no part in J_CC (the
seed's planner "removes one of them from flight"); fewer than two flying vehicles give
J_CC = 0, fewer than two targets J_AT = 0; a zero separation or gap gives +inf, never NaN.

The geometry and the exact cost of an assignment are `guidance.allocation_cost`; the branch and
bound that minimises it is `guidance.allocation_search`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

IntArray = NDArray[np.int64]
Routes = tuple[tuple[int, ...], ...]
"""Target indices per vehicle, in problem order."""
T = TypeVar("T", str, int)

FOOT_M = 0.3048
SEED_BETA_M3 = 1.0e6 * FOOT_M**3
# The seed gives no speed; 13 m/s is the airspeed of its chapter 4 aircraft.
SEED_SPEED_MPS = 13.0
# gamma = 15000 only yields the seed's +0.06 % min-max change when arrival gaps are counted in
# feet flown (unit speed): gamma / (V dt)^2 with gamma in ft^3.  Read in seconds (15000 ft s^2)
# it dominates J2 (about +15 % on the same instances).  Converted for gaps in seconds at
# SEED_SPEED_MPS: gamma_m_s2 = 15000 ft^3 / V^2.
SEED_GAMMA_M_S2 = 15000.0 * FOOT_M**3 / SEED_SPEED_MPS**2
SEED_MAP_SIDE_M = 3000.0 * FOOT_M
# Held-Karp tables hold V * 2^T * T floats; 16 targets is 8 MiB per vehicle.
MAX_TARGETS = 16
# The collision and arrival costs enumerate the orders of each route's set: 9! = 362,880.
MAX_ORDERED_SET = 9


def repeated(ids: Sequence[T]) -> list[T]:
    """The ids that occur more than once in `ids`, sorted, each once."""
    return sorted({i for i in ids if ids.count(i) > 1})


def _finite(owner: str, **values: float) -> None:
    for name, value in values.items():
        if not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ValueError(f"{owner}.{name} must be a finite number, got {value!r}")


@dataclass(frozen=True)
class Vehicle:
    """A vehicle: id, start pose (NED, heading from north), speed, turn radius, range.

    max_range_m bounds the straight-line route length (the J2 metric); inf means unlimited.
    """

    id: str
    north_m: float
    east_m: float
    heading_rad: float
    speed_mps: float
    turn_radius_m: float = 30.0
    max_range_m: float = math.inf

    def __post_init__(self) -> None:
        if not self.id:
            raise ValueError("Vehicle.id must be a non-empty string")
        _finite(
            f"Vehicle {self.id!r}",
            north_m=self.north_m,
            east_m=self.east_m,
            heading_rad=self.heading_rad,
            speed_mps=self.speed_mps,
            turn_radius_m=self.turn_radius_m,
        )
        if self.speed_mps <= 0.0 or self.turn_radius_m <= 0.0:
            raise ValueError(f"Vehicle {self.id!r}: speed_mps and turn_radius_m must be > 0")
        if math.isnan(self.max_range_m) or self.max_range_m <= 0.0:
            raise ValueError(f"Vehicle {self.id!r}: max_range_m must be > 0 (inf = unlimited)")


@dataclass(frozen=True)
class Target:
    """A target to visit: id and NED position."""

    id: str
    north_m: float
    east_m: float

    def __post_init__(self) -> None:
        if not self.id:
            raise ValueError("Target.id must be a non-empty string")
        _finite(f"Target {self.id!r}", north_m=self.north_m, east_m=self.east_m)


@dataclass(frozen=True)
class CostWeights:
    """beta (m^3) of the collision cost eq 5.12 and gamma (m s^2) of the arrival cost eq 5.13.

    Zero switches a term off; the class methods give the seed's four cost functions.
    """

    beta_m3: float = 0.0
    gamma_m_s2: float = 0.0

    def __post_init__(self) -> None:
        _finite("CostWeights", beta_m3=self.beta_m3, gamma_m_s2=self.gamma_m_s2)
        if self.beta_m3 < 0.0 or self.gamma_m_s2 < 0.0:
            raise ValueError("CostWeights: beta_m3 and gamma_m_s2 must be >= 0")

    @classmethod
    def minmax(cls) -> CostWeights:
        """J2 alone (eq 5.1)."""
        return cls()

    @classmethod
    def collision(cls, beta_m3: float = SEED_BETA_M3) -> CostWeights:
        """J2 + J_CC (eq 5.12) with the seed's beta by default."""
        return cls(beta_m3=beta_m3)

    @classmethod
    def arrival(cls, gamma_m_s2: float = SEED_GAMMA_M_S2) -> CostWeights:
        """J2 + J_AT (eq 5.13) with the seed's gamma by default."""
        return cls(gamma_m_s2=gamma_m_s2)

    @classmethod
    def combined(
        cls, beta_m3: float = SEED_BETA_M3, gamma_m_s2: float = SEED_GAMMA_M_S2
    ) -> CostWeights:
        """J2 + J_CC + J_AT (eq 5.14) with the seed's beta and gamma by default."""
        return cls(beta_m3=beta_m3, gamma_m_s2=gamma_m_s2)


@dataclass(frozen=True)
class AllocationProblem:
    """Vehicles, targets, cost weights and the separation sampling step (s)."""

    vehicles: tuple[Vehicle, ...]
    targets: tuple[Target, ...]
    weights: CostWeights = field(default_factory=CostWeights)
    separation_step_s: float = 0.1

    def __post_init__(self) -> None:
        object.__setattr__(self, "vehicles", tuple(self.vehicles))
        object.__setattr__(self, "targets", tuple(self.targets))
        if not self.vehicles:
            raise ValueError("AllocationProblem needs at least one vehicle")
        if not self.targets:
            raise ValueError("AllocationProblem needs at least one target")
        if len(self.targets) > MAX_TARGETS:
            raise ValueError(
                f"AllocationProblem supports at most {MAX_TARGETS} targets, "
                f"got {len(self.targets)}"
            )
        for kind, items in (("vehicle", self.vehicles), ("target", self.targets)):
            dupes = repeated([item.id for item in items])
            if dupes:
                raise ValueError(f"duplicate {kind} ids: {dupes}")
        _finite("AllocationProblem", separation_step_s=self.separation_step_s)
        if self.separation_step_s <= 0.0:
            raise ValueError("AllocationProblem.separation_step_s must be > 0")
        pts = np.array([[t.north_m, t.east_m] for t in self.targets])
        gaps = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1))
        np.fill_diagonal(gaps, np.inf)
        i, j = np.unravel_index(int(np.argmin(gaps)), gaps.shape)
        if gaps[i, j] < 1e-6:
            raise ValueError(
                f"targets {self.targets[i].id!r} and {self.targets[j].id!r} coincide: the "
                f"heading between them is undefined; merge them"
            )
        for t_idx, target in enumerate(self.targets):
            reach = [
                math.hypot(target.north_m - v.north_m, target.east_m - v.east_m) <= v.max_range_m
                for v in self.vehicles
            ]
            if not any(reach):
                raise ValueError(
                    f"target {target.id!r} (index {t_idx}) is beyond every vehicle's max_range_m"
                )


@dataclass(frozen=True)
class CostParts:
    """Cost terms of one assignment (m) and the two physical figures behind J_CC and J_AT.

    A figure is None when its weight is zero and it was not asked for (`solve(metrics=...)`);
    inf when it has no pair (one flying vehicle, one target).
    """

    minmax_m: float
    collision_m: float
    arrival_m: float
    min_separation_m: float | None
    min_arrival_gap_s: float | None

    @property
    def total_m(self) -> float:
        """J = J2 + J_CC + J_AT (eq 5.14)."""
        return self.minmax_m + self.collision_m + self.arrival_m


@dataclass(frozen=True)
class AllocationResult:
    """Best assignment found: routes (target ids per vehicle, in problem order) and its cost.

    lower_bound_m bounds the cost of every assignment; optimal means the search proved it
    (lower_bound_m == cost.total_m).  stop_reason is "optimal", "time_limit" or "node_limit".
    """

    vehicle_ids: tuple[str, ...]
    routes: tuple[tuple[str, ...], ...]
    route_indices: Routes
    cost: CostParts
    lower_bound_m: float
    optimal: bool
    nodes_expanded: int
    elapsed_s: float
    stop_reason: str

    def route_of(self, vehicle_id: str) -> tuple[str, ...]:
        """Target ids assigned to `vehicle_id`, in visiting order."""
        if vehicle_id not in self.vehicle_ids:
            raise ValueError(f"unknown vehicle id {vehicle_id!r}")
        return self.routes[self.vehicle_ids.index(vehicle_id)]

    @property
    def gap_pct(self) -> float:
        """Certified optimality gap of the returned cost, percent of the lower bound."""
        if self.lower_bound_m <= 0.0:
            return 0.0 if self.cost.total_m <= 0.0 else math.inf
        return 100.0 * (self.cost.total_m - self.lower_bound_m) / self.lower_bound_m
