"""A flight with the camera arriving as a video stream: the SITL sends its front camera as
RTP/JPEG over UDP (``[camera.front] stream``), the daemon reads it with OpenCV's FFmpeg backend
(``gcs run --video front=rtp://...``), dates the frames on the vehicle clock, and avoids the
post. Two processes, MAVLink over UDP loopback, the SITL in lockstep."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
VIDEO_DELAY_S = 0.33


def _free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _even_free_udp_port() -> int:
    """A free even port whose odd neighbour (RTCP, which FFmpeg binds too) is free."""
    for _ in range(50):
        port = _free_port(socket.SOCK_DGRAM) & ~1
        try:
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as a, \
                    socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as b:
                a.bind(("127.0.0.1", port))
                b.bind(("127.0.0.1", port + 1))
            return port
        except OSError:
            continue
    raise RuntimeError("no free even UDP port pair")


@pytest.mark.timeout(300)
def test_flight_avoids_its_post_with_the_camera_arriving_as_an_rtp_stream(
        tmp_path: Path) -> None:
    text = (ROOT / "examples" / "single_obstacles.toml").read_text(encoding="utf-8")
    video_port, mavlink_port = _even_free_udp_port(), _free_port(socket.SOCK_DGRAM)
    head, gcs_table = text.split("[gcs]\n", 1)
    head = head.replace("duration_s = 110", "duration_s = 15").replace(
        "[camera.front]\nenabled = true\n",
        f'[camera.front]\nenabled = true\nstream = "rtp://127.0.0.1:{video_port}"\n')
    assert f"rtp://127.0.0.1:{video_port}" in head
    scenario = tmp_path / "stream.toml"
    scenario.write_text(head + "[gcs]\n" + gcs_table, encoding="utf-8")
    config = tmp_path / "gcs.toml"
    config.write_text(
        f'connect = ["udpin:127.0.0.1:{mavlink_port}"]\n'
        f'video = ["front=rtp://127.0.0.1:{video_port}"]\n'
        f"video_latency_s = {VIDEO_DELAY_S}\nexit_after_link_lost_s = 2.0\n"
        "[gcs]\n" + gcs_table, encoding="utf-8")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    gcs = subprocess.Popen([sys.executable, "-m", "gcs", "run", "--config", str(config),
                            "--report", str(tmp_path / "gcs.json")],
                           env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        sitl = subprocess.run(
            [sys.executable, "-m", "sitl", "run", "--scenario", str(scenario), "--mavlink",
             f"udpout:127.0.0.1:{mavlink_port}", "--speedup", "2", "--lockstep",
             "--report-dir", str(tmp_path / "sitl")],
            env=env, capture_output=True, text=True, timeout=240)
        out, _ = gcs.communicate(timeout=60)
    finally:
        if gcs.poll() is None:
            gcs.kill()
            gcs.wait()
    log = out.decode("utf-8", "replace")
    assert sitl.returncode == 0, sitl.stderr[-3000:]
    assert gcs.returncode == 0, log[-3000:]
    rep = json.loads((tmp_path / "sitl" / "report.json").read_text(encoding="utf-8"))
    daemon = json.loads((tmp_path / "gcs.json").read_text(encoding="utf-8"))
    # The latency assumption is stated in the log.
    assert "video_stream" in log and f"latency_s={VIDEO_DELAY_S}" in log
    # The frames went as a stream, not over MAVLink, and the daemon read them from it.
    camera = rep["cameras"]["front"]
    assert camera["packets_sent"] == 0 and camera["stream_datagrams_sent"] > 0
    (stream,) = daemon["video_streams"]
    assert stream["frames_delivered"] > 0.5 * camera["frames_sent"]
    assert stream["timestamps_used"] >= stream["frames_delivered"]
    # The frames' capture times came out on the vehicle clock: the SITL dated them
    # time_boot_ms of their capture, the daemon from the stream and TIMESYNC.
    assert daemon["behaviour_report"]["frames_observed"] > 0
    # ... and the aircraft went round the post.
    assert rep["collided"] is False
    assert rep["min_clearance_m"] > 4.0
    events = daemon["behaviour_report"]["avoidance_events"]
    assert len(events) >= 1
    print(json.dumps({"stream": stream, "min_clearance_m": rep["min_clearance_m"],
                      "frames_sent": camera["frames_sent"]}))
