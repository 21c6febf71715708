"""Turn anticipation on the 6-DOF in wind: ArduPlane's turn distance keeps a pentagon within
30 m of its legs where flying through the waypoints does not, and cuts single corners of 30
to 150 deg closer than flying through them (bench/turn_anticipation.py sweeps more)."""

from __future__ import annotations

import math

import pytest

from sitl.scenario import parse_scenario
from sitl.simulation import Simulation


def _pentagon(pass_by_m: float, radius_m: float = 300.0) -> str:
    points = [(radius_m * math.cos(2 * math.pi * k / 5), radius_m * math.sin(2 * math.pi * k / 5))
              for k in range(5)]
    start_n, start_e = points[-1]
    heading = math.degrees(math.atan2(points[0][1] - start_e, points[0][0] - start_n))
    waypoints = "".join(
        f"\n[[waypoints]]\nnorth_m = {n:.3f}\neast_m = {e:.3f}\naltitude_m = 100.0\n"
        f"pass_by_m = {pass_by_m}\n" for n, e in points)
    return f"""
name = "pentagon"
duration_s = 600
seed = 5
[aircraft]
model = "6dof"
airspeed_mps = 20.0
altitude_m = 100.0
north_m = {start_n:.3f}
east_m = {start_e:.3f}
heading_deg = {heading:.3f}
[wind]
speed_mps = 6.0
from_deg = 250.0
gusts = "light"
{waypoints}
"""


@pytest.mark.parametrize("pass_by_m, within_m", [(0.0, 30.0), (1.0, None)])
def test_a_pentagon_in_6_mps_wind_keeps_within_30_m_of_its_legs_with_turn_anticipation(
        pass_by_m: float, within_m: float | None) -> None:
    sim = Simulation.from_scenario(parse_scenario(_pentagon(pass_by_m)))
    sim.run_until(110.0)  # a lap and a half: every corner, upwind and down
    assert sim.waypoints_reached >= (6 if within_m is not None else 5)
    if within_m is not None:
        assert sim.max_cross_track_m < within_m
    else:
        # Flown through (NAV_WAYPOINT param3 > 0): the corners overshoot the next leg.
        assert sim.max_cross_track_m > 40.0
    assert abs(sim.position.altitude_m - 100.0) < 10.0


def _corner(turn_deg: float, pass_by_m: float, leg_m: float = 350.0) -> str:
    out = math.radians(turn_deg)
    return f"""
name = "corner"
duration_s = 600
seed = 2
[aircraft]
model = "6dof"
airspeed_mps = 20.0
altitude_m = 100.0
north_m = {-leg_m - 50.0}
[wind]
speed_mps = 6.0
from_deg = 90.0
gusts = "light"
[mission]
end_action = "loiter"
[[waypoints]]
north_m = {-leg_m}
east_m = 0.0
altitude_m = 100.0
[[waypoints]]
north_m = 0.0
east_m = 0.0
altitude_m = 100.0
pass_by_m = {pass_by_m}
[[waypoints]]
north_m = {leg_m * math.cos(out):.3f}
east_m = {leg_m * math.sin(out):.3f}
altitude_m = 100.0
"""


def _corner_cross_track_m(turn_deg: float, pass_by_m: float) -> float:
    sim = Simulation.from_scenario(parse_scenario(_corner(turn_deg, pass_by_m)))
    sim.run_until(80.0, should_stop=lambda: sim.navigator.mission_finished)
    assert sim.navigator.mission_finished
    return sim.max_cross_track_m


@pytest.mark.parametrize("turn_deg, within_m", [(30.0, 10.0), (150.0, 160.0)])
def test_corners_are_cut_closer_to_the_legs_than_flying_through_them(
        turn_deg: float, within_m: float) -> None:
    anticipated = _corner_cross_track_m(turn_deg, 0.0)
    through = _corner_cross_track_m(turn_deg, 1.0)
    assert anticipated < within_m
    assert anticipated < 0.85 * through
