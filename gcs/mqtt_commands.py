"""Operator commands arriving over MQTT: their schemas and validation, with no I/O.

A command is one JSON object published to ``<prefix>/vehicle/<system_id>/command``::

    {"id": "op-17", "command": "start_behaviour", "args": {"behaviour": "single_obstacle"}}

``id`` (optional, a string of at most 64 characters) is echoed in the reply so an operator can
match answers to questions; ``args`` (optional, an object) holds the command's arguments.
`parse_command` turns the raw payload into an `OperatorCommand` whose ``args`` is the typed,
frozen dataclass of that command, or raises `CommandRejected` with the reason to send back
(and the request id when it could be read). Every check happens here, before anything touches
a vehicle: size, UTF-8, JSON, object shape, unknown keys, types, ranges.

The registry is open: `CommandRegistry.register` adds a command (its name, an argument parser
and a one-line description), so a service that lands later (task allocation) plugs its own
command in without touching this module. `BUILTIN_COMMANDS` are the commands of issue 7:
``start_behaviour``, ``stop_behaviour``, ``track_target`` and ``upload_mission``;
`gcs.operator_commands.default_registry()` is the daemon's registry.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

__all__ = [
    "BUILTIN_COMMANDS",
    "MAX_BEHAVIOUR_STEPS",
    "MAX_COMMAND_BYTES",
    "MAX_MISSION_ITEMS",
    "BehaviourStep",
    "CommandArgs",
    "CommandRegistry",
    "CommandRejected",
    "CommandReply",
    "CommandSpec",
    "MissionWaypoint",
    "OperatorCommand",
    "StartBehaviour",
    "StopBehaviour",
    "TrackTarget",
    "UploadMission",
    "parse_command",
    "reply_payload",
]

MAX_COMMAND_BYTES = 64 * 1024
"""Largest command payload accepted; larger ones are refused before JSON decoding."""

MAX_MISSION_ITEMS = 250

_ID_PATTERN = re.compile(r"^[A-Za-z0-9_.:\-]{1,64}$")
_NAME_PATTERN = re.compile(r"^[a-z][a-z0-9_]{0,63}$")
_TOP_LEVEL_KEYS = frozenset({"id", "command", "args"})


class CommandRejected(ValueError):
    """A command refused before execution; `reason` goes back on the reply topic."""

    def __init__(self, reason: str, request_id: str | None = None,
                 command: str | None = None) -> None:
        super().__init__(reason)
        self.reason = reason
        self.request_id = request_id
        self.command = command


# ------------------------------------------------------------------------- argument types
MAX_BEHAVIOUR_STEPS = 100
"""Most scripted steps a start_behaviour may carry (they go into the tlog's switch record)."""


@dataclass(frozen=True)
class BehaviourStep:
    """One scripted setpoint of a started behaviour (the ``[[gcs.steps]]`` table's keys)."""

    hold_s: float
    roll_deg: float = 0.0
    pitch_deg: float = 0.0

    def __post_init__(self) -> None:
        if not 0.0 < self.hold_s <= 3600.0:
            raise ValueError(f"hold_s must be in (0, 3600], got {self.hold_s}")
        if not -80.0 <= self.roll_deg <= 80.0:
            raise ValueError(f"roll_deg must be in [-80, 80], got {self.roll_deg}")
        if not -45.0 <= self.pitch_deg <= 45.0:
            raise ValueError(f"pitch_deg must be in [-45, 45], got {self.pitch_deg}")


@dataclass(frozen=True)
class StartBehaviour:
    """Start behaviour `behaviour` (a name the daemon's behaviour registry knows), built
    from `gains` (its named numbers, the ``[gcs] gains`` table), `steps` (``[[gcs.steps]]``)
    and `start_s` (vehicle time from which it may take command; None: at once), all checked
    by the behaviour's own factory. `params` is the earlier name of `gains`."""

    behaviour: str
    params: Mapping[str, Any]
    gains: Mapping[str, float] = field(default_factory=dict)
    steps: tuple[BehaviourStep, ...] = ()
    start_s: float | None = None

    def __post_init__(self) -> None:
        if not _NAME_PATTERN.match(self.behaviour):
            raise ValueError(f"behaviour name {self.behaviour!r} must be lower_snake_case, "
                             f"1..64 characters")
        if len(self.steps) > MAX_BEHAVIOUR_STEPS:
            raise ValueError(f"at most {MAX_BEHAVIOUR_STEPS} steps, got {len(self.steps)}")
        if self.start_s is not None and not 0.0 <= self.start_s <= 1e6:
            raise ValueError(f"start_s must be in [0, 1e6] s, got {self.start_s}")

    @property
    def has_arguments(self) -> bool:
        """True when the command says how to build the behaviour (not just its name)."""
        return bool(self.params or self.gains or self.steps) or self.start_s is not None


@dataclass(frozen=True)
class StopBehaviour:
    """Stop the active behaviour; the vehicle returns to `fallback_mode` (an ArduPlane mode
    name; None: the daemon's configured fallback)."""

    fallback_mode: str | None = None


@dataclass(frozen=True)
class TrackTarget:
    """Track one target: either an estimator's `target_id`, or a ground position."""

    target_id: int | None = None
    latitude_deg: float | None = None
    longitude_deg: float | None = None

    def __post_init__(self) -> None:
        by_id = self.target_id is not None
        by_position = self.latitude_deg is not None or self.longitude_deg is not None
        if by_id == by_position:
            raise ValueError("track_target needs either target_id or latitude_deg and "
                             "longitude_deg, not both and not neither")
        if by_id and self.target_id is not None and self.target_id < 0:
            raise ValueError(f"target_id must be >= 0, got {self.target_id}")
        if by_position:
            if self.latitude_deg is None or self.longitude_deg is None:
                raise ValueError("track_target by position needs both latitude_deg and "
                                 "longitude_deg")
            _check_lat_lon(self.latitude_deg, self.longitude_deg)


@dataclass(frozen=True)
class MissionWaypoint:
    """One waypoint of an uploaded mission (altitude relative to home)."""

    latitude_deg: float
    longitude_deg: float
    relative_altitude_m: float

    def __post_init__(self) -> None:
        _check_lat_lon(self.latitude_deg, self.longitude_deg)
        if not -100.0 <= self.relative_altitude_m <= 5000.0:
            raise ValueError(f"relative_altitude_m must be in [-100, 5000], "
                             f"got {self.relative_altitude_m}")


@dataclass(frozen=True)
class UploadMission:
    """Replace the vehicle's mission by these waypoints (1..MAX_MISSION_ITEMS)."""

    waypoints: tuple[MissionWaypoint, ...]

    def __post_init__(self) -> None:
        if not 1 <= len(self.waypoints) <= MAX_MISSION_ITEMS:
            raise ValueError(f"a mission needs 1..{MAX_MISSION_ITEMS} waypoints, "
                             f"got {len(self.waypoints)}")


def _check_lat_lon(latitude_deg: float, longitude_deg: float) -> None:
    if not -90.0 <= latitude_deg <= 90.0:
        raise ValueError(f"latitude_deg must be in [-90, 90], got {latitude_deg}")
    if not -180.0 <= longitude_deg <= 180.0:
        raise ValueError(f"longitude_deg must be in [-180, 180], got {longitude_deg}")


# ----------------------------------------------------------------------- field readers
class CommandArgs:
    """Typed access to one command's ``args`` object, what a `CommandSpec` parser receives:
    every read names the field on error, and `done` refuses keys nobody read (a misspelt
    optional field is an error, not a no-op).
    """

    def __init__(self, raw: Mapping[str, Any], where: str) -> None:
        self._raw = raw
        self._where = where
        self._seen: set[str] = set()

    def _get(self, key: str, required: bool) -> Any:
        self._seen.add(key)
        if key not in self._raw or self._raw[key] is None:
            if required:
                raise ValueError(f"{self._where}: missing required field {key!r}")
            return None
        return self._raw[key]

    def string(self, key: str, required: bool = True, max_len: int = 64) -> str | None:
        value = self._get(key, required)
        if value is None:
            return None
        if not isinstance(value, str):
            raise ValueError(f"{self._where}.{key} must be a string, got {_kind(value)}")
        if not value or len(value) > max_len:
            raise ValueError(f"{self._where}.{key} must be 1..{max_len} characters")
        return value

    def integer(self, key: str, required: bool = True) -> int | None:
        value = self._get(key, required)
        if value is None:
            return None
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{self._where}.{key} must be an integer, got {_kind(value)}")
        return value

    def number(self, key: str, required: bool = True) -> float | None:
        value = self._get(key, required)
        if value is None:
            return None
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"{self._where}.{key} must be a number, got {_kind(value)}")
        if not math.isfinite(value):
            raise ValueError(f"{self._where}.{key} must be finite, got {value}")
        return float(value)

    def obj(self, key: str, required: bool = True) -> Mapping[str, Any] | None:
        value = self._get(key, required)
        if value is None:
            return None
        if not isinstance(value, dict):
            raise ValueError(f"{self._where}.{key} must be an object, got {_kind(value)}")
        return value

    def array(self, key: str, required: bool = True) -> list[Any] | None:
        value = self._get(key, required)
        if value is None:
            return None
        if not isinstance(value, list):
            raise ValueError(f"{self._where}.{key} must be an array, got {_kind(value)}")
        return value

    def done(self) -> None:
        extra = sorted(set(self._raw) - self._seen)
        if extra:
            raise ValueError(f"{self._where}: unknown field(s) {', '.join(map(repr, extra))}")


