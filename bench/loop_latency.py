"""Loop latency of the ground-station daemon: frame received -> setpoint sent.

A sender process plays an aircraft at real-time pace over UDP loopback: ATTITUDE at 50 Hz,
VFR_HUD at 10 Hz, HEARTBEAT (GUIDED), the attitude-limit parameters, and the 640x480 front
camera at 30 fps (frames rendered by sitl.render from a red cylinder 60-90 m ahead, JPEG-packed
by sitl.video_sender before the clock starts, so the sender's own work stays small). The
daemon (gcs.daemon, in this process, step_response in command) decodes, reassembles, segments,
fuses the bearing in the OOSM-EKF and sends a setpoint for each fused frame. Figures:

* p50_ms / p99_ms: the daemon's own loop latency (gcs.latency), from the moment the pipeline
  takes the message that completes a frame to the moment the setpoint computed from it has
  been handed to the socket;
* cpu_share: the daemon process's CPU time over wall time while streaming (1.0 = one core).

    python bench/loop_latency.py [--seconds 10] [--fps 30] [--json]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import socket
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

WIDTH, HEIGHT = 640, 480
AIRSPEED_MPS = 13.0
CAMERA_DELAY_S = 0.05


def _sender(port: int, seconds: float, fps: float) -> int:
    from sitl.render import CameraRenderer
    from sitl.video_sender import VideoSender
    from sitl.world import Cylinder, World
    from vision.camera import CameraSpec
    from vision.geodesy import GeodeticOrigin
    from wireformat.video import FRONT_CAMERA

    origin = GeodeticOrigin.from_degrees(-35.363261, 149.165230, 584.0)
    spec = CameraSpec(WIDTH, HEIGHT, math.radians(60.0), 0.0, 0.0)
    world = World(obstacles=(Cylinder(AIRSPEED_MPS * seconds + 30.0, 10.0, 5.0, 60.0),))
    renderer = CameraRenderer(world, spec)
    camera = VideoSender(FRONT_CAMERA, system_id=1)
    # One frame per capture instant along the straight flight at AIRSPEED_MPS, so that the
    # estimator sees a consistent approach (range falling, bearing opening) all along.
    jpegs = []
    for k in range(int(seconds * fps) + 1):
        north = AIRSPEED_MPS * (k / fps - CAMERA_DELAY_S)
        image = renderer.render(np.array([north, 0.0, -30.0]), 0.0, 0.0, 0.0,
                                with_mask=False).image_bgr
        jpegs.append(camera.frame_messages(image, 0, north, 0.0, -30.0, 0.0, 0.0, 0.0, origin)[1:])
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    target = ("127.0.0.1", port)

    def send(msg: mavlink2.MAVLink_message) -> None:
        sock.sendto(bytes(msg.pack(mav)), target)
        mav.seq = (mav.seq + 1) % 256

    from sitl.video_sender import CaptureInfo, camera_image_captured

    print("ready", flush=True)
    start = time.monotonic()
    tick = 0
    next_frame = 0.0
    index = 0
    while (now := time.monotonic() - start) < seconds:
        t_ms = round(now * 1000)
        send(mavlink2.MAVLink_attitude_message(t_ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
        if tick % 5 == 0:
            send(mavlink2.MAVLink_vfr_hud_message(AIRSPEED_MPS, AIRSPEED_MPS, 0, 50, 30.0, 0.0))
        if tick % 10 == 0:
            send(mavlink2.MAVLink_heartbeat_message(
                mavlink2.MAV_TYPE_FIXED_WING, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
                mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 15, mavlink2.MAV_STATE_ACTIVE, 3))
        if tick % 50 == 0:
            for name, value in (("ROLL_LIMIT_DEG", 45.0), ("PTCH_LIM_MAX_DEG", 20.0),
                                ("PTCH_LIM_MIN_DEG", -25.0)):
                send(mavlink2.MAVLink_param_value_message(name.encode(), value, 9, 3, 0))
        if now >= next_frame:
            next_frame += 1.0 / fps
            group = jpegs[min(index, len(jpegs) - 1)]
            capture = CaptureInfo(max(round(index * 1000 / fps - CAMERA_DELAY_S * 1000), 0),
                                  index, 0.0, 0.0, -30.0, 0.0, 0.0, 0.0, origin)
            packets = camera.pack_all([camera_image_captured(FRONT_CAMERA, capture), *group])
            for packet in packets:
                sock.sendto(packet, target)
            index += 1
        tick += 1
        time.sleep(max(0.0, start + tick * 0.02 - time.monotonic()))
    return 0


async def _daemon(port: int, seconds: float, fps: float) -> dict[str, float | None]:
    from gcs.config import build_config
    from gcs.daemon import Daemon

    config = build_config({"gcs": {"behaviour": "step_response",
                                   "steps": [{"roll_deg": 10.0, "hold_s": 3600.0}]},
                           "vision": {"object_radius_m": 5.0}},
                          [{"connect": [f"udpin:127.0.0.1:{port}"]}])
    daemon = Daemon(config, handback_timeout_s=0.0)
    task = asyncio.create_task(daemon.run(install_signal_handlers=False))
    await daemon.wait_started()
    sender = subprocess.Popen([sys.executable, __file__, "--sender", str(port), str(seconds),
                               str(fps)], stdin=subprocess.DEVNULL, stdout=subprocess.PIPE)
    assert sender.stdout is not None
    # The sender renders and packs every frame first; the measurement starts after that.
    await asyncio.to_thread(sender.stdout.readline)
    cpu0, wall0 = time.process_time(), time.monotonic()
    while sender.poll() is None:
        await asyncio.sleep(0.1)
    cpu1, wall1 = time.process_time(), time.monotonic()
    daemon.request_stop("bench")
    report = await task
    sender.stdout.close()
    pipeline = report["pipeline"]
    return {"p50_ms": report["loop_latency_ms_p50"], "p99_ms": report["loop_latency_ms_p99"],
            "cpu_share": (cpu1 - cpu0) / (wall1 - wall0),
            "frames_received": float(report["frames_received"]),
            "frames_fused": float(pipeline["measurements_fused"]),
            "setpoints": float(report["setpoints_sent"])}


def main() -> int:
    if len(sys.argv) > 1 and sys.argv[1] == "--sender":
        return _sender(int(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4]))
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--fps", type=float, default=30.0)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = int(probe.getsockname()[1])
    figures = asyncio.run(_daemon(port, args.seconds, args.fps))
    for key, value in figures.items():
        print(f"{key:16s} {'-' if value is None else f'{value:.3f}'}")
    if args.json:
        print(json.dumps({k: figures[k] for k in ("p50_ms", "p99_ms", "cpu_share")}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
