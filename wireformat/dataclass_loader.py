"""TOML tables onto frozen dataclasses: the loader of the scenario file and of the daemon's
config, so the SITL and the ground station read their files the same way.

`load_dataclass` maps a TOML table onto a dataclass from its type hints: float, int, bool,
str, Literal[...], nested dataclasses, list[dataclass], dict[str, float], and X | None, with
the dataclass defaults for missing keys. It refuses unknown keys, missing required keys and
wrong types with a `LoadError` naming the key path (``aircraft.airspeed_mps: expected a
number, got 'fast'``), refuses NaN and infinities everywhere, and checks ranges declared in a
field's metadata (``field(metadata=between(0, None))``). A dataclass's own `__post_init__`
checks relations between its fields; a ValueError it raises is reported with its path.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Mapping
from typing import Any, Literal, TypeVar, Union

T = TypeVar("T")


class LoadError(ValueError):
    """A TOML table that does not fit its dataclass; the message names the key path."""


def between(low: float | None, high: float | None, *, open_low: bool = False,
            open_high: bool = False) -> dict[str, Any]:
    """Field metadata declaring a range: [low, high], an end None = unbounded."""
    return {"range": (low, high, open_low, open_high)}


def _describe(value: object) -> str:
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list):
        return "an array"
    return repr(value)


def _check_range(path: str, value: float, meta: Mapping[str, Any]) -> None:
    if "range" not in meta:
        return
    low, high, open_low, open_high = meta["range"]
    if low is not None and (value < low or (open_low and value == low)):
        raise LoadError(f"{path}: must be {'>' if open_low else '>='} {low:g}, got {value:g}")
    if high is not None and (value > high or (open_high and value == high)):
        raise LoadError(f"{path}: must be {'<' if open_high else '<='} {high:g}, "
                            f"got {value:g}")


def _convert(path: str, hint: Any, value: Any, meta: Mapping[str, Any]) -> Any:
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (Union, types.UnionType):
        options = [a for a in args if a is not type(None)]
        if value is None and len(options) < len(args):
            return None
        if len(options) == 1:
            return _convert(path, options[0], value, meta)
        raise TypeError(f"{path}: unions other than X | None are not supported by the loader")
    if origin is Literal:
        if value not in args:
            choices = ", ".join(repr(a) for a in args)
            raise LoadError(f"{path}: expected one of {choices}, got {_describe(value)}")
        return value
    if origin is list:
        if not isinstance(value, list):
            raise LoadError(f"{path}: expected an array, got {_describe(value)}")
        return [_convert(f"{path}[{i}]", args[0], item, {}) for i, item in enumerate(value)]
    if origin is dict:
        if not isinstance(value, dict):
            raise LoadError(f"{path}: expected a table, got {_describe(value)}")
        return {str(k): _convert(f"{path}.{k}", args[1], v, meta) for k, v in value.items()}
    if hint is bool:
        if not isinstance(value, bool):
            raise LoadError(f"{path}: expected true or false, got {_describe(value)}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise LoadError(f"{path}: expected an integer, got {_describe(value)}")
        _check_range(path, value, meta)
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise LoadError(f"{path}: expected a number, got {_describe(value)}")
        number = float(value)
        if not math.isfinite(number):
            raise LoadError(f"{path}: expected a finite number, got {number}")
        _check_range(path, number, meta)
        return number
    if hint is str:
        if not isinstance(value, str):
            raise LoadError(f"{path}: expected a string, got {_describe(value)}")
        return value
    if dataclasses.is_dataclass(hint) and isinstance(hint, type):
        return load_dataclass(hint, value, path)
    raise TypeError(f"{path}: the loader does not handle type {hint!r}")


def load_dataclass(cls: type[T], data: Any, path: str = "") -> T:
    """Build dataclass `cls` from a TOML table `data`; LoadError naming the key path."""
    where = path or "scenario"
    if not isinstance(data, dict):
        raise LoadError(f"{where}: expected a table, got {_describe(data)}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - set(fields))
    if unknown:
        prefix = f"{path}." if path else ""
        known = ", ".join(sorted(fields))
        raise LoadError(f"{prefix}{unknown[0]}: unknown key (known keys: {known})")
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        key_path = f"{path}.{name}" if path else name
        if name not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise LoadError(f"{key_path}: missing required key")
            continue
        kwargs[name] = _convert(key_path, hints[name], data[name], f.metadata)
    try:
        return cls(**kwargs)
    except LoadError:
        raise
    except ValueError as exc:
        # A scenario-level message already starts with its key path.
        raise LoadError(f"{path}: {exc}" if path else str(exc)) from None
