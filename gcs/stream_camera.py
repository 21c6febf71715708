"""Camera frames from a video stream instead of MAVLink: ``gcs run --video CAMERA=URL``.

CAMERA is ``front`` (camera id 1), ``side`` (2) or a camera id; URL is anything OpenCV's FFmpeg
backend opens: ``rtp://0.0.0.0:5600`` (RTP/JPEG with static payload type 26 needs no SDP; an
H.264 RTP stream needs its ``.sdp`` file as the URL), ``udp://0.0.0.0:5600`` (MPEG-TS or raw
MJPEG), ``rtsp://camera/stream``, a V4L2 device ``/dev/video0``, or a file. FFmpeg decodes;
nothing here parses a codec.

Threads: `StreamCapture` opens and reads the stream on a thread of its own (opening blocks
until the stream probes, reading blocks for each frame), keeps only the newest frames in a
small bounded queue (older ones are dropped and counted: a late frame is worth less than the
next) and wakes the daemon's loop with ``call_soon_threadsafe``; the loop never waits on it.

Capture times (what the OOSM-EKF needs). A frame read at local time ``t_read`` with stream
timestamp ``pts`` (CAP_PROP_POS_MSEC, the stream's own clock from its first frame) is dated on
the vehicle clock as ``capture = pts + offset - latency_s`` with
``offset = min over the last frames of (vehicle(t_read) - pts)``: ``vehicle()`` is the TIMESYNC
clock map (`gcs.timesync`), checked against the telemetry's own clock (`reading_vehicle_s`);
the minimum picks the frame that came through fastest (delays are one-sided),
so the stream's timestamps keep the spacing of the captures and the clock map places them on
the vehicle clock, and ``latency_s`` (config ``video_latency_s``, calibrated on the bench:
glass to decoder of the fastest frame) is the one assumption, stated in the log at start. A
source without timestamps (pts that do not advance: some V4L2 devices, raw MJPEG) falls back
to ``vehicle(t_read) - latency_s``, also stated in the log.

Pose: a stream carries no CAMERA_IMAGE_CAPTURED, so the aircraft's attitude and position at the
capture time are interpolated from the telemetry (`PoseHistory`: ATTITUDE, GLOBAL_POSITION_INT)
and the frame enters the pipeline like a MAVLink frame (`gcs.video_receiver.ReceivedFrame`).
"""

from __future__ import annotations

import asyncio
import bisect
import contextlib
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from gcs.video_receiver import CapturePosition, ReceivedFrame
from vision.frames import quaternion_from_euler

CAMERA_IDS = {"front": 1, "side": 2}
STREAM_QUEUE_FRAMES = 2
OPEN_TIMEOUT_MS = 30_000
READ_TIMEOUT_MS = 5_000
_RETRY_S = 1.0


@dataclass(frozen=True)
class VideoSource:
    """One ``CAMERA=URL`` of the ``video`` config key."""

    camera_id: int
    url: str


def parse_video_source(text: str) -> VideoSource:
    """`VideoSource` of ``CAMERA=URL``; ValueError naming the problem otherwise."""
    camera, sep, url = str(text).partition("=")
    camera, url = camera.strip(), url.strip()
    if not sep or not camera or not url:
        raise ValueError(f"video source {text!r}: expected CAMERA=URL, e.g. "
                         f"front=rtp://0.0.0.0:5600")
    if camera in CAMERA_IDS:
        return VideoSource(CAMERA_IDS[camera], url)
    try:
        camera_id = int(camera)
    except ValueError:
        raise ValueError(f"video source {text!r}: camera must be front, side or a camera id "
                         f"1..255, got {camera!r}") from None
    if not 1 <= camera_id <= 255:
        raise ValueError(f"video source {text!r}: camera id must be 1..255, got {camera_id}")
    return VideoSource(camera_id, url)


@dataclass(frozen=True)
class StreamFrame:
    """A decoded frame as the capture thread read it: local monotonic time, stream time."""

    read_local_s: float
    pts_s: float | None
    image: NDArray[np.uint8]
    index: int


