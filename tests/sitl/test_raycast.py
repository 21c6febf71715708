"""Ray casting: first hits agree with the exact signed distances of the shapes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sitl.raycast import GROUND_HIT, NO_HIT, cast_rays
from sitl.world import Box, Cylinder, World

WORLD = World(
    obstacles=(
        Cylinder(60.0, 0.0, 5.0, 40.0),
        Box(0.0, 60.0, 30.0, 10.0, 0.6, 25.0),
        Box(-50.0, -20.0, 20.0, 60.0, 0.0, 6.0, base_m=15.0),
        Cylinder(-20.0, 50.0, 8.0, 10.0, base_m=20.0),
    )
)


def test_horizontal_ray_hits_cylinder_front() -> None:
    hits = cast_rays(WORLD, np.array([0.0, 0.0, -10.0]), np.array([[1.0, 0.0, 0.0]]))
    assert hits.distance_m[0] == pytest.approx(55.0)
    assert hits.hit_index[0] == 0


def test_ray_under_overpass_deck_misses_it_and_over_it_hits() -> None:
    below = cast_rays(WORLD, np.array([-50.0, 50.0, -10.0]), np.array([[0.0, -1.0, 0.0]]))
    assert below.hit_index[0] == NO_HIT
    at_deck = cast_rays(WORLD, np.array([-50.0, 50.0, -17.0]), np.array([[0.0, -1.0, 0.0]]))
    assert at_deck.distance_m[0] == pytest.approx(40.0)


@pytest.mark.parametrize("pitch_deg", [-5.0, -20.0, -60.0, -90.0])
def test_pitched_down_ray_hits_ground_at_h_over_sin_pitch(pitch_deg: float) -> None:
    p = math.radians(pitch_deg)
    d = np.array([[math.cos(p), 0.0, -math.sin(p)]])
    hits = cast_rays(World(), np.array([0.0, 0.0, -40.0]), d)
    assert hits.hit_index[0] == GROUND_HIT
    assert hits.distance_m[0] == pytest.approx(40.0 / math.sin(-p))


def test_ray_from_inside_hits_at_zero_and_beyond_range_is_no_hit() -> None:
    inside = cast_rays(WORLD, np.array([60.0, 0.0, -10.0]), np.array([[0.0, 1.0, 0.0]]))
    assert inside.distance_m[0] == 0.0 and inside.hit_index[0] == 0
    far = cast_rays(WORLD, np.array([0.0, 0.0, -10.0]), np.array([[1.0, 0.0, 0.0]]), 50.0)
    assert far.hit_index[0] == NO_HIT and far.distance_m[0] == math.inf


@settings(max_examples=100, deadline=None)
@given(
    st.floats(-100, 100), st.floats(-100, 100), st.floats(-45, -1),
    st.floats(-math.pi, math.pi), st.floats(-1.2, 0.5),
)
def test_first_hit_is_on_a_surface_and_nothing_is_crossed_before(
    n: float, e: float, d: float, azimuth: float, elevation: float
) -> None:
    origin = np.array([n, e, d])
    if WORLD.clearance_m(origin)[0] <= 0.0:
        return
    direction = np.array(
        [math.cos(elevation) * math.cos(azimuth), math.cos(elevation) * math.sin(azimuth),
         -math.sin(elevation)]
    )
    hits = cast_rays(WORLD, origin, direction[None, :], max_range_m=400.0)
    t = hits.distance_m[0]
    span = t if math.isfinite(t) else 400.0
    samples = origin + np.linspace(0.0, span, 400, endpoint=False)[1:, None] * direction
    # Before the first hit the ray is outside every obstacle and above the ground.
    assert np.all(WORLD.clearance_m(samples) > -1e-6)
    assert np.all(WORLD.height_above_ground_m(samples) > -1e-6)
    if hits.hit_index[0] >= 0:
        ob = WORLD.obstacles[int(hits.hit_index[0])]
        assert abs(ob.signed_distance_m(origin + t * direction)[0]) < 1e-6
    elif hits.hit_index[0] == GROUND_HIT:
        assert (origin + t * direction)[2] == pytest.approx(0.0, abs=1e-9)


def test_bad_rays_are_refused() -> None:
    with pytest.raises(ValueError, match="non-zero"):
        cast_rays(WORLD, np.zeros(3), np.zeros((1, 3)))
    with pytest.raises(ValueError, match="finite"):
        cast_rays(WORLD, np.array([np.nan, 0, 0]), np.ones((1, 3)))
    with pytest.raises(ValueError, match="max_range_m"):
        cast_rays(WORLD, np.zeros(3), np.ones((1, 3)), max_range_m=0.0)
