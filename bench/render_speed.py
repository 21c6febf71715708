"""Frames per second of the SITL camera renderer, JPEG encoding included.

Renders the front camera (forward, level) and the side camera (out of the right wing,
30 deg down, seed 4.2) at 640x480 and 1280x720 (the image only, as the video path
needs it: no mask) over a scene of a few obstacles, a ground target and a 5 x 5 random
city, along a short straight flight with some roll.
Prints one line per case (median fps, p95 and best frame time) and, with --json, one
JSON object on the last line.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from sitl.city import CitySpec, generate_city
from sitl.render import CameraRenderer, RenderOptions
from sitl.video_sender import encode_jpeg
from sitl.world import Box, Cylinder, Target, World
from vision.camera import CameraSpec


def scene() -> World:
    obstacles = (
        Cylinder(120.0, 10.0, 5.0, 60.0, color="red"),
        Cylinder(160.0, -25.0, 4.0, 50.0, color="red"),
        Box(200.0, 0.0, 10.0, 60.0, 0.0, 8.0, base_m=15.0, color="white"),
    )
    city = generate_city(CitySpec(origin_north_m=260.0, origin_east_m=-100.0, seed=1))
    return World(obstacles=obstacles + city, targets=(Target(80.0, 60.0, 4.0),))


def run(frames: int) -> dict[str, float]:
    world = scene()
    out: dict[str, float] = {}
    cameras = {
        "front": (0.0, 0.0),
        "side": (math.pi / 2, math.radians(30.0)),
    }
    for size in ((640, 480), (1280, 720)):
        for name, (azimuth, depression) in cameras.items():
            spec = CameraSpec(size[0], size[1], math.radians(60.0), azimuth, depression)
            renderer = CameraRenderer(world, spec, RenderOptions(noise_std=2.0))
            times = []
            for k in range(frames):
                pos = np.array([2.0 * k, 0.0, -30.0])
                t0 = time.perf_counter()
                frame = renderer.render(pos, 0.2 * math.sin(0.1 * k), -0.05, 0.1, k / 15.0,
                                        with_mask=False)
                encode_jpeg(frame.image_bgr, 80)
                times.append(time.perf_counter() - t0)
            ms = 1000.0 * np.asarray(times[2:])
            key = f"{name}_{size[0]}x{size[1]}"
            out[f"{key}_fps"] = round(1000.0 / float(np.median(ms)), 1)
            out[f"{key}_p95_ms"] = round(float(np.percentile(ms, 95)), 2)
            # The fastest frame estimates the cost on an idle machine (the CI box is shared).
            out[f"{key}_best_ms"] = round(float(ms.min()), 2)
            print(f"{key}: {out[f'{key}_fps']} fps (median), p95 {out[f'{key}_p95_ms']} ms, "
                  f"best {out[f'{key}_best_ms']} ms")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    figures = run(args.frames)
    if args.json:
        print(json.dumps(figures))


if __name__ == "__main__":
    main()
