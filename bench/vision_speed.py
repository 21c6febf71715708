"""Vision pipeline speed: colour segmentation frames per second and OOSM-EKF cost.

* segmentation (HSV threshold + opening + connected components + blob extraction) on a
  synthetic frame with three red obstacles, single OpenCV thread, at 640x480 and 1280x720;
* the daemon's vision path, gcs.pipeline.VisionStage.process, on JPEG round-tripped SITL
  renders of a red cylinder (the frames of bench/loop_latency.py), single OpenCV thread;
* the exact pixel-to-bearing geometry (vision.geometry.bearing_elevation_from_pixels) of a
  blob of 150 lit pixels, the call a sweep flight makes per segmented blob;
* EKF predict + update of the functional core (one inertial step and one camera update);
* OOSM-EKF cost of one fused measurement that is as old as the window allows, for windows
  of 10, 33 and 100 inertial samples: restore + update + replay of the whole window; the
  33-sample figure side by side with the same OOSM filter on filterpy's predict / update
  (`RangeBearingEkf(use_filterpy=True)`), interleaved, medians of 7 rounds (target <= 100 us).

Times are process CPU time (time.process_time), not wall time: the machine is shared, and a
descheduled process's wall time measures the other processes, not this code. OpenCV runs
single-threaded here, so its CPU time is its latency.

    .venv/bin/python bench/vision_speed.py [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time

import cv2
import numpy as np

from vision.camera import CameraSpec
from vision.geometry import bearing_elevation_from_pixels
from vision.messages import BearingMeasurement, InertialSample
from vision.oosm import OosmConfig, OosmEkf
from vision.range_bearing_ekf import RangeBearingEkf, RelativeModel
from vision.segmentation import segment


def synthetic_frame(width: int, height: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = np.empty((height, width, 3), dtype=np.uint8)
    img[: height // 2] = (190, 170, 150)
    ground = rng.normal(0, 12, (height - height // 2, width, 3)) + np.array([50, 120, 80])
    img[height // 2 :] = np.clip(ground, 0, 255).astype(np.uint8)
    for frac, w in ((0.25, 0.05), (0.5, 0.08), (0.8, 0.03)):
        x0 = int(frac * width)
        cv2.rectangle(img, (x0, int(0.2 * height)), (x0 + int(w * width), int(0.8 * height)),
                      (30, 30, 200), -1)
    return img


def segmentation_fps(width: int, height: int, batches: int = 7, per_batch: int = 20) -> float:
    """Frames per second of the best batch (the machine is shared: the best is the least
    disturbed measurement of the code's own cost)."""
    frame = synthetic_frame(width, height)
    segment(frame)
    best = math.inf
    for _ in range(batches):
        start = time.process_time()
        for _ in range(per_batch):
            segment(frame)
        best = min(best, (time.process_time() - start) / per_batch)
    return 1.0 / best


def daemon_vision_frames(width: int = 640, height: int = 480) -> list[np.ndarray]:
    """JPEG round-tripped SITL renders of a red cylinder 40-70 m ahead under a little roll and
    pitch: the frames the daemon's VisionStage sees in bench/loop_latency.py."""
    from sitl.render import CameraRenderer
    from sitl.world import Cylinder, World
    from vision.camera import CameraSpec

    spec = CameraSpec(width, height, math.radians(60.0), 0.0, 0.0)
    renderer = CameraRenderer(World(obstacles=(Cylinder(110.0, 10.0, 5.0, 60.0),)), spec)
    frames = []
    for north in (40.0, 55.0, 70.0):
        image = renderer.render(np.array([north, 0.0, -30.0]), 0.05, 0.02, 0.0,
                                with_mask=False).image_bgr
        _, jpeg = cv2.imencode(".jpg", image)
        frames.append(np.asarray(cv2.imdecode(jpeg, cv2.IMREAD_COLOR), dtype=np.uint8))
    return frames


def vision_stage_ms(batches: int = 7, per_batch: int = 30) -> float:
    """CPU ms per frame of the daemon's vision path, gcs.pipeline.VisionStage.process
    (segmentation of the largest red patch + its edge bearings), best batch."""
    from gcs.pipeline import VisionConfig, VisionStage
    from gcs.video_receiver import CapturePosition, ReceivedFrame

    stage = VisionStage(VisionConfig(object_radius_m=5.0))
    frames = [ReceivedFrame(1, 100, 1, k, 1000 * k, CapturePosition(0.0, 0.0, 30.0, 30.0),
                            np.array([1.0, 0.0, 0.0, 0.0]), image, b"", 0.0)
              for k, image in enumerate(daemon_vision_frames())]
    for frame in frames:
        if stage.process(frame) is None:
            raise RuntimeError("the bench frame has no detection")
    best = math.inf
    for _ in range(batches):
        start = time.process_time()
        for k in range(per_batch):
            stage.process(frames[k % len(frames)])
        best = min(best, (time.process_time() - start) / per_batch)
    return best * 1e3


def bearing_geometry_us(pixels: int = 150, repeats: int = 400, batches: int = 7) -> float:
    """Best per-call CPU time of bearing_elevation_from_pixels on a blob of `pixels` pixels
    of a 320x240 sweep camera, rolled and pitched."""
    spec = CameraSpec(320, 240, math.radians(60.0))
    rng = np.random.default_rng(5)
    uv = np.column_stack([rng.integers(140, 180, pixels), rng.integers(60, 200, pixels)])
    uv = uv.astype(np.float64)
    best = math.inf
    for _ in range(batches):
        start = time.process_time()
        for _ in range(repeats):
            bearing_elevation_from_pixels(spec, uv, 0.3, 0.05)
        best = min(best, (time.process_time() - start) / repeats)
    return best * 1e6


def ekf_step_us(repeats: int = 500, batches: int = 7) -> float:
    ekf = RangeBearingEkf(RelativeModel(object_radius_m=2.0))
    x, p = np.array([60.0, 0.1]), np.diag([4.0, 1e-4])
    u = InertialSample(0.0, 13.0, 0.1)
    z = BearingMeasurement(0.0, 0.1, 0.002, bearing_rate_radps=0.01, size_rad=0.067)
    best = math.inf
    for _ in range(batches):
        start = time.process_time()
        for _ in range(repeats):
            xp, pp = ekf.predict(x, p, u, 1 / 30)
            ekf.update(xp, pp, z, u)
        best = min(best, (time.process_time() - start) / repeats)
    return best * 1e6


def oosm_fuse_us(window: int, repeats: int = 40, use_filterpy: bool = False) -> float:
    """Median cost of fusing one measurement captured just inside the window's start
    (use_filterpy: the same filter on filterpy's predict / update, the reference)."""
    dt = 1 / 30
    ekf = RangeBearingEkf(RelativeModel(object_radius_m=2.0), use_filterpy=use_filterpy)
    costs: list[float] = []
    for r in range(repeats):
        f = OosmEkf(ekf, OosmConfig(window_samples=window, lost_after_s=1e3,
                                    max_abs_bearing_rad=1.5))
        f.add_inertial(InertialSample(0.0, 13.0, 0.05))
        f.add_measurement(BearingMeasurement(0.001, 0.05, 0.002, size_rad=0.02))
        for k in range(1, window + 1):
            f.add_inertial(InertialSample(k * dt, 13.0, 0.05, heading_rad=0.01 * k))
        # Captured between the first two snapshots still in the window: replays it all.
        z = BearingMeasurement((2 + 0.5) * dt + 1e-9 * r, 0.05, 0.002, size_rad=0.02)
        start = time.process_time()
        f.add_measurement(z)
        costs.append(time.process_time() - start)
    return float(np.median(costs)) * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    fps_vga = segmentation_fps(640, 480)
    fps_hd = segmentation_fps(1280, 720)
    stage_ms = vision_stage_ms()
    step = ekf_step_us()
    geometry = bearing_geometry_us()
    oosm = {w: oosm_fuse_us(w) for w in (10, 33, 100)}
    # The replay of 33 samples against filterpy's, side by side and interleaved (the machine
    # is shared): medians of 7 rounds of 100 fused measurements each.
    rounds = [(oosm_fuse_us(33, 100), oosm_fuse_us(33, 100, use_filterpy=True))
              for _ in range(7)]
    oosm[33] = statistics.median(r[0] for r in rounds)
    oosm_filterpy = statistics.median(r[1] for r in rounds)
    oosm_ratio = statistics.median(r[0] / r[1] for r in rounds)
    print(f"segmentation 640x480:  {fps_vga:8.1f} fps (1 thread; reference ~490 fps)")
    print(f"segmentation 1280x720: {fps_hd:8.1f} fps (1 thread)")
    print(f"daemon VisionStage:    {stage_ms:8.3f} ms per 640x480 frame (1 thread)")
    print(f"EKF predict + update:  {step:8.1f} us (reference ~23 us)")
    print(f"bearing geometry:      {geometry:8.1f} us per blob of 150 pixels")
    for w, us in oosm.items():
        print(f"OOSM fuse, window {w:3d}: {us:8.1f} us per fused measurement "
              f"({us / w:5.1f} us per replayed sample)")
    print(f"OOSM fuse, window  33, filterpy: {oosm_filterpy:8.1f} us (ratio {oosm_ratio:.2f})")
    if args.json:
        print(json.dumps({
            "segmentation_fps_640x480": fps_vga,
            "segmentation_fps_1280x720": fps_hd,
            "vision_stage_ms_640x480": stage_ms,
            "ekf_predict_update_us": step,
            "bearing_geometry_us_150px": geometry,
            "oosm_fuse_us": {str(w): us for w, us in oosm.items()},
            "oosm_fuse_us_per_sample_w33": oosm[33] / 33,
            "oosm_fuse_us_w33_filterpy": oosm_filterpy,
            "oosm_w33_vs_filterpy": oosm_ratio,
        }))


if __name__ == "__main__":
    main()
