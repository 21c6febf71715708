"""Exact enumeration of every assignment, the reference the branch and bound is checked against.

An assignment is a permutation of the T targets cut into V consecutive (possibly empty) routes,
one per vehicle in problem order: T! * C(T + V - 1, V - 1) assignments (181,440 for 3 x 7),
each exactly once.

`minmax_bruteforce` scores all of them for J2 (eq 5.1) at once with numpy: for each cut the
route lengths follow from prefix sums of the permutation's consecutive distances, so the work
is a few array operations per cut.  `bruteforce` scores every assignment with the full cost of
`AllocationModel.evaluate` (eq 5.14), for small instances; with `stop_at_minmax=True` it visits
them in increasing J2 and stops once J2 alone reaches the best total, which is still exact
because J_CC and J_AT are never negative.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator

import numpy as np

from guidance.allocation_cost import AllocationModel, permutations_table
from guidance.allocation_problem import AllocationProblem, CostParts, IntArray, Routes
from vision.frames import FloatArray


def compositions(total: int, parts: int) -> Iterator[tuple[int, ...]]:
    """All tuples of `parts` non-negative integers summing to `total` (route sizes)."""
    for bars in itertools.combinations(range(total + parts - 1), parts - 1):
        edges = (-1, *bars, total + parts - 1)
        yield tuple(edges[i + 1] - edges[i] - 1 for i in range(parts))


def count_assignments(n_vehicles: int, n_targets: int) -> int:
    """T! * C(T + V - 1, V - 1): the number of ordered assignments."""
    return math.factorial(n_targets) * math.comb(n_targets + n_vehicles - 1, n_vehicles - 1)


def minmax_table(
    model: AllocationModel,
) -> tuple[IntArray, list[tuple[int, ...]], FloatArray]:
    """J2 of every assignment: permutations (P, T), route-size cuts (C), J2 array (C, P).

    One gather for all cuts, vehicles and permutations: the route of vehicle v over positions
    [a, b) of a permutation is dist(start_v, perm[a]) + prefix[b - 1] - prefix[a], with prefix
    the cumulative step lengths along the permutation.  Routes beyond a vehicle's max_range_m
    score inf.
    """
    n_t, n_v = model.n_targets, model.n_vehicles
    perms = permutations_table(n_t)
    steps = model.dist_tt[perms[:, :-1], perms[:, 1:]]
    prefix = np.concatenate([np.zeros((perms.shape[0], 1)), np.cumsum(steps, axis=1)], axis=1)
    cuts = list(compositions(n_t, n_v))
    sizes = np.array(cuts, dtype=np.int64).reshape(len(cuts), n_v)
    first = np.cumsum(sizes, axis=1) - sizes
    last = np.maximum(first + sizes - 1, 0)
    first = np.minimum(first, n_t - 1)
    vehicle = np.broadcast_to(np.arange(n_v), sizes.shape)
    start_leg = model.dist_vt[:, perms][vehicle, :, first]  # (C, V, P)
    inner = (prefix[:, last] - prefix[:, first]).transpose(1, 2, 0)  # (C, V, P)
    lengths = np.where(sizes[:, :, None] > 0, start_leg + inner, 0.0)
    over = lengths > model.max_range[None, :, None] * (1.0 + 1e-12)
    lengths = np.where(over, np.inf, lengths)
    j2: FloatArray = lengths.max(axis=1)
    return perms, cuts, j2


def minmax_bruteforce(
    problem: AllocationProblem, model: AllocationModel | None = None
) -> tuple[float, Routes]:
    """Exact min-max J2 (eq 5.1) and an optimal assignment, by vectorised enumeration."""
    model = model or AllocationModel(problem)
    perms, cuts, j2 = minmax_table(model)
    c, p = np.unravel_index(int(np.argmin(j2)), j2.shape)
    best = float(j2[c, p])
    if math.isinf(best):
        raise ValueError("no assignment keeps every route within its vehicle's max_range_m")
    return best, _cut(perms[p], cuts[c])


def _cut(perm: IntArray, sizes: tuple[int, ...]) -> Routes:
    out, start = [], 0
    for size in sizes:
        out.append(tuple(int(x) for x in perm[start : start + size]))
        start += size
    return tuple(out)


def all_assignments(n_vehicles: int, n_targets: int) -> Iterator[Routes]:
    """Every ordered assignment, each once."""
    sizes_list = list(compositions(n_targets, n_vehicles))
    for perm in itertools.permutations(range(n_targets)):
        arr = np.array(perm, dtype=np.int64)
        for sizes in sizes_list:
            yield _cut(arr, sizes)


def bruteforce(
    problem: AllocationProblem,
    model: AllocationModel | None = None,
    *,
    stop_at_minmax: bool = False,
) -> tuple[Routes, CostParts]:
    """Exact optimum of the full cost J (eq 5.14) by scoring every assignment.

    With `stop_at_minmax` the assignments are visited in increasing J2 and the scan stops
    when J2 alone is no better than the best total (exact: J_CC, J_AT >= 0).
    """
    model = model or AllocationModel(problem)
    best_cost, best_routes, best_parts = math.inf, None, None
    candidates: Iterator[Routes]
    if stop_at_minmax:
        perms, cuts, j2 = minmax_table(model)
        flat = np.argsort(j2, axis=None, kind="stable")
        j2_sorted = j2.reshape(-1)[flat]
        rows, cols = np.unravel_index(flat, j2.shape)
        for k in range(flat.size):
            if j2_sorted[k] >= best_cost:
                break
            routes = _cut(perms[cols[k]], cuts[rows[k]])
            parts = model.evaluate(routes)
            if parts.total_m < best_cost:
                best_cost, best_routes, best_parts = parts.total_m, routes, parts
    else:
        candidates = all_assignments(model.n_vehicles, model.n_targets)
        for routes in candidates:
            parts = model.evaluate(routes)
            if parts.total_m < best_cost:
                best_cost, best_routes, best_parts = parts.total_m, routes, parts
    if best_routes is None or best_parts is None:
        raise ValueError("no assignment keeps every route within its vehicle's max_range_m")
    return best_routes, best_parts
