"""Camera streams: sources, capture times on the vehicle clock, poses from telemetry, and an
RTP/JPEG stream from the SITL's packetiser read back through OpenCV's FFmpeg backend."""

from __future__ import annotations

import math
import socket
import time

import cv2
import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from gcs.config import ConfigError, load_config
from gcs.stream_camera import (
    PoseHistory,
    StreamCapture,
    StreamClock,
    VideoSource,
    parse_video_source,
    reading_vehicle_s,
)
from sitl.rtp_stream import RTP_CLOCK_HZ, RtpJpegPacketizer, jpeg_parts, parse_stream_url
from vision.frames import euler_from_quaternion


@pytest.mark.parametrize("text, expected", [
    ("front=rtp://0.0.0.0:5600", VideoSource(1, "rtp://0.0.0.0:5600")),
    ("side=/dev/video0", VideoSource(2, "/dev/video0")),
    ("7=rtsp://cam/live?x=1,2", VideoSource(7, "rtsp://cam/live?x=1,2")),
])
def test_video_sources_parse_camera_and_url(text: str, expected: VideoSource) -> None:
    assert parse_video_source(text) == expected


@pytest.mark.parametrize("text, words", [
    ("rtp://0.0.0.0:5600", "expected CAMERA=URL"),
    ("back=udp://x:1", "camera must be front, side or a camera id"),
    ("0=udp://x:1", "camera id must be 1..255"),
])
def test_bad_video_sources_are_refused_naming_the_problem(text: str, words: str) -> None:
    with pytest.raises(ValueError, match=words):
        parse_video_source(text)


def test_video_flag_and_config_key_are_read_and_checked() -> None:
    config = load_config(None, {}, {"video": ["front=rtp://0.0.0.0:5600"],
                                    "video_latency_s": 0.12})
    assert config.video == ["front=rtp://0.0.0.0:5600"] and config.video_latency_s == 0.12
    with pytest.raises(ConfigError, match=r"video\[0\]"):
        load_config(None, {}, {"video": ["nonsense"]})


def test_stream_timestamps_keep_the_capture_spacing_under_jittered_reading() -> None:
    """Frames captured every 1/15 s at vehicle time 10 + k/15, read after 0.2 s plus a one-sided
    jitter: dated pts + min(read - pts) - latency, they come out within the jitter's floor."""
    rng = np.random.default_rng(4)
    clock = StreamClock(latency_s=0.2)
    errors = []
    for k in range(60):
        capture = 10.0 + k / 15.0
        read = capture + 0.2 + (0.0 if k == 3 else float(rng.uniform(0.0, 0.15)))
        errors.append(clock.capture_s(read, k / 15.0) - capture)
    assert max(abs(e) for e in errors[3:]) < 1e-9
    assert clock.timestamps_used == 60 and clock.offset_s == pytest.approx(10.2)


def test_a_source_without_timestamps_is_dated_by_its_arrival_minus_the_latency() -> None:
    clock = StreamClock(latency_s=0.1)
    assert clock.capture_s(5.0, None) == pytest.approx(4.9)
    assert clock.capture_s(5.1, 0.0) == pytest.approx(5.0)  # first timestamp
    assert clock.capture_s(5.2, 0.0) == pytest.approx(5.1)  # a timestamp that stands still
    assert clock.arrival_dated == 2


def test_the_clock_map_is_believed_only_between_the_telemetry_and_a_little_after() -> None:
    assert reading_vehicle_s(10.1, 10.0) == 10.1
    assert reading_vehicle_s(9.5, 10.0) == 10.0  # behind what the vehicle already said
    assert reading_vehicle_s(12.0, 10.0) == 10.0  # ahead by more than any downlink
    assert reading_vehicle_s(None, 10.0) == 10.0
    assert reading_vehicle_s(3.0, None) == 3.0


