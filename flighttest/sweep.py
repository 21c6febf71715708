"""`gcs sweep`: fly one avoidance scenario many times over randomised starts, obstacle placements
and winds, in parallel on Dask, and print the success rate and the clearance distribution.

    gcs sweep --scenario S.toml --runs N [--json] [--scheduler ADDR] [--workers W]
              [--duration S] [--gain NAME=VALUE ...] [--report-dir DIR] [--index I ...]
              [--required-clearance M] [--ground-floor M] [--max-wind MPS] [--seed N]

Each run is `flighttest.flight_harness.fly_in_process`: the SITL `Simulation` (6-DOF, the scenario's
gusts), its MAVLink layer and the daemon's `Pipeline` with the scenario's behaviour, talking
MAVLink bytes in one process, the forward camera rendered and delayed by [link]
video_delay_s. (Not a SITL subprocess plus a UDP daemon: 100 of those do not fit on two
cores; the in-process run is the same code path minus the sockets.)

Randomisation of run i (numpy Generator seeded with (base seed, i); `SweepOptions`): start
moved up to ``start_jitter_m`` sideways and along, heading +-``heading_jitter_deg`` (the
approach angle); every post 0 - ``max_offset_m`` off its leg on either side, and with
probability ``corner_fraction`` placed within ``corner_range_m`` after the corner its leg
starts at; with probability ``two_post_fraction`` a second post 30-70 m beyond one of them
on the other side (two in view at once); wind uniform in [0, ``max_wind_mps``] from a
uniform direction, light or moderate gusts; airspeed uniform from AIRSPEED_MIN +
``airspeed_margin_mps`` to ``max_airspeed_mps``; video delay uniform in ``video_delay_s``
with ``video_jitter_s`` jitter and ``frame_drop``; the scenario's seed replaced (so gusts
and pixel noise differ). ``--index`` flies only the named runs (a worst seed again).
A scenario with an overhead box (an overpass deck, examples/underpass.toml) varies what
matters to a dive under it instead of its posts (`_overpass_variant`): the deck
``deck_shift_m`` along its leg, its bottom in ``deck_base_m``, its thickness in
``deck_height_m``, its depth in ``deck_length_m``, its yaw +-``deck_yaw_deg`` (the angle the
path crosses it at), its unseen (not red) pillars and trees ``scenery_offset_m`` off the leg;
start, heading, airspeed, wind and video vary as above.

Success of a run (issue 16; `flighttest.flight_harness.failure_causes`): the wing-span sphere keeps
the required clearance from every obstacle (``--required-clearance``, else the scenario's
[success], else half the gains' safety_margin_m), the altitude stays above the floor, every
waypoint due is reached (due: along-path distance from the start / ground speed, plus
each corner's turn at the roll limit (`corner_time_s`), plus
``due_margin_s`` <= duration less the time the avoidance's detours cost,
`flighttest.detour_time`; with the scenario's own duration and no detour that is the whole
mission),
no NaN is sent, and the estimate does not diverge. Every failed run is printed with its
causes; with ``--report-dir`` the report folders of the failed and the 5 lowest-clearance
runs are kept under runs/.

Dask: by default a LocalCluster of single-threaded worker processes on 127.0.0.1 (no
dashboard), one per core unless ``--workers``; ``--scheduler tcp://host:port`` submits to an
existing cluster; ``--workers 0`` runs in this process.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import math
import os
import shutil
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from flighttest.detour_time import detour_time_s
from flighttest.scenario import FlightScenario as Scenario
from flighttest.task_map import map_tasks
from gcs.behaviours import create_behaviour
from gcs.behaviours.avoidance_gains import AvoidanceGains
from gcs.config_schema import GcsConfig
from gcs.exit_status import EXIT_FAILED, EXIT_OK, BadInput
from gcs.progress import progress_bar
from guidance.wind_turns import flyable_radius_m, ground_speed_on_course_mps
from sitl.scenario import WindConfig


@dataclass(frozen=True)
class SweepOptions:
    """How runs are randomised and judged (module docstring)."""

    runs: int = 10
    duration_s: float | None = None
    start_jitter_m: float = 15.0
    heading_jitter_deg: float = 30.0
    obstacle_jitter_m: float = 8.0
    max_offset_m: float = 12.0
    corner_fraction: float = 0.3
    corner_range_m: tuple[float, float] = (100.0, 300.0)
    two_post_fraction: float = 0.25
    max_wind_mps: float = 8.0
    airspeed_margin_mps: float = 2.0
    max_airspeed_mps: float = 28.0
    video_delay_s: tuple[float, float] = (0.1, 0.4)
    video_jitter_s: float = 0.05
    frame_drop: float = 0.05
    due_margin_s: float = 6.0
    deck_shift_m: float = 50.0
    deck_base_m: tuple[float, float] = (24.0, 32.0)
    deck_height_m: tuple[float, float] = (30.0, 50.0)
    deck_length_m: tuple[float, float] = (8.0, 20.0)
    deck_yaw_deg: float = 15.0
    scenery_offset_m: tuple[float, float] = (20.0, 40.0)
    required_clearance_m: float | None = None
    ground_floor_m: float | None = None
    gains: Mapping[str, float] = dataclasses.field(default_factory=dict)
    base_seed: int = 0
    indices: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        if any(i < 0 for i in self.indices):
            raise ValueError(f"--index must be >= 0, got {self.indices}")
        if self.runs < 1:
            raise ValueError(f"--runs must be >= 1, got {self.runs}")
        if self.duration_s is not None and not (math.isfinite(self.duration_s)
                                                and self.duration_s > 0.0):
            raise ValueError(f"--duration must be > 0, got {self.duration_s}")
        for name in ("start_jitter_m", "heading_jitter_deg", "obstacle_jitter_m",
                     "max_offset_m", "max_wind_mps", "due_margin_s", "airspeed_margin_mps",
                     "video_jitter_s", "deck_shift_m", "deck_yaw_deg"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {value}")
        for name in ("corner_fraction", "two_post_fraction", "frame_drop"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must lie in [0, 1], got {value}")
        for name in ("corner_range_m", "video_delay_s", "deck_base_m", "deck_height_m",
                     "deck_length_m", "scenery_offset_m"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo <= hi):
                raise ValueError(f"{name} must be 0 <= low <= high, got {(lo, hi)}")
        for name in ("required_clearance_m", "ground_floor_m"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"--{name.replace('_', '-')[:-2]} must be >= 0, got {value}")


def mission_legs(scenario: Scenario) -> list[tuple[float, float, float, float]]:
    """(north0, east0, north1, east1) of the legs flown: start -> waypoint 1 -> ... -> last,
    and last -> waypoint 1 for a looping mission."""
    pts = [(scenario.aircraft.north_m, scenario.aircraft.east_m)]
    pts += [(w.north_m, w.east_m) for w in scenario.waypoints]
    legs = [(a[0], a[1], b[0], b[1]) for a, b in itertools.pairwise(pts)]
    if scenario.mission.end_action == "loop" and len(scenario.waypoints) >= 2:
        legs.append((pts[-1][0], pts[-1][1], pts[1][0], pts[1][1]))
    return [leg for leg in legs if math.hypot(leg[2] - leg[0], leg[3] - leg[1]) > 1.0]


def _leg_frame(legs: list[tuple[float, float, float, float]], north_m: float, east_m: float
               ) -> tuple[tuple[float, float, float, float], float, float]:
    """The leg nearest a point, and the point's (along, lateral) in that leg's frame."""
    best: tuple[float, tuple[float, float, float, float], float, float] | None = None
    for leg in legs:
        n0, e0, n1, e1 = leg
        length = math.hypot(n1 - n0, e1 - e0)
        un, ue = (n1 - n0) / length, (e1 - e0) / length
        along = (north_m - n0) * un + (east_m - e0) * ue
        lateral = -(north_m - n0) * ue + (east_m - e0) * un
        off = abs(lateral) + max(0.0, -along, along - length)
        if best is None or off < best[0]:
            best = (off, leg, along, lateral)
    assert best is not None
    return best[1], best[2], best[3]


def _on_leg(leg: tuple[float, float, float, float], along: float, lateral: float
            ) -> tuple[float, float]:
    n0, e0, n1, e1 = leg
    length = math.hypot(n1 - n0, e1 - e0)
    un, ue = (n1 - n0) / length, (e1 - e0) / length
    return n0 + along * un - lateral * ue, e0 + along * ue + lateral * un


def _overhead(o: Any) -> bool:
    """A box above the ground (an overpass deck, seed Fig 3.19)."""
    return bool(o.shape == "box" and o.base_m > 0.0)


def _overpass_variant(originals: list[Any], legs: list[tuple[float, float, float, float]],
                      rng: np.random.Generator, options: SweepOptions) -> list[Any]:
    """The obstacles of a run of an overpass scenario (module docstring).

    The deck is hundreds of metres wide: moving it sideways changes nothing, so what varies is
    what the dive under it depends on: where along the leg it stands (``deck_shift_m``), its
    bottom and thickness (``deck_base_m``, ``deck_height_m``), its depth along the path
    (``deck_length_m``) and the angle the path crosses it at (+-``deck_yaw_deg``). The other
    obstacles are scenery the camera does not segment (not red): its pillars stay under the
    deck and reach its bottom, the rest stands along the path, all ``scenery_offset_m`` off
    the leg on their own side (an unseen post on the path would test nothing but luck).
    """
    deck = next(o for o in originals if _overhead(o))
    leg, s_deck, lat_deck = _leg_frame(legs, deck.north_m, deck.east_m)
    shift, yaw_draw = rng.uniform(-1.0, 1.0, 2)
    base = float(rng.uniform(*options.deck_base_m))
    height = float(rng.uniform(*options.deck_height_m))
    length = float(rng.uniform(*options.deck_length_m))
    yaw_deg = deck.yaw_deg + float(yaw_draw) * options.deck_yaw_deg
    s_new = s_deck + float(shift) * options.deck_shift_m
    dn, de = _on_leg(leg, s_new, lat_deck)
    moved = dataclasses.replace(deck, north_m=dn, east_m=de, base_m=base, height_m=height,
                                length_m=length, yaw_deg=yaw_deg)
    yaw = math.radians(yaw_deg)
    out = []
    for o in originals:
        if o is deck:
            out.append(moved)
            continue
        offset_draw, along_draw = rng.uniform(0.0, 1.0, 2)
        _, s_m, lateral = _leg_frame(legs, o.north_m, o.east_m)
        side = 1.0 if lateral >= 0.0 else -1.0
        offset = float(offset_draw) * (options.scenery_offset_m[1] - options.scenery_offset_m[0])
        offset += options.scenery_offset_m[0]
        if o.shape == "cylinder" and abs(s_m - s_deck) < 0.5 * deck.length_m + o.radius_m \
                and o.base_m + o.height_m >= deck.base_m:
            # A pillar: under the deck, across it (along its width, offset off the leg),
            # up to its bottom.
            across = offset / math.cos(yaw - math.atan2(leg[3] - leg[1], leg[2] - leg[0]))
            out.append(dataclasses.replace(o, north_m=dn - side * across * math.sin(yaw),
                                           east_m=de + side * across * math.cos(yaw),
                                           height_m=base - o.base_m))
            continue
        n, e = _on_leg(leg, s_m + float(shift) * options.deck_shift_m
                       + (2.0 * float(along_draw) - 1.0) * options.obstacle_jitter_m,
                       side * offset)
        out.append(dataclasses.replace(o, north_m=n, east_m=e))
    return out


def _post_variant(originals: list[Any], legs: list[tuple[float, float, float, float]],
                  rng: np.random.Generator, options: SweepOptions) -> list[Any]:
    """The posts of a run (module docstring): off their leg, after a corner, two in view."""
    obstacles = []
    for o in originals:
        jitter = rng.uniform(-1.0, 1.0, 2) * options.obstacle_jitter_m
        lateral_draw, corner_draw, place_draw = rng.uniform(0.0, 1.0, 3)
        if o.shape != "cylinder" or not legs:
            obstacles.append(dataclasses.replace(o, north_m=o.north_m + float(jitter[0]),
                                                 east_m=o.east_m + float(jitter[1])))
            continue
        # A post 0 - max_offset_m off its leg, either side; some within corner_range_m after
        # the corner the leg starts at (the turn swings the camera onto it late).
        leg, s_m, _ = _leg_frame(legs, o.north_m, o.east_m)
        length = math.hypot(leg[2] - leg[0], leg[3] - leg[1])
        lateral = (2.0 * lateral_draw - 1.0) * options.max_offset_m
        lo, hi = options.corner_range_m
        if corner_draw < options.corner_fraction and length > lo + 2.0 * o.radius_m:
            s_m = lo + place_draw * (min(hi, length - 2.0 * o.radius_m) - lo)
        else:
            s_m = min(max(s_m + float(jitter[0]), 0.0), length)
        n, e = _on_leg(leg, s_m, lateral)
        obstacles.append(dataclasses.replace(o, north_m=n, east_m=e))
    if originals and rng.uniform() < options.two_post_fraction:
        # Two posts in view at once: a second one 30 - 70 m beyond a post, on the other side.
        posts = [k for k, o in enumerate(obstacles) if o.shape == "cylinder"]
        if posts and legs:
            first = obstacles[posts[int(rng.integers(len(posts)))]]
            leg, s_m, lateral = _leg_frame(legs, first.north_m, first.east_m)
            other = -math.copysign(float(rng.uniform(0.0, options.max_offset_m)), lateral)
            n, e = _on_leg(leg, s_m + float(rng.uniform(30.0, 70.0)), other)
            obstacles.append(dataclasses.replace(first, north_m=n, east_m=e))
    return obstacles


def randomised_scenario(scenario: Scenario, index: int, options: SweepOptions) -> Scenario:
    """Run `index`'s variant of `scenario` (module docstring); deterministic in the index."""
    rng = np.random.default_rng([options.base_seed, index])
    ac = scenario.aircraft
    heading = math.radians(ac.heading_deg)
    along, side = rng.uniform(-1.0, 1.0, 2) * options.start_jitter_m
    floor = scenario.parameters.get("AIRSPEED_MIN", 18.0) + options.airspeed_margin_mps
    airspeed = float(rng.uniform(floor, max(floor, options.max_airspeed_mps)))
    aircraft = dataclasses.replace(
        ac, north_m=ac.north_m + along * math.cos(heading) - side * math.sin(heading),
        east_m=ac.east_m + along * math.sin(heading) + side * math.cos(heading),
        heading_deg=ac.heading_deg + float(rng.uniform(-1.0, 1.0)) * options.heading_jitter_deg,
        airspeed_mps=airspeed)
    legs = mission_legs(scenario)
    if legs and any(_overhead(o) for o in scenario.obstacles):
        obstacles = _overpass_variant(scenario.obstacles, legs, rng, options)
    else:
        obstacles = _post_variant(scenario.obstacles, legs, rng, options)
    wind = WindConfig(speed_mps=float(rng.uniform(0.0, options.max_wind_mps)),
                      from_deg=float(rng.uniform(0.0, 360.0)),
                      gusts="moderate" if rng.uniform() < 0.5 else "light")
    lo_s, hi_s = options.video_delay_s
    link = dataclasses.replace(scenario.link, video_delay_s=float(rng.uniform(lo_s, hi_s)),
                               video_jitter_s=options.video_jitter_s,
                               frame_drop=options.frame_drop)
    gcs = scenario.gcs if scenario.gcs is not None else GcsConfig()
    if options.gains:
        gcs = dataclasses.replace(gcs, gains={**gcs.gains, **options.gains})
    return dataclasses.replace(scenario, aircraft=aircraft, obstacles=obstacles, wind=wind,
                               link=link, gcs=gcs, seed=int(rng.integers(0, 2**31)),
                               name=f"{scenario.name}-{index:03d}")


