"""One simulated aircraft with its autopilot, stepped on the simulation clock.

`Simulation` is the in-process API every outer layer uses: the CLI's run loop, the MAVLink
vehicle layer and the tests. It owns an `AircraftBatch` of one aircraft, a wind source, the
`Navigator` (modes, mission, outer loops), the `SimClock`, the truth log and a list of step
hooks. It knows nothing of sockets or wall time: `step()` advances exactly one control
period, `run_until(t)` steps until the clock reaches t, deterministically.

Commands (`set_mode`, `set_attitude_target`, `set_guided_point`, `set_cruise_airspeed`,
`set_current_item`, `set_mission`, `params.set`) raise ValueError with a reason when refused
and leave the simulation unchanged, so a MAVLink layer can map them onto COMMAND_ACK results.

Home is the ground point below the starting position (altitude 0); mission altitudes are
above it. Mission items are indexed from 0 without home (see `sitl.mission`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from sitl.aircraft import AircraftBatch, KinematicState, StabilisedCommand
from sitl.autopilot import AttitudeCommand, OuterLoopInput, RollReference
from sitl.clock import SimClock
from sitl.ground import GroundStartAircraft
from sitl.mission import (
    DoJump,
    Mission,
    MissionItem,
    NavLoiterTime,
    NavLoiterTurns,
    NavLoiterUnlimited,
    NavWaypoint,
    distance_to_legs_m,
    mission_legs,
)
from sitl.models import build_aircraft_and_wind, build_wind
from sitl.modes import AttitudeSetpoint, FlightMode, ModeChange, Navigator
from sitl.parameters import ParameterTable
from sitl.path_manager import Point3
from sitl.scenario import Scenario, WaypointConfig
from sitl.truth_log import TruthLogWriter
from sitl.wind_sources import CalmWind, WindSource

StepHook = Callable[[float, KinematicState], None]


@dataclass(frozen=True)
class WaypointPass:
    """A mission item reached: when, which, and how far from it the aircraft was then."""

    time_s: float
    index: int
    distance_m: float


def _check_finite(name: str, *values: float) -> None:
    for value in values:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{name}: expected numbers, got {value!r}")
        if not math.isfinite(value):
            raise ValueError(f"{name}: expected finite numbers, got {value}")


class Simulation:
    """One aircraft, its autopilot and its clock; see the module docstring."""

    def __init__(self, aircraft: AircraftBatch, mission: Mission, *,
                 params: ParameterTable | None = None, wind: WindSource | None = None,
                 control_period_s: float = 0.02, truth_log: TruthLogWriter | None = None,
                 log_every_n_steps: int = 1, arduplane_roll_response: bool = False,
                 energy_throttle: bool = False) -> None:
        if aircraft.n != 1:
            raise ValueError(f"a Simulation flies one aircraft, the batch has {aircraft.n}")
        if log_every_n_steps < 1:
            raise ValueError(f"log_every_n_steps must be >= 1, got {log_every_n_steps}")
        self.aircraft = aircraft
        self.params = params if params is not None else ParameterTable()
        self.wind: WindSource = wind if wind is not None else CalmWind()
        self.clock = SimClock(control_period_s)
        self.truth_log = truth_log
        self.log_every_n_steps = log_every_n_steps
        start = self.position
        self.home = Point3(start.north_m, start.east_m, 0.0)
        self.navigator = Navigator(self.params, mission, self.home, start)
        self.navigator.start_trimmed(float(self.aircraft.state.pitch_rad[0]))
        if arduplane_roll_response:
            self.navigator.roll_reference = RollReference()
        self.navigator.energy_throttle = energy_throttle
        self.ground_start = isinstance(aircraft, GroundStartAircraft)
        """Started disarmed on the runway in MANUAL (`sitl.ground`); else armed in AUTO."""
        self.armed = not self.ground_start
        if self.ground_start:
            self.navigator.start_on_ground()
        self.step_hooks: list[StepHook] = []
        self.passes: list[WaypointPass] = []
        self.max_cross_track_m = 0.0
        self.last_command = AttitudeCommand(0.0, 0.0, self.params["AIRSPEED_CRUISE"])
        self.last_wind_ned_mps = np.zeros(3)
        self._closest_m = [math.inf] * len(mission.items)
        self._legs = mission_legs(mission, (start.north_m, start.east_m))
        # Figures the attachments add to report.json (the MAVLink layer's counters).
        self.report_extras: dict[str, object] = {}
        # Images the attachments add to the report folder, as <name>.png (camera snapshots).
        self.report_images: dict[str, NDArray[np.uint8]] = {}
        # Set by `request_stop` (a collision): the run loop ends after the current step.
        self.stop_reason: str | None = None
        self.landing_record: dict[str, float] | None = None
        """A NAV_LAND's touchdown (time, sink rate, distances from the landing point), its
        stop and its disarm; None until one touches down. In report.json as `landing`."""

    # ----------------------------------------------------------------- reading
    @property
    def time_s(self) -> float:
        return self.clock.time_s

    @property
    def time_boot_ms(self) -> int:
        return self.clock.time_boot_ms

    @property
    def control_period_s(self) -> float:
        return self.clock.period_s

    @property
    def state(self) -> KinematicState:
        """The aircraft's state (arrays of length 1)."""
        return self.aircraft.state

    @property
    def position(self) -> Point3:
        s = self.aircraft.state
        return Point3(float(s.north_m[0]), float(s.east_m[0]), float(-s.down_m[0]))

    @property
    def mode(self) -> FlightMode:
        return self.navigator.mode

    @property
    def mission(self) -> Mission:
        return self.navigator.mission

    @property
    def current_item(self) -> int:
        return self.navigator.current_item

    @property
    def mode_changes(self) -> list[ModeChange]:
        return self.navigator.mode_changes

    @property
    def guided_point(self) -> Point3:
        return self.navigator.guided_point

    @property
    def last_setpoint(self) -> AttitudeSetpoint | None:
        return self.navigator.last_setpoint

    @property
    def waypoints_reached(self) -> int:
        return len(self.passes)

    def closest_approach_m(self) -> list[float]:
        """Per mission item: the smallest horizontal distance flown so far (inf for DO_JUMP)."""
        return list(self._closest_m)

    # ---------------------------------------------------------------- commands
    @property
    def on_ground(self) -> bool:
        """True while a ground-start aircraft is on the runway (before lift-off, landed)."""
        return isinstance(self.aircraft, GroundStartAircraft) and self.aircraft.on_ground

    @property
    def can_land(self) -> bool:
        """True when a NAV_LAND can touch down: a runway (ground start) under an aircraft
        whose height costs speed (the 6-DOF). The kinematic model's pitch is its flight
        path, so it could not flare."""
        return self.ground_start and self.navigator.energy_throttle

    def set_armed(self, armed: bool) -> None:
        """Arm (the throttle works) or disarm; the MAVLink layer runs the pre-arm checks."""
        self.armed = bool(armed)
        if isinstance(self.aircraft, GroundStartAircraft):
            self.aircraft.set_armed(self.armed)

    def set_mode(self, mode: FlightMode | int | str, reason: str = "command") -> None:
        """Switch flight mode (AUTO, GUIDED, LOITER, RTL, by enum, custom_mode number or
        name); ValueError for others. `reason` is recorded in `mode_changes`."""
        self.navigator.set_mode(mode, self.position, self.time_s, reason)

    def set_attitude_target(self, roll_rad: float, pitch_rad: float,
                            thrust: float | None = None,
                            rudder_fraction: float | None = None) -> None:
        """GUIDED roll and pitch setpoints (clamped to the limits when flown); thrust in [0, 1]
        maps linearly onto AIRSPEED_MIN..AIRSPEED_MAX, None holds the energy of cruise (TECS);
        rudder_fraction in [-1, 1] is a direct rudder demand, None leaves the rudder alone."""
        self.navigator.set_attitude_target(roll_rad, pitch_rad, thrust, self.time_s,
                                           rudder_fraction)

    def set_guided_point(self, north_m: float, east_m: float, altitude_m: float) -> None:
        """DO_REPOSITION: loiter around this point in GUIDED (entering GUIDED)."""
        _check_finite("set_guided_point", north_m, east_m, altitude_m)
        if altitude_m <= 0.0:
            raise ValueError(f"set_guided_point: altitude_m must be above home, got {altitude_m}")
        self.navigator.set_guided_point(Point3(north_m, east_m, altitude_m), self.time_s)

    def set_cruise_airspeed(self, airspeed_mps: float) -> None:
        """DO_CHANGE_SPEED: set AIRSPEED_CRUISE (refused outside AIRSPEED_MIN..MAX)."""
        self.params.set("AIRSPEED_CRUISE", airspeed_mps)

    def set_current_item(self, index: int) -> None:
        """MISSION_SET_CURRENT (0-based, home excluded)."""
        if isinstance(index, bool) or not isinstance(index, int):
            raise ValueError(f"mission item index must be an integer, got {index!r}")
        self.navigator.set_current_item(index, self.position)

    def set_mission(self, mission: Mission) -> None:
        """Replace the mission (an upload); AUTO continues at item 0."""
        self.navigator.set_mission(mission, self.position)
        self._closest_m = [math.inf] * len(mission.items)
        self._legs = mission_legs(mission, (self.position.north_m, self.position.east_m))

    def request_stop(self, reason: str) -> None:
        """Ask the run loop to end after this step (`run_until` and `sitl run` honour it);
        the first reason given is kept, it becomes the report's ended_by."""
        if not reason:
            raise ValueError("request_stop: the reason must not be empty")
        if self.stop_reason is None:
            self.stop_reason = reason

    def add_step_hook(self, hook: StepHook) -> None:
        """Call `hook(time_s, state)` after every step (sensors, telemetry streams)."""
        self.step_hooks.append(hook)

    # ------------------------------------------------------------------ stepping
    def step(self) -> None:
        """Advance one control period."""
        state = self.aircraft.state
        position = Point3(float(state.north_m[0]), float(state.east_m[0]),
                          float(-state.down_m[0]))
        groundspeed = float(state.groundspeed_mps[0])
        # Course is undefined when hovering over the ground in a headwind: use heading.
        course = float(state.course_rad[0]) if groundspeed > 1.0 else float(state.yaw_rad[0])
        sample = OuterLoopInput(course, position.altitude_m, float(state.climb_rate_mps[0]),
                                float(state.airspeed_mps[0]), float(state.roll_rad[0]))
        dt = self.clock.period_s
        out = self.navigator.step(position, sample, groundspeed, self.time_s, dt,
                                  self.on_ground)
        self._follow_landing(position, groundspeed)
        for index in out.reached:
            item = self.mission.items[index]
            distance = (math.inf if isinstance(item, DoJump) else
                        math.hypot(position.north_m - item.north_m,
                                   position.east_m - item.east_m))
            self.passes.append(WaypointPass(self.time_s, index, distance))
        wind = np.asarray(self.wind.wind_ned_mps(self.time_s, state), dtype=np.float64)
        command = out.command
        rudder = None if command.rudder_fraction is None else np.array([command.rudder_fraction])
        self.aircraft.step(StabilisedCommand(np.array([command.roll_rad]),
                                             np.array([command.pitch_rad]),
                                             np.array([command.airspeed_mps]), rudder), wind, dt)
        self.clock.advance()
        self.last_command = command
        self.last_wind_ned_mps = wind[0].copy()
        new_state = self.aircraft.state
        self._track_metrics(new_state, out.guidance.cross_track_m if out.guidance else None)
        if self.truth_log is not None and self.clock.steps % self.log_every_n_steps == 0:
            self._log(new_state, out.guidance.cross_track_m if out.guidance else None,
                      out.guided_active)
        for hook in self.step_hooks:
            hook(self.time_s, new_state)

    def _follow_landing(self, position: Point3, groundspeed_mps: float) -> None:
        """Record a NAV_LAND's touchdown and stop; disarm LAND_DISARMDELAY after the
        touchdown (ArduPlane's disarm_if_autoland_complete: the delay runs from the last
        moment the aircraft was flying), with ArduPlane's two STATUSTEXTs."""
        landing = self.navigator.landing
        if landing is None or landing.touchdown is None or not self.navigator.is_landing_item():
            return
        land = landing.slope.land
        if self.landing_record is None:
            touch = landing.touchdown
            bearing = landing.slope.bearing_rad
            dn, de = touch.north_m - land.north_m, touch.east_m - land.east_m
            sink = (self.aircraft.touchdown_sink_mps
                    if isinstance(self.aircraft, GroundStartAircraft) else None)
            self.landing_record = {
                "touchdown_time_s": self.time_s,
                "touchdown_sink_mps": math.nan if sink is None else float(sink),
                "touchdown_distance_m": math.hypot(dn, de),
                "touchdown_along_m": dn * math.cos(bearing) + de * math.sin(bearing),
                "touchdown_cross_m": -dn * math.sin(bearing) + de * math.cos(bearing),
            }
        record = self.landing_record
        if "stop_time_s" not in record and groundspeed_mps < 0.1:
            record["stop_time_s"] = self.time_s
            record["stop_distance_m"] = math.hypot(position.north_m - land.north_m,
                                                   position.east_m - land.east_m)
        delay = self.params["LAND_DISARMDELAY"]
        if (self.armed and delay > 0.0
                and self.time_s - record["touchdown_time_s"] >= delay - 1e-9):
            self.set_armed(False)
            record["disarm_time_s"] = self.time_s
            distance = math.hypot(position.north_m - land.north_m, position.east_m - land.east_m)
            self.navigator.notices.append("Auto disarmed")
            self.navigator.notices.append(f"Distance from LAND point={distance:.2f}m")

    def run_until(self, time_s: float, should_stop: Callable[[], bool] | None = None) -> bool:
        """Step until the clock reaches `time_s`; False if `should_stop()` ended it early."""
        _check_finite("run_until", time_s)
        end_steps = round(time_s / self.clock.period_s)
        while self.clock.steps < end_steps:
            if self.stop_reason is not None or (should_stop is not None and should_stop()):
                return False
            self.step()
        return True

    def close(self) -> None:
        """Close the truth log."""
        if self.truth_log is not None:
            self.truth_log.close()

    def _track_metrics(self, state: KinematicState, cross_track_m: float | None) -> None:
        n, e = float(state.north_m[0]), float(state.east_m[0])
        for index, item in enumerate(self.mission.items):
            if not isinstance(item, DoJump):
                d = math.hypot(n - item.north_m, e - item.east_m)
                if d < self._closest_m[index]:
                    self._closest_m[index] = d
        # Against the mission's legs (the first from the start), not the path followed: a turn
        # started before the corner is measured by how far it strays from both legs. From the
        # first waypoint on, so the capture of the first leg is not counted.
        if (cross_track_m is not None and self.mode == FlightMode.AUTO and self.passes
                and not self.navigator.mission_finished):
            item = self.mission.items[self.current_item]
            if isinstance(item, NavWaypoint):
                self.max_cross_track_m = max(self.max_cross_track_m,
                                             distance_to_legs_m(self._legs, n, e))

    def _log(self, s: KinematicState, cross_track_m: float | None, guided_active: bool) -> None:
        assert self.truth_log is not None
        sp = self.last_setpoint
        c = self.last_command
        w = self.last_wind_ned_mps
        v = s.velocity_ned_mps[0]
        row: dict[str, float | int | str | None] = {
            "time_s": self.time_s, "time_boot_ms": self.time_boot_ms,
            "north_m": s.north_m[0], "east_m": s.east_m[0], "down_m": s.down_m[0],
            "altitude_m": -s.down_m[0],
            "vn_mps": v[0], "ve_mps": v[1], "vd_mps": v[2],
            "roll_rad": s.roll_rad[0], "pitch_rad": s.pitch_rad[0], "yaw_rad": s.yaw_rad[0],
            "p_radps": s.p_radps[0], "q_radps": s.q_radps[0], "r_radps": s.r_radps[0],
            "airspeed_mps": s.airspeed_mps[0], "groundspeed_mps": s.groundspeed_mps[0],
            "course_rad": s.course_rad[0],
            "alpha_rad": s.alpha_rad[0], "beta_rad": s.beta_rad[0], "throttle": s.throttle[0],
            "wind_n_mps": w[0], "wind_e_mps": w[1], "wind_d_mps": w[2],
            "mode": self.mode.name, "mission_item": self.current_item,
            "cmd_roll_rad": c.roll_rad, "cmd_pitch_rad": c.pitch_rad,
            "cmd_airspeed_mps": c.airspeed_mps,
            "guided_active": int(guided_active),
            "sp_roll_rad": sp.roll_rad if sp else None,
            "sp_pitch_rad": sp.pitch_rad if sp else None,
            "sp_thrust": sp.thrust if sp else None,
            "sp_received_s": sp.received_s if sp else None,
            "cross_track_m": cross_track_m,
        }
        row = {k: (float(val) if isinstance(val, np.floating) else val) for k, val in row.items()}
        self.truth_log.write(row, self.aircraft.full_state()[0])

    # ------------------------------------------------------------- construction
    @staticmethod
    def from_scenario(scenario: Scenario, truth_log_path: str | Path | None = None,
                      aircraft: AircraftBatch | None = None,
                      wind: WindSource | None = None) -> Simulation:
        """Build the aircraft, wind, parameters and mission a scenario describes.

        AIRSPEED_CRUISE is the aircraft's airspeed_mps unless [parameters] sets it.
        """
        params = scenario.parameter_table()
        if aircraft is None:
            aircraft, built_wind = build_aircraft_and_wind(scenario)
            wind = wind if wind is not None else built_wind
        assert aircraft is not None
        body = aircraft
        writer = (TruthLogWriter(truth_log_path, body.state_names())
                  if truth_log_path is not None else None)
        return Simulation(
            body, mission_from_waypoints(scenario.waypoints, scenario.mission.end_action),
            params=params,
            wind=wind if wind is not None else build_wind(scenario),
            control_period_s=scenario.simulation.control_period_s, truth_log=writer,
            log_every_n_steps=scenario.simulation.log_every_n_steps,
            arduplane_roll_response=scenario.aircraft.roll_response == "arduplane",
            energy_throttle=scenario.aircraft.model == "6dof")


def mission_item_from_config(w: WaypointConfig) -> MissionItem:
    """The mission item a [[waypoints]] entry stands for."""
    if w.action == "pass":
        return NavWaypoint(w.north_m, w.east_m, w.altitude_m, w.acceptance_radius_m, w.pass_by_m)
    if w.action == "loiter_unlimited":
        return NavLoiterUnlimited(w.north_m, w.east_m, w.altitude_m, w.loiter_radius_m)
    if w.action == "loiter_turns":
        return NavLoiterTurns(w.north_m, w.east_m, w.altitude_m, w.turns, w.loiter_radius_m)
    return NavLoiterTime(w.north_m, w.east_m, w.altitude_m, w.loiter_time_s, w.loiter_radius_m)


def mission_from_waypoints(waypoints: list[WaypointConfig], end_action: str) -> Mission:
    """The Mission of a scenario's [[waypoints]] and [mission].end_action."""
    if end_action not in ("loop", "loiter", "rtl"):
        raise ValueError(f"end_action must be loop, loiter or rtl, got {end_action!r}")
    return Mission(tuple(mission_item_from_config(w) for w in waypoints),
                   end_action)  # type: ignore[arg-type]
