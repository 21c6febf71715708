"""Range/bearing estimation accuracy on the seed's single-obstacle approach (seed 3.5.1).

A kinematic aircraft (sitl.kinematic, seed eq 4.1-4.5) at Va = 13 m/s approaches a red
cylinder; a forward 640x480 camera (60 deg hfov) at 30 fps sees it. Each frame, the
cylinder's silhouette edges are projected through the shared camera model, quantised to
pixels and jittered by pixel noise; bearing = mean of the edge bearings, angular size = their
difference, bearing rate = difference of successive bearings. The single-obstacle law of seed
eq 3.10 (edge pushed to eta_d, engaged within 70 m) closes the loop on the estimate, so a bad
estimate bends the path, as in the seed. Three estimators, each in its own closed loop:

* no_delay: camera data fused when captured;
* delayed_uncompensated: data arrives 0.33 s late and is fused as if it were current;
* oosm: data arrives 0.33 s late and the OOSM-EKF fuses it at its capture time.

Errors (estimate - truth, at the aircraft's current time) are collected from 1 s after the
first detection while the obstacle is in view and farther than 2 R. Seed figures: 0.3 m /
0.02 rad, 1 m / 0.3 rad, 0.4 m / 0.1 rad.

With ``--render`` the measurements come instead from frames drawn by the SITL renderer
(sitl.render) and segmented (vision.segmentation -> vision.measurement): the whole pipeline.

    .venv/bin/python bench/estimation_accuracy.py [--runs 6] [--render] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import replace

import numpy as np

from gcs.progress import tracked
from sitl.aircraft import StabilisedCommand
from sitl.kinematic import KinematicBatch
from vision.camera import CameraSpec, project_points_ned
from vision.geometry import bearing_elevation_from_pixels, edge_from_centre
from vision.measurement import bearing_measurement_from_blob
from vision.messages import GRAVITY_MPS2, BearingMeasurement, InertialSample
from vision.oosm import OosmConfig, OosmEkf
from vision.range_bearing_ekf import NoiseModel, RangeBearingEkf, RelativeModel

SPEC = CameraSpec(640, 480, math.radians(60.0))
FPS = 30.0
DT = 1.0 / FPS
VA = 13.0
DELAY_S = 0.33
RADIUS_M = 5.0
PIXEL_NOISE_PX = 0.5
ETA_D = math.radians(20.0)
GAIN_K = 1.5
ENGAGE_RANGE_M = 70.0
ALTITUDE_M = 50.0
OBSTACLE_NE = np.array([120.0, 4.0])
BEARING_STD = 0.0015
RATE_STD = 0.08
SIZE_STD = 0.0025


def measure(state_n: float, state_e: float, roll: float, pitch: float, yaw: float,
            t: float, prev_bearing: float | None, rng: np.random.Generator
            ) -> BearingMeasurement | None:
    """Project the silhouette edges, quantise and jitter them, and form the measurement."""
    d = OBSTACLE_NE - np.array([state_n, state_e])
    rho = float(np.hypot(*d))
    if rho <= 2 * RADIUS_M:
        return None
    lam = math.atan2(d[1], d[0])
    delta = math.asin(RADIUS_M / rho)
    dist = math.sqrt(rho * rho - RADIUS_M * RADIUS_M)
    pos = np.array([state_n, state_e, -ALTITUDE_M])
    edges = np.array([[state_n + dist * math.cos(lam + s * delta),
                       state_e + dist * math.sin(lam + s * delta), -ALTITUDE_M]
                      for s in (-1.0, 1.0)])
    uv, depth = project_points_ned(SPEC, edges, pos, roll, pitch, yaw)
    if np.any(depth <= 0) or np.any(uv[:, 0] < 0) or np.any(uv[:, 0] > SPEC.width_px - 1):
        return None
    uv = np.rint(uv + rng.normal(0.0, PIXEL_NOISE_PX, uv.shape))
    bearings, _ = bearing_elevation_from_pixels(SPEC, uv, roll, pitch)
    eta = float(np.mean(bearings))
    size = float(bearings[1] - bearings[0])
    if size <= 0:
        return None
    rate = None if prev_bearing is None else (eta - prev_bearing) / DT
    return BearingMeasurement(t, eta, BEARING_STD, bearing_rate_radps=rate,
                              bearing_rate_std_radps=RATE_STD, size_rad=size,
                              size_std_rad=SIZE_STD)


class RenderedCamera:
    """Measurements from rendered, segmented frames of the same obstacle."""

    def __init__(self) -> None:
        from sitl.render import CameraRenderer
        from sitl.world import Cylinder, World

        world = World(obstacles=(Cylinder(north_m=float(OBSTACLE_NE[0]),
                                          east_m=float(OBSTACLE_NE[1]), radius_m=RADIUS_M,
                                          height_m=ALTITUDE_M + 40.0),))
        self.renderer = CameraRenderer(world, SPEC)

    def measure(self, n: float, e: float, roll: float, pitch: float, yaw: float, t: float,
                previous: BearingMeasurement | None) -> BearingMeasurement | None:
        from vision.segmentation import segment

        frame = self.renderer.render(np.array([n, e, -ALTITUDE_M]), roll, pitch, yaw,
                                     time_s=t, with_mask=False)
        blobs = segment(frame.image_bgr)
        if len(blobs) != 1 or blobs[0].left_col == 0 or blobs[0].right_col == SPEC.width_px - 1:
            return None  # not in view, or cut by the image border: edges unknown
        z = bearing_measurement_from_blob(SPEC, blobs[0], t, roll, pitch, previous)
        return replace(z, bearing_std_rad=BEARING_STD, bearing_rate_std_radps=RATE_STD,
                       size_std_rad=SIZE_STD)


def law_roll(range_m: float, bearing_rad: float) -> float:
    """Seed eq 3.10 on the left edge (eq 3.6-3.7): push it to eta_d, pass left of the obstacle."""
    if range_m > ENGAGE_RANGE_M or range_m <= RADIUS_M * 1.05:
        return 0.0
    rho_e, eta_e = edge_from_centre(range_m, bearing_rad, RADIUS_M)
    return math.atan(VA**2 / (GRAVITY_MPS2 * rho_e) * math.sin(eta_e)
                     + VA * GAIN_K / GRAVITY_MPS2 * (eta_e - ETA_D))


def run(
    variant: str, seed: int, duration_s: float = 12.0, camera: RenderedCamera | None = None
) -> tuple[list[float], list[float], float]:
    rng = np.random.default_rng(seed)
    ekf = RangeBearingEkf(RelativeModel(object_radius_m=RADIUS_M),
                          NoiseModel(range_psd_m2ps=0.05, bearing_psd_rad2ps=1e-5))
    filt = OosmEkf(ekf, OosmConfig(window_samples=33, lost_after_s=0.6,
                                   max_abs_bearing_rad=SPEC.hfov_rad / 2 + 0.1))
    ac = KinematicBatch(1, north_m=0.0, east_m=float(rng.normal(0, 1.0)), altitude_m=ALTITUDE_M,
                        yaw_rad=float(rng.normal(0, 0.02)), airspeed_mps=VA)
    queue: list[tuple[float, BearingMeasurement]] = []
    range_err: list[float] = []
    bearing_err: list[float] = []
    prev_bearing: float | None = None
    prev_z: BearingMeasurement | None = None
    first_seen: float | None = None
    closest = math.inf
    for k in range(int(duration_s * FPS)):
        t = k * DT
        s = ac.state
        n, e, roll, pitch, yaw = (float(s.north_m[0]), float(s.east_m[0]), float(s.roll_rad[0]),
                                  float(s.pitch_rad[0]), float(s.yaw_rad[0]))
        filt.add_inertial(InertialSample(t, float(s.airspeed_mps[0]), roll, heading_rad=yaw,
                                         pitch_rad=pitch))
        if camera is None:
            z = measure(n, e, roll, pitch, yaw, t, prev_bearing, rng)
        else:
            z = camera.measure(n, e, roll, pitch, yaw, t, prev_z)
        prev_bearing = None if z is None else z.bearing_rad
        prev_z = z
        if z is not None:
            first_seen = t if first_seen is None else first_seen
            queue.append((t + (0.0 if variant == "no_delay" else DELAY_S), z))
        due = [zq for arrival, zq in queue if arrival <= t + 1e-9]
        queue = [q for q in queue if q[0] > t + 1e-9]
        for zq in due:
            # Uncompensated: the stale measurement is taken as if captured now.
            filt.add_measurement(replace(zq, capture_time_s=t)
                                 if variant == "delayed_uncompensated" else zq)
        est = filt.estimate()
        d = OBSTACLE_NE - np.array([n, e])
        true_rho = float(np.hypot(*d))
        closest = min(closest, true_rho)
        true_eta = math.remainder(math.atan2(d[1], d[0]) - yaw, 2 * math.pi)
        in_view = abs(true_eta) < SPEC.hfov_rad / 2 and true_rho > 2 * RADIUS_M
        if est is not None and first_seen is not None and t - first_seen >= 1.0 and in_view:
            range_err.append(est.range_m - true_rho)
            bearing_err.append(math.remainder(est.bearing_rad - true_eta, 2 * math.pi))
        roll_cmd = 0.0 if est is None else law_roll(est.range_m, est.bearing_rad)
        ac.step(StabilisedCommand(np.array([roll_cmd]), np.array([0.0]), np.array([VA])),
                np.zeros((1, 3)), DT)
        if first_seen is not None and not in_view and true_rho < ENGAGE_RANGE_M:
            break
    return range_err, bearing_err, closest


def summarise(range_err: list[float], bearing_err: list[float], closest: list[float]
              ) -> dict[str, float]:
    r, b = np.abs(np.array(range_err)), np.abs(np.array(bearing_err))
    return {
        "range_rms_m": float(np.sqrt(np.mean(r**2))),
        "range_max_m": float(np.max(r)),
        "bearing_rms_rad": float(np.sqrt(np.mean(b**2))),
        "bearing_max_rad": float(np.max(b)),
        "samples": len(r),
        "closest_range_tracked_m": float(min(closest)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=6)
    parser.add_argument("--render", action="store_true",
                        help="measure on rendered, segmented frames (sitl.render)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    camera = RenderedCamera() if args.render else None
    results: dict[str, dict[str, float]] = {}
    for variant in ("no_delay", "delayed_uncompensated", "oosm"):
        re_all: list[float] = []
        be_all: list[float] = []
        closest: list[float] = []
        for seed in tracked(range(args.runs), args.runs, variant, args.json):
            re, be, near = run(variant, seed, camera=camera)
            re_all += re
            be_all += be
            closest.append(near)
        results[variant] = summarise(re_all, be_all, closest)
    ratio = results["oosm"]["range_rms_m"] / results["no_delay"]["range_rms_m"]
    bratio = results["oosm"]["bearing_rms_rad"] / results["no_delay"]["bearing_rms_rad"]
    seed_fig = {"no_delay": "0.3 m / 0.02 rad", "delayed_uncompensated": "1 m / 0.3 rad",
                "oosm": "0.4 m / 0.1 rad"}
    print(f"{'variant':24s} {'range rms':>10s} {'range max':>10s} {'brg rms':>9s} "
          f"{'brg max':>9s} {'closest':>9s}  seed (max)")
    for name, r in results.items():
        print(f"{name:24s} {r['range_rms_m']:9.3f}m {r['range_max_m']:9.3f}m "
              f"{r['bearing_rms_rad']:8.4f}r {r['bearing_max_rad']:8.4f}r "
              f"{r['closest_range_tracked_m']:8.2f}m  {seed_fig[name]}")
    print(f"oosm / no_delay RMS ratio: range {ratio:.2f}, bearing {bratio:.2f} (goal <= 1.5)")
    if args.json:
        out = dict(results)
        out["oosm_over_no_delay_rms"] = {"range": ratio, "bearing": bratio}
        print(json.dumps(out))


if __name__ == "__main__":
    main()