def waypoints_due(scenario: Scenario, duration_s: float, margin_s: float) -> int:
    """How many waypoints the mission reaches within duration_s: each leg flown at its
    ground speed, the airspeed in the scenario's steady wind (the wind triangle,
    `guidance.wind_turns.ground_speed_on_course_mps`; gusts average out), and each corner
    at the autopilot's roll limit (`corner_time_s`). None is due in a wind at least as
    strong as the airspeed (some course cannot be held)."""
    airspeed = scenario.aircraft.airspeed_mps
    wind_mps = scenario.wind.speed_mps
    wind_to_rad = math.radians(scenario.wind.from_deg) + math.pi
    if wind_mps >= airspeed:
        return 0
    roll_limit = scenario.parameter_table().roll_limit_rad
    n, e = scenario.aircraft.north_m, scenario.aircraft.east_m
    elapsed_s, due = 0.0, 0
    previous: float | None = None
    for wp in scenario.waypoints:
        leg_m = math.hypot(wp.north_m - n, wp.east_m - e)
        if leg_m > 0.0:
            # Positive for every course while w < V_a: sqrt(V^2 - w^2 sin^2) > w |cos|.
            course = math.atan2(wp.east_m - e, wp.north_m - n)
            if previous is not None:
                elapsed_s += corner_time_s(airspeed, math.remainder(course - previous,
                                                                    math.tau), roll_limit)
            elapsed_s += leg_m / ground_speed_on_course_mps(airspeed, wind_mps,
                                                            wind_to_rad - course)
            previous = course
        n, e = wp.north_m, wp.east_m
        if elapsed_s + margin_s > duration_s:
            break
        due += 1
    return due