class StreamCapture:
    """The reading thread of one source (module docstring)."""

    def __init__(self, source: VideoSource, notify: Callable[[], None] = lambda: None,
                 monotonic: Callable[[], float] = time.monotonic) -> None:
        self.source = source
        self._notify = notify
        self._monotonic = monotonic
        self._frames: deque[StreamFrame] = deque(maxlen=STREAM_QUEUE_FRAMES)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True,
                                        name=f"video:{source.camera_id}")
        self.frames_read = 0
        self.frames_dropped_queue = 0
        self.opens = 0
        self.open_failures = 0
        self.last_error = ""

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=READ_TIMEOUT_MS / 1000.0 + 1.0)

    def take(self) -> list[StreamFrame]:
        """The frames read since the last call, oldest first (at most STREAM_QUEUE_FRAMES)."""
        with self._lock:
            out = list(self._frames)
            self._frames.clear()
        return out

    def _open(self) -> Any:
        capture = cv2.VideoCapture(self.source.url, cv2.CAP_FFMPEG,
                                   [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, OPEN_TIMEOUT_MS,
                                    cv2.CAP_PROP_READ_TIMEOUT_MSEC, READ_TIMEOUT_MS])
        if not capture.isOpened():
            capture.release()
            # A V4L2 device opens through its own backend.
            capture = cv2.VideoCapture(self.source.url)
        return capture

    def _run(self) -> None:
        while not self._stop.is_set():
            capture = self._open()
            if not capture.isOpened():
                self.open_failures += 1
                self.last_error = f"cannot open {self.source.url}"
                capture.release()
                self._stop.wait(_RETRY_S)
                continue
            self.opens += 1
            try:
                while not self._stop.is_set():
                    ok, image = capture.read()
                    if not ok or image is None:
                        self.last_error = "stream ended or timed out"
                        break
                    pts_ms = float(capture.get(cv2.CAP_PROP_POS_MSEC))
                    frame = StreamFrame(self._monotonic(),
                                        pts_ms / 1000.0 if math.isfinite(pts_ms) else None,
                                        np.ascontiguousarray(image, dtype=np.uint8),
                                        self.frames_read)
                    self.frames_read += 1
                    with self._lock:
                        if len(self._frames) == self._frames.maxlen:
                            self.frames_dropped_queue += 1
                        self._frames.append(frame)
                    self._notify()
            finally:
                capture.release()


CLOCK_MAP_AHEAD_LIMIT_S = 0.25
"""How far ahead of the newest telemetry the TIMESYNC clock map may put the vehicle at a frame's
reading and still be believed (see `reading_vehicle_s`)."""


def reading_vehicle_s(clock_map_s: float | None, telemetry_s: float | None) -> float | None:
    """The vehicle time at which a frame was read: the TIMESYNC clock map's, when it lies
    between the newest telemetry's time_boot_ms (a lower bound: the vehicle was there when it
    sent it) and `CLOCK_MAP_AHEAD_LIMIT_S` after it; the telemetry's time otherwise.

    The check matters where the vehicle clock does not run at a steady rate: a SITL in lockstep
    holds and runs with the daemon's load, and there the affine map was measured up to 2 s off
    the telemetry in either direction; the vehicle then waits for the daemon, so the newest
    telemetry time is its clock. On hardware the map is steady and is what is used; the
    telemetry fallback then lags by the downlink latency, tens of ms at 57,600 baud.
    """
    if telemetry_s is None:
        return clock_map_s
    if clock_map_s is None or not (
            telemetry_s <= clock_map_s <= telemetry_s + CLOCK_MAP_AHEAD_LIMIT_S):
        return telemetry_s
    return clock_map_s


OFFSET_WINDOW_FRAMES = 60
"""Frames over which the stream-to-vehicle offset is the minimum: long enough to catch a fast
frame (4 s at 15 fps), short enough that one misdated reading ages out."""


