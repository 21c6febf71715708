"""Multi-UAV target allocation by best-first branch and bound (seed 5.3-5.4, eq 5.1-5.14).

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

Path model (the rule used consistently everywhere).  J2 and the ranges use straight-line route
lengths from each vehicle's position (the min-max distance of the seed's ref [75]); they are a
lower bound on the flown Dubins length.  The flown path, which sets the arrival times and the
separations, is a chain of shortest Dubins paths with turn radius R: the vehicle leaves its
start with its own heading, leaves every target pointing at the next target, and arrives at
its last target along the chord from the previous point.  So a leg a -> b is fixed by the triple
(a, b, next after b), and all legs are precomputed in one vectorised Dubins evaluation.
Separations are sampled every `separation_step_s`, certified within (V_i + V_j) h / 2 (see
`guidance.separation`), and counted only while both vehicles fly.

Search.  The tree follows the seed: the root has no assignment and each edge assigns the next
target (in a fixed order, hardest to reach first) to one vehicle, so a node at depth k is a
partition of the first k targets.  For a set S the best route order and its length C_i(S) come
from an exact Held-Karp table built once with numpy, so a partition leaf already carries its
optimal J2.  The node bound is

    LB = max( max_i C_i(S_i),  max_{j unassigned} min_i C_i(S_i + {j}) )
         + beta / (min distance between the starts of vehicles with S_i non-empty)^2,

admissible because C_i is monotone in S (triangle inequality: shortcutting a target never
lengthens a route), each unassigned target must join some vehicle, a flying pair is never
farther apart than at t = 0, and J_AT >= 0.  J_CC and J_AT are not monotone as routes grow:
appending a target turns the heading at the previous last target, which reshapes its last leg
and moves its arrival time, so an extended route can have a larger separation or gap than its
prefix (and a partition node has no route order yet).  They are therefore only bounded by the
valid values above (0 for J_AT) and evaluated exactly at the leaves: when the weights are
non-zero a partition leaf expands into its route orders (all orderings, kept only while their
J2 beats the incumbent), each keyed by J2 + J_AT + that start-distance bound and queued as one
lazily consumed sorted batch, and J_CC is sampled only when a candidate reaches the top of the
queue.  The smallest key in the queue is a global lower bound: the search stops, optimal, as
soon as it is not below the incumbent.

Anytime.  The incumbent starts as the better of a greedy partition and a best-bound dive, each
polished by moves and swaps on the Held-Karp table; every 8th popped node is also completed by
a dive, so the incumbent keeps improving while best-first works high in the tree.  It never
gets worse.  A `time_limit_s` (read
through the injected `clock`, which defaults to time.perf_counter at this public edge only) or
a `max_nodes` budget stops the search with the incumbent and the queue's lower bound; a node
budget makes runs reproducible.
"""

from __future__ import annotations

import heapq
import itertools
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from guidance.dubins import (
    WORDS,
    DubinsChain,
    DubinsPath,
    DubinsWord,
    Pose,
    poses_on_segments,
    segment_table,
    shortest_dubins_batch,
)
from vision.frames import FloatArray

IntArray = NDArray[np.int64]
Routes = tuple[tuple[int, ...], ...]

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
# How often (in popped nodes) the clock is read: reading it costs as much as a node.
_CLOCK_EVERY = 32
# How often (in popped partition nodes) a greedy dive completes the popped node into a leaf.
_DIVE_EVERY = 8
_COST_EPS = 1e-9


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
            ids = [item.id for item in items]
            dupes = sorted({i for i in ids if ids.count(i) > 1})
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


@dataclass(frozen=True)
class OrderTable:
    """All visiting orders of one vehicle's target set, shortest straight route first.

    lengths_m (n,), orders (n, s) target indices, arrival_s (n, s) Dubins arrival times.
    """

    lengths_m: FloatArray
    orders: IntArray
    arrival_s: FloatArray


@lru_cache(maxsize=32)
def _permutations(n: int) -> IntArray:
    return np.array(list(itertools.permutations(range(n))), dtype=np.int64).reshape(-1, n)


