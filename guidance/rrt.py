"""A priori path planner: Dubins-constrained RRT and RRT* over a known obstacle map (seed
2.1.1, A.4.2).

The seed plans the initial waypoint path through known obstacles with a rapidly-exploring
random tree whose branches respect the aircraft's kinematic constraints. Here every tree edge
is the shortest Dubins path (radius R, `guidance.dubins`) between two poses, so any branch is
flyable: curvature never exceeds 1/R and the heading is continuous at every node. Each edge is
certified clear of the map by `obstacle_map.samples_are_clear` (samples every `check_spacing_m`
must clear margin + spacing/2, which by the 1-Lipschitz distance bounds the whole curve).

`rewire=False` is plain RRT: the new node hangs from its nearest node. `rewire=True` is RRT*:
the new node takes the cheapest collision-free parent among nodes within `neighbour_radius_m`
and then offers itself as a cheaper parent to them (a rewired node's whole subtree gets
cheaper by the same amount, since its edges are unchanged). Every node also tries a direct
Dubins edge to the goal pose; the best path is the cheapest node-plus-goal-edge.

The planner is incremental and has no clock: `step(k)` runs k iterations, `best_path()` reads
the current answer, and `cost_history` records (iteration, cost) at each improvement, which is
what a benchmark times. Randomness comes only from the `numpy.random.Generator` passed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from guidance.dubins import (
    WORDS,
    DubinsChain,
    DubinsPath,
    Pose,
    poses_on_segments,
    segment_table,
    shortest_dubins_batch,
)
from guidance.messages import require_positive
from guidance.obstacle_map import ObstacleMap, samples_are_clear
from vision.frames import FloatArray

IntArray = NDArray[np.int64]

# RRT* considers at most this many of the nearest nodes in the neighbourhood as parents and
# rewiring targets, which bounds the work per iteration as the tree grows dense.
_MAX_NEIGHBOURS = 24


@dataclass(frozen=True)
class RRTConfig:
    """Planner parameters (metres): turn radius, obstacle margin, extension step, edge
    sampling, RRT* neighbourhood, goal bias (probability of sampling the goal), node cap."""

    turn_radius_m: float
    margin_m: float
    step_m: float
    check_spacing_m: float = 2.0
    neighbour_radius_m: float = 0.0
    goal_bias: float = 0.05
    rewire: bool = True
    max_nodes: int = 5000

    def __post_init__(self) -> None:
        require_positive("turn_radius_m", self.turn_radius_m)
        require_positive("step_m", self.step_m)
        require_positive("check_spacing_m", self.check_spacing_m)
        if not (math.isfinite(self.margin_m) and self.margin_m >= 0.0):
            raise ValueError(f"margin_m must be finite and >= 0, got {self.margin_m!r}")
        if not (math.isfinite(self.neighbour_radius_m) and self.neighbour_radius_m >= 0.0):
            raise ValueError(f"neighbour_radius_m must be finite and >= 0, "
                             f"got {self.neighbour_radius_m!r}")
        if not 0.0 <= self.goal_bias < 1.0:
            raise ValueError(f"goal_bias must lie in [0, 1), got {self.goal_bias!r}")
        if self.max_nodes < 2:
            raise ValueError(f"max_nodes must be >= 2, got {self.max_nodes!r}")

    @property
    def effective_neighbour_radius_m(self) -> float:
        """RRT* neighbourhood; 0 means the default of 2 steps plus 2R."""
        if self.neighbour_radius_m > 0.0:
            return self.neighbour_radius_m
        return 2.0 * self.step_m + 2.0 * self.turn_radius_m


@dataclass(frozen=True)
class PlannedPath:
    """A flyable path: the node poses (start ... goal) and the Dubins edges between them."""

    poses: tuple[Pose, ...]
    edges: tuple[DubinsPath, ...]

    @property
    def chain(self) -> DubinsChain:
        """The path as one `DubinsChain` for sampling."""
        return DubinsChain(self.edges)

    @property
    def length_m(self) -> float:
        """Total flown length."""
        return float(sum(e.length_m for e in self.edges))

    @property
    def waypoints_ne(self) -> tuple[tuple[float, float], ...]:
        """The node positions, for a waypoint mission (each leg is a Dubins path)."""
        return tuple((p.north_m, p.east_m) for p in self.poses)


def _edge_points(start: FloatArray, word: int, segs: FloatArray, turn_radius_m: float,
                 spacing_m: float) -> FloatArray:
    """(M, 2) positions every <= spacing along one Dubins edge, both ends included."""
    length = float(segs.sum())
    count = max(2, math.ceil(length / spacing_m) + 1)
    s = np.linspace(0.0, length, count)
    starts, curvature = segment_table(start[None, :], np.array([word], dtype=np.int64),
                                      segs[None, :], turn_radius_m)
    cum = np.concatenate([[0.0], np.cumsum(segs)])
    out: FloatArray = poses_on_segments(starts[0], curvature[0], cum, s)[:, :2]
    return out


class DubinsRRT:
    """Incremental Dubins RRT / RRT* from `start` to `goal` over `obstacle_map`."""

    def __init__(self, obstacle_map: ObstacleMap, start: Pose, goal: Pose, config: RRTConfig,
                 rng: np.random.Generator) -> None:
        self.map = obstacle_map
        self.config = config
        self.goal = goal
        self._rng = rng
        for name, pose in (("start", start), ("goal", goal)):
            pt = np.array([[pose.north_m, pose.east_m]])
            if not samples_are_clear(obstacle_map, pt, config.margin_m, 0.0):
                raise ValueError(f"{name} pose {pose} is inside an obstacle's margin or "
                                 f"outside the map bounds")
        cap = config.max_nodes
        self._pose = np.zeros((cap, 3))
        self._parent = np.full(cap, -1, dtype=np.int64)
        self._cost = np.zeros(cap)
        self._word = np.zeros(cap, dtype=np.int64)
        self._segs = np.zeros((cap, 3))
        self._children: list[list[int]] = [[] for _ in range(cap)]
        self._pose[0] = start.as_array()
        self._n = 1
        self._goal_edges: dict[int, tuple[int, FloatArray]] = {}
        self.iterations = 0
        self.cost_history: list[tuple[int, float]] = []
        self._try_goal(0)

    @property
    def node_count(self) -> int:
        """Nodes in the tree, the start included."""
        return self._n

    def _edge_clear(self, start: FloatArray, word: int, segs: FloatArray) -> bool:
        pts = _edge_points(start, word, segs, self.config.turn_radius_m,
                           self.config.check_spacing_m)
        return samples_are_clear(self.map, pts, self.config.margin_m, self.config.check_spacing_m)

    def _dubins_from(self, idx: IntArray, target: FloatArray) -> tuple[IntArray, FloatArray]:
        starts = self._pose[idx]
        ends = np.broadcast_to(target, starts.shape)
        return shortest_dubins_batch(starts, ends, self.config.turn_radius_m)

    @property
    def best_cost_m(self) -> float:
        """Length of the best path found so far (inf before the first)."""
        if not self._goal_edges:
            return math.inf
        return min(float(self._cost[i] + segs.sum()) for i, (_, segs) in self._goal_edges.items())

    def _try_goal(self, node: int) -> None:
        straight = math.hypot(self.goal.north_m - self._pose[node, 0],
                              self.goal.east_m - self._pose[node, 1])
        # The straight distance is a lower bound on any Dubins edge: skip hopeless checks.
        if self._cost[node] + straight >= self.best_cost_m:
            return
        word, segs = self._dubins_from(np.array([node]), self.goal.as_array())
        if not np.all(np.isfinite(segs[0])):
            return
        if self._edge_clear(self._pose[node], int(word[0]), segs[0]):
            self._goal_edges[node] = (int(word[0]), segs[0].copy())
            self._record()

    def _record(self) -> None:
        cost = self.best_cost_m
        if not math.isfinite(cost):
            return
        if not self.cost_history or cost < self.cost_history[-1][1] - 1e-9:
            self.cost_history.append((self.iterations, cost))

    def _sample(self) -> FloatArray | None:
        if self._rng.random() < self.config.goal_bias:
            return np.array([self.goal.north_m, self.goal.east_m])
        n0, n1, e0, e1 = self.map.bounds_ne
        p = np.array([self._rng.uniform(n0, n1), self._rng.uniform(e0, e1)])
        if not samples_are_clear(self.map, p[None, :], self.config.margin_m, 0.0):
            return None
        return p

    def step(self, iterations: int = 1) -> None:
        """Run `iterations` extension attempts (stops adding nodes at `max_nodes`)."""
        for _ in range(iterations):
            self.iterations += 1
            if self._n >= self.config.max_nodes:
                continue
            sample = self._sample()
            if sample is not None:
                self._extend(sample)

    def _extend(self, sample: FloatArray) -> None:
        cfg = self.config
        pos = self._pose[: self._n, :2]
        d = np.hypot(pos[:, 0] - sample[0], pos[:, 1] - sample[1])
        nearest = int(np.argmin(d))
        dist = float(d[nearest])
        if dist < 1e-6:
            return
        direction = (sample - pos[nearest]) / dist
        new_xy = pos[nearest] + min(cfg.step_m, dist) * direction
        new = np.array([new_xy[0], new_xy[1], math.atan2(direction[1], direction[0])])
        if cfg.rewire:
            d_new = np.hypot(pos[:, 0] - new[0], pos[:, 1] - new[1])
            near = np.flatnonzero(d_new <= cfg.effective_neighbour_radius_m)
            if near.size > _MAX_NEIGHBOURS:
                near = near[np.argsort(d_new[near])[:_MAX_NEIGHBOURS]]
            if nearest not in near:
                near = np.append(near, nearest)
        else:
            near = np.array([nearest], dtype=np.int64)
        words, segs = self._dubins_from(near, new)
        total = self._cost[near] + segs.sum(axis=1)
        parent = -1
        for k in np.argsort(total):
            if not np.isfinite(total[k]):
                break
            if self._edge_clear(self._pose[near[k]], int(words[k]), segs[k]):
                parent = int(k)
                break
        if parent < 0:
            return
        i = self._n
        self._n += 1
        self._pose[i] = new
        self._parent[i] = near[parent]
        self._cost[i] = total[parent]
        self._word[i] = words[parent]
        self._segs[i] = segs[parent]
        self._children[int(near[parent])].append(i)
        if cfg.rewire:
            self._rewire(i, near[near != near[parent]])
        self._try_goal(i)

    def _rewire(self, new: int, near: IntArray) -> None:
        if near.size == 0:
            return
        starts = np.broadcast_to(self._pose[new], (near.size, 3))
        words, segs = shortest_dubins_batch(starts, self._pose[near], self.config.turn_radius_m)
        through = self._cost[new] + segs.sum(axis=1)
        for k in np.flatnonzero(through < self._cost[near] - 1e-9):
            j = int(near[k])
            if self._is_ancestor(j, new) or not self._edge_clear(self._pose[new], int(words[k]),
                                                                 segs[k]):
                continue
            delta = float(self._cost[j] - through[k])
            self._children[int(self._parent[j])].remove(j)
            self._parent[j] = new
            self._children[new].append(j)
            self._word[j] = words[k]
            self._segs[j] = segs[k]
            self._shift_subtree(j, delta)
        self._record()

    def _is_ancestor(self, a: int, node: int) -> bool:
        while node >= 0:
            if node == a:
                return True
            node = int(self._parent[node])
        return False

    def _shift_subtree(self, root: int, delta: float) -> None:
        stack = [root]
        while stack:
            j = stack.pop()
            self._cost[j] -= delta
            stack.extend(self._children[j])

    def best_path(self) -> PlannedPath | None:
        """The cheapest start-to-goal path found so far, or None."""
        if not self._goal_edges:
            return None
        node = min(self._goal_edges,
                   key=lambda i: float(self._cost[i] + self._goal_edges[i][1].sum()))
        chain = []
        j = node
        while j >= 0:
            chain.append(j)
            j = int(self._parent[j])
        chain.reverse()
        poses = [Pose(float(self._pose[j, 0]), float(self._pose[j, 1]), float(self._pose[j, 2]))
                 for j in chain]
        edges = []
        r = self.config.turn_radius_m
        for k, b in enumerate(chain[1:]):
            seg = self._segs[b]
            edges.append(DubinsPath(poses[k], WORDS[int(self._word[b])],
                                    (float(seg[0]), float(seg[1]), float(seg[2])), r))
        word, seg = self._goal_edges[node]
        edges.append(DubinsPath(poses[-1], WORDS[word],
                                (float(seg[0]), float(seg[1]), float(seg[2])), r))
        poses.append(self.goal)
        return PlannedPath(tuple(poses), tuple(edges))


def plan_path(obstacle_map: ObstacleMap, start: Pose, goal: Pose, config: RRTConfig,
              rng: np.random.Generator, iterations: int) -> PlannedPath | None:
    """Run `iterations` of the planner and return its best path (None if none was found)."""
    if iterations < 0:
        raise ValueError(f"iterations must be >= 0, got {iterations!r}")
    planner = DubinsRRT(obstacle_map, start, goal, config, rng)
    planner.step(iterations)
    return planner.best_path()
