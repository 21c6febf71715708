"""One avoidance flight with the daemon's Pipeline in the loop, in one process, over MAVLink bytes.

What runs (the same pieces as `gcs fly`, without sockets and subprocesses, so that a 100-run
sweep fits on two cores):

    Simulation (6-DOF or kinematic, scenario wind and gusts)
      -> MavlinkVehicle (the SITL's MAVLink layer, over a LoopbackConnection: packed bytes)
      -> pymavlink parser -> gcs.pipeline.Pipeline (telemetry, video receiver, vision, OOSM-EKF,
         the behaviour, clamps, ModeManager) -> packed replies -> the vehicle's parser;
    CameraRenderer (sitl.render, the scenario's [camera.front], pixel noise) -> JPEG ->
      VideoSender's CAMERA_IMAGE_CAPTURED + ENCAPSULATED_DATA packets, held back by
      [link] video_delay_s (and dropped with probability frame_drop) before the pipeline
      receives them.

Every byte the pipeline sees is MAVLink the SITL produced; the mode switches go through
DO_SET_MODE and the HEARTBEAT. The clock is the simulation's; loop latency is measured on
the wall clock (time.perf_counter) from the arrival of a frame to the setpoint it caused.

Truth (for the report): the aircraft's state every step, and the world's exact geometry:
collided (sphere of half the wing span against every obstacle), min_clearance_m (of that
sphere: 0 at contact), min_altitude_m, non-finite numbers sent, the true
range/bearing of the obstacle each estimate refers to (range_rmse_m, bearing_rmse_rad).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

from flighttest.estimate_truth import estimate_consistency
from flighttest.scenario import FlightScenario as Scenario
from gcs.behaviours import create_behaviour
from gcs.config_schema import GcsConfig
from gcs.link import DEFAULT_MESSAGE_RATES_HZ, LIMIT_PARAMETERS
from gcs.pipeline import Pipeline, PipelineConfig, VisionConfig
from gcs.video_receiver import MavlinkVideoParser
from sitl.link_model import LinkConfig
from sitl.mavlink_transport import LoopbackConnection
from sitl.mavlink_vehicle import MavlinkVehicle
from sitl.render import CameraRenderer, RenderOptions
from sitl.report import waypoint_passes
from sitl.simulation import Simulation
from sitl.video_sender import VideoSender
from sitl.world import World
from sitl.world_config import CameraConfig
from wireformat.video import FRONT_CAMERA, SIDE_CAMERA, CameraStream

AIRCRAFT_RADIUS_M = 1.5
"""Half the Aerosonde's 2.9 m span: the sphere the collision test uses."""


GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = 190


@dataclass(frozen=True)
class FlightResult:
    """The figures of one flight (the report's keys) and the truth arrays behind the plots."""

    report: dict[str, Any]
    truth: dict[str, np.ndarray]
    estimates: np.ndarray


def _camera(scenario: Scenario) -> tuple[CameraConfig, CameraStream]:
    """The camera the ground station processes: [camera.front], or [camera.side] when it is
    the only one enabled (the target tracker's)."""
    cams = scenario.camera
    if cams is not None and not cams.front.enabled and cams.side.enabled:
        return cams.side, SIDE_CAMERA
    if cams is None or not cams.front.enabled:
        raise ValueError("scenario has no enabled [camera.front]: the avoidance needs it")
    return cams.front, FRONT_CAMERA


def _pack(parser: Any, msg: Any) -> bytes:
    return bytes(msg.pack(parser))


@dataclass(frozen=True)
class SafetyCriteria:
    """What makes a flight a success (issue 16): the aircraft's sphere keeps at least
    required_clearance_m from every obstacle, its altitude never goes below ground_floor_m,
    it reaches waypoints_due waypoints, sends no non-finite number, and its estimator stays
    consistent (range RMSE <= max_range_rmse_m, bearing RMSE <= max_bearing_rmse_rad, mean
    NEES <= max_nees against the associated posts).

    The estimator limits flag divergence, not imperfection: a diverged or mis-associated
    track (issue 16: 177 m and 0.2 rad) is far beyond them, while good flights measure 3-5 m,
    0.02-0.06 rad and a NEES of about 20 (the filter is over-confident by about ten times
    against the 2 of a consistent one: a known weakness, reported per run as nees_mean)."""

    required_clearance_m: float = 4.0
    ground_floor_m: float = 10.0
    waypoints_due: int = 0
    max_range_rmse_m: float = 25.0
    max_bearing_rmse_rad: float = 0.1
    max_nees: float = 200.0


