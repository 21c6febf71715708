"""The web view's geometry: a polar estimate's covariance carried to north/east, its
ellipse, the time to collision, the clearance to the true obstacles; and what it shows of a
behaviour's obstacle tracks and decision reason."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.behaviours import create_behaviour
from gcs.behaviours.scanning_behaviour import ScanningBehaviour
from gcs.behaviours.vision_avoidance import VisionAvoidance
from gcs.config_schema import GcsConfig
from gcs.pipeline import Pipeline, PipelineConfig
from gcs.vehicle_session import VehicleSession
from gcs.web.snapshot import (
    SceneObstacle,
    WebScene,
    behaviour_reason,
    covariance_ne,
    ellipse,
    estimates,
    time_to_collision_s,
)
from tests.gcs.laser_missions import home_item, waypoint_item
from tests.gcs.post_sightings import fly_past_posts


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


def _tracking_session() -> tuple[VehicleSession, VisionAvoidance]:
    """A single_obstacle behaviour in a pipeline whose tracker has followed two posts ahead
    (one 150 m off, one 400 m off) for 3 s of straight flight at 22 m/s."""
    behaviour = create_behaviour(GcsConfig(behaviour="single_obstacle", gains={
        "width_px": 320.0, "height_px": 240.0, "hfov_deg": 60.0, "obstacle_radius_m": 5.0}))
    assert isinstance(behaviour, VisionAvoidance)
    fly_past_posts(behaviour.tracker, [(400.0, 0.09, 0.0), (150.0, -0.05, 0.0)], 150)
    return VehicleSession(1, behaviour, Pipeline(PipelineConfig(), behaviour)), behaviour


def test_the_view_shows_each_track_with_its_filters_covariance_and_the_reason() -> None:
    session, behaviour = _tracking_session()
    covariances = behaviour.tracker.track_covariances()
    tracks = behaviour.tracker.tracks()
    assert len(tracks) == 2 and covariances.keys() == {t.track_id for t in tracks}
    shown = estimates(session, (0.0, 0.0, 0.0, 22.0))
    assert [e["source"] for e in shown] == ["track", "track"]  # no pipeline estimate yet
    for e, t in zip(shown, tracks, strict=True):
        assert e["id"] == t.track_id and e["range_m"] == pytest.approx(t.range_m, abs=0.01)
        cov = covariances[t.track_id]
        assert cov.shape == (2, 2) and cov[0, 0] == pytest.approx(t.range_std_m**2)
        np.testing.assert_allclose(e["covariance_rb"], cov, rtol=0.0, atol=1e-6)
        assert e["range_std_m"] == pytest.approx(t.range_std_m, abs=0.01)
    assert behaviour_reason(session.behaviour) == behaviour.reason == "no obstacle"
    assert behaviour_reason(object()) == ""


def test_the_tracks_covariances_are_a_read_only_snapshot() -> None:
    _, behaviour = _tracking_session()
    tracker = behaviour.tracker
    snapshot = tracker.track_covariances()
    before = {k: v.copy() for k, v in snapshot.items()}
    some = next(iter(snapshot.values()))
    with pytest.raises(ValueError, match="read-only"):
        some[0, 0] = 0.0
    snapshot.clear()
    again = tracker.track_covariances()
    assert again.keys() == before.keys()
    for k, v in before.items():
        np.testing.assert_array_equal(again[k], v)


def test_the_view_shows_the_scanning_behaviours_reason_for_its_path() -> None:
    behaviour = create_behaviour(GcsConfig(behaviour="scanning"))
    assert isinstance(behaviour, ScanningBehaviour)
    assert behaviour_reason(behaviour) == ""
    behaviour.mission_downloaded([home_item(), waypoint_item(600.0, 0.0)])
    assert behaviour_reason(behaviour) == behaviour.reason == "scanning path of the mission"
