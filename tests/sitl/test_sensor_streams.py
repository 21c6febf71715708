"""The sensor streams in the run loop: camera frames on the sim clock, the video link's delay
and drops, the laser as DISTANCE_SENSOR, collisions ending the run; and a real
`python -m sitl run --mavlink udpout:...` whose video a ground-station VideoReceiver
reassembles from both camera components."""

from __future__ import annotations

import json
import math
import os
import socket
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mav

from gcs.video_receiver import ReceivedFrame, VideoReceiver
from sitl import cli
from sitl.scenario import Scenario, parse_scenario
from sitl.sensor_streams import (
    SensorStreams,
    half_span_m,
    vehicle_attachments,
    with_telemetry_delay,
)
from sitl.simulation import Simulation
from sitl.truth_log import read_truth_log
from vision.frames import euler_from_quaternion, rotation_ned_from_body

REPO = Path(__file__).resolve().parents[2]
DT = 0.02


def scenario_text(*, duration_s: float = 3.0, fps: float = 10.0, side: bool = False,
                  video_delay_s: float = 0.3, frame_drop: float = 0.0,
                  obstacle_north_m: float | None = None, width_px: int = 64,
                  laser: bool = True, camera: bool = True) -> str:
    obstacle = "" if obstacle_north_m is None else f"""
[[obstacles]]
shape = "cylinder"
north_m = {obstacle_north_m}
east_m = 0.0
radius_m = 3.0
height_m = 80.0
"""
    cameras = "" if not camera else f"""
[camera.front]
width_px = {width_px}
height_px = {width_px * 3 // 4}
fps = {fps}
noise = 0.0

[camera.side]
enabled = {str(side).lower()}
width_px = {width_px}
height_px = {width_px * 3 // 4}
fps = {fps}
"""
    sections = f"""
name = "sensors"
duration_s = {duration_s}
seed = 4

[aircraft]
model = "kinematic"
airspeed_mps = 15.0
altitude_m = 40.0

[parameters]
AIRSPEED_MIN = 10.0

[[waypoints]]
north_m = 2000.0
east_m = 0.0
altitude_m = 40.0
{obstacle}
{cameras}
[link]
video_delay_s = {video_delay_s}
frame_drop = {frame_drop}
"""
    if laser:
        sections += "\n[laser]\nrate_hz = 3.0\nrange_m = 150.0\nnoise_m = 0.1\n"
    return sections


class PacketSink:
    """The ground end of the outlets: every packet and message with the sim time it left."""

    def __init__(self, sim: Simulation) -> None:
        self.sim = sim
        self.video: list[tuple[float, int, bytes]] = []
        self.telemetry: list[tuple[float, mav.MAVLink_message]] = []

    def send_video(self, packets: Sequence[bytes]) -> None:
        for p in packets:
            self.video.append((self.sim.time_s, self.sim.time_boot_ms, p))

    def send_telemetry(self, message: mav.MAVLink_message) -> None:
        self.telemetry.append((self.sim.time_s, message))


def fly(text: str) -> tuple[Scenario, Simulation, SensorStreams, PacketSink, bool]:
    scenario = parse_scenario(text)
    sim = Simulation.from_scenario(scenario)
    sink = PacketSink(sim)
    streams = SensorStreams(scenario.world(), scenario, video_outlet=sink,
                            telemetry_outlet=sink)
    streams.start(sim)
    completed = sim.run_until(scenario.duration_s)
    streams.stop(sim)
    return scenario, sim, streams, sink, completed


def decode(packets: Sequence[bytes]) -> list[mav.MAVLink_message]:
    parser = mav.MAVLink(None)
    out: list[mav.MAVLink_message] = []
    for p in packets:
        out.extend(parser.parse_buffer(p) or [])
    return out