def failure_causes(report: dict[str, Any], criteria: SafetyCriteria) -> list[str]:
    """Why a flight's report fails `criteria`, one phrase a cause; [] for a success."""
    causes = []
    if report.get("collided"):
        causes.append(f"collision at {report.get('collided_at_s')} s")
    clearance = report.get("min_clearance_m")
    if clearance is not None and clearance < criteria.required_clearance_m:
        causes.append(f"clearance {clearance:.2f} m < required "
                      f"{criteria.required_clearance_m:.2f} m")
    altitude = report.get("min_altitude_m")
    if altitude is not None and altitude < criteria.ground_floor_m:
        causes.append(f"altitude {altitude:.1f} m below the floor {criteria.ground_floor_m} m")
    if report.get("waypoints_reached", 0) < criteria.waypoints_due:
        causes.append(f"{report.get('waypoints_reached')} of {criteria.waypoints_due} "
                      "waypoints reached")
    if report.get("nonfinite_values_sent", 0):
        causes.append(f"{report['nonfinite_values_sent']} non-finite values sent")
    rr, br, nees = (report.get(k) for k in ("range_rmse_m", "bearing_rmse_rad", "nees_mean"))
    if rr is not None and rr > criteria.max_range_rmse_m:
        causes.append(f"estimate diverged: range RMSE {rr:.1f} m > {criteria.max_range_rmse_m}")
    if br is not None and br > criteria.max_bearing_rmse_rad:
        causes.append(f"estimate diverged: bearing RMSE {br:.3f} rad > "
                      f"{criteria.max_bearing_rmse_rad}")
    if nees is not None and nees > criteria.max_nees:
        causes.append(f"estimator inconsistent: mean NEES {nees:.0f} > {criteria.max_nees:.0f}")
    return causes


def _nonfinite_values(msg: Any) -> int:
    """How many numbers of one outgoing MAVLink message are NaN or infinite."""
    count = 0
    for name in msg.get_fieldnames():
        value = getattr(msg, name)
        values = value if isinstance(value, list | tuple) else [value]
        count += sum(1 for v in values if isinstance(v, float) and not math.isfinite(v))
    return count


def sphere_truth(world: World, position_ned: np.ndarray, radius_m: float) -> tuple[float, bool]:
    """(clearance, collided) of a sphere at `position_ned`: the clearance of its surface to
    the nearest obstacle as the SITL reports it (sitl.sensor_streams; +inf without
    obstacles) and `world.collides(position_ned, radius_m)`, from one distance evaluation:
    a sphere collides when its centre's obstacle distance or height is below its radius."""
    centre_m = float(world.clearance_m(position_ned)[0]) if world.obstacles else math.inf
    collided = (centre_m < radius_m
                or float(world.height_above_ground_m(position_ned)[0]) < radius_m)
    return (centre_m - radius_m if world.obstacles else math.inf), collided


def fly_in_process(scenario: Scenario, duration_s: float | None = None,
                   report_dir: Path | None = None, plots: bool = True) -> FlightResult:
    """Fly `scenario` with its [gcs] behaviour in the loop (module docstring); the report.

    ValueError for a scenario that cannot be flown this way (no front camera, bad [gcs]).
    OpenCV runs on this thread alone during the flight (its setting is restored after):
    the flight draws, encodes and decodes one small frame at a time, where OpenCV's worker
    threads only add hand-offs (the same pixels, ~10-20 % less CPU per frame measured),
    and a sweep already keeps every core busy with one flight a worker process.
    """
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        return _fly(scenario, duration_s, report_dir, plots)
    finally:
        cv2.setNumThreads(threads)


