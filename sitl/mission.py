"""Mission items the SITL autopilot flies in AUTO, shaped after MAVLink's MAV_CMD items.

Home is *not* an item: `Simulation.home` holds it, and the mission's items are indexed from
0. The MAVLink layer maps ArduPilot's numbering (home = seq 0) onto this one with
mavlink_seq = index + 1. Altitudes are metres above home (MAV_FRAME_GLOBAL_RELATIVE_ALT).

What happens after the last item is the mission's `end_action`:

* ``"loop"`` (default) -- start again at item 0, as the seed's simulator does (A.4.2: "when
  the last waypoint is reached, the UAV returns to the first waypoint and starts over");
* ``"loiter"`` -- loiter (WP_LOITER_RAD) around the last item's position, mode stays AUTO;
* ``"rtl"`` -- switch to RTL, ArduPlane's behaviour at the end of a mission.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Literal

EndAction = Literal["loop", "loiter", "rtl"]


def _check_position(kind: str, north_m: float, east_m: float, altitude_m: float) -> None:
    if not all(math.isfinite(v) for v in (north_m, east_m, altitude_m)):
        raise ValueError(f"{kind}: position must be finite, got {(north_m, east_m, altitude_m)}")


@dataclass(frozen=True)
class NavWaypoint:
    """MAV_CMD_NAV_WAYPOINT, with ArduPlane's param2 and param3.

    acceptance_radius_m (param2) > 0 replaces the turn distance as the range within which
    the waypoint counts as reached; pass_by_m (param3) > 0 flies *through* the waypoint, on
    along the leg for that many metres, before the next leg (no turn anticipation). Both 0:
    the turn starts at ArduPlane's turn distance (`sitl.path_manager.turn_distance_m`).
    """

    north_m: float
    east_m: float
    altitude_m: float
    acceptance_radius_m: float = 0.0
    pass_by_m: float = 0.0

    def __post_init__(self) -> None:
        _check_position("NavWaypoint", self.north_m, self.east_m, self.altitude_m)
        for name in ("acceptance_radius_m", "pass_by_m"):
            value = getattr(self, name)
            # ArduPlane packs both into a byte each of the command's p1.
            if not (math.isfinite(value) and 0.0 <= value <= 255.0):
                raise ValueError(f"NavWaypoint: {name} must lie in [0, 255] m, got {value}")


@dataclass(frozen=True)
class NavLand(NavWaypoint):
    """MAV_CMD_NAV_LAND as ArduPlane's slope landing flies it (`sitl.takeoff_landing`):
    down the glide slope from the previous waypoint to this point, flare, touch down, roll
    to a stop and disarm after LAND_DISARMDELAY. The item never completes (ArduPlane stays
    on it). altitude_m is the landing point's height above home, usually 0."""

    def __post_init__(self) -> None:
        if not all(math.isfinite(v) for v in (self.north_m, self.east_m, self.altitude_m)):
            raise ValueError(f"NavLand: position must be finite, got {self}")
        if not 0.0 <= self.altitude_m <= 10_000.0:
            raise ValueError(f"NavLand: altitude_m must lie in [0, 10000], got {self.altitude_m}")


def _check_radius(kind: str, radius_m: float | None) -> None:
    if radius_m is not None and not (math.isfinite(radius_m) and abs(radius_m) >= 1.0):
        raise ValueError(f"{kind}: radius_m must be finite with |radius_m| >= 1, got {radius_m}")


@dataclass(frozen=True)
class NavLoiterUnlimited:
    """MAV_CMD_NAV_LOITER_UNLIM: circle forever. radius_m None = WP_LOITER_RAD; < 0 = CCW."""

    north_m: float
    east_m: float
    altitude_m: float
    radius_m: float | None = None

    def __post_init__(self) -> None:
        _check_position("NavLoiterUnlimited", self.north_m, self.east_m, self.altitude_m)
        _check_radius("NavLoiterUnlimited", self.radius_m)