def test_pose_is_interpolated_from_telemetry_across_the_yaw_wrap() -> None:
    poses = PoseHistory()
    poses.observe(mav.MAVLink_attitude_message(1000, 0.1, 0.0, math.pi - 0.1, 0, 0, 0))
    poses.observe(mav.MAVLink_attitude_message(1100, 0.3, 0.2, -math.pi + 0.1, 0, 0, 0))
    poses.observe(mav.MAVLink_global_position_int_message(1000, 450000000, 70000000, 100000,
                                                          40000, 0, 0, 0, 0))
    poses.observe(mav.MAVLink_global_position_int_message(1100, 450000100, 70000000, 101000,
                                                          41000, 0, 0, 0, 0))
    pose = poses.at(1.05)
    assert pose is not None
    roll, pitch, yaw = euler_from_quaternion(pose.attitude_q)
    assert (roll, pitch) == (pytest.approx(0.2), pytest.approx(0.1))
    assert abs(math.remainder(yaw - math.pi, 2 * math.pi)) < 1e-9
    assert pose.position.relative_alt_m == pytest.approx(40.5)
    assert pose.position.lat_rad == pytest.approx(math.radians(45.000005))
    assert poses.at(3.0) is None


def _frame(k: int) -> np.ndarray:
    image = np.zeros((240, 320, 3), np.uint8)
    image[:, 40 + 10 * k:80 + 10 * k] = (0, 0, 255)
    return image


def test_the_sitl_rtp_jpeg_stream_decodes_through_ffmpeg_with_its_timestamps() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1] & ~1
    capture = StreamCapture(VideoSource(1, f"rtp://127.0.0.1:{port}"))
    capture.start()
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    packetizer = RtpJpegPacketizer(ssrc=0x0164)
    frames = []
    try:
        deadline = time.monotonic() + 30.0
        k = 0
        while len(frames) < 12 and time.monotonic() < deadline:
            ok, jpeg = cv2.imencode(".jpg", _frame(k % 16), [cv2.IMWRITE_JPEG_QUALITY, 85])
            assert ok
            for datagram in packetizer.packets(jpeg.tobytes(), 3.0 + k / 10.0):
                sender.sendto(datagram, ("127.0.0.1", port))
            k += 1
            time.sleep(0.03)
            frames.extend(capture.take())
    finally:
        sender.close()
        capture.stop()
    assert len(frames) >= 12, capture.last_error
    # Dated as their RTP timestamps: multiples of 0.1 s apart (a frame may be skipped).
    pts = np.asarray([f.pts_s for f in frames[-8:]], dtype=float)
    steps = np.diff(pts) / 0.1
    assert np.all(steps >= 0.99) and np.allclose(steps, np.round(steps), atol=0.02)
    # Decoded: a 40-pixel red bar where frame k put it.
    for frame in frames[-4:]:
        k = round((frame.pts_s + (first_k(frames) / 10.0)) / 0.1) % 16
        red = np.nonzero(frame.image[120, :, 2] > 128)[0]
        assert red.size == pytest.approx(40, abs=3)
        assert red[0] == pytest.approx(40 + 10 * k, abs=2)


def first_k(frames: list) -> int:
    """The frame index of the stream's first frame (its pts is 0): k of the first frame FFmpeg
    kept, from its red bar."""
    red = np.nonzero(frames[0].image[120, :, 2] > 128)[0]
    return round((red[0] - 40) / 10) - round(frames[0].pts_s / 0.1)


def test_rtp_jpeg_header_describes_the_frame() -> None:
    _, jpeg = cv2.imencode(".jpg", _frame(0), [cv2.IMWRITE_JPEG_QUALITY, 80])
    parts = jpeg_parts(jpeg.tobytes())
    assert (parts.width_px, parts.height_px, parts.rtp_type) == (320, 240, 1)
    assert len(parts.tables) == 128
    packets = RtpJpegPacketizer(ssrc=1).packets(jpeg.tobytes(), 2.5)
    assert all(len(p) <= 12 + 1400 for p in packets)  # RTP header + payload
    assert [p[1] >> 7 for p in packets] == [0] * (len(packets) - 1) + [1]
    assert int.from_bytes(packets[0][4:8], "big") == round(2.5 * RTP_CLOCK_HZ)
    offsets = [int.from_bytes(p[13:16], "big") for p in packets]
    assert offsets[0] == 0 and offsets == sorted(offsets)
    with pytest.raises(ValueError, match="only rtp://"):
        parse_stream_url("udp://127.0.0.1:5600")
    with pytest.raises(ValueError, match="multiples of 8"):
        jpeg_parts(cv2.imencode(".jpg", np.zeros((10, 10, 3), np.uint8))[1].tobytes())
