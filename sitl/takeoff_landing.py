"""ArduPlane's TAKEOFF and FBWA modes as the SITL flies them without a pilot, and its
slope landing (NAV_LAND).

TAKEOFF (mode 13, ArduPlane's mode_takeoff): hold the heading the aircraft had when the mode
was entered, at full throttle (the airspeed demand is AIRSPEED_MAX, so the speed loop
saturates the throttle) and with the altitude loop climbing towards home + TKOFF_ALT; once
within `TAKEOFF_DONE_MARGIN_M` of that height, loiter (WP_LOITER_RAD) around the point where
the climb ended, still in TAKEOFF, as ArduPlane does once its takeoff is complete.

FBWA (mode 5) with centred sticks: wings level and the trim pitch, the throttle keeping the
cruise airspeed. ArduPlane's FBWA takes the throttle from the pilot's stick; with no pilot
the SITL holds the cruise speed instead (docs/mavlink-vehicle.md).

NAV_TAKEOFF (`NavTakeoff`) in AUTO flies the same climb to the item's altitude, then AUTO
goes on to the next item, as ArduPlane's takeoff item completes at its altitude.

NAV_LAND (`sitl.mission.NavLand`, `Landing`) as ArduPlane's standard glide-slope landing
(AP_Landing_Slope) flies it, stage by stage:

* approach: along the line from the previous waypoint through the landing point (the
  course kept on it 200 m beyond, as ArduPlane moves its L1 point), the altitude demand on
  the glide slope `GlideSlope` -- from the previous waypoint's height down to an aim height
  above the landing point -- at TECS_LAND_ARSPD (-1: cruise). The approach stage proper
  starts once lined up (course within 10 deg and < 5 m off the line), or lined up, below the
  previous waypoint and 15 % along, or half-way along;
* flare (ArduPlane's SLOPE_STAGE_FINAL), on the approach once the height above the landing
  point is at most LAND_FLARE_ALT, or at most the smoothed sink rate times LAND_FLARE_SEC
  past half the leg -- or anywhere past the landing point: throttle closed, bank within
  LEVEL_ROLL_LIMIT, pitch at least LAND_PITCH_DEG, and the pitch flying a sink-rate demand
  that goes from the one at flare entry to TECS_LAND_SINK at the ground (`flare_sink_mps`,
  `Landing.flare_pitch_rad`);
* touchdown and roll-out: on the runway (the ground model), throttle closed and brakes on,
  wings and nose level, until the aircraft stops; LAND_DISARMDELAY after it stopped flying
  (touched down) the vehicle disarms (`Simulation`).

The STATUSTEXTs are ArduPlane's: "Landing approach start at <h>m", "Landing glide slope <a>
degrees", "Flare <h>m sink=<s> speed=<v> dist=<d>", and after the disarm "Auto disarmed",
"Distance from LAND point=<d>m". The stall-prevention nose-down of an underspeed is off in
the flare, as TECS's underspeed handling is while landing.

Pure: positions and parameters in, paths and commands out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

from sitl.autopilot import AttitudeCommand, clamp
from sitl.mission import NavLand, NavWaypoint
from sitl.path_follower import LinePath, OrbitPath
from sitl.path_manager import Point3
from vision.frames import wrap_pi

TAKEOFF_DONE_MARGIN_M = 2.0
"""Takeoff counts as complete this close below its target height (ArduPlane checks the
height reached, less a small margin, before it levels off)."""

CLIMB_LINE_LENGTH_M = 10_000.0
"""Length of the climb-out line along the entry heading (never reached: the climb ends
first)."""


@dataclass(frozen=True)
class NavTakeoff(NavWaypoint):
    """MAV_CMD_NAV_TAKEOFF as ArduPlane flies it: climb on the present heading at full
    throttle to `altitude_m` above home, then go on to the next item. Its point is home
    (ArduPlane ignores a takeoff item's latitude and longitude)."""


@dataclass(frozen=True)
class TakeoffPlan:
    """The climb-out of one TAKEOFF: entry point, heading and target height."""

    origin: Point3
    course_rad: float
    target_altitude_m: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.course_rad) and math.isfinite(self.target_altitude_m)):
            raise ValueError(f"TakeoffPlan needs a finite course and height, got {self}")

    @staticmethod
    def enter(position: Point3, course_rad: float, home_altitude_m: float,
              takeoff_altitude_m: float) -> TakeoffPlan:
        """TAKEOFF entered at `position` flying `course_rad`: climb to home + TKOFF_ALT."""
        return TakeoffPlan(position, course_rad, home_altitude_m + takeoff_altitude_m)

    def climb_line(self) -> LinePath:
        o = self.origin
        return LinePath(o.north_m, o.east_m, self.target_altitude_m,
                        o.north_m + CLIMB_LINE_LENGTH_M * math.cos(self.course_rad),
                        o.east_m + CLIMB_LINE_LENGTH_M * math.sin(self.course_rad),
                        self.target_altitude_m)

    def climbed(self, altitude_m: float) -> bool:
        """True once `altitude_m` is within the margin of the target height."""
        return altitude_m >= self.target_altitude_m - TAKEOFF_DONE_MARGIN_M