def corner_time_s(airspeed_mps: float, turn_rad: float, roll_limit_rad: float) -> float:
    """The time a turn of turn_rad at a waypoint costs against flying its two legs straight.

    The autopilot turns at the roll limit from about the waypoint (the examples' WP_RADIUS
    of 15 m starts the turn that much early, and the roll-in loses about as much), on a
    circle of radius r = V^2 / (g tan(phi_max)): the turn flies r |dchi| for r sin|dchi|
    along the new leg and ends r (1 - cos dchi) outside it. It rejoins the leg by an S of
    two arcs of theta, 2 r (1 - cos theta) = r (1 - cos dchi), which flies 2 r theta for
    2 r sin theta. The cost is (|dchi| - sin|dchi| + 2 (theta - sin theta)) r / V: 0.93 r / V
    at a right angle, 1.96 s at 20.6 m/s and 45 deg. Flown without obstacles, 29
    single_obstacles sweep runs (20-28 m/s, 0-6 m/s of wind, gusts) overshot their corners
    by about r and reached the fourth waypoint 1.3-10.6 s after the straight legs' time;
    after their three corners' cost, 4.7 s at most, inside `SweepOptions.due_margin_s`.
    """
    turn = min(abs(turn_rad), math.pi)
    radius = flyable_radius_m(airspeed_mps, 0.0, roll_limit_rad)
    theta = math.acos(0.5 * (1.0 + math.cos(turn)))
    return (turn - math.sin(turn) + 2.0 * (theta - math.sin(theta))) * radius / airspeed_mps


