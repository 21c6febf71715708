"""Waypoint switching by ArduPlane's finish line and turn distance, pass-by and acceptance
radius items, DO_JUMP, loiter items and mission ends."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sitl.mission import (
    DoJump,
    Mission,
    NavLoiterTime,
    NavLoiterTurns,
    NavLoiterUnlimited,
    NavWaypoint,
)
from sitl.path_follower import LinePath, OrbitPath
from sitl.path_manager import PathManager, Point3, turn_distance_m

ORIGIN = Point3(0.0, 0.0, 100.0)
SQUARE = (NavWaypoint(100.0, 0.0, 100.0), NavWaypoint(100.0, 100.0, 100.0),
          NavWaypoint(0.0, 100.0, 100.0), NavWaypoint(0.0, 0.0, 100.0))


def _update(manager: PathManager, n: float, e: float, wp_radius: float = 1.0,
            dt: float = 0.1) -> tuple[int, ...]:
    return manager.update(Point3(n, e, 100.0), dt, wp_radius, 50.0).reached


def test_first_leg_starts_at_the_aircraft_and_points_at_the_waypoint() -> None:
    manager = PathManager(Mission(SQUARE), Point3(-20.0, 5.0, 90.0))
    out = manager.update(Point3(-20.0, 5.0, 90.0), 0.1, 1.0, 50.0)
    assert isinstance(out.path, LinePath)
    assert (out.path.origin_north_m, out.path.origin_east_m) == (-20.0, 5.0)
    assert (out.path.end_north_m, out.path.end_east_m) == (100.0, 0.0)
    assert out.reached == ()


@settings(max_examples=100, deadline=None)
@given(along=st.floats(-50.0, 50.0), across=st.floats(-80.0, 80.0))
def test_switching_happens_exactly_on_the_finish_line(along: float, across: float) -> None:
    # Corner at (100, 0), leg from the origin due north: ArduPlane's finish line is the line
    # through the waypoint perpendicular to the leg (past_interval_finish_line).
    manager = PathManager(Mission(SQUARE), ORIGIN)
    n, e = 100.0 + along, across
    if math.hypot(n - 100.0, e) <= 1.0:
        return
    reached = _update(manager, n, e)
    assert (reached[:1] == (0,)) == (n >= 100.0)


@pytest.mark.parametrize("turn_deg, groundspeed, expected", [
    (0.0, 20.0, 0.0), (45.0, None, 45.0), (90.0, None, 90.0), (150.0, None, 90.0),
    (90.0, 10.0, 0.75 * 17.0 * 10.0 / math.pi), (45.0, 10.0, 0.5 * 0.75 * 17.0 * 10.0 / math.pi),
])
def test_turn_distance_is_arduplanes(turn_deg: float, groundspeed: float | None,
                                     expected: float) -> None:
    assert turn_distance_m(90.0, math.radians(turn_deg), groundspeed) == pytest.approx(expected)
    assert turn_distance_m(90.0, -math.radians(turn_deg), groundspeed) == pytest.approx(expected)


def test_a_corner_is_reached_at_the_turn_distance_before_it() -> None:
    # 90 deg corner, WP_RADIUS 90 m, groundspeed 20 m/s: L1 = 81.2 m bounds the distance.
    manager = PathManager(Mission(SQUARE), ORIGIN)
    l1 = 0.75 * 17.0 * 20.0 / math.pi
    assert manager.update(Point3(100.0 - l1 - 1.0, 0.0, 100.0), 0.1, 90.0, 50.0, 20.0
                          ).reached == ()
    assert manager.update(Point3(100.0 - l1 + 1.0, 0.0, 100.0), 0.1, 90.0, 50.0, 20.0
                          ).reached == (0,)


def test_a_straight_through_waypoint_waits_for_its_finish_line() -> None:
    line = (NavWaypoint(100.0, 0.0, 100.0), NavWaypoint(200.0, 0.0, 100.0))
    manager = PathManager(Mission(line, "loiter"), ORIGIN)
    assert manager.update(Point3(99.0, 0.0, 100.0), 0.1, 90.0, 50.0, 20.0).reached == ()
    assert manager.update(Point3(100.5, 0.0, 100.0), 0.1, 90.0, 50.0, 20.0).reached == (0,)


def test_a_pass_by_item_is_flown_through_and_past_before_the_turn() -> None:
    corner = NavWaypoint(100.0, 0.0, 100.0, pass_by_m=20.0)
    manager = PathManager(Mission((corner, NavWaypoint(100.0, 100.0, 100.0)), "loiter"), ORIGIN)
    for n in (50.0, 99.0, 101.0, 119.0):
        assert manager.update(Point3(n, 0.0, 100.0), 0.1, 90.0, 50.0, 20.0).reached == ()
    assert manager.update(Point3(120.5, 0.0, 100.0), 0.1, 90.0, 50.0, 20.0).reached == (0,)


def test_an_acceptance_radius_replaces_the_turn_distance() -> None:
    corner = NavWaypoint(100.0, 0.0, 100.0, acceptance_radius_m=5.0)
    manager = PathManager(Mission((corner, NavWaypoint(100.0, 100.0, 100.0)), "loiter"), ORIGIN)
    assert manager.update(Point3(94.0, 0.0, 100.0), 0.1, 90.0, 50.0, 20.0).reached == ()
    assert manager.update(Point3(96.0, 0.0, 100.0), 0.1, 90.0, 50.0, 20.0).reached == (0,)


def test_within_the_turn_distance_counts_as_reached_before_the_finish_line() -> None:
    manager = PathManager(Mission(SQUARE), ORIGIN)
    assert _update(manager, 88.0, -1.0, wp_radius=10.0) == ()
    assert _update(manager, 92.0, -1.0, wp_radius=10.0) == (0,)
    assert manager.current_index == 1
    assert manager.current_index == 1
    # The next leg runs from the waypoint just reached, not from the aircraft.
    path = manager.update(Point3(92.0, -1.0, 100.0), 0.1, 10.0, 50.0).path
    assert isinstance(path, LinePath)
    assert (path.origin_north_m, path.origin_east_m) == (100.0, 0.0)


def _walk(mission: Mission, count: int) -> list[int]:
    """The first `count` items reached when the aircraft goes far away and then onto the
    current waypoint, again and again (or until the mission finishes)."""
    manager = PathManager(mission, ORIGIN)
    seen: list[int] = []
    while len(seen) < count and not manager.finished:
        seen.extend(_update(manager, -5000.0, -5000.0))
        if manager.finished:
            break
        item = mission.items[manager.current_index]
        assert not isinstance(item, DoJump)
        seen.extend(_update(manager, item.north_m, item.east_m))
    return seen[:count]


def _brute_force_order(items: tuple[NavWaypoint | DoJump, ...], end: str, count: int
                       ) -> list[int]:
    """The reference interpretation of DO_JUMP, written independently of PathManager."""
    left = {i: it.repeat for i, it in enumerate(items) if isinstance(it, DoJump)}
    order: list[int] = []
    i = 0
    while len(order) < count:
        if i >= len(items):
            if end != "loop":
                break
            i = 0
        it = items[i]
        if isinstance(it, DoJump):
            if left[i] == -1 or left[i] > 0:
                if left[i] > 0:
                    left[i] -= 1
                i = it.target_index
            else:
                i += 1
            continue
        order.append(i)
        i += 1
    return order


@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_do_jump_sequence_matches_a_brute_force_walk(data: st.DataObject) -> None:
    n_items = data.draw(st.integers(2, 6))
    items: list[NavWaypoint | DoJump] = []
    for i in range(n_items):
        if i > 0 and data.draw(st.booleans()):
            target = data.draw(st.integers(0, i - 1))
            items.append(DoJump(target, data.draw(st.integers(0, 3))))
        else:
            items.append(NavWaypoint(100.0 * (i + 1), 37.0 * i, 100.0))
    end = data.draw(st.sampled_from(["loop", "loiter", "rtl"]))
    mission = Mission(tuple(items), end)  # type: ignore[arg-type]
    assert _walk(mission, 40) == _brute_force_order(tuple(items), end, 40)


def test_a_repeated_waypoint_is_not_reached_again_in_place() -> None:
    here = NavWaypoint(100.0, 0.0, 100.0)
    manager = PathManager(Mission((here, here)), ORIGIN)
    assert _update(manager, 100.0, 0.0, wp_radius=10.0) == (0,)
    for _ in range(20):
        assert _update(manager, 100.0, 1.0, wp_radius=10.0) == ()
    assert _update(manager, 130.0, 0.0, wp_radius=10.0) == ()
    assert _update(manager, 105.0, 0.0, wp_radius=10.0) == (1,)


def test_mission_end_loop_restarts_and_loiter_circles_the_last_item() -> None:
    looping = PathManager(Mission(SQUARE[:2], "loop"), ORIGIN)
    _update(looping, 100.0, 0.0)
    _update(looping, 100.0, 100.0)
    assert looping.current_index == 0 and not looping.finished
    ending = PathManager(Mission(SQUARE[:2], "loiter"), ORIGIN)
    _update(ending, 100.0, 0.0)
    out = ending.update(Point3(100.0, 100.0, 100.0), 0.1, 1.0, -70.0)
    assert out.finished and ending.finished
    assert isinstance(out.path, OrbitPath)
    assert (out.path.centre_north_m, out.path.centre_east_m) == (100.0, 100.0)
    assert (out.path.radius_m, out.path.direction) == (70.0, -1)


def _circle(manager: PathManager, radius: float, direction: int, degrees: float,
            dt: float = 0.1) -> int:
    """Move along a circle around (0, 0) by `degrees`; return the steps until the item ended."""
    for k in range(int(degrees)):
        a = direction * math.radians(k)
        if manager.update(Point3(radius * math.cos(a), radius * math.sin(a), 100.0), dt, 5.0,
                          50.0).reached:
            return k
    return -1


@pytest.mark.parametrize("direction", [1, -1])
def test_loiter_turns_ends_after_the_swept_angle(direction: int) -> None:
    item = NavLoiterTurns(0.0, 0.0, 100.0, 1.5, radius_m=direction * 60.0)
    manager = PathManager(Mission((item, NavWaypoint(500.0, 0.0, 100.0))), ORIGIN)
    # 1.5 turns = 540 deg; the first sample only sets the bearing reference.
    assert _circle(manager, 60.0, direction, 720) == 541
    assert manager.current_index == 1


def test_loiter_against_its_direction_does_not_count_turns() -> None:
    item = NavLoiterTurns(0.0, 0.0, 100.0, 1.0, radius_m=60.0)
    manager = PathManager(Mission((item,)), ORIGIN)
    assert _circle(manager, 60.0, -1, 720) == -1


def test_loiter_time_counts_time_on_the_circle_only() -> None:
    item = NavLoiterTime(0.0, 0.0, 100.0, 2.0, radius_m=60.0)
    manager = PathManager(Mission((item, NavWaypoint(500.0, 0.0, 100.0))), ORIGIN)
    for _ in range(50):  # far from the circle: no time counted
        assert manager.update(Point3(400.0, 0.0, 100.0), 0.1, 5.0, 50.0).reached == ()
    reached_at = [k for k in range(40)
                  if manager.update(Point3(60.0, 0.0, 100.0), 0.1, 5.0, 50.0).reached]
    assert reached_at[0] == 19  # 20 steps of 0.1 s


def test_loiter_unlimited_never_ends_and_uses_wp_loiter_rad_by_default() -> None:
    manager = PathManager(Mission((NavLoiterUnlimited(10.0, 20.0, 80.0),)), ORIGIN)
    for _ in range(100):
        out = manager.update(Point3(60.0, 20.0, 80.0), 1.0, 5.0, 45.0)
        assert out.reached == ()
    assert isinstance(out.path, OrbitPath) and out.path.radius_m == 45.0


def test_set_current_checks_the_index_and_resolves_jumps() -> None:
    mission = Mission((*SQUARE, DoJump(1, 2)), "loiter")
    manager = PathManager(mission, ORIGIN)
    manager.set_current(2, ORIGIN)
    assert manager.current_index == 2
    manager.set_current(4, ORIGIN)
    assert manager.current_index == 1
    with pytest.raises(ValueError, match="item 9 does not exist"):
        manager.set_current(9, ORIGIN)


def test_bad_missions_are_refused() -> None:
    with pytest.raises(ValueError, match="at least one navigation item"):
        Mission(())
    with pytest.raises(ValueError, match="at least one navigation item"):
        Mission((DoJump(0, 1),))
    with pytest.raises(ValueError, match="DO_JUMP to 7"):
        Mission((SQUARE[0], DoJump(7, 1)))
    with pytest.raises(ValueError, match="itself"):
        Mission((SQUARE[0], DoJump(1, 1)))
    with pytest.raises(ValueError, match="turns"):
        NavLoiterTurns(0.0, 0.0, 10.0, 0.0)
    with pytest.raises(ValueError, match="finite"):
        NavWaypoint(math.nan, 0.0, 10.0)