def test_a_frame_is_captured_at_each_period_of_sim_time() -> None:
    fps, duration = 10.0, 3.0
    _, _, streams, _, completed = fly(scenario_text(duration_s=duration, fps=fps))
    assert completed
    (front,) = streams.cameras
    times = front.counters.capture_times_s
    # Steps run at k * DT from DT on: instant k / fps is captured by the first step at or
    # after it, so one frame per instant in [0, duration].
    assert len(times) == math.floor(duration * fps + 1e-9) + 1
    for k, t in enumerate(times):
        first_step_at_or_after = max(1, math.ceil(k / fps / DT - 1e-9)) * DT
        assert t == pytest.approx(first_step_at_or_after, abs=1e-9)
    assert front.counters.heartbeats == math.floor(duration) + 1


def test_delivery_is_capture_plus_video_delay_on_the_vehicle_clock() -> None:
    delay = 0.33
    _, _, streams, sink, _ = fly(scenario_text(duration_s=3.0, fps=10.0, video_delay_s=delay))
    captures = []
    for sent_s, sent_ms, packet in sink.video:
        for msg in decode([packet]):
            if msg.get_type() == "CAMERA_IMAGE_CAPTURED":
                captures.append((msg.time_boot_ms, sent_s, sent_ms))
    capture_s = streams.cameras[0].counters.capture_times_s
    # Every frame whose due time fell within the run was delivered, in order.
    due = [t for t in capture_s if t + delay <= 3.0 - DT]
    assert len(captures) >= len(due) > 20
    for (time_boot_ms, sent_s, sent_ms), t_capture in zip(captures, capture_s, strict=False):
        assert time_boot_ms == round(t_capture * 1000)
        # Sent at the first step at or after capture + delay.
        assert t_capture + delay - 1e-9 <= sent_s < t_capture + delay + DT - 1e-9
        assert delay * 1000 - 1 <= sent_ms - time_boot_ms < (delay + DT) * 1000 + 1


def test_frames_are_reassembled_on_the_ground_from_the_delivered_packets() -> None:
    _, _, streams, sink, _ = fly(scenario_text(duration_s=2.0, fps=10.0, side=True,
                                               video_delay_s=0.1))
    receiver = VideoReceiver()
    frames: list[ReceivedFrame] = []
    for sent_s, _, packet in sink.video:
        frames.extend(receiver.feed_bytes(packet, sent_s))
    by_comp = {c: [f for f in frames if f.compid == c] for c in (100, 101)}
    sent = {c.component_id: c.counters.frames_sent for c in streams.cameras}
    assert set(sent) == {100, 101}
    for comp, got in by_comp.items():
        # Frames due after the run's end are still in the link.
        assert sent[comp] - 2 <= len(got) <= sent[comp]
        assert [f.image_index for f in got] == list(range(len(got)))
        assert got[0].image.shape == (48, 64, 3)
    assert receiver.stats.frames_dropped == 0


def test_frame_drop_rate_is_within_statistical_tolerance() -> None:
    p = 0.2
    _, _, streams, sink, _ = fly(scenario_text(duration_s=20.0, fps=40.0, width_px=32,
                                               video_delay_s=0.0, frame_drop=p, laser=False))
    counters = streams.cameras[0].counters
    n = counters.frames_sent
    assert n == 801
    sigma = math.sqrt(n * p * (1 - p))
    assert abs(counters.frames_dropped - n * p) < 4 * sigma
    receiver = VideoReceiver()
    frames = [f for t, _, pkt in sink.video for f in receiver.feed_bytes(pkt, t)]
    # Whole frames are dropped, never parts: the ground gets exactly the others.
    assert len(frames) == n - counters.frames_dropped
    report = streams.report_figures()
    assert report["frames_sent"] == n and report["frames_dropped"] == counters.frames_dropped