def detour_cap_s(airspeed_mps: float, roll_limit_rad: float) -> float:
    """The most one avoidance event may excuse (`flighttest.detour_time`): one turn circle at
    the roll limit in still air, 2 pi R / V with R = V^2 / (g tan phi_max) (seed 4.1,
    `guidance.wind_turns.flyable_radius_m`)."""
    return 2.0 * math.pi * flyable_radius_m(airspeed_mps, 0.0, roll_limit_rad) / airspeed_mps


def _gains(scenario: Scenario) -> dict[str, Any]:
    """The scenario's behaviour gains as configured (empty without a [gcs] table)."""
    return dict(scenario.gcs.gains) if scenario.gcs is not None else {}


def criteria_for(scenario: Scenario, options: SweepOptions, waypoints: int) -> Any:
    """The `flighttest.flight_harness.SafetyCriteria` a run of `scenario` is judged by: the sweep's
    required clearance and floor, else the scenario's [success], else half the behaviour's
    safety_margin_m (8 m by default) and 10 m."""
    from flighttest.flight_harness import SafetyCriteria

    success = scenario.success
    gains = _gains(scenario)
    required = options.required_clearance_m
    if required is None:
        required = success.required_clearance_m
    if required is None:
        required = 0.5 * float(gains.get("safety_margin_m", 8.0))
    floor = options.ground_floor_m if options.ground_floor_m is not None \
        else success.ground_floor_m
    return SafetyCriteria(required_clearance_m=required, ground_floor_m=floor,
                          waypoints_due=waypoints)


