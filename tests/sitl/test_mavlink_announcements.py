"""The short names of mission commands in the "Mission: <seq> <type>" announcements."""

from __future__ import annotations

from dataclasses import dataclass
from typing import get_args

import pytest

from sitl.mavlink_announcements import ITEM_TYPE_NAMES, item_type_name
from sitl.mission import (
    DoJump,
    MissionItem,
    NavLand,
    NavLoiterTime,
    NavLoiterTurns,
    NavLoiterUnlimited,
    NavWaypoint,
)
from sitl.takeoff_landing import NavTakeoff


def _item_classes() -> set[type]:
    """Every class a mission item may be: the members of MissionItem and their subclasses in
    the SITL (not those a test makes up)."""
    out: set[type] = set()
    todo = list(get_args(MissionItem))
    while todo:
        cls = todo.pop()
        if cls.__module__.startswith("sitl."):
            out.add(cls)
        todo.extend(cls.__subclasses__())
    return out


def test_every_mission_item_class_has_a_short_name() -> None:
    classes = _item_classes()
    assert {NavWaypoint, NavLand, NavTakeoff, DoJump} <= classes
    assert classes - set(ITEM_TYPE_NAMES) == set()


@pytest.mark.parametrize(("item", "name"), [
    (NavTakeoff(0.0, 0.0, 50.0), "Takeoff"),
    (NavLand(100.0, 0.0, 0.0), "Land"),
    (NavWaypoint(100.0, 0.0, 50.0), "WP"),
    (NavLoiterTurns(100.0, 0.0, 50.0, turns=2.0), "LoitTurns"),
    (NavLoiterTime(100.0, 0.0, 50.0, time_s=30.0), "LoitTime"),
    (NavLoiterUnlimited(100.0, 0.0, 50.0), "LoitUnlim"),
    (DoJump(target_index=1, repeat=2), "Jump"),
])
def test_each_item_is_named_as_ap_mission_names_its_command(item: MissionItem,
                                                             name: str) -> None:
    assert item_type_name(item) == name


def test_a_subclass_takes_its_nearest_named_class_and_a_stranger_its_class_name() -> None:
    @dataclass(frozen=True)
    class SlowWaypoint(NavWaypoint):
        pass

    @dataclass(frozen=True)
    class Stranger:
        pass

    assert item_type_name(SlowWaypoint(1.0, 2.0, 3.0)) == "WP"
    assert item_type_name(Stranger()) == "Stranger"  # type: ignore[arg-type]
