"""ArduPlane's TAKEOFF and FBWA modes as the SITL flies them without a pilot.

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

Pure: positions and parameters in, paths and commands out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sitl.autopilot import AttitudeCommand
from sitl.mission import NavWaypoint
from sitl.path_follower import LinePath, OrbitPath
from sitl.path_manager import Point3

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
