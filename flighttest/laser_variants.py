"""Randomised variants of the laser examples (issue 16) and the judgement of one flight.

A variant is what a user of `building`, `city_laser` or `rrt_city` would change, drawn from
`numpy.random.default_rng([base_seed, index])`:

- the world: the building moved 250-400 m north and up to 20 m either side of the path
  (`building`); a new city seed (`city_laser`, `rrt_city`), and in `rrt_city` the known
  block moved 220-280 m north and the hidden building 380-440 m north, each up to 25 m east
  or west;
- the start: up to 20 m east or west and 10 m north or south, heading +-30 deg off the
  example's;
- the goal: the last waypoint up to 50 m (`building`), 40 m (`city_laser`) or 20 m
  (`rrt_city`, every waypoint) east or west;
- wind 0-8 m/s from any direction, gusts none, light or moderate (the kinematic model flies
  in `sitl.wind`'s field);
- the laser: range noise 0.05-0.5 m (1-sigma) and 0-10 % of readings lost on the link;
- the upload: 0.5-2 s of sim time from plan to mission applied, plus 0-0.15 s per item;
- the behaviour's own random seed (`rrt`).

`fly_variant` flies one with `flighttest.laser_flight.fly_laser_behaviour` (the daemon's one
upload at a time) and judges it (`LaserSafety`): the wing-span sphere never touches an
obstacle and keeps `required_clearance_m` (half the behaviour's clearance margin:
``replan_clearance_m`` of laser_reactive, ``threat_clearance_m`` of scanning, ``margin_m``
of rrt), every number uploaded is finite, and the goal is reached when it is due: only in
`rrt_city`, the one example whose mission as shipped reaches its goal in its duration, and
only when the straight path at the worst ground speed (airspeed less wind) with 30 % for
detours fits the flight's duration (`building` ends 975 m along a 1200 m leg by design;
`city_laser`'s scanning orbits leave it short of its goal as shipped).

Each run also says whether its steady wind lies inside the turn envelope of the behaviour's
radius R (`turn_envelope_wind_mps`): the examples' R = 30 m at 13 m/s and 40 deg of bank
hold a ground circle only up to about 2.7 m/s of wind, and the summary counts those runs
apart.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from flighttest.laser_flight import LaserFlight, fly_laser_behaviour
from flighttest.prior_map import prior_map
from flighttest.scenario import FlightScenario
from gcs.behaviours import PriorMapUser, create_behaviour
from gcs.behaviours.interface import DistanceObservation
from gcs.behaviours.laser_mission import LaserMissionBehaviour
from gcs.link import MissionItemInt
from sitl.scenario import WindConfig

LASER_EXAMPLES = ("building", "city_laser", "rrt_city")
# The gain that sets each behaviour's clearance margin, and its default.
_MARGIN_GAIN = {"laser_reactive": ("replan_clearance_m", 10.0),
                "scanning": ("threat_clearance_m", 12.0), "rrt": ("margin_m", 12.0)}
_GOAL_DUE = {"rrt_city"}
_G_MPS2 = 9.80665
_DETOUR_FACTOR = 1.3
_GUSTS: tuple[Literal["none", "light", "moderate"], ...] = ("none", "light", "moderate")


@dataclass(frozen=True)
class LaserVariant:
    """One randomised flight: the scenario and what the harness varies around it."""

    example: str
    index: int
    scenario: FlightScenario
    upload_delay_s: float
    upload_s_per_item: float
    dropout: float

    @property
    def name(self) -> str:
        return f"{self.example}-{self.index:04d}"


def randomised_laser_scenario(example: str, scenario: FlightScenario, index: int,
                              base_seed: int) -> LaserVariant:
    """Variant `index` of `example` (module docstring)."""
    if example not in LASER_EXAMPLES:
        raise ValueError(f"unknown laser example {example!r}; known: {', '.join(LASER_EXAMPLES)}")
    if scenario.laser is None or scenario.gcs is None:
        raise ValueError(f"scenario {scenario.name!r} needs [laser] and [gcs]")
    rng = np.random.default_rng([base_seed, index])
    seed = (base_seed * 100_003 + index) % 2**32
    ac = scenario.aircraft
    aircraft = dataclasses.replace(
        ac, north_m=ac.north_m + rng.uniform(-10.0, 10.0),
        east_m=ac.east_m + rng.uniform(-20.0, 20.0),
        heading_deg=ac.heading_deg + rng.uniform(-30.0, 30.0))
    obstacles = list(scenario.obstacles)
    waypoints = list(scenario.waypoints)
    city = scenario.city
    gains = dict(scenario.gcs.gains)
    if example == "building":
        obstacles[0] = dataclasses.replace(obstacles[0], north_m=rng.uniform(250.0, 400.0),
                                           east_m=obstacles[0].east_m + rng.uniform(-20.0, 20.0))
        waypoints[-1] = dataclasses.replace(waypoints[-1],
                                            east_m=waypoints[-1].east_m + rng.uniform(-50, 50))
    elif example == "city_laser":
        city = dataclasses.replace(city, seed=seed)
        waypoints[-1] = dataclasses.replace(waypoints[-1],
                                            east_m=waypoints[-1].east_m + rng.uniform(-40, 40))
    else:
        city = dataclasses.replace(city, seed=seed)
        block, hidden = obstacles[:2]
        obstacles[0] = dataclasses.replace(block, north_m=rng.uniform(220.0, 280.0),
                                           east_m=block.east_m + rng.uniform(-25.0, 25.0))
        obstacles[1] = dataclasses.replace(hidden, north_m=rng.uniform(380.0, 440.0),
                                           east_m=hidden.east_m + rng.uniform(-25.0, 25.0))
        shift = rng.uniform(-20.0, 20.0)
        waypoints = [dataclasses.replace(w, east_m=w.east_m + shift) for w in waypoints]
        gains["seed"] = float(seed % 10_000)
    wind = WindConfig(speed_mps=float(rng.uniform(0.0, 8.0)),
                      from_deg=float(rng.uniform(-180.0, 180.0)),
                      gusts=_GUSTS[int(rng.integers(0, 3))])
    laser = dataclasses.replace(scenario.laser, noise_m=float(rng.uniform(0.05, 0.5)))
    gcs = dataclasses.replace(scenario.gcs, gains=gains)
    varied = dataclasses.replace(scenario, aircraft=aircraft, obstacles=obstacles,
                                 waypoints=waypoints, city=city, wind=wind, laser=laser,
                                 gcs=gcs, seed=seed)
    return LaserVariant(example, index, varied, upload_delay_s=float(rng.uniform(0.5, 2.0)),
                        upload_s_per_item=float(rng.uniform(0.0, 0.15)),
                        dropout=float(rng.uniform(0.0, 0.1)))


def required_clearance_m(scenario: FlightScenario) -> float:
    """Half the behaviour's clearance margin (its gain, else the behaviour's default)."""
    assert scenario.gcs is not None
    gain, default = _MARGIN_GAIN[scenario.gcs.behaviour]
    return 0.5 * float(scenario.gcs.gains.get(gain, default))


def turn_envelope_wind_mps(scenario: FlightScenario) -> float:
    """The steadiest wind in which the behaviour's circles of radius R can be held over the
    ground: flying downwind at V_a + w, a ground circle of radius R needs
    tan(phi) = (V_a + w)^2 / (g R) (coordinated turn, seed eq 4.5), so with the bank limit
    phi_max the wind may be at most sqrt(g R tan(phi_max)) - V_a. Beyond it the downwind
    half of every orbit and detour is flown wider than planned."""
    assert scenario.gcs is not None
    radius = float(scenario.gcs.gains.get("turn_radius_m", 30.0))
    phi = math.radians(float(scenario.parameters.get("ROLL_LIMIT_DEG", 45.0)))
    return math.sqrt(_G_MPS2 * radius * math.tan(phi)) - scenario.aircraft.airspeed_mps


def goal_due(example: str, scenario: FlightScenario) -> bool:
    """Must this flight reach its last waypoint (module docstring)?"""
    if example not in _GOAL_DUE:
        return False
    ac = scenario.aircraft
    pts = [(ac.north_m, ac.east_m), *((w.north_m, w.east_m) for w in scenario.waypoints)]
    length = sum(math.dist(a, b) for a, b in itertools.pairwise(pts))
    ground = ac.airspeed_mps - scenario.wind.speed_mps
    return ground > 0.0 and _DETOUR_FACTOR * length / ground <= scenario.duration_s


class _Recorder:
    """The behaviour, with every mission it hands over checked for non-finite numbers."""

    def __init__(self, inner: LaserMissionBehaviour) -> None:
        self.inner = inner
        self.plans = 0
        self.nonfinite = 0

    def mission_downloaded(self, items: list[MissionItemInt]) -> None:
        self.inner.mission_downloaded(items)

    def observe_distance(self, obs: DistanceObservation) -> None:
        self.inner.observe_distance(obs)

    def take_mission(self) -> list[MissionItemInt] | None:
        plan = self.inner.take_mission()
        if plan is not None:
            self.plans += 1
            values = [v for i in plan for v in (i.param1, i.param2, i.param3, i.param4, i.z)]
            if not all(math.isfinite(float(v)) for v in values):
                self.nonfinite += 1
        return plan

    def mission_result(self, error: str | None) -> None:
        self.inner.mission_result(error)


def fly_variant(variant: LaserVariant) -> dict[str, Any]:
    """Fly one variant and judge it: the run's figures and its failure causes (empty:
    success)."""
    scenario = variant.scenario
    assert scenario.gcs is not None
    behaviour = create_behaviour(scenario.gcs)
    assert isinstance(behaviour, LaserMissionBehaviour)
    if isinstance(behaviour, PriorMapUser):  # as `gcs fly` hands the scenario's map over
        behaviour.use_prior_map(prior_map(scenario))
    recorder = _Recorder(behaviour)
    flight: LaserFlight = fly_laser_behaviour(
        scenario, recorder, upload_delay_s=variant.upload_delay_s,
        upload_s_per_item=variant.upload_s_per_item, dropout=variant.dropout)
    required = required_clearance_m(scenario)
    goal = scenario.waypoints[-1]
    _, north, east, down = (float(v) for v in flight.track[-1])
    to_goal = math.hypot(north - goal.north_m, east - goal.east_m)
    ac = scenario.aircraft
    from_start = math.hypot(ac.north_m - goal.north_m, ac.east_m - goal.east_m)
    due = goal_due(variant.example, scenario)
    # Within the loiter the mission ends in (the behaviour's turn radius, 30 m) plus 2 m.
    reached = to_goal <= 32.0 or bool(np.any(np.hypot(flight.track[:, 1] - goal.north_m,
                                                      flight.track[:, 2] - goal.east_m) <= 32.0))
    finite_track = bool(np.all(np.isfinite(flight.track)))
    causes = []
    if flight.collided:
        causes.append(f"contact with obstacle {flight.hit_obstacle} at {flight.flown_s:.1f} s"
                      + (" (never seen by the beam)" if flight.hit_unseen else ""))
    elif flight.min_clearance_m < required:
        causes.append(f"clearance {flight.min_clearance_m:.2f} m < required {required:.2f} m")
    if recorder.nonfinite or not finite_track or not math.isfinite(flight.min_clearance_m):
        causes.append(f"non-finite values ({recorder.nonfinite} plans)")
    if due and not reached and not flight.collided:
        causes.append(f"goal not reached ({to_goal:.0f} m short)")
    return {
        "name": variant.name, "example": variant.example, "index": variant.index,
        "seed": scenario.seed, "success": not causes, "failures": causes,
        "collided": flight.collided, "hit_unseen": flight.hit_unseen,
        "min_clearance_m": 0.0 if flight.collided else flight.min_clearance_m,
        "required_clearance_m": required, "goal_due": due, "reached_goal": reached,
        "progress": 1.0 - to_goal / max(from_start, 1e-9), "flown_s": flight.flown_s,
        "plans": recorder.plans, "wind_mps": scenario.wind.speed_mps,
        "wind_from_deg": scenario.wind.from_deg, "gusts": scenario.wind.gusts,
        "upload_delay_s": variant.upload_delay_s, "dropout": variant.dropout,
        "final_altitude_m": -down,
        "in_turn_envelope": scenario.wind.speed_mps <= turn_envelope_wind_mps(scenario),
    }


def summarise_laser(results: list[dict[str, Any]], worst: int = 5) -> dict[str, Any]:
    """Success rate, contacts, the clearance distribution (min, p1, p5, p50) and the worst
    runs (lowest clearance first) of one example's runs."""
    clear = np.array([r["min_clearance_m"] for r in results], dtype=float)

    def pct(q: float) -> float | None:
        return float(np.percentile(clear, q)) if clear.size else None

    ranked = sorted(results, key=lambda r: r["min_clearance_m"])
    inside = [r for r in results if r.get("in_turn_envelope")]
    failed = [r for r in results if not r["success"]]
    return {
        "runs": len(results), "successes": len(results) - len(failed),
        "success_rate": (len(results) - len(failed)) / len(results) if results else None,
        "contacts": sum(1 for r in results if r["collided"]),
        "clearance_m": {"min": float(clear.min()) if clear.size else None, "p1": pct(1.0),
                        "p5": pct(5.0), "p50": pct(50.0)},
        "required_clearance_m": results[0]["required_clearance_m"] if results else None,
        "goal_due": sum(1 for r in results if r["goal_due"]),
        "goal_reached_when_due": sum(1 for r in results if r["goal_due"] and r["reached_goal"]),
        "in_turn_envelope": {"runs": len(inside),
                             "successes": sum(1 for r in inside if r["success"]),
                             "contacts": sum(1 for r in inside if r["collided"])},
        "progress_mean": float(np.mean([r["progress"] for r in results])) if results else None,
        "worst_runs": [{"name": r["name"], "index": r["index"], "seed": r["seed"],
                        "min_clearance_m": r["min_clearance_m"], "failures": r["failures"]}
                       for r in ranked[:worst]],
        "failed_runs": [{"name": r["name"], "index": r["index"], "failures": r["failures"]}
                        for r in failed],
    }


__all__ = ["LASER_EXAMPLES", "LaserVariant", "fly_variant", "goal_due",
           "randomised_laser_scenario", "required_clearance_m", "summarise_laser",
           "turn_envelope_wind_mps"]
