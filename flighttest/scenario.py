"""The scenario a flight test flies: the SITL's `Scenario` plus the ground station's ``[gcs]``
table (`gcs.config_schema.GcsConfig`), which the SITL skips. Neither side imports the other;
this package composes them."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from gcs.config_schema import GcsConfig
from sitl.scenario import Scenario, load_scenario_as, parse_scenario_as


@dataclass(frozen=True)
class FlightScenario(Scenario):
    """A scenario with its ``[gcs]`` table (None: the daemon only watches)."""

    gcs: GcsConfig | None = None


def load_flight_scenario(path: str | Path) -> FlightScenario:
    """A FlightScenario from a TOML file; ScenarioError when missing, unreadable or invalid
    (the ``[gcs]`` table included)."""
    return load_scenario_as(FlightScenario, path)


def parse_flight_scenario(text: str, source: str = "<string>") -> FlightScenario:
    """A FlightScenario from TOML text; ScenarioError on malformed TOML or a bad schema."""
    return parse_scenario_as(FlightScenario, text, source)
