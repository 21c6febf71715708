"""ArduPlane's arming rules as the SITL applies them to MAV_CMD_COMPONENT_ARM_DISARM.

Arming (param1 = 1) runs the pre-arm checks unless forced (param2 = 21196) or ARMING_CHECK
is 0 (ArduPilot: no checks); a failing check refuses the arm and is reported as ArduPilot
reports it, a STATUSTEXT ``PreArm: <reason>``. The one check the SITL can fail is
``AHRS: waiting for home``: the EKF has not started (the first `EKF_READY_S` of a ground
start, while the HEARTBEAT says INITIALISING). Its sensors are perfect and it has no RC,
so ArduPlane's other checks (INS, compass, GPS fix, RC, battery, airspeed) always pass.

Disarming (param1 = 0) on the ground always works; in flight it needs the force magic, as
ArduPlane's `Plane::arming.disarm` refuses a disarm while flying.
"""

from __future__ import annotations

from sitl.simulation import Simulation

FORCE_ARM_MAGIC = 21196.0
"""MAV_CMD_COMPONENT_ARM_DISARM param2 that skips the checks (ArduPilot)."""

EKF_READY_S = 2.0
"""Boot time (sim clock) after which the EKF uses GPS and home is set: ArduPlane's
INITIALISING ends and arming becomes possible."""


def initialising(sim: Simulation) -> bool:
    """True while a ground start still boots (HEARTBEAT mode INITIALISING)."""
    return sim.ground_start and sim.time_s < EKF_READY_S


def prearm_failures(sim: Simulation, arming_check: float) -> list[str]:
    """The pre-arm checks that fail now, worded as ArduPilot's ``PreArm:`` texts (without
    the prefix); empty when ARMING_CHECK is 0."""
    if arming_check == 0:
        return []
    failures: list[str] = []
    if sim.ground_start and sim.time_s < EKF_READY_S:
        failures.append("AHRS: waiting for home")
    return failures