class StreamClock:
    """Capture times on the vehicle clock from stream timestamps (module docstring)."""

    def __init__(self, latency_s: float) -> None:
        if not (math.isfinite(latency_s) and latency_s >= 0.0):
            raise ValueError(f"video latency must be >= 0 s, got {latency_s}")
        self.latency_s = latency_s
        self.offset_s: float | None = None
        self._candidates: deque[float] = deque(maxlen=OFFSET_WINDOW_FRAMES)
        self._last_pts_s: float | None = None
        self.timestamps_used = 0
        self.arrival_dated = 0
        self.read_minus_pts_s: deque[float] = deque(maxlen=4096)

    def capture_s(self, read_vehicle_s: float, pts_s: float | None) -> float:
        """Capture time on the vehicle clock of a frame read at `read_vehicle_s`."""
        advancing = (pts_s is not None and math.isfinite(pts_s)
                     and (self._last_pts_s is None or pts_s > self._last_pts_s))
        if not advancing or pts_s is None:
            self.arrival_dated += 1
            return read_vehicle_s - self.latency_s
        self._last_pts_s = pts_s
        self._candidates.append(read_vehicle_s - pts_s)
        self.read_minus_pts_s.append(read_vehicle_s - pts_s)
        self.offset_s = min(self._candidates)
        self.timestamps_used += 1
        return pts_s + self.offset_s - self.latency_s


@dataclass(frozen=True)
class Pose:
    """Attitude and position of the aircraft at one vehicle time."""

    attitude_q: NDArray[np.float64]
    position: CapturePosition


class PoseHistory:
    """Recent attitude and position samples on the vehicle clock, interpolated at a time."""

    def __init__(self, horizon_s: float = 5.0) -> None:
        self.horizon_s = horizon_s
        self._att_t: list[float] = []
        self._att: list[tuple[float, float, float]] = []
        self._pos_t: list[float] = []
        self._pos: list[tuple[float, float, float, float]] = []

    def observe(self, msg: Any) -> None:
        """Take ATTITUDE and GLOBAL_POSITION_INT of the autopilot; ignore everything else."""
        kind = msg.get_type()
        if kind == "ATTITUDE":
            values = (float(msg.roll), float(msg.pitch), float(msg.yaw))
            self._add(self._att_t, self._att, msg.time_boot_ms / 1000.0, values)
        elif kind == "GLOBAL_POSITION_INT":
            values4 = (math.radians(msg.lat * 1e-7), math.radians(msg.lon * 1e-7),
                       msg.alt / 1000.0, msg.relative_alt / 1000.0)
            self._add(self._pos_t, self._pos, msg.time_boot_ms / 1000.0, values4)

    def _add(self, times: list[float], values: list[Any], t: float, value: Any) -> None:
        if not all(math.isfinite(v) for v in value) or (times and t <= times[-1]):
            return  # a repeat, a message from the past, or garbage
        times.append(t)
        values.append(value)
        while times and times[0] < t - self.horizon_s:
            times.pop(0)
            values.pop(0)

    @staticmethod
    def _interpolate(times: list[float], values: list[Any], t: float,
                     angles: bool) -> tuple[float, ...] | None:
        if not times or t < times[0] - 0.5 or t > times[-1] + 0.5:
            return None
        k = bisect.bisect_left(times, t)
        if k <= 0:
            return tuple(values[0])
        if k >= len(times):
            return tuple(values[-1])
        t0, t1 = times[k - 1], times[k]
        w = (t - t0) / (t1 - t0)
        out = []
        for a, b in zip(values[k - 1], values[k], strict=True):
            d = b - a
            if angles:
                d = (d + math.pi) % (2.0 * math.pi) - math.pi
            out.append(a + w * d)
        return tuple(out)

    def at(self, t: float) -> Pose | None:
        """The pose at vehicle time `t`, or None outside the samples (+-0.5 s)."""
        att = self._interpolate(self._att_t, self._att, t, angles=True)
        pos = self._interpolate(self._pos_t, self._pos, t, angles=False)
        if att is None or pos is None:
            return None
        q = np.asarray(quaternion_from_euler(*att), dtype=np.float64)
        return Pose(q, CapturePosition(*pos))


@dataclass
class StreamCounters:
    frames_read: int = 0
    frames_dropped_queue: int = 0
    frames_delivered: int = 0
    frames_without_clock: int = 0
    frames_without_pose: int = 0
    timestamps_used: int = 0
    arrival_dated: int = 0
    offset_s: float | None = None


