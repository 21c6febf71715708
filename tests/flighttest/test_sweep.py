"""`gcs sweep`: the randomisation, the success criterion, the summary and the command itself."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flighttest.scenario import load_flight_scenario
from flighttest.sweep import (
    SweepOptions,
    corner_time_s,
    detour_cap_s,
    mission_legs,
    parse_gain,
    randomised_scenario,
    run_one,
    summarise,
    waypoints_due,
)

ROOT = Path(__file__).resolve().parents[2]
SINGLE = ROOT / "examples" / "single_obstacles.toml"


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000), st.floats(0.0, 30.0), st.floats(0.0, 20.0))
def test_randomised_runs_stay_inside_their_ranges_and_repeat(index: int, start: float,
                                                             offset: float) -> None:
    base = load_flight_scenario(SINGLE)
    options = SweepOptions(start_jitter_m=start, max_offset_m=offset, max_wind_mps=4.0)
    a = randomised_scenario(base, index, options)
    assert a == randomised_scenario(base, index, options)
    dn, de = a.aircraft.north_m - base.aircraft.north_m, a.aircraft.east_m - base.aircraft.east_m
    assert math.hypot(dn, de) <= math.sqrt(2.0) * start + 1e-9
    assert abs(a.aircraft.heading_deg - base.aircraft.heading_deg) <= 30.0 + 1e-9
    # Every post within max_offset_m of a leg, a second one sometimes beside it.
    legs = mission_legs(base)
    assert len(base.obstacles) <= len(a.obstacles) <= len(base.obstacles) + 1
    for moved in a.obstacles:
        miss = min(_segment_distance(moved.north_m, moved.east_m, leg) for leg in legs)
        assert miss <= offset + 1e-6
    assert 0.0 <= a.wind.speed_mps <= 4.0 and a.wind.gusts in ("light", "moderate")
    assert base.parameters["AIRSPEED_MIN"] + 2.0 <= a.aircraft.airspeed_mps <= 28.0
    assert 0.1 <= a.link.video_delay_s <= 0.4 and a.link.frame_drop == 0.05
    assert a.link.video_jitter_s == 0.05


def _segment_distance(n: float, e: float, leg: tuple[float, float, float, float]) -> float:
    n0, e0, n1, e1 = leg
    dn, de = n1 - n0, e1 - e0
    t = min(max(((n - n0) * dn + (e - e0) * de) / (dn * dn + de * de), 0.0), 1.0)
    return math.hypot(n - n0 - t * dn, e - e0 - t * de)


def test_the_variants_cover_corners_and_two_posts_in_view() -> None:
    base = load_flight_scenario(SINGLE)
    runs = [randomised_scenario(base, i, SweepOptions()) for i in range(200)]
    assert 0.15 < np.mean([len(r.obstacles) == 5 for r in runs]) < 0.35
    # Posts at 100 - 300 m after the corner their leg starts at (the originals are at 250).
    after = [math.hypot(o.north_m - 500.0, o.east_m) for r in runs for o in r.obstacles[1:2]]
    assert min(after) < 130.0
    offsets = [abs(o.east_m - 0.0) for r in runs for o in r.obstacles[:1]]
    assert max(offsets) > 10.0 and min(offsets) < 1.0


UNDERPASS = ROOT / "examples" / "underpass.toml"
TWO_OBSTACLES = ROOT / "examples" / "two_obstacles.toml"


def test_underpass_variants_vary_the_deck_and_keep_unseen_scenery_off_the_path() -> None:
    base = load_flight_scenario(UNDERPASS)
    options = SweepOptions()
    legs = mission_legs(base)
    runs = [randomised_scenario(base, i, options) for i in range(200)]
    decks, pillars = [], []
    for r in runs:
        assert len(r.obstacles) == len(base.obstacles)  # no second post: nothing red to pair
        deck = r.obstacles[0]
        assert deck.shape == "box" and deck.color == "red" and deck.width_m == 400.0
        decks.append((deck.north_m, deck.base_m, deck.height_m, deck.length_m, deck.yaw_deg))
        for o in r.obstacles[1:]:
            # Not red: the camera never sees them, so they stay off the path.
            miss = min(_segment_distance(o.north_m, o.east_m, leg) for leg in legs)
            assert options.scenery_offset_m[0] - 1e-6 <= miss <= options.scenery_offset_m[1] + 1e-6
        pillars += [o for o in r.obstacles[1:3]]
        assert all(p.height_m == pytest.approx(deck.base_m) for p in r.obstacles[1:3])
    north, bottom, height, length, yaw = np.asarray(decks).T
    assert 350.0 <= north.min() < 360.0 and 440.0 < north.max() <= 450.0
    assert 24.0 <= bottom.min() < 25.0 and 31.0 < bottom.max() <= 32.0
    assert height.min() >= 30.0 and height.max() <= 50.0
    assert length.min() >= 8.0 and length.max() <= 20.0
    assert -15.0 <= yaw.min() < -13.0 and 13.0 < yaw.max() <= 15.0
    assert {p.color for p in pillars} == {"gray"}
    # The approach, the airspeed, the wind and the video vary as for the posts.
    headings = [r.aircraft.heading_deg for r in runs]
    assert min(headings) < -25.0 and max(headings) > 25.0
    assert max(r.wind.speed_mps for r in runs) > 7.0
    assert min(r.link.video_delay_s for r in runs) < 0.12


def test_different_runs_differ() -> None:
    base = load_flight_scenario(SINGLE)
    a, b = (randomised_scenario(base, i, SweepOptions()) for i in (0, 1))
    assert a.seed != b.seed and a.obstacles != b.obstacles


def test_gain_override_reaches_the_behaviour_table() -> None:
    base = load_flight_scenario(SINGLE)
    run = randomised_scenario(base, 3, SweepOptions(gains={"k_per_s": 0.9}))
    assert run.gcs is not None and run.gcs.gains["k_per_s"] == 0.9
    assert run.gcs.gains["obstacle_radius_m"] == 5.0  # the rest kept


def test_waypoints_due_counts_legs_flown_at_airspeed_in_still_air() -> None:
    base = load_flight_scenario(SINGLE)  # 500 m legs at 22 m/s, the first one north
    scenario = dataclasses.replace(base, wind=dataclasses.replace(base.wind, speed_mps=0.0))
    assert waypoints_due(scenario, 500 / 22 + 6.0, 6.0) == 1
    assert waypoints_due(scenario, 500 / 22 + 5.9, 6.0) == 0
    corners_s = 3 * corner_time_s(22.0, math.pi / 2, math.radians(45.0))  # the square's
    assert waypoints_due(scenario, 4 * 500 / 22 + corners_s + 6.0, 6.0) == 4
    assert waypoints_due(scenario, 4 * 500 / 22 + corners_s + 5.9, 6.0) == 3


def test_a_corner_costs_the_overshoot_turn_and_the_s_back_onto_the_leg() -> None:
    # 20.6 m/s at 45 deg: r = 43.3 m; a right angle flies a quarter circle for r along the
    # new leg, ends r outside it, and rejoins by two 60 deg arcs.
    r = 20.6**2 / 9.80665
    right_angle = (math.pi / 2 - 1.0 + 2.0 * (math.pi / 3 - math.sin(math.pi / 3))) * r / 20.6
    assert corner_time_s(20.6, math.pi / 2, math.radians(45.0)) == pytest.approx(right_angle)
    assert corner_time_s(20.6, -math.pi / 2, math.radians(45.0)) == pytest.approx(right_angle)
    assert corner_time_s(20.6, 0.0, math.radians(45.0)) == 0.0
    turns = [corner_time_s(20.6, math.radians(d), math.radians(45.0)) for d in (30, 90, 150)]
    assert turns == sorted(turns)


def test_waypoints_due_flies_each_leg_at_its_ground_speed_in_the_wind() -> None:
    # single_obstacles sweep run 021 ended its 110 s flight 30 m short of a waypoint it
    # was flying to into the wind; judged at airspeed, the waypoint was due.
    base = load_flight_scenario(SINGLE)
    north_wind = dataclasses.replace(base.wind, speed_mps=5.0, from_deg=0.0)
    scenario = dataclasses.replace(base, wind=north_wind)
    assert waypoints_due(scenario, 500 / 17 + 6.0, 6.0) == 1  # into a 5 m/s headwind
    assert waypoints_due(scenario, 500 / 17 + 5.9, 6.0) == 0
    crosswind_s = 500 / math.sqrt(22**2 - 5**2)  # the second leg runs east: crab into it
    crosswind_s += corner_time_s(22.0, math.pi / 2, math.radians(45.0))
    assert waypoints_due(scenario, 500 / 17 + crosswind_s + 6.0, 6.0) == 2
    assert waypoints_due(scenario, 500 / 17 + crosswind_s + 5.9, 6.0) == 1
    gale = dataclasses.replace(base, wind=dataclasses.replace(north_wind, speed_mps=25.0))
    assert waypoints_due(gale, 1e6, 6.0) == 0


def test_the_detour_cap_is_one_turn_circle_at_the_roll_limit() -> None:
    # 20 m/s at 40 deg of bank: R = 400 / (9.80665 tan 40 deg) = 48.6 m, a circle 15.3 s.
    circle_s = 2 * math.pi * 20.0 / (9.80665 * math.tan(math.radians(40.0)))
    assert 15.2 < circle_s < 15.3
    assert detour_cap_s(20.0, math.radians(40.0)) == pytest.approx(circle_s)


@pytest.mark.parametrize("text, message", [("k1", "NAME=VALUE"), ("k1=x", "expected a number"),
                                           ("=1", "NAME=VALUE"), ("k1=nan", "finite")])
def test_bad_gain_overrides_are_refused(text: str, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        parse_gain(text)


def test_summary_counts_successes_and_clearance_percentiles() -> None:
    rng = np.random.default_rng(4)
    clearances = rng.uniform(2.0, 20.0, 40)
    results = [{"success": c > 5.0, "collided": c < 3.0, "min_clearance_m": float(c)}
               for c in clearances]
    s = summarise(results)
    assert s["runs"] == 40
    assert s["successes"] == int(np.sum(clearances > 5.0))
    assert s["collisions"] == int(np.sum(clearances < 3.0))
    assert s["min_clearance_m"]["p50"] == pytest.approx(float(np.median(clearances)))
    assert s["min_clearance_m"]["min"] == pytest.approx(float(clearances.min()))


def test_sweep_refuses_gains_breaking_the_seed_constraints() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "gcs", "sweep", "--scenario", str(ROOT / "examples" /
                                                                 "two_obstacles.toml"),
         "--runs", "1", "--gain", "k1_per_s=0.5"],
        capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert proc.returncode == 2
    assert "3.22" in proc.stderr


def test_sweep_command_flies_runs_on_dask_and_prints_json(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "gcs", "sweep", "--scenario", str(SINGLE), "--runs", "2",
         "--workers", "2", "--duration", "13", "--json", "--report-dir", str(tmp_path)],
        capture_output=True, text=True, timeout=170, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["runs"] == 2 and summary["errors"] == 0
    assert summary["collisions"] == 0
    assert summary["success_rate"] == 1.0
    saved = json.loads((tmp_path / "sweep.json").read_text())
    assert len(saved["runs"]) == 2
    streamed = [json.loads(line) for line in (tmp_path / "runs.jsonl").read_text().splitlines()]
    assert sorted(r["index"] for r in streamed) == [0, 1]
    for r in saved["runs"]:
        assert r["success"] is (not r["failures"])
        assert r["required_clearance_m"] == 4.0  # half the example's 8 m safety margin
    # Two runs: both are among the 5 lowest, so both report folders are kept.
    for r in saved["runs"]:
        folder = Path(r["report_dir"])
        assert folder.parent == tmp_path / "runs"
        for name in ("report.json", "ground_track.png", "estimates.png"):
            assert (folder / name).is_file()


CI_RUNS = (1, 9, 14, 25, 27, 39)
"""Runs of the default randomisation (base seed 0) that collided or came within 0.1 m in
the benches of issue 16: run 009 flew into a post seen only at the image border after the
corner at waypoint 1; run 014 into a post after the first
corner lined up with the post 500 m beyond it (one track held both); run 001 into the post
after the last corner, tracked on the nose's direction while it slipped 20 deg off the
course; run 025 into the second post of a pair (8.6 s); run 039 into a post after the
first corner, passed on the side 36 deg of turn away in a crosswind (38.6 s); run 027
passed a post at 3.26 m (34.2 s) with the law held from the nose in a crosswind (8.85 m
from the ground course, session 7; it replaces run 002, 0.03 m in the first bench, above
10 m since). Session 7's worst run, 077 (0.59 m, the same cause), is not here: its pass
is at 99.6 s, beyond these 60 s flights (tests/guidance/test_single_obstacle.py flies its
crosswind pass). Flown again on every CI run."""


def _ci_sweep(scenario: Path, indices: tuple[int, ...], duration_s: float, tmp_path: Path,
              seed: int = 0) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """`gcs sweep --index` of `indices` (base seed `seed`) on two workers: its JSON summary
    and saved runs."""
    args = [sys.executable, "-m", "gcs", "sweep", "--scenario", str(scenario), "--workers", "2",
            "--seed", str(seed), "--duration", str(duration_s), "--json", "--report-dir",
            str(tmp_path)]
    for index in indices:
        args += ["--index", str(index)]
    proc = subprocess.run(args, capture_output=True, text=True, timeout=900, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["runs"] == len(indices)
    return summary, json.loads((tmp_path / "sweep.json").read_text())["runs"]


@pytest.mark.slow
def test_ci_sweep_of_the_worst_runs_found_is_safe(tmp_path: Path) -> None:
    summary, runs = _ci_sweep(SINGLE, CI_RUNS, 60, tmp_path)
    assert summary["failed_runs"] == [] and summary["success_rate"] == 1.0
    assert summary["min_clearance_m"]["min"] >= 4.0
    assert sorted(r["name"] for r in runs) == [f"single_obstacles-{i:03d}" for i in CI_RUNS]


SEED_2_RUNS = (26, 53)
"""Base seed 2's worst runs in session 12's bench: run 053 flew into a post on its ground
track that stood beyond the half view (a 33 deg crab in an 8 m/s crosswind, 12.7 s); run 026
passed a post lost at the coast timeout at 3.78 m on the mission's turn back (57.7 s).
Session 13's bench (the post remembered as it left the view; the lost post held off the way
back): 7.44 and 13.33 m."""


@pytest.mark.slow
def test_ci_sweep_of_base_seed_2_s_worst_runs_is_safe(tmp_path: Path) -> None:
    summary, runs = _ci_sweep(SINGLE, SEED_2_RUNS, 60, tmp_path, seed=2)
    assert summary["failed_runs"] == [] and summary["success_rate"] == 1.0
    assert summary["min_clearance_m"]["min"] >= 4.0
    assert sorted(r["name"] for r in runs) == [f"single_obstacles-{i:03d}" for i in SEED_2_RUNS]


SINGLE_LATE_RUN = 21
"""single_obstacles run 021 (base seed 0), flown for the example's 110 s: passed every post
(8.87 m), but ended 35 m short of its fourth waypoint, due at about 103 s on the straight
legs, and failed the benches of sessions 8 and 9 on it. Its five avoidance events cost it
2.9 s of progress (flighttest.detour_time), which the criterion now allows: three waypoints
are due."""


@pytest.mark.slow
def test_a_run_late_by_its_detours_only_succeeds_and_reports_their_time(
        tmp_path: Path) -> None:
    summary, runs = _ci_sweep(SINGLE, (SINGLE_LATE_RUN,), 110, tmp_path)
    assert summary["failed_runs"] == []
    (run,) = runs
    assert run["success"] and run["failures"] == [], run["failures"]
    assert run["waypoints_reached"] >= run["waypoints_due"] >= 3
    assert 1.0 < run["detour_time_s"] < 6.0
    assert run["min_clearance_m"] >= 4.0

TWO_OBSTACLES_CI_RUNS = (2, 12, 26, 34, 36)
"""two_obstacles runs (base seed 0) that failed the benches of issue 16. Session 8: the law
of seed 3.3 flew through an opening too narrow across the course, taken from the distance
between the posts (run 034 threaded two of three posts nearly in line, 12 m apart on the
diagonal and overlapping across the course, a contact at 15.4 s; run 002 passed 1.81 m from a
post through a 15.6 m gap; run 026 2.87 m); each post is now passed alone there. Session 9:
two or three posts in one patch, now ranged by the nearer one's foot (docs/avoidance-laws.md,
"Two posts in one patch"); run 012's footless merged patch started a phantom at 48 m (bearing
RMSE 0.205 rad), run 036's track started on a merged width at 77 m for 99 m and gated its
feet (0.116 rad). Every run must succeed, estimates included."""


@pytest.mark.slow
def test_ci_sweep_of_the_worst_two_obstacles_runs_found_succeeds(tmp_path: Path) -> None:
    summary, runs = _ci_sweep(TWO_OBSTACLES, TWO_OBSTACLES_CI_RUNS, 25, tmp_path)
    assert summary["collisions"] == 0
    assert summary["min_clearance_m"]["min"] >= 4.0, summary["worst_runs"]
    for r in runs:
        assert r["success"] and r["failures"] == [], (r["name"], r["failures"])


TWO_OBSTACLES_SEED_2_RUN = 57
"""two_obstacles run 057 of base seed 2 (session 10's bench): three posts in line 23 m left
of the start, the aircraft rolled toward the first waypoint. The neighbour rule judged the
second post across the chord of the turn, took it for a neighbour 15 m right of the first,
and passed the first on its left, across its front: a contact at 4.04 s (-0.15 m). Judged
across the course flown past it (session 11), the first is passed on its right."""


@pytest.mark.slow
def test_three_posts_in_line_on_the_turn_are_passed_clear() -> None:
    # The sweep's own run (`run_one`, as a worker flies it) for the first 10 s, in process.
    options = SweepOptions(runs=100, base_seed=2, duration_s=10.0)
    scenario = randomised_scenario(load_flight_scenario(TWO_OBSTACLES),
                                   TWO_OBSTACLES_SEED_2_RUN, options)
    run = run_one((scenario, options, None))
    assert run["name"] == "two_obstacles-057" and not run["collided"]
    assert run["min_clearance_m"] >= 4.0 and run["success"], run["failures"]


UNDERPASS_CI_RUNS = (21, 90)
"""Worst runs of the overpass variants (base seed 0) found by the 100-run benches
(docs/avoidance-laws.md, "The underpass under variation (2026-12-21, session 7)"): run 021
(2.14 m in session 6; with the dive begun earlier, a gust in the tail tripped the daemon's
floor, which handed back to a mission that climbed into the deck's bottom, until the floor's
prediction from the sink flown levelled the dive) and run 090 (0.63 m with session 7's first
law: the dive's pitch-down integral, wound up in a gust, flew the aircraft under the command
after it until the floor tripped 20 m up; the integral is now dropped once the flight path is
below the command). Both must succeed."""


@pytest.mark.slow
def test_ci_sweep_of_the_worst_underpass_runs_found_is_safe(tmp_path: Path) -> None:
    summary, runs = _ci_sweep(UNDERPASS, UNDERPASS_CI_RUNS, 30, tmp_path)
    assert summary["collisions"] == 0
    assert sorted(r["name"] for r in runs) == [f"underpass-{i:03d}" for i in UNDERPASS_CI_RUNS]
    for r in runs:
        # Under the deck and above the daemon's floor (15 m): no hand-back mid-dive.
        assert r["min_altitude_m"] > 15.0
        assert r["success"] and r["failures"] == [], r["failures"]
