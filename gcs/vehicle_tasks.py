"""The daemon's tasks of one vehicle beside its message stream, over the vehicle's link: reading
its attitude limits until its pipeline has them (`read_limits`), and its missions -- downloaded
for a behaviour that reads them, uploaded for one that plans them (`serve_missions`). Both act
at points of the message stream (`gcs.daemon_inbox.PipelineTicks`), so a SITL in lockstep sees
their traffic at the same step whatever the machine's load."""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable
from typing import Any

from gcs.behaviours import MissionPlanner, MissionReader
from gcs.daemon_inbox import PipelineTicks
from gcs.daemon_log import log_event
from gcs.link import LIMIT_PARAMETERS, LinkError, VehicleLink
from gcs.vehicle_session import VehicleSession

VehicleLinks = Callable[[int], VehicleLink | None]
"""system id -> the link state of that vehicle (None: not heard yet)."""


async def read_limits(session: VehicleSession, vehicle_link: VehicleLinks,
                  ticks: PipelineTicks) -> None:
    """Ask vehicle `session` for its attitude limits until its pipeline has them (the
    answers reach the pipeline through the message stream, so a replay sees them too)."""
    pipeline = session.pipeline
    while pipeline.limits is None:
        vehicle = vehicle_link(session.system_id)
        if vehicle is None:
            await ticks.wait(0.1)
            continue
        try:
            await vehicle.read_parameters(LIMIT_PARAMETERS)
        except LinkError as exc:
            log_event("limits_unavailable", logging.WARNING, error=str(exc),
                      system_id=session.system_id)
        # The pipeline consumes the PARAM_VALUE answers shortly after the link did.
        for _ in range(20):
            if pipeline.limits is not None:
                break
            await ticks.wait(0.05)
    session.limits_read = True
    lim = pipeline.limits
    log_event("limits", roll_max_rad=f"{lim.roll_max_rad:.4f}",
              pitch_min_rad=f"{lim.pitch_min_rad:.4f}",
              pitch_max_rad=f"{lim.pitch_max_rad:.4f}", system_id=session.system_id)

async def serve_missions(session: VehicleSession, vehicle_link: VehicleLinks,
                     ticks: PipelineTicks) -> None:
    """For a behaviour that plans missions (gcs.behaviours.DistanceObservation), or only
    reads them (`mission_downloaded` without `take_mission`): download
    the vehicle's mission once and hand it over, then upload whatever the behaviour asks
    for, newest first, reporting each outcome back. Mission traffic goes over the link
    directly (like the limits); the tlog has it as link traffic. A behaviour switched in at run
    time (`gcs.daemon.Daemon.switch_behaviour`) is served from then on, with the mission
    downloaded once."""
    sid = session.system_id
    downloaded: list[Any] | None = None
    served: object = None
    while True:
        behaviour = session.behaviour
        plans = isinstance(behaviour, MissionPlanner)
        # A behaviour that only reads the mission (the vision avoidance looks along its
        # legs) gets it handed over too, and uploads nothing.
        if not plans and not (isinstance(behaviour, MissionReader)
                              and served is not behaviour):
            await ticks.wait(0.05)
            continue
        vehicle = vehicle_link(sid)
        if vehicle is None or not vehicle.alive:
            await ticks.wait(0.05)
            continue
        if downloaded is None:
            try:
                downloaded = await vehicle.download_mission()
            except LinkError as exc:
                log_event("mission_download_failed", logging.WARNING, error=str(exc),
                          system_id=sid)
                # A reader (no plans to upload) flies on without it: ask again seldom.
                await asyncio.sleep(0.2 if plans else 5.0)
                continue
            log_event("mission_downloaded", items=len(downloaded), system_id=sid)
        if served is not behaviour and isinstance(behaviour, MissionReader):
            served = behaviour
            behaviour.mission_downloaded(downloaded)
        if not isinstance(behaviour, MissionPlanner):
            continue
        plan = behaviour.take_mission()
        if plan is None:
            await ticks.wait(0.02)
            continue
        error: str | None = None
        try:
            await vehicle.upload_mission(plan)
        except LinkError as exc:
            error = str(exc)
        behaviour.mission_result(error)
        log_event("mission_uploaded" if error is None else "mission_upload_failed",
                  logging.INFO if error is None else logging.WARNING, items=len(plan),
                  error=error or "", system_id=sid)
