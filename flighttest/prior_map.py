"""The scenario's obstacles as the ground station's a priori map (`guidance.obstacle_map.PriorMap`),
relative to home (below the aircraft's start): what a flight test hands a behaviour that
plans through a known map or checks its guarantee against one.

The map holds the truth of the scenario, every [[obstacles]] entry (pop-ups included) and the
city: a planner trusts only the first ``known_obstacles`` of the surveyed ones
(`PriorMap.footprints_at`), while the scanning behaviour's vertical assumption is checked
against all of them, which is the check against truth the flight test reports.
"""

from __future__ import annotations

from guidance.obstacle_map import Circle, KnownObstacle, MapObstacle, PriorMap, Rect
from sitl.scenario import Scenario
from sitl.world import Box, Obstacle


def _known(ob: Obstacle, north0_m: float, east0_m: float) -> KnownObstacle:
    footprint: MapObstacle
    if isinstance(ob, Box):
        footprint = Rect(ob.north_m - north0_m, ob.east_m - east0_m, ob.length_m, ob.width_m,
                         ob.yaw_rad)
    else:
        footprint = Circle(ob.north_m - north0_m, ob.east_m - east0_m, ob.radius_m)
    return KnownObstacle(footprint, ob.base_m, ob.base_m + ob.height_m)


def prior_map(scenario: Scenario) -> PriorMap:
    """The scenario's world shifted to home (the start's north/east): [[obstacles]] in file
    order, the city's buildings, and the flight levels (start altitude, then waypoints)."""
    world = scenario.world()
    listed = len(scenario.obstacles)
    ac = scenario.aircraft
    known = [_known(ob, ac.north_m, ac.east_m) for ob in world.obstacles]
    return PriorMap(obstacles=tuple(known[:listed]), buildings=tuple(known[listed:]),
                    flight_levels_m=(ac.altitude_m, *(w.altitude_m for w in scenario.waypoints)))
