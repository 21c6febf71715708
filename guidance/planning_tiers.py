"""The three planning tiers of seed Fig 3.1 and the rules that hand control between them.

Seed 3.1: tier one reacts to obstacles whose predicted time to collision (TTC) is 0-3 s with a
feedback law (vision, ch. 3) or the laser planner (2.1); tier two plans a local waypoint path
around obstacles with TTC 3-10 s and may be overridden by tier one; tier three plans the global
path to the goal when TTC > 10 s and may be overridden by tier two when pop-up obstacles appear.

`path_time_to_collision_s` measures the TTC along the path being flown (the plan in force),
at the planning margin, against every known obstacle and pop-up point. `select_tier` is the
pure hand-over decision; it says whether the plan in force stays, and which tier must replace
it:

- a plan in force that stays clear (infinite TTC) is kept, whichever tier made it. A reactive
  manoeuvre is therefore never overridden by an upper tier while it is clear (Fig 3.1: the
  reactive tier overrides the others, not the reverse), and a plan is not replaced just
  because more of an obstacle it already clears has been seen;
- a blocked plan is replaced by the tier of its TTC band: REACTIVE below 3 s, LOCAL 3-10 s,
  GLOBAL beyond. While a tier is active its band reaches a hysteresis higher, so a TTC that
  hovers at a band edge keeps the tier that acted; the hysteresis never delays REACTIVE;
- a failed local plan escalates: to REACTIVE inside the local band, to GLOBAL beyond.

The TTC passed in is the one left when the new plan can act. A caller whose plans take time
to reach the vehicle (a mission upload) subtracts that delay first.

`replan_local` is tier two: a small Dubins RRT* in a window around the aircraft and the
rejoin point on the original path beyond the obstacle, with the newly seen obstacles added.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

from guidance.dubins import Pose
from guidance.messages import require_finite, require_positive
from guidance.obstacle_map import MapObstacle, ObstacleMap
from guidance.rrt import DubinsRRT, PlannedPath, RRTConfig
from vision.frames import FloatArray


class Tier(Enum):
    """Which planner must act now (NONE: keep following the current path)."""

    NONE = "none"
    REACTIVE = "reactive"
    LOCAL = "local"
    GLOBAL = "global"


@dataclass(frozen=True)
class TierThresholds:
    """TTC boundaries of Fig 3.1 (3 s and 10 s) and the hysteresis by which a band reaches
    higher while its own tier is active."""

    reactive_s: float = 3.0
    local_s: float = 10.0
    hysteresis_s: float = 0.5

    def __post_init__(self) -> None:
        require_positive("reactive_s", self.reactive_s)
        require_positive("local_s", self.local_s)
        require_finite("hysteresis_s", self.hysteresis_s)
        if self.hysteresis_s < 0.0:
            raise ValueError(f"hysteresis_s must be >= 0, got {self.hysteresis_s!r}")
        if not self.reactive_s + self.hysteresis_s < self.local_s:
            raise ValueError("reactive_s + hysteresis_s must be below local_s")


@dataclass(frozen=True)
class TierDecision:
    """The tier that must act (or, with `replan` False, whose plan stays in force), why, and
    the TTC the decision was based on."""

    tier: Tier
    reason: str
    time_to_collision_s: float
    replan: bool = True


def _polyline(points_ne: FloatArray) -> FloatArray:
    pts = np.atleast_2d(np.asarray(points_ne, dtype=np.float64))
    if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 1:
        raise ValueError(f"path must be (K >= 1, 2) [north, east], got {np.shape(points_ne)}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("path points must be finite")
    return pts


def _sample_polyline(pts: FloatArray, spacing_m: float) -> tuple[FloatArray, FloatArray]:
    """Points every <= spacing along the polyline and their distances from its start."""
    if pts.shape[0] == 1:
        return pts.copy(), np.zeros(1)
    seg = np.diff(pts, axis=0)
    lengths = np.hypot(seg[:, 0], seg[:, 1])
    cum = np.concatenate([[0.0], np.cumsum(lengths)])
    count = max(2, math.ceil(cum[-1] / spacing_m) + 1)
    s = np.linspace(0.0, cum[-1], count)
    idx = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(lengths) - 1)
    frac = np.where(lengths[idx] > 0.0, (s - cum[idx]) / np.where(lengths[idx] > 0.0,
                                                                   lengths[idx], 1.0), 0.0)
    out: FloatArray = pts[idx] + frac[:, None] * seg[idx]
    return out, s


def path_time_to_collision_s(path_ne: FloatArray, obstacle_map: ObstacleMap, margin_m: float,
                             groundspeed_mps: float, spacing_m: float = 1.0,
                             start_tolerance_m: float | None = None) -> float:
    """Time to reach the first point of the path (first vertex = aircraft) within `margin_m`
    of an obstacle, flying it at `groundspeed_mps`; inf if the whole path is clear.

    With `start_tolerance_m` given, a path that starts inside the margin is measured against
    its start clearance less that tolerance instead: it may move away, never closer. An
    aircraft already inside the margin would otherwise see a TTC of 0 on every path, the
    ones leaving the obstacle too, and replan at every reading.
    """
    require_positive("groundspeed_mps", groundspeed_mps)
    require_positive("spacing_m", spacing_m)
    require_finite("margin_m", margin_m)
    pts, s = _sample_polyline(_polyline(path_ne), spacing_m)
    clearance = obstacle_map.clearance_m(pts)
    limit = margin_m
    if start_tolerance_m is not None:
        require_finite("start_tolerance_m", start_tolerance_m)
        if start_tolerance_m < 0.0:
            raise ValueError(f"start_tolerance_m must be >= 0, got {start_tolerance_m!r}")
        limit = min(margin_m, float(clearance[0]) - start_tolerance_m)
    blocked = np.flatnonzero(clearance < limit)
    if blocked.size == 0:
        return math.inf
    return float(s[blocked[0]]) / groundspeed_mps


def select_tier(time_to_collision_s: float, active: Tier, thresholds: TierThresholds,
                local_plan_failed: bool = False) -> TierDecision:
    """The hand-over rules of Fig 3.1 (see the module docstring), as a pure function.

    `time_to_collision_s` is measured along the plan in force, against every known obstacle
    and pop-up point, at the planning margin; `active` is the tier whose plan that is (NONE
    for the a priori plan, or once a tier's manoeuvre is over). A plan in force that stays
    clear (infinite TTC) is kept whatever tier made it: this is what stops the tiers from
    handing over back and forth as more of an obstacle is seen, and it is what keeps an
    upper tier from overriding a reactive manoeuvre that is still clear. A blocked plan is
    replaced by the tier of its TTC band; each band reaches `hysteresis_s` higher while its
    own tier is active, so a TTC that hovers at a boundary keeps the tier that acted.
    """
    ttc = time_to_collision_s
    if math.isnan(ttc) or ttc < 0.0:
        raise ValueError(f"time_to_collision_s must be >= 0 or inf, got {ttc!r}")
    if math.isinf(ttc) and not local_plan_failed:
        why = "path clear" if active is Tier.NONE else "plan in force clear by the margin"
        return TierDecision(active, why, ttc, replan=False)
    h = thresholds.hysteresis_s
    reactive_top = thresholds.reactive_s + (h if active is Tier.REACTIVE else 0.0)
    local_top = thresholds.local_s + (h if active in (Tier.LOCAL, Tier.REACTIVE) else 0.0)
    if ttc < reactive_top:
        why = ("TTC below the reactive horizon" if ttc < thresholds.reactive_s
               else "reactive holds command inside the release hysteresis")
        return TierDecision(Tier.REACTIVE, why, ttc)
    if local_plan_failed:
        if ttc < local_top:
            return TierDecision(Tier.REACTIVE, "local plan failed inside the local horizon", ttc)
        return TierDecision(Tier.GLOBAL, "local plan failed; replan the whole route", ttc)
    if ttc < local_top:
        why = ("obstacle inside the local horizon" if ttc < thresholds.local_s
               else "local holds command inside the hysteresis")
        return TierDecision(Tier.LOCAL, why, ttc)
    return TierDecision(Tier.GLOBAL, "obstacle beyond the local horizon", ttc)


@dataclass(frozen=True)
class LocalPlannerConfig:
    """Tier two: the RRT* settings, its iteration budget, how far past the blockage to rejoin
    the original path, and how much room the search window gets around aircraft and rejoin."""

    rrt: RRTConfig
    iterations: int = 400
    rejoin_past_m: float = 0.0
    window_margin_m: float = 0.0

    def __post_init__(self) -> None:
        if self.iterations < 1:
            raise ValueError(f"iterations must be >= 1, got {self.iterations!r}")
        for name in ("rejoin_past_m", "window_margin_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {v!r}")

    @property
    def effective_rejoin_past_m(self) -> float:
        """Default: two turn radii plus the margin past the end of the blocked stretch."""
        if self.rejoin_past_m > 0.0:
            return self.rejoin_past_m
        return 2.0 * self.rrt.turn_radius_m + self.rrt.margin_m

    @property
    def effective_window_margin_m(self) -> float:
        """Default: four turn radii around the aircraft and the rejoin point."""
        if self.window_margin_m > 0.0:
            return self.window_margin_m
        return 4.0 * self.rrt.turn_radius_m


@dataclass(frozen=True)
class LocalPlan:
    """A local detour: the Dubins path to the rejoin pose, and the full waypoint list to fly
    (detour nodes, then the original waypoints after the rejoin point)."""

    detour: PlannedPath
    rejoin_ne: tuple[float, float]
    waypoints_ne: tuple[tuple[float, float], ...]


def replan_local(start: Pose, path_ne: FloatArray, known: ObstacleMap,
                 new_obstacles: tuple[MapObstacle, ...], config: LocalPlannerConfig,
                 rng: np.random.Generator) -> LocalPlan | None:
    """Tier two: detour from `start` around the blocked part of `path_ne` (first vertex = the
    aircraft's position) and rejoin the path past it. None if the path is clear (nothing to
    do), no free rejoin point exists, or the budget found no detour (escalate)."""
    pts = _polyline(path_ne)
    if pts.shape[0] < 2:
        raise ValueError("path_ne needs at least two waypoints")
    world = known.with_obstacles(tuple(new_obstacles))
    margin = config.rrt.margin_m
    spacing = config.rrt.check_spacing_m
    samples, s = _sample_polyline(pts, spacing)
    clear = world.clearance_m(samples) >= margin + 0.5 * spacing
    blocked = np.flatnonzero(~clear)
    if blocked.size == 0:
        return None
    # Rejoin past the end of the first blocked stretch, leaving room to turn back onto the
    # path, at a point from which the path stays clear for a turn radius.
    first = int(blocked[0])
    after = np.flatnonzero(clear[first:]) + first
    if after.size == 0:
        return None
    stretch_end_m = float(s[after[0]])
    rejoin = -1
    for i in after:
        if s[i] < stretch_end_m + config.effective_rejoin_past_m:
            continue
        run = (s >= s[i]) & (s <= s[i] + config.rrt.turn_radius_m)
        if np.all(clear[run]):
            rejoin = int(i)
            break
    if rejoin < 0:
        return None
    seg = np.diff(pts, axis=0)
    cum = np.concatenate([[0.0], np.cumsum(np.hypot(seg[:, 0], seg[:, 1]))])
    leg = int(np.clip(np.searchsorted(cum, s[rejoin], side="right") - 1, 0, len(seg) - 1))
    goal = Pose(float(samples[rejoin, 0]), float(samples[rejoin, 1]),
                math.atan2(float(seg[leg, 1]), float(seg[leg, 0])))
    w = config.effective_window_margin_m
    n0 = min(start.north_m, goal.north_m) - w
    n1 = max(start.north_m, goal.north_m) + w
    e0 = min(start.east_m, goal.east_m) - w
    e1 = max(start.east_m, goal.east_m) + w
    window = ObstacleMap(world.obstacles, (n0, n1, e0, e1))
    try:
        planner = DubinsRRT(window, start, goal, config.rrt, rng)
    except ValueError:
        return None
    planner.step(config.iterations)
    detour = planner.best_path()
    if detour is None:
        return None
    rest = [(float(p[0]), float(p[1])) for p in pts[leg + 1:]]
    return LocalPlan(detour, (goal.north_m, goal.east_m), (*detour.waypoints_ne, *rest))
