"""The time an avoidance's detours cost a mission (flighttest.detour_time)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flighttest.detour_time import detour_time_s

FAR_NORTH = [(100_000.0, 0.0)]
"""A waypoint so far north that its bearing stays 0 within a few 1e-4 rad."""


def _track(legs: list[tuple[float, float]], speed_mps: float = 20.0, dt_s: float = 0.02
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Time, north and east of a flight of straight legs (course_rad, duration_s)."""
    t, n, e = [0.0], [0.0], [0.0]
    for course, duration in legs:
        for _ in range(round(duration / dt_s)):
            t.append(t[-1] + dt_s)
            n.append(n[-1] + speed_mps * dt_s * math.cos(course))
            e.append(e[-1] + speed_mps * dt_s * math.sin(course))
    return np.array(t), np.array(n), np.array(e)


def test_a_flight_straight_at_its_waypoint_loses_nothing_under_command() -> None:
    t, n, e = _track([(0.0, 30.0)])
    events = [{"start_s": 5.0, "end_s": 15.0}]
    assert detour_time_s(t, n, e, [], FAR_NORTH, events, 60.0) == pytest.approx(0.0, abs=1e-9)


def test_a_swerve_out_and_back_loses_two_t_times_one_minus_cos_delta() -> None:
    delta, out_s = math.radians(30.0), 10.0
    t, n, e = _track([(delta, out_s), (-delta, out_s), (0.0, 20.0)])
    # Commanded on the way out only: the way back is the return, counted until it settles.
    events = [{"start_s": 0.0, "end_s": out_s}]
    lost = detour_time_s(t, n, e, [], FAR_NORTH, events, 60.0)
    assert lost == pytest.approx(2 * out_s * (1 - math.cos(delta)), rel=2e-3)
    # Nothing outside the events is excused: with none, the same track costs nothing.
    assert detour_time_s(t, n, e, [], FAR_NORTH, [], 60.0) == 0.0


def test_each_event_is_excused_at_most_its_cap() -> None:
    # Two orbits under command: 1 - cos averages 1 over a whole circle, so they would excuse
    # their whole time.
    dt_s, speed, radius = 0.02, 20.0, 50.0
    orbits_s = 2 * 2 * math.pi * radius / speed
    t = np.arange(0.0, orbits_s + dt_s / 2, dt_s)
    theta = speed / radius * t
    n, e = radius * np.sin(theta), radius * (1 - np.cos(theta))
    events = [{"start_s": 0.0, "end_s": orbits_s}]
    assert detour_time_s(t, n, e, [], FAR_NORTH, events, 1e9) == pytest.approx(orbits_s,
                                                                               rel=0.01)
    assert detour_time_s(t, n, e, [], FAR_NORTH, events, 15.0) == 15.0


def test_a_return_ends_where_the_next_event_begins_and_is_not_counted_twice() -> None:
    delta = math.radians(40.0)
    t, n, e = _track([(delta, 10.0), (-delta, 10.0), (0.0, 10.0)])
    one = detour_time_s(t, n, e, [], FAR_NORTH, [{"start_s": 0.0, "end_s": 10.0}], 60.0)
    split = detour_time_s(t, n, e, [], FAR_NORTH, [{"start_s": 0.0, "end_s": 5.0},
                                                   {"start_s": 10.0, "end_s": 12.0}], 60.0)
    assert split == pytest.approx(one, rel=1e-3)


def test_the_target_changes_at_each_pass() -> None:
    # North to a waypoint at 200 m, then east to the next: flown exactly, nothing is lost
    # but the one step at the pass, though the second leg is 90 deg off the first bearing.
    t, n, e = _track([(0.0, 10.0), (math.pi / 2, 10.0)])
    waypoints = [(200.0, 0.0), (200.0, 1000.0)]
    events = [{"start_s": 8.0, "end_s": 15.0}]
    assert detour_time_s(t, n, e, [10.0], waypoints, events, 60.0) <= 0.02 + 1e-9
    # With the pass not counted, the east leg looks like a 90 deg detour from the first one.
    assert detour_time_s(t, n, e, [], waypoints, events, 60.0) > 4.0
