"""The flight test's scenario: the SITL's scenario plus the ground station's [gcs] table."""

from __future__ import annotations

import pytest

from flighttest.scenario import FlightScenario, parse_flight_scenario
from gcs.config_schema import GcsConfig, GcsStepConfig
from sitl.scenario import Scenario, ScenarioError, parse_scenario

BASE = """
name = "seam"
duration_s = 10.0
[aircraft]
airspeed_mps = 20.0
altitude_m = 100.0
[[waypoints]]
north_m = 500.0
east_m = 0.0
altitude_m = 100.0
"""


def test_the_flight_scenario_reads_the_gcs_table() -> None:
    got = parse_flight_scenario(BASE + """
[gcs]
behaviour = "step_response"
[[gcs.steps]]
hold_s = 2.0
roll_deg = 15.0
""")
    assert isinstance(got, FlightScenario) and isinstance(got, Scenario)
    assert got.gcs == GcsConfig(behaviour="step_response", steps=[GcsStepConfig(2.0, 15.0)])
    assert parse_flight_scenario(BASE).gcs is None


def test_the_sitl_skips_the_gcs_table_and_the_flight_test_refuses_a_bad_one() -> None:
    bad = BASE + '\n[gcs]\nsetpoint_rate_hz = 500.0\n'
    assert not hasattr(parse_scenario(bad), "gcs")  # the SITL flies it; the table is not its own
    with pytest.raises(ScenarioError, match=r"gcs.setpoint_rate_hz: must be <= 50"):
        parse_flight_scenario(bad)


def test_unknown_tables_are_still_refused_by_both() -> None:
    with pytest.raises(ScenarioError, match="gcss: unknown key"):
        parse_scenario(BASE + "\n[gcss]\nbehaviour = 'none'\n")
    with pytest.raises(ScenarioError, match="gcss: unknown key"):
        parse_flight_scenario(BASE + "\n[gcss]\nbehaviour = 'none'\n")