@dataclass(frozen=True)
class NavLoiterTurns:
    """MAV_CMD_NAV_LOITER_TURNS: circle `turns` times once on the circle, then go on."""

    north_m: float
    east_m: float
    altitude_m: float
    turns: float
    radius_m: float | None = None

    def __post_init__(self) -> None:
        _check_position("NavLoiterTurns", self.north_m, self.east_m, self.altitude_m)
        _check_radius("NavLoiterTurns", self.radius_m)
        if not (math.isfinite(self.turns) and self.turns > 0.0):
            raise ValueError(f"NavLoiterTurns: turns must be positive, got {self.turns}")


@dataclass(frozen=True)
class NavLoiterTime:
    """MAV_CMD_NAV_LOITER_TIME: circle for `time_s` seconds once on the circle, then go on."""

    north_m: float
    east_m: float
    altitude_m: float
    time_s: float
    radius_m: float | None = None

    def __post_init__(self) -> None:
        _check_position("NavLoiterTime", self.north_m, self.east_m, self.altitude_m)
        _check_radius("NavLoiterTime", self.radius_m)
        if not (math.isfinite(self.time_s) and self.time_s >= 0.0):
            raise ValueError(f"NavLoiterTime: time_s must be >= 0, got {self.time_s}")


@dataclass(frozen=True)
class DoJump:
    """MAV_CMD_DO_JUMP: continue at item `target_index`, `repeat` times (-1 = forever)."""

    target_index: int
    repeat: int

    def __post_init__(self) -> None:
        if self.target_index < 0:
            raise ValueError(f"DoJump: target_index must be >= 0, got {self.target_index}")
        if self.repeat < -1:
            raise ValueError(f"DoJump: repeat is -1 (forever) or >= 0, got {self.repeat}")


NavItem = NavWaypoint | NavLoiterUnlimited | NavLoiterTurns | NavLoiterTime
MissionItem = NavItem | DoJump


@dataclass(frozen=True)
class Mission:
    """An ordered list of items and what to do after the last one."""

    items: tuple[MissionItem, ...]
    end_action: EndAction = "loop"

    def __post_init__(self) -> None:
        if not any(not isinstance(item, DoJump) for item in self.items):
            raise ValueError("a mission needs at least one navigation item (waypoint or loiter)")
        if self.end_action not in ("loop", "loiter", "rtl"):
            raise ValueError(f"end_action must be loop, loiter or rtl, got {self.end_action!r}")
        for index, item in enumerate(self.items):
            if isinstance(item, DoJump) and item.target_index >= len(self.items):
                raise ValueError(f"item {index}: DO_JUMP to {item.target_index}, but the "
                                 f"mission has {len(self.items)} items")
            if isinstance(item, DoJump) and item.target_index == index:
                raise ValueError(f"item {index}: DO_JUMP to itself")

    def __len__(self) -> int:
        return len(self.items)


Leg = tuple[float, float, float, float]
"""A mission leg (north_a, east_a, north_b, east_b), m."""


def mission_legs(mission: Mission, start: tuple[float, float] | None = None
                 ) -> tuple[Leg, ...]:
    """The straight legs between consecutive navigation items in list order (DO_JUMPs left
    out), from `start` (north, east) when given, closed back to the first item when the
    mission loops."""
    points = [(item.north_m, item.east_m) for item in mission.items
              if not isinstance(item, DoJump)]
    first = [] if start is None else [start]
    if mission.end_action == "loop" and len(points) > 2:
        points.append(points[0])
    points = first + points
    return tuple((a[0], a[1], b[0], b[1]) for a, b in itertools.pairwise(points)
                 if a != b)


def distance_to_legs_m(legs: tuple[Leg, ...], north_m: float, east_m: float) -> float:
    """The horizontal distance from (north, east) to the nearest leg segment (inf: no legs)."""
    best = math.inf
    for an, ae, bn, be in legs:
        dn, de = bn - an, be - ae
        t = ((north_m - an) * dn + (east_m - ae) * de) / (dn * dn + de * de)
        t = min(max(t, 0.0), 1.0)
        best = min(best, math.hypot(north_m - an - t * dn, east_m - ae - t * de))
    return best
