"""The laser examples under variation (issue 16): the variants, their judgement, and the
worst seeds of bench/laser_safety.py flown again (fixed seeds, CI-sized)."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from flighttest.laser_variants import (
    LASER_EXAMPLES,
    LaserVariant,
    fly_variant,
    goal_due,
    randomised_laser_scenario,
    required_clearance_m,
    summarise_laser,
    turn_envelope_wind_mps,
)
from flighttest.scenario import load_flight_scenario
from sitl.city import generate_city

ROOT = Path(__file__).resolve().parents[2]


def _example(name: str):  # type: ignore[no-untyped-def]
    return load_flight_scenario(ROOT / "examples" / f"{name}.toml")


def _city_before_session_8():  # type: ignore[no-untyped-def]
    """city_laser with the roof band it had until session 8 (31.5-39.7 m: a 1 m roof
    margin), so the runs found on it fly the cities they were found in."""
    s = _example("city_laser")
    return dataclasses.replace(s, city=dataclasses.replace(s.city, no_roof_from_m=31.5,
                                                           no_roof_to_m=39.7))


@pytest.mark.parametrize("name", LASER_EXAMPLES)
def test_variants_are_reproducible_and_stay_within_their_ranges(name: str) -> None:
    base = _example(name)
    a = [randomised_laser_scenario(name, base, i, 7) for i in range(40)]
    b = [randomised_laser_scenario(name, base, i, 7) for i in range(40)]
    assert a == b
    assert len({v.scenario.seed for v in a}) == 40
    for v in a:
        s = v.scenario
        assert abs(s.aircraft.heading_deg - base.aircraft.heading_deg) <= 30.0
        assert abs(s.aircraft.east_m - base.aircraft.east_m) <= 20.0
        assert 0.0 <= s.wind.speed_mps <= 8.0 and s.wind.gusts in ("none", "light", "moderate")
        assert s.laser is not None and 0.05 <= s.laser.noise_m <= 0.5
        assert 0.0 <= v.dropout <= 0.1 and 0.5 <= v.upload_delay_s <= 2.0
    winds = [v.scenario.wind.from_deg for v in a]
    assert min(winds) < -90.0 and max(winds) > 90.0  # from every side


def test_required_clearance_is_half_the_behaviours_margin() -> None:
    assert required_clearance_m(_example("building")) == 5.0  # replan_clearance_m 10
    assert required_clearance_m(_example("city_laser")) == 6.0  # threat_clearance_m 12
    assert required_clearance_m(_example("rrt_city")) == 6.0  # margin_m 12


def test_goal_is_due_only_where_the_mission_fits_the_duration() -> None:
    rrt = _example("rrt_city")
    assert goal_due("rrt_city", rrt)
    headwind = dataclasses.replace(rrt, wind=dataclasses.replace(rrt.wind, speed_mps=6.0))
    assert not goal_due("rrt_city", headwind)  # 1.3 * 1020 m at 7 m/s > 110 s
    assert not goal_due("building", _example("building"))  # 1200 m leg, 75 s at 13 m/s


def test_a_contact_fails_the_run_and_counts_in_the_summary() -> None:
    ok = {"name": "a", "index": 0, "seed": 1, "success": True, "failures": [],
          "collided": False, "min_clearance_m": 9.0, "required_clearance_m": 6.0,
          "goal_due": True, "reached_goal": True, "progress": 1.0}
    hit = {**ok, "name": "b", "index": 1, "seed": 2, "success": False, "collided": True,
           "min_clearance_m": 0.0, "failures": ["contact with obstacle 3 at 20.0 s"]}
    s = summarise_laser([ok, hit])
    assert s["success_rate"] == 0.5 and s["contacts"] == 1
    assert s["clearance_m"]["min"] == 0.0 and s["worst_runs"][0]["name"] == "b"
    assert s["failed_runs"] == [{"name": "b", "index": 1,
                                 "failures": ["contact with obstacle 3 at 20.0 s"]}]


def test_city_laser_variant_1_does_not_fly_into_the_body_behind_a_seen_face() -> None:
    """Bench seed 0, run 1: the building 170 m ahead returned its south face at 146 m, 14 m
    from the scanning path, so no threat by the 12 m clearance; the path then crossed the
    20 m of building behind that face and the aircraft hit it at 15.6 s. Now each return is
    taken as solid `return_depth_m` behind it along the beam. Flown 40 s, well past the
    orbit that answers it (the whole 110 s cost the time rrt_city 0021 below now takes)."""
    v = randomised_laser_scenario("city_laser", _city_before_session_8(), 1, 0)
    r = fly_variant(dataclasses.replace(v, scenario=dataclasses.replace(v.scenario,
                                                                        duration_s=40.0)))
    assert r["collided"] is False and r["success"], r["failures"]
    assert r["min_clearance_m"] >= 6.0 and math.isfinite(r["min_clearance_m"])


def test_turn_envelope_is_where_a_downwind_circle_of_radius_r_needs_the_bank_limit() -> None:
    s = _example("city_laser")
    w = turn_envelope_wind_mps(s)
    # R = 30 m, 40 deg, 13 m/s: (13 + w)^2 = 9.80665 * 30 * tan(40 deg)
    assert (13.0 + w) ** 2 == pytest.approx(9.80665 * 30.0 * math.tan(math.radians(40.0)))
    assert 2.5 < w < 2.9


# (example, run, seconds flown: past the rejoin of the original path, so no later pass
# can lower the clearance; the whole 75 s would double the wall time for nothing).
_GIMBAL_FIXED = [
    pytest.param("building", 9, 55.0, id="building-0009-crab-swung-the-beam-off-the-track"),
    pytest.param("building", 49, 40.0, id="building-0049-track-grazed-an-edge-seen-too-late"),
    pytest.param("building", 5, 45.0, id="building-0005-face-beside-the-track-never-seen"),
]


def _variant(name: str, index: int, duration_s: float | None = None,
             **laser: object) -> LaserVariant:
    """Bench seed 0's run `index` of example `name`, flown `duration_s` (default the
    scenario's), with [laser] fields overridden."""
    base = _example(name)
    if laser:
        assert base.laser is not None
        base = dataclasses.replace(base, laser=dataclasses.replace(base.laser, **laser))
    v = randomised_laser_scenario(name, base, index, 0)
    if duration_s is None:
        return v
    return dataclasses.replace(v, scenario=dataclasses.replace(v.scenario,
                                                               duration_s=duration_s))


