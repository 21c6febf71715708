"""`sitl team`: the [[team]] and [allocation] schema, member scenarios and URLs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from sitl.cli import main
from sitl.scenario import ScenarioError, load_scenario, parse_scenario, team_member_scenario
from sitl.team import member_url

ROOT = Path(__file__).resolve().parents[2]

BASE = """
name = "pair"
duration_s = 10
[aircraft]
model = "kinematic"
airspeed_mps = 13.0
altitude_m = 60.0
north_m = 10.0
east_m = 20.0
[[waypoints]]
north_m = 110.0
east_m = 20.0
altitude_m = 60.0
action = "loiter_unlimited"
"""


def test_member_scenario_starts_at_the_member_and_shifts_the_mission() -> None:
    scenario = parse_scenario(BASE + """
[[team]]
name = "a"
system_id = 4
north_m = -90.0
east_m = 320.0
heading_deg = 90.0
altitude_m = 75.0
""")
    member = team_member_scenario(scenario, scenario.team[0])
    assert member.name == "pair-a" and member.team == []
    assert (member.aircraft.north_m, member.aircraft.east_m) == (-90.0, 320.0)
    assert member.aircraft.heading_deg == 90.0 and member.aircraft.altitude_m == 75.0
    # Offset (-100, +300) from [aircraft]: the loiter moves with the member.
    assert (member.waypoints[0].north_m, member.waypoints[0].east_m) == (10.0, 320.0)
    assert member.waypoints[0].action == "loiter_unlimited"


@pytest.mark.parametrize(("extra", "fragment"), [
    ('[[team]]\nname = "a"\nsystem_id = 1\n[[team]]\nname = "b"\nsystem_id = 1\n',
     "duplicate system_id [1]"),
    ('[[team]]\nname = "a"\nsystem_id = 1\n[[team]]\nname = "a"\nsystem_id = 2\n',
     "duplicate name ['a']"),
    ('[[team]]\nname = "a/b"\nsystem_id = 1\n', "path separators"),
    ('[[team]]\nname = "a"\nsystem_id = 256\n', "must be <= 255"),
    ('[allocation]\ntargets = []\n', "at least one target"),
    ('[[allocation.targets]]\nid = "t"\nnorth_m = 1\neast_m = 2\n'
     '[[allocation.targets]]\nid = "t"\nnorth_m = 3\neast_m = 4\n', "duplicate ids ['t']"),
    ('[allocation]\ntime_limit_s = 0\n[[allocation.targets]]\nid = "t"\nnorth_m = 1\n'
     'east_m = 2\n', "time_limit_s: must be > 0"),
])
def test_bad_team_and_allocation_tables_are_refused_by_name(extra: str, fragment: str) -> None:
    with pytest.raises(ScenarioError, match=None) as info:
        parse_scenario(BASE + extra)
    assert fragment in str(info.value)


def test_example_team_scenario_has_three_aircraft_and_seven_targets() -> None:
    scenario = load_scenario(ROOT / "examples/team.toml")
    assert [m.system_id for m in scenario.team] == [1, 2, 3]
    assert scenario.allocation is not None and len(scenario.allocation.targets) == 7


def test_member_urls_shift_listening_ports_and_keep_udpout() -> None:
    assert member_url("udpout:127.0.0.1:14550?loss=0.1", 2) == "udpout:127.0.0.1:14550?loss=0.1"
    assert member_url("tcpin:127.0.0.1:5760", 0) == "tcpin:127.0.0.1:5760"
    assert member_url("tcpin:127.0.0.1:5760?delay=0.2", 2) == "tcpin:127.0.0.1:5762?delay=0.2"
    assert member_url("udpin:0.0.0.0:0", 3) == "udpin:0.0.0.0:0"
    with pytest.raises(ValueError, match="port 65536"):
        member_url("tcpin:127.0.0.1:65535", 1)


def test_sitl_team_without_a_team_table_is_bad_input(tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "solo.toml"
    path.write_text(BASE)
    assert main(["team", "--scenario", str(path), "--report-dir", str(tmp_path / "r")]) == 2
    assert "no [[team]] table" in capsys.readouterr().err


def test_team_in_one_process_flies_translated_copies_in_lock_step(tmp_path: Path) -> None:
    # Still air, the same model and a mission shifted with the start: member b flies member
    # a's flight translated by 200 m east, so their distance is 200 m at every logged step.
    path = tmp_path / "pair.toml"
    path.write_text(BASE.replace("duration_s = 10", "duration_s = 4") + """
[[team]]
name = "a"
system_id = 1
north_m = 10.0
east_m = 20.0
[[team]]
name = "b"
system_id = 2
north_m = 10.0
east_m = 220.0
[allocation]
visit_radius_m = 5.0
[[allocation.targets]]
id = "ahead"
north_m = 17.0
east_m = 219.0
""")
    report_dir = tmp_path / "r"
    assert main(["team", "--scenario", str(path), "--speedup", "0",
                 "--report-dir", str(report_dir)]) == 0
    report = json.loads((report_dir / "report.json").read_text())
    assert report["ended_by"] == "duration"
    assert [m["name"] for m in report["team"]] == ["a", "b"]
    assert report["min_separation_m"] == pytest.approx(200.0, abs=1e-6)
    dist = report["flight_distance_m"]
    assert dist["a"] == pytest.approx(dist["b"], rel=1e-9)
    assert dist["a"] == pytest.approx(13.0 * 4.0, rel=0.02)
    assert report["targets_visited"] == 1 and report["target_visits"][0]["vehicle"] == "b"
    assert (report_dir / "team_track.png").stat().st_size > 0
    for name in ("a", "b"):
        member = json.loads((report_dir / name / "report.json").read_text())
        assert member["scenario"] == f"pair-{name}"
        assert (report_dir / name / "truth.csv").exists()