_Args = CommandArgs
"""The reader's former private name, kept for parsers written against it."""


def _kind(value: object) -> str:
    if value is None:
        return "null"
    return {bool: "boolean", int: "integer", float: "number", str: "string", list: "array",
            dict: "object"}.get(type(value), type(value).__name__)


def _required(value: Any) -> Any:
    if value is None:  # unreachable for required reads; keeps mypy's narrowing honest
        raise ValueError("missing value")
    return value


# ---------------------------------------------------------------------- the commands
def _parse_start_behaviour(args: CommandArgs) -> StartBehaviour:
    name = _required(args.string("behaviour"))
    params = args.obj("params", required=False)
    raw_gains = args.obj("gains", required=False) or {}
    raw_steps = args.array("steps", required=False) or []
    start_s = args.number("start_s", required=False)
    args.done()
    if params and raw_gains:
        raise ValueError("args: give gains, or params (its earlier name), not both")
    gains = CommandArgs(raw_gains, "args.gains")
    checked = {str(key): _required(gains.number(str(key))) for key in raw_gains}
    if len(raw_steps) > MAX_BEHAVIOUR_STEPS:
        raise ValueError(f"args.steps: at most {MAX_BEHAVIOUR_STEPS} steps, "
                         f"got {len(raw_steps)}")
    steps = []
    for where, item in _object_items(raw_steps, "args.steps"):
        hold = _required(item.number("hold_s"))
        roll = item.number("roll_deg", required=False)
        pitch = item.number("pitch_deg", required=False)
        item.done()
        try:
            steps.append(BehaviourStep(hold, roll or 0.0, pitch or 0.0))
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from None
    return StartBehaviour(name, dict(params or {}), checked, tuple(steps), start_s)