class StreamCamera:
    """One source: its capture thread, its clock and the frames it hands the pipeline."""

    def __init__(self, source: VideoSource, latency_s: float, system_id: int,
                 notify: Callable[[], None]) -> None:
        self.source = source
        self.system_id = system_id
        self.capture = StreamCapture(source, notify)
        self.clock = StreamClock(latency_s)
        self.counters = StreamCounters()

    def frames(self, vehicle_s: Callable[[float], float | None],
               poses: PoseHistory) -> list[ReceivedFrame]:
        """The frames read since the last call, dated and posed; those that cannot be yet
        (no clock map, no telemetry around their capture) are counted and dropped."""
        out: list[ReceivedFrame] = []
        for frame in self.capture.take():
            read_vehicle_s = vehicle_s(frame.read_local_s)
            if read_vehicle_s is None:
                self.counters.frames_without_clock += 1
                continue
            capture_s = self.clock.capture_s(read_vehicle_s, frame.pts_s)
            pose = poses.at(capture_s)
            if pose is None:
                self.counters.frames_without_pose += 1
                continue
            out.append(ReceivedFrame(
                sysid=self.system_id, compid=0, camera_id=self.source.camera_id,
                image_index=frame.index, capture_time_boot_ms=max(round(capture_s * 1000), 0),
                position=pose.position, attitude_q=pose.attitude_q, image=frame.image,
                jpeg_bytes=b"", received_at_s=frame.read_local_s))
            self.counters.frames_delivered += 1
        return out

    def report(self) -> dict[str, Any]:
        c = self.counters
        c.frames_read = self.capture.frames_read
        c.frames_dropped_queue = self.capture.frames_dropped_queue
        c.timestamps_used = self.clock.timestamps_used
        c.arrival_dated = self.clock.arrival_dated
        c.offset_s = self.clock.offset_s
        lags = np.asarray(self.clock.read_minus_pts_s, dtype=float) * 1e3
        # Reading time minus stream time: the stream's latency plus the vehicle time of its
        # first frame (about 0 for a camera that streams from boot, as the SITL's).
        lag_ms = ({} if lags.size == 0 else
                  {f"p{p}": round(float(v), 1) for p, v in
                   zip((50, 99), np.percentile(lags, (50, 99)), strict=True)})
        return {"read_minus_pts_ms": lag_ms,
                "camera_id": self.source.camera_id, "url": self.source.url,
                "latency_s": self.clock.latency_s, "opens": self.capture.opens,
                "open_failures": self.capture.open_failures,
                "last_error": self.capture.last_error, **vars(c)}


class StreamCameras:
    """Every ``video`` source of the daemon, and the loop task that feeds their frames."""

    def __init__(self, sources: list[str], latency_s: float, system_id: int) -> None:
        self.poses = PoseHistory()
        self._wake = asyncio.Event()
        self._loop: asyncio.AbstractEventLoop | None = None
        self.cameras = [StreamCamera(parse_video_source(s), latency_s, system_id, self._notify)
                        for s in sources]

    def _notify(self) -> None:
        loop = self._loop
        if loop is not None:
            with contextlib.suppress(RuntimeError):  # the loop closed under a late frame
                loop.call_soon_threadsafe(self._wake.set)

    def start(self) -> None:
        self._loop = asyncio.get_running_loop()
        for camera in self.cameras:
            camera.capture.start()

    def stop(self) -> None:
        for camera in self.cameras:
            camera.capture.stop()
        self._loop = None

    async def run(self, vehicle_s: Callable[[float], float | None],
                  deliver: Callable[[ReceivedFrame], None]) -> None:
        """Forever: wait for frames, date and pose them, hand each to `deliver`."""
        while True:
            await self._wake.wait()
            self._wake.clear()
            for camera in self.cameras:
                for frame in camera.frames(vehicle_s, self.poses):
                    deliver(frame)

    def report(self) -> list[dict[str, Any]]:
        return [c.report() for c in self.cameras]
