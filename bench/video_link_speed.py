"""CPU cost of carrying one camera at 30 fps over MAVLink, sender and receiver side.

Sender, per frame: JPEG-encode the BGR frame and build + pack the MAVLink group
(CAMERA_IMAGE_CAPTURED, DATA_TRANSMISSION_HANDSHAKE, ENCAPSULATED_DATA x N) to bytes.
Receiver, per frame: pymavlink `parse_buffer` of those bytes, reassembly, JPEG decode
(`gcs.video_receiver.VideoReceiver.feed_bytes`), the group's bytes at once; and the same
with each packet fed on its own, as a link delivers datagrams and the sweep flights do
(`receiver_per_packet_ms`, `receiver_per_packet_parse_reassemble_ms`; CPU time).

Frames are a synthetic 640x480 scene (sky, textured ground, red obstacles) panning a few
pixels per frame, so every frame is a different JPEG of realistic size. Prints ms/frame
(mean, p50, p95) on each side, packets and bytes per frame, the link rate the stream needs,
and the fraction of one core each side spends at 30 fps. With --json the last line is one
JSON object of those figures.

    .venv/bin/python bench/video_link_speed.py [--frames 300] [--quality 75] [--json]
"""

from __future__ import annotations

import argparse
import json
import time

import cv2
import numpy as np

from gcs.video_receiver import VideoReceiver
from sitl.video_sender import CaptureInfo, VideoSender, encode_jpeg
from vision.geodesy import GeodeticOrigin
from wireformat.video import FRONT_CAMERA, CameraStream

FPS = 30.0


def synthetic_scene(width: int, height: int, seed: int) -> np.ndarray:
    """A wide panorama to pan across: sky gradient, blurred-noise ground, red boxes."""
    rng = np.random.default_rng(seed)
    pano_w = width * 3
    img = np.empty((height, pano_w, 3), dtype=np.uint8)
    horizon = height * 2 // 5
    sky = np.linspace(0.0, 1.0, horizon)[:, None]
    img[:horizon, :, 0] = (235 - 60 * sky).astype(np.uint8)
    img[:horizon, :, 1] = (200 - 40 * sky).astype(np.uint8)
    img[:horizon, :, 2] = (150 - 30 * sky).astype(np.uint8)
    noise = rng.normal(0.0, 1.0, (height - horizon, pano_w, 3)).astype(np.float32)
    blurred = cv2.GaussianBlur(noise, (0, 0), 3.0)
    scale = 40.0 / max(float(np.abs(blurred).max()), 1e-6)
    ground = np.asarray(95.0 + scale * blurred, dtype=np.float32)
    ground[..., 1] += 25.0
    img[horizon:] = np.clip(ground, 0, 255).astype(np.uint8)
    for _ in range(12):
        x = int(rng.integers(0, pano_w - 60))
        w, h = int(rng.integers(20, 60)), int(rng.integers(40, 160))
        cv2.rectangle(img, (x, horizon + 20 - h // 2), (x + w, horizon + 20 + h // 2),
                      (30, 30, 200), thickness=-1)  # fmt: skip
    return img


def _percentile_ms(samples_s: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(samples_s) * 1e3, q))


