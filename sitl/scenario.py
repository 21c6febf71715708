"""The scenario file: one TOML schema, defined by frozen dataclasses, read by
`wireformat.dataclass_loader.load_dataclass` (a `ScenarioError` names the bad key path).

The ``[gcs]`` table belongs to the ground station (`gcs.config_schema.GcsConfig`): the SITL
skips it, and the flight test (`flighttest.scenario.FlightScenario`, a `Scenario` with that
one field more) reads it. `load_scenario_as` / `parse_scenario_as` load either class.

To extend the schema, add a field (with a default, so old files still load) to `Scenario`
or to one of its sections; docs/scenario-format.md lists the keys.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, TypeVar

from sitl.parameters import ParameterTable
from sitl.world import World
from sitl.world_config import (
    CamerasConfig,
    CityConfig,
    LaserConfig,
    ObstacleConfig,
    RadioLinkConfig,
    TargetConfig,
    WorldConfig,
)
from vision.geodesy import GeodeticOrigin
from wireformat.dataclass_loader import LoadError, between, load_dataclass

# The loader's error, named for the file it reads here.
ScenarioError = LoadError

OTHER_TOOLS_SECTIONS = frozenset({"gcs"})
"""Top-level tables the SITL skips: they configure the ground station, not the simulation."""

@dataclass(frozen=True)
class AircraftConfig:
    """[aircraft]: model and initial state (airborne and wings level, or on the ground)."""

    airspeed_mps: float = field(metadata=between(5.0, 40.0))
    altitude_m: float = field(metadata=between(0.0, 10000.0, open_low=True))
    model: Literal["6dof", "kinematic"] = "6dof"
    north_m: float = 0.0
    east_m: float = 0.0
    heading_deg: float = field(default=0.0, metadata=between(-360.0, 360.0))
    # "arduplane": roll commands pass ArduPlane's step response (0.28 s rise, ~20 %
    # overshoot, sitl.autopilot.RollReference); "fast": the model's own inner loop alone.
    roll_response: Literal["fast", "arduplane"] = "fast"
    start: Literal["air", "ground"] = "air"
    """"air": armed and flying the mission (AUTO) at the start state; "ground": disarmed at
    rest on the runway at (north_m, east_m) on heading_deg, in MANUAL (`sitl.ground`);
    altitude_m is then unused and airspeed_mps only sets AIRSPEED_CRUISE."""


@dataclass(frozen=True)
class WindConfig:
    """[wind]: steady wind (direction it blows FROM, degrees true) and gust level."""

    speed_mps: float = field(default=0.0, metadata=between(0.0, 30.0))
    from_deg: float = field(default=0.0, metadata=between(-360.0, 360.0))
    gusts: Literal["none", "light", "moderate"] = "none"


@dataclass(frozen=True)
class WaypointConfig:
    """[[waypoints]]: a mission item. action "pass" turns onto the next leg from ArduPlane's
    turn distance on (pass_by_m > 0 flies through the point first); the loiter actions circle.

    loiter_radius_m None uses WP_LOITER_RAD; negative = counter-clockwise.
    """

    north_m: float
    east_m: float
    altitude_m: float = field(metadata=between(0.0, 10000.0, open_low=True))
    action: Literal["pass", "loiter_unlimited", "loiter_turns", "loiter_time"] = "pass"
    turns: float = field(default=1.0, metadata=between(0.0, 1000.0, open_low=True))
    loiter_time_s: float = field(default=30.0, metadata=between(0.0, None))
    loiter_radius_m: float | None = None
    # "pass" only (ArduPlane's NAV_WAYPOINT param2 / param3): reached within this range
    # instead of the turn distance; fly this far on through the waypoint before turning.
    acceptance_radius_m: float = field(default=0.0, metadata=between(0.0, 255.0))
    pass_by_m: float = field(default=0.0, metadata=between(0.0, 255.0))

    def __post_init__(self) -> None:
        if self.loiter_radius_m is not None and abs(self.loiter_radius_m) < 1.0:
            raise ValueError(f"loiter_radius_m must satisfy |r| >= 1 m, got {self.loiter_radius_m}")


@dataclass(frozen=True)
class MissionConfig:
    """[mission]: what AUTO does after the last waypoint (see sitl.mission)."""

    end_action: Literal["loop", "loiter", "rtl"] = "loop"


@dataclass(frozen=True)
class SimulationConfig:
    """[simulation]: control period and truth-log decimation."""

    control_period_s: float = field(default=0.02, metadata=between(0.001, 0.1))
    log_every_n_steps: int = field(default=1, metadata=between(1, 1000))


@dataclass(frozen=True)
class TeamMemberConfig:
    """[[team]]: one aircraft of a team (`sitl team`): its name (report subfolder), MAVLink
    system id and start pose; altitude_m None = aircraft.altitude_m. Every member flies the
    [aircraft] model and parameters, and the [[waypoints]] shifted by its start offset from
    [aircraft] (so a loiter over the base start becomes a loiter over its own start)."""

    name: str
    system_id: int = field(metadata=between(1, 255))
    north_m: float = 0.0
    east_m: float = 0.0
    heading_deg: float = field(default=0.0, metadata=between(-360.0, 360.0))
    altitude_m: float | None = field(default=None, metadata=between(0.0, 10000.0,
                                                                      open_low=True))

    def __post_init__(self) -> None:
        if not self.name.strip() or any(c in self.name for c in "/\\\0"):
            raise ValueError(f"name: must be non-empty without path separators, "
                             f"got {self.name!r}")


@dataclass(frozen=True)
class AllocationTargetConfig:
    """[[allocation.targets]]: a point to visit, NED metres from the simulation origin."""

    id: str
    north_m: float
    east_m: float

    def __post_init__(self) -> None:
        if not self.id.strip():
            raise ValueError("id: must not be empty")


@dataclass(frozen=True)
class AllocationConfig:
    """[allocation]: the task allocation a team flight asks the ground station for
    (gcs.allocation_service; docs/task-allocation.md). cost picks the seed's cost function
    (eq 5.1, 5.12-5.14) with its beta / gamma unless beta_m3 / gamma_m_s2 override them;
    separation_margin_m is the closest two aircraft may come (checked in the report);
    visit_radius_m how near counts as a visit. The SITL only reads targets and
    visit_radius_m, for the team report."""

    targets: list[AllocationTargetConfig]
    cost: Literal["minmax", "collision", "arrival", "combined"] = "combined"
    beta_m3: float | None = field(default=None, metadata=between(0.0, None))
    gamma_m_s2: float | None = field(default=None, metadata=between(0.0, None))
    time_limit_s: float = field(default=1.0, metadata=between(0.0, 30.0, open_low=True))
    turn_radius_m: float = field(default=40.0, metadata=between(1.0, 1000.0))
    separation_margin_m: float = field(default=30.0, metadata=between(0.0, None))
    visit_radius_m: float = field(default=20.0, metadata=between(1.0, 1000.0))
    end_after_s: float = field(default=10.0, metadata=between(0.0, None))

    def __post_init__(self) -> None:
        if not self.targets:
            raise ValueError("targets: the allocation needs at least one target")
        ids = [t.id for t in self.targets]
        dupes = sorted({i for i in ids if ids.count(i) > 1})
        if dupes:
            raise ValueError(f"targets: duplicate ids {dupes}")


@dataclass(frozen=True)
class SiteConfig:
    """[site]: where on Earth the simulation's NED origin lies (ArduPilot SITL's ``--home``);
    the default is its CMAC field, Canberra."""

    latitude_deg: float = field(default=-35.363261, metadata=between(-89.0, 89.0))
    longitude_deg: float = field(default=149.165230, metadata=between(-180.0, 180.0))
    altitude_m: float = field(default=584.0, metadata=between(-500.0, 9000.0))

    def origin(self) -> GeodeticOrigin:
        return GeodeticOrigin.from_degrees(self.latitude_deg, self.longitude_deg,
                                           self.altitude_m)


@dataclass(frozen=True)
class SuccessConfig:
    """[success]: what makes an avoidance flight a success in `gcs sweep` and the bench
    (flighttest.flight_harness.SafetyCriteria): the clearance the aircraft's wing-span sphere must
    keep from every obstacle (None: half the [gcs.gains] safety_margin_m) and the altitude
    it must stay above."""

    required_clearance_m: float | None = field(default=None, metadata=between(0.0, None))
    ground_floor_m: float = field(default=10.0, metadata=between(0.0, None))


@dataclass(frozen=True)
class Scenario:
    """The whole scenario file. Later sections are added here as fields with defaults."""

    name: str
    duration_s: float = field(metadata=between(0.0, 7 * 86400.0, open_low=True))
    aircraft: AircraftConfig
    waypoints: list[WaypointConfig]
    seed: int = field(default=0, metadata=between(0, 2**32 - 1))
    wind: WindConfig = field(default_factory=WindConfig)
    mission: MissionConfig = field(default_factory=MissionConfig)
    simulation: SimulationConfig = field(default_factory=SimulationConfig)
    parameters: dict[str, float] = field(default_factory=dict)
    obstacles: list[ObstacleConfig] = field(default_factory=list)
    targets: list[TargetConfig] = field(default_factory=list)
    city: CityConfig = field(default_factory=CityConfig)
    # No [camera] / [laser] section: no camera / laser (old scenarios fly without sensors).
    camera: CamerasConfig | None = None
    laser: LaserConfig | None = None
    link: RadioLinkConfig = field(default_factory=RadioLinkConfig)
    # [[team]]: fly several aircraft (`sitl team`); empty = one aircraft.
    team: list[TeamMemberConfig] = field(default_factory=list)
    allocation: AllocationConfig | None = None
    site: SiteConfig = field(default_factory=SiteConfig)
    success: SuccessConfig = field(default_factory=SuccessConfig)

    def __post_init__(self) -> None:
        names = [m.name for m in self.team]
        ids = [m.system_id for m in self.team]
        for what, dupes in (("name", sorted({n for n in names if names.count(n) > 1})),
                            ("system_id", sorted({i for i in ids if ids.count(i) > 1}))):
            if dupes:
                raise ValueError(f"team: duplicate {what} {dupes}")
        if not self.name.strip():
            raise ValueError("name: must not be empty")
        if any(c in self.name for c in "/\\\0"):
            raise ValueError(f"name: must not contain path separators, got {self.name!r}")
        if not self.waypoints:
            raise ValueError("waypoints: the mission needs at least one waypoint")
        for key, value in self.parameters.items():
            reason = ParameterTable.check_value(key, value)
            if reason is not None:
                raise ValueError(f"parameters.{key}: {reason.removeprefix(key + ': ')}")
        table = self._limits()
        low = self.parameters.get("AIRSPEED_MIN", table["AIRSPEED_MIN"])
        high = self.parameters.get("AIRSPEED_MAX", table["AIRSPEED_MAX"])
        if low <= high and not low <= self.aircraft.airspeed_mps <= high:
            stall = ("" if table.stall_speed_mps is None else
                     f" (the 6-DOF Aerosonde stalls at "
                     f"{table.stall_speed_mps:.1f} m/s)")
            raise ValueError(f"aircraft.airspeed_mps: {self.aircraft.airspeed_mps:g} m/s outside "
                             f"AIRSPEED_MIN..AIRSPEED_MAX = {low:g}..{high:g}{stall}")
        try:
            self._table(self.parameters)
        except ValueError as exc:
            raise ValueError(f"parameters: {exc}") from None

    def _limits(self) -> ParameterTable:
        """The defaults this scenario's aircraft model starts from (stall speed included)."""
        if self.aircraft.model != "6dof":
            return ParameterTable()
        from sitl.airframe import Airframe
        from sitl.stall import default_airspeed_min_mps, stall_speed_mps

        airframe = Airframe.aerosonde()
        return ParameterTable(stall_speed_mps=stall_speed_mps(airframe),
                              airspeed_min_default_mps=default_airspeed_min_mps(airframe))

    def _table(self, parameters: dict[str, float]) -> ParameterTable:
        table = self._limits()
        table.update({"AIRSPEED_CRUISE": self.aircraft.airspeed_mps, **parameters})
        return table

    def world(self) -> World:
        """The World of [[obstacles]], [city] and [[targets]] (`WorldConfig.to_world`)."""
        return WorldConfig(obstacles=list(self.obstacles), targets=list(self.targets),
                           city=self.city).to_world()

    def parameter_table(self) -> ParameterTable:
        """The parameters of this scenario: defaults, AIRSPEED_CRUISE = aircraft.airspeed_mps,
        then [parameters]."""
        return self._table(self.parameters)


