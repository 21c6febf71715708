"""Vision-based obstacle avoidance as daemon behaviours (seed chapter 3, issue 8).

Four behaviours, registered in `gcs.behaviours`:

* ``single_obstacle``: the roll law of seed 3.2 (eq 3.10/3.11) under
  `guidance.single_obstacle.SingleObstacleSupervisor` (take command when an obstacle on the
  path is in view within ``engage_range_m``, hand back once it has left the view and is past);
* ``two_obstacles``: the backstepping law of seed 3.3 (eq 3.20) between the nearest obstacle
  left and the nearest right of the path, both within range; a lone obstacle on the path
  falls back to the single-obstacle supervisor;
* ``avoid_2d``: seed Algorithm 1 (`guidance.decision_2d.decide_2d`) on a level scan line
  built from the tracked obstacles;
* ``avoid_3d``: seed Algorithm 2 (`guidance.decision_3d.decide_3d`) on scan lines at several
  elevations, built from the tracked obstacles' vertical extents: pitch and roll setpoints.

Inputs. The pipeline hands every received frame to `observe_raw_frame` (an optional hook of the
Behaviour protocol); `gcs.behaviours.obstacle_tracks` turns it into red patches with exact
edge angles and runs one OOSM-EKF per obstacle, fed with the telemetry's inertial samples on
every tick, so the laws see range and bearing *now*, not 0.33 s ago. Position comes from
GLOBAL_POSITION_INT (flat earth around the first fix), heading from ATTITUDE.

Tiers (seed Fig 3.1): this is the reactive tier; while it wants command the mission's
setpoints are not flown. The mission course is latched when command is taken (the course
over ground the mission was flying) and used for the "on the path" and "past it" tests.
Range gate: ``engage_range_m`` (~70 m in the seed at 13 m/s) and ``ttc_s`` (time to
collision range / V): either makes an obstacle on the path a threat; mode switches to GUIDED
take up to one HEARTBEAT (1 s), which the defaults allow for.

Fallbacks (never a NaN setpoint):
* an obstacle that fills the view (both side edges cut by the border): maximum roll to the
  latched side and ``climb_pitch_deg`` (supervisor FILLS_VIEW; Algorithm 1/2's NO_GAP);
  with no track yet its range is taken as R / sin(half view), the farthest it can be;
* flickering detections: the supervisor coasts on the remembered obstacle for
  ``coast_timeout_s``; the scan-line behaviours keep command for ``hold_s`` after the last
  blocked decision instead of chattering between modes;
* any law raising ValueError (a geometry it refuses): wings level and climb, counted.

Gains (the ``[gcs] gains`` table, degrees at this edge) are mapped onto the laws' frozen
gains at configuration time; unknown names and gains that break the seed's constraints
(eta_d outside the view, 3.22 for k1) are refused there, by name.
"""

from __future__ import annotations

from collections.abc import Mapping

from gcs.behaviours.edge_avoidance import SingleObstacleBehaviour, TwoObstaclesBehaviour
from gcs.behaviours.scan_line_avoidance import Avoid2DBehaviour, Avoid3DBehaviour
from gcs.behaviours.vision_avoidance import VisionAvoidance

BEHAVIOUR_CLASSES: Mapping[str, type[VisionAvoidance]] = {
    cls.name: cls for cls in (SingleObstacleBehaviour, TwoObstaclesBehaviour, Avoid2DBehaviour,
                              Avoid3DBehaviour)
}
