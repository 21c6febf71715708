"""The web view's geometry: a polar estimate's covariance carried to north/east, its
ellipse, the time to collision, the clearance to the true obstacles."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.web.snapshot import (
    SceneObstacle,
    WebScene,
    covariance_ne,
    ellipse,
    time_to_collision_s,
)


@settings(max_examples=50, deadline=None)
@given(st.floats(5.0, 500.0), st.floats(-math.pi, math.pi), st.floats(0.1, 30.0),
       st.floats(1e-4, 0.05))
def test_covariance_matches_a_monte_carlo_of_the_polar_estimate(
        range_m: float, los_rad: float, range_std_m: float, bearing_std_rad: float) -> None:
    """First-order propagation is the covariance of the points themselves as the bearing noise
    goes to zero (r σθ small against r): compare with 20 000 samples."""
    rng = np.random.default_rng(1)
    r = range_m + range_std_m * rng.standard_normal(20000)
    t = los_rad + bearing_std_rad * rng.standard_normal(20000)
    sampled = np.cov(np.vstack([r * np.cos(t), r * np.sin(t)]))
    cov = covariance_ne(range_m, los_rad, np.diag([range_std_m**2, bearing_std_rad**2]))
    scale = max(range_std_m, range_m * bearing_std_rad) ** 2
    assert np.allclose(cov, sampled, atol=0.06 * scale)


def test_ellipse_axes_are_the_range_and_cross_range_sigmas() -> None:
    # Looking east (los 90 deg): range sigma 4 m along east, bearing sigma 0.01 rad at 200 m
    # = 2 m across (north).
    cov = covariance_ne(200.0, math.pi / 2, np.diag([16.0, 1e-4]))
    e = ellipse(cov, sigmas=2.0)
    assert e["major_m"] == pytest.approx(8.0) and e["minor_m"] == pytest.approx(4.0)
    assert abs(math.sin(e["azimuth_rad"])) == pytest.approx(1.0)  # the major axis is east-west


def test_time_to_collision_is_range_over_closing_speed() -> None:
    assert time_to_collision_s(130.0, 0.0, 13.0) == pytest.approx(10.0)
    assert time_to_collision_s(130.0, math.radians(60.0), 13.0) == pytest.approx(20.0)
    assert time_to_collision_s(130.0, math.radians(120.0), 13.0) is None


def test_clearance_to_cylinders_and_boxes() -> None:
    scene = WebScene(0.0, 0.0, (), (
        SceneObstacle(100.0, 0.0, "cylinder", radius_m=5.0),
        SceneObstacle(0.0, 100.0, "box", length_m=20.0, width_m=10.0,
                      yaw_rad=math.pi / 2)))
    assert scene.clearance_m(100.0, 20.0) == pytest.approx(15.0)
    assert scene.clearance_m(100.0, 2.0) == pytest.approx(-3.0)  # inside
    # The box's length lies east-west (yaw 90 deg): its east face at 110, north face at 5.
    assert scene.clearance_m(0.0, 130.0) == pytest.approx(20.0)
    assert scene.clearance_m(25.0, 100.0) == pytest.approx(20.0)
    assert scene.clearance_m(0.0, 108.0) == pytest.approx(-2.0)
    assert WebScene(0.0, 0.0).clearance_m(0.0, 0.0) is None


def test_scene_reads_a_scenario_by_attribute() -> None:
    from sitl.scenario import load_scenario

    scenario = load_scenario("examples/single_obstacles.toml")
    scene = WebScene.from_scenario(scenario, -35.0, 149.0)
    assert len(scene.waypoints) == 4 and scene.waypoints[0] == (500.0, 0.0, 40.0)
    first = scene.obstacles[0]
    assert (first.north_m, first.east_m, first.radius_m) == (250.0, 0.0, 5.0)
    assert scene.as_json()["obstacles"][0]["shape"] == "cylinder"