def team_member_scenario(scenario: Scenario, member: TeamMemberConfig) -> Scenario:
    """The one-aircraft scenario member `member` of `scenario`'s team flies: [aircraft] at the
    member's start pose, [[waypoints]] shifted by the member's offset, name "<name>-<member>",
    no [[team]]."""
    base = scenario.aircraft
    dn, de = member.north_m - base.north_m, member.east_m - base.east_m
    altitude = base.altitude_m if member.altitude_m is None else member.altitude_m
    aircraft = dataclasses.replace(base, north_m=member.north_m, east_m=member.east_m,
                                   heading_deg=member.heading_deg, altitude_m=altitude)
    waypoints = [dataclasses.replace(w, north_m=w.north_m + dn, east_m=w.east_m + de)
                 for w in scenario.waypoints]
    return dataclasses.replace(scenario, name=f"{scenario.name}-{member.name}",
                               aircraft=aircraft, waypoints=waypoints, team=[])


S = TypeVar("S", bound=Scenario)


def parse_scenario_as(cls: type[S], text: str, source: str = "<string>") -> S:
    """A `cls` (Scenario or a subclass) from TOML text; ScenarioError on malformed TOML or a
    bad schema. Tables of `OTHER_TOOLS_SECTIONS` that `cls` has no field for are skipped."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: malformed TOML: {exc}") from None
    own = {f.name for f in dataclasses.fields(cls)}
    data = {k: v for k, v in data.items() if k in own or k not in OTHER_TOOLS_SECTIONS}
    return load_dataclass(cls, data)


def load_scenario_as(cls: type[S], path: str | Path) -> S:
    """A `cls` (Scenario or a subclass) from a TOML file; ScenarioError when missing,
    unreadable or invalid."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ScenarioError(f"{p}: scenario file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{p}: cannot read scenario file: {exc}") from None
    return parse_scenario_as(cls, text, str(p))


def parse_scenario(text: str, source: str = "<string>") -> Scenario:
    """A Scenario from TOML text (`parse_scenario_as`)."""
    return parse_scenario_as(Scenario, text, source)


def load_scenario(path: str | Path) -> Scenario:
    """A Scenario from a TOML file (`load_scenario_as`)."""
    return load_scenario_as(Scenario, path)