def _object_items(raw_items: list[Any], where: str) -> Iterator[tuple[str, CommandArgs]]:
    """Each element of a JSON array of objects, with its path for error messages."""
    for index, raw in enumerate(raw_items):
        here = f"{where}[{index}]"
        if not isinstance(raw, dict):
            raise ValueError(f"{here} must be an object, got {_kind(raw)}")
        yield here, CommandArgs(raw, here)


def _parse_stop_behaviour(args: CommandArgs) -> StopBehaviour:
    mode = args.string("fallback_mode", required=False, max_len=16)
    args.done()
    return StopBehaviour(mode.upper() if mode is not None else None)


def _parse_track_target(args: CommandArgs) -> TrackTarget:
    target = args.integer("target_id", required=False)
    lat = args.number("latitude_deg", required=False)
    lon = args.number("longitude_deg", required=False)
    args.done()
    return TrackTarget(target, lat, lon)


def _parse_upload_mission(args: CommandArgs) -> UploadMission:
    raw_items = _required(args.array("waypoints"))
    args.done()
    if not 1 <= len(raw_items) <= MAX_MISSION_ITEMS:
        raise ValueError(f"a mission needs 1..{MAX_MISSION_ITEMS} waypoints, "
                         f"got {len(raw_items)}")
    waypoints = []
    for where, item in _object_items(raw_items, "args.waypoints"):
        lat = _required(item.number("latitude_deg"))
        lon = _required(item.number("longitude_deg"))
        alt = _required(item.number("relative_altitude_m"))
        item.done()
        try:
            waypoints.append(MissionWaypoint(lat, lon, alt))
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from None
    return UploadMission(tuple(waypoints))


@dataclass(frozen=True)
class CommandSpec:
    """One command: its name, the parser of its ``args`` and what it does (for docs/help)."""

    name: str
    parse_args: Callable[[CommandArgs], Any]
    summary: str

    def __post_init__(self) -> None:
        if not _NAME_PATTERN.match(self.name):
            raise ValueError(f"command name {self.name!r} must be lower_snake_case")


class CommandRegistry:
    """The commands an operator may send; open for more (`register`)."""

    def __init__(self) -> None:
        self._specs: dict[str, CommandSpec] = {}

    def register(self, spec: CommandSpec) -> None:
        if spec.name in self._specs:
            raise ValueError(f"command {spec.name!r} is already registered")
        self._specs[spec.name] = spec

    def get(self, name: str) -> CommandSpec | None:
        return self._specs.get(name)

    def names(self) -> tuple[str, ...]:
        return tuple(sorted(self._specs))

    def __contains__(self, name: object) -> bool:
        return name in self._specs

    def __iter__(self) -> Iterator[CommandSpec]:
        return iter(self._specs[name] for name in self.names())