class Takeoff:
    """TAKEOFF's state: climbing along the plan, then loitering where the climb ended."""

    def __init__(self, plan: TakeoffPlan) -> None:
        self.plan = plan
        self.loiter_centre: Point3 | None = None

    @property
    def complete(self) -> bool:
        return self.loiter_centre is not None

    def path(self, position: Point3, loiter_radius_m: float,
             loiter_direction: int) -> LinePath | OrbitPath:
        """The path to follow this period; latches the loiter once the height is reached."""
        if self.loiter_centre is None and self.plan.climbed(position.altitude_m):
            self.loiter_centre = Point3(position.north_m, position.east_m,
                                        self.plan.target_altitude_m)
        if self.loiter_centre is None:
            return self.plan.climb_line()
        c = self.loiter_centre
        return OrbitPath(c.north_m, c.east_m, c.altitude_m, loiter_radius_m, loiter_direction)

    def airspeed_mps(self, cruise_mps: float, max_mps: float) -> float:
        """Full throttle (the highest airspeed demand) while climbing, cruise after."""
        return cruise_mps if self.complete else max_mps


def fbwa_command(trim_pitch_rad: float, cruise_mps: float) -> AttitudeCommand:
    """FBWA with the sticks centred: wings level, trim pitch, cruise airspeed."""
    return AttitudeCommand(0.0, trim_pitch_rad, cruise_mps)


# ------------------------------------------------------------------------ landing
LAND_PROJECTION_M = 200.0
"""ArduPlane keeps the landing's navigation point this far beyond the landing point, so an
overshoot never turns the aircraft back."""

LINED_UP_COURSE_RAD = math.radians(10.0)
"""Course error within which the approach counts as lined up (ArduPlane: 1000 cd)."""

ON_LINE_M = 5.0
"""Cross-track error within which the aircraft is on the approach line (ArduPlane's)."""

SINK_SMOOTHING_S = 0.45
"""Time constant of the sink-rate low-pass the flare reads (ArduPlane: 0.8 / 0.2 at 10 Hz)."""

FLARE_SINK_KP_RAD_PER_MPS = 0.1
"""Flare pitch per m/s of sink-rate error. A pitch change d_theta changes the sink rate by
about V d_theta once the flight path follows (~1 s), so the loop gain is V kp, 1.7 at the
Aerosonde's 17 m/s flare speed: a well-closed loop without overshoot of the round-out."""

FLARE_SINK_KI_RAD_PER_M = 0.15
"""Integral of the flare's sink-rate error (rad per metre of excess sink): the nose keeps
rising as the idle throttle bleeds off airspeed, which the proportional term alone lags."""

IDLE_AIRSPEED_DEMAND_MPS = 1.0
"""Airspeed demand that closes the throttle: far below any flying speed, so the models'
throttle loops saturate at zero (they refuse a demand of zero)."""


@dataclass(frozen=True)
class LandingParameters:
    """The landing's parameters (SI units; angles in rad)."""

    flare_alt_m: float
    flare_sec_s: float
    pitch_min_rad: float
    approach_airspeed_mps: float
    land_sink_mps: float
    level_roll_limit_rad: float

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not math.isfinite(value):
                raise ValueError(f"LandingParameters.{name} must be finite, got {value}")
        if min(self.flare_alt_m, self.flare_sec_s, self.land_sink_mps,
               self.level_roll_limit_rad) < 0.0 or self.approach_airspeed_mps <= 0.0:
            raise ValueError(f"LandingParameters out of range: {self}")


