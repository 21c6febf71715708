"""Laser-era planners flown by the daemon: reactive avoidance, scanning paths, RRT with tiers.

The shared mission machinery is `gcs.behaviours.laser_mission`; each behaviour has its module
(`laser_reactive_behaviour`, `scanning_behaviour`, `rrt_behaviour`); this one names them.

Three behaviours fly the pure planners of `guidance` (docs/laser-planning.md) against a
vehicle that reports a forward laser as DISTANCE_SENSOR. None of them takes attitude
command: each *uploads waypoint missions* with the mission protocol and leaves the autopilot
in AUTO (the choice over GUIDED: the autopilot's own path follower, waypoint switching and
end-of-mission action keep working, a lost ground station leaves a flyable mission on board,
and the plans of seed 2.1-2.2 are waypoint paths already). An upload replaces the mission and
AUTO flies item 1 from where the aircraft is, so every plan is "the avoidance, then the rest
of the original path" and the aircraft rejoins its original route after the obstacle.

* ``laser_reactive`` (seed 2.1.2): every laser return, with the aircraft pose at the
  reading, goes into `ObstacleMemory`; with no plan active, `plan_reactive` is run on the
  current leg of the original mission and its waypoints (r, corner, resume point, w2) plus
  the remaining original waypoints are uploaded. A plan is replaced only when a point seen
  after it lies within `replan_clearance_m` of its remaining path; it ends when the aircraft
  passes the resume point on the original leg. z_l >= 3R (Theorem 2.1.1) is checked when
  the behaviour is built (`ReactiveConfig`).
* ``scanning`` (seed 2.2): the oscillating circular path of the whole mission
  (`scanning_path`) is uploaded arc by arc as NAV_LOITER_TURNS about each circle's centre
  (`ScanningBehaviour`). Theorem 2.2.1's bounds (with the even-n angle bound of
  `scan_bounds`) are checked when the behaviour is built and reported as
  ``detection_guarantee`` with the failing bound named; unless
  ``require_detection_guarantee = 0`` a design outside them is refused. When a return lies
  within `threat_clearance_m` of the path still to fly, the escape of 2.2.2 runs: the
  aircraft orbits the circle it is on (scanned, so free) as NAV_LOITER_UNLIM while the laser
  sweeps every heading; after a full turn `free_escape_headings` lists the free headings,
  nearest the next waypoint first, the first whose leg has its first n circles free is taken,
  and a scanning leg along it (its first circle the orbit circle) then on to the remaining
  waypoints is uploaded. With no free heading it keeps orbiting.
  The circles are the escape routes, so a circle is entered only when no return lies within
  `threat_clearance_m` of the whole of it (otherwise the aircraft orbits the free one it is
  on), and an escape leaves only onto free circles. The guarantee also states its vertical
  assumption (`VerticalClearance`: no obstacle top in the band around the flight level),
  checked against an a priori map when one is handed over (`use_prior_map`; `gcs fly` hands
  the scenario's whole truth, `flighttest.prior_map`).
* ``rrt`` (seed 2.1.1, A.4.2, Fig 3.1): a Dubins RRT* plans through the known map (the
  buildings, and the first ``known_obstacles`` surveyed obstacles; `use_prior_map`)
  through each mission waypoint in turn and uploads the sampled path. Laser returns the map
  does not explain become pop-up obstacles. The plan in force is kept while it clears every
  known point by the margin; once blocked, the time to collision along it, less the
  plan-and-upload delay, picks the tier that replaces it (`select_tier`): LOCAL replans a
  detour with `replan_local`, REACTIVE uploads the `plan_reactive` waypoints on the
  remaining path (planned from where the aircraft will be when the upload lands), GLOBAL
  replans to the next waypoint.

Frames: the behaviours work in NED metres about the mission's home (item 0 of the downloaded
mission), as the a priori map (`guidance.obstacle_map.PriorMap`) is.
`gcs replay` cannot reproduce these flights: mission traffic is not in the tlog.
"""

from __future__ import annotations

from gcs.behaviours.laser_reactive_behaviour import LaserReactiveBehaviour
from gcs.behaviours.rrt_behaviour import RRTBehaviour
from gcs.behaviours.scanning_behaviour import ScanningBehaviour

LASER_BEHAVIOURS = {"laser_reactive": LaserReactiveBehaviour.from_config,
                    "scanning": ScanningBehaviour.from_config,
                    "rrt": RRTBehaviour.from_config}
"""The three behaviours, by name, for gcs.behaviours' registry."""