BUILTIN_COMMANDS = (
    CommandSpec("start_behaviour", _parse_start_behaviour,
                "start a guidance behaviour by name, with its gains and steps"),
    CommandSpec("stop_behaviour", _parse_stop_behaviour,
                "stop the active behaviour, optionally into fallback_mode"),
    CommandSpec("track_target", _parse_track_target,
                "track an estimator's target_id or a ground position"),
    CommandSpec("upload_mission", _parse_upload_mission,
                "replace the mission by a list of waypoints"),
)
"""The behaviour and mission commands (issue 7); gcs.operator_commands adds the task
allocation's to make the daemon's registry."""


# ---------------------------------------------------------------------- parse / reply
@dataclass(frozen=True)
class OperatorCommand:
    """A validated command for vehicle `system_id`; `args` is the command's dataclass."""

    system_id: int
    name: str
    args: Any
    request_id: str | None = None


def parse_command(payload: bytes, system_id: int, registry: CommandRegistry,
                  max_bytes: int = MAX_COMMAND_BYTES) -> OperatorCommand:
    """The `OperatorCommand` in `payload` for vehicle `system_id`.

    CommandRejected (with the reason, and the request id and command name once known) for a
    payload too large, not UTF-8, not JSON, not an object, with unknown top-level keys, an
    unknown command, or arguments of the wrong type or out of range.
    """
    if not 1 <= system_id <= 255:
        raise CommandRejected(f"system id must be 1..255, got {system_id}")
    if len(payload) > max_bytes:
        raise CommandRejected(f"payload of {len(payload)} bytes exceeds the limit of "
                              f"{max_bytes} bytes")
    try:
        text = payload.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise CommandRejected(f"payload is not UTF-8: {exc.reason} at byte {exc.start}") \
            from None
    try:
        document = json.loads(text, parse_constant=_refuse_constant)
    except (json.JSONDecodeError, ValueError, RecursionError) as exc:
        raise CommandRejected(f"payload is not valid JSON: {exc}") from None
    if not isinstance(document, dict):
        raise CommandRejected(f"payload must be a JSON object, got {_kind(document)}")
    request_id = document.get("id")
    if request_id is not None and (not isinstance(request_id, str)
                                   or not _ID_PATTERN.match(request_id)):
        raise CommandRejected("id must be a string of 1..64 characters from "
                              "[A-Za-z0-9_.:-]")
    name = document.get("command")
    if not isinstance(name, str):
        raise CommandRejected(f"field 'command' must be a string, got {_kind(name)}",
                              request_id)
    extra = sorted(set(document) - _TOP_LEVEL_KEYS)
    if extra:
        raise CommandRejected(f"unknown top-level field(s) {', '.join(map(repr, extra))}; "
                              f"allowed: id, command, args", request_id, name)
    spec = registry.get(name)
    if spec is None:
        raise CommandRejected(f"unknown command {name[:64]!r}; known: "
                              f"{', '.join(registry.names())}", request_id)
    raw_args = document.get("args", {})
    if raw_args is None:
        raw_args = {}
    if not isinstance(raw_args, dict):
        raise CommandRejected(f"field 'args' must be an object, got {_kind(raw_args)}",
                              request_id, name)
    try:
        args = spec.parse_args(CommandArgs(raw_args, "args"))
    except ValueError as exc:
        raise CommandRejected(str(exc), request_id, name) from None
    return OperatorCommand(system_id, name, args, request_id)


def _refuse_constant(name: str) -> float:
    raise ValueError(f"{name} is not allowed in a command")


@dataclass(frozen=True)
class CommandReply:
    """The answer to one command: accepted (with a result object) or refused (with why)."""

    system_id: int | None
    request_id: str | None
    command: str | None
    accepted: bool
    reason: str = ""
    result: Mapping[str, Any] | None = None

    def __post_init__(self) -> None:
        if not self.accepted and not self.reason:
            raise ValueError("a refused command's reply needs a reason")


def reply_payload(reply: CommandReply, time_unix_s: float) -> bytes:
    """The JSON bytes published on the reply topic."""
    body: dict[str, Any] = {
        "id": reply.request_id,
        "command": reply.command,
        "system_id": reply.system_id,
        "accepted": reply.accepted,
        "time_unix_s": round(time_unix_s, 3),
    }
    if reply.accepted:
        body["result"] = dict(reply.result or {})
    else:
        body["reason"] = reply.reason
    return json.dumps(body, separators=(",", ":"), allow_nan=False,
                      default=str).encode("utf-8")
