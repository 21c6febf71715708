"""Multi-UAV target allocation by best-first branch and bound (seed 5.3-5.4, eq 5.1-5.14).

The problem and the cost J = J2 + J_CC + J_AT (eq 5.14) are `guidance.allocation_problem`; the
exact cost of an assignment and the Held-Karp table are `guidance.allocation_cost`.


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

import numpy as np

from guidance.allocation_cost import AllocationModel, OrderTable, inverse_square
from guidance.allocation_problem import (
    MAX_ORDERED_SET,
    AllocationProblem,
    AllocationResult,
    IntArray,
    Routes,
)
from vision.frames import FloatArray

# How often (in popped nodes) the clock is read: reading it costs as much as a node.
_CLOCK_EVERY = 32
# How often (in popped partition nodes) a greedy dive completes the popped node into a leaf.
_DIVE_EVERY = 8
_COST_EPS = 1e-9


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
        return inverse_square(self.beta, self.model.start_separation_bound(flying))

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
            total += inverse_square(self.gamma, m.min_arrival_gap_s(routes))
        if self.beta and total < self.incumbent:
            total += inverse_square(self.beta, m.min_separation_m(routes))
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
                    trial = _moved(masks, bit, a, b)
                    trial_score = score(trial)
                    if trial_score < current:
                        masks, current, improved = trial, trial_score, True
                        continue
                    for bit2 in self.bits:
                        if masks[b] & bit2:
                            trial2 = _moved(trial, bit2, b, a)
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
        self.offer(routes, float(batch.base[i]) + inverse_square(self.beta, sep))
        batch.cursor += 1
        if batch.cursor < batch.keys.size:
            self.push(float(batch.keys[batch.cursor]), 2, self.model.n_targets + 1, batch)


def _moved(masks: Sequence[int], bit: int, source: int, dest: int) -> list[int]:
    """`masks` with the target `bit` moved from vehicle `source`'s set to `dest`'s."""
    out = list(masks)
    out[source] ^= bit
    out[dest] |= bit
    return out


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
