"""The daemon's MQTT side: telemetry and events out, operator commands in (aiomqtt 2.x).

`MqttBridge` is an async context manager. Entering it starts one supervised task,
``mqtt:supervisor``, that connects to the broker, runs a session, and after any failure
(broker down, refused, killed, restarted) waits a jittered exponential backoff
(`gcs.link.backoff_delay_s`) and connects again -- forever, without ever raising into the
daemon. A session runs three tasks in one `asyncio.TaskGroup`:

* ``mqtt:publisher`` -- drains the outgoing queue into the broker;
* ``mqtt:commands``  -- reads ``<prefix>/vehicle/+/command``, validates each command
  (`gcs.mqtt_commands`), runs its handler in a task of its own and publishes the reply;
* ``mqtt:telemetry`` -- (outside the session, always running) samples the telemetry source
  at `MqttConfig.telemetry_rate_hz` and queues one message per vehicle.

The broker is never on the flight-critical path: every ``publish_*`` method is synchronous
and never blocks -- it puts the message in a bounded queue and returns. While disconnected,
volatile messages (telemetry, detections, estimates, setpoints) are dropped at once and
counted (so are those still queued when the connection drops); the others (events,
behaviour, replies) wait in the queue, whose oldest entries are dropped and counted when it
is full. Inbound messages are bounded by aiomqtt's queue
(`max_queued_incoming_messages`) and at most `max_concurrent_commands` run at once.

Status: ``<prefix>/gcs/<id>/status`` is retained; it says online after each connect, offline
on a clean exit, and the broker publishes the same offline object as our last will when the
connection dies; `publish_health` adds the daemon's link health to it (and to every later one).

Credentials come from the config or from the environment (``GCS_MQTT_USERNAME``,
``GCS_MQTT_PASSWORD``), never from the URL (a URL with ``user:pass@`` is refused so that
secrets never sit on a command line) and are never logged or shown in a repr. ``mqtts://``
enables TLS with the system's or the configured CA.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import logging
import math
import os
import random
import ssl
import time
from collections import deque
from collections.abc import Awaitable, Callable, Iterable, Mapping
from dataclasses import dataclass, field
from types import TracebackType
from typing import Any
from urllib.parse import urlsplit

import aiomqtt

from gcs.link import backoff_delay_s
from gcs.mqtt_commands import (
    MAX_COMMAND_BYTES,
    CommandRegistry,
    CommandRejected,
    CommandReply,
    OperatorCommand,
    parse_command,
    reply_payload,
)
from gcs.mqtt_messages import (
    EventKind,
    Topics,
    event_payload,
    json_bytes,
    status_payload,
    telemetry_payload,
)
from gcs.operator_commands import default_registry
from gcs.task_shutdown import cancel_and_wait
from gcs.vehicle_state import Telemetry

__all__ = ["ENV_PASSWORD", "ENV_USERNAME", "CommandHandler", "MqttBridge", "MqttConfig",
           "MqttStats", "MqttUrl", "parse_mqtt_url"]

log = logging.getLogger("gcs.mqtt")

ENV_USERNAME = "GCS_MQTT_USERNAME"
ENV_PASSWORD = "GCS_MQTT_PASSWORD"

CommandHandler = Callable[[OperatorCommand], Awaitable[Mapping[str, Any] | None]]
"""Runs one validated command; returns the reply's ``result`` object, or raises
`CommandRejected` (refused with its reason) or any other exception (refused as an error)."""


@dataclass(frozen=True)
class MqttUrl:
    """A broker address: ``mqtt://HOST[:PORT]`` (1883) or ``mqtts://HOST[:PORT]`` (8883)."""

    tls: bool
    host: str
    port: int

    def __str__(self) -> str:
        return f"{'mqtts' if self.tls else 'mqtt'}://{self.host}:{self.port}"