def test_laser_is_sent_as_distance_sensor_at_its_rate() -> None:
    scenario, _, streams, sink, _ = fly(scenario_text(duration_s=4.0, obstacle_north_m=100.0,
                                                      camera=False))
    readings = [m for _, m in sink.telemetry if m.get_type() == "DISTANCE_SENSOR"]
    assert len(readings) == math.floor(4.0 * 3.0) + 1 == streams.figures.laser_samples
    assert all(m.orientation == mav.MAV_SENSOR_ROTATION_NONE for m in readings)
    assert all(m.min_distance == 20 and m.max_distance == 15000 for m in readings)
    assert all(m.covariance == 100 for m in readings)
    # The cylinder's face is 97 m ahead at the start; the aircraft closes at ~15 m/s.
    first = readings[0]
    assert first.signal_quality == 100
    assert abs(first.current_distance / 100 - (97.0 - 15.0 * DT)) < 1.0
    assert streams.figures.laser_returns == len(readings)
    assert scenario.laser is not None


def test_a_gimballed_laser_is_sent_as_custom_orientation_with_its_quaternion() -> None:
    """5 m/s from the west on a northbound leg: the aircraft crabs left and the gimbal holds
    the beam along the course, so each DISTANCE_SENSOR is MAV_SENSOR_ROTATION_CUSTOM with a
    unit quaternion whose beam, turned by the attitude, points along the ground course."""
    text = scenario_text(duration_s=4.0, obstacle_north_m=100.0, camera=False).replace(
        "noise_m = 0.1\n", 'noise_m = 0.1\nmount = "gimbal"\n')
    text += "\n[wind]\nspeed_mps = 5.0\nfrom_deg = 270.0\n"
    _, sim, streams, sink, _ = fly(text)
    readings = [m for _, m in sink.telemetry if m.get_type() == "DISTANCE_SENSOR"]
    assert len(readings) == streams.figures.laser_samples >= 12
    assert all(m.orientation == mav.MAV_SENSOR_ROTATION_CUSTOM for m in readings)
    last = decode([readings[-1].pack(mav.MAVLink(None, srcSystem=1, srcComponent=1))])[-1]
    q = np.array(last.quaternion, dtype=float)
    assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-6)
    s = sim.state
    crab = math.atan2(float(s.velocity_ned_mps[0][1]), float(s.velocity_ned_mps[0][0])) - \
        float(s.yaw_rad[0])
    assert crab > math.radians(10.0)  # heading left of the course into the wind
    beam = rotation_ned_from_body(float(s.roll_rad[0]), float(s.pitch_rad[0]),
                                  float(s.yaw_rad[0])) @ \
        rotation_ned_from_body(*euler_from_quaternion(q))[:, 0]
    v = s.velocity_ned_mps[0]
    course = math.atan2(float(v[1]), float(v[0]))
    # The message is of the last sample (up to 1/3 s before the state read here).
    assert beam[2] == pytest.approx(0.0, abs=0.02)
    assert abs(math.atan2(beam[1], beam[0]) - course) < math.radians(2.0)


def test_collision_ends_the_run_and_min_clearance_matches_the_truth_log(
        tmp_path: Path) -> None:
    path = tmp_path / "hit.toml"
    path.write_text(scenario_text(duration_s=30.0, obstacle_north_m=60.0, camera=False))
    report_dir = tmp_path / "report"
    status = cli.main(["run", "--scenario", str(path), "--speedup", "0",
                       "--report-dir", str(report_dir)])
    assert status == cli.EXIT_OK
    report = json.loads((report_dir / "report.json").read_text())
    assert report["collided"] is True and report["ended_by"] == "collision"
    assert report["duration_s"] < 30.0
    log = read_truth_log(report_dir / "truth.csv")
    scenario = parse_scenario(path.read_text())
    world = scenario.world()
    points = np.column_stack([log["north_m"], log["east_m"], log["down_m"]])
    radius = 1.4478
    clearance = world.clearance_m(points) - radius
    assert report["min_clearance_m"] == pytest.approx(float(clearance.min()), abs=1e-9)
    # The run stopped at the first step where the sphere touched the cylinder.
    assert clearance[-1] < 0.0 <= clearance[-2]
    assert report["collision_time_s"] == pytest.approx(float(log["time_s"][-1]))


