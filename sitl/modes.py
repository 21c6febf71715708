"""Flight modes of the SITL autopilot and the logic that turns a mode into a command.

`FlightMode` carries ArduPlane's custom_mode numbers (HEARTBEAT.custom_mode) so the MAVLink
layer can send and accept them unchanged. The SITL flies four of them:

* AUTO -- the mission (`sitl.path_manager`). Entering AUTO resumes the current item, its leg
  starting where the aircraft is.
* GUIDED -- external roll and pitch setpoints (SET_ATTITUDE_TARGET) clamped to the roll and
  pitch limits. A setpoint older than GUIDED_TIMEOUT_S (sim clock) hands roll and pitch back to
  the autopilot, which loiters (WP_LOITER_RAD) around the guided point; the mode stays
  GUIDED. The guided point is the position when GUIDED was entered, or the DO_REPOSITION
  point (`set_guided_point`, which also enters GUIDED, as ArduPlane's DO_REPOSITION does).
* LOITER -- circle the position where LOITER was entered, at that altitude.
* RTL -- circle home at RTL_ALTITUDE (or the altitude when RTL was entered if it is -1). The
  orbit vector field far from its circle points at the centre, so RTL flies straight home.

* TAKEOFF, FBWA -- `sitl.takeoff_landing`: climb out at full throttle to TKOFF_ALT then
  loiter; wings level with centred sticks.

MANUAL and CIRCLE need a pilot's sticks; `Navigator.set_mode` refuses them.

In every mode the command then goes through ArduPlane's stall prevention and the roll-limit
protection of `sitl.autopilot`: the roll limit shrinks to the load-factor limit at the
smoothed airspeed, the roll command passes the roll reference model (an aircraft with
`roll_response = "arduplane"`) and the overshoot bound,
and the pitch drops below AIRSPEED_MIN. GUIDED setpoints with the thrust ignored fly the
energy-holding airspeed; a setpoint whose mask takes q's yaw carries a direct rudder demand.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import IntEnum

from sitl.autopilot import (
    AttitudeCommand,
    OuterLoopGains,
    OuterLoopInput,
    OuterLoops,
    RollReference,
    clamp,
    energy_airspeed_mps,
    roll_limit_protected_rad,
    stall_roll_limit_rad,
    underspeed_pitch_rad,
)
from sitl.mission import Mission, NavLand
from sitl.parameters import ParameterTable
from sitl.path_follower import GuidanceCommand, OrbitPath, VectorFieldGains, follow
from sitl.path_manager import PathManager, Point3
from sitl.takeoff_landing import (
    Landing,
    LandingParameters,
    LandingStage,
    NavTakeoff,
    Takeoff,
    TakeoffPlan,
    fbwa_command,
)

GUIDED_TIMEOUT_S = 3.0
"""A GUIDED attitude target older than this hands control back (fixed in ArduPlane's code)."""

AIRSPEED_SMOOTHING_S = 0.45
"""Time constant of the airspeed stall prevention reads (ArduPlane: 0.8/0.2 at 10 Hz)."""


class FlightMode(IntEnum):
    """ArduPlane custom_mode numbers."""

    MANUAL = 0
    CIRCLE = 1
    FBWA = 5
    AUTO = 10
    RTL = 11
    LOITER = 12
    TAKEOFF = 13
    GUIDED = 15


SUPPORTED_MODES: frozenset[FlightMode] = frozenset(
    {FlightMode.AUTO, FlightMode.GUIDED, FlightMode.LOITER, FlightMode.RTL, FlightMode.FBWA,
     FlightMode.TAKEOFF}
)


def parse_mode(mode: FlightMode | int | str) -> FlightMode:
    """A FlightMode from itself, its number or its name (any case); ValueError otherwise."""
    if isinstance(mode, FlightMode):
        return mode
    if isinstance(mode, str):
        try:
            return FlightMode[mode.strip().upper()]
        except KeyError:
            raise ValueError(f"unknown flight mode {mode!r}") from None
    try:
        return FlightMode(mode)
    except ValueError:
        raise ValueError(f"unknown flight mode number {mode!r}") from None


@dataclass(frozen=True)
class AttitudeSetpoint:
    """A GUIDED attitude setpoint as received (not yet clamped) and when (sim clock)."""

    roll_rad: float
    pitch_rad: float
    thrust: float | None
    received_s: float
    rudder_fraction: float | None = None  # None: the rudder stays the autopilot's

    def __post_init__(self) -> None:
        if self.rudder_fraction is not None and not (math.isfinite(self.rudder_fraction)
                                                     and -1.0 <= self.rudder_fraction <= 1.0):
            raise ValueError(f"rudder_fraction must lie in [-1, 1], got {self.rudder_fraction}")
        if not (math.isfinite(self.roll_rad) and math.isfinite(self.pitch_rad)):
            raise ValueError(f"attitude setpoint must be finite, got roll {self.roll_rad}, "
                             f"pitch {self.pitch_rad}")
        if self.thrust is not None and not (math.isfinite(self.thrust)
                                            and 0.0 <= self.thrust <= 1.0):
            raise ValueError(f"thrust must lie in [0, 1], got {self.thrust}")


@dataclass(frozen=True)
class AttitudeAxes:
    """Which Euler angles of a SET_ATTITUDE_TARGET's q the autopilot takes."""

    roll: bool
    pitch: bool
    yaw: bool


def attitude_target_axes(type_mask: int) -> AttitudeAxes:
    """ArduPlane's reading of SET_ATTITUDE_TARGET.type_mask (GCS_MAVLINK_Plane::
    handle_set_attitude_target): with the mask inverted (a set bit = used), an axis is taken
    from q when its body-rate bit (1 roll, 2 pitch, 4 yaw) or the attitude bit (128) is used.
    So 71 (rates and throttle ignored) takes all three, the yaw as a direct rudder demand,
    and 196 (attitude, yaw rate and throttle ignored) takes roll and pitch only."""
    used = ~int(type_mask) & 0xFF
    attitude = bool(used & 128)
    return AttitudeAxes(attitude or bool(used & 1), attitude or bool(used & 2),
                        attitude or bool(used & 4))


@dataclass(frozen=True)
class ModeChange:
    """One mode transition, for the report and the MAVLink layer's STATUSTEXT."""

    time_s: float
    old: FlightMode
    new: FlightMode
    reason: str


@dataclass(frozen=True)
class NavigatorOutput:
    """The command of one control period and what produced it."""

    command: AttitudeCommand
    guidance: GuidanceCommand | None  # None while GUIDED setpoints fly the aircraft
    guided_active: bool
    reached: tuple[int, ...]


class Navigator:
    """The mode state machine over the path manager, the path follower and the outer loops.

    Pure: time and the aircraft's sample are passed in; no clock, no I/O.
    """

    def __init__(self, params: ParameterTable, mission: Mission, home: Point3, start: Point3,
                 time_s: float = 0.0) -> None:
        self.params = params
        self.home = home
        self.loops = OuterLoops()
        self._manager = PathManager(mission, start)
        self._mode = FlightMode.AUTO
        self._loiter_point = start
        self._guided_point = start
        self._rtl_point = Point3(home.north_m, home.east_m, start.altitude_m)
        self._setpoint: AttitudeSetpoint | None = None
        self.mode_changes: list[ModeChange] = []
        self._time_s = time_s
        self.trim_pitch_rad = 0.0
        self._smoothed_airspeed_mps: float | None = None
        self._gains_at: tuple[int, OuterLoopGains] | None = None
        self._guided_altitude_ref_m: float | None = None
        # ArduPlane's roll step response (`RollReference`), when the aircraft asks for it.
        self.roll_reference: RollReference | None = None
        # TECS-like energy-holding airspeed in GUIDED with the thrust ignored: for a model
        # whose height costs speed (the 6-DOF), not for the kinematic one.
        self.energy_throttle = False
        self._course_rad = 0.0
        self._takeoff: Takeoff | None = None
        self._takeoff_item: int | None = None
        self._landing: Landing | None = None
        self._landing_item: int | None = None
        self._landing_texts_seen = 0
        self._on_ground = False
        self._last_pitch_cmd_rad = 0.0
        self.notices: list[str] = []
        """STATUSTEXTs the autopilot sends on its own (the landing's), in order."""

    def start_on_ground(self) -> None:
        """A ground start: MANUAL, as ArduPlane after boot (no mode change recorded)."""
        self._mode = FlightMode.MANUAL

    def start_trimmed(self, pitch_rad: float) -> None:
        """Record the start's (trim) pitch and preload the altitude loop with it."""
        if not math.isfinite(pitch_rad):
            raise ValueError(f"trim pitch must be finite, got {pitch_rad}")
        self.trim_pitch_rad = pitch_rad
        self.loops.reset(self.parameter_gains(), pitch_rad)

    @property
    def mode(self) -> FlightMode:
        return self._mode

    @property
    def mission(self) -> Mission:
        return self._manager.mission

    @property
    def current_item(self) -> int:
        """Index (0-based, home excluded) of the mission item AUTO flies."""
        return self._manager.current_index

    @property
    def mission_finished(self) -> bool:
        return self._manager.finished

    @property
    def guided_point(self) -> Point3:
        return self._guided_point

    @property
    def last_setpoint(self) -> AttitudeSetpoint | None:
        return self._setpoint

    def set_mission(self, mission: Mission, position: Point3) -> None:
        """Replace the mission (a MAVLink upload); AUTO continues at item 0 from `position`."""
        self._manager = PathManager(mission, position)
        self._landing = None

    def set_current_item(self, index: int, position: Point3) -> None:
        """MISSION_SET_CURRENT: fly item `index` next, its leg starting at `position`."""
        self._manager.set_current(index, position)
        self._landing = None

    @property
    def landing(self) -> Landing | None:
        """The NAV_LAND being flown in AUTO, or the last one (None: none yet)."""
        return self._landing

    @property
    def is_landing(self) -> bool:
        """In AUTO on a NAV_LAND and not yet on the runway (ArduPlane's is_landing)."""
        item = self.mission.items[self.current_item] if self.mission.items else None
        return (self._mode == FlightMode.AUTO and isinstance(item, NavLand)
                and not (self._landing is not None
                         and self._landing.stage == LandingStage.ROLLOUT))

    @property
    def is_taking_off(self) -> bool:
        """Climbing out in TAKEOFF or on a NAV_TAKEOFF (ArduPlane's is_taking_off)."""
        if self._mode == FlightMode.TAKEOFF:
            return self._takeoff is not None and not self._takeoff.complete
        item = self.mission.items[self.current_item] if self.mission.items else None
        return self._mode == FlightMode.AUTO and isinstance(item, NavTakeoff)

    def _change(self, new: FlightMode, time_s: float, reason: str) -> None:
        if new != self._mode:
            self.mode_changes.append(ModeChange(time_s, self._mode, new, reason))
        self._mode = new

    def set_mode(self, mode: FlightMode | int | str, position: Point3, time_s: float,
                 reason: str = "command") -> None:
        """Switch mode; entering a mode captures what it needs of `position`."""
        new = parse_mode(mode)
        if new not in SUPPORTED_MODES:
            supported = ", ".join(sorted(m.name for m in SUPPORTED_MODES))
            raise ValueError(f"mode {new.name} needs a pilot; the SITL flies {supported}")
        if new == self._mode:
            return
        if self._mode == FlightMode.GUIDED:
            self._setpoint = None
        if new == FlightMode.AUTO:
            self._manager.restart_leg(position)
            self._landing = None  # a resumed landing starts its slope here
        elif new == FlightMode.GUIDED:
            self._guided_point = position
            self._setpoint = None
        elif new == FlightMode.LOITER:
            self._loiter_point = position
        elif new == FlightMode.RTL:
            hold_m = self.params["RTL_ALTITUDE"]
            altitude = (position.altitude_m if hold_m < 0.0
                        else self.home.altitude_m + hold_m)
            self._rtl_point = Point3(self.home.north_m, self.home.east_m, altitude)
        elif new == FlightMode.TAKEOFF:
            self._takeoff_item = None
            self._takeoff = Takeoff(TakeoffPlan.enter(position, self._course_rad,
                                                      self.home.altitude_m,
                                                      self.params["TKOFF_ALT"]))
        self._change(new, time_s, reason)

    def set_guided_point(self, point: Point3, time_s: float) -> None:
        """DO_REPOSITION: loiter around `point`, entering GUIDED if not in it."""
        if self._mode != FlightMode.GUIDED:
            self._change(FlightMode.GUIDED, time_s, "reposition")
        self._guided_point = point
        self._setpoint = None

    def set_attitude_target(self, roll_rad: float, pitch_rad: float, thrust: float | None,
                            time_s: float, rudder_fraction: float | None = None) -> None:
        """SET_ATTITUDE_TARGET in GUIDED; ValueError outside GUIDED or for bad values.
        `rudder_fraction` is a direct rudder demand (`rudder_fraction_from_yaw`), None to
        leave the rudder to the autopilot."""
        if self._mode != FlightMode.GUIDED:
            raise ValueError(f"attitude targets are accepted in GUIDED only (mode is "
                             f"{self._mode.name})")
        self._setpoint = AttitudeSetpoint(
            float(roll_rad), float(pitch_rad), None if thrust is None else float(thrust),
            time_s, None if rudder_fraction is None else float(rudder_fraction))

    def is_landing_item(self) -> bool:
        """True when the current mission item is a NAV_LAND."""
        return bool(self.mission.items) and isinstance(self.mission.items[self.current_item],
                                                       NavLand)

    def guided_active(self, time_s: float) -> bool:
        """True while a GUIDED setpoint is younger than GUIDED_TIMEOUT_S."""
        return (self._mode == FlightMode.GUIDED and self._setpoint is not None
                and time_s - self._setpoint.received_s <= GUIDED_TIMEOUT_S)

    def _orbit(self, centre: Point3) -> OrbitPath:
        return OrbitPath(centre.north_m, centre.east_m, centre.altitude_m,
                         self.params.loiter_radius_m, self.params.loiter_direction)

    def stall_limited_gains(self, sample: OuterLoopInput, dt_s: float) -> OuterLoopGains:
        """The parameters' gains with the roll limit of stall prevention at the smoothed
        airspeed (first-order, AIRSPEED_SMOOTHING_S, as ArduPlane smooths its airspeed for
        `update_load_factor`); unchanged when the sample has no airspeed."""
        gains = self.parameter_gains()
        if sample.airspeed_mps is None:
            return gains
        if self._smoothed_airspeed_mps is None:
            self._smoothed_airspeed_mps = sample.airspeed_mps
        else:
            weight = min(1.0, dt_s / AIRSPEED_SMOOTHING_S)
            self._smoothed_airspeed_mps += weight * (sample.airspeed_mps
                                                     - self._smoothed_airspeed_mps)
        limit = stall_roll_limit_rad(gains.roll_limit_rad, self._smoothed_airspeed_mps,
                                     gains.airspeed_min_mps)
        return gains if limit == gains.roll_limit_rad else replace(gains, roll_limit_rad=limit)

    def parameter_gains(self) -> OuterLoopGains:
        """`OuterLoopGains.from_parameters` of the table, built again only once it changed
        (the outer loops read it every substep; a parameter set reaches the next one)."""
        version = self.params.version
        if self._gains_at is None or self._gains_at[0] != version:
            self._gains_at = (version, OuterLoopGains.from_parameters(self.params))
        return self._gains_at[1]

    def _auto_takeoff(self, item: NavTakeoff, position: Point3, sample: OuterLoopInput,
                      groundspeed_mps: float, gains: OuterLoopGains, cruise: float,
                      time_s: float, dt_s: float) -> NavigatorOutput:
        """AUTO on a NAV_TAKEOFF item: TAKEOFF's climb to the item's altitude; once there,
        the next item (its leg starting here) and the takeoff counted as reached."""
        index = self.current_item
        plan = TakeoffPlan(position, self._course_rad, self.home.altitude_m + item.altitude_m)
        if self._takeoff is None or self._takeoff_item != index:
            self._takeoff = Takeoff(plan)
            self._takeoff_item = index
        takeoff = self._takeoff
        path = takeoff.path(position, self.params.loiter_radius_m, self.params.loiter_direction)
        reached: tuple[int, ...] = ()
        if takeoff.complete and index + 1 < len(self.mission.items):
            self._manager.set_current(index + 1, position)
            self._takeoff_item = None
            reached = (index,)
        vf = VectorFieldGains(math.radians(self.params["VF_CHI_INF_DEG"]),
                              self.params["VF_K_LINE"], self.params["VF_K_ORBIT"])
        guidance = follow(path, position.north_m, position.east_m, groundspeed_mps, vf)
        command = self.loops.command(gains, sample, guidance.course_rad, guidance.altitude_m,
                                     takeoff.airspeed_mps(cruise, gains.airspeed_max_mps),
                                     guidance.roll_feedforward_rad, dt_s)
        return NavigatorOutput(command, guidance, False, reached)

    def landing_parameters(self) -> LandingParameters:
        """The LAND_* / TECS_LAND_* parameters; the approach airspeed within the limits."""
        p = self.params
        approach = p["TECS_LAND_ARSPD"]
        if approach < 0.0:
            approach = p["AIRSPEED_CRUISE"]
        return LandingParameters(
            p["LAND_FLARE_ALT"], p["LAND_FLARE_SEC"], math.radians(p["LAND_PITCH_DEG"]),
            clamp(approach, p["AIRSPEED_MIN"], p["AIRSPEED_MAX"]), p["TECS_LAND_SINK"],
            math.radians(p["LEVEL_ROLL_LIMIT"]))

    def _auto_land(self, item: NavLand, position: Point3, sample: OuterLoopInput,
                   groundspeed_mps: float, gains: OuterLoopGains, on_ground: bool,
                   dt_s: float) -> NavigatorOutput:
        """AUTO on a NAV_LAND item (`sitl.takeoff_landing.Landing`)."""
        index = self.current_item
        if self._landing is None or self._landing_item != index:
            self._landing = Landing(item, self._manager.leg_start, position, groundspeed_mps,
                                    self.landing_parameters())
            self._landing_item = index
            self._landing_texts_seen = 0
        landing = self._landing
        demand = landing.update(position, sample.course_rad, sample.climb_rate_mps,
                                groundspeed_mps, on_ground, self._last_pitch_cmd_rad, dt_s)
        self.notices.extend(landing.texts[self._landing_texts_seen:])
        self._landing_texts_seen = len(landing.texts)
        if landing.stage == LandingStage.ROLLOUT:
            # On the wheels: wings and nose level, throttle closed, brakes on.
            self.loops.reset(gains, 0.0)
            return NavigatorOutput(AttitudeCommand(0.0, 0.0, demand.airspeed_mps), None,
                                   False, ())
        if demand.roll_limit_rad is not None:
            gains = replace(gains, roll_limit_rad=max(min(gains.roll_limit_rad,
                                                          demand.roll_limit_rad), 1e-3))
        vf = VectorFieldGains(math.radians(self.params["VF_CHI_INF_DEG"]),
                              self.params["VF_K_LINE"], self.params["VF_K_ORBIT"])
        guidance = follow(demand.path, position.north_m, position.east_m, groundspeed_mps, vf)
        command = self.loops.command(gains, sample, guidance.course_rad, demand.altitude_m,
                                     demand.airspeed_mps, guidance.roll_feedforward_rad, dt_s)
        if demand.pitch_rad is not None:
            command = replace(command, pitch_rad=clamp(demand.pitch_rad, gains.pitch_min_rad,
                                                       gains.pitch_max_rad))
        if demand.throttle_closed:
            command = replace(command, airspeed_mps=demand.airspeed_mps)
        return NavigatorOutput(command, guidance, False, ())

    def step(self, position: Point3, sample: OuterLoopInput, groundspeed_mps: float,
             time_s: float, dt_s: float, on_ground: bool = False) -> NavigatorOutput:
        """The stabilised command for the next control period (`on_ground`: the wheels are
        on the runway, which ends a landing's flare)."""
        gains = self.stall_limited_gains(sample, dt_s)
        self._on_ground = on_ground
        out = self._step(gains, position, sample, groundspeed_mps, time_s, dt_s)
        shaped = out.command.roll_rad
        if self.roll_reference is not None:
            shaped = self.roll_reference.update(shaped, dt_s)
        roll = roll_limit_protected_rad(shaped, gains.roll_limit_rad, sample.roll_rad)
        pitch = out.command.pitch_rad
        flaring = (self._mode == FlightMode.AUTO and self._landing is not None
                   and self._landing.flaring and self.is_landing_item())
        if sample.airspeed_mps is not None and not flaring:
            pitch = underspeed_pitch_rad(pitch, sample.airspeed_mps, gains.airspeed_min_mps,
                                         gains.pitch_min_rad)
        self._last_pitch_cmd_rad = pitch
        return replace(out, command=replace(out.command, roll_rad=roll, pitch_rad=pitch))

    def _step(self, gains: OuterLoopGains, position: Point3, sample: OuterLoopInput,
              groundspeed_mps: float, time_s: float, dt_s: float) -> NavigatorOutput:
        cruise = self.params["AIRSPEED_CRUISE"]
        self._course_rad = sample.course_rad
        if self._mode == FlightMode.FBWA:
            return NavigatorOutput(fbwa_command(self.trim_pitch_rad, cruise), None, False, ())
        if self._mode == FlightMode.MANUAL:
            # No pilot: sticks centred, throttle closed (only a ground start is in MANUAL).
            return NavigatorOutput(AttitudeCommand(0.0, 0.0, 0.0), None, False, ())
        if self.guided_active(time_s):
            assert self._setpoint is not None
            roll, pitch = OuterLoops.clamp_attitude(gains, self._setpoint.roll_rad,
                                                    self._setpoint.pitch_rad)
            thrust = self._setpoint.thrust
            if self._guided_altitude_ref_m is None:
                self._guided_altitude_ref_m = position.altitude_m
            if thrust is None and not self.energy_throttle:
                airspeed = cruise
            elif thrust is None:
                # ArduPlane keeps TECS on the throttle when GUIDED ignores the thrust: the
                # speed demand holds the energy of cruise at the altitude GUIDED took over at.
                airspeed = clamp(energy_airspeed_mps(cruise, self._guided_altitude_ref_m,
                                                     position.altitude_m),
                                 gains.airspeed_min_mps, gains.airspeed_max_mps)
            else:
                airspeed = gains.airspeed_min_mps + thrust * (gains.airspeed_max_mps
                                                              - gains.airspeed_min_mps)
            # The loops resume from the trim when the setpoints time out, not from stale sums.
            self.loops.reset(gains, self.trim_pitch_rad)
            return NavigatorOutput(AttitudeCommand(roll, pitch, airspeed,
                                                   self._setpoint.rudder_fraction),
                                   None, True, ())
        self._guided_altitude_ref_m = None
        reached: tuple[int, ...] = ()
        item = self.mission.items[self.current_item] if self.mission.items else None
        if self._mode == FlightMode.AUTO and isinstance(item, NavLand):
            return self._auto_land(item, position, sample, groundspeed_mps, gains,
                                   self._on_ground, dt_s)
        if self._mode == FlightMode.AUTO and isinstance(item, NavTakeoff):
            return self._auto_takeoff(item, position, sample, groundspeed_mps, gains, cruise,
                                      time_s, dt_s)
        if self._mode == FlightMode.AUTO:
            out = self._manager.update(position, dt_s, self.params["WP_RADIUS"],
                                       self.params["WP_LOITER_RAD"], groundspeed_mps)
            reached = out.reached
            path = out.path
            if out.finished and self.mission.end_action == "rtl":
                self.set_mode(FlightMode.RTL, position, time_s, "mission complete")
                path = self._orbit(self._rtl_point)
        elif self._mode == FlightMode.GUIDED:
            path = self._orbit(self._guided_point)
        elif self._mode == FlightMode.LOITER:
            path = self._orbit(self._loiter_point)
        elif self._mode == FlightMode.TAKEOFF and self._takeoff is not None:
            path = self._takeoff.path(position, self.params.loiter_radius_m,
                                      self.params.loiter_direction)
            cruise = self._takeoff.airspeed_mps(cruise, gains.airspeed_max_mps)
        else:
            path = self._orbit(self._rtl_point)
        vf = VectorFieldGains(math.radians(self.params["VF_CHI_INF_DEG"]),
                              self.params["VF_K_LINE"], self.params["VF_K_ORBIT"])
        guidance = follow(path, position.north_m, position.east_m, groundspeed_mps, vf)
        command = self.loops.command(gains, sample, guidance.course_rad, guidance.altitude_m,
                                     cruise, guidance.roll_feedforward_rad, dt_s)
        return NavigatorOutput(command, guidance, False, reached)
