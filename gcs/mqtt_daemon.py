"""The daemon's MQTT side: what `gcs.daemon.Daemon` publishes and how operator commands act.

`DaemonMqtt` is an async context manager the daemon enters beside its links when ``mqtt``
is configured. It owns one `gcs.mqtt.MqttBridge` and two tasks of its own:

* ``mqtt:link-events`` -- forwards every link's LINK_LOST / LINK_BACK / VEHICLE_FOUND;
* ``mqtt:sampler`` -- 5 Hz: mode events of the pipeline (GUIDED confirmed, hand-back,
  pilot override start and end), the latest detection and estimate when they changed, the
  active behaviour when it changed, frames dropped and signature refusals (as deltas); and
  the link health in the retained status topic when it changed, at most once a second
  (`gcs.link_health`: every link's refusals by reason, each vehicle's safety floor).

With several vehicles (`DaemonConfig.system_ids`) all of this is per vehicle: each is in the
known-vehicles list once heard, its events come from its own pipeline under its own system id,
and a command acts on the session of the system id it was addressed to.

Setpoints are published as they are sent (`on_sent`, called by the daemon). Everything here
reads the daemon's state and never blocks the flight loop: the bridge's publish methods only
queue.

Operator commands (`gcs.mqtt_commands`) are run by `gcs.command_actions.CommandActions`
(the web view runs the same): they switch behaviours per vehicle at run time through
`Daemon.switch_behaviour` (recorded in the tlog, `gcs.behaviour_switch`, so a replay is exact)
and the pipeline's operator hold (`Pipeline.operator_hold`); the pipeline's own mode logic
does the mode switching:

* ``stop_behaviour`` -- the active behaviour is handed back (AUTO, if it was streaming),
  the idle one ('none') installed and the hold set; with ``fallback_mode`` the vehicle is
  then switched to that mode (confirmed);
* ``start_behaviour`` -- a new instance of the named behaviour, built from the registry with
  the command's ``gains``, ``steps`` and ``start_s`` (refused with the factory's reason), is
  installed in place of the current one (handed back first if it was in command), and the
  hold released; the same name as the running, unfinished behaviour and no arguments only
  releases the hold. A one-shot behaviour that has finished (step_response) is started again
  as a new instance from the command's arguments. The reply says whether it wants command;
* ``track_target`` -- handed to the behaviour's optional ``track_target(args)`` hook, refused
  when the active behaviour has none;
* ``upload_mission`` -- uploaded with the mission protocol (item 0, home, is the vehicle's
  current position, as ArduPilot overwrites it anyway).
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import math
import time
from types import TracebackType
from typing import Any

import numpy as np

from gcs.command_actions import CommandActions
from gcs.daemon_control import DaemonControl
from gcs.link import LinkEventKind
from gcs.link_health import link_health
from gcs.mqtt import MqttBridge, MqttConfig
from gcs.mqtt_messages import EventKind
from gcs.task_shutdown import cancel_and_wait
from gcs.vehicle_session import VehicleSession
from vision.frames import euler_from_quaternion

__all__ = ["DaemonMqtt"]

_LINK_EVENTS = {LinkEventKind.LINK_LOST: EventKind.LINK_LOST,
                LinkEventKind.LINK_BACK: EventKind.LINK_BACK,
                LinkEventKind.VEHICLE_FOUND: EventKind.LINK_BACK}
_SAMPLE_PERIOD_S = 0.2
_HEALTH_PERIOD_S = 1.0


@dataclasses.dataclass
class _Seen:
    """What the sampler has already published for one vehicle."""

    mode_events: int = 0
    overridden: bool = False
    blob: object = None
    estimate: object = None
    behaviour: tuple[str, bool, str] | None = None
    frames_dropped: int = 0


class DaemonMqtt:
    """MQTT publishing and operator commands of one daemon (module docstring)."""

    def __init__(self, daemon: DaemonControl, config: MqttConfig) -> None:
        self.daemon = daemon
        self.bridge = MqttBridge(
            config,
            handlers=CommandActions(daemon, self._publish_event).handlers(),
            vehicles=self._known_vehicles,
            telemetry_source=self._telemetry)
        self._tasks: list[asyncio.Task[None]] = []
        self._seen: dict[int, _Seen] = {}
        self._signing_refused = 0
        self._health: dict[str, Any] | None = None
        self._health_s = -math.inf

    async def __aenter__(self) -> DaemonMqtt:
        await self.bridge.__aenter__()
        # Task allocation (issue 11): "allocate" / "add_target" over the daemon's links.
        from gcs.allocation_service import serve_allocation

        self._tasks.append(serve_allocation(self.bridge, self.daemon.managers))
        for index, manager in enumerate(self.daemon.managers):
            self._tasks.append(asyncio.create_task(self._link_events(manager),
                                                   name=f"mqtt:link-events:{index}"))
        self._tasks.append(asyncio.create_task(self._sampler(), name="mqtt:sampler"))
        return self

    async def __aexit__(self, exc_type: type[BaseException] | None,
                        exc: BaseException | None, tb: TracebackType | None) -> None:
        await cancel_and_wait(self._tasks)
        self._tasks.clear()
        with contextlib.suppress(Exception):
            self._sample()  # the hand-back events of the shutdown
        await self.bridge.__aexit__(exc_type, exc, tb)

    # ------------------------------------------------------------------- sources
    def _known_vehicles(self) -> list[int]:
        return [sid for sid in self.daemon.sessions if self.daemon.vehicle_link(sid) is not None]

    def _publish_event(self, kind: EventKind, system_id: int, detail: str,
                       **fields: Any) -> None:
        self.bridge.publish_event(kind, system_id, detail, **fields)

    def _telemetry(self) -> list[Any]:
        return [v.telemetry for m in self.daemon.managers for v in m.vehicles.values()]

    def on_sent(self, messages: list[Any]) -> None:
        """The daemon sent `messages`: publish the attitude setpoints among them."""
        for msg in messages:
            if msg.get_type() != "SET_ATTITUDE_TARGET":
                continue
            roll, pitch, yaw = euler_from_quaternion(np.asarray(msg.q, dtype=float))
            self.bridge.publish_setpoint(msg.target_system, float(roll), float(pitch), None,
                                         yaw_rad=float(yaw), time_boot_ms=msg.time_boot_ms)

    async def _link_events(self, manager: Any) -> None:
        with manager.events() as events:
            async for event in events:
                kind = _LINK_EVENTS.get(event.kind)
                if kind is not None and event.system_id is not None:
                    self.bridge.publish_event(kind, event.system_id, event.detail,
                                              link_event=str(event.kind))

    async def _sampler(self) -> None:
        while True:
            await asyncio.sleep(_SAMPLE_PERIOD_S)
            try:
                self._sample()
            except Exception as exc:  # publishing must never take the daemon down
                self.bridge.stats.task_errors += 1
                self.bridge.stats.last_error = f"{type(exc).__name__}: {exc}"

    def _sample(self) -> None:
        daemon = self.daemon
        for session in list(daemon.sessions.values()):
            self._sample_vehicle(session, self._seen.setdefault(session.system_id, _Seen()))
        primary = daemon.primary
        refused = sum(c.refused for m in daemon.managers
                      if (c := m.codec.signing_counters) is not None)
        if refused > self._signing_refused and primary is not None:
            self.bridge.publish_event(EventKind.SIGNING_REFUSED, primary.system_id,
                                      "vehicle-side packets refused by signature checks",
                                      packets_refused=refused - self._signing_refused,
                                      packets_refused_total=refused)
            self._signing_refused = refused
        now = time.monotonic()
        health = link_health(daemon)
        if health != self._health and now - self._health_s >= _HEALTH_PERIOD_S:
            self._health, self._health_s = health, now
            self.bridge.publish_health(health)

    def _sample_vehicle(self, session: VehicleSession, seen: _Seen) -> None:
        pipeline = session.pipeline
        system_id = session.system_id
        events = pipeline.modes.events
        for event in events[seen.mode_events:]:
            self._publish_mode_event(system_id, seen, event)
        seen.mode_events = len(events)

        blob = pipeline.vision.last_blob
        if blob is not None and blob is not seen.blob:
            self.bridge.publish_detections(system_id, {"detections": [{
                "area_px": blob.area_px, "centroid_uv_px": list(blob.centroid_uv),
                "bbox_uvwh_px": list(blob.bbox_uvwh)}],
                "vehicle_time_s": pipeline.vehicle_time_s})
        seen.blob = blob
        estimate = pipeline.estimator.estimate()
        if estimate is not None and estimate is not seen.estimate:
            self.bridge.publish_estimates(system_id, {"estimates": [{
                "object_index": estimate.object_index, "time_s": estimate.time_s,
                "range_m": estimate.range_m, "bearing_rad": estimate.bearing_rad,
                "range_std_m": estimate.range_std_m}]})
        seen.estimate = estimate

        state = pipeline.modes.state
        name = session.behaviour.name
        behaviour = (name, bool(pipeline.operator_hold), str(state))
        if behaviour != seen.behaviour:
            active = name != "none" and not pipeline.operator_hold
            self.bridge.publish_behaviour(system_id, name if active else None,
                                          {"loaded": name,
                                           "command_state": str(state),
                                           "operator_hold": bool(pipeline.operator_hold)})
            seen.behaviour = behaviour

        dropped = int(self.daemon.vehicle_report(session)["frames_dropped"])
        if dropped > seen.frames_dropped:
            self.bridge.publish_event(EventKind.FRAMES_DROPPED, system_id,
                                      f"{dropped - seen.frames_dropped} more frames dropped",
                                      frames_dropped=dropped - seen.frames_dropped,
                                      frames_dropped_total=dropped)
        seen.frames_dropped = dropped

    def _publish_mode_event(self, system_id: int, seen: _Seen, event: Any) -> None:
        fields = {"mode": event.mode, "mode_event": event.kind, "vehicle_time_s": event.time_s}
        if event.kind == "override":
            seen.overridden = True
            self.bridge.publish_event(EventKind.OVERRIDE_START, system_id, event.detail,
                                      **fields)
            return
        if event.kind == "confirmed" and seen.overridden:
            seen.overridden = False
            self.bridge.publish_event(EventKind.OVERRIDE_END, system_id,
                                      "the ground station has command again", **fields)
        if event.kind in ("confirmed", "resumed", "refused", "handback"):
            self.bridge.publish_event(EventKind.MODE_SWITCH, system_id, event.detail, **fields)
