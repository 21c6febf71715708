"""The TOML-to-dataclass loader both ends read their files with."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import pytest

from wireformat.dataclass_loader import LoadError, between, load_dataclass


@dataclass(frozen=True)
class _Inner:
    rate_hz: float = field(default=10.0, metadata=between(1.0, 50.0))


@dataclass(frozen=True)
class _Outer:
    name: str
    mode: Literal["a", "b"] = "a"
    inner: _Inner = field(default_factory=_Inner)
    gains: dict[str, float] = field(default_factory=dict)
    limit: int | None = None


def test_a_table_becomes_its_dataclass_with_defaults_for_missing_keys() -> None:
    got = load_dataclass(_Outer, {"name": "x", "inner": {"rate_hz": 20}, "gains": {"k": 1}})
    assert got == _Outer("x", "a", _Inner(20.0), {"k": 1.0}, None)
    assert isinstance(got.inner.rate_hz, float)


@pytest.mark.parametrize(("table", "message"), [
    ({"name": "x", "speed": 1}, "speed: unknown key"),
    ({}, "name: missing required key"),
    ({"name": 3}, "name: expected a string"),
    ({"name": "x", "mode": "c"}, "mode: expected one of 'a', 'b'"),
    ({"name": "x", "inner": {"rate_hz": 60.0}}, "inner.rate_hz: must be <= 50"),
    ({"name": "x", "inner": {"rate_hz": math.nan}}, "inner.rate_hz: expected a finite number"),
    ({"name": "x", "gains": {"k": True}}, "gains.k: expected a number"),
    ({"name": "x", "limit": 1.5}, "limit: expected an integer"),
])
def test_a_bad_table_is_refused_naming_the_key_path(table: dict[str, object],
                                                    message: str) -> None:
    with pytest.raises(LoadError, match=message.replace("(", r"\(")):
        load_dataclass(_Outer, table)


def test_a_table_that_is_not_a_table_is_refused() -> None:
    with pytest.raises(LoadError, match="expected a table"):
        load_dataclass(_Outer, ["name"])
