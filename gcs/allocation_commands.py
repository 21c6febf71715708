"""The task allocation's MQTT commands: ``allocate`` and ``add_target``, their argument
schemas and parsers for `gcs.mqtt_commands.CommandRegistry` (`gcs.operator_commands` registers
them; `gcs.allocation_service.AllocationService` serves them).

Headings are degrees from north on the wire and radians in the `AllocationRequest`; every
missing, unknown or out-of-range argument is refused with its path (``args.vehicles[0].speed_mps``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from gcs.allocation_request import (
    DEFAULT_TIME_LIMIT_S,
    DEFAULT_TURN_RADIUS_M,
    MAX_VEHICLES,
    AllocationRequest,
    VehiclePose,
    check_time_limit,
    checked_target,
    cost_weights,
)
from gcs.mqtt_commands import CommandSpec
from gcs.mqtt_commands import _Args as CommandArgs  # the registry's argument reader type
from guidance.allocation_problem import MAX_TARGETS, Target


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
        check_time_limit(self.time_limit_s)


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
    return checked_target(target_id, north, east)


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
    return AddTargetArgs(checked_target(target_id, north, east),
                         DEFAULT_TIME_LIMIT_S if time_limit is None else time_limit)


def allocation_command_specs() -> tuple[CommandSpec, ...]:
    """The ``allocate`` and ``add_target`` commands for `gcs.mqtt_commands.CommandRegistry`."""
    return (
        CommandSpec("allocate", _parse_allocate,
                    "allocate targets to vehicles (branch and bound) and fly the routes"),
        CommandSpec("add_target", _parse_add_target,
                    "add a target to the current allocation and replan"),
    )
