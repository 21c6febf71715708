"""The daemon's figures for the flight report, read from its sessions with no I/O: one
vehicle's (`vehicle_figures`) and the daemon's whole report (`daemon_figures`: the
single-vehicle format for one vehicle, keyed by system id for several)."""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

from gcs.vehicle_session import VehicleSession


def vehicle_figures(session: VehicleSession,
                    video_streams: list[dict[str, Any]] | None = None) -> dict[str, Any]:
    """One vehicle's figures (the flight report of a single-vehicle daemon, without the
    daemon's own counters); `video_streams`: the report of the video streams that are this
    vehicle's camera (gcs.stream_camera), if any."""
    p = session.pipeline
    lat = p.latency.summary()
    rx = p.receiver.stats
    dropped = (p.stats.frames_stale + p.stats.frames_future + rx.frames_dropped
               + rx.handshakes_refused)
    return {
        "behaviour": session.behaviour.name,
        "setpoint_rate_hz": p.setpoint_rate_hz(),
        "setpoints_sent": p.stats.setpoints_sent,
        "loop_latency_ms_p50": lat.received_to_sent_ms["p50"],
        "loop_latency_ms_p99": lat.received_to_sent_ms["p99"],
        "capture_to_received_ms": lat.capture_to_received_ms,
        "capture_to_setpoint_ms": lat.capture_to_sent_ms,
        "mode_switches": p.mode_events(),
        "frames_received": p.stats.frames_received,
        "frames_dropped": dropped,
        "pipeline": asdict(p.stats),
        "video_receiver": asdict(rx),
        "estimator_outcomes": dict(p.estimator.outcomes),
        "limits_read": session.limits_read,
        "handed_back": session.handed_back,
        "safety": p.safety.report(),
        "behaviour_report": session.behaviour.report(),
        **({} if video_streams is None else {"video_streams": video_streams}),
    }


def daemon_figures(vehicles: list[dict[str, Any]], system_ids: list[int], behaviour: str,
                   counters: dict[str, Any], refusals: dict[str, int],
                   web: dict[str, Any] | None) -> dict[str, Any]:
    """The daemon's report from its vehicles' figures (`vehicle_figures`, in the order of
    `system_ids`): with one vehicle, its figures plus ``daemon`` (the counters),
    ``refusals`` and ``web``; with several (or none yet), ``vehicles`` = system id (as text,
    as JSON keys are) -> that vehicle's figures, their totals (``setpoints_sent``,
    ``frames_received``, ``frames_dropped``), ``system_ids``, ``daemon`` and ``refusals``."""
    if len(vehicles) == 1:
        single = dict(vehicles[0])
        del single["limits_read"], single["handed_back"]
        single["daemon"] = counters
        single["refusals"] = refusals
        if web is not None:
            single["web"] = web
        return single
    by_id = {str(sid): v for sid, v in zip(system_ids, vehicles, strict=True)}
    return {
        "behaviour": behaviour,
        "system_ids": list(system_ids),
        "setpoints_sent": sum(v["setpoints_sent"] for v in vehicles),
        "frames_received": sum(v["frames_received"] for v in vehicles),
        "frames_dropped": sum(v["frames_dropped"] for v in vehicles),
        "vehicles": by_id,
        "daemon": counters,
        "refusals": refusals,
        **({} if web is None else {"web": web}),
    }
