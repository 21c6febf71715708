"""The allocation's cost model: the precomputed geometry of one problem and the exact cost of
any assignment (seed eq 5.1-5.14; the problem and its terms are `guidance.allocation_problem`).

Path model (the rule used consistently everywhere).  J2 and the ranges use straight-line route
lengths from each vehicle's position (the min-max distance of the seed's ref [75]); they are a
lower bound on the flown Dubins length.  The flown path, which sets the arrival times and the
separations, is a chain of shortest Dubins paths with turn radius R: the vehicle leaves its
start with its own heading, leaves every target pointing at the next target, and arrives at
its last target along the chord from the previous point.  So a leg a -> b is fixed by the triple
(a, b, next after b), and all legs are precomputed in one vectorised Dubins evaluation.
Separations are sampled every `separation_step_s`, certified within (V_i + V_j) h / 2 (see

The best route order of every (vehicle, target set) and its straight length C_i(S) come from an
exact Held-Karp table built once with numpy; the branch and bound (`guidance.allocation_search`)
bounds with it, and the collision and arrival costs enumerate the orders of a set
(`AllocationModel.order_table`).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from guidance.allocation_problem import (
    MAX_ORDERED_SET,
    AllocationProblem,
    CostParts,
    IntArray,
    Routes,
)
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


@dataclass(frozen=True)
class OrderTable:
    """All visiting orders of one vehicle's target set, shortest straight route first.

    lengths_m (n,), orders (n, s) target indices, arrival_s (n, s) Dubins arrival times.
    """

    lengths_m: FloatArray
    orders: IntArray
    arrival_s: FloatArray


@lru_cache(maxsize=32)
def permutations_table(n: int) -> IntArray:
    """Every permutation of range(n), one a row, in lexicographic order ((n!, n) indices)."""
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
        perms = np.array(members, dtype=np.int64)[permutations_table(len(members))]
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
            collision_m=0.0 if sep is None else inverse_square(w.beta_m3, sep),
            arrival_m=0.0 if gap is None else inverse_square(w.gamma_m_s2, gap),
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


def inverse_square(weight: float, value: float) -> float:
    """weight / value^2 with 0 for an unused weight or an absent pair and inf at zero."""
    if weight == 0.0 or math.isinf(value):
        return 0.0
    if value <= 0.0:
        return math.inf
    return weight / (value * value)


def _word_from_curvature(curvature: FloatArray) -> DubinsWord:
    letters = "".join("L" if k < 0 else "R" if k > 0 else "S" for k in curvature)
    return next(w for w in WORDS if w.value == letters)
