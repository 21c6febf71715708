"""The daemon's link health as the operator sees it (the MQTT status topic, `gcs.mqtt_daemon`;
the web view's link row, `gcs.web.snapshot`): what the links refused, by reason, and what each
vehicle's safety floor (`gcs.safety_floor`) did and waits for."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from gcs.daemon_control import DaemonControl
    from gcs.vehicle_session import VehicleSession


def vehicle_safety(session: VehicleSession) -> dict[str, Any]:
    """One vehicle's safety floor: trips by reason, what the take-command gate waits for now
    (None: nothing), the last trip (reason, action, detail, vehicle time)."""
    floor = session.pipeline.safety
    last = floor.last_trip
    return {"trips": dict(floor.trips), "waiting": floor.waiting,
            "last_trip": None if last is None else {
                "reason": last.reason, "action": last.action, "detail": last.detail,
                "vehicle_time_s": last.time_s}}


def link_health(daemon: DaemonControl) -> dict[str, Any]:
    """``refusals``: frames every link refused, summed by reason (signing, peer, clock, parse,
    system; `gcs.link.LinkManager.refusals`); ``safety``: system id (as text) ->
    `vehicle_safety`."""
    return {"refusals": daemon.refusals(),
            "safety": {str(sid): vehicle_safety(s) for sid, s in daemon.sessions.items()}}
