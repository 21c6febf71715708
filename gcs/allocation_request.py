"""The task allocation's request (seed chapter 5, issue 11): the vehicles' poses, the targets,
the cost weights and the limits a request is checked against, validated at construction.

Positions are NED metres from the team's origin (`gcs.allocation_fleet.LinkFleet`); headings are
radians from north inside (degrees on the wire, `gcs.allocation_commands`). A bad request raises
ValueError naming the problem (no vehicles, no targets, duplicate ids, non-finite or out-of-range
numbers, a time limit <= 0 or over `MAX_TIME_LIMIT_S`, more targets than the solver takes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from guidance.allocation_problem import MAX_TARGETS, CostWeights, Target, Vehicle, repeated

MAX_TIME_LIMIT_S = 30.0
"""Longest solver time limit accepted (the MQTT handler's own timeout is 60 s)."""
MAX_VEHICLES = 16
DEFAULT_TIME_LIMIT_S = 1.0
DEFAULT_TURN_RADIUS_M = 40.0
DEFAULT_ALTITUDE_M = 80.0
# Positions beyond this are refused: the flat-earth frame (vision.geodesy) and a small UAV's
# radio reach end well before it.
MAX_OFFSET_M = 100_000.0
COSTS = ("minmax", "collision", "arrival", "combined")


@dataclass(frozen=True)
class VehiclePose:
    """A vehicle in a request: system id, NED position (m), heading (rad from north), speed,
    turn radius, range of its straight route (inf: unlimited)."""

    system_id: int
    north_m: float
    east_m: float
    heading_rad: float
    speed_mps: float
    turn_radius_m: float = DEFAULT_TURN_RADIUS_M
    max_range_m: float = math.inf

    def __post_init__(self) -> None:
        if not 1 <= self.system_id <= 255:
            raise ValueError(f"system_id must be 1..255, got {self.system_id}")
        for name in ("north_m", "east_m", "heading_rad", "speed_mps", "turn_radius_m"):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ValueError(f"vehicle {self.system_id}: {name} must be finite, got {value}")
        if abs(self.north_m) > MAX_OFFSET_M or abs(self.east_m) > MAX_OFFSET_M:
            raise ValueError(f"vehicle {self.system_id}: position more than "
                             f"{MAX_OFFSET_M:g} m from the origin")
        if not 0.5 <= self.speed_mps <= 100.0:
            raise ValueError(f"vehicle {self.system_id}: speed_mps must be in [0.5, 100], "
                             f"got {self.speed_mps}")
        if not 1.0 <= self.turn_radius_m <= 5000.0:
            raise ValueError(f"vehicle {self.system_id}: turn_radius_m must be in [1, 5000], "
                             f"got {self.turn_radius_m}")
        if math.isnan(self.max_range_m) or self.max_range_m <= 0.0:
            raise ValueError(f"vehicle {self.system_id}: max_range_m must be > 0, "
                             f"got {self.max_range_m}")

    def as_vehicle(self) -> Vehicle:
        return Vehicle(str(self.system_id), self.north_m, self.east_m, self.heading_rad,
                       self.speed_mps, self.turn_radius_m, self.max_range_m)


def checked_target(target_id: str, north_m: float, east_m: float) -> Target:
    """The target `target_id` at (north_m, east_m), refused beyond `MAX_OFFSET_M`."""
    if abs(north_m) > MAX_OFFSET_M or abs(east_m) > MAX_OFFSET_M:
        raise ValueError(f"target {target_id!r}: position more than {MAX_OFFSET_M:g} m "
                         f"from the origin")
    return Target(target_id, north_m, east_m)


def cost_weights(cost: str, beta_m3: float | None = None,
                 gamma_m_s2: float | None = None) -> CostWeights:
    """The seed's cost function `cost` (eq 5.1, 5.12-5.14) with its weights, or overrides."""
    if cost not in COSTS:
        raise ValueError(f"cost must be one of {', '.join(COSTS)}, got {cost!r}")
    base = {"minmax": CostWeights.minmax, "collision": CostWeights.collision,
            "arrival": CostWeights.arrival, "combined": CostWeights.combined}[cost]()
    return CostWeights(base.beta_m3 if beta_m3 is None else beta_m3,
                       base.gamma_m_s2 if gamma_m_s2 is None else gamma_m_s2)


def check_time_limit(time_limit_s: float) -> None:
    """ValueError unless 0 < time_limit_s <= MAX_TIME_LIMIT_S."""
    if not (math.isfinite(time_limit_s) and 0.0 < time_limit_s <= MAX_TIME_LIMIT_S):
        raise ValueError(f"time_limit_s must be > 0 and <= {MAX_TIME_LIMIT_S:g} s, "
                         f"got {time_limit_s:g}")


@dataclass(frozen=True)
class AllocationRequest:
    """A validated allocation: vehicles, targets, weights, solver time limit, mission
    altitude (None: each vehicle's present altitude) and whether to upload the routes."""

    vehicles: tuple[VehiclePose, ...]
    targets: tuple[Target, ...]
    weights: CostWeights = field(default_factory=CostWeights.combined)
    time_limit_s: float = DEFAULT_TIME_LIMIT_S
    altitude_m: float | None = None
    fly: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "vehicles", tuple(self.vehicles))
        object.__setattr__(self, "targets", tuple(self.targets))
        if not self.vehicles:
            raise ValueError("the request has no vehicles")
        if not self.targets:
            raise ValueError("the request has no targets")
        if len(self.vehicles) > MAX_VEHICLES:
            raise ValueError(f"at most {MAX_VEHICLES} vehicles, got {len(self.vehicles)}")
        if len(self.targets) > MAX_TARGETS:
            raise ValueError(f"at most {MAX_TARGETS} targets, got {len(self.targets)}")
        dupes = repeated([v.system_id for v in self.vehicles])
        if dupes:
            raise ValueError(f"duplicate vehicle system_id(s) {dupes}")
        dup_names = repeated([t.id for t in self.targets])
        if dup_names:
            raise ValueError(f"duplicate target id(s) {dup_names}")
        check_time_limit(self.time_limit_s)
        if self.altitude_m is not None and not (math.isfinite(self.altitude_m)
                                                and 1.0 <= self.altitude_m <= 5000.0):
            raise ValueError(f"altitude_m must be in [1, 5000], got {self.altitude_m}")
