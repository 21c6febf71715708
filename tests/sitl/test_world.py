"""World geometry: exact distances and sphere collisions, incl. flying under an overpass."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sitl.world import Box, Cylinder, Target, World

coord = st.floats(-200.0, 200.0, allow_nan=False)


def test_cylinder_distance_outside_side_top_and_corner() -> None:
    cyl = Cylinder(10.0, 0.0, radius_m=5.0, height_m=20.0)
    pts = np.array([[10.0, 15.0, -10.0], [10.0, 0.0, -30.0], [10.0, 8.0, -24.0], [10, 0, -10]])
    d = cyl.signed_distance_m(pts)
    assert d == pytest.approx([10.0, 10.0, 5.0, -5.0])


def test_box_distance_respects_yaw() -> None:
    box = Box(0.0, 0.0, length_m=40.0, width_m=10.0, yaw_rad=math.pi / 2, height_m=10.0)
    # Yawed to the east, the long side runs east-west: 25 m east is 5 m past its end.
    assert box.signed_distance_m(np.array([0.0, 25.0, -5.0]))[0] == pytest.approx(5.0)
    assert box.signed_distance_m(np.array([25.0, 0.0, -5.0]))[0] == pytest.approx(20.0)


@settings(max_examples=100, deadline=None)
@given(coord, coord, st.floats(-60.0, 5.0), st.floats(0.0, 2 * math.pi))
def test_box_distance_matches_dense_surface_sampling(
    n: float, e: float, d: float, yaw: float
) -> None:
    box = Box(3.0, -4.0, length_m=30.0, width_m=12.0, yaw_rad=yaw, height_m=25.0, base_m=5.0)
    sdf = box.signed_distance_m(np.array([n, e, d]))[0]
    local = box.to_local(np.array([[n, e, d]]))[0]
    half = np.array([15.0, 6.0, 12.5])
    # Nearest point of a box from outside is the coordinate-wise clamp.
    if np.any(np.abs(local) > half):
        assert sdf == pytest.approx(np.linalg.norm(local - np.clip(local, -half, half)))
    else:
        assert sdf == pytest.approx(-np.min(half - np.abs(local)))


def test_overpass_flying_under_is_not_a_collision() -> None:
    deck = Box(0.0, 0.0, length_m=20.0, width_m=60.0, yaw_rad=0.0, height_m=5.0, base_m=15.0)
    world = World(obstacles=(deck,))
    radius = 1.0
    assert not world.collides(np.array([0.0, 0.0, -10.0]), radius)
    assert world.collides(np.array([0.0, 0.0, -14.5]), radius)
    assert world.collides(np.array([0.0, 0.0, -17.0]), radius)
    assert not world.collides(np.array([0.0, 0.0, -21.5]), radius)


def test_collision_uses_sphere_radius_against_cylinder_and_ground() -> None:
    world = World(obstacles=(Cylinder(0.0, 0.0, 5.0, 30.0),))
    assert world.collides(np.array([0.0, 5.9, -10.0]), 1.0)
    assert not world.collides(np.array([0.0, 6.1, -10.0]), 1.0)
    assert world.collides(np.array([50.0, 0.0, -0.5]), 1.0)
    assert not world.collides(np.array([50.0, 0.0, -0.5]), 1.0, include_ground=False)


def test_clearance_is_distance_to_nearest_obstacle() -> None:
    world = World(obstacles=(Cylinder(0.0, 0.0, 5.0, 30.0), Box(100.0, 0.0, 10, 10, 0.0, 30)))
    c = world.clearance_m(np.array([[0.0, 20.0, -10.0], [80.0, 0.0, -10.0]]))
    assert c == pytest.approx([15.0, 15.0])
    assert World().clearance_m(np.zeros(3))[0] == math.inf


def test_moving_target_drives_straight_and_follows_waypoints() -> None:
    straight = Target(0.0, 0.0, velocity_north_mps=3.0, velocity_east_mps=4.0)
    assert straight.position_ne(2.0) == pytest.approx((6.0, 8.0))
    square = Target(0.0, 0.0, velocity_north_mps=5.0, waypoints_ne=((100.0, 0.0), (100.0, 100.0)))
    assert square.position_ne(10.0) == pytest.approx((50.0, 0.0))
    assert square.position_ne(30.0) == pytest.approx((100.0, 50.0))
    perimeter = 200.0 + math.hypot(100.0, 100.0)
    assert square.position_ne(perimeter / 5.0 + 10.0) == pytest.approx((50.0, 0.0))
    stop = Target(0.0, 0.0, velocity_east_mps=5.0, waypoints_ne=((0.0, 50.0),), loop=False)
    assert stop.position_ne(100.0) == pytest.approx((0.0, 50.0))


@pytest.mark.parametrize(
    ("factory", "field"),
    [
        (lambda: Cylinder(0, 0, -1.0, 10), "radius_m"),
        (lambda: Cylinder(0, 0, 1.0, 10, base_m=-2.0), "base_m"),
        (lambda: Box(0, 0, 10, 0.0, 0.0, 10), "width_m"),
        (lambda: Box(0, 0, 10, 10, float("nan"), 10), "yaw_rad"),
        (lambda: Target(0, 0, size_m=0.0), "size_m"),
        (lambda: Cylinder(0, 0, 1.0, 10, color="purple"), "color"),  # type: ignore[arg-type]
    ],
)
def test_bad_geometry_is_refused_by_name(factory, field: str) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ValueError, match=field):
        factory()


def test_world_config_builds_world_with_obstacles_city_and_targets() -> None:
    from sitl.world_config import (
        CityConfig,
        ObstacleConfig,
        OriginConfig,
        TargetConfig,
        WaypointConfig,
        WorldConfig,
    )

    cfg = WorldConfig(
        obstacles=[ObstacleConfig(shape="box", north_m=5.0, yaw_deg=90.0, base_m=10.0)],
        targets=[TargetConfig(north_m=1.0, velocity_east_mps=2.0,
                              waypoints=[WaypointConfig(1.0, 50.0)])],
        city=CityConfig(blocks_north=2, blocks_east=3, origin=OriginConfig(100.0, 0.0)),
    )
    world = cfg.to_world()
    assert len(world.obstacles) == 1 + 6
    first = world.obstacles[0]
    assert isinstance(first, Box) and first.yaw_rad == pytest.approx(math.pi / 2)
    assert world.targets[0].position_ne(5.0) == pytest.approx((1.0, 10.0))
    assert cfg.camera.side.to_spec().depression_rad == pytest.approx(math.radians(30.0))
    assert cfg.camera.side.to_spec().azimuth_rad == pytest.approx(math.pi / 2)


@pytest.mark.parametrize(
    ("factory", "field"),
    [
        ("ObstacleConfig(shape='cone')", "obstacles.shape"),
        ("ObstacleConfig(radius_m=0.0)", "obstacles.radius_m"),
        ("ObstacleConfig(shape='box', width_m=-1.0)", "obstacles.width_m"),
        ("TargetConfig(size_m=-2.0)", "targets.size_m"),
        ("CityConfig(street_width_m=0.0)", "city.street_width_m"),
        ("CityConfig(blocks_north=-1)", "city.blocks_north"),
        ("CameraConfig(hfov_deg=200.0)", "camera.hfov_deg"),
        ("CameraConfig(jpeg_quality=0)", "camera.jpeg_quality"),
        ("CameraConfig(depression_deg=95.0)", "camera.depression_deg"),
        ("LaserConfig(rate_hz=0.0)", "laser.rate_hz"),
        ("LaserConfig(noise_m=-0.1)", "laser.noise_m"),
        ("LaserConfig(mount='tripod')", "laser.mount"),
        ("LaserConfig(gimbal_sweep_deg=-1.0)", "laser.gimbal_sweep_deg"),
        ("LaserConfig(gimbal_pan_limit_deg=120.0)", "laser.gimbal_pan_limit_deg"),
        ("LinkConfig(frame_drop=1.5)", "link.frame_drop"),
        ("LinkConfig(video_delay_s=-0.33)", "link.video_delay_s"),
    ],
)
def test_world_config_refuses_bad_values_by_name(factory: str, field: str) -> None:
    import sitl.world_config as wc

    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        eval(factory, vars(wc))


def test_world_sections_load_from_toml_with_the_scenario_loader() -> None:
    import tomllib

    from sitl.scenario import load_dataclass
    from sitl.world_config import WorldConfig

    doc = tomllib.loads(
        """
        [[obstacles]]
        shape = "box"
        north_m = 200.0
        length_m = 10.0
        width_m = 60.0
        yaw_deg = 30.0
        height_m = 5.0
        base_m = 15.0
        [[targets]]
        north_m = 50.0
        velocity_east_mps = 2.0
        waypoints = [{north_m = 50.0, east_m = 100.0}]
        [city]
        blocks_north = 3
        blocks_east = 2
        origin = {north_m = 300.0, east_m = -50.0}
        [camera.side]
        enabled = true
        """
    )
    cfg = load_dataclass(WorldConfig, doc)
    assert len(cfg.to_world().obstacles) == 7
    # A side section that only enables the camera keeps the seed's mount (4.2).
    assert cfg.camera.side.enabled and cfg.camera.side.depression_deg == 30.0
    assert cfg.camera.side.azimuth_deg == 90.0 and cfg.camera.front.azimuth_deg == 0.0
    with pytest.raises(ValueError, match=r"laser\.rate_hz"):
        load_dataclass(WorldConfig, {"laser": {"rate_hz": -1.0}})
