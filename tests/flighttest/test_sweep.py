"""`gcs sweep`: the randomisation, the success criterion, the summary and the command itself."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flighttest.scenario import load_flight_scenario
from flighttest.sweep import (
    SweepOptions,
    parse_gain,
    randomised_scenario,
    summarise,
    waypoints_due,
)

ROOT = Path(__file__).resolve().parents[2]
SINGLE = ROOT / "examples" / "single_obstacles.toml"


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000), st.floats(0.0, 30.0), st.floats(0.0, 20.0))
def test_randomised_runs_stay_inside_their_jitter_and_repeat(index: int, start: float,
                                                             jitter: float) -> None:
    base = load_flight_scenario(SINGLE)
    options = SweepOptions(start_jitter_m=start, obstacle_jitter_m=jitter, max_wind_mps=4.0)
    a = randomised_scenario(base, index, options)
    assert a == randomised_scenario(base, index, options)
    dn, de = a.aircraft.north_m - base.aircraft.north_m, a.aircraft.east_m - base.aircraft.east_m
    assert math.hypot(dn, de) <= math.sqrt(2.0) * start + 1e-9
    for moved, orig in zip(a.obstacles, base.obstacles, strict=True):
        assert abs(moved.north_m - orig.north_m) <= jitter + 1e-9
        assert abs(moved.east_m - orig.east_m) <= jitter + 1e-9
    assert 0.0 <= a.wind.speed_mps <= 4.0 and a.wind.gusts == base.wind.gusts


def test_different_runs_differ() -> None:
    base = load_flight_scenario(SINGLE)
    a, b = (randomised_scenario(base, i, SweepOptions()) for i in (0, 1))
    assert a.seed != b.seed and a.obstacles != b.obstacles


def test_gain_override_reaches_the_behaviour_table() -> None:
    base = load_flight_scenario(SINGLE)
    run = randomised_scenario(base, 3, SweepOptions(gains={"k_per_s": 0.9}))
    assert run.gcs is not None and run.gcs.gains["k_per_s"] == 0.9
    assert run.gcs.gains["obstacle_radius_m"] == 5.0  # the rest kept


def test_waypoints_due_counts_legs_flown_at_airspeed() -> None:
    scenario = load_flight_scenario(SINGLE)  # 500 m legs at 22 m/s
    assert waypoints_due(scenario, 500 / 22 + 6.0, 6.0) == 1
    assert waypoints_due(scenario, 500 / 22 + 5.9, 6.0) == 0
    assert waypoints_due(scenario, 4 * 500 / 22 + 6.0, 6.0) == 4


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
    assert all(r["waypoints_due"] == 0 or r["success"] for r in saved["runs"])
