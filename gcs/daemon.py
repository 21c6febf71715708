"""The ground-station daemon: a thin asyncio shell around `gcs.pipeline.Pipeline`, one per
vehicle served.

    async with LinkManager(url) for each --connect URL:        (gcs.link: heartbeats,
        TaskGroup:                                              liveness, TIMESYNC, streams)
            link:pump:<i>   link subscription -> one bounded inbox (oldest dropped, counted)
            pipeline        inbox -> by source system id -> that vehicle's Pipeline.on_message
                            -> send to that vehicle -> tlog
            limits:<sysid>  PARAM_REQUEST_READ ROLL_LIMIT_DEG, PTCH_LIM_* until answered
            watchdog        link loss, stop conditions
        with ``mqtt``: gcs.mqtt_daemon.DaemonMqtt (telemetry, events, operator commands;
        never on the flight path); with ``web``: gcs.web.server.WebServer (the live web
        view, never on the flight path either); with a signing key every link signs and
        verifies

Vehicles (`DaemonConfig.system_ids`): each served system id has a `VehicleSession` of its
own -- a Pipeline (telemetry, video receiver, estimator, ModeManager, setpoint schedule,
latency tracker) and a Behaviour -- fed only that system's messages, so no state is shared
between vehicles. Its messages go back over the first link that has heard it, at its own
address on a udpin link. By default the daemon serves `target_system` alone, exactly as a
single-vehicle daemon; with ``system_ids = "any"`` a session is opened for each vehicle the
links accept, when its first message arrives. `report` keeps the single-vehicle format for
one vehicle and is keyed by system id for several.

The tlog (``--tlog``) is the whole session in the standard .tlog format (gcs.tlog), what
MAVProxy's and QGroundControl's hold: every message the daemon received, recorded by the
pipeline task in the order the pipelines consumed them, and every message it sent -- its
setpoints and mode commands, and the links' own traffic (heartbeats, TIMESYNC, parameter,
stream, command and mission messages), handed over by each `LinkManager` as it sends them.
A message the inbox dropped before the pipeline saw it is recorded when it is dropped,
behind the daemon's `gcs.behaviour_switch.UNCONSUMED_TAG` STATUSTEXT, so `gcs replay` skips
it and sees exactly what the live pipelines saw.

SIGINT / SIGTERM (or `request_stop`) shut down cleanly: every pipeline hands control back to
its autopilot first (DO_SET_MODE to the mode command was taken from, or the one an operator
chose: `gcs.setpoints.ModeManager.handback_target`; retried on the vehicle clock until the
HEARTBEAT shows a mode other than GUIDED, at most `handback_timeout_s` of wall time), then
the tasks are cancelled and the links closed. No exception in a message ends the loop: it is
counted, logged, and the next message is processed.

Logs are structured: ``event=NAME key=value ...`` lines, or one JSON object per line with
``log_format = "json"``.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import signal
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

from gcs.behaviour_switch import (
    BehaviourSwitch,
    apply_switch,
    switch_messages,
    unconsumed_marker,
)
from gcs.behaviours import Behaviour, MissionReader, TargetTaker, create_behaviour
from gcs.codec import CodecConfig, MavlinkCodec, MAVLinkMessage, SigningConfig, raw_packet
from gcs.config import DaemonConfig
from gcs.config_schema import GcsConfig
from gcs.daemon_inbox import INBOX_SIZE, Inbox, PipelineTicks
from gcs.daemon_log import log_event, log_session_events
from gcs.daemon_report import daemon_figures, vehicle_figures
from gcs.link import LinkConfig, LinkManager, VehicleLink
from gcs.link_types import unsafe_link_warning
from gcs.mqtt_daemon import DaemonMqtt
from gcs.pipeline import Pipeline
from gcs.setpoints import CommandState
from gcs.stream_camera import StreamCameras, reading_vehicle_s
from gcs.task_shutdown import cancel_and_wait
from gcs.tlog import TlogWriter
from gcs.transport import UdpTransport
from gcs.vehicle_session import VehicleSession
from gcs.vehicle_tasks import read_limits, serve_missions
from gcs.video_receiver import ReceivedFrame

# asyncio passes a task woken by a future through the ready queue once: two yields let it run
# (and send) before the pipeline answers the TIMESYNC request behind it.
_SETTLE_YIELDS = 2
# A consumer pass this much later than the last one means the daemon itself stood still (a
# SIGSTOP, an overloaded machine): the link's reader is let at the kernel's backlog first
# (its callback, the reader task and the pump are one loop turn each) so that the copies of
# FRESHEST_ONLY telemetry queued before the stall are skipped as stale, not acted on.
_STALL_S = 0.5
_CATCH_UP_YIELDS = 8



@dataclass
class DaemonCounters:
    inbox_dropped: int = 0
    pipeline_errors: int = 0
    sends_failed: int = 0
    other_systems: int = 0
    stale_dropped: int = 0
    last_error: str = ""
    limits_read: bool = False
    stopped_by: str = ""
    handed_back: bool | None = None


BehaviourFactory = Callable[[int], Behaviour]
"""system id -> a new behaviour for that vehicle."""


class Daemon:
    """One ground-station session over the configured links and vehicles (module docstring).

    `behaviour`, when given, is the primary vehicle's (the first of `config.vehicle_ids()`, or
    the first heard with ``system_ids = "any"``); every other vehicle gets its own from
    `behaviour_factory` (default: `create_behaviour(config.gcs)`).
    """

    def __init__(self, config: DaemonConfig, behaviour: Behaviour | None = None,
                 monotonic: Callable[[], float] = time.monotonic,
                 handback_timeout_s: float = 3.0,
                 behaviour_factory: BehaviourFactory | None = None,
                 web_scene: Any = None) -> None:
        self.config = config
        self._factory: BehaviourFactory = (
            behaviour_factory if behaviour_factory is not None
            else lambda _system_id: create_behaviour(config.gcs))
        self.sessions: dict[int, VehicleSession] = {}
        self._fixed_ids = config.vehicle_ids()
        first = behaviour if behaviour is not None else self._factory(
            self._fixed_ids[0] if self._fixed_ids else config.target_system)
        self._first_behaviour: Behaviour | None = first
        self._group: asyncio.TaskGroup | None = None
        for system_id in self._fixed_ids or ():
            self._open_session(system_id)
        self.counters = DaemonCounters()
        self.ticks = PipelineTicks()
        self.managers: list[LinkManager] = []
        self.handback_timeout_s = handback_timeout_s
        self._now = monotonic
        self._inbox: Inbox | None = None
        self._stop_reason = ""
        self._tlog: TlogWriter | None = None
        self._started = asyncio.Event()
        self._session_tasks: list[asyncio.Task[None]] = []
        self.mqtt: DaemonMqtt | None = None
        # The live web view (gcs.web) with ``web``; `web_scene` (a gcs.web.snapshot.WebScene)
        # is what a harness knows that the daemon does not (the true obstacles).
        self.web: Any = None
        self._web_scene = web_scene
        # Behaviour switches are recorded in the tlog as the ground station's own messages,
        # encoded apart from the links (their sequence numbers stay the links' own).
        self._record_codec = MavlinkCodec(CodecConfig())
        self._switch_records = 0
        # Cameras read from video streams (gcs.stream_camera), when `video` is configured.
        self.streams: StreamCameras | None = (
            StreamCameras(config.video, config.video_latency_s,
                          self._fixed_ids[0] if self._fixed_ids else config.target_system)
            if config.video else None)

    @property
    def cameras_system_id(self) -> int | None:
        """The vehicle whose camera the ``video`` streams are."""
        return None if self.streams is None else self.streams.cameras[0].system_id

    # -- vehicles ----------------------------------------------------------------------------

    def _open_session(self, system_id: int) -> VehicleSession:
        behaviour = self._first_behaviour
        self._first_behaviour = None
        if behaviour is None:
            behaviour = self._factory(system_id)
        session = VehicleSession(system_id, behaviour,
                                 Pipeline(self.config.pipeline_config(system_id), behaviour))
        self.sessions[system_id] = session
        if self._group is not None:
            self._start_session_tasks(session)
        return session

    def session(self, system_id: int) -> VehicleSession | None:
        """The session of vehicle `system_id` (None: not served, or not heard yet)."""
        return self.sessions.get(system_id)

    @property
    def primary(self) -> VehicleSession | None:
        """The first vehicle's session (None before any is heard with ``"any"``)."""
        return next(iter(self.sessions.values()), None)

    @property
    def behaviour(self) -> Behaviour:
        """The primary vehicle's behaviour now (operators may switch it, `switch_behaviour`)."""
        primary = self.primary
        if primary is not None:
            return primary.behaviour
        assert self._first_behaviour is not None
        return self._first_behaviour

    @property
    def pipeline(self) -> Pipeline:
        """The primary vehicle's pipeline; LookupError before any vehicle is heard with
        ``system_ids = "any"``."""
        primary = self.primary
        if primary is None:
            raise LookupError("no vehicle has been heard yet (system_ids = any)")
        return primary.pipeline

    def vehicle_link(self, system_id: int) -> VehicleLink | None:
        """The link state of `system_id`: from the first link that has heard it."""
        for manager in self.managers:
            vehicle = manager.vehicle(system_id)
            if vehicle is not None:
                return vehicle
        return None

    @property
    def vehicle(self) -> VehicleLink | None:
        """The primary vehicle's link state (None: not heard yet)."""
        primary = self.primary
        return None if primary is None else self.vehicle_link(primary.system_id)

    # -- control -----------------------------------------------------------------------------

    def request_stop(self, reason: str = "request") -> None:
        """Begin the clean shutdown (hand back, then close); safe from a signal handler."""
        if not self._stop_reason:
            self._stop_reason = reason
        if self._inbox is not None:
            self._inbox.stop.set()

    async def wait_started(self) -> None:
        await self._started.wait()

    def switch_behaviour(self, system_id: int, gcs: GcsConfig | None, operator_hold: bool,
                         reason: str, handback_mode: str | None = None) -> Behaviour | None:
        """Give vehicle `system_id` the behaviour `gcs` names (None: keep its behaviour) and
        the operator hold `operator_hold`, now: the old behaviour is handed back if it was
        streaming (to `handback_mode` when an operator chose one, else to the mode command was
        taken from: `gcs.setpoints.ModeManager`), the switch is recorded in the tlog where it
        happens in the message sequence (gcs.behaviour_switch), so a replay reproduces it.
        The new behaviour (None when kept); LookupError for a vehicle not served, ValueError
        (nothing changed) for a behaviour the registry cannot build from `gcs`."""
        session = self.sessions.get(system_id)
        if session is None:
            raise LookupError(f"vehicle {system_id} is not served by this daemon")
        behaviour = None if gcs is None else create_behaviour(gcs)
        switch = BehaviourSwitch(system_id, gcs, operator_hold, reason,
                                 handback_mode=handback_mode)
        self._record_switch(switch)
        old = session.behaviour.name
        out = apply_switch(session.pipeline, switch, behaviour)
        if behaviour is not None:
            session.behaviour = behaviour
        log_event("behaviour_switch", old=old, new=session.behaviour.name,
                  operator_hold=operator_hold, reason=reason, system_id=system_id)
        if out:
            self._send(session, out)
        log_session_events(session)
        if (behaviour is not None and self._group is not None and not session.missions_started
                and isinstance(behaviour, MissionReader)):
            session.missions_started = True
            self._session_tasks.append(self._group.create_task(self._missions(session),
                                                               name=f"missions:{system_id}"))
        return behaviour

    def track_target(self, system_id: int, target: Any) -> Any:
        """Hand an operator's ``track_target`` (a `gcs.mqtt_commands.TrackTarget`) to vehicle
        `system_id`'s behaviour now, recorded in the tlog here (gcs.behaviour_switch) so a
        replay hands it over at the same point; the behaviour's answer. LookupError for a
        vehicle not served, ValueError (nothing recorded) for a behaviour that takes no
        targets or refuses this one."""
        session = self.sessions.get(system_id)
        if session is None:
            raise LookupError(f"vehicle {system_id} is not served by this daemon")
        behaviour = session.behaviour
        if not isinstance(behaviour, TargetTaker):
            raise ValueError(f"the active behaviour {behaviour.name!r} does not take targets")
        switch = BehaviourSwitch(system_id, None, session.pipeline.operator_hold,
                                 "operator track_target", track_target=target)
        answer = behaviour.track_target(target)  # raises before anything is recorded
        self._record_switch(switch)
        return answer

    def _record_switch(self, switch: BehaviourSwitch) -> None:
        """Write `switch` into the tlog, here in the message sequence (gcs.behaviour_switch)."""
        if self._tlog is not None:
            self._switch_records = self._switch_records % 0xFFFF + 1
            for msg in switch_messages(switch, self._switch_records):
                self._tlog.write(self._record_codec.encode(msg))

    # -- run ---------------------------------------------------------------------------------

    def _link_configs(self) -> list[LinkConfig]:
        rates = {"ATTITUDE": self.config.gcs.setpoint_rate_hz, "GLOBAL_POSITION_INT": 10.0,
                 "VFR_HUD": 10.0, "WIND": 2.0, "SYS_STATUS": 1.0,
                 # The vehicle's home, the origin of the local frames (gcs.vehicle_state).
                 "HOME_POSITION": 0.5}
        key = self.config.signing_secret()
        codec = CodecConfig(signing=None if key is None else SigningConfig(
            key, link_id=self.config.signing_link_id))
        allowed = None if self._fixed_ids is None else frozenset(self._fixed_ids)
        udp = ("udpin:", "udpout:")
        return [LinkConfig(url=url, link_timeout_s=self.config.link_timeout_s, codec=codec,
                           message_rates_hz=rates if i == 0 else {},
                           allowed_system_ids=allowed, answer_timesync_requests=False,
                           peer_address=(self.config.peer_address if url.startswith(udp)
                                         else None),
                           follow_sender=self.config.follow_sender)
                for i, url in enumerate(self.config.connect)]

    def refusals(self) -> dict[str, int]:
        """Every link's refusals summed by reason (`gcs.link.LinkManager.refusals`): what the
        shutdown summary, the MQTT status and the web view's link health show."""
        total: dict[str, int] = {}
        for manager in self.managers:
            for reason, count in manager.refusals().items():
                total[reason] = total.get(reason, 0) + count
        return total

    async def run(self, install_signal_handlers: bool = True) -> dict[str, Any]:
        """Run until stopped; the daemon's report (`report`)."""
        inbox = Inbox()
        self._inbox = inbox
        if self._stop_reason:
            inbox.stop.set()
        loop = asyncio.get_running_loop()
        installed: list[signal.Signals] = []
        if install_signal_handlers:
            for sig in (signal.SIGINT, signal.SIGTERM):
                # A loop off the main thread (ValueError, RuntimeError) or one without
                # signal support (NotImplementedError) cannot take the handlers: the daemon
                # still stops through request_stop, and only installed ones are removed.
                with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
                    loop.add_signal_handler(sig, self.request_stop, sig.name.lower())
                    installed.append(sig)
        if self.config.tlog is not None:
            self._tlog = TlogWriter(self.config.tlog)
        try:
            async with contextlib.AsyncExitStack() as stack:
                for link_config in self._link_configs():
                    self.managers.append(await stack.enter_async_context(
                        LinkManager(link_config, record_sent=self._record_packet)))
                mqtt_config = self.config.mqtt_config()
                if mqtt_config is not None:
                    # The broker is never on the flight path: the bridge only queues.
                    self.mqtt = await stack.enter_async_context(
                        DaemonMqtt(self, mqtt_config.with_environment()))
                web_config = self.config.web_config()
                if web_config is not None:
                    from gcs.web.server import WebServer

                    self.web = await stack.enter_async_context(
                        WebServer(self, web_config, self._web_scene))
                for manager in self.managers:
                    warning = unsafe_link_warning(manager.config)
                    if warning is not None:
                        log_event("unsigned_link", logging.WARNING, link=manager.config.url,
                                  detail=warning)
                ids = "any" if self._fixed_ids is None else ",".join(map(str, self._fixed_ids))
                log_event("started", links=",".join(self.config.connect),
                          behaviour=self.behaviour.name, target_system=ids)
                async with asyncio.TaskGroup() as group:
                    self._group = group
                    tasks = [group.create_task(self._pump(m, inbox), name=f"link:pump:{i}")
                             for i, m in enumerate(self.managers)]
                    tasks.append(group.create_task(self._consume(inbox), name="pipeline"))
                    tasks.append(group.create_task(self._watchdog(), name="watchdog"))
                    if self.streams is not None:
                        tasks.append(group.create_task(self._run_streams(self.streams),
                                                       name="video:streams"))
                    for session in self.sessions.values():
                        self._start_session_tasks(session)
                    self._started.set()
                    await inbox.stop.wait()
                    self.counters.stopped_by = self._stop_reason or "request"
                    log_event("stopping", reason=self.counters.stopped_by)
                    await self._hand_back_all()
                    # Cancelled and waited for until each has ended: a single cancel can be
                    # lost (`gcs.task_shutdown`), and the group would then wait for ever.
                    await cancel_and_wait(tasks + self._session_tasks)
                self._group = None
        finally:
            self._group = None
            if self.streams is not None:
                self.streams.stop()
            for sig in installed:
                loop.remove_signal_handler(sig)
            if self._tlog is not None:
                self._tlog.close()
        report = self.report()
        log_event("stopped", setpoints=report["setpoints_sent"],
                  frames_received=report["frames_received"],
                  frames_dropped=report["frames_dropped"],
                  **{f"refused_{k}": v for k, v in report["refusals"].items()})
        return report

    def _start_session_tasks(self, session: VehicleSession) -> None:
        assert self._group is not None
        sid = session.system_id
        self._session_tasks.append(self._group.create_task(self._read_limits(session),
                                                           name=f"limits:{sid}"))
        if isinstance(session.behaviour, MissionReader):
            session.missions_started = True
            self._session_tasks.append(self._group.create_task(self._missions(session),
                                                               name=f"missions:{sid}"))

    def _record_packet(self, packet: bytes) -> None:
        if self._tlog is not None:
            self._tlog.write(packet)

    def _record_unconsumed(self, msg: MAVLinkMessage) -> None:
        """Received, never consumed (the inbox overflowed, or a newer copy made it stale): in
        the tlog, behind the marker that tells `gcs replay` to skip it."""
        if self._tlog is not None:
            self._tlog.write(self._record_codec.encode(unconsumed_marker()))
            self._tlog.write(raw_packet(msg))

    async def _pump(self, manager: LinkManager, inbox: Inbox) -> None:
        with manager.subscribe_all(maxsize=INBOX_SIZE) as sub:
            async for msg in sub:
                dropped = inbox.put(msg)
                if dropped is not None:
                    self.counters.inbox_dropped += 1
                    self._record_unconsumed(dropped)

    async def _consume(self, inbox: Inbox) -> None:
        last_pass_s = self._now()
        while True:
            await inbox.wake.wait()
            if self._now() - last_pass_s > _STALL_S:
                for _ in range(_CATCH_UP_YIELDS):
                    await asyncio.sleep(0)
            inbox.wake.clear()
            done = 0
            while inbox.messages:
                msg = inbox.messages.popleft()
                if inbox.is_stale(msg):
                    self.counters.stale_dropped += 1
                    self._record_unconsumed(msg)
                    continue
                self._process(msg)
                if msg.get_type() == "TIMESYNC" and msg.tc1 == 0:
                    # Let the tasks woken by what came before the request (a mission upload,
                    # a parameter read) send first: the answer then closes a step of a SITL
                    # in lockstep at the same point of the stream whatever the machine's load.
                    self.ticks.notify()
                    for _ in range(_SETTLE_YIELDS):
                        await asyncio.sleep(0)
                    self._answer_timesync(msg)
                done += 1
                if done % 64 == 0:
                    # Yield so the links (heartbeats, TIMESYNC, reading) run under a flood.
                    await asyncio.sleep(0)
            self.ticks.notify()
            await asyncio.sleep(0)
            last_pass_s = self._now()

    async def _run_streams(self, streams: StreamCameras) -> None:
        """Start the capture threads and feed their frames to the stream's vehicle."""
        streams.start()
        for camera in streams.cameras:
            log_event("video_stream", camera_id=camera.source.camera_id, url=camera.source.url,
                      latency_s=camera.clock.latency_s,
                      capture_time="stream timestamps placed on the vehicle clock by TIMESYNC, "
                                   "minus latency_s; arrival minus latency_s without them")

        def vehicle_s(local_s: float) -> float | None:
            system_id = streams.cameras[0].system_id
            session = self.sessions.get(system_id)
            link = self.vehicle_link(system_id)
            return reading_vehicle_s(
                None if link is None or link.clock_map is None
                else link.clock_map.vehicle_s(local_s),
                None if session is None else session.pipeline.vehicle_time_s)

        def deliver(frame: ReceivedFrame) -> None:
            session = self.sessions.get(frame.sysid)
            if session is None:
                return
            out = session.pipeline.on_frame(frame, self._now())
            if out:
                self._send(session, out)
            log_session_events(session)

        await streams.run(vehicle_s, deliver)

    def _answer_timesync(self, msg: MAVLinkMessage) -> None:
        """Answer a vehicle's TIMESYNC request here, after every message received before it has
        been processed and its setpoints sent: the answer then also tells a SITL in lockstep
        (sitl.lockstep) that it may take its next step."""
        vehicle = self.vehicle_link(msg.get_srcSystem())
        if vehicle is not None:
            vehicle.answer_timesync(msg)

    def _process(self, msg: MAVLinkMessage) -> None:
        system_id = msg.get_srcSystem()
        session = self.sessions.get(system_id)
        if session is None:
            if self._fixed_ids is not None:
                # The links refuse other systems; one that slipped through is not ours.
                self.counters.other_systems += 1
                return
            session = self._open_session(system_id)
            log_event("vehicle_added", system_id=system_id, behaviour=session.behaviour.name)
        vehicle = self.vehicle_link(system_id)
        if vehicle is not None:
            session.pipeline.clock_map = vehicle.clock_map
        if self.streams is not None and system_id == self.cameras_system_id:
            self.streams.poses.observe(msg)
        try:
            if self._tlog is not None:
                self._tlog.write(raw_packet(msg))
            out = session.pipeline.on_message(msg, self._now())
        except Exception as exc:  # one bad message must never end the daemon
            self.counters.pipeline_errors += 1
            self.counters.last_error = f"{type(exc).__name__}: {exc}"
            log_event("pipeline_error", logging.WARNING, error=self.counters.last_error,
                      message=msg.get_type(), system_id=system_id)
            return
        if out:
            self._send(session, out)
        log_session_events(session)

    def _send(self, session: VehicleSession, messages: list[MAVLinkMessage]) -> None:
        """Send `messages` to `session`'s vehicle: over the first link that has heard it (the
        first link before any has), at its own address on a udpin link."""
        vehicle = self.vehicle_link(session.system_id)
        manager = vehicle.manager if vehicle is not None else self.managers[0]
        transport = manager.transport
        address = (vehicle.address if vehicle is not None and isinstance(transport, UdpTransport)
                   and transport.url.kind == "udpin" else None)
        for msg in messages:
            packet = manager.codec.encode(msg)
            if self._tlog is not None:
                self._tlog.write(packet)
            sent = (transport.send_to(packet, address) if address is not None
                    and isinstance(transport, UdpTransport) else transport.send(packet))
            if not sent:
                self.counters.sends_failed += 1
        session.pipeline.note_sent(messages, self._now())
        if self.mqtt is not None:
            self.mqtt.on_sent(messages)
        if self.web is not None:
            self.web.on_sent(session.system_id, messages)

    async def _read_limits(self, session: VehicleSession) -> None:
        await read_limits(session, self.vehicle_link, self.ticks)
        self.counters.limits_read = all(s.limits_read for s in self.sessions.values())

    async def _missions(self, session: VehicleSession) -> None:
        await serve_missions(session, self.vehicle_link, self.ticks)

    async def _watchdog(self) -> None:
        """Stop with ``link_lost`` once every vehicle heard has been silent for
        `exit_after_link_lost_s` (one vehicle lost among several keeps the daemon serving the
        others)."""
        lost_since: float | None = None
        while True:
            await asyncio.sleep(0.1)
            vehicles = [v for sid in self.sessions if (v := self.vehicle_link(sid)) is not None]
            if not vehicles or any(v.alive for v in vehicles):
                lost_since = None
                continue
            now = self._now()
            lost_since = lost_since if lost_since is not None else now
            limit = self.config.exit_after_link_lost_s
            if limit > 0.0 and now - lost_since >= limit:
                self.request_stop("link_lost")
                return

    async def _hand_back_all(self) -> None:
        sessions = list(self.sessions.values())
        await asyncio.gather(*(self._hand_back(s) for s in sessions))
        outcomes = [s.handed_back for s in sessions if s.handed_back is not None]
        self.counters.handed_back = all(outcomes) if outcomes else None

    async def _hand_back(self, session: VehicleSession) -> None:
        switch = BehaviourSwitch(session.system_id, None, session.pipeline.operator_hold,
                                 "shutdown", release=True)
        self._record_switch(switch)
        out = apply_switch(session.pipeline, switch)
        if not out:
            return
        vehicle = self.vehicle_link(session.system_id)
        if vehicle is None or not vehicle.alive:
            session.handed_back = False
            log_event("handback_skipped", logging.WARNING, reason="vehicle not reachable",
                      system_id=session.system_id)
            return
        self._send(session, out)
        log_session_events(session)
        deadline = self._now() + self.handback_timeout_s
        while self._now() < deadline:
            if session.pipeline.modes.state is CommandState.AUTOPILOT:
                session.handed_back = True
                return
            await asyncio.sleep(0.02)
        session.handed_back = False
        log_event("handback_unconfirmed", logging.WARNING, timeout_s=self.handback_timeout_s,
                  system_id=session.system_id)

    # -- figures -----------------------------------------------------------------------------

    def vehicle_report(self, session: VehicleSession) -> dict[str, Any]:
        """One vehicle's figures (`gcs.daemon_report.vehicle_figures`)."""
        streams = (None if self.streams is None or session.system_id != self.cameras_system_id
                   else self.streams.report())
        return vehicle_figures(session, streams)

    def report(self) -> dict[str, Any]:
        """The daemon's figures for the flight report (`gcs.daemon_report.daemon_figures`)."""
        sessions = list(self.sessions.values())
        return daemon_figures([self.vehicle_report(s) for s in sessions],
                              [s.system_id for s in sessions], self.behaviour.name,
                              asdict(self.counters), self.refusals(),
                              None if self.web is None else self.web.report())