def run_one(task: tuple[Scenario, SweepOptions, str | None]) -> dict[str, Any]:
    """One sweep run (a Dask task): the flight's figures, its success and the causes of a
    failure (`flighttest.flight_harness.failure_causes`). With a report root, the run's report
    folder (report.json, ground track, estimates, camera snapshot) is written under it."""
    from flighttest.flight_harness import failure_causes, fly_in_process

    scenario, options, report_root = task
    duration = scenario.duration_s if options.duration_s is None else options.duration_s
    report_dir = None if report_root is None else Path(report_root) / scenario.name
    try:
        result = fly_in_process(scenario, duration_s=duration, report_dir=report_dir,
                                plots=report_dir is not None)
    except ValueError as exc:
        return {"name": scenario.name, "error": str(exc), "success": False,
                "failures": [f"error: {exc}"]}
    rep = result.report
    cap_s = detour_cap_s(scenario.aircraft.airspeed_mps,
                         math.radians(AvoidanceGains(_gains(scenario)).values["roll_limit_deg"]))
    truth = result.truth
    detour_s = detour_time_s(truth["time_s"], truth["north_m"], truth["east_m"],
                             [p["time_s"] for p in rep["waypoint_passes"]],
                             [(wp.north_m, wp.east_m) for wp in scenario.waypoints],
                             rep["avoidance_events"], cap_s)
    due = waypoints_due(scenario, duration - detour_s, options.due_margin_s)
    criteria = criteria_for(scenario, options, due)
    causes = failure_causes(rep, criteria)
    return {
        "name": scenario.name, "seed": scenario.seed, "collided": rep["collided"],
        "min_clearance_m": rep["min_clearance_m"], "min_altitude_m": rep["min_altitude_m"],
        "required_clearance_m": criteria.required_clearance_m,
        "waypoints_reached": rep["waypoints_reached"], "waypoints_due": due,
        "detour_time_s": detour_s,
        "success": not causes, "failures": causes,
        "avoidance_events": len(rep["avoidance_events"]),
        "range_rmse_m": rep["range_rmse_m"], "bearing_rmse_rad": rep["bearing_rmse_rad"],
        "nees_mean": rep["nees_mean"], "nonfinite_values_sent": rep["nonfinite_values_sent"],
        "setpoint_rate_hz": rep["setpoint_rate_hz"],
        "loop_latency_ms_p99": rep["loop_latency_ms_p99"], "wall_time_s": rep["wall_time_s"],
        "airspeed_mps": scenario.aircraft.airspeed_mps,
        "wind_mps": scenario.wind.speed_mps, "video_delay_s": scenario.link.video_delay_s,
        "report_dir": None if report_dir is None else str(report_dir),
    }


