"""A camera process for cross-process tests: sits between the SITL and the ground station.

    sitl --mavlink udpout:127.0.0.1:LISTEN  ->  this process  ->  udpin:127.0.0.1:GCS (daemon)

Every datagram is forwarded both ways. From the forwarded ATTITUDE messages it knows the
vehicle clock and attitude, and at --fps (vehicle clock) it sends a camera frame (a red bar on
black) through `sitl.video_sender`, stamped with that clock, as the aircraft's camera component.
With --forge, every third frame is damaged on purpose: a forged chunk, then a frame whose
handshake is lost, so the ground station must refuse them and keep going.

    python tests/gcs/camera_proxy.py LISTEN GCS [--fps 5] [--width 160] [--height 120] [--forge]
"""

from __future__ import annotations

import argparse
import select
import signal
import socket
import sys
from pathlib import Path
from types import FrameType

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from sitl.video_sender import VideoSender
from vision.geodesy import GeodeticOrigin
from wireformat.video import FRONT_CAMERA

ORIGIN = GeodeticOrigin.from_degrees(-35.363261, 149.165230, 584.0)


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("listen", type=int)
    parser.add_argument("gcs", type=int)
    parser.add_argument("--fps", type=float, default=5.0)
    parser.add_argument("--width", type=int, default=160)
    parser.add_argument("--height", type=int, default=120)
    parser.add_argument("--forge", action="store_true")
    args = parser.parse_args()
    stop: list[int] = []

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.append(signum)

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", args.listen))
    gcs = ("127.0.0.1", args.gcs)
    sitl: tuple[str, int] | None = None
    parser_mav = mavlink2.MAVLink(None)
    parser_mav.robust_parsing = True
    sender = VideoSender(FRONT_CAMERA, system_id=1)
    forger = VideoSender(FRONT_CAMERA, system_id=1)
    next_frame_ms = 0
    period_ms = round(1000.0 / args.fps)
    frames = 0
    image = np.zeros((args.height, args.width, 3), dtype=np.uint8)
    bar = args.width // 8
    image[:, args.width // 2: args.width // 2 + bar] = (0, 0, 230)
    print("ready", flush=True)
    while not stop:
        ready, _, _ = select.select([sock], [], [], 0.2)
        if not ready:
            continue
        data, addr = sock.recvfrom(65536)
        if addr == gcs or addr[1] == args.gcs:
            if sitl is not None:
                sock.sendto(data, sitl)
            continue
        sitl = addr
        sock.sendto(data, gcs)
        for msg in parser_mav.parse_buffer(data) or []:
            if msg.get_type() != "ATTITUDE" or msg.time_boot_ms < next_frame_ms:
                continue
            next_frame_ms = msg.time_boot_ms + period_ms
            group = sender.frame_messages(image, msg.time_boot_ms, 0.0, 0.0, -100.0, msg.roll,
                                          msg.pitch, msg.yaw, ORIGIN)
            packets = sender.pack_all(group)
            frames += 1
            if args.forge and frames % 3 == 0:
                fake = forger.pack_all(forger.frame_messages(
                    image[:, ::-1].copy(), msg.time_boot_ms, 0.0, 0.0, -100.0, 0.0, 0.0, 0.0,
                    ORIGIN))
                packets = [*packets[:4], fake[4], *packets[4:]]
            if args.forge and frames % 3 == 1 and frames > 1:
                packets = [packets[0], *packets[2:]]  # the handshake is lost
            for packet in packets:
                sock.sendto(packet, gcs)
    sock.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
