"""The daemon's MQTT side: what `gcs.daemon.Daemon` publishes and how operator commands act.

`DaemonMqtt` is an async context manager the daemon enters beside its links when ``mqtt``
is configured. It owns one `gcs.mqtt.MqttBridge` and two tasks of its own:

* ``mqtt:link-events`` -- forwards every link's LINK_LOST / LINK_BACK / VEHICLE_FOUND;
* ``mqtt:sampler`` -- 5 Hz: mode events of the pipeline (GUIDED confirmed, hand-back,
  pilot override start and end), the latest detection and estimate when they changed, the
  active behaviour when it changed, frames dropped and signature refusals (as deltas).

Setpoints are published as they are sent (`on_sent`, called by the daemon). Everything here
reads the daemon's state and never blocks the flight loop: the bridge's publish methods only
queue.

Operator commands (`gcs.mqtt_commands`) act through the pipeline's operator hold
(`Pipeline.operator_hold`), so the pipeline's own mode logic does the switching:

* ``stop_behaviour`` -- hold: the behaviour lets go and the pipeline hands back to AUTO;
  with ``fallback_mode`` the vehicle is then switched to that mode (confirmed);
* ``start_behaviour`` -- release the hold for the behaviour this daemon runs (behaviours
  are built at start-up; another name is refused with the one that is loaded, and so is a
  behaviour that has ``finished``, like the one-shot step response); the reply says whether
  the behaviour wants command now;
* ``track_target`` -- handed to the behaviour's optional ``track_target(args)`` hook, refused
  when the active behaviour has none;
* ``upload_mission`` -- uploaded with the mission protocol (item 0, home, is the vehicle's
  current position, as ArduPilot overwrites it anyway).
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
from collections.abc import Mapping
from types import TracebackType
from typing import TYPE_CHECKING, Any

import numpy as np

from gcs.link import LinkError, LinkEventKind, MissionItemInt
from gcs.mqtt import MqttBridge, MqttConfig
from gcs.mqtt_commands import (
    CommandRejected,
    OperatorCommand,
    StartBehaviour,
    StopBehaviour,
    UploadMission,
)
from gcs.mqtt_messages import EventKind
from gcs.setpoints import CommandState
from vision.frames import euler_from_quaternion

if TYPE_CHECKING:
    from gcs.daemon import Daemon

__all__ = ["DaemonMqtt"]

_LINK_EVENTS = {LinkEventKind.LINK_LOST: EventKind.LINK_LOST,
                LinkEventKind.LINK_BACK: EventKind.LINK_BACK,
                LinkEventKind.VEHICLE_FOUND: EventKind.LINK_BACK}
_SAMPLE_PERIOD_S = 0.2
_HANDBACK_WAIT_S = 10.0


class DaemonMqtt:
    """MQTT publishing and operator commands of one `Daemon` (module docstring)."""

    def __init__(self, daemon: Daemon, config: MqttConfig) -> None:
        self.daemon = daemon
        self.bridge = MqttBridge(
            config,
            handlers={"start_behaviour": self._start_behaviour,
                      "stop_behaviour": self._stop_behaviour,
                      "track_target": self._track_target,
                      "upload_mission": self._upload_mission},
            vehicles=self._known_vehicles,
            telemetry_source=self._telemetry)
        self._tasks: list[asyncio.Task[None]] = []
        self._mode_events_seen = 0
        self._overridden = False
        self._last_blob: object = None
        self._last_estimate: object = None
        self._last_behaviour: tuple[str, bool, str] | None = None
        self._frames_dropped = 0
        self._signing_refused = 0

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
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        self._tasks.clear()
        with contextlib.suppress(Exception):
            self._sample()  # the hand-back events of the shutdown
        await self.bridge.__aexit__(exc_type, exc, tb)

    # ------------------------------------------------------------------- sources
    def _known_vehicles(self) -> list[int]:
        return [self.daemon.config.target_system] if self.daemon.vehicle is not None else []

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
        pipeline = daemon.pipeline
        system_id = daemon.config.target_system
        events = pipeline.modes.events
        for event in events[self._mode_events_seen:]:
            self._publish_mode_event(system_id, event)
        self._mode_events_seen = len(events)

        blob = pipeline.vision.last_blob
        if blob is not None and blob is not self._last_blob:
            self.bridge.publish_detections(system_id, {"detections": [{
                "area_px": blob.area_px, "centroid_uv_px": list(blob.centroid_uv),
                "bbox_uvwh_px": list(blob.bbox_uvwh)}],
                "vehicle_time_s": pipeline.vehicle_time_s})
        self._last_blob = blob
        estimate = pipeline.estimator.estimate()
        if estimate is not None and estimate is not self._last_estimate:
            self.bridge.publish_estimates(system_id, {"estimates": [{
                "object_index": estimate.object_index, "time_s": estimate.time_s,
                "range_m": estimate.range_m, "bearing_rad": estimate.bearing_rad,
                "range_std_m": estimate.range_std_m}]})
        self._last_estimate = estimate

        state = pipeline.modes.state
        behaviour = (daemon.behaviour.name, bool(pipeline.operator_hold), str(state))
        if behaviour != self._last_behaviour:
            active = daemon.behaviour.name != "none" and not pipeline.operator_hold
            self.bridge.publish_behaviour(system_id, daemon.behaviour.name if active else None,
                                          {"loaded": daemon.behaviour.name,
                                           "command_state": str(state),
                                           "operator_hold": bool(pipeline.operator_hold)})
            self._last_behaviour = behaviour

        report = daemon.report()
        dropped = int(report["frames_dropped"])
        if dropped > self._frames_dropped:
            self.bridge.publish_event(EventKind.FRAMES_DROPPED, system_id,
                                      f"{dropped - self._frames_dropped} more frames dropped",
                                      frames_dropped=dropped - self._frames_dropped,
                                      frames_dropped_total=dropped)
        self._frames_dropped = dropped
        refused = sum(c.refused for m in daemon.managers
                      if (c := m.codec.signing_counters) is not None)
        if refused > self._signing_refused:
            self.bridge.publish_event(EventKind.SIGNING_REFUSED, system_id,
                                      "vehicle-side packets refused by signature checks",
                                      packets_refused=refused - self._signing_refused,
                                      packets_refused_total=refused)
        self._signing_refused = refused

    def _publish_mode_event(self, system_id: int, event: Any) -> None:
        fields = {"mode": event.mode, "mode_event": event.kind, "vehicle_time_s": event.time_s}
        if event.kind == "override":
            self._overridden = True
            self.bridge.publish_event(EventKind.OVERRIDE_START, system_id, event.detail,
                                      **fields)
            return
        if event.kind == "confirmed" and self._overridden:
            self._overridden = False
            self.bridge.publish_event(EventKind.OVERRIDE_END, system_id,
                                      "the ground station has command again", **fields)
        if event.kind in ("confirmed", "resumed", "refused", "handback"):
            self.bridge.publish_event(EventKind.MODE_SWITCH, system_id, event.detail, **fields)

    # ------------------------------------------------------------------ commands
    async def _stop_behaviour(self, command: OperatorCommand) -> Mapping[str, Any]:
        args: StopBehaviour = command.args
        pipeline = self.daemon.pipeline
        pipeline.operator_hold = True
        self.bridge.publish_event(EventKind.BEHAVIOUR_STOPPED, command.system_id,
                                  "stopped by an operator", behaviour=self.daemon.behaviour.name)
        if args.fallback_mode is None:
            return {"operator_hold": True, "command_state": str(pipeline.modes.state)}
        vehicle = self.daemon.vehicle
        if vehicle is None:
            raise CommandRejected("the vehicle is not connected")
        waited_s = 0.0
        while pipeline.modes.state is not CommandState.AUTOPILOT and waited_s < _HANDBACK_WAIT_S:
            await asyncio.sleep(0.05)
            waited_s += 0.05
        try:
            await vehicle.set_mode(args.fallback_mode)
        except (LinkError, ValueError) as exc:
            raise CommandRejected(f"fallback mode {args.fallback_mode}: {exc}") from None
        return {"operator_hold": True, "mode": args.fallback_mode}

    async def _start_behaviour(self, command: OperatorCommand) -> Mapping[str, Any]:
        args: StartBehaviour = command.args
        loaded = self.daemon.behaviour.name
        if args.behaviour != loaded:
            raise CommandRejected(f"behaviour {args.behaviour!r} is not loaded; this daemon "
                                  f"runs {loaded!r} (start it with --gcs-behaviour "
                                  f"{args.behaviour})")
        if args.params:
            raise CommandRejected("behaviour params are fixed at start-up (config [gcs] gains)")
        if loaded == "none":
            raise CommandRejected("behaviour 'none' never takes command")
        if getattr(self.daemon.behaviour, "finished", False):
            ended = getattr(self.daemon.behaviour, "ended_by", "") or "done"
            raise CommandRejected(f"behaviour {loaded!r} has finished ({ended}) and runs once "
                                  f"per daemon start")
        self.daemon.pipeline.operator_hold = False
        self.bridge.publish_event(EventKind.BEHAVIOUR_STARTED, command.system_id,
                                  "started by an operator", behaviour=loaded)
        pipeline = self.daemon.pipeline
        inputs = pipeline.inputs()
        wants = inputs is not None and bool(self.daemon.behaviour.wants_command(inputs))
        return {"behaviour": loaded, "command_state": str(pipeline.modes.state),
                "wants_command": wants}

    async def _track_target(self, command: OperatorCommand) -> Mapping[str, Any]:
        hook = getattr(self.daemon.behaviour, "track_target", None)
        if not callable(hook):
            raise CommandRejected(f"the active behaviour {self.daemon.behaviour.name!r} does "
                                  f"not take targets")
        try:
            result = hook(command.args)
        except ValueError as exc:
            raise CommandRejected(str(exc)) from None
        return dict(result or {"target": dataclasses.asdict(command.args)})

    async def _upload_mission(self, command: OperatorCommand) -> Mapping[str, Any]:
        args: UploadMission = command.args
        vehicle = self.daemon.vehicle
        if vehicle is None:
            raise CommandRejected("the vehicle is not connected")
        position = vehicle.telemetry.position
        first = args.waypoints[0]
        home = (MissionItemInt.waypoint(position.latitude_deg, position.longitude_deg, 0.0)
                if position is not None else
                MissionItemInt.waypoint(first.latitude_deg, first.longitude_deg, 0.0))
        items = [home] + [MissionItemInt.waypoint(w.latitude_deg, w.longitude_deg,
                                                  w.relative_altitude_m)
                          for w in args.waypoints]
        try:
            await vehicle.upload_mission(items)
        except LinkError as exc:
            raise CommandRejected(f"mission upload failed: {exc}") from None
        return {"waypoints": len(args.waypoints)}