@dataclass(frozen=True)
class GlideSlope:
    """The approach's glide slope, ArduPlane's `setup_landing_glide_slope`: with D the leg's
    length (at least 1 m), H the height to lose from the previous waypoint, V_g the
    groundspeed (at least 0.5 m/s), the sink rate to hold is w = H / max(D / V_g, 0.5 s);
    the aim height above the landing point is a = LAND_FLARE_SEC w (LAND_FLARE_ALT when that
    is not positive, at most 2 LAND_FLARE_ALT), and the slope is (H - a) / D. The altitude
    demand at distance s along the leg is h_prev - slope s."""

    start: Point3
    land: Point3
    slope: float
    aim_height_m: float

    @staticmethod
    def plan(start: Point3, land: Point3, groundspeed_mps: float,
             params: LandingParameters) -> GlideSlope:
        distance = max(math.hypot(land.north_m - start.north_m, land.east_m - start.east_m),
                       1.0)
        sink_height = start.altitude_m - land.altitude_m
        sink_time = max(distance / max(groundspeed_mps, 0.5), 0.5)
        aim = params.flare_sec_s * sink_height / sink_time
        if aim <= 0.0:
            aim = params.flare_alt_m
        if params.flare_alt_m > 0.0:
            aim = min(aim, 2.0 * params.flare_alt_m)
        return GlideSlope(start, land, (sink_height - aim) / distance, aim)

    @property
    def length_m(self) -> float:
        return max(math.hypot(self.land.north_m - self.start.north_m,
                              self.land.east_m - self.start.east_m), 1.0)

    @property
    def angle_rad(self) -> float:
        return math.atan(self.slope)

    @property
    def bearing_rad(self) -> float:
        return math.atan2(self.land.east_m - self.start.east_m,
                          self.land.north_m - self.start.north_m)

    def along_m(self, position: Point3) -> float:
        """Distance along the leg from its start (negative before it)."""
        b = self.bearing_rad
        return ((position.north_m - self.start.north_m) * math.cos(b)
                + (position.east_m - self.start.east_m) * math.sin(b))

    def cross_m(self, position: Point3) -> float:
        b = self.bearing_rad
        return (-(position.north_m - self.start.north_m) * math.sin(b)
                + (position.east_m - self.start.east_m) * math.cos(b))

    def proportion(self, position: Point3) -> float:
        """How far along the leg, 0 at the previous waypoint and 1 abeam the landing point."""
        return self.along_m(position) / self.length_m

    def altitude_m(self, position: Point3) -> float:
        """The altitude demand on the slope, never above the previous waypoint."""
        return self.start.altitude_m - self.slope * max(self.along_m(position), 0.0)

    def line(self) -> LinePath:
        """The approach line, carried LAND_PROJECTION_M past the landing point."""
        b = self.bearing_rad
        far = self.length_m + LAND_PROJECTION_M
        s = self.start
        return LinePath(s.north_m, s.east_m, s.altitude_m, s.north_m + far * math.cos(b),
                        s.east_m + far * math.sin(b), self.land.altitude_m)


def flare_sink_mps(height_m: float, flare_height_m: float, entry_sink_mps: float,
                   land_sink_mps: float) -> float:
    """The sink-rate demand in the flare: from the sink rate at flare entry (at the flare
    height) down to TECS_LAND_SINK at the ground, linearly in height, so the descent rounds
    out as it nears the runway and touches down at the landing sink rate."""
    if flare_height_m <= 0.0:
        return land_sink_mps
    fraction = clamp(height_m / flare_height_m, 0.0, 1.0)
    return land_sink_mps + fraction * max(entry_sink_mps - land_sink_mps, 0.0)


class LandingStage(StrEnum):
    NORMAL = "normal"  # flying the leg, not yet lined up
    APPROACH = "approach"
    FLARE = "flare"
    ROLLOUT = "rollout"  # on the runway


@dataclass(frozen=True)
class LandingCommand:
    """What the landing asks this period: the path to follow, its altitude and airspeed
    demands, and the limits of the flare (None outside it)."""

    path: LinePath
    altitude_m: float
    airspeed_mps: float
    roll_limit_rad: float | None
    pitch_rad: float | None  # the flare's pitch demand; None: the altitude loop's
    throttle_closed: bool


