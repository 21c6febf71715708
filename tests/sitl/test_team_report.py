"""Team-flight figures (sitl.team_report) against closed forms and brute force."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sitl.team_report import (
    Track,
    arrival_gaps_s,
    closest_approach,
    path_length_m,
    target_visits,
    team_figures,
)

DT = 0.02


def _line(name: str, start: tuple[float, float], velocity: tuple[float, float],
          duration_s: float = 20.0, down_m: float = -80.0) -> Track:
    t = np.arange(0.0, duration_s + DT / 2, DT)
    return Track(name, t, start[0] + velocity[0] * t, start[1] + velocity[1] * t,
                 np.full_like(t, down_m))


def test_closest_approach_of_two_crossing_lines_matches_closed_form() -> None:
    # a(t) = (-100 + 10 t, 0), b(t) = (0, -50 + 10 t): |a - b|^2 is smallest at
    # t* = 7.5 s, where a = (-25, 0), b = (0, 25): 25 sqrt(2) m.
    a = _line("a", (-100.0, 0.0), (10.0, 0.0))
    b = _line("b", (0.0, -50.0), (0.0, 10.0))
    c = _line("c", (5000.0, 0.0), (0.0, 0.0))
    best = closest_approach([a, b, c])
    assert best.distance_m == pytest.approx(25.0 * math.sqrt(2.0), abs=1e-9)
    assert best.time_s == pytest.approx(7.5)
    assert best.pair == ("a", "b")


def test_closest_approach_counts_altitude_and_needs_two_tracks() -> None:
    a = _line("a", (0.0, 0.0), (10.0, 0.0), down_m=-80.0)
    b = _line("b", (0.0, 0.0), (10.0, 0.0), down_m=-110.0)
    assert closest_approach([a, b]).distance_m == pytest.approx(30.0)
    assert math.isinf(closest_approach([a]).distance_m)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(2, 4))
def test_closest_approach_equals_brute_force_over_equal_time_samples(seed: int,
                                                                     n: int) -> None:
    rng = np.random.default_rng(seed)
    t = np.arange(40, dtype=np.float64) * DT
    tracks = [Track(f"v{k}", t, *np.cumsum(rng.normal(0, 5, (3, 40)), axis=1)) for k in range(n)]
    brute = min(
        float(np.min(np.linalg.norm(
            np.stack([a.north_m - b.north_m, a.east_m - b.east_m, a.down_m - b.down_m]),
            axis=0)))
        for a, b in itertools.combinations(tracks, 2))
    assert closest_approach(tracks).distance_m == pytest.approx(brute, rel=1e-12)


def test_path_length_of_a_sampled_circle_approaches_its_circumference() -> None:
    radius, n = 40.0, 2000
    phase = np.linspace(0.0, 2.0 * math.pi, n + 1)
    times = np.arange(n + 1, dtype=np.float64) * DT
    track = Track("o", times, radius * np.cos(phase), radius * np.sin(phase), np.zeros(n + 1))
    length = path_length_m(track)
    # Chords of a circle: 2 n R sin(pi / n), below the circumference by O(1/n^2).
    assert length == pytest.approx(2.0 * n * radius * math.sin(math.pi / n), rel=1e-12)
    assert length < 2.0 * math.pi * radius
    half = path_length_m(track, 0.0, n / 2 * DT)
    assert half == pytest.approx(length / 2.0, rel=1e-9)


def test_first_visits_and_arrival_gaps() -> None:
    a = _line("a", (0.0, 0.0), (10.0, 0.0))          # along north
    b = _line("b", (0.0, 100.0), (0.0, -10.0))       # towards west along north = 0
    targets = {"north": (150.0, 0.0), "west": (0.0, -100.0), "far": (900.0, 900.0)}
    visits = target_visits([a, b], targets, radius_m=5.0)
    assert [v.target_id for v in visits] == ["north", "west"]
    assert visits[0].vehicle == "a" and visits[0].time_s == pytest.approx(14.5, abs=DT)
    assert visits[1].vehicle == "b" and visits[1].time_s == pytest.approx(19.5, abs=DT)
    assert all(v.distance_m <= 5.0 for v in visits)
    assert arrival_gaps_s(visits) == pytest.approx([5.0], abs=2 * DT)
    figures = team_figures([a, b], targets, 5.0)
    assert figures["targets_visited"] == 2 and figures["targets_total"] == 3
    assert figures["min_arrival_gap_s"] == pytest.approx(figures["arrival_gaps_s"][0])
    # The origin is visited by a at t = 0 and by b at t = 10: the earlier one counts.
    first = target_visits([b, a], {"o": (0.0, 0.0)}, 1.0)[0]
    assert first.vehicle == "a" and first.time_s == 0.0


def test_bad_tracks_and_radius_are_refused() -> None:
    t = np.array([0.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="must increase"):
        Track("x", t, t, t, t)
    with pytest.raises(ValueError, match="samples"):
        Track("x", t, t[:2], t, t)
    with pytest.raises(ValueError, match="radius_m"):
        target_visits([], {"a": (0.0, 0.0)}, 0.0)
