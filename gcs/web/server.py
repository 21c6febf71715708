"""The web view's server: aiohttp on the daemon's own asyncio loop (docs/web.md).

    GET /                                  the operator page (static/index.html)
    GET /static/{file}                     its script and style sheet
    GET /api/vehicles                      JSON list, one object per vehicle (gcs.web.snapshot)
    GET /video/{system_id}/{camera}.mjpg   multipart/x-mixed-replace MJPEG with the overlays
    WS  /ws                                state at `PUSH_HZ`, events, command replies; takes
                                           operator commands

Nothing here is on the flight path. The daemon calls `WebServer.on_sent` with what it sent
(a dictionary store); everything else reads the daemon's objects from tasks of its own:

* ``web:sampler`` builds the state every 1 / `PUSH_HZ` s, finds the events (mode changes,
  behaviour switches, avoidance events, link, frame and pipeline warnings) and offers both to every
  WebSocket client's queue without waiting: each queue is bounded (`CLIENT_QUEUE`), the oldest
  message is dropped when it is full (counted), and a client's own sender task does the
  awaiting, so a stalled browser only loses its own messages;
* a camera's frames are drawn and JPEG-encoded in a worker thread at most `MJPEG_FPS` times a
  second while someone watches, and each viewer is sent the newest one when it is ready for it
  (slow viewers skip frames: gcs.web.mjpeg);
* without a `WebScene` the mission's waypoints are downloaded once per vehicle over its link
  (which serialises mission transfers, so a behaviour's own planning is not disturbed).

Operator commands arrive on the WebSocket as
``{"type": "command", "token": T, "system_id": N, "command": {"id", "command", "args"}}``;
the inner object is validated by `gcs.mqtt_commands.parse_command` and run by
`gcs.command_actions.CommandActions`, exactly as an MQTT command. A message that is not such an
object, or carries the wrong token, gets an ``error`` (or a refused ``reply``) and changes
nothing; a WebSocket opened by a page of another origin is refused (403); each kind of
refusal is counted and logged once.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import time
from collections import deque
from collections.abc import Awaitable, Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any

from aiohttp import WSMsgType, web

from gcs.command_actions import CommandActions
from gcs.mqtt_commands import CommandRejected, OperatorCommand, parse_command
from gcs.operator_commands import default_registry
from gcs.task_shutdown import cancel_and_wait
from gcs.web.address import WebConfig
from gcs.web.mjpeg import MjpegStreams
from gcs.web.snapshot import LocalFrame, WebScene, vehicle_state

if TYPE_CHECKING:
    from gcs.daemon_control import DaemonControl
    from gcs.vehicle_session import VehicleSession

log = logging.getLogger("gcs.web")

STATIC_DIR = Path(__file__).resolve().parent / "static"
PUSH_HZ = 10.0
"""WebSocket state pushes per second (the issue asks for 5 Hz or more)."""
CLIENT_QUEUE = 64
"""Messages waiting for one WebSocket client at most; the oldest goes first when full."""
MAX_WS_MESSAGE_BYTES = 64 * 1024
COMMAND_TIMEOUT_S = 30.0
EVENT_LOG = 500
TRACE_S = 30.0
TRACK_STEP_S = 0.5
TRACK_POINTS = 4000
_COMMAND_KEYS = frozenset({"type", "token", "system_id", "command"})


@dataclass
class WebStats:
    """What the server did, counted (the refusals are also logged once per kind)."""

    http_requests: int = 0
    ws_clients: int = 0
    ws_connections: int = 0
    ws_messages_sent: int = 0
    ws_messages_dropped: int = 0
    ws_malformed: int = 0
    ws_foreign_origin: int = 0
    commands_accepted: int = 0
    commands_refused: int = 0
    token_refused: int = 0
    mjpeg_clients: int = 0
    mjpeg_frames_encoded: int = 0
    mjpeg_errors: int = 0
    sampler_errors: int = 0
    last_error: str = ""


class _Client:
    """One WebSocket: its bounded outgoing queue, drained by its own sender task."""

    def __init__(self, ws: web.WebSocketResponse, stats: WebStats) -> None:
        self.ws = ws
        self.queue: asyncio.Queue[str] = asyncio.Queue(maxsize=CLIENT_QUEUE)
        self._stats = stats

    def offer(self, text: str) -> None:
        """Queue `text` without waiting; drop the oldest message when the queue is full."""
        if self.queue.full():
            with contextlib.suppress(asyncio.QueueEmpty):
                self.queue.get_nowait()
            self._stats.ws_messages_dropped += 1
        self.queue.put_nowait(text)

    async def send_loop(self) -> None:
        while True:
            text = await self.queue.get()
            await self.ws.send_str(text)
            self._stats.ws_messages_sent += 1


@dataclass
class _Seen:
    """What the sampler has already reported of one vehicle."""

    mode_events: int = 0
    behaviour: tuple[str, bool, str] | None = None
    avoidance_events: int = 0
    alive: bool | None = None
    frames_dropped: int = 0
    dropped_reported_s: float = -math.inf
    track_t: float = -math.inf
    track: deque[tuple[float, float]] = field(
        default_factory=lambda: deque(maxlen=TRACK_POINTS))
    trace: deque[dict[str, Any]] = field(default_factory=deque)


def _json(data: Any) -> str:
    return json.dumps(data, separators=(",", ":"), allow_nan=False, default=str)


class WebServer:
    """The live web view of one `Daemon` (module docstring); an async context manager."""

    def __init__(self, daemon: DaemonControl, config: WebConfig, scene: WebScene | None = None,
                 monotonic: Callable[[], float] = time.monotonic) -> None:
        self.daemon = daemon
        self.config = config
        self.scene = scene
        self.stats = WebStats()
        self._now = monotonic
        self._frame = LocalFrame(scene)
        self._clients: set[_Client] = set()
        self._last_setpoint: dict[int, Any] = {}
        self._seen: dict[int, _Seen] = {}
        self._events: deque[dict[str, Any]] = deque(maxlen=EVENT_LOG)
        self._waypoints: dict[int, list[dict[str, float]]] = {}
        self._latest: dict[int, dict[str, Any]] = {}
        self._daemon_seen: dict[str, int] = {}
        self._tasks: list[asyncio.Task[None]] = []
        self._command_tasks: set[asyncio.Task[None]] = set()
        self._logged: set[str] = set()
        self._mjpeg = MjpegStreams(daemon, lambda: self._latest, self.stats, self._log_once)
        self._registry = default_registry()
        self._handlers = CommandActions(daemon, self._announce).handlers()
        self._runner: web.AppRunner | None = None
        self.url = ""
        self.port = 0

    # ------------------------------------------------------------------ lifecycle
    def make_app(self) -> web.Application:
        app = web.Application(middlewares=[self._count])
        app.router.add_get("/", self._index)
        app.router.add_get("/api/vehicles", self._vehicles)
        app.router.add_get(r"/video/{system_id:\d+}/{camera:\d+}.mjpg", self._video)
        app.router.add_get("/ws", self._ws)
        app.router.add_static("/static", STATIC_DIR, show_index=False)
        return app

    async def __aenter__(self) -> WebServer:
        self._runner = web.AppRunner(self.make_app(), access_log=None, shutdown_timeout=1.0)
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.config.host, self.config.port)
        try:
            await site.start()
        except OSError:
            await self._runner.cleanup()
            raise
        address = self._runner.addresses[0]
        self.port = int(address[1])
        host = f"[{self.config.host}]" if ":" in self.config.host else self.config.host
        self.url = f"http://{host}:{self.port}/"
        self._tasks.append(asyncio.create_task(self._sampler(), name="web:sampler"))
        if self.scene is None:
            self._tasks.append(asyncio.create_task(self._missions(), name="web:missions"))
        log.info("web_started", extra={"fields": {
            "url": self.url, "commands": "enabled" if self.config.token else "view-only"}})
        return self

    async def __aexit__(self, exc_type: type[BaseException] | None,
                        exc: BaseException | None, tb: TracebackType | None) -> None:
        await cancel_and_wait(self._tasks + list(self._command_tasks) + self._mjpeg.tasks())
        for client in list(self._clients):
            with contextlib.suppress(Exception):
                await client.ws.close()
        if self._runner is not None:
            await self._runner.cleanup()

    # ------------------------------------------------------------------ the daemon's hook
    def on_sent(self, system_id: int, messages: list[Any]) -> None:
        """The daemon sent `messages` to `system_id`: keep the newest attitude setpoint."""
        for msg in messages:
            if msg.get_type() == "SET_ATTITUDE_TARGET":
                self._last_setpoint[system_id] = msg

    # ------------------------------------------------------------------ state
    def _cameras_of(self, session: VehicleSession) -> list[int]:
        return sorted(getattr(session.pipeline, "last_frames", {}))

    def vehicle_states(self) -> list[dict[str, Any]]:
        """`gcs.web.snapshot.vehicle_state` of every vehicle served, in system id order."""
        now = self._now()
        out = []
        for sid in sorted(self.daemon.sessions):
            session = self.daemon.sessions[sid]
            state = vehicle_state(self.daemon, session, self._frame, now,
                                  self._last_setpoint.get(sid), self._cameras_of(session))
            state["waypoints"] = self._waypoints.get(sid, [])
            out.append(state)
        return out

    def scene_json(self) -> dict[str, Any]:
        origin = self._frame.origin_deg()
        base: dict[str, Any] = (self.scene.as_json() if self.scene is not None else
                                {"waypoints": [], "obstacles": []})
        base["origin_lat_deg"], base["origin_lon_deg"] = origin if origin else (None, None)
        base["true_obstacles_known"] = self.scene is not None
        return base

    def _event(self, kind: str, system_id: int | None, detail: str, level: str = "info",
               **fields: Any) -> None:
        session = None if system_id is None else self.daemon.sessions.get(system_id)
        vt = None if session is None else session.pipeline.vehicle_time_s
        event = {"kind": kind, "system_id": system_id, "level": level, "detail": detail,
                 "vehicle_time_s": None if vt is None else round(vt, 3),
                 "time_unix_s": round(time.time(), 3), **fields}
        self._events.append(event)
        self._broadcast(_json({"type": "event", "event": event}))

    def _announce(self, kind: Any, system_id: int, detail: str, **fields: Any) -> None:
        """`gcs.command_actions.Announce`: what a command did goes into the event log."""
        self._event(str(kind), system_id, detail, **fields)

    def _broadcast(self, text: str) -> None:
        for client in list(self._clients):
            client.offer(text)

    async def _sampler(self) -> None:
        period = 1.0 / PUSH_HZ
        while True:
            await asyncio.sleep(period)
            try:
                self._sample()
            except Exception as exc:  # the view must never take the daemon down
                self.stats.sampler_errors += 1
                self.stats.last_error = f"{type(exc).__name__}: {exc}"
                self._log_once("sampler_error", error=self.stats.last_error)

    def _sample(self) -> None:
        states = self.vehicle_states()
        self._latest = {state["system_id"]: state for state in states}
        for state in states:
            session = self.daemon.sessions.get(state["system_id"])
            if session is None:
                continue
            try:
                self._find_events(session, state,
                                  self._seen.setdefault(session.system_id, _Seen()))
            except Exception as exc:  # a behaviour's odd report must not stop the pushes
                self.stats.sampler_errors += 1
                self.stats.last_error = f"{type(exc).__name__}: {exc}"
                self._log_once("event_error", error=self.stats.last_error)
        counters = self.daemon.counters
        for name, count, detail in (
                ("pipeline_error", counters.pipeline_errors, counters.last_error),
                ("inbox_dropped", counters.inbox_dropped,
                 "messages dropped: the pipeline fell behind the links")):
            seen = self._daemon_seen.get(name, 0)
            if count > seen:
                self._event(name, None, f"{count - seen} more: {detail}", "warning",
                            total=count)
                self._daemon_seen[name] = count
        if self._clients:
            self._broadcast(_json({"type": "state", "time_unix_s": round(time.time(), 3),
                                   "vehicles": states}))

    def _find_events(self, session: VehicleSession, state: dict[str, Any], seen: _Seen) -> None:
        sid = session.system_id
        pipeline = session.pipeline
        events = pipeline.modes.events
        for e in events[seen.mode_events:]:
            level = "warning" if e.kind in ("override", "refused") else "info"
            self._event("mode_" + e.kind, sid, f"{e.mode}: {e.detail}" if e.detail else e.mode,
                        level, mode=e.mode)
        seen.mode_events = len(events)
        behaviour = (session.behaviour.name, bool(pipeline.operator_hold),
                     state["command_state"])
        if seen.behaviour is not None and behaviour[:2] != seen.behaviour[:2]:
            self._event("behaviour_switch", sid,
                        f"{seen.behaviour[0]} -> {behaviour[0]}"
                        + (" (operator hold)" if behaviour[1] else ""),
                        behaviour=behaviour[0], operator_hold=behaviour[1])
        seen.behaviour = behaviour
        avoid = getattr(session.behaviour, "events", None)
        if isinstance(avoid, list):
            if len(avoid) < seen.avoidance_events:
                seen.avoidance_events = 0  # a new behaviour instance
            for a in avoid[seen.avoidance_events:]:
                if not isinstance(a, dict):
                    continue
                fields = {f"avoidance_{k}": v for k, v in a.items()
                          if isinstance(v, int | float | str)}
                detail = a.get("detail") or (f"{a.get('start_reason', '')} -> "
                                             f"{a.get('end_reason', '')}")
                self._event("avoidance", sid, str(detail), "info", **fields)
            seen.avoidance_events = len(avoid)
        alive = state["link"].get("alive")
        if alive is not None and seen.alive is not None and alive != seen.alive:
            self._event("link_back" if alive else "link_lost", sid,
                        "the vehicle is heard again" if alive else "the vehicle went silent",
                        "info" if alive else "warning")
        seen.alive = alive
        dropped = int(state["frames_dropped"])
        now = self._now()
        if dropped > seen.frames_dropped and now - seen.dropped_reported_s >= 5.0:
            self._event("frames_dropped", sid, f"{dropped - seen.frames_dropped} more frames "
                        f"dropped", "warning", frames_dropped_total=dropped)
            seen.frames_dropped = dropped
            seen.dropped_reported_s = now
        t = state["vehicle_time_s"]
        if t is not None:
            sp = state["last_setpoint"] or {}
            seen.trace.append({"t": t, "roll_rad": state["roll_rad"],
                               "pitch_rad": state["pitch_rad"],
                               "sp_roll_rad": sp.get("roll_rad") if state["in_command"] else None,
                               "sp_pitch_rad": sp.get("pitch_rad") if state["in_command"]
                               else None})
            while seen.trace and seen.trace[0]["t"] < t - TRACE_S:
                seen.trace.popleft()
            if state["north_m"] is not None and t - seen.track_t >= TRACK_STEP_S:
                seen.track.append((state["north_m"], state["east_m"]))
                seen.track_t = t

    def hello(self) -> dict[str, Any]:
        """The first message of a WebSocket: everything the page needs to draw at once."""
        return {"type": "hello", "commands_enabled": self.config.token is not None,
                "behaviours": self._behaviour_names(), "push_hz": PUSH_HZ,
                "trace_s": TRACE_S, "scene": self.scene_json(),
                "vehicles": self.vehicle_states(), "events": list(self._events),
                "history": {str(sid): list(s.trace) for sid, s in self._seen.items()},
                "tracks": {str(sid): [list(p) for p in s.track]
                           for sid, s in self._seen.items()}}

    @staticmethod
    def _behaviour_names() -> list[str]:
        from gcs.behaviours import behaviour_names

        return [n for n in behaviour_names() if n != "none"]

    async def _missions(self) -> None:
        """Download each vehicle's mission once (the map's waypoints without a scene)."""
        while True:
            await asyncio.sleep(1.0)
            for sid in list(self.daemon.sessions):
                if sid in self._waypoints:
                    continue
                vehicle = self.daemon.vehicle_link(sid)
                if vehicle is None or not vehicle.alive:
                    continue
                if self._frame.origin is None:
                    # The frame's origin is the first fix, never a waypoint: converted first,
                    # the first waypoint became the origin whenever the mission came down
                    # before any state was asked for (the map shifted by a whole leg).
                    pos = self.daemon.sessions[sid].pipeline.telemetry.snapshot().position
                    if pos is None:
                        continue
                    self._frame.anchor(pos.latitude_deg, pos.longitude_deg)
                try:
                    items = await vehicle.download_mission()
                except Exception as exc:  # LinkError, or a vehicle without missions
                    self._log_once("mission_download_failed", error=str(exc))
                    continue
                points = []
                for item in items[1:]:
                    if item.x == 0 and item.y == 0:
                        continue
                    north, east = self._frame.north_east(item.x / 1e7, item.y / 1e7)
                    points.append({"north_m": round(north, 2), "east_m": round(east, 2),
                                   "alt_m": round(item.z, 2)})
                self._waypoints[sid] = points

    # ------------------------------------------------------------------ HTTP
    @web.middleware
    async def _count(self, request: web.Request,
                     handler: Callable[[web.Request], Awaitable[web.StreamResponse]]
                     ) -> web.StreamResponse:
        self.stats.http_requests += 1
        return await handler(request)

    async def _index(self, request: web.Request) -> web.StreamResponse:
        return web.FileResponse(STATIC_DIR / "index.html",
                                headers={"Cache-Control": "no-store"})

    async def _vehicles(self, request: web.Request) -> web.Response:
        return web.Response(text=_json(self.vehicle_states()),
                            content_type="application/json")

    async def _video(self, request: web.Request) -> web.StreamResponse:
        return await self._mjpeg.stream(request, int(request.match_info["system_id"]),
                                        int(request.match_info["camera"]))

    # ------------------------------------------------------------------ WebSocket
    async def _ws(self, request: web.Request) -> web.WebSocketResponse:
        origin = request.headers.get("Origin")
        if origin is not None and not _same_origin(origin, request.host):
            # A page of another site open in the operator's browser: it may not even watch.
            self.stats.ws_foreign_origin += 1
            self._log_once("web_refused_origin", origin=origin[:100])
            raise web.HTTPForbidden(text=f"WebSocket from origin {origin[:100]!r} refused: "
                                         f"only the page served here may connect\n")
        ws = web.WebSocketResponse(max_msg_size=MAX_WS_MESSAGE_BYTES, heartbeat=20.0)
        await ws.prepare(request)
        client = _Client(ws, self.stats)
        self._clients.add(client)
        self.stats.ws_clients += 1
        self.stats.ws_connections += 1
        sender = asyncio.create_task(client.send_loop(), name="web:ws-sender")
        try:
            client.offer(_json(self.hello()))
            async for msg in ws:
                if msg.type == WSMsgType.TEXT:
                    self._on_ws_text(client, msg.data)
                elif msg.type == WSMsgType.BINARY:
                    self._refuse(client, "malformed", "binary messages are not understood; "
                                 "send JSON text")
                elif msg.type == WSMsgType.ERROR:
                    self._refuse(client, "malformed", f"WebSocket error: {ws.exception()}")
        finally:
            self._clients.discard(client)
            self.stats.ws_clients -= 1
            await cancel_and_wait([sender])
        return ws

    def _refuse(self, client: _Client, kind: str, reason: str,
                request_id: str | None = None) -> None:
        """Answer a message that changes nothing: an ``error`` reply, counted, logged once."""
        if kind == "token":
            self.stats.token_refused += 1
        else:
            self.stats.ws_malformed += 1
        self._log_once(f"web_refused_{kind}", reason=reason)
        client.offer(_json({"type": "error", "id": request_id, "reason": reason}))

    def _on_ws_text(self, client: _Client, text: str) -> None:
        try:
            document = json.loads(text, parse_constant=_refuse_constant)
        except (ValueError, RecursionError) as exc:
            self._refuse(client, "malformed", f"message is not valid JSON: {exc}")
            return
        if not isinstance(document, dict):
            self._refuse(client, "malformed", "a message must be a JSON object")
            return
        if document.get("type") != "command":
            self._refuse(client, "malformed", f"unknown message type "
                         f"{str(document.get('type'))[:32]!r}; expected 'command'")
            return
        extra = sorted(set(document) - _COMMAND_KEYS)
        inner = document.get("command")
        request_id = inner.get("id") if isinstance(inner, dict) else None
        request_id = request_id if isinstance(request_id, str) else None
        if extra:
            self._refuse(client, "malformed", f"unknown field(s) {', '.join(map(repr, extra))}; "
                         f"allowed: {', '.join(sorted(_COMMAND_KEYS))}", request_id)
            return
        if self.config.token is None:
            self._refuse(client, "token", "commands are disabled: no web_token is configured "
                         "(view-only)", request_id)
            return
        if not self.config.token_matches(document.get("token")):
            self._refuse(client, "token", "missing or wrong token", request_id)
            return
        sid = document.get("system_id")
        if isinstance(sid, bool) or not isinstance(sid, int) or not 1 <= sid <= 255:
            self._refuse(client, "malformed", "system_id must be an integer 1..255",
                         request_id)
            return
        if not isinstance(inner, dict):
            self._refuse(client, "malformed", "field 'command' must be an object "
                         "{id, command, args}", request_id)
            return
        try:
            command = parse_command(_json(inner).encode("utf-8"), sid, self._registry)
        except CommandRejected as exc:
            self._reply(client, sid, exc.request_id, exc.command, False, exc.reason)
            return
        if sid not in self.daemon.sessions:
            self._reply(client, sid, command.request_id, command.name, False,
                        f"vehicle {sid} is not served by this daemon; served: "
                        f"{sorted(self.daemon.sessions)}")
            return
        handler = self._handlers.get(command.name)
        if handler is None:
            self._reply(client, sid, command.request_id, command.name, False,
                        f"command {command.name!r} is not available over the web view")
            return
        task = asyncio.create_task(self._run_command(client, handler, command),
                                   name=f"web:command:{command.name}")
        self._command_tasks.add(task)
        task.add_done_callback(self._command_tasks.discard)

    async def _run_command(self, client: _Client,
                           handler: Callable[[OperatorCommand], Awaitable[Any]],
                           command: OperatorCommand) -> None:
        try:
            result = await asyncio.wait_for(handler(command), COMMAND_TIMEOUT_S)
        except CommandRejected as exc:
            self._reply(client, command.system_id, command.request_id, command.name, False,
                        exc.reason)
        except TimeoutError:
            self._reply(client, command.system_id, command.request_id, command.name, False,
                        f"timed out after {COMMAND_TIMEOUT_S:g} s")
        except Exception as exc:
            self._reply(client, command.system_id, command.request_id, command.name, False,
                        f"failed: {type(exc).__name__}: {exc}")
        else:
            self._reply(client, command.system_id, command.request_id, command.name, True,
                        result=dict(result or {}))

    def _reply(self, client: _Client, system_id: int, request_id: str | None,
               command: str | None, accepted: bool, reason: str = "",
               result: dict[str, Any] | None = None) -> None:
        body: dict[str, Any] = {"type": "reply", "id": request_id, "command": command,
                                "system_id": system_id, "accepted": accepted}
        if accepted:
            self.stats.commands_accepted += 1
            body["result"] = result or {}
        else:
            self.stats.commands_refused += 1
            body["reason"] = reason
        self._event("command_" + ("accepted" if accepted else "refused"), system_id,
                    f"{command or '?'}" + ("" if accepted else f": {reason}"),
                    "info" if accepted else "warning")
        client.offer(_json(body))

    def _log_once(self, event: str, **fields: Any) -> None:
        if event in self._logged:
            return
        self._logged.add(event)
        log.warning(event, extra={"fields": {**fields, "note": "logged once"}})

    def report(self) -> dict[str, Any]:
        """The server's counters (the daemon's report carries them as ``web``)."""
        return asdict(self.stats) | {"url": self.url}


def _refuse_constant(name: str) -> float:
    raise ValueError(f"{name} is not allowed")


def _same_origin(origin: str, host: str) -> bool:
    """True when a browser's Origin header names this server (``http://`` + its Host)."""
    return origin in (f"http://{host}", f"https://{host}")
