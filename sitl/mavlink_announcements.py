"""The STATUSTEXTs ArduPlane sends on its own: the EKF's start-up, and mission progress.

`Announcer.due(sim)` returns the texts that became due since the last call, from the
Simulation's state alone (boot time, the mission item being flown, the waypoints reached,
the mission's end), worded as ArduPlane words them:

* EKF start-up (AP_NavEKF3): "EKF3 IMU0 initialised", "EKF3 IMU0 tilt alignment complete",
  "EKF3 IMU0 MAG0 initial yaw alignment complete", "EKF3 IMU0 origin set",
  "EKF3 IMU0 is using GPS", at the boot times of `EKF_TEXTS` (sim clock);
* a navigation item started (AP_Mission): "Mission: <seq> <type>", seq counted from 1 (home
  is 0), type as `Mission_Command::type()` names it ("WP", "LoitTurns", "LoitTime",
  "LoitUnlim", "Takeoff");
* a waypoint reached (Plane::verify_nav_wp): "Reached waypoint #<seq> dist <d>m";
* the autopilot's own notices (`Navigator.notices`): a NAV_LAND's "Landing approach start
  at <h>m", "Landing glide slope <a> degrees", "Flare ...", "Auto disarmed" and "Distance
  from LAND point=<d>m" (sitl.takeoff_landing);
* the mission's end (Plane::exit_mission_callback): "Mission complete, changing mode to RTL"
  when the mission ends in RTL, "Mission complete" otherwise.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from sitl.mission import (
    DoJump,
    MissionItem,
    NavLand,
    NavLoiterTime,
    NavLoiterTurns,
    NavLoiterUnlimited,
    NavWaypoint,
)
from sitl.modes import FlightMode
from sitl.simulation import Simulation
from sitl.takeoff_landing import NavTakeoff

EKF_TEXTS: tuple[tuple[float, str], ...] = (
    (0.5, "EKF3 IMU0 initialised"),
    (1.0, "EKF3 IMU0 tilt alignment complete"),
    (1.0, "EKF3 IMU0 MAG0 initial yaw alignment complete"),
    (2.0, "EKF3 IMU0 origin set"),
    (2.0, "EKF3 IMU0 is using GPS"),
)
"""(boot time s, text): the EKF's start-up messages, on the sim clock."""


ITEM_TYPE_NAMES: Mapping[type[object], str] = {
    NavTakeoff: "Takeoff",
    NavLand: "Land",
    NavWaypoint: "WP",
    NavLoiterTurns: "LoitTurns",
    NavLoiterTime: "LoitTime",
    NavLoiterUnlimited: "LoitUnlim",
    DoJump: "Jump",
}
"""Mission item class -> AP_Mission's short name of its command (`Mission_Command::type()`)."""


def item_type_name(item: MissionItem) -> str:
    """AP_Mission's short name of a mission command: that of the item's nearest class in
    `ITEM_TYPE_NAMES` (a NavTakeoff and a NavLand are NavWaypoints too), else the class name."""
    for cls in type(item).__mro__:
        name = ITEM_TYPE_NAMES.get(cls)
        if name is not None:
            return name
    return type(item).__name__


@dataclass
class Announcer:
    """What has been announced so far; `due` returns the new texts."""

    ekf_sent: int = 0
    current_item: int | None = None
    passes_seen: int = 0
    mission_id: int = 0
    complete_sent: bool = False
    notices_seen: int = 0
    _mission: object = field(default=None, repr=False)

    def due(self, sim: Simulation) -> list[str]:
        texts: list[str] = []
        while (self.ekf_sent < len(EKF_TEXTS)
               and sim.time_s >= EKF_TEXTS[self.ekf_sent][0] - 1e-9):
            texts.append(EKF_TEXTS[self.ekf_sent][1])
            self.ekf_sent += 1
        if sim.mission is not self._mission:
            # A new mission (an upload): its first item is announced afresh.
            self._mission = sim.mission
            self.current_item = None
            self.complete_sent = False
        notices = sim.navigator.notices
        texts.extend(notices[self.notices_seen:])
        self.notices_seen = len(notices)
        for p in sim.passes[self.passes_seen:]:
            texts.append(f"Reached waypoint #{p.index + 1} dist {round(p.distance_m)}m")
        self.passes_seen = len(sim.passes)
        if sim.mode == FlightMode.AUTO or sim.navigator.mission_finished:
            index = sim.current_item
            if index != self.current_item and not sim.navigator.mission_finished:
                self.current_item = index
                item = sim.mission.items[index]
                texts.append(f"Mission: {index + 1} {item_type_name(item)}")
            if sim.navigator.mission_finished and not self.complete_sent:
                self.complete_sent = True
                texts.append("Mission complete, changing mode to RTL"
                             if sim.mission.end_action == "rtl" else "Mission complete")
        return texts
