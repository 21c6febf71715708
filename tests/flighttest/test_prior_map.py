"""The scenario-to-map adapter: the a priori map a flight test hands a behaviour."""

from __future__ import annotations

import pytest

from flighttest.prior_map import prior_map
from flighttest.scenario import load_flight_scenario
from guidance.obstacle_map import Circle, Rect
from tests.gcs.conftest import ROOT


def test_rrt_map_holds_the_city_and_only_the_known_obstacles() -> None:
    prior = prior_map(load_flight_scenario(ROOT / "examples/rrt_city.toml"))
    city_only = prior.footprints_at(35.0, 5.0, surveyed=0)
    with_box = prior.footprints_at(35.0, 5.0, surveyed=1)
    assert len(city_only) == 9 and len(with_box) == 10
    assert all(isinstance(o, Rect) for o in with_box)
    assert prior.footprints_at(80.0, 5.0, surveyed=0) == ()  # above every roof


def test_map_is_relative_to_home_below_the_start() -> None:
    scenario = load_flight_scenario(ROOT / "examples/rrt_city.toml")
    prior = prior_map(scenario)
    world = scenario.world()
    ac = scenario.aircraft
    assert len(prior.all_obstacles()) == len(world.obstacles)
    for known, truth in zip(prior.all_obstacles(), world.obstacles, strict=True):
        assert known.footprint.north_m == pytest.approx(truth.north_m - ac.north_m)
        assert known.footprint.east_m == pytest.approx(truth.east_m - ac.east_m)
        assert known.top_m == pytest.approx(truth.base_m + truth.height_m)
    assert prior.flight_levels_m == (ac.altitude_m, *(w.altitude_m for w in scenario.waypoints))


def test_a_negative_surveyed_count_is_refused() -> None:
    prior = prior_map(load_flight_scenario(ROOT / "examples/rrt_city.toml"))
    with pytest.raises(ValueError, match="surveyed"):
        prior.footprints_at(35.0, 5.0, surveyed=-1)
    assert isinstance(Circle(0.0, 0.0, 1.0), Circle)
