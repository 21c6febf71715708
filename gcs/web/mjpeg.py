"""The web view's camera streams (``GET /video/{system_id}/{camera}.mjpg``): while somebody
watches a (vehicle, camera), its newest frame is drawn with the vision's overlays and
JPEG-encoded in a worker thread (gcs.web.overlay) at most `MJPEG_FPS` times a second, and each
viewer is sent the newest JPEG when it is ready for it, so a slow viewer skips frames and stalls
nobody else."""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

from aiohttp import web

from gcs.web.overlay import OverlayText, marks_from_estimates, overlay_jpeg

if TYPE_CHECKING:
    from gcs.daemon_control import DaemonControl

MJPEG_FPS = 10.0


class MjpegCounters(Protocol):
    """The web server's counters the streams keep (`gcs.web.server.WebStats`)."""

    mjpeg_clients: int
    mjpeg_frames_encoded: int
    mjpeg_errors: int


@dataclass
class _Camera:
    """The newest overlaid JPEG of one (vehicle, camera), while somebody watches."""

    jpeg: bytes | None = None
    seq: int = 0
    viewers: int = 0
    ready: asyncio.Event = field(default_factory=asyncio.Event)
    task: asyncio.Task[None] | None = None


class MjpegStreams:
    """The camera streams of one web view; `latest` gives the sampler's newest state of each
    vehicle (system id -> `gcs.web.snapshot.vehicle_state`), `log_once` logs a warning once."""

    def __init__(self, daemon: DaemonControl, latest: Callable[[], dict[int, dict[str, Any]]],
                 stats: MjpegCounters, log_once: Callable[..., None]) -> None:
        self.daemon = daemon
        self.stats = stats
        self.cameras: dict[tuple[int, int], _Camera] = {}
        self._latest = latest
        self._log_once = log_once

    def tasks(self) -> list[asyncio.Task[None]]:
        """The encoders running (the server cancels them when it stops)."""
        return [c.task for c in self.cameras.values() if c.task is not None]

    async def stream(self, request: web.Request, sid: int, camera_id: int
                     ) -> web.StreamResponse:
        """``GET /video/{sid}/{camera_id}.mjpg``: multipart/x-mixed-replace JPEG parts, the
        newest frame each time the viewer is ready; 404 for a vehicle not served or a camera
        id that is none."""
        if sid not in self.daemon.sessions:
            raise web.HTTPNotFound(text=f"vehicle {sid} is not served by this daemon\n")
        if not 0 <= camera_id <= 255:
            raise web.HTTPNotFound(text=f"camera {camera_id}: MAVLink camera ids are 0..255\n")
        key = (sid, camera_id)
        cam = self.cameras.setdefault(key, _Camera())
        cam.viewers += 1
        self.stats.mjpeg_clients += 1
        if cam.task is None or cam.task.done():
            cam.task = asyncio.create_task(self._encode(key, cam),
                                           name=f"web:camera:{sid}:{camera_id}")
        response = web.StreamResponse(headers={
            "Content-Type": "multipart/x-mixed-replace; boundary=frame",
            "Cache-Control": "no-store"})
        try:
            await response.prepare(request)
            # Each part ends with the next boundary: a browser shows a part once it has seen
            # the boundary after it, so the newest frame shows now, not one frame later.
            await response.write(b"--frame\r\n")
            sent = 0
            while True:
                if cam.seq == sent:
                    cam.ready.clear()
                    await cam.ready.wait()
                    continue
                jpeg, sent = cam.jpeg, cam.seq
                if jpeg is None:
                    continue
                await response.write(b"Content-Type: image/jpeg\r\nContent-Length: "
                                     + str(len(jpeg)).encode() + b"\r\n\r\n" + jpeg
                                     + b"\r\n--frame\r\n")
        except ConnectionResetError:
            pass  # the viewer went away
        finally:
            cam.viewers -= 1
            self.stats.mjpeg_clients -= 1
        return response

    async def _encode(self, key: tuple[int, int], cam: _Camera) -> None:
        """While `cam` has viewers: the newest frame of that camera, overlaid and encoded in a
        worker thread, at most MJPEG_FPS a second."""
        sid, camera_id = key
        loop = asyncio.get_running_loop()
        last: object = None
        while cam.viewers > 0:
            await asyncio.sleep(1.0 / MJPEG_FPS)
            session = self.daemon.sessions.get(sid)
            if session is None:
                continue
            frame = getattr(session.pipeline, "last_frames", {}).get(camera_id)
            if frame is None or frame is last:
                continue
            last = frame
            vision = session.pipeline.config.vision
            # The sampler's newest state (at most 1 / PUSH_HZ old): nothing recomputed here.
            state = self._latest().get(sid)
            if state is None:
                continue
            own_camera = vision.camera_id in (0, camera_id)
            marks = (marks_from_estimates(state["estimates"], math.radians(vision.azimuth_deg))
                     if own_camera else [])
            hfov = math.radians(vision.hfov_deg)
            text = OverlayText(state["behaviour"], state["command_state"], state["reason"],
                               state["mode"])
            try:
                jpeg = await loop.run_in_executor(None, overlay_jpeg, frame.image, hfov,
                                                  vision.min_area_px, marks, text)
            except Exception as exc:  # a frame the overlay cannot draw: show the next one
                self.stats.mjpeg_errors += 1
                self._log_once("mjpeg_error", error=f"{type(exc).__name__}: {exc}")
                continue
            cam.jpeg = jpeg
            cam.seq += 1
            self.stats.mjpeg_frames_encoded += 1
            cam.ready.set()
        cam.task = None