def _fly(scenario: Scenario, duration_s: float | None, report_dir: Path | None,
         plots: bool) -> FlightResult:
    gcs = scenario.gcs if scenario.gcs is not None else GcsConfig()
    behaviour = create_behaviour(gcs)
    cam, stream = _camera(scenario)
    spec = cam.to_spec()
    world = scenario.world()
    sim = Simulation.from_scenario(scenario)
    vehicle = MavlinkVehicle(sim, endpoint_links=[LinkConfig()], boot_unix_usec=0)
    conn = LoopbackConnection("gcs")
    vehicle.add_connection(conn)
    vision = VisionConfig(camera_id=stream.camera_id, width_px=cam.width_px,
                          height_px=cam.height_px, hfov_deg=cam.hfov_deg,
                          azimuth_deg=cam.azimuth_deg, depression_deg=cam.depression_deg)
    pipeline = Pipeline(PipelineConfig(setpoint_rate_hz=gcs.setpoint_rate_hz, vision=vision),
                        behaviour)
    mission_downloaded = getattr(behaviour, "mission_downloaded", None)
    if callable(mission_downloaded):
        # What the daemon's mission download hands over (gcs.daemon), without the link.
        from flighttest.laser_flight import home_item
        from sitl.mavlink_mission import wire_from_item
        from sitl.mavlink_vehicle import DEFAULT_ORIGIN

        mission_downloaded([home_item(sim), *(wire_from_item(i, DEFAULT_ORIGIN)
                                              for i in sim.mission.items)])
    gcs_mav = mav.MAVLink(None, srcSystem=GCS_SYSTEM_ID, srcComponent=GCS_COMPONENT_ID)
    gcs_parser = MavlinkVideoParser(None, srcSystem=GCS_SYSTEM_ID, srcComponent=GCS_COMPONENT_ID)
    gcs_parser.robust_parsing = True
    for name, rate in DEFAULT_MESSAGE_RATES_HZ.items():
        msg_id = getattr(mav, f"MAVLINK_MSG_ID_{name}")
        conn.inject(_pack(gcs_mav, mav.MAVLink_command_long_message(
            1, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, 1e6 / rate, 0, 0, 0, 0, 0)))
    for name in LIMIT_PARAMETERS:
        conn.inject(_pack(gcs_mav, mav.MAVLink_param_request_read_message(
            1, 1, name.encode("ascii"), -1)))

    renderer = CameraRenderer(world, spec, RenderOptions(noise_std=cam.noise,
                                                         seed=scenario.seed))
    sender = VideoSender(dataclasses.replace(stream, jpeg_quality=cam.jpeg_quality))
    rng = np.random.default_rng(scenario.seed + 7919)
    frame_period = 1.0 / cam.fps
    next_frame_s = 0.0
    video: deque[tuple[float, list[bytes]]] = deque()
    delay_s = scenario.link.video_delay_s
    jitter_s = scenario.link.video_jitter_s

    end_s = scenario.duration_s if duration_s is None else duration_s
    steps = round(end_s / sim.control_period_s)
    cols: dict[str, list[float]] = {k: [] for k in ("time_s", "north_m", "east_m", "altitude_m",
                                                    "yaw_rad", "roll_rad", "clearance_m")}
    collided = False
    collided_at: float | None = None
    wall0 = time.perf_counter()
    # Wall time from a frame's arrival (its packets) to the pipeline's answer: decode,
    # segmentation, tracking, the law and the setpoint, i.e. the ground station's loop.
    frame_loop_s: list[float] = []
    nonfinite = 0
    # The camera frame at the closest approach so far (a snapshot for the report folder).
    last_image: np.ndarray | None = None
    snapshot: np.ndarray | None = None
    snapshot_clearance = math.inf

    def deliver(chunks: list[bytes]) -> None:
        for chunk in chunks:
            for msg in gcs_parser.parse_buffer(chunk) or []:
                if isinstance(msg, mav.MAVLink_bad_data):
                    continue
                replies = pipeline.on_message(msg, time.perf_counter())
                if replies:
                    nonlocal nonfinite
                    nonfinite += sum(_nonfinite_values(r) for r in replies)
                    for reply in replies:
                        conn.inject(_pack(gcs_mav, reply))
                    pipeline.note_sent(replies, time.perf_counter())

    for _ in range(steps):
        sim.step()
        vehicle.service()
        now = sim.time_s
        s = sim.state
        pos = np.array([float(s.north_m[0]), float(s.east_m[0]), float(s.down_m[0])])
        if now + 1e-9 >= next_frame_s:
            next_frame_s += frame_period
            if not rng.random() < scenario.link.frame_drop:
                frame = renderer.render(pos, float(s.roll_rad[0]), float(s.pitch_rad[0]),
                                        float(s.yaw_rad[0]), now, with_mask=False)
                packets = sender.frame_packets(
                    frame.image_bgr, sim.time_boot_ms, pos[0], pos[1], pos[2],
                    float(s.roll_rad[0]), float(s.pitch_rad[0]), float(s.yaw_rad[0]),
                    vehicle.origin)
                late = delay_s + (float(rng.uniform(0.0, jitter_s)) if jitter_s > 0.0 else 0.0)
                video.append((now + late, packets))
                if report_dir is not None:
                    last_image = frame.image_bgr
        if video and len(video) > 1 and video[-1][0] < video[-2][0]:
            # Jitter reorders nothing: the radio is a FIFO (sitl.link_model preserve_order).
            video[-1] = (video[-2][0], video[-1][1])
        deliver(conn.take())
        while video and video[0][0] <= now + 1e-9:
            t0 = time.perf_counter()
            deliver(video.popleft()[1])
            frame_loop_s.append(time.perf_counter() - t0)
        clearance, hit = sphere_truth(world, pos, AIRCRAFT_RADIUS_M)
        if clearance < snapshot_clearance and last_image is not None:
            snapshot_clearance, snapshot = clearance, last_image
        for key, value in (("time_s", now), ("north_m", pos[0]), ("east_m", pos[1]),
                           ("altitude_m", -pos[2]), ("yaw_rad", float(s.yaw_rad[0])),
                           ("roll_rad", float(s.roll_rad[0])), ("clearance_m", clearance)):
            cols[key].append(float(value))
        if hit:
            collided, collided_at = True, now
            break
    wall = time.perf_counter() - wall0
    truth = {k: np.asarray(v) for k, v in cols.items()}
    brep = behaviour.report()
    estimates = np.asarray(brep.pop("estimates", []), dtype=float)
    estimates = estimates.reshape(-1, estimates.shape[1] if estimates.ndim == 2 else 3)
    consistency = estimate_consistency(estimates, truth, world)
    range_rmse, bearing_rmse = consistency.range_rmse_m, consistency.bearing_rmse_rad
    visited = {p.index for p in sim.passes}
    n_items = len(sim.mission.items)
    report: dict[str, Any] = {
        "scenario": scenario.name,
        "flight": "in-process: Simulation + MavlinkVehicle + Pipeline over MAVLink bytes",
        "duration_s": sim.time_s,
        "wall_time_s": wall,
        "collided": collided,
        "collided_at_s": collided_at,
        "min_clearance_m": (float(np.min(truth["clearance_m"]))
                            if truth["clearance_m"].size and world.obstacles else None),
        "min_altitude_m": (float(np.min(truth["altitude_m"])) if truth["altitude_m"].size
                           else None),
        "aircraft_radius_m": AIRCRAFT_RADIUS_M,
        "waypoints_reached": sim.waypoints_reached,
        "waypoint_passes": waypoint_passes(sim),
        "mission_completed": len(visited) >= n_items,
        "avoidance_events": brep.get("avoidance_events", []),
        "range_rmse_m": range_rmse,
        "bearing_rmse_rad": bearing_rmse,
        "nees_mean": consistency.nees_mean,
        "nonfinite_values_sent": nonfinite,
        "setpoint_rate_hz": pipeline.setpoint_rate_hz(),
        "loop_latency_ms_p99": (float(np.percentile(frame_loop_s, 99) * 1e3)
                                if frame_loop_s else None),
        "setpoints_sent": pipeline.stats.setpoints_sent,
        "frames_processed": pipeline.stats.frames_processed,
        "mode_switches": pipeline.mode_events(),
        "behaviour_report": brep,
    }
    if report_dir is not None:
        report_dir.mkdir(parents=True, exist_ok=True)
        from wireformat.report_json import report_json

        (report_dir / "report.json").write_text(report_json(report), encoding="utf-8")
        if snapshot is not None:
            cv2.imwrite(str(report_dir / "camera_closest_approach.png"), snapshot)
        if plots:
            from flighttest.avoidance_plots import (
                plot_altitude_profile,
                plot_estimates,
                plot_ground_track,
            )

            plot_ground_track(truth, scenario, world, report, report_dir / "ground_track.png")
            plot_estimates(estimates, truth, world, report_dir / "estimates.png")
            plot_altitude_profile(truth, world, report_dir / "altitude_profile.png")
    return FlightResult(report, truth, estimates)


def mission_completed(report: dict[str, Any]) -> bool:
    """A flight's success: no collision and every mission item reached."""
    return not report["collided"] and bool(report["mission_completed"])
