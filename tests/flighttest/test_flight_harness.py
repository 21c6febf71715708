"""The in-process flight harness's truth checks."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from flighttest.flight_harness import AIRCRAFT_RADIUS_M, sphere_truth
from sitl.world import Box, Cylinder, World

WORLDS = [
    World(),
    World(obstacles=(Cylinder(30.0, 0.0, 2.0, 40.0), Cylinder(-10.0, 15.0, 4.0, 25.0))),
    # An overpass deck (base above the ground) beside a post.
    World(obstacles=(Box(0.0, 0.0, 12.0, 30.0, 0.4, 3.0, base_m=8.0),
                     Cylinder(5.0, -8.0, 1.0, 30.0))),
]


@settings(max_examples=200, deadline=None)
@given(st.sampled_from(range(len(WORLDS))), st.floats(-40.0, 40.0), st.floats(-40.0, 40.0),
       st.floats(-45.0, 2.0), st.sampled_from([0.0, 0.5, AIRCRAFT_RADIUS_M, 6.0]))
def test_sphere_truth_is_the_worlds_clearance_and_collision_from_one_evaluation(
        world_index: int, north: float, east: float, down: float, radius: float) -> None:
    world = WORLDS[world_index]
    pos = np.array([north, east, down])
    clearance, collided = sphere_truth(world, pos, radius)
    assert collided == world.collides(pos, radius)
    if world.obstacles:
        # Bit for bit the clearance the flight recorded before (and the SITL reports).
        assert clearance == float(world.clearance_m(pos)[0]) - radius
    else:
        assert clearance == math.inf