def test_collision_sphere_is_half_the_aerosonde_span() -> None:
    sim = Simulation.from_scenario(parse_scenario(scenario_text(camera=False)))
    assert half_span_m(sim) == pytest.approx(2.8956 / 2)


def test_telemetry_delay_applies_to_endpoints_without_their_own() -> None:
    urls = with_telemetry_delay(["udpout:127.0.0.1:14550", "tcpin:127.0.0.1:5760?delay=0.5"],
                                0.2)
    assert [u.link.delay_s for u in urls] == [0.2, 0.5]
    assert [u.link.delay_s for u in with_telemetry_delay(["udpin:0.0.0.0:1"], 0.0)] == [0.0]


def test_without_sensor_sections_only_collisions_are_watched(tmp_path: Path) -> None:
    text = scenario_text(camera=False, laser=False)
    path = tmp_path / "plain.toml"
    path.write_text(text)
    sim = Simulation.from_scenario(parse_scenario(text))
    options = cli.RunOptions(scenario=path)
    (streams,) = vehicle_attachments(sim, options)
    assert isinstance(streams, SensorStreams)
    assert streams.cameras == [] and streams.laser is None


def test_city_example_loads_with_both_cameras_and_the_laser() -> None:
    from sitl.scenario import load_scenario

    city = load_scenario(REPO / "examples" / "city.toml")
    assert city.camera is not None and city.camera.front.enabled and city.camera.side.enabled
    assert city.laser is not None and city.laser.enabled
    assert len(city.world().obstacles) == city.city.blocks_north * city.city.blocks_east + 1
    single = load_scenario(REPO / "examples" / "single_obstacle_camera.toml")
    assert single.camera is not None and single.camera.front.fps == 30.0
    assert single.link.video_delay_s == 0.33


@pytest.mark.integration
@pytest.mark.timeout(90)
def test_sitl_process_streams_both_cameras_and_the_laser_over_udp(tmp_path: Path) -> None:
    scenario = tmp_path / "small.toml"
    scenario.write_text(scenario_text(duration_s=6.0, fps=8.0, side=True, width_px=96,
                                      video_delay_s=0.2, obstacle_north_m=150.0))
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.2)
    port = sock.getsockname()[1]
    report_dir = tmp_path / "report"
    proc = subprocess.Popen(
        [sys.executable, "-m", "sitl", "run", "--scenario", str(scenario), "--mavlink",
         f"udpout:127.0.0.1:{port}", "--speedup", "5", "--report-dir", str(report_dir)],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    receiver = VideoReceiver()
    parser = mav.MAVLink(None)
    parser.robust_parsing = True
    frames: list[ReceivedFrame] = []
    distances: list[mav.MAVLink_message] = []
    heartbeats: set[int] = set()
    try:
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline:
            try:
                data = sock.recv(65536)
            except TimeoutError:
                if proc.poll() is not None:
                    break
                continue
            now = time.monotonic()
            for msg in parser.parse_buffer(data) or []:
                kind = msg.get_type()
                if kind == "DISTANCE_SENSOR":
                    distances.append(msg)
                elif kind == "HEARTBEAT":
                    heartbeats.add(msg.get_srcComponent())
                frames.extend(receiver.feed(msg, now))
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        sock.close()
    assert proc.returncode == 0, proc.stderr.read() if proc.stderr else ""
    report = json.loads((report_dir / "report.json").read_text())
    for comp in (100, 101):
        got = [f for f in frames if f.compid == comp]
        assert len(got) >= 30, (comp, len(got))
        assert got[0].image.shape == (72, 96, 3)
    assert {1, 100, 101} <= heartbeats
    assert len(distances) >= 15
    assert report["frames_sent"] == report["cameras"]["front"]["frames_sent"] * 2
    assert report["collided"] is False
    assert (report_dir / "camera_front_0003.0s.png").exists()
    assert (report_dir / "camera_side_last.png").exists()
