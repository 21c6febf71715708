"""What each operator command does to a `gcs.daemon.Daemon`, whoever carried it: the MQTT
bridge (gcs.mqtt_daemon) and the web view (gcs.web.server) run the very same handlers on
commands `gcs.mqtt_commands.parse_command` validated, so a command means one thing whatever its
transport.

* ``stop_behaviour`` -- the active behaviour is handed back (if it was streaming: to the mode
  command was taken from, or to ``fallback_mode`` when given), the idle one ('none')
  installed and the hold set; with ``fallback_mode`` the vehicle is then switched to that
  mode (confirmed) even if no behaviour held it;
* ``start_behaviour`` -- a new instance of the named behaviour, built from the registry with
  the command's ``gains``, ``steps`` and ``start_s`` (refused with the factory's reason), is
  installed in place of the current one (handed back first if it was in command), and the
  hold released; the same name as the running, unfinished behaviour and no arguments only
  releases the hold. A one-shot behaviour that has finished (step_response) is started again
  as a new instance from the command's arguments. The reply says whether it wants command;
* ``track_target`` -- handed to the behaviour's optional ``track_target(args)`` hook, refused
  when the active behaviour has none; recorded in the tlog where it happened
  (`Daemon.track_target`), so `gcs replay` of an MQTT-driven run reproduces its setpoints;
* ``upload_mission`` -- uploaded with the mission protocol (item 0, home, is the vehicle's
  current position, as ArduPilot overwrites it anyway).

Each handler returns the reply's ``result`` object or raises `CommandRejected` with the reason.
"""

from __future__ import annotations

import asyncio
import dataclasses
import difflib
from collections.abc import Awaitable, Callable, Mapping
from typing import TYPE_CHECKING, Any

from gcs.behaviour_switch import gcs_config
from gcs.behaviours import BEHAVIOURS, OneShot, behaviour_names
from gcs.config_schema import GcsConfig
from gcs.link import LinkError, MissionItemInt
from gcs.mqtt_commands import (
    CommandRejected,
    OperatorCommand,
    StartBehaviour,
    StopBehaviour,
    UploadMission,
)
from gcs.mqtt_messages import EventKind
from gcs.setpoints import CommandState

if TYPE_CHECKING:
    from gcs.daemon_control import DaemonControl
    from gcs.vehicle_session import VehicleSession

__all__ = ["Announce", "CommandActions", "CommandHandler"]

_HANDBACK_WAIT_S = 10.0

Announce = Callable[..., None]
"""``announce(kind: EventKind, system_id, detail, **fields)``: tell the operators what a
command did (the MQTT events topic, the web view's event log)."""

CommandHandler = Callable[[OperatorCommand], Awaitable[Mapping[str, Any] | None]]


class CommandActions:
    """The operator commands' handlers on one daemon (module docstring)."""

    def __init__(self, daemon: DaemonControl, announce: Announce) -> None:
        self.daemon = daemon
        self._announce = announce

    def handlers(self) -> dict[str, CommandHandler]:
        """Command name -> its handler."""
        return {"start_behaviour": self.start_behaviour, "stop_behaviour": self.stop_behaviour,
                "track_target": self.track_target, "upload_mission": self.upload_mission}

    def _session(self, system_id: int) -> VehicleSession:
        session = self.daemon.session(system_id)
        if session is None:
            raise CommandRejected(f"vehicle {system_id} is not served by this daemon")
        return session

    async def stop_behaviour(self, command: OperatorCommand) -> Mapping[str, Any]:
        args: StopBehaviour = command.args
        session = self._session(command.system_id)
        pipeline = session.pipeline
        stopped = session.behaviour.name
        # The active behaviour is handed back (to fallback_mode if given, else to the mode
        # command was taken from) and the idle one installed; the hold
        # stays set until a start_behaviour, as before run-time switching existed.
        self.daemon.switch_behaviour(command.system_id, self._gcs_config("none"), True,
                                     "operator stop", handback_mode=args.fallback_mode)
        self._announce(EventKind.BEHAVIOUR_STOPPED, command.system_id,
                                  "stopped by an operator", behaviour=stopped)
        if args.fallback_mode is None:
            return {"operator_hold": True, "stopped": stopped,
                    "command_state": str(pipeline.modes.state)}
        vehicle = self.daemon.vehicle_link(command.system_id)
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
        return {"operator_hold": True, "stopped": stopped, "mode": args.fallback_mode}

    def _gcs_config(self, name: str, args: StartBehaviour | None = None) -> GcsConfig:
        """The `GcsConfig` a started behaviour is built from: the command's gains, steps and
        start_s (0: at once); the setpoint rate is the daemon's. ValueError naming the bad
        argument."""
        gains = {} if args is None else dict(args.gains or args.params)
        steps = [] if args is None else [dataclasses.asdict(s) for s in args.steps]
        start_s = 0.0 if args is None or args.start_s is None else args.start_s
        return gcs_config(name, gains, steps, start_s,
                          self.daemon.config.gcs.setpoint_rate_hz, where="args")

    async def start_behaviour(self, command: OperatorCommand) -> Mapping[str, Any]:
        args: StartBehaviour = command.args
        session = self._session(command.system_id)
        loaded = session.behaviour
        name = args.behaviour
        finished = isinstance(loaded, OneShot) and loaded.finished
        if name == "none":
            raise CommandRejected("behaviour 'none' never takes command (stop_behaviour "
                                  "hands back)")
        if name not in BEHAVIOURS:
            close = difflib.get_close_matches(name, list(BEHAVIOURS), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise CommandRejected(f"behaviour {name!r} is not loaded: no such behaviour in "
                                  f"the registry{hint}; known: {', '.join(behaviour_names())}")
        resume = name == loaded.name and not args.has_arguments and not finished
        try:
            if resume:
                # The running instance goes on: only the operator hold is released.
                self.daemon.switch_behaviour(command.system_id, None, False, "operator start")
            else:
                self.daemon.switch_behaviour(command.system_id, self._gcs_config(name, args),
                                             False, f"operator start {name}")
        except ValueError as exc:
            if name == loaded.name and isinstance(loaded, OneShot) and loaded.finished:
                ended = loaded.ended_by or "done"
                raise CommandRejected(f"behaviour {name!r} has finished ({ended}); a new run "
                                      f"is built from the command's arguments: {exc}") from None
            raise CommandRejected(f"behaviour {name!r} refused: {exc}") from None
        self._announce(EventKind.BEHAVIOUR_STARTED, command.system_id,
                                  "started by an operator", behaviour=name)
        pipeline = session.pipeline
        inputs = pipeline.inputs()
        wants = inputs is not None and bool(session.behaviour.wants_command(inputs))
        return {"behaviour": name, "replaced": None if resume else loaded.name,
                "new_instance": not resume, "command_state": str(pipeline.modes.state),
                "wants_command": wants}

    async def track_target(self, command: OperatorCommand) -> Mapping[str, Any]:
        self._session(command.system_id)
        try:
            # Through the daemon, which records it in the tlog for the replay.
            result = self.daemon.track_target(command.system_id, command.args)
        except ValueError as exc:
            raise CommandRejected(str(exc)) from None
        return dict(result or {"target": dataclasses.asdict(command.args)})

    async def upload_mission(self, command: OperatorCommand) -> Mapping[str, Any]:
        args: UploadMission = command.args
        vehicle = self.daemon.vehicle_link(command.system_id)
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
