"""Which path to follow now: the mission's current item and ArduPlane's waypoint switching.

A straight-line leg to waypoint w_i (from q_start) ends, as ArduPlane's `verify_nav_wp` has
it, when either

* the aircraft is within the acceptance distance of w_i: the item's own acceptance radius
  (NAV_WAYPOINT param2) when set, else the *turn distance* of the L1 controller
  (AP_L1_Control::turn_distance) d = min(WP_RADIUS, L1) * min(|turn|, 90 deg) / 90 deg,
  with L1 = damping * period * V_g / pi the L1 distance at groundspeed V_g and `turn` the
  change of direction at w_i, so that the turn onto the next leg starts before the corner;
  or
* it has crossed the finish line: the line through w_i perpendicular to the leg.

A pass-by item (param3 > 0) moves the finish line that far beyond w_i along the leg and has
no acceptance distance, so the aircraft flies *through* the waypoint. The acceptance distance
counts only once the aircraft has been farther than it since the item became current, so a
waypoint on top of the previous one is not reached again and again in place. The first leg
starts where the aircraft is when the item becomes current (ArduPlane's "previous waypoint =
current location"); later legs start at the waypoint just reached.

Loiter items fly an orbit; LOITER_TURNS counts the angle swept once the aircraft is on the
circle (within max(WP_RADIUS, 10 % of the radius)) and LOITER_TIME counts time there.
DO_JUMP items are resolved when the mission advances to them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sitl.mission import (
    DoJump,
    Mission,
    NavItem,
    NavLand,
    NavLoiterTime,
    NavLoiterTurns,
    NavLoiterUnlimited,
    NavWaypoint,
)
from sitl.path_follower import LinePath, OrbitPath, Path
from vision.frames import wrap_pi


@dataclass(frozen=True)
class Point3:
    """A position: north, east (m) and altitude above home (m)."""

    north_m: float
    east_m: float
    altitude_m: float

    def __post_init__(self) -> None:
        if not all(math.isfinite(v) for v in (self.north_m, self.east_m, self.altitude_m)):
            raise ValueError(f"Point3 must be finite, got {self}")


L1_PERIOD_S = 17.0
"""ArduPlane's NAVL1_PERIOD default."""

L1_DAMPING = 0.75
"""ArduPlane's NAVL1_DAMPING default."""


def turn_distance_m(wp_radius_m: float, turn_angle_rad: float,
                    groundspeed_mps: float | None) -> float:
    """AP_L1_Control::turn_distance(wp_radius, turn_angle): min(WP_RADIUS, L1) scaled by
    min(|turn|, 90 deg) / 90 deg, L1 = damping period V_g / pi (no L1 bound when the
    groundspeed is None)."""
    distance_90 = wp_radius_m
    if groundspeed_mps is not None:
        distance_90 = min(distance_90, L1_DAMPING * L1_PERIOD_S * groundspeed_mps / math.pi)
    turn = min(abs(turn_angle_rad), math.pi / 2)
    return distance_90 * turn / (math.pi / 2)


@dataclass(frozen=True)
class ManagerOutput:
    """The path to follow this step, items reached during it, and whether the mission ended."""

    path: Path
    reached: tuple[int, ...]
    finished: bool


def _point(item: NavItem) -> Point3:
    return Point3(item.north_m, item.east_m, item.altitude_m)


def _unit(dn: float, de: float) -> tuple[float, float] | None:
    norm = math.hypot(dn, de)
    if norm < 1e-9:
        return None
    return dn / norm, de / norm


