"""The scenario schema and its generic loader: every example loads, and bad files are
refused with a message naming the key path."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sitl.scenario import (
    Scenario,
    ScenarioError,
    between,
    load_dataclass,
    load_scenario,
    parse_scenario,
)

EXAMPLES = sorted((Path(__file__).resolve().parents[2] / "examples").glob("*.toml"))

MINIMAL = """
name = "t"
duration_s = 10
[aircraft]
airspeed_mps = 20
altitude_m = 50
[[waypoints]]
north_m = 100
east_m = 0
altitude_m = 50
"""


def test_examples_exist_and_load() -> None:
    names = {p.stem for p in EXAMPLES}
    assert {"square", "square_wind", "kinematic_square", "orbit"} <= names
    for path in EXAMPLES:
        scenario = load_scenario(path)
        assert scenario.name == path.stem
        assert scenario.waypoints


def test_defaults_fill_missing_optional_keys() -> None:
    s = parse_scenario(MINIMAL)
    assert s.aircraft.model == "6dof"
    assert (s.wind.speed_mps, s.wind.gusts) == (0.0, "none")
    assert s.seed == 0 and s.mission.end_action == "loop"
    assert s.waypoints[0].action == "pass" and s.waypoints[0].loiter_radius_m is None
    assert s.parameter_table()["AIRSPEED_CRUISE"] == 20.0


def _with(extra: str, base: str = MINIMAL) -> str:
    return base + "\n" + extra


@pytest.mark.parametrize("text,message", [
    (MINIMAL.replace("airspeed_mps = 20", 'airspeed_mps = "fast"'),
     "aircraft.airspeed_mps: expected a number, got 'fast'"),
    (MINIMAL.replace("airspeed_mps = 20", "airspeed_mps = -13"),
     "aircraft.airspeed_mps: must be >= 5"),
    (MINIMAL.replace("airspeed_mps = 20", "airspeed_mps = nan"),
     "aircraft.airspeed_mps: expected a finite number, got nan"),
    (MINIMAL.replace("altitude_m = 50\n[[", "altitude_m = inf\n[["),
     "aircraft.altitude_m: expected a finite number"),
    (MINIMAL.replace("airspeed_mps", "airspeed_mph"), "aircraft.airspeed_mph: unknown key"),
    (MINIMAL.replace('name = "t"', 'name = "t"\nnmae = "x"'), "nmae: unknown key"),
    (MINIMAL.replace("duration_s = 10", "duration_s = 0"), "duration_s: must be > 0"),
    (MINIMAL.replace("duration_s = 10", "duration_s = true"),
     "duration_s: expected a number, got True"),
    (MINIMAL.replace('name = "t"', 'name = "t"\nseed = 1.5'), "seed: expected an integer"),
    (_with('[wind]\ngusts = "strong"'), "wind.gusts: expected one of 'none', 'light', 'moderate'"),
    (_with('[wind]\nspeed_mps = -1'), "wind.speed_mps: must be >= 0"),
    (_with("[[waypoints]]\nnorth_m = 1\neast_m = 2"), "waypoints[1].altitude_m: missing"),
    (_with("[[waypoints]]\nnorth_m = 1\neast_m = 2\naltitude_m = 50\nloiter_radius_m = 0.5"),
     "loiter_radius_m must satisfy"),
    (_with("[parameters]\nROLL_LIMIT_DEG = 120"), "parameters.ROLL_LIMIT_DEG"),
    (_with("[parameters]\nROLL_LIMT_DEG = 30"), "unknown parameter 'ROLL_LIMT_DEG'"),
    (_with("[parameters]\nAIRSPEED_MAX = 12"), "AIRSPEED_CRUISE <= AIRSPEED_MAX"),
    (MINIMAL.replace("[aircraft]", 'aircraft = 3\n[x]'), "aircraft"),
    ("waypoints = []\n" + MINIMAL.split("[[waypoints]]")[0],
     "waypoints: the mission needs at least one waypoint"),
    (MINIMAL.split("[[waypoints]]")[0], "waypoints: missing required key"),
    ("name = ", "malformed TOML"),
    (_with('[aircraft.extra]\nx = 1', MINIMAL.replace("[aircraft]\n", "[aircraft]\n", 1)),
     "aircraft"),
])
def test_bad_scenarios_are_refused_naming_the_key(text: str, message: str) -> None:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(text)
    assert message in str(info.value)


def test_site_places_the_origin_anywhere_on_earth_and_defaults_to_cmac() -> None:
    s = parse_scenario(_with("[site]\nlatitude_deg = 47.397742\nlongitude_deg = 8.545594\n"
                             "altitude_m = 488.0"))
    origin = s.site.origin()
    assert math.degrees(origin.lat_rad) == pytest.approx(47.397742)
    assert math.degrees(origin.lon_rad) == pytest.approx(8.545594)
    assert origin.alt_m == 488.0
    default = parse_scenario(MINIMAL).site.origin()
    assert math.degrees(default.lat_rad) == pytest.approx(-35.363261)
    with pytest.raises(ScenarioError, match=r"site\.latitude_deg"):
        parse_scenario(_with("[site]\nlatitude_deg = 95.0"))


def test_missing_file_is_a_scenario_error(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="not found"):
        load_scenario(tmp_path / "nope.toml")


@dataclass(frozen=True)
class Inner:
    gain: float = field(default=1.0, metadata=between(0.0, 2.0))
    label: str | None = None


@dataclass(frozen=True)
class Outer:
    count: int
    flag: bool = False
    inner: Inner = field(default_factory=Inner)
    items: list[Inner] = field(default_factory=list)


def test_loader_maps_nested_tables_lists_and_optionals() -> None:
    out = load_dataclass(Outer, {"count": 3, "flag": True, "inner": {"label": "x"},
                                 "items": [{"gain": 0.5}, {}]})
    assert out == Outer(3, True, Inner(1.0, "x"), [Inner(0.5), Inner()])


@settings(max_examples=100, deadline=None)
@given(value=st.one_of(st.text(max_size=5), st.booleans(), st.lists(st.integers(), max_size=2),
                       st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
                       st.floats(allow_nan=True, allow_infinity=True)))
def test_loader_never_lets_a_wrong_type_or_non_finite_number_through(value: object) -> None:
    data = {"count": 1, "items": [{"gain": value}]}
    ok = (isinstance(value, float) and math.isfinite(value) and 0.0 <= value <= 2.0)
    if ok:
        assert load_dataclass(Outer, data).items[0].gain == value
    else:
        with pytest.raises(ScenarioError, match=r"items\[0\]\.gain"):
            load_dataclass(Outer, data)


def test_scenario_is_extensible_by_adding_a_field() -> None:
    # Later sections (obstacles, targets, camera...) are fields of Scenario with defaults.
    assert all(f in Scenario.__dataclass_fields__ for f in ("wind", "mission", "simulation",
                                                            "parameters"))
