"""Multi-UAV task allocation served by the ground station (seed chapter 5, issue 11).

An operator publishes ``allocate`` (vehicles with their poses and speeds, targets) on any
team vehicle's command topic; the service validates it, runs the branch and bound
(`guidance.allocation_search.solve`, eq 5.14) with a time limit in a worker thread -- the
event loop never waits on the solver --, answers on that vehicle's reply topic with the
assignment, and uploads each vehicle's route as its mission (MAVLink mission protocol through
the link), then puts it in AUTO at the route's first target. ``add_target`` adds a target
and replans; a vehicle of the plan that is lost (LINK_LOST) makes the others share its
unvisited targets.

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

The parts: `gcs.allocation_request` (the validated request), `gcs.allocation_commands` (the
MQTT commands' arguments), `gcs.allocation_plan` (solving and the reply payload),
`gcs.allocation_fleet` (the vehicles, their frame and the route missions); this module is the
service that ties them to the links and replans.
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import Awaitable, Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from typing import Any

from gcs.allocation_commands import AddTargetArgs, AllocateArgs
from gcs.allocation_fleet import Fleet, LinkFleet, route_mission
from gcs.allocation_plan import (
    AllocationPlan,
    PlannedRoute,
    origin_payload,
    plan_allocation,
    plan_payload,
)
from gcs.allocation_request import (
    DEFAULT_ALTITUDE_M,
    DEFAULT_TIME_LIMIT_S,
    AllocationRequest,
    VehiclePose,
)
from gcs.link import LinkError, LinkEventKind, LinkManager
from gcs.mqtt_commands import CommandRejected, OperatorCommand
from guidance.allocation_problem import Target
from vision.geodesy import GeodeticOrigin, ned_from_geodetic

log = logging.getLogger("gcs.allocation")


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
            payload["origin"] = origin_payload(self.origin)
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
        payload["origin"] = origin_payload(self.origin)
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