class PathManager:
    """Walks a `Mission`: holds the current item, the start of the current leg and the
    loiter progress. Pure: positions and time steps are passed in."""

    def __init__(self, mission: Mission, start: Point3) -> None:
        self._mission = mission
        self._jumps_left: dict[int, int] = {}
        self._finished = False
        self._current = 0
        self._leg_start = start
        self._groundspeed_mps: float | None = None
        self.set_current(0, start)

    @property
    def mission(self) -> Mission:
        return self._mission

    @property
    def current_index(self) -> int:
        """Index of the navigation item being flown (never a DO_JUMP)."""
        return self._current

    @property
    def leg_start(self) -> Point3:
        """Where the current item's leg starts (the previous waypoint, or where the aircraft
        was when the item became current)."""
        return self._leg_start

    @property
    def finished(self) -> bool:
        """True once the last item was done and the end action is loiter or rtl."""
        return self._finished

    def set_current(self, index: int, position: Point3) -> None:
        """Make item `index` current (MISSION_SET_CURRENT); its leg starts at `position`.

        A DO_JUMP index is resolved to its target. Resets the jump counters of the mission,
        as ArduPlane does when the current item is set explicitly.
        """
        if not (0 <= index < len(self._mission.items)):
            raise ValueError(f"mission item {index} does not exist "
                             f"(the mission has {len(self._mission.items)} items)")
        self._jumps_left = {
            i: item.repeat for i, item in enumerate(self._mission.items) if isinstance(item, DoJump)
        }
        self._finished = False
        resolved = self._resolve(index)
        if resolved is None:
            nav = [i for i, item in enumerate(self._mission.items) if not isinstance(item, DoJump)]
            self._enter(nav[-1], position)
            self._finished = True
            return
        self._enter(resolved, position)

    def restart_leg(self, position: Point3) -> None:
        """Fly the current item again from `position` (resuming AUTO), keeping jump counters."""
        self._leg_start = position

    def _resolve(self, index: int) -> int | None:
        """First navigation item from `index` on, executing DO_JUMPs; None past the end."""
        items = self._mission.items
        for _ in range(4 * len(items) + 4):
            if index >= len(items):
                if self._mission.end_action != "loop":
                    return None
                index = 0
                continue
            item = items[index]
            if not isinstance(item, DoJump):
                return index
            left = self._jumps_left.get(index, item.repeat)
            if left == -1:
                index = item.target_index
            elif left > 0:
                self._jumps_left[index] = left - 1
                index = item.target_index
            else:
                index += 1
        # Only jumps that keep jumping among themselves get here: treat as the mission's end.
        return None

    def _peek_next_nav(self, index: int) -> NavItem | None:
        """The navigation item after `index` that the mission would fly, without consuming jumps."""
        items = self._mission.items
        saved = dict(self._jumps_left)
        nxt = self._resolve(index + 1)
        self._jumps_left = saved
        if nxt is None:
            return None
        item = items[nxt]
        assert not isinstance(item, DoJump)
        return item

    def _enter(self, index: int, position: Point3) -> None:
        self._current = index
        self._leg_start = position
        self._swept_rad = 0.0
        self._time_on_circle_s = 0.0
        self._last_bearing: float | None = None
        self._armed = False

    def _nav_item(self) -> NavItem:
        item = self._mission.items[self._current]
        assert not isinstance(item, DoJump)
        return item

    def _orbit(self, centre: Point3, radius_m: float | None, loiter_radius_m: float) -> OrbitPath:
        radius = loiter_radius_m if radius_m is None else radius_m
        return OrbitPath(centre.north_m, centre.east_m, centre.altitude_m, abs(radius),
                         1 if radius >= 0.0 else -1)

    def update(self, position: Point3, dt_s: float, wp_radius_m: float,
               loiter_radius_m: float, groundspeed_mps: float | None = None) -> ManagerOutput:
        """Advance the mission for the aircraft at `position` and return the path to follow.

        `loiter_radius_m` is WP_LOITER_RAD (signed: < 0 counter-clockwise); `groundspeed_mps`
        sets the L1 bound of the turn distance (None: WP_RADIUS alone bounds it).
        """
        self._groundspeed_mps = groundspeed_mps
        reached: list[int] = []
        # A step can complete at most a few items (e.g. consecutive waypoints within WP_RADIUS).
        for _ in range(len(self._mission.items) + 1):
            if self._finished:
                break
            item = self._nav_item()
            if not self._item_done(item, position, dt_s, wp_radius_m, loiter_radius_m):
                break
            reached.append(self._current)
            done_point = _point(item)
            nxt = self._resolve(self._current + 1)
            if nxt is None:
                self._finished = True
                self._leg_start = done_point
                break
            # The next leg starts at the waypoint just reached, so legs follow the mission's
            # lines rather than wherever the aircraft happened to switch.
            self._enter(nxt, done_point)
            dt_s = 0.0
        return ManagerOutput(self._path(position, loiter_radius_m), tuple(reached),
                             self._finished)

    def _path(self, position: Point3, loiter_radius_m: float) -> Path:
        item = self._nav_item()
        if self._finished:
            return self._orbit(_point(item), None, loiter_radius_m)
        if isinstance(item, NavWaypoint):
            start = self._leg_start
            if math.hypot(item.north_m - start.north_m, item.east_m - start.east_m) < 1e-3:
                start = position
            if math.hypot(item.north_m - start.north_m, item.east_m - start.east_m) < 1e-3:
                # On top of the waypoint with no leg: hold the current item's direction.
                return LinePath(item.north_m - 1.0, item.east_m, item.altitude_m,
                                item.north_m, item.east_m, item.altitude_m)
            return LinePath(start.north_m, start.east_m, start.altitude_m,
                            item.north_m, item.east_m, item.altitude_m)
        return self._orbit(_point(item), item.radius_m, loiter_radius_m)

    def _item_done(self, item: NavItem, position: Point3, dt_s: float, wp_radius_m: float,
                   loiter_radius_m: float) -> bool:
        if isinstance(item, NavLand):
            return False  # ArduPlane's landing item never completes
        if isinstance(item, NavWaypoint):
            return self._waypoint_reached(item, position, wp_radius_m)
        if isinstance(item, NavLoiterUnlimited):
            return False
        orbit = self._orbit(_point(item), item.radius_m, loiter_radius_m)
        dn = position.north_m - orbit.centre_north_m
        de = position.east_m - orbit.centre_east_m
        on_circle = abs(math.hypot(dn, de) - orbit.radius_m) <= max(wp_radius_m,
                                                                   0.1 * orbit.radius_m)
        bearing = math.atan2(de, dn)
        if on_circle:
            if self._last_bearing is not None:
                self._swept_rad += max(0.0, orbit.direction * wrap_pi(bearing - self._last_bearing))
            self._time_on_circle_s += dt_s
            self._last_bearing = bearing
        else:
            self._last_bearing = None
        if isinstance(item, NavLoiterTurns):
            return self._swept_rad >= 2.0 * math.pi * item.turns
        assert isinstance(item, NavLoiterTime)
        return on_circle and self._time_on_circle_s >= item.time_s

    def turn_angle_rad(self, item: NavWaypoint) -> float:
        """The change of direction at `item`: from the current leg to the bearing of the next
        navigation item (90 deg when there is none or a direction is undefined, as
        ArduPlane's default next_turn_angle)."""
        incoming = _unit(item.north_m - self._leg_start.north_m,
                         item.east_m - self._leg_start.east_m)
        nxt = self._peek_next_nav(self._current)
        if incoming is None or nxt is None:
            return math.pi / 2
        outgoing = _unit(nxt.north_m - item.north_m, nxt.east_m - item.east_m)
        if outgoing is None:
            return math.pi / 2
        return abs(float(wrap_pi(math.atan2(outgoing[1], outgoing[0])
                                 - math.atan2(incoming[1], incoming[0]))))

    def acceptance_distance_m(self, item: NavWaypoint, wp_radius_m: float) -> float:
        """The item's acceptance radius, else (not pass-by) the turn distance, else 0."""
        if item.acceptance_radius_m > 0.0:
            return item.acceptance_radius_m
        if item.pass_by_m > 0.0:
            return 0.0
        return turn_distance_m(wp_radius_m, self.turn_angle_rad(item), self._groundspeed_mps)

    def _waypoint_reached(self, item: NavWaypoint, position: Point3, wp_radius_m: float) -> bool:
        incoming = _unit(item.north_m - self._leg_start.north_m,
                         item.east_m - self._leg_start.east_m)
        target_n, target_e = item.north_m, item.east_m
        if incoming is not None and item.pass_by_m > 0.0:
            target_n += incoming[0] * item.pass_by_m
            target_e += incoming[1] * item.pass_by_m
        dn = position.north_m - target_n
        de = position.east_m - target_e
        distance = math.hypot(dn, de)
        accept = self.acceptance_distance_m(item, wp_radius_m)
        if distance > accept:
            self._armed = True
        elif self._armed:
            return True
        if incoming is None:
            return False
        return dn * incoming[0] + de * incoming[1] >= 0.0