def parse_mqtt_url(text: str) -> MqttUrl:
    """`MqttUrl` from ``mqtt://HOST:PORT`` or ``mqtts://HOST:PORT``; ValueError naming the
    problem otherwise (credentials in the URL are refused: use the config or environment)."""
    if not isinstance(text, str) or not text.strip():
        raise ValueError("MQTT URL is empty (expected e.g. mqtt://127.0.0.1:1883)")
    parts = urlsplit(text.strip())
    if parts.scheme not in ("mqtt", "mqtts"):
        raise ValueError(f"MQTT URL must start with mqtt:// or mqtts://, got scheme "
                         f"{parts.scheme!r}")
    if "@" in parts.netloc:
        raise ValueError(f"MQTT URL must not contain credentials; set them in the config "
                         f"file or in {ENV_USERNAME} / {ENV_PASSWORD}")
    if parts.path not in ("", "/") or parts.query or parts.fragment:
        raise ValueError("MQTT URL must be scheme://HOST:PORT with no path or query")
    try:
        port = parts.port
    except ValueError:
        raise ValueError("MQTT URL port must be an integer 1..65535") from None
    host = parts.hostname or ""
    if not host:
        raise ValueError("MQTT URL needs a host")
    tls = parts.scheme == "mqtts"
    if port is None:
        port = 8883 if tls else 1883
    if not 1 <= port <= 65535:
        raise ValueError(f"MQTT URL port must be 1..65535, got {port}")
    return MqttUrl(tls, host, port)


