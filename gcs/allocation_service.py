"""Multi-UAV task allocation served by the ground station (seed chapter 5, issue 11).

An operator publishes ``allocate`` (vehicles with their poses and speeds, targets) on any
team vehicle's command topic; the service validates it, runs the branch and bound
(`guidance.allocation.solve`, eq 5.14) with a time limit in a worker thread -- the event loop
never waits on the solver --, answers on that vehicle's reply topic with the assignment, and
uploads each vehicle's route as its mission (MAVLink mission protocol through the link), then
puts it in AUTO at the route's first target. ``add_target`` adds a target and replans; a
vehicle of the plan that is lost (LINK_LOST) makes the others share its unvisited targets.

    request --parse (gcs.mqtt_commands registry)--> AllocateArgs --validate--> AllocationRequest
        --worker thread: plan_allocation (solve, time limit)--> AllocationPlan
        --route_mission per vehicle--> upload, DO_SET_MISSION_CURRENT 1, AUTO --> reply

Frames: target and vehicle positions are NED metres from the team's origin: the home of the
team's lowest system id (HOME_POSITION, or its first fix until it sends one:
`gcs.vehicle_state.HomeSample`), fixed the first time a position is asked for and stated in
every reply as ``origin``; headings are degrees from north on
the wire, radians inside. The route a vehicle flies is a list of NAV_WAYPOINTs at its targets
and a NAV_LOITER_UNLIM over the last one (a vehicle with an empty route loiters where it is:
the seed's planner "removes it from flight").

Bad requests are refused with a reason naming the problem (no vehicles, no targets,
duplicate ids, non-finite or out-of-range numbers, a time limit <= 0 or over
`MAX_TIME_LIMIT_S`, more targets than the solver takes, coincident targets). Targets beyond
every vehicle's ``max_range_m`` give a *partial* answer: they are listed under ``unassigned``
with the reason and the rest is allocated; if none is reachable the request is refused.
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import Awaitable, Callable, Iterable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.link import LinkError, LinkEventKind, LinkManager, MissionItemInt
from gcs.mqtt_commands import CommandRejected, CommandSpec, OperatorCommand
from gcs.mqtt_commands import _Args as CommandArgs  # the registry's argument reader type
from gcs.vehicle_state import AUTOPILOT_COMPONENT_ID, HomeSample
from guidance.allocation import (
    MAX_TARGETS,
    AllocationModel,
    AllocationProblem,
    AllocationResult,
    CostWeights,
    Target,
    Vehicle,
    solve,
)
from vision.geodesy import GeodeticOrigin, geodetic_from_ned, ned_from_geodetic

log = logging.getLogger("gcs.allocation")

__all__ = [
    "MAX_TIME_LIMIT_S", "MAX_VEHICLES", "AddTargetArgs", "AllocateArgs", "AllocationPlan",
    "AllocationRequest", "AllocationService", "Fleet", "LinkFleet", "PlannedRoute",
    "VehiclePose", "allocation_command_specs", "cost_weights", "plan_allocation",
    "plan_payload", "route_mission", "serve_allocation",
]

MAX_TIME_LIMIT_S = 30.0
"""Longest solver time limit accepted (the MQTT handler's own timeout is 60 s)."""
MAX_VEHICLES = 16
DEFAULT_TIME_LIMIT_S = 1.0
DEFAULT_TURN_RADIUS_M = 40.0
DEFAULT_ALTITUDE_M = 80.0
# Positions beyond this are refused: the flat-earth frame (vision.geodesy) and a small UAV's
# radio reach end well before it.
_MAX_OFFSET_M = 100_000.0
COSTS = ("minmax", "collision", "arrival", "combined")


# ------------------------------------------------------------------ request types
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
        if abs(self.north_m) > _MAX_OFFSET_M or abs(self.east_m) > _MAX_OFFSET_M:
            raise ValueError(f"vehicle {self.system_id}: position more than "
                             f"{_MAX_OFFSET_M:g} m from the origin")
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


def _target(target_id: str, north_m: float, east_m: float) -> Target:
    if abs(north_m) > _MAX_OFFSET_M or abs(east_m) > _MAX_OFFSET_M:
        raise ValueError(f"target {target_id!r}: position more than {_MAX_OFFSET_M:g} m "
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


def _check_time_limit(time_limit_s: float) -> None:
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
        ids = [v.system_id for v in self.vehicles]
        dupes = sorted({i for i in ids if ids.count(i) > 1})
        if dupes:
            raise ValueError(f"duplicate vehicle system_id(s) {dupes}")
        names = [t.id for t in self.targets]
        dup_names = sorted({i for i in names if names.count(i) > 1})
        if dup_names:
            raise ValueError(f"duplicate target id(s) {dup_names}")
        _check_time_limit(self.time_limit_s)
        if self.altitude_m is not None and not (math.isfinite(self.altitude_m)
                                                and 1.0 <= self.altitude_m <= 5000.0):
            raise ValueError(f"altitude_m must be in [1, 5000], got {self.altitude_m}")


# ----------------------------------------------------------------- MQTT argument parsing
@dataclass(frozen=True)
class AllocateArgs:
    """The ``allocate`` command's arguments (validated): the request."""

    request: AllocationRequest


@dataclass(frozen=True)
class AddTargetArgs:
    """The ``add_target`` command's arguments: the new target and the solver time limit."""

    target: Target
    time_limit_s: float = DEFAULT_TIME_LIMIT_S

    def __post_init__(self) -> None:
        _check_time_limit(self.time_limit_s)


def _num(args: CommandArgs, key: str, required: bool = True) -> float | None:
    return args.number(key, required)


def _req(value: float | str | int | None, what: str) -> Any:
    if value is None:
        raise ValueError(f"missing {what}")
    return value


def _items(args: CommandArgs, key: str, limit: int) -> list[CommandArgs]:
    raw = args.array(key, required=False)
    if raw is None:
        raw = []
    if len(raw) > limit:
        raise ValueError(f"args.{key}: at most {limit} entries, got {len(raw)}")
    out = []
    for index, item in enumerate(raw):
        where = f"args.{key}[{index}]"
        if not isinstance(item, dict):
            raise ValueError(f"{where} must be an object")
        out.append(CommandArgs(item, where))
    return out


def _parse_target(item: CommandArgs) -> Target:
    target_id = _req(item.string("id"), "id")
    north = _req(_num(item, "north_m"), "north_m")
    east = _req(_num(item, "east_m"), "east_m")
    item.done()
    return _target(target_id, north, east)


def _parse_vehicle(item: CommandArgs, where: str) -> VehiclePose:
    system_id = _req(item.integer("system_id"), "system_id")
    north = _req(_num(item, "north_m"), "north_m")
    east = _req(_num(item, "east_m"), "east_m")
    heading_deg = _req(_num(item, "heading_deg"), "heading_deg")
    speed = _req(_num(item, "speed_mps"), "speed_mps")
    radius = _num(item, "turn_radius_m", required=False)
    max_range = _num(item, "max_range_m", required=False)
    item.done()
    if not -360.0 <= heading_deg <= 360.0:
        raise ValueError(f"{where}.heading_deg must be in [-360, 360], got {heading_deg}")
    try:
        return VehiclePose(system_id, north, east, math.radians(heading_deg), speed,
                           DEFAULT_TURN_RADIUS_M if radius is None else radius,
                           math.inf if max_range is None else max_range)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None


def _parse_allocate(args: CommandArgs) -> AllocateArgs:
    vehicles = [_parse_vehicle(v, f"args.vehicles[{k}]")
                for k, v in enumerate(_items(args, "vehicles", MAX_VEHICLES))]
    targets = [_parse_target(t) for t in _items(args, "targets", MAX_TARGETS)]
    cost = args.string("cost", required=False, max_len=16) or "combined"
    beta = _num(args, "beta_m3", required=False)
    gamma = _num(args, "gamma_m_s2", required=False)
    time_limit = _num(args, "time_limit_s", required=False)
    altitude = _num(args, "altitude_m", required=False)
    action = args.string("action", required=False, max_len=8) or "fly"
    args.done()
    if action not in ("fly", "plan"):
        raise ValueError(f"args.action must be 'fly' (upload the routes) or 'plan' (answer "
                         f"only), got {action!r}")
    if (beta is not None and beta < 0.0) or (gamma is not None and gamma < 0.0):
        raise ValueError("args.beta_m3 and args.gamma_m_s2 must be >= 0")
    return AllocateArgs(AllocationRequest(
        tuple(vehicles), tuple(targets), cost_weights(cost, beta, gamma),
        DEFAULT_TIME_LIMIT_S if time_limit is None else time_limit, altitude,
        fly=action == "fly"))


def _parse_add_target(args: CommandArgs) -> AddTargetArgs:
    target_id = _req(args.string("id"), "id")
    north = _req(_num(args, "north_m"), "north_m")
    east = _req(_num(args, "east_m"), "east_m")
    time_limit = _num(args, "time_limit_s", required=False)
    args.done()
    return AddTargetArgs(_target(target_id, north, east),
                         DEFAULT_TIME_LIMIT_S if time_limit is None else time_limit)


def allocation_command_specs() -> tuple[CommandSpec, ...]:
    """The ``allocate`` and ``add_target`` commands for `gcs.mqtt_commands.CommandRegistry`."""
    return (
        CommandSpec("allocate", _parse_allocate,
                    "allocate targets to vehicles (branch and bound) and fly the routes"),
        CommandSpec("add_target", _parse_add_target,
                    "add a target to the current allocation and replan"),
    )


# ------------------------------------------------------------------------ planning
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
    """Solve `request` (seed eq 5.14 by branch and bound, `guidance.allocation.solve`) within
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


def route_mission(targets: Sequence[tuple[float, float]], altitude_m: float,
                  origin: GeodeticOrigin, here: tuple[float, float]) -> list[MissionItemInt]:
    """Mission items flying through `targets` (NED m) at `altitude_m` above home, then
    loitering over the last one; an empty route loiters over `here` (the vehicle's position).
    Seq 0 is the home slot, which ArduPilot fills with its own home."""
    def lat_lon(north: float, east: float) -> tuple[float, float]:
        lat, lon, _ = geodetic_from_ned(origin, north, east, 0.0)
        return math.degrees(lat), math.degrees(lon)

    items = [MissionItemInt.waypoint(*lat_lon(*here), 0.0)]
    for north, east in targets:
        items.append(MissionItemInt.waypoint(*lat_lon(north, east), altitude_m))
    lat, lon = lat_lon(*(targets[-1] if targets else here))
    items.append(MissionItemInt(mavlink2.MAV_CMD_NAV_LOITER_UNLIM, x=round(lat * 1e7),
                                y=round(lon * 1e7), z=altitude_m))
    return items


def _origin_payload(origin: GeodeticOrigin | None) -> dict[str, float] | None:
    if origin is None:
        return None
    return {"latitude_deg": math.degrees(origin.lat_rad),
            "longitude_deg": math.degrees(origin.lon_rad), "altitude_m": origin.alt_m}


# --------------------------------------------------------------------------- fleet
class Fleet(Protocol):
    """What the service needs from the vehicles: liveness, poses, and flying a mission."""

    @property
    def origin(self) -> GeodeticOrigin | None:
        """The frame of `position` and of routes, or None until a vehicle has told its home
        (a HOME_POSITION that comes after the first fix moves it, until it is held)."""

    def hold_origin(self) -> GeodeticOrigin | None:
        """Keep `origin` as it is now from here on (a plan is about to be flown in it)."""

    def alive(self, system_id: int) -> bool: ...

    def position(self, system_id: int) -> tuple[float, float, float, float] | None:
        """(north_m, east_m, course_rad, relative_altitude_m) now, or None if unknown."""

    async def fly_mission(self, system_id: int, items: Sequence[MissionItemInt]) -> None:
        """Upload `items` and fly them from the first one (AUTO); LinkError on failure."""


class LinkFleet:
    """The vehicles of one or several `LinkManager`s, positions in the NED frame of `origin`:
    the home of the lowest system id that has told one (module docstring), held from the
    first plan flown on so that its targets never move; `origin` given holds it from the
    start (a harness that knows where the simulation's frame is)."""

    def __init__(self, managers: Iterable[LinkManager],
                 origin: GeodeticOrigin | None = None) -> None:
        self.managers = list(managers)
        self._origin = origin

    @property
    def origin(self) -> GeodeticOrigin | None:
        if self._origin is not None:
            return self._origin
        for system_id in self.system_ids():
            vehicle = self._vehicle(system_id)
            home: HomeSample | None = None if vehicle is None else vehicle.telemetry.home
            if home is not None:
                return home.origin()
        return None

    def hold_origin(self) -> GeodeticOrigin | None:
        if self._origin is None:
            self._origin = self.origin
            if self._origin is not None:
                o = self._origin
                log.info("allocation: the frame's origin is held at %.7f, %.7f, %.1f m",
                         math.degrees(o.lat_rad), math.degrees(o.lon_rad), o.alt_m)
        return self._origin

    def _vehicle(self, system_id: int) -> Any:
        for manager in self.managers:
            vehicle = manager.vehicle(system_id)
            if vehicle is not None:
                return vehicle
        return None

    def system_ids(self) -> list[int]:
        return sorted({s for m in self.managers for s in m.vehicles})

    def alive(self, system_id: int) -> bool:
        vehicle = self._vehicle(system_id)
        return bool(vehicle is not None and vehicle.alive)

    def position(self, system_id: int) -> tuple[float, float, float, float] | None:
        vehicle = self._vehicle(system_id)
        origin = self.origin
        if vehicle is None or vehicle.telemetry.position is None or origin is None:
            return None
        pos = vehicle.telemetry.position
        north, east, _ = ned_from_geodetic(origin, math.radians(pos.latitude_deg),
                                           math.radians(pos.longitude_deg), pos.altitude_msl_m)
        vn, ve, _ = pos.velocity_ned_mps
        if math.hypot(vn, ve) > 1.0:
            course = math.atan2(ve, vn)
        elif pos.heading_rad is not None:
            course = pos.heading_rad
        else:
            att = vehicle.telemetry.attitude
            course = att.yaw_rad if att is not None else 0.0
        return north, east, course, pos.relative_altitude_m

    async def fly_mission(self, system_id: int, items: Sequence[MissionItemInt]) -> None:
        vehicle = self._vehicle(system_id)
        if vehicle is None:
            raise LinkError(f"system {system_id} is unknown")
        await vehicle.upload_mission(items)
        result = await vehicle.command_long(mavlink2.MAV_CMD_DO_SET_MISSION_CURRENT, [1.0])
        if result == mavlink2.MAV_RESULT_UNSUPPORTED:
            # Autopilots older than the command (ArduPilot < 4.4) take the message instead.
            vehicle.send(vehicle.manager.codec.mav.mission_set_current_encode(
                system_id, AUTOPILOT_COMPONENT_ID, 1))
        elif result != mavlink2.MAV_RESULT_ACCEPTED:
            raise LinkError(f"system {system_id} refused DO_SET_MISSION_CURRENT ({result})")
        heartbeat = vehicle.telemetry.heartbeat
        if heartbeat is None or heartbeat.mode_name != "AUTO":
            await vehicle.set_mode("AUTO")


# ------------------------------------------------------------------------- service
EventSink = Callable[..., None]


@dataclass(frozen=True)
class VisitRecord:
    target_id: str
    system_id: int
    local_time_s: float


@dataclass
class _TeamState:
    """The plan being flown: its vehicles (their request poses give speed, radius, range),
    every known target, and the targets visited so far."""

    plan: AllocationPlan | None = None
    vehicles: dict[int, VehiclePose] = field(default_factory=dict)
    targets: dict[str, Target] = field(default_factory=dict)
    visited: dict[str, VisitRecord] = field(default_factory=dict)
    lost: set[int] = field(default_factory=set)


class AllocationService:
    """Serves ``allocate`` / ``add_target`` and replans on vehicle loss (module docstring).

    fleet: the vehicles (`LinkFleet`) and their NED frame; visit_radius_m: how near a
    vehicle must come for a target to count as visited; publish_event(kind, system_id,
    detail, **fields): where replans are announced (`MqttBridge.publish_event`), or None.
    """

    def __init__(self, fleet: Fleet, *,
                 visit_radius_m: float = 20.0,
                 publish_event: EventSink | None = None) -> None:
        if not (math.isfinite(visit_radius_m) and visit_radius_m > 0.0):
            raise ValueError(f"visit_radius_m must be a positive number, got {visit_radius_m}")
        self.fleet = fleet
        self.visit_radius_m = visit_radius_m
        self.publish_event = publish_event
        self.state = _TeamState()
        self.history: list[dict[str, Any]] = []
        """Every plan flown: {"reason", "result"} (the reply payloads), oldest first."""
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="allocation")
        self._lock = asyncio.Lock()

    @property
    def origin(self) -> GeodeticOrigin | None:
        """The plan's NED frame (the fleet's), None while no vehicle has told its home."""
        return self.fleet.origin

    # -- MQTT ---------------------------------------------------------------------------
    def handlers(self) -> dict[str, Callable[[OperatorCommand], Awaitable[Mapping[str, Any]]]]:
        """Command name -> handler, for `MqttBridge(handlers=...)` / `add_handler`."""
        return {"allocate": self._on_allocate, "add_target": self._on_add_target}

    def attach(self, bridge: Any) -> None:
        """Serve the commands on `bridge` (an `MqttBridge` whose registry has them) and
        announce replans on its events topics."""
        for name, handler in self.handlers().items():
            bridge.add_handler(name, handler)
        if self.publish_event is None:
            self.publish_event = bridge.publish_event

    async def _on_allocate(self, command: OperatorCommand) -> Mapping[str, Any]:
        args = command.args
        if not isinstance(args, AllocateArgs):
            raise CommandRejected("allocate: unexpected arguments")
        try:
            return await self.allocate(args.request, reason=f"request {command.request_id}")
        except ValueError as exc:
            raise CommandRejected(str(exc)) from None

    async def _on_add_target(self, command: OperatorCommand) -> Mapping[str, Any]:
        args = command.args
        if not isinstance(args, AddTargetArgs):
            raise CommandRejected("add_target: unexpected arguments")
        try:
            return await self.add_target(args.target, args.time_limit_s)
        except ValueError as exc:
            raise CommandRejected(str(exc)) from None

    # -- operations ---------------------------------------------------------------------
    async def solve(self, request: AllocationRequest) -> AllocationPlan:
        """`plan_allocation` in the worker thread; the loop keeps running meanwhile.

        One solve at a time; a solve still running 5 s past its time limit (a huge model
        build) is abandoned with a ValueError (the thread finishes on its own)."""
        loop = asyncio.get_running_loop()
        future = loop.run_in_executor(self._executor, plan_allocation, request)
        try:
            return await asyncio.wait_for(asyncio.shield(future), request.time_limit_s + 5.0)
        except TimeoutError:
            raise ValueError(f"the solver did not finish within {request.time_limit_s:g} s "
                             f"+ 5 s") from None

    async def allocate(self, request: AllocationRequest, reason: str = "request"
                       ) -> dict[str, Any]:
        """Plan `request`; when request.fly, make it the team's plan and upload the routes.
        Returns the reply payload (plan_payload plus "uploads": system id -> "ok" or error).
        ValueError for a request that cannot be planned."""
        if request.fly:
            unknown = [v.system_id for v in request.vehicles if not self.fleet.alive(v.system_id)]
            if unknown:
                raise ValueError(f"vehicle(s) {unknown} are not connected (alive) here")
            if self.fleet.hold_origin() is None:
                raise ValueError("no vehicle has told its home (HOME_POSITION) or position "
                                 "yet: the plan has no frame")
        async with self._lock:
            plan = await self.solve(request)
            payload = plan_payload(plan)
            payload["origin"] = _origin_payload(self.origin)
            if not request.fly:
                payload["uploads"] = {}
                return payload
            self.state = _TeamState(
                vehicles={v.system_id: v for v in request.vehicles},
                targets={t.id: t for t in request.targets})
            return await self._fly(plan, payload, reason)

    async def add_target(self, target: Target, time_limit_s: float = DEFAULT_TIME_LIMIT_S
                         ) -> dict[str, Any]:
        """Add `target` to the plan being flown and replan from the vehicles' present poses."""
        if self.state.plan is None:
            raise ValueError("no allocation is being flown: send 'allocate' first")
        if target.id in self.state.targets:
            raise ValueError(f"target id {target.id!r} is already in the allocation")
        async with self._lock:
            self.state.targets[target.id] = target
            try:
                return await self._replan(f"target {target.id} added", time_limit_s)
            except ValueError:
                del self.state.targets[target.id]
                raise

    async def vehicle_lost(self, system_id: int) -> dict[str, Any] | None:
        """Replan without `system_id` when it is in the plan (None otherwise)."""
        if system_id not in self.state.vehicles or system_id in self.state.lost:
            return None
        async with self._lock:
            self.state.lost.add(system_id)
            try:
                return await self._replan(f"vehicle {system_id} lost", DEFAULT_TIME_LIMIT_S)
            except ValueError as exc:
                self._announce("allocation_failed", f"vehicle {system_id} lost: {exc}")
                return None

    def note_position(self, system_id: int, north_m: float, east_m: float,
                      local_time_s: float) -> list[str]:
        """Mark the plan's targets within visit_radius_m of a vehicle as visited; the new ids."""
        new = []
        for target in self.state.targets.values():
            if target.id in self.state.visited:
                continue
            if math.hypot(target.north_m - north_m, target.east_m - east_m) \
                    <= self.visit_radius_m:
                self.state.visited[target.id] = VisitRecord(target.id, system_id, local_time_s)
                new.append(target.id)
        return new

    @property
    def unvisited(self) -> list[str]:
        return [t for t in self.state.targets if t not in self.state.visited]

    async def run(self, managers: Sequence[LinkManager]) -> None:
        """Watch the links: positions mark visits, LINK_LOST of a planned vehicle replans.
        Runs until cancelled; nothing a vehicle sends ends it."""
        async with asyncio.TaskGroup() as group:
            for manager in managers:
                group.create_task(self._watch_positions(manager))
                group.create_task(self._watch_events(manager))

    async def _watch_positions(self, manager: LinkManager) -> None:
        loop = asyncio.get_running_loop()
        with manager.subscribe_all({"GLOBAL_POSITION_INT"}) as sub:
            async for msg in sub:
                origin = self.origin
                if origin is None:
                    continue
                try:
                    north, east, _ = ned_from_geodetic(
                        origin, math.radians(msg.lat * 1e-7), math.radians(msg.lon * 1e-7),
                        msg.alt * 1e-3)
                    self.note_position(msg.get_srcSystem(), north, east, loop.time())
                except (ValueError, TypeError) as exc:
                    log.warning("allocation: position of system %s ignored: %s",
                                msg.get_srcSystem(), exc)

    async def _watch_events(self, manager: LinkManager) -> None:
        with manager.events() as events:
            async for event in events:
                if event.kind is LinkEventKind.LINK_LOST and event.system_id is not None:
                    try:
                        await self.vehicle_lost(event.system_id)
                    except Exception as exc:  # a failed replan must not end the watcher
                        log.exception("allocation: replan after loss of %s failed",
                                      event.system_id)
                        self._announce("allocation_failed", f"replan failed: {exc}")

    # -- internals ----------------------------------------------------------------------
    async def _replan(self, reason: str, time_limit_s: float) -> dict[str, Any]:
        """Plan the unvisited targets over the live vehicles of the plan, at their poses now."""
        state = self.state
        remaining = [t for tid, t in state.targets.items() if tid not in state.visited]
        if not remaining:
            self._announce("allocation_complete", f"{reason}: every target visited")
            return {"assignment": [], "unassigned": [], "partial": False, "uploads": {},
                    "complete": True}
        poses = []
        for sid, pose in state.vehicles.items():
            if sid in state.lost or not self.fleet.alive(sid):
                continue
            now = self.fleet.position(sid)
            if now is None:
                continue
            poses.append(replace(pose, north_m=now[0], east_m=now[1], heading_rad=now[2]))
        if not poses:
            raise ValueError(f"{reason}: no vehicle of the allocation is left to fly")
        assert state.plan is not None
        request = replace(state.plan.request, vehicles=tuple(poses), targets=tuple(remaining),
                          time_limit_s=time_limit_s)
        plan = await self.solve(request)
        payload = plan_payload(plan)
        payload["origin"] = _origin_payload(self.origin)
        return await self._fly(plan, payload, reason)

    async def _fly(self, plan: AllocationPlan, payload: dict[str, Any], reason: str
                   ) -> dict[str, Any]:
        self.state.plan = plan
        targets = {t.id: t for t in plan.request.targets}
        origin = self.origin
        assert origin is not None  # allocate refuses to fly without a frame

        async def upload(route: PlannedRoute) -> tuple[int, str]:
            pose = next(v for v in plan.request.vehicles if v.system_id == route.system_id)
            now = self.fleet.position(route.system_id)
            altitude = plan.request.altitude_m
            if altitude is None:
                altitude = now[3] if now is not None and now[3] >= 1.0 else DEFAULT_ALTITUDE_M
            here = (pose.north_m, pose.east_m) if now is None else (now[0], now[1])
            items = route_mission([(targets[t].north_m, targets[t].east_m)
                                   for t in route.target_ids], altitude, origin, here)
            try:
                await self.fleet.fly_mission(route.system_id, items)
            except (LinkError, ValueError) as exc:
                return route.system_id, f"failed: {exc}"
            return route.system_id, "ok"

        results = await asyncio.gather(*(upload(r) for r in plan.routes))
        payload["uploads"] = {str(sid): status for sid, status in results}
        payload["visited"] = sorted(self.state.visited)
        self.history.append({"reason": reason, "result": payload})
        self._announce("allocation_planned", reason, plan=payload)
        return payload

    def _announce(self, kind: str, detail: str, **fields: Any) -> None:
        log.info("allocation: %s %s", kind, detail)
        if self.publish_event is not None:
            try:
                self.publish_event(kind, None, detail, **fields)
            except Exception:  # the MQTT side is never on the critical path
                log.exception("allocation: publishing %s failed", kind)

    def close(self) -> None:
        """Let the worker thread go (a running solve finishes on its own)."""
        self._executor.shutdown(wait=False, cancel_futures=True)


def serve_allocation(bridge: Any, managers: Sequence[LinkManager],
                     visit_radius_m: float = 20.0) -> asyncio.Task[None]:
    """Serve ``allocate`` / ``add_target`` on `bridge` (an entered `MqttBridge`) over the
    vehicles of `managers`, in the frame of their home (`LinkFleet`); the returned task
    watches the links (visits, losses) until it is cancelled, then lets the solver thread go.
    The daemon's MQTT side calls this."""
    service = AllocationService(LinkFleet(managers), visit_radius_m=visit_radius_m)
    service.attach(bridge)

    async def watch() -> None:
        try:
            await service.run(managers)
        finally:
            service.close()

    task = asyncio.create_task(watch(), name="allocation:watch")
    return task