def test_city_laser_variant_94_has_no_roof_under_the_path_closer_than_its_clearance() -> None:
    """Bench seed 0, run 94 (0.7 m/s): with the 1 m roof margin (no roof 31.5-39.7 m) the
    aircraft passed over a 30.0 m roof at 46.2 s, its sphere 2.27 m above it: a roof below the
    flight level that no level beam returns. The example's band now keeps every roof the
    run's clearance (6 m) below the sphere, 1 m of altitude error included. Flown 50 s, past
    that roof."""
    v = _variant("city_laser", 94, 50.0)
    city = v.scenario.city
    assert city is not None
    tops = [b.height_m for b in generate_city(city.to_spec())]
    level = v.scenario.aircraft.altitude_m
    assert all(t <= level - 1.5 - 1.0 - 6.0 or t > level for t in tops)
    r = fly_variant(v)
    assert r["collided"] is False and r["success"], r["failures"]
    assert r["min_clearance_m"] >= 6.0


@pytest.mark.parametrize(("index", "duration_s"), [
    pytest.param(57, 40.0, id="city_laser-0057-orbit-blown-onto-an-unseen-corner"),
    pytest.param(69, 25.0, id="city_laser-0069-building-let-pass-then-hit-in-the-tailwind"),
])
def test_city_laser_beyond_the_scanning_envelope_keeps_clear_of_what_its_loops_stray_to(
        index: int, duration_s: float) -> None:
    """Bench seed 0, 7.0 and 6.8 m/s: the circles capped at 35.7 m by Theorem 2.2.1 need
    48.6 m. 0057's orbit was blown onto a building 17 m outside its circle (contact at
    35.5 s, 36.4 s with the orbit centred upwind alone); 0069 let pass a building 18.8 m
    from the path and hit it at 9.0 s during an orbit in the tailwind. Beyond the envelope
    a return now threatens the path within 12 m + D and a circle is free only 12 m + D / 2
    from the returns, D the loiter's bulge (docs/avoidance-laws.md, session 8). Flown past
    the old contact."""
    r = fly_variant(_variant("city_laser", index, duration_s))
    assert r["collided"] is False and r["success"], r["failures"]
    assert r["min_clearance_m"] >= 6.0 and not r["in_turn_envelope"]