@dataclass(frozen=True)
class MqttConfig:
    """Everything the bridge needs; validated on construction.

    url: broker, `parse_mqtt_url`.
    username / password: broker credentials (None: from the environment, see
        `with_environment`); the password is kept out of the repr.
    tls_ca_file / tls_cert_file / tls_key_file: CA bundle and client certificate (mqtts).
    tls_insecure: skip the host name check (a broker with a self-signed certificate).
    prefix / gcs_id: the topic layout (`gcs.mqtt_messages.Topics`).
    telemetry_rate_hz: telemetry messages per vehicle per second.
    queue_size: outgoing messages held at most.
    publish_timeout_s: a publish not done by then is abandoned (a slow broker).
    command_timeout_s: a command's handler not done by then is refused as timed out.
    """

    url: str
    username: str | None = None
    password: str | None = field(default=None, repr=False)
    tls_ca_file: str | None = None
    tls_cert_file: str | None = None
    tls_key_file: str | None = None
    tls_insecure: bool = False
    prefix: str = "uavgcs"
    gcs_id: str = "gcs"
    client_id: str | None = None
    telemetry_rate_hz: float = 5.0
    queue_size: int = 1000
    keepalive_s: int = 10
    connect_timeout_s: float = 5.0
    publish_timeout_s: float = 2.0
    command_timeout_s: float = 60.0
    max_command_bytes: int = MAX_COMMAND_BYTES
    max_concurrent_commands: int = 4
    max_incoming_messages: int = 256
    backoff_initial_s: float = 0.5
    backoff_max_s: float = 15.0
    backoff_jitter: float = 0.25
    seed: int | None = None

    def __post_init__(self) -> None:
        parsed = parse_mqtt_url(self.url)
        Topics(self.prefix, self.gcs_id)
        for name in ("telemetry_rate_hz", "connect_timeout_s", "publish_timeout_s",
                     "command_timeout_s", "backoff_initial_s", "backoff_max_s"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"MqttConfig.{name} must be a positive number, got {value!r}")
        for name in ("queue_size", "keepalive_s", "max_command_bytes",
                     "max_concurrent_commands", "max_incoming_messages"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise ValueError(f"MqttConfig.{name} must be an integer >= 1, got {value!r}")
        if self.backoff_max_s < self.backoff_initial_s:
            raise ValueError("MqttConfig.backoff_max_s must be >= backoff_initial_s")
        if not 0.0 <= self.backoff_jitter < 1.0:
            raise ValueError(f"MqttConfig.backoff_jitter must be in [0, 1), "
                             f"got {self.backoff_jitter}")
        if self.password is not None and self.username is None:
            raise ValueError("MqttConfig.password given without a username")
        if (self.tls_key_file is None) != (self.tls_cert_file is None) and \
                self.tls_key_file is not None:
            raise ValueError("MqttConfig.tls_key_file needs tls_cert_file")
        if not parsed.tls and (self.tls_ca_file or self.tls_cert_file or self.tls_insecure):
            raise ValueError("TLS options need an mqtts:// URL")

    @property
    def broker(self) -> MqttUrl:
        return parse_mqtt_url(self.url)

    @property
    def topics(self) -> Topics:
        return Topics(self.prefix, self.gcs_id)

    def with_environment(self, environ: Mapping[str, str] | None = None) -> MqttConfig:
        """This config with credentials taken from ``GCS_MQTT_USERNAME`` /
        ``GCS_MQTT_PASSWORD`` where the config has none."""
        env = os.environ if environ is None else environ
        username = self.username if self.username is not None else env.get(ENV_USERNAME)
        password = self.password if self.password is not None else env.get(ENV_PASSWORD)
        if username == "":
            username = None
        if password == "" or username is None:
            password = None
        return _replace(self, username=username, password=password)

    def tls_context(self) -> ssl.SSLContext | None:
        """The client TLS context for mqtts (None for plain mqtt)."""
        if not self.broker.tls:
            return None
        context = ssl.create_default_context(cafile=self.tls_ca_file)
        if self.tls_cert_file is not None:
            context.load_cert_chain(self.tls_cert_file, self.tls_key_file)
        if self.tls_insecure:
            context.check_hostname = False
        return context


def _replace(config: MqttConfig, **changes: Any) -> MqttConfig:
    return dataclasses.replace(config, **changes)


@dataclass
class MqttStats:
    """Counters of the bridge; nothing here ever holds a credential."""

    connects: int = 0
    connect_failures: int = 0
    disconnects: int = 0
    published: int = 0
    publish_failed: int = 0
    dropped_offline: int = 0
    dropped_queue_full: int = 0
    commands_received: int = 0
    commands_accepted: int = 0
    commands_refused: int = 0
    task_errors: int = 0
    last_error: str = ""


@dataclass(frozen=True)
class _Outgoing:
    topic: str
    payload: bytes
    qos: int
    retain: bool
    volatile: bool


class MqttBridge:
    """Publishes the daemon's state and serves operator commands; see the module docstring.

    handlers: command name -> `CommandHandler`; a registered command without a handler is
        refused as not available here.
    vehicles: the system ids the daemon knows now (commands for others are refused).
    telemetry_source: the current `Telemetry` of every vehicle (sampled at the telemetry rate).
    """

    def __init__(self, config: MqttConfig, *,
                 handlers: Mapping[str, CommandHandler] | None = None,
                 registry: CommandRegistry | None = None,
                 vehicles: Callable[[], Iterable[int]] = tuple,
                 telemetry_source: Callable[[], Iterable[Telemetry]] | None = None,
                 wall_clock: Callable[[], float] = time.time) -> None:
        self.config = config
        self.topics = config.topics
        self.stats = MqttStats()
        self.registry = registry if registry is not None else default_registry()
        self._handlers: dict[str, CommandHandler] = dict(handlers or {})
        self._vehicles = vehicles
        self._telemetry_source = telemetry_source
        self._wall = wall_clock
        self._rng = random.Random(config.seed)
        self._queue: deque[_Outgoing] = deque()
        self._wakeup = asyncio.Event()
        self._connected = False
        self._client: aiomqtt.Client | None = None
        self._tasks: set[asyncio.Task[None]] = set()
        self._commands: set[asyncio.Task[None]] = set()
        self._last_telemetry: dict[int, Telemetry] = {}
        self._connected_event = asyncio.Event()
        self._health: dict[str, Any] | None = None
        self._closing = False

    # ----------------------------------------------------------------- lifecycle
    async def __aenter__(self) -> MqttBridge:
        self._spawn("mqtt:supervisor", self._supervise())
        if self._telemetry_source is not None:
            self._spawn("mqtt:telemetry", self._sample_telemetry())
        return self

    async def __aexit__(self, exc_type: type[BaseException] | None,
                        exc: BaseException | None, tb: TracebackType | None) -> None:
        # No session may start after the shutdown's status: its retained "online" would
        # outlive the daemon (a clean disconnect sends no will).
        self._closing = True
        client = self._client
        if client is not None and self._connected:
            with contextlib.suppress(Exception, asyncio.TimeoutError):
                await client.publish(self.topics.status, self._status(False, "shutdown"),
                                     qos=1, retain=True, timeout=1.0)
        await cancel_and_wait(list(self._tasks) + list(self._commands))
        self._tasks.clear()
        self._commands.clear()
        self._connected = False

    def add_handler(self, name: str, handler: CommandHandler) -> None:
        """Serve command `name` (which must be in the registry) with `handler`."""
        if name not in self.registry:
            raise ValueError(f"command {name!r} is not in the registry")
        self._handlers[name] = handler

    @property
    def connected(self) -> bool:
        return self._connected

    async def wait_connected(self, timeout_s: float) -> None:
        """Until a session is up; TimeoutError after `timeout_s`."""
        await asyncio.wait_for(self._connected_event.wait(), timeout_s)

    def queued(self) -> int:
        """Outgoing messages waiting now."""
        return len(self._queue)

    # ------------------------------------------------------------------- publish
    def publish_telemetry(self, telemetry: Telemetry) -> None:
        self._put(self.topics.telemetry(telemetry.system_id),
                  json_bytes(telemetry_payload(telemetry, self._wall())), 0, False, True)

    def publish_detections(self, system_id: int, detections: Mapping[str, Any]) -> None:
        """One frame's detections (``frame_time_boot_ms``, ``detections`` list ...)."""
        body = {"system_id": system_id, "time_unix_s": round(self._wall(), 3), **detections}
        self._put(self.topics.detections(system_id), json_bytes(body), 0, False, True)

    def publish_estimates(self, system_id: int, estimates: Mapping[str, Any]) -> None:
        body = {"system_id": system_id, "time_unix_s": round(self._wall(), 3), **estimates}
        self._put(self.topics.estimates(system_id), json_bytes(body), 0, False, True)

    def publish_behaviour(self, system_id: int, name: str | None,
                          state: Mapping[str, Any] | None = None) -> None:
        """The active behaviour (None: none), retained so a new operator sees it at once."""
        body = {"system_id": system_id, "time_unix_s": round(self._wall(), 3),
                "behaviour": name, "active": name is not None, "state": dict(state or {})}
        self._put(self.topics.behaviour(system_id), json_bytes(body), 1, True, False)

    def publish_setpoint(self, system_id: int, roll_rad: float, pitch_rad: float,
                         airspeed_mps: float | None = None, **fields: Any) -> None:
        body = {"system_id": system_id, "time_unix_s": round(self._wall(), 3),
                "roll_rad": roll_rad, "pitch_rad": pitch_rad, "airspeed_mps": airspeed_mps,
                **fields}
        self._put(self.topics.setpoint(system_id), json_bytes(body), 0, False, True)

    def publish_event(self, kind: EventKind | str, system_id: int | None, detail: str = "",
                      /, **fields: Any) -> None:
        """An event of a vehicle (or of the daemon itself when `system_id` is None)."""
        body = event_payload(kind, system_id, self._wall(), detail, **fields)
        topic = self.topics.gcs_events if system_id is None else self.topics.events(system_id)
        self._put(topic, json_bytes(body), 1, False, False)

    def publish_health(self, health: Mapping[str, Any]) -> None:
        """The daemon's link health (refusal counters, safety floor) into the retained status;
        kept, so the status of every later connect carries it too."""
        self._health = dict(health)
        self._put(self.topics.status, self._status(True, ""), 1, True, False)

    def _put(self, topic: str, payload: bytes, qos: int, retain: bool, volatile: bool) -> None:
        if volatile and not self._connected:
            self.stats.dropped_offline += 1
            return
        if len(self._queue) >= self.config.queue_size:
            self._queue.popleft()
            self.stats.dropped_queue_full += 1
        self._queue.append(_Outgoing(topic, payload, qos, retain, volatile))
        self._wakeup.set()

    def _drop_volatile(self) -> None:
        """Forget queued telemetry-like messages: stale by the time a new session is up."""
        kept = [item for item in self._queue if not item.volatile]
        self.stats.dropped_offline += len(self._queue) - len(kept)
        self._queue = deque(kept)

    def _status(self, online: bool, reason: str) -> bytes:
        return json_bytes(status_payload(online, self.config.gcs_id,
                                         self._wall() if online or reason else None, reason,
                                         self._health))

    # ----------------------------------------------------------------- supervision
    def _spawn(self, name: str, coro: Awaitable[None]) -> asyncio.Task[None]:
        task: asyncio.Task[None] = asyncio.ensure_future(coro)
        task.set_name(name)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)
        return task

    async def _supervise(self) -> None:
        attempt = 0
        config = self.config
        while not self._closing:
            started = False

            def on_up() -> None:
                nonlocal started, attempt
                started = True
                attempt = 0

            try:
                await self._session(on_up)
            except asyncio.CancelledError:
                raise
            except Exception as exc:
                self.stats.last_error = _describe(exc)
                if started:
                    self.stats.disconnects += 1
                    log.warning("MQTT session with %s ended: %s", config.broker,
                                self.stats.last_error)
                else:
                    self.stats.connect_failures += 1
                    log.info("MQTT connect to %s failed: %s", config.broker,
                             self.stats.last_error)
            finally:
                self._connected = False
                self._connected_event.clear()
                self._client = None
                self._drop_volatile()
            delay = backoff_delay_s(attempt, config.backoff_initial_s, config.backoff_max_s,
                                    config.backoff_jitter, self._rng)
            attempt += 1
            await asyncio.sleep(delay)

    async def _session(self, on_up: Callable[[], None]) -> None:
        """One connection: `on_up` once it is up; returns or raises when it ends."""
        config = self.config
        topics = self.topics
        client = aiomqtt.Client(
            config.broker.host, config.broker.port,
            username=config.username, password=config.password,
            identifier=config.client_id or f"{config.prefix.replace('/', '-')}-{config.gcs_id}",
            will=aiomqtt.Will(topics.status, self._status(False, "connection lost"), qos=1,
                              retain=True),
            clean_session=True, keepalive=config.keepalive_s,
            timeout=config.connect_timeout_s,
            tls_context=config.tls_context(),
            tls_insecure=config.tls_insecure if config.broker.tls else None,
            max_queued_incoming_messages=config.max_incoming_messages,
            max_queued_outgoing_messages=config.queue_size,
        )
        async with client:
            if self._closing:  # up after a lost cancel: not to be announced online
                return
            self._client = client
            await client.publish(topics.status, self._status(True, ""), qos=1, retain=True,
                                 timeout=config.publish_timeout_s)
            await client.subscribe(topics.command_filter, qos=1,
                                   timeout=config.publish_timeout_s)
            self.stats.connects += 1
            self._connected = True
            self._connected_event.set()
            log.info("MQTT connected to %s", config.broker)
            on_up()
            async with asyncio.TaskGroup() as group:
                group.create_task(self._publisher(client), name="mqtt:publisher")
                group.create_task(self._listen(client), name="mqtt:commands")

    async def _publisher(self, client: aiomqtt.Client) -> None:
        while True:
            if not self._queue:
                self._wakeup.clear()
                await self._wakeup.wait()
                continue
            item = self._queue.popleft()
            try:
                await client.publish(item.topic, item.payload, qos=item.qos,
                                     retain=item.retain, timeout=self.config.publish_timeout_s)
            except aiomqtt.MqttError as exc:
                self.stats.publish_failed += 1
                self.stats.last_error = _describe(exc)
                # aiomqtt has no public "connection gone" flag; its future is the truth.
                if client._disconnected.done():
                    if not item.volatile:
                        self._queue.appendleft(item)  # for the next session
                    raise
                # Still connected but refused or slow (a timed-out publish may yet go out,
                # so it is not retried): pause so a refusing client never spins.
                await asyncio.sleep(0.05)
                continue
            self.stats.published += 1

    async def _listen(self, client: aiomqtt.Client) -> None:
        async for message in client.messages:
            try:
                self._on_command_message(str(message.topic), message.payload)
            except Exception as exc:  # one bad message never ends the session
                self.stats.task_errors += 1
                self.stats.last_error = _describe(exc)
                log.exception("MQTT command intake failed")

    async def _sample_telemetry(self) -> None:
        period_s = 1.0 / self.config.telemetry_rate_hz
        source = self._telemetry_source
        while source is not None:
            await asyncio.sleep(period_s)
            try:
                samples = list(source())
            except Exception as exc:
                self._count_telemetry_error(exc)
                continue
            # One vehicle whose snapshot cannot be published must not silence the others.
            for telemetry in samples:
                try:
                    if self._last_telemetry.get(telemetry.system_id) is telemetry:
                        continue
                    self._last_telemetry[telemetry.system_id] = telemetry
                    self.publish_telemetry(telemetry)
                except Exception as exc:
                    self._count_telemetry_error(exc)

    def _count_telemetry_error(self, exc: Exception) -> None:
        self.stats.task_errors += 1
        self.stats.last_error = _describe(exc)
        log.exception("MQTT telemetry sampling failed")

    # -------------------------------------------------------------------- commands
    def _on_command_message(self, topic: str, payload: Any) -> None:
        if not topic.endswith("/command"):
            return
        self.stats.commands_received += 1
        reply_topic = topic[: -len("command")] + "reply"
        raw = payload if isinstance(payload, bytes | bytearray) else \
            str(payload if payload is not None else "").encode()
        system_id = self.topics.command_system_id(topic)
        if system_id is None:
            self._reply(reply_topic, CommandReply(
                None, None, None, False,
                f"topic {topic[:128]!r} does not name a vehicle system id 1..255"))
            return
        try:
            command = parse_command(bytes(raw), system_id, self.registry,
                                    self.config.max_command_bytes)
        except CommandRejected as exc:
            self._reply(reply_topic, CommandReply(system_id, exc.request_id, exc.command,
                                                  False, exc.reason))
            return
        known = sorted(set(self._vehicles()))
        if system_id not in known:
            self._reply(reply_topic, CommandReply(
                system_id, command.request_id, command.name, False,
                f"unknown vehicle {system_id}; known: {known if known else 'none'}"))
            return
        handler = self._handlers.get(command.name)
        if handler is None:
            self._reply(reply_topic, CommandReply(
                system_id, command.request_id, command.name, False,
                f"command {command.name!r} is not available on this daemon"))
            return
        if len(self._commands) >= self.config.max_concurrent_commands:
            self._reply(reply_topic, CommandReply(
                system_id, command.request_id, command.name, False,
                f"busy: {len(self._commands)} commands in progress, try again"))
            return
        task = asyncio.ensure_future(self._run_command(handler, command, reply_topic))
        task.set_name(f"mqtt:command:{command.name}")
        self._commands.add(task)
        task.add_done_callback(self._commands.discard)

    async def _run_command(self, handler: CommandHandler, command: OperatorCommand,
                           reply_topic: str) -> None:
        try:
            result = await asyncio.wait_for(handler(command), self.config.command_timeout_s)
        except CommandRejected as exc:
            reply = CommandReply(command.system_id, command.request_id, command.name, False,
                                 exc.reason)
        except TimeoutError:
            reply = CommandReply(command.system_id, command.request_id, command.name, False,
                                 f"timed out after {self.config.command_timeout_s:g} s")
        except asyncio.CancelledError:
            raise
        except Exception as exc:
            self.stats.task_errors += 1
            reply = CommandReply(command.system_id, command.request_id, command.name, False,
                                 f"failed: {_describe(exc)}")
        else:
            reply = CommandReply(command.system_id, command.request_id, command.name, True,
                                 result=dict(result or {}))
        self._reply(reply_topic, reply)

    def _reply(self, topic: str, reply: CommandReply) -> None:
        if reply.accepted:
            self.stats.commands_accepted += 1
        else:
            self.stats.commands_refused += 1
            log.info("MQTT command refused: %s", reply.reason)
        self._put(topic, reply_payload(reply, self._wall()), 1, False, False)


def _describe(exc: BaseException) -> str:
    if isinstance(exc, BaseExceptionGroup):
        return "; ".join(_describe(e) for e in exc.exceptions)
    return f"{type(exc).__name__}: {exc}"