KEEP_LOWEST = 5
"""Report folders kept besides the failed runs': those of the lowest-clearance runs."""


def summarise(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Success rate, collisions, the clearance distribution and the worst runs of a sweep."""
    clearances = np.array([r["min_clearance_m"] for r in results
                           if r.get("min_clearance_m") is not None], dtype=float)

    def pct(values: np.ndarray, q: float) -> float | None:
        return float(np.percentile(values, q)) if values.size else None

    def mean_of(key: str) -> float | None:
        vals = [r[key] for r in results if r.get(key) is not None]
        return float(np.mean(vals)) if vals else None

    def max_of(key: str) -> float | None:
        vals = [r[key] for r in results if r.get(key) is not None]
        return float(np.max(vals)) if vals else None

    successes = sum(1 for r in results if r.get("success"))
    ranked = sorted((r for r in results if r.get("min_clearance_m") is not None),
                    key=lambda r: r["min_clearance_m"])
    return {
        "runs": len(results), "successes": successes,
        "success_rate": successes / len(results) if results else None,
        "collisions": sum(1 for r in results if r.get("collided")),
        "errors": sum(1 for r in results if "error" in r),
        "min_clearance_m": {"min": pct(clearances, 0), "p1": pct(clearances, 1),
                            "p5": pct(clearances, 5), "p50": pct(clearances, 50),
                            "p95": pct(clearances, 95), "max": pct(clearances, 100)},
        "worst_runs": [{"name": r.get("name"), "min_clearance_m": r["min_clearance_m"],
                        "failures": r.get("failures", [])} for r in ranked[:KEEP_LOWEST]],
        "failed_runs": [{"name": r.get("name"), "failures": r.get("failures", [])}
                        for r in results if not r.get("success")],
        "range_rmse_m_mean": mean_of("range_rmse_m"),
        "range_rmse_m_max": max_of("range_rmse_m"),
        "bearing_rmse_rad_mean": mean_of("bearing_rmse_rad"),
        "nees_mean_mean": mean_of("nees_mean"),
        "loop_latency_ms_p99_mean": mean_of("loop_latency_ms_p99"),
        "wall_time_s_mean": mean_of("wall_time_s"),
    }


def prune_report_dirs(results: list[dict[str, Any]], keep_lowest: int = KEEP_LOWEST) -> None:
    """Delete the report folders of the runs that succeeded, except the keep_lowest runs of
    least clearance; the survivors' paths stay in the results, the others become None."""
    ranked = sorted((r for r in results if r.get("min_clearance_m") is not None),
                    key=lambda r: r["min_clearance_m"])
    keep = {r["name"] for r in ranked[:keep_lowest]} | {
        r["name"] for r in results if not r.get("success")}
    for r in results:
        path = r.get("report_dir")
        if path is not None and r["name"] not in keep:
            shutil.rmtree(path, ignore_errors=True)
            r["report_dir"] = None


def sweep(scenario: Scenario, options: SweepOptions, *, scheduler: str | None = None,
          workers: int = 2, runs_file: Path | None = None, report_root: Path | None = None,
          quiet: bool = True) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Fly the sweep; (summary, per-run results). With runs_file, every finished run is
    appended to it as one JSON line at once (``summarise`` of a partial file is valid).
    With report_root, the report folders of the failed and the lowest-clearance runs are
    kept under it (`prune_report_dirs`). Not `quiet`: a progress bar on a terminal
    (gcs.progress)."""
    root = None if report_root is None else str(report_root)
    tasks = [(randomised_scenario(scenario, i, options), options, root)
             for i in options.indices or range(options.runs)]

    with progress_bar(len(tasks), f"sweep {scenario.name}", quiet) as bar:
        def record(index: int, result: Any) -> None:
            bar.update(1)
            if runs_file is not None:
                with runs_file.open("a", encoding="utf-8") as fh:
                    fh.write(json.dumps({"index": index, **result}) + "\n")

        results = map_tasks(run_one, tasks, scheduler=scheduler, workers=workers,
                            on_result=record)
    if report_root is not None:
        prune_report_dirs(results)
    return summarise(results), results


def parse_gain(text: str) -> tuple[str, float]:
    """NAME=VALUE of ``--gain`` (ValueError naming the problem)."""
    name, sep, value = text.partition("=")
    if not sep or not name.strip():
        raise ValueError(f"--gain expects NAME=VALUE, got {text!r}")
    try:
        number = float(value)
    except ValueError:
        raise ValueError(f"--gain {name}: expected a number, got {value!r}") from None
    if not math.isfinite(number):
        raise ValueError(f"--gain {name}: must be finite, got {value!r}")
    return name.strip(), number


def handle_sweep(args: argparse.Namespace, scenario: Scenario) -> int:
    """`gcs sweep` of an avoidance scenario (module docstring); the exit status. BadInput on
    bad gains, a bad [gcs] table or a scenario without a front camera."""
    try:
        gains = dict(parse_gain(g) for g in args.gain)
        options = SweepOptions(runs=args.runs, duration_s=args.duration, gains=gains,
                               max_wind_mps=8.0 if args.max_wind is None else args.max_wind,
                               base_seed=args.seed,
                               required_clearance_m=args.required_clearance,
                               ground_floor_m=args.ground_floor,
                               indices=tuple(args.index))
        # Bad gains and a bad [gcs] table fail here, before any worker starts.
        create_behaviour(randomised_scenario(scenario, 0, options).gcs or GcsConfig())
        if scenario.camera is None or not scenario.camera.front.enabled:
            raise ValueError(f"{args.scenario}: no enabled [camera.front]")
    except ValueError as exc:
        raise BadInput(str(exc)) from None
    workers = args.workers if args.workers is not None else max(1, os.cpu_count() or 1)
    runs_file = None
    if args.report_dir is not None:
        args.report_dir.mkdir(parents=True, exist_ok=True)
        runs_file = args.report_dir / "runs.jsonl"
        runs_file.unlink(missing_ok=True)
    summary, results = sweep(scenario, options, scheduler=args.scheduler, workers=workers,
                             runs_file=runs_file, quiet=args.json,
                             report_root=None if args.report_dir is None
                             else args.report_dir / "runs")
    summary = {"scenario": scenario.name, "duration_s": args.duration or scenario.duration_s,
               "gains_override": gains, **summary}
    if args.report_dir is not None:
        args.report_dir.mkdir(parents=True, exist_ok=True)
        (args.report_dir / "sweep.json").write_text(
            json.dumps({"summary": summary, "runs": results}, indent=2) + "\n", encoding="utf-8")
    c = summary["min_clearance_m"]

    def fmt(v: float | None) -> str:
        return "-" if v is None else f"{v:.1f}"

    print(f"sweep {scenario.name}: {summary['successes']}/{summary['runs']} succeeded "
          f"({100.0 * (summary['success_rate'] or 0.0):.1f} %), {summary['collisions']} "
          f"collisions, {summary['errors']} errors")
    print(f"min clearance (m): min {fmt(c['min'])}, p1 {fmt(c['p1'])}, p5 {fmt(c['p5'])}, "
          f"p50 {fmt(c['p50'])}, p95 {fmt(c['p95'])}, max {fmt(c['max'])}")
    for r in results:
        if not r.get("success"):
            where = f" (report: {r['report_dir']})" if r.get("report_dir") else ""
            print(f"FAILED {r['name']}: {'; '.join(r.get('failures', []))}{where}")
    kept = [r for r in results if r.get("success") and r.get("report_dir")]
    if kept:
        print("lowest clearance: " + ", ".join(
            f"{r['name']} {r['min_clearance_m']:.2f} m ({r['report_dir']})" for r in kept))
    if args.json:
        print(json.dumps(summary))
    sys.stdout.flush()
    return EXIT_OK if summary["errors"] == 0 else EXIT_FAILED