class Landing:
    """One NAV_LAND's state: the glide slope, the stage, the smoothed sink rate, the flare's
    altitude demand, and the STATUSTEXTs it produced (`texts`)."""

    def __init__(self, item: NavLand, start: Point3, position: Point3,
                 groundspeed_mps: float, params: LandingParameters) -> None:
        land = Point3(item.north_m, item.east_m, item.altitude_m)
        self.params = params
        self.slope = GlideSlope.plan(start, land, groundspeed_mps, params)
        self.stage = LandingStage.NORMAL
        self.sink_mps = 0.0
        self.flare_height_m = 0.0
        self.flare_entry_sink_mps = 0.0
        self.flare_entry_pitch_rad = 0.0
        self.flare_sink_integral_m = 0.0
        self.touchdown: Point3 | None = None
        self.texts: list[str] = [
            f"Landing approach start at {position.altitude_m - land.altitude_m:.1f}m",
            f"Landing glide slope {math.degrees(self.slope.angle_rad):.1f} degrees"]

    @property
    def flaring(self) -> bool:
        return self.stage in (LandingStage.FLARE, LandingStage.ROLLOUT)

    def update(self, position: Point3, course_rad: float, climb_rate_mps: float,
               groundspeed_mps: float, on_ground: bool, pitch_cmd_rad: float,
               dt_s: float) -> LandingCommand:
        """Advance the stages for this period (module docstring) and return the demands;
        `pitch_cmd_rad` is the last pitch command, where the flare's pitch law starts."""
        weight = min(1.0, dt_s / SINK_SMOOTHING_S)
        self.sink_mps += weight * (-climb_rate_mps - self.sink_mps)
        slope, p = self.slope, self.params
        proportion = slope.proportion(position)
        height = position.altitude_m - slope.land.altitude_m
        if self.stage == LandingStage.NORMAL:
            lined_up = abs(float(wrap_pi(course_rad - slope.bearing_rad))) < LINED_UP_COURSE_RAD
            on_line = abs(slope.cross_m(position)) < ON_LINE_M
            below = position.altitude_m < slope.start.altitude_m
            if ((proportion >= 0.0 and lined_up and on_line)
                    or (proportion > 0.15 and lined_up and below) or proportion > 0.5):
                self.stage = LandingStage.APPROACH
        if not self.flaring:
            approach = self.stage == LandingStage.APPROACH
            by_time = (p.flare_sec_s > 0.0 and height <= self.sink_mps * p.flare_sec_s
                       and proportion > 0.5)
            if (approach and (height <= p.flare_alt_m or by_time)) or proportion >= 1.0:
                self.stage = LandingStage.FLARE
                self.flare_height_m = max(height, 0.0)
                self.flare_entry_sink_mps = max(self.sink_mps, p.land_sink_mps)
                self.flare_entry_pitch_rad = pitch_cmd_rad
                distance = math.hypot(position.north_m - slope.land.north_m,
                                      position.east_m - slope.land.east_m)
                self.texts.append(f"Flare {height:.1f}m sink={self.sink_mps:.2f} "
                                  f"speed={groundspeed_mps:.1f} dist={distance:.1f}")
        if on_ground and self.stage == LandingStage.FLARE:
            self.stage = LandingStage.ROLLOUT
            self.touchdown = position
        if not self.flaring:
            return LandingCommand(slope.line(), slope.altitude_m(position),
                                  p.approach_airspeed_mps, None, None, False)
        sink = flare_sink_mps(height, self.flare_height_m, self.flare_entry_sink_mps,
                              p.land_sink_mps)
        pitch = self.flare_pitch_rad(-climb_rate_mps, sink, dt_s)
        return LandingCommand(slope.line(), position.altitude_m, IDLE_AIRSPEED_DEMAND_MPS,
                              p.level_roll_limit_rad, max(pitch, p.pitch_min_rad), True)

    def flare_pitch_rad(self, sink_mps: float, sink_demand_mps: float, dt_s: float) -> float:
        """The flare's pitch law, PI on the sink-rate error from the pitch at flare entry:
        theta = theta_0 + kp (w - w_c) + ki int (w - w_c) dt (TECS flies the flare on its
        sink-rate demand the same way)."""
        error = sink_mps - sink_demand_mps
        self.flare_sink_integral_m += error * dt_s
        return (self.flare_entry_pitch_rad + FLARE_SINK_KP_RAD_PER_MPS * error
                + FLARE_SINK_KI_RAD_PER_M * self.flare_sink_integral_m)