def run(n_frames: int, quality: int, width: int, height: int) -> dict[str, float]:
    """Time both ends over `n_frames` frames; returns the figures the script prints."""
    panorama = synthetic_scene(width, height, seed=1)
    frames = [
        np.ascontiguousarray(panorama[:, (4 * k) % (2 * width) : (4 * k) % (2 * width) + width])
        for k in range(n_frames)
    ]
    camera = CameraStream(FRONT_CAMERA.camera_id, FRONT_CAMERA.component_id, quality)
    sender = VideoSender(camera, system_id=1)
    receiver = VideoReceiver()
    per_packet = VideoReceiver()
    home = GeodeticOrigin.from_degrees(40.2338, -111.6585, 1387.0)

    encode_s, group_s, receive_s, decode_s, packet_cpu_s, decode_cpu_s = [], [], [], [], [], []
    packets, wire_bytes, jpeg_bytes = [], [], []
    completed = 0
    for k, frame in enumerate(frames):
        capture = CaptureInfo(
            time_boot_ms=1000 + round(k * 1000 / FPS), image_index=k, north_m=13.0 * k / FPS,
            east_m=0.0, down_m=-60.0, roll_rad=0.05, pitch_rad=0.02, yaw_rad=0.0, origin=home,
        )  # fmt: skip
        t0 = time.perf_counter()
        jpeg = encode_jpeg(frame, quality)
        t1 = time.perf_counter()
        messages = sender.jpeg_messages(jpeg, width, height, capture)
        datagrams = sender.pack_all(messages)
        wire = b"".join(datagrams)
        t2 = time.perf_counter()
        encode_s.append(t1 - t0)
        group_s.append(t2 - t1)
        t3 = time.perf_counter()
        out = receiver.feed_bytes(wire, k / FPS)
        t4 = time.perf_counter()
        # Decode alone, to split the receiver's cost into protocol work and JPEG work.
        d0 = time.process_time()
        cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
        decode_cpu_s.append(time.process_time() - d0)
        t5 = time.perf_counter()
        c0 = time.process_time()
        for datagram in datagrams:
            per_packet.feed_bytes(datagram, k / FPS)
        packet_cpu_s.append(time.process_time() - c0)
        receive_s.append(t4 - t3)
        decode_s.append(t5 - t4)
        completed += len(out)
        packets.append(len(messages))
        wire_bytes.append(len(wire))
        jpeg_bytes.append(len(jpeg))

    sender_s = [a + b for a, b in zip(encode_s, group_s, strict=True)]
    sender_ms = float(np.mean(sender_s) * 1e3)
    receiver_ms = float(np.mean(receive_s) * 1e3)
    return {
        "frames": float(n_frames),
        "frames_reassembled": float(completed),
        "width_px": float(width),
        "height_px": float(height),
        "jpeg_quality": float(quality),
        "jpeg_bytes_per_frame": float(np.mean(jpeg_bytes)),
        "packets_per_frame": float(np.mean(packets)),
        "wire_bytes_per_frame": float(np.mean(wire_bytes)),
        "link_rate_mbit_s_at_30fps": float(np.mean(wire_bytes) * 8 * FPS / 1e6),
        "sender_ms_per_frame": sender_ms,
        "sender_p50_ms": _percentile_ms(sender_s, 50),
        "sender_p95_ms": _percentile_ms(sender_s, 95),
        "sender_jpeg_encode_ms": float(np.mean(encode_s) * 1e3),
        "sender_mavlink_pack_ms": float(np.mean(group_s) * 1e3),
        "receiver_ms_per_frame": receiver_ms,
        "receiver_p50_ms": _percentile_ms(receive_s, 50),
        "receiver_p95_ms": _percentile_ms(receive_s, 95),
        "receiver_jpeg_decode_ms": float(np.mean(decode_s) * 1e3),
        "receiver_parse_reassemble_ms": receiver_ms - float(np.mean(decode_s) * 1e3),
        "receiver_per_packet_ms": float(np.mean(packet_cpu_s) * 1e3),
        "receiver_per_packet_parse_reassemble_ms": float(
            (np.mean(packet_cpu_s) - np.mean(decode_cpu_s)) * 1e3),
        "receiver_frames_per_packet_reassembled": float(per_packet.stats.frames_completed),
        "sender_core_fraction_at_30fps": sender_ms * FPS / 1e3,
        "receiver_core_fraction_at_30fps": receiver_ms * FPS / 1e3,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=300, help="frames to send (default 300)")
    parser.add_argument("--quality", type=int, default=75, help="JPEG quality 1..100")
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--json", action="store_true", help="last line: one JSON object")
    args = parser.parse_args(argv)
    if args.frames < 1:
        parser.error("--frames must be >= 1")
    if not 1 <= args.quality <= 100:
        parser.error("--quality must be in 1..100")
    figures = run(args.frames, args.quality, args.width, args.height)
    print(f"one {args.width}x{args.height} camera, JPEG q{args.quality}, {args.frames} frames")
    print(f"  JPEG {figures['jpeg_bytes_per_frame'] / 1024:.1f} KiB/frame, "
          f"{figures['packets_per_frame']:.1f} MAVLink packets/frame, "
          f"{figures['link_rate_mbit_s_at_30fps']:.2f} Mbit/s at 30 fps")  # fmt: skip
    f = figures
    print(f"  sender   {f['sender_ms_per_frame']:.2f} ms/frame "
          f"(p50 {f['sender_p50_ms']:.2f}, p95 {f['sender_p95_ms']:.2f}; "
          f"encode {f['sender_jpeg_encode_ms']:.2f}, pack {f['sender_mavlink_pack_ms']:.2f}) "
          f"-> {100 * f['sender_core_fraction_at_30fps']:.1f} % of a core at 30 fps")  # fmt: skip
    print(f"  receiver {f['receiver_ms_per_frame']:.2f} ms/frame "
          f"(p50 {f['receiver_p50_ms']:.2f}, p95 {f['receiver_p95_ms']:.2f}; "
          f"decode {f['receiver_jpeg_decode_ms']:.2f}, "
          f"parse+reassemble {f['receiver_parse_reassemble_ms']:.2f}) "
          f"-> {100 * f['receiver_core_fraction_at_30fps']:.1f} % of a core at 30 fps")  # fmt: skip
    print(f"  receiver, packet by packet {f['receiver_per_packet_ms']:.2f} ms/frame CPU "
          f"(parse+reassemble {f['receiver_per_packet_parse_reassemble_ms']:.2f})")
    print(f"  frames reassembled: {figures['frames_reassembled']:.0f}/{figures['frames']:.0f}")
    if args.json:
        print(json.dumps(figures, sort_keys=True))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