class AllocationModel:
    """Precomputed geometry of one problem and the exact cost of any assignment.

    Routes are tuples of target indices per vehicle (problem order).  Shared by the branch and
    bound, the brute-force enumeration and the benchmark so that all of them score identically.
    """

    def __init__(self, problem: AllocationProblem) -> None:
        self.problem = problem
        veh = problem.vehicles
        self.n_vehicles = len(veh)
        self.n_targets = len(problem.targets)
        self.vehicle_xy = np.array([[v.north_m, v.east_m] for v in veh], dtype=np.float64)
        self.target_xy = np.array(
            [[t.north_m, t.east_m] for t in problem.targets], dtype=np.float64
        )
        self.speed = np.array([v.speed_mps for v in veh], dtype=np.float64)
        self.max_range = np.array([v.max_range_m for v in veh], dtype=np.float64)
        d_tt = self.target_xy[:, None, :] - self.target_xy[None, :, :]
        d_vt = self.target_xy[None, :, :] - self.vehicle_xy[:, None, :]
        self.dist_tt: FloatArray = np.hypot(d_tt[..., 0], d_tt[..., 1])
        self.dist_vt: FloatArray = np.hypot(d_vt[..., 0], d_vt[..., 1])
        self._dtt = self.dist_tt.tolist()
        self._dvt = self.dist_vt.tolist()
        self._dp = self._held_karp()
        cost = np.min(self._dp, axis=2)
        cost[:, 0] = 0.0
        cost[cost > self.max_range[:, None] * (1.0 + 1e-12)] = np.inf
        self.subset_cost: FloatArray = cost
        dvv = self.vehicle_xy[:, None, :] - self.vehicle_xy[None, :, :]
        self.dist_vv: FloatArray = np.hypot(dvv[..., 0], dvv[..., 1])
        self._legs_ready = False
        self._arrival_cache: dict[tuple[int, tuple[int, ...]], tuple[float, ...]] = {}
        self._sample_cache: dict[tuple[int, tuple[int, ...]], FloatArray] = {}
        self._order_cache: dict[tuple[int, int], OrderTable] = {}

    # ----- min-max distance (eq 5.1) -----

    def _held_karp(self) -> FloatArray:
        """dp[v, S, j]: shortest straight route from vehicle v through set S ending at j.

        Built layer by layer (|S| = 2 .. T), every (set, last target) pair of a layer in one
        array operation; stored set-major so that the gather of predecessor sets is
        contiguous, and returned as a (V, 2^T, T) view.
        """
        n_t, n_v = self.n_targets, self.n_vehicles
        full = 1 << n_t
        dp = np.full((full, n_v, n_t), np.inf)
        for j in range(n_t):
            dp[1 << j, :, j] = self.dist_vt[:, j]
        masks = np.arange(full, dtype=np.int64)
        members = (masks[:, None] >> np.arange(n_t)[None, :]) & 1
        popcount = members.sum(axis=1)
        step_into = self.dist_tt.T  # step_into[k, j]: from j to k
        for size in range(2, n_t + 1):
            layer = masks[popcount == size]
            set_idx, last = np.nonzero(members[layer])
            mask = layer[set_idx]
            prev = mask ^ (1 << last)
            dp[mask, :, last] = np.min(dp[prev] + step_into[last][:, None, :], axis=2)
        out: FloatArray = dp.transpose(1, 0, 2)
        return out

    def best_order(self, vehicle: int, mask: int) -> tuple[int, ...]:
        """Target indices of set `mask` in the order of the shortest straight route."""
        order: list[int] = []
        dp = self._dp[vehicle]
        if mask == 0:
            return ()
        j = int(np.argmin(dp[mask]))
        while True:
            order.append(j)
            prev = mask ^ (1 << j)
            if prev == 0:
                break
            cand = dp[prev] + self.dist_tt[:, j]
            mask, j = prev, int(np.argmin(cand))
        return tuple(reversed(order))

    def route_length_m(self, vehicle: int, route: Sequence[int]) -> float:
        """Straight-line length of a route from the vehicle's position."""
        if not route:
            return 0.0
        total = self._dvt[vehicle][route[0]]
        for a, b in itertools.pairwise(route):
            total += self._dtt[a][b]
        return float(total)

    def minmax_m(self, routes: Routes) -> float:
        """J2 (eq 5.1): the longest straight-line route; inf if one exceeds its range."""
        worst = 0.0
        for v, route in enumerate(routes):
            length = self.route_length_m(v, route)
            if length > self.max_range[v] * (1.0 + 1e-12):
                return math.inf
            worst = max(worst, length)
        return worst

    def order_table(self, vehicle: int, mask: int) -> OrderTable:
        """Every visiting order of set `mask` for `vehicle`, sorted by straight length.

        Orders longer than the vehicle's range are dropped.  Cached per (vehicle, mask).
        """
        key = (vehicle, mask)
        cached = self._order_cache.get(key)
        if cached is not None:
            return cached
        members = [j for j in range(self.n_targets) if mask >> j & 1]
        if len(members) > MAX_ORDERED_SET:
            raise ValueError(
                f"a route of {len(members)} targets has too many orders to enumerate for the "
                f"collision and arrival costs (at most {MAX_ORDERED_SET})"
            )
        if not members:
            table = OrderTable(np.zeros(1), np.zeros((1, 0), np.int64), np.zeros((1, 0)))
            self._order_cache[key] = table
            return table
        perms = np.array(members, dtype=np.int64)[_permutations(len(members))]
        lengths = self.dist_vt[vehicle, perms[:, 0]]
        if perms.shape[1] > 1:
            lengths = lengths + self.dist_tt[perms[:, :-1], perms[:, 1:]].sum(axis=1)
        keep = np.nonzero(lengths <= self.max_range[vehicle] * (1.0 + 1e-12))[0]
        keep = keep[np.argsort(lengths[keep], kind="stable")]
        perms, lengths = perms[keep], lengths[keep]
        self._ensure_legs()
        nxt = np.concatenate(
            [perms[:, 1:], np.full((perms.shape[0], 1), self.n_targets, np.int64)], axis=1
        )
        legs = np.empty(perms.shape)
        legs[:, 0] = self._vt[0][vehicle, perms[:, 0], nxt[:, 0]]
        legs[:, 1:] = self._tt[vehicle][0][perms[:, :-1], perms[:, 1:], nxt[:, 1:]]
        table = OrderTable(lengths, perms, np.cumsum(legs, axis=1) / self.speed[vehicle])
        self._order_cache[key] = table
        return table

    # ----- Dubins legs, arrival times (eq 5.13) and separations (eq 5.2-5.12) -----

    def _ensure_legs(self) -> None:
        """Shortest Dubins leg for every (from, to, next-after-to) triple, vectorised."""
        if self._legs_ready:
            return
        n_t, n_v = self.n_targets, self.n_vehicles
        txy, vxy = self.target_xy, self.vehicle_xy
        head_tt = np.arctan2(txy[None, :, 1] - txy[:, None, 1], txy[None, :, 0] - txy[:, None, 0])
        head_vt = np.arctan2(txy[None, :, 1] - vxy[:, None, 1], txy[None, :, 0] - vxy[:, None, 0])
        radius = np.array([v.turn_radius_m for v in self.problem.vehicles])
        # Target legs a -> b, then c (index n_t = b is the last target).
        a, b, c = np.meshgrid(np.arange(n_t), np.arange(n_t), np.arange(n_t + 1), indexing="ij")
        end_head = np.where(c < n_t, head_tt[b, np.minimum(c, n_t - 1)], head_tt[a, b])
        start = np.stack([txy[a, 0], txy[a, 1], head_tt[a, b]], -1).reshape(-1, 3)
        end = np.stack([txy[b, 0], txy[b, 1], end_head], -1).reshape(-1, 3)
        # Target legs are flown by any vehicle; with per-vehicle radii they are per vehicle.
        by_radius = {
            r: self._leg_table(start, end, float(r), (n_t, n_t, n_t + 1))
            for r in sorted(set(radius.tolist()))
        }
        self._tt = [by_radius[float(r)] for r in radius]
        vv, b2, c2 = np.meshgrid(
            np.arange(n_v), np.arange(n_t), np.arange(n_t + 1), indexing="ij"
        )
        end_head = np.where(c2 < n_t, head_tt[b2, np.minimum(c2, n_t - 1)], head_vt[vv, b2])
        poses = np.array(
            [[v.north_m, v.east_m, v.heading_rad] for v in self.problem.vehicles]
        )
        start = poses[vv].reshape(-1, 3)
        end = np.stack([txy[b2, 0], txy[b2, 1], end_head], -1).reshape(-1, 3)
        self._vt = self._leg_table(start, end, radius[vv].reshape(-1), (n_v, n_t, n_t + 1))
        self._tt_len = [t[0].tolist() for t in self._tt]
        self._vt_len = self._vt[0].tolist()
        self._legs_ready = True

    @staticmethod
    def _leg_table(
        start: FloatArray, end: FloatArray, radius: FloatArray | float, shape: tuple[int, ...]
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        r_arr = np.broadcast_to(np.asarray(radius, dtype=np.float64), (start.shape[0],))
        words = np.empty(start.shape[0], dtype=np.int64)
        segs = np.empty((start.shape[0], 3))
        for r in np.unique(r_arr):
            sel = r_arr == r
            words[sel], segs[sel] = shortest_dubins_batch(start[sel], end[sel], float(r))
        seg_starts, curvature = segment_table(start, words, segs, r_arr)
        return (
            segs.sum(axis=1).reshape(shape),
            seg_starts.reshape((*shape, 3, 3)),
            curvature.reshape((*shape, 3)),
            segs.reshape((*shape, 3)),
        )

    def _leg_keys(self, vehicle: int, route: Sequence[int]) -> list[tuple[int, int, int]]:
        n_t = self.n_targets
        nxt = [*route[1:], n_t]
        keys = [(vehicle, route[0], nxt[0])]
        keys += [(route[i - 1], route[i], nxt[i]) for i in range(1, len(route))]
        return keys

    def arrival_times_s(self, vehicle: int, route: Sequence[int]) -> tuple[float, ...]:
        """Arrival time at each target of the route along the Dubins chain."""
        key = (vehicle, tuple(route))
        cached = self._arrival_cache.get(key)
        if cached is not None:
            return cached
        if not route:
            return ()
        self._ensure_legs()
        speed = float(self.speed[vehicle])
        keys = self._leg_keys(vehicle, route)
        v0, b0, c0 = keys[0]
        dist = self._vt_len[v0][b0][c0]
        times = [dist / speed]
        tt = self._tt_len[vehicle]
        for a, b, c in keys[1:]:
            dist += tt[a][b][c]
            times.append(dist / speed)
        out = tuple(times)
        self._arrival_cache[key] = out
        return out

    def min_arrival_gap_s(self, routes: Routes) -> float:
        """Smallest gap between any two target arrival times over all vehicles (5.13 erratum)."""
        times = sorted(t for v, r in enumerate(routes) for t in self.arrival_times_s(v, r))
        if len(times) < 2:
            return math.inf
        return min(b - a for a, b in itertools.pairwise(times))

    def route_chain(self, vehicle: int, route: Sequence[int]) -> DubinsChain:
        """The Dubins chain the vehicle flies for `route` (for export and plotting)."""
        if not route:
            raise ValueError("an empty route has no path")
        self._ensure_legs()
        paths = []
        radius = self.problem.vehicles[vehicle].turn_radius_m
        for i, (a, b, c) in enumerate(self._leg_keys(vehicle, route)):
            table = self._vt if i == 0 else self._tt[vehicle]
            start = table[1][a, b, c, 0]
            segs = table[3][a, b, c]
            word = _word_from_curvature(table[2][a, b, c])
            paths.append(
                DubinsPath(
                    Pose(float(start[0]), float(start[1]), float(start[2])),
                    word,
                    (float(segs[0]), float(segs[1]), float(segs[2])),
                    radius,
                )
            )
        return DubinsChain(tuple(paths))

    def _samples(self, vehicle: int, route: tuple[int, ...]) -> FloatArray:
        """Positions (K, 2) every separation_step_s along the route's Dubins chain."""
        key = (vehicle, route)
        cached = self._sample_cache.get(key)
        if cached is not None:
            return cached
        self._ensure_legs()
        keys = self._leg_keys(vehicle, route)
        tt = self._tt[vehicle]
        a_i = np.array([k[0] for k in keys[1:]], dtype=np.int64)
        b_i = np.array([k[1] for k in keys[1:]], dtype=np.int64)
        c_i = np.array([k[2] for k in keys[1:]], dtype=np.int64)
        v0, b0, c0 = keys[0]
        starts = np.concatenate([self._vt[1][v0, b0, c0][None], tt[1][a_i, b_i, c_i]])
        curv = np.concatenate([self._vt[2][v0, b0, c0][None], tt[2][a_i, b_i, c_i]])
        lens = np.concatenate([self._vt[3][v0, b0, c0][None], tt[3][a_i, b_i, c_i]])
        cum = np.concatenate([[0.0], np.cumsum(lens.reshape(-1))])
        speed = float(self.speed[vehicle])
        step = self.problem.separation_step_s
        n = math.floor(float(cum[-1]) / speed / step) + 1
        dist = np.arange(n, dtype=np.float64) * (step * speed)
        pos: FloatArray = poses_on_segments(
            starts.reshape(-1, 3), curv.reshape(-1), cum, dist
        )[:, :2]
        self._sample_cache[key] = pos
        return pos

    def min_separation_m(self, routes: Routes) -> float:
        """Closest sampled approach of any two flying vehicles while both fly (eq 5.2-5.5).

        Sampled every separation_step_s from t = 0; within (V_i + V_j) step / 2 of the true
        minimum (guidance.separation).  inf when fewer than two vehicles fly.
        """
        flying = [(v, r) for v, r in enumerate(routes) if r]
        best = math.inf
        for (va, ra), (vb, rb) in itertools.combinations(flying, 2):
            pa, pb = self._samples(va, ra), self._samples(vb, rb)
            n = min(len(pa), len(pb))
            diff = pa[:n] - pb[:n]
            best = min(best, float(np.sqrt(np.min(np.einsum("ij,ij->i", diff, diff)))))
        return best

    def start_separation_bound(self, flying: Sequence[int]) -> float:
        """Smallest start distance among `flying` vehicles: no flying pair gets farther."""
        best = math.inf
        for a, b in itertools.combinations(flying, 2):
            best = min(best, float(self.dist_vv[a, b]))
        return best

    def evaluate(self, routes: Routes, *, metrics: bool = True) -> CostParts:
        """All cost terms of an assignment (every target exactly once).

        With metrics=False the separation and arrival gap are computed only when weighted.
        """
        self.check_routes(routes)
        w = self.problem.weights
        sep = self.min_separation_m(routes) if metrics or w.beta_m3 else None
        gap = self.min_arrival_gap_s(routes) if metrics or w.gamma_m_s2 else None
        return CostParts(
            minmax_m=self.minmax_m(routes),
            collision_m=0.0 if sep is None else _inverse_square(w.beta_m3, sep),
            arrival_m=0.0 if gap is None else _inverse_square(w.gamma_m_s2, gap),
            min_separation_m=sep,
            min_arrival_gap_s=gap,
        )

    def check_routes(self, routes: Routes) -> None:
        """Raise ValueError unless `routes` assigns every target exactly once."""
        if len(routes) != self.n_vehicles:
            raise ValueError(f"expected {self.n_vehicles} routes, got {len(routes)}")
        seen = sorted(t for r in routes for t in r)
        if seen != list(range(self.n_targets)):
            raise ValueError(f"routes must visit every target exactly once, got {routes!r}")


def _inverse_square(weight: float, value: float) -> float:
    """weight / value^2 with 0 for an unused weight or an absent pair and inf at zero."""
    if weight == 0.0 or math.isinf(value):
        return 0.0
    if value <= 0.0:
        return math.inf
    return weight / (value * value)


def _word_from_curvature(curvature: FloatArray) -> DubinsWord:
    letters = "".join("L" if k < 0 else "R" if k > 0 else "S" for k in curvature)
    return next(w for w in WORDS if w.value == letters)


# ----- search -----


class _Search:
    """State of one best-first branch and bound run (see the module docstring)."""

    def __init__(
        self,
        model: AllocationModel,
        clock: Callable[[], float],
        deadline: float,
        max_nodes: int | None,
    ) -> None:
        self.model = model
        self.clock = clock
        self.deadline = deadline
        self.max_nodes = max_nodes
        self.incumbent = math.inf
        self.best: Routes | None = None
        self.nodes = 0
        self.stop_reason = "optimal"
        m = model
        self.cost: list[list[float]] = [row.tolist() for row in m.subset_cost]
        # Hardest to reach first: such targets decide J2, and fixing them early tightens LB.
        self.order = sorted(range(m.n_targets), key=lambda j: -float(m.dist_vt[:, j].min()))
        self.bits = [1 << j for j in self.order]
        w = m.problem.weights
        self.beta, self.gamma = w.beta_m3, w.gamma_m_s2
        self.minmax_only = self.beta == 0.0 and self.gamma == 0.0
        if not self.minmax_only and m.n_targets > MAX_ORDERED_SET:
            # Route orders are enumerated for J_CC and J_AT: longer routes are not allowed.
            for mask in range(1 << m.n_targets):
                if mask.bit_count() > MAX_ORDERED_SET:
                    for row in self.cost:
                        row[mask] = math.inf
        self.heap: list[tuple[float, int, int, int, object]] = []
        self.counter = itertools.count()

    def collision_floor(self, masks: Sequence[int]) -> float:
        if self.beta == 0.0:
            return 0.0
        flying = [v for v, mk in enumerate(masks) if mk]
        return _inverse_square(self.beta, self.model.start_separation_bound(flying))

    def bound(self, depth: int, masks: tuple[int, ...]) -> float:
        cost = self.cost
        lb = max(cost[v][mk] for v, mk in enumerate(masks))
        for bit in self.bits[depth:]:
            reach = min(cost[v][mk | bit] for v, mk in enumerate(masks))
            lb = max(lb, reach)
        return lb + self.collision_floor(masks)

    def leaf_routes(self, masks: tuple[int, ...]) -> Routes:
        return tuple(self.model.best_order(v, mk) for v, mk in enumerate(masks))

    def full_cost(self, routes: Routes) -> float:
        m = self.model
        j2 = m.minmax_m(routes)
        if math.isinf(j2):
            return math.inf
        total = j2
        if self.gamma:
            total += _inverse_square(self.gamma, m.min_arrival_gap_s(routes))
        if self.beta and total < self.incumbent:
            total += _inverse_square(self.beta, m.min_separation_m(routes))
        return total

    def offer(self, routes: Routes, cost: float) -> None:
        if cost < self.incumbent - _COST_EPS:
            self.incumbent, self.best = cost, routes

    def initial_incumbent(self) -> None:
        """Best of a greedy partition and a best-bound dive, each polished by local search.

        The search moves single targets and swaps pairs between vehicles while the sorted
        route costs (longest first) decrease lexicographically: J2 first, then the routes
        below it, so that plateaus of equal J2 are crossed.
        """
        n_v = self.model.n_vehicles
        cost = self.cost
        greedy = [0] * n_v
        for bit in self.bits:
            v_best = min(
                range(n_v),
                key=lambda v: max(
                    cost[u][greedy[u] | bit] if u == v else cost[u][greedy[u]] for u in range(n_v)
                ),
            )
            greedy[v_best] |= bit
        dive = self.dive(0, tuple([0] * n_v))
        for start in (greedy, list(dive)):
            leaf = self.local_search(start)
            # inf: a route beyond its range or, with J_CC/J_AT, longer than MAX_ORDERED_SET.
            if math.isfinite(max(self.route_costs(leaf))):
                routes = self.leaf_routes(leaf)
                self.offer(routes, self.full_cost(routes))

    def dive(self, depth: int, masks: tuple[int, ...]) -> tuple[int, ...]:
        """Complete a partition by always taking the child with the smallest bound."""
        n_v = self.model.n_vehicles
        for d in range(depth, self.model.n_targets):
            bit = self.bits[d]
            children = [
                tuple(mk | bit if u == v else mk for u, mk in enumerate(masks)) for v in range(n_v)
            ]
            masks = min(children, key=lambda c: (self.bound(d + 1, c), self.route_costs(c)))
        return masks

    def route_costs(self, masks: Sequence[int]) -> list[float]:
        """Route costs longest first: the tie-break below J2 for dives and local search."""
        return sorted((self.cost[v][mk] for v, mk in enumerate(masks)), reverse=True)

    def local_search(self, masks: list[int]) -> tuple[int, ...]:
        n_v = self.model.n_vehicles
        score = self.route_costs

        current = score(masks)
        improved = True
        while improved:
            improved = False
            for a, b in itertools.permutations(range(n_v), 2):
                for bit in self.bits:
                    if not masks[a] & bit:
                        continue
                    trial = list(masks)
                    trial[a] ^= bit
                    trial[b] |= bit
                    trial_score = score(trial)
                    if trial_score < current:
                        masks, current, improved = trial, trial_score, True
                        continue
                    for bit2 in self.bits:
                        if masks[b] & bit2:
                            trial2 = list(trial)
                            trial2[b] ^= bit2
                            trial2[a] |= bit2
                            trial_score = score(trial2)
                            if trial_score < current:
                                masks, current, improved = trial2, trial_score, True
                                break
        return tuple(masks)

    def push(self, key: float, kind: int, depth: int, payload: object) -> None:
        if key < self.incumbent - _COST_EPS:
            heapq.heappush(self.heap, (key, kind, -depth, next(self.counter), payload))

    def out_of_budget(self) -> bool:
        if self.max_nodes is not None and self.nodes >= self.max_nodes:
            self.stop_reason = "node_limit"
            return True
        if self.nodes % _CLOCK_EVERY == 0 and self.clock() >= self.deadline:
            self.stop_reason = "time_limit"
            return True
        return False

    def run(self) -> float:
        """Best-first search; returns the global lower bound when it stops."""
        n_v, n_t = self.model.n_vehicles, self.model.n_targets
        root = tuple([0] * n_v)
        self.push(self.bound(0, root), 0, 0, root)
        while self.heap:
            key = self.heap[0][0]
            if key >= self.incumbent - _COST_EPS:
                self.heap.clear()
                break
            if self.out_of_budget():
                return min(key, self.incumbent)
            _, kind, neg_depth, _, payload = heapq.heappop(self.heap)
            self.nodes += 1
            if kind == 0:
                if self.nodes % _DIVE_EVERY == 0:
                    self.dive_from(-neg_depth, payload)  # type: ignore[arg-type]
                self.expand_partition(-neg_depth, payload, n_v, n_t)  # type: ignore[arg-type]
            elif kind == 1:
                self.expand_orders(payload)  # type: ignore[arg-type]
            else:
                self.expand_batch(payload)  # type: ignore[arg-type]
        return self.incumbent

    def dive_from(self, depth: int, masks: tuple[int, ...]) -> None:
        """Offer the dive's leaf: keeps the incumbent improving while best-first stays high."""
        leaf = self.dive(depth, masks)
        routes = self.leaf_routes(leaf)
        j2 = max(self.cost[v][mk] for v, mk in enumerate(leaf))
        if j2 < self.incumbent - _COST_EPS:
            self.offer(routes, j2 if self.minmax_only else self.full_cost(routes))

    def expand_partition(self, depth: int, masks: tuple[int, ...], n_v: int, n_t: int) -> None:
        bit = self.bits[depth]
        for v in range(n_v):
            child = tuple(mk | bit if u == v else mk for u, mk in enumerate(masks))
            if depth + 1 < n_t:
                self.push(self.bound(depth + 1, child), 0, depth + 1, child)
                continue
            j2 = max(self.cost[u][mk] for u, mk in enumerate(child))
            if math.isinf(j2):
                continue
            if self.minmax_only:
                self.offer(self.leaf_routes(child), j2)
            else:
                self.push(j2 + self.collision_floor(child), 1, n_t, child)

    def expand_orders(self, masks: tuple[int, ...]) -> None:
        """Score every route order of a partition at once; queue them as one lazy batch."""
        m = self.model
        floor = self.collision_floor(masks)
        limit = self.incumbent - floor - _COST_EPS
        tables = [m.order_table(v, mk) for v, mk in enumerate(masks)]
        counts = [int(np.searchsorted(t.lengths_m, limit, side="left")) for t in tables]
        if min(counts) == 0:
            return
        grid = np.indices(counts).reshape(len(counts), -1)
        base = np.max([t.lengths_m[g] for t, g in zip(tables, grid, strict=True)], axis=0)
        if self.gamma and m.n_targets >= 2:
            times = np.sort(
                np.concatenate([t.arrival_s[g] for t, g in zip(tables, grid, strict=True)], 1), 1
            )
            gap = np.min(np.diff(times, axis=1), axis=1)
            with np.errstate(divide="ignore"):
                base = base + np.where(gap > 0.0, self.gamma / np.maximum(gap, 1e-300) ** 2, np.inf)
        keys = base + floor
        keep = np.nonzero(keys < self.incumbent - _COST_EPS)[0]
        if keep.size == 0:
            return
        keep = keep[np.argsort(keys[keep], kind="stable")]
        batch = _Batch(tables, grid[:, keep], base[keep], keys[keep])
        if not self.beta:
            self.offer(batch.routes(0), float(batch.base[0]))
            return
        self.push(float(batch.keys[0]), 2, m.n_targets + 1, batch)

    def expand_batch(self, batch: _Batch) -> None:
        """Evaluate the batch's next candidate (J_CC sampled) and requeue the rest."""
        i = batch.cursor
        routes = batch.routes(i)
        sep = self.model.min_separation_m(routes)
        self.offer(routes, float(batch.base[i]) + _inverse_square(self.beta, sep))
        batch.cursor += 1
        if batch.cursor < batch.keys.size:
            self.push(float(batch.keys[batch.cursor]), 2, self.model.n_targets + 1, batch)


class _Batch:
    """Route-order candidates of one partition, sorted by key, consumed from `cursor`."""

    def __init__(
        self, tables: list[OrderTable], grid: IntArray, base: FloatArray, keys: FloatArray
    ) -> None:
        self.tables, self.grid, self.base, self.keys = tables, grid, base, keys
        self.cursor = 0

    def routes(self, i: int) -> Routes:
        return tuple(
            tuple(int(x) for x in t.orders[g[i]])
            for t, g in zip(self.tables, self.grid, strict=True)
        )


def solve(
    problem: AllocationProblem,
    *,
    time_limit_s: float | None = None,
    max_nodes: int | None = None,
    clock: Callable[[], float] = time.perf_counter,
    model: AllocationModel | None = None,
    metrics: bool = False,
) -> AllocationResult:
    """Allocate targets to vehicles minimising J = J2 + J_CC + J_AT (eq 5.14).

    Without limits the search runs to the proven optimum.  `time_limit_s` (> 0, measured with
    `clock`) and `max_nodes` (>= 1) make it anytime: the best assignment so far is returned with
    the queue's lower bound and optimal=False.  Pass a prebuilt `model` to reuse its tables;
    `metrics=True` also reports the separation and arrival gap of unweighted terms.
    """
    if time_limit_s is not None and not (math.isfinite(time_limit_s) and time_limit_s > 0.0):
        raise ValueError(f"time_limit_s must be a finite positive number, got {time_limit_s!r}")
    if max_nodes is not None and max_nodes < 1:
        raise ValueError(f"max_nodes must be >= 1, got {max_nodes!r}")
    t0 = clock()
    weighted = problem.weights.beta_m3 > 0.0 or problem.weights.gamma_m_s2 > 0.0
    if weighted and len(problem.targets) > MAX_ORDERED_SET * len(problem.vehicles):
        raise ValueError(
            f"with collision or arrival costs a route holds at most {MAX_ORDERED_SET} targets: "
            f"{len(problem.vehicles)} vehicles cannot take {len(problem.targets)}"
        )
    if model is None:
        model = AllocationModel(problem)
    elif model.problem is not problem:
        raise ValueError("model was built for a different problem")
    deadline = math.inf if time_limit_s is None else t0 + time_limit_s
    search = _Search(model, clock, deadline, max_nodes)
    search.initial_incumbent()
    lower = search.run()
    if search.best is None:
        if search.stop_reason == "optimal":
            raise ValueError("no assignment keeps every route within its vehicle's max_range_m")
        raise ValueError(
            f"stopped ({search.stop_reason}) before finding an assignment within the vehicles' "
            f"max_range_m; allow more time or nodes"
        )
    routes = search.best
    cost = model.evaluate(routes, metrics=metrics)
    optimal = search.stop_reason == "optimal"
    return AllocationResult(
        vehicle_ids=tuple(v.id for v in problem.vehicles),
        routes=tuple(tuple(problem.targets[j].id for j in r) for r in routes),
        route_indices=routes,
        cost=cost,
        lower_bound_m=cost.total_m if optimal else min(lower, cost.total_m),
        optimal=optimal,
        nodes_expanded=search.nodes,
        elapsed_s=clock() - t0,
        stop_reason=search.stop_reason,
    )
