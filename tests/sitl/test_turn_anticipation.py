"""Turn anticipation on the 6-DOF in wind: ArduPlane's turn distance keeps a pentagon within
30 m of its legs where flying through the waypoints does not, and cuts single corners of 30
to 150 deg closer than flying through them (bench/turn_anticipation.py sweeps more)."""

from __future__ import annotations

import pytest

from flighttest.turn_scenarios import corner_scenario, polygon_scenario
from sitl.scenario import parse_scenario
from sitl.simulation import Simulation


@pytest.mark.parametrize("pass_by_m, within_m", [(0.0, 30.0), (1.0, None)])
def test_a_pentagon_in_6_mps_wind_keeps_within_30_m_of_its_legs_with_turn_anticipation(
        pass_by_m: float, within_m: float | None) -> None:
    sim = Simulation.from_scenario(parse_scenario(polygon_scenario(
        5, 300.0, 20.0, 6.0, 250.0, seed=5, pass_by_m=pass_by_m)))
    sim.run_until(110.0)  # a lap and a half: every corner, upwind and down
    assert sim.waypoints_reached >= (6 if within_m is not None else 5)
    if within_m is not None:
        assert sim.max_cross_track_m < within_m
    else:
        # Flown through (NAV_WAYPOINT param3 > 0): the corners overshoot the next leg.
        assert sim.max_cross_track_m > 40.0
    assert abs(sim.position.altitude_m - 100.0) < 10.0


def _corner_cross_track_m(turn_deg: float, pass_by_m: float) -> float:
    sim = Simulation.from_scenario(parse_scenario(corner_scenario(
        turn_deg, 20.0, 6.0, 90.0, seed=2, pass_by_m=pass_by_m, leg_m=350.0, lead_in_m=50.0)))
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
