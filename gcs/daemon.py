"""The ground-station daemon: a thin asyncio shell around `gcs.pipeline.Pipeline`.

    async with LinkManager(url) for each --connect URL:        (gcs.link: heartbeats,
        TaskGroup:                                              liveness, TIMESYNC, streams)
            link:pump:<i>  link subscription -> one bounded inbox (oldest dropped, counted)
            pipeline       inbox -> Pipeline.on_message -> send -> tlog
            limits         PARAM_REQUEST_READ ROLL_LIMIT_DEG, PTCH_LIM_* until answered
            watchdog       link loss, stop conditions
        with ``mqtt``: gcs.mqtt_daemon.DaemonMqtt (telemetry, events, operator commands;
        never on the flight path); with a signing key every link signs and verifies

The tlog (``--tlog``) is written by the pipeline task: every message the pipeline consumed,
in the order it consumed them, and every message it sent, in the standard .tlog format
(gcs.tlog). A replay of it (`gcs replay`) therefore sees exactly what the live pipeline saw,
even when the inbox overflowed. The links' own housekeeping (heartbeats, TIMESYNC, parameter
and stream requests) is not part of it.

SIGINT / SIGTERM (or `request_stop`) shut down cleanly: the pipeline hands control back to the
autopilot first (DO_SET_MODE AUTO, retried on the vehicle clock until the HEARTBEAT shows a
mode other than GUIDED, at most `handback_timeout_s` of wall time), then the tasks are
cancelled and the links closed. No exception in a message ends the loop: it is counted,
logged, and the next message is processed.

Logs are structured: ``event=NAME key=value ...`` lines, or one JSON object per line with
``log_format = "json"``.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import signal
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

from gcs.behaviours import Behaviour, create_behaviour
from gcs.codec import CodecConfig, MAVLinkMessage, SigningConfig, raw_packet
from gcs.config import DaemonConfig
from gcs.link import LIMIT_PARAMETERS, LinkConfig, LinkError, LinkManager, VehicleLink
from gcs.mqtt_daemon import DaemonMqtt
from gcs.pipeline import Pipeline
from gcs.setpoints import CommandState
from gcs.tlog import TlogWriter

log = logging.getLogger("gcs.daemon")

INBOX_SIZE = 4096


class _KeyValueFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        fields = getattr(record, "fields", None)
        base = f"{self.formatTime(record)} {record.levelname.lower()} {record.name}"
        if isinstance(fields, dict):
            items = " ".join(f"{k}={_kv(v)}" for k, v in fields.items())
            return f"{base} event={record.getMessage()} {items}".rstrip()
        return f"{base} msg={_kv(record.getMessage())}"


class _JsonFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        fields = getattr(record, "fields", None)
        out: dict[str, Any] = {"time": record.created, "level": record.levelname.lower(),
                               "logger": record.name}
        if isinstance(fields, dict):
            out["event"] = record.getMessage()
            out.update(fields)
        else:
            out["msg"] = record.getMessage()
        return json.dumps(out, default=str)


def _kv(value: object) -> str:
    text = str(value)
    return json.dumps(text) if (" " in text or "=" in text or not text) else text


def configure_logging(log_format: str, level: int = logging.INFO) -> None:
    """Structured logs on stderr for the gcs.* loggers."""
    handler = logging.StreamHandler()
    handler.setFormatter(_JsonFormatter() if log_format == "json" else _KeyValueFormatter())
    root = logging.getLogger("gcs")
    root.handlers[:] = [handler]
    root.setLevel(level)
    root.propagate = False


def log_event(event: str, level: int = logging.INFO, **fields: object) -> None:
    log.log(level, event, extra={"fields": fields})


@dataclass
class DaemonCounters:
    inbox_dropped: int = 0
    pipeline_errors: int = 0
    sends_failed: int = 0
    last_error: str = ""
    limits_read: bool = False
    stopped_by: str = ""
    handed_back: bool | None = None


@dataclass
class _Shared:
    stop: asyncio.Event = field(default_factory=asyncio.Event)
    inbox: deque[MAVLinkMessage] = field(default_factory=lambda: deque(maxlen=INBOX_SIZE))
    wake: asyncio.Event = field(default_factory=asyncio.Event)


class Daemon:
    """One ground-station session over the configured links (module docstring)."""

    def __init__(self, config: DaemonConfig, behaviour: Behaviour | None = None,
                 monotonic: Callable[[], float] = time.monotonic,
                 handback_timeout_s: float = 3.0) -> None:
        self.config = config
        self.behaviour = behaviour if behaviour is not None else create_behaviour(config.gcs)
        self.pipeline = Pipeline(config.pipeline_config(), self.behaviour)
        self.counters = DaemonCounters()
        self.managers: list[LinkManager] = []
        self.handback_timeout_s = handback_timeout_s
        self._now = monotonic
        self._shared: _Shared | None = None
        self._stop_reason = ""
        self._events_logged = 0
        self._tlog: TlogWriter | None = None
        self._started = asyncio.Event()
        self.mqtt: DaemonMqtt | None = None

    # -- control -----------------------------------------------------------------------------

    def request_stop(self, reason: str = "request") -> None:
        """Begin the clean shutdown (hand back, then close); safe from a signal handler."""
        if not self._stop_reason:
            self._stop_reason = reason
        if self._shared is not None:
            self._shared.stop.set()

    async def wait_started(self) -> None:
        await self._started.wait()

    @property
    def vehicle(self) -> VehicleLink | None:
        if not self.managers:
            return None
        return self.managers[0].vehicle(self.config.target_system)

    # -- run ---------------------------------------------------------------------------------

    def _link_configs(self) -> list[LinkConfig]:
        rates = {"ATTITUDE": self.config.gcs.setpoint_rate_hz, "GLOBAL_POSITION_INT": 10.0,
                 "VFR_HUD": 10.0, "WIND": 2.0, "SYS_STATUS": 1.0}
        key = self.config.signing_secret()
        codec = CodecConfig(signing=None if key is None else SigningConfig(
            key, link_id=self.config.signing_link_id))
        return [LinkConfig(url=url, link_timeout_s=self.config.link_timeout_s, codec=codec,
                           message_rates_hz=rates if i == 0 else {},
                           allowed_system_ids=frozenset({self.config.target_system}))
                for i, url in enumerate(self.config.connect)]

    async def run(self, install_signal_handlers: bool = True) -> dict[str, Any]:
        """Run until stopped; the daemon's report (`report`)."""
        shared = _Shared()
        self._shared = shared
        if self._stop_reason:
            shared.stop.set()
        loop = asyncio.get_running_loop()
        installed: list[signal.Signals] = []
        if install_signal_handlers:
            for sig in (signal.SIGINT, signal.SIGTERM):
                with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
                    loop.add_signal_handler(sig, self.request_stop, sig.name.lower())
                    installed.append(sig)
        if self.config.tlog is not None:
            self._tlog = TlogWriter(self.config.tlog)
        try:
            async with contextlib.AsyncExitStack() as stack:
                for link_config in self._link_configs():
                    self.managers.append(await stack.enter_async_context(
                        LinkManager(link_config)))
                mqtt_config = self.config.mqtt_config()
                if mqtt_config is not None:
                    # The broker is never on the flight path: the bridge only queues.
                    self.mqtt = await stack.enter_async_context(
                        DaemonMqtt(self, mqtt_config.with_environment()))
                log_event("started", links=",".join(self.config.connect),
                          behaviour=self.behaviour.name, target_system=self.config.target_system)
                async with asyncio.TaskGroup() as group:
                    tasks = [group.create_task(self._pump(i, m, shared), name=f"link:pump:{i}")
                             for i, m in enumerate(self.managers)]
                    tasks.append(group.create_task(self._consume(shared), name="pipeline"))
                    tasks.append(group.create_task(self._read_limits(), name="limits"))
                    tasks.append(group.create_task(self._watchdog(), name="watchdog"))
                    if callable(getattr(self.behaviour, "take_mission", None)):
                        tasks.append(group.create_task(self._missions(), name="missions"))
                    self._started.set()
                    await shared.stop.wait()
                    self.counters.stopped_by = self._stop_reason or "request"
                    log_event("stopping", reason=self.counters.stopped_by)
                    await self._hand_back(shared)
                    for task in tasks:
                        task.cancel()
        finally:
            for sig in installed:
                loop.remove_signal_handler(sig)
            if self._tlog is not None:
                self._tlog.close()
        report = self.report()
        log_event("stopped", setpoints=report["setpoints_sent"],
                  frames_received=report["frames_received"],
                  frames_dropped=report["frames_dropped"])
        return report

    async def _pump(self, index: int, manager: LinkManager, shared: _Shared) -> None:
        with manager.subscribe_all(maxsize=INBOX_SIZE) as sub:
            async for msg in sub:
                if len(shared.inbox) == shared.inbox.maxlen:
                    self.counters.inbox_dropped += 1
                shared.inbox.append(msg)
                shared.wake.set()

    async def _consume(self, shared: _Shared) -> None:
        while True:
            await shared.wake.wait()
            shared.wake.clear()
            done = 0
            while shared.inbox:
                msg = shared.inbox.popleft()
                self._process(msg)
                done += 1
                if done % 64 == 0:
                    # Yield so the links (heartbeats, TIMESYNC, reading) run under a flood.
                    await asyncio.sleep(0)
            await asyncio.sleep(0)

    def _process(self, msg: MAVLinkMessage) -> None:
        vehicle = self.vehicle
        if vehicle is not None:
            self.pipeline.clock_map = vehicle.clock_map
        try:
            if self._tlog is not None:
                self._tlog.write(raw_packet(msg))
            out = self.pipeline.on_message(msg, self._now())
        except Exception as exc:  # one bad message must never end the daemon
            self.counters.pipeline_errors += 1
            self.counters.last_error = f"{type(exc).__name__}: {exc}"
            log_event("pipeline_error", logging.WARNING, error=self.counters.last_error,
                      message=msg.get_type())
            return
        if out:
            self._send(out)
        self._log_new_events()

    def _send(self, messages: list[MAVLinkMessage]) -> None:
        manager = self.managers[0]
        for msg in messages:
            packet = manager.codec.encode(msg)
            if self._tlog is not None:
                self._tlog.write(packet)
            if not manager.transport.send(packet):
                self.counters.sends_failed += 1
        self.pipeline.note_sent(messages, self._now())
        if self.mqtt is not None:
            self.mqtt.on_sent(messages)

    def _log_new_events(self) -> None:
        events = self.pipeline.modes.events
        while self._events_logged < len(events):
            e = events[self._events_logged]
            self._events_logged += 1
            log_event("mode_" + e.kind, mode=e.mode, vehicle_time_s=f"{e.time_s:.3f}",
                      detail=e.detail)

    async def _read_limits(self) -> None:
        """Ask for the attitude limits until the pipeline has them (the answers reach the
        pipeline through the message stream, so a replay sees them too)."""
        while self.pipeline.limits is None:
            vehicle = self.vehicle
            if vehicle is None:
                await asyncio.sleep(0.1)
                continue
            try:
                await vehicle.read_parameters(LIMIT_PARAMETERS)
            except LinkError as exc:
                log_event("limits_unavailable", logging.WARNING, error=str(exc))
            # The pipeline consumes the PARAM_VALUE answers shortly after the link did.
            for _ in range(20):
                if self.pipeline.limits is not None:
                    break
                await asyncio.sleep(0.05)
        self.counters.limits_read = True
        lim = self.pipeline.limits
        log_event("limits", roll_max_rad=f"{lim.roll_max_rad:.4f}",
                  pitch_min_rad=f"{lim.pitch_min_rad:.4f}",
                  pitch_max_rad=f"{lim.pitch_max_rad:.4f}")

    async def _missions(self) -> None:
        """For a behaviour that plans missions (gcs.behaviours.DistanceObservation): download
        the vehicle's mission once and hand it over, then upload whatever the behaviour asks
        for, newest first, reporting each outcome back. Mission traffic goes over the link
        directly (like the limits), so it is not in the tlog."""
        behaviour: Any = self.behaviour
        downloaded = False
        while True:
            vehicle = self.vehicle
            if vehicle is None or not vehicle.alive:
                await asyncio.sleep(0.05)
                continue
            if not downloaded:
                try:
                    items = await vehicle.download_mission()
                except LinkError as exc:
                    log_event("mission_download_failed", logging.WARNING, error=str(exc))
                    await asyncio.sleep(0.2)
                    continue
                downloaded = True
                behaviour.mission_downloaded(items)
                log_event("mission_downloaded", items=len(items))
            plan = behaviour.take_mission()
            if plan is None:
                await asyncio.sleep(0.02)
                continue
            error: str | None = None
            try:
                await vehicle.upload_mission(plan)
            except LinkError as exc:
                error = str(exc)
            behaviour.mission_result(error)
            log_event("mission_uploaded" if error is None else "mission_upload_failed",
                      logging.INFO if error is None else logging.WARNING, items=len(plan),
                      error=error or "")

    async def _watchdog(self) -> None:
        lost_since: float | None = None
        while True:
            await asyncio.sleep(0.1)
            vehicle = self.vehicle
            alive = vehicle is not None and vehicle.alive
            if alive:
                lost_since = None
                continue
            if vehicle is None:
                continue
            now = self._now()
            lost_since = lost_since if lost_since is not None else now
            limit = self.config.exit_after_link_lost_s
            if limit > 0.0 and now - lost_since >= limit:
                self.request_stop("link_lost")
                return

    async def _hand_back(self, shared: _Shared) -> None:
        out = self.pipeline.release("shutdown")
        if not out:
            return
        vehicle = self.vehicle
        if vehicle is None or not vehicle.alive:
            self.counters.handed_back = False
            log_event("handback_skipped", logging.WARNING, reason="vehicle not reachable")
            return
        self._send(out)
        self._log_new_events()
        deadline = self._now() + self.handback_timeout_s
        while self._now() < deadline:
            if self.pipeline.modes.state is CommandState.AUTOPILOT:
                self.counters.handed_back = True
                return
            await asyncio.sleep(0.02)
        self.counters.handed_back = False
        log_event("handback_unconfirmed", logging.WARNING, timeout_s=self.handback_timeout_s)

    # -- figures -----------------------------------------------------------------------------

    def report(self) -> dict[str, Any]:
        """The daemon's figures for the flight report."""
        p = self.pipeline
        lat = p.latency.summary()
        rx = p.receiver.stats
        dropped = (p.stats.frames_stale + p.stats.frames_future + rx.frames_dropped
                   + rx.handshakes_refused)
        return {
            "behaviour": self.behaviour.name,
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
            "daemon": asdict(self.counters),
            "behaviour_report": self.behaviour.report(),
        }