def test_city_laser_variant_0_sizes_its_circles_for_the_wind_and_keeps_clear() -> None:
    """Bench seed 0, run 0 (6.5 m/s): circles of 30 m, flyable only below 2.7 m/s, were blown
    downwind into a building. The scanning radius is now sized for the wind measured at the
    join, inside Theorem 2.2.1 (35.7 m)."""
    r = fly_variant(randomised_laser_scenario("city_laser", _city_before_session_8(), 0, 0))
    assert r["collided"] is False and r["success"], r["failures"]
    assert r["min_clearance_m"] >= 6.0


@pytest.mark.parametrize(("name", "index", "duration_s"), _GIMBAL_FIXED)
def test_a_gimballed_beam_sees_the_building_the_fixed_beam_missed(name: str, index: int,
                                                                  duration_s: float) -> None:
    """Bench seed 0, body-fixed beam: 0009 (3.2 m/s) hit the building at 31.7 s without a
    plan, its beam off the course by the crab; 0049 (1.7 m/s) returned the corner only at
    30-40 m; 0005 (0.8 m/s) passed its face a wing's reach beside the track and never
    returned it. The example's gimbal holds the beam along the ground course and sweeps it
    +-8 deg (docs/avoidance-laws.md, session 6): each one plans and keeps the clearance."""
    r = fly_variant(_variant(name, index, duration_s))
    assert r["success"], r["failures"]
    assert r["plans"] >= 1


def test_rrt_city_variant_21_replans_far_enough_ahead_for_its_own_upload() -> None:
    """Bench seed 0, run 21 (5.0 m/s from the north-west, moderate gusts): the global replan
    at 54.3 s had 19 items against the 11 of the upload measured, so it started 2.0 s
    ahead and landed 2.45 s later, after the aircraft had passed its first waypoint; AUTO
    turned back to it and the loop, downwind, hit the known block at 66.4 s. The lead now
    bounds the plan's own upload (docs/avoidance-laws.md, session 7). Flown 68 s: past the
    block and the replan's turn."""
    r = fly_variant(_variant("rrt_city", 21, 68.0))
    assert r["collided"] is False and r["success"], r["failures"]
    assert r["min_clearance_m"] >= 6.0


@pytest.mark.parametrize(("laser", "why"), [
    ({"mount": "fixed"}, "the crab swings the body-fixed beam off the course"),
    ({"gimbal_sweep_deg": 0.0}, "a beam along the course never returns the face beside it")])
def test_without_the_gimbal_or_its_sweep_the_old_blind_spots_return(
        laser: dict[str, object], why: str) -> None:
    """What fixes 0009 is the beam's direction and what fixes 0005 the sweep, not the
    planner: the fixed mount still hits 0009 (contact at 31.7 s), and the gimbal without
    its sweep still hits 0005 (23.2 s), both without a plan."""
    index = 9 if laser.get("mount") == "fixed" else 5
    r = fly_variant(_variant("building", index, 35.0, **laser))
    assert r["collided"] and r["plans"] == 0, why


def test_bench_prints_its_figures_as_json_on_the_last_line() -> None:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run([sys.executable, str(ROOT / "bench/laser_safety.py"), "--examples",
                           "building", "--runs", "1", "--workers", "0", "--seed", "0",
                           "--json"], capture_output=True, text=True, env=env, timeout=300,
                          check=False)
    assert done.returncode == 0, done.stderr
    figures = json.loads(done.stdout.strip().splitlines()[-1])
    (example,) = figures["examples"]
    assert example["example"] == "building" and example["runs"] == 1
    assert example["required_clearance_m"] == 5.0
    assert set(example["clearance_m"]) == {"min", "p1", "p5", "p50"}
    bad = subprocess.run([sys.executable, str(ROOT / "bench/laser_safety.py"), "--examples",
                          "single_obstacles"], capture_output=True, text=True, env=env,
                         timeout=60, check=False)
    assert bad.returncode == 2 and "laser examples" in bad.stderr
