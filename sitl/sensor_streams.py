"""The world and the onboard sensors in the `sitl run` loop: cameras, laser, collisions.

`SensorStreams` is an attachment (`sitl.cli.Attachment`) whose step hook, after every
simulation step, works on the *true* aircraft state:

* **cameras** ([camera.front], [camera.side]): when a frame is due at the camera's `fps` on
  the sim clock (`sitl.laser.RateSampler`: k / fps, no drift; the first step at or after
  each instant captures), it renders the frame from the true pose (`sitl.render`),
  JPEG-encodes it and builds the MAVLink group of docs/video-framing.md
  (CAMERA_IMAGE_CAPTURED with the capture `time_boot_ms`, handshake, chunks), packed with
  ONE `VideoSender.pack_all` call, and pushes it as one group into the *video link*, a
  `sitl.link_model.DelayLine` built from [link] video_delay_s, video_jitter_s, frame_drop
  and packet_loss. Each camera component (100 front, 101 side) also sends a HEARTBEAT at
  1 Hz, packed between its frames and carried by the same video link, so the camera's
  MAVLink sequence numbers stay consecutive on the wire. Packets leave the video link when
  due (capture + video_delay_s + U(0, video_jitter_s)) and are written to every
  ground-station connection of the MAVLink layer. The video link models a radio of its
  own: the telemetry links' `?delay=` / telemetry delay is not added on top of it.
  With no ``--mavlink`` link the frames are still rendered, encoded and pushed through the
  video link (so frames_sent counts them and the bench measures their cost); they are then
  discarded.
* **laser** ([laser]): a `sitl.laser.LaserRangefinder` sampled at its rate_hz, sent as
  DISTANCE_SENSOR by the autopilot component through the telemetry links (so telemetry
  delay applies): orientation MAV_SENSOR_ROTATION_NONE (forward, body x) for the fixed
  mount, MAV_SENSOR_ROTATION_CUSTOM with the gimbal's orientation in the body frame as the
  message's `quaternion` (w, x, y, z; zero for the fixed mount) for the gimbal, min / max /
  current distance in cm (`distance_sensor_fields`), covariance = noise variance in cm^2.
* **collisions**, every step: the aircraft is a sphere of half its wing span (Airframe
  b / 2) tested against the true geometry and the ground (`World.collides`; a ground
  start, `sitl.ground`, has the ground as its floor and tests obstacles only); the first
  contact asks the run loop to stop (`Simulation.request_stop("collision")`), so the report
  says ended_by = "collision" and collided = true. min_clearance_m is the smallest distance
  from that sphere to an obstacle surface over the run (negative: inside one).

`vehicle_attachments` is the `sitl.cli` attachment factory: the MAVLink server (with
[link] telemetry_delay_s applied to every endpoint that does not set its own ``?delay=``)
followed by the sensor streams that send through it.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import cv2
import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.aircraft import KinematicState
from sitl.airframe import Airframe
from sitl.laser import LaserRangefinder, LaserSpec, RateSampler, distance_sensor_fields
from sitl.link_model import DEFAULT_VIDEO_QUEUE_S, DelayLine, with_bandwidth
from sitl.link_model import LinkConfig as DelayLineConfig
from sitl.lockstep import Lockstep
from sitl.mavlink_server import MavlinkServer, ServeOptions
from sitl.mavlink_transport import parse_endpoint_url
from sitl.mavlink_vehicle_base import DEFAULT_ORIGIN
from sitl.render import CameraRenderer, RenderOptions
from sitl.rtp_stream import RtpJpegSender, parse_stream_url
from sitl.scenario import Scenario, load_scenario
from sitl.simulation import Simulation
from sitl.sixdof import SixDofBatch
from sitl.video_sender import VideoSender
from sitl.world import World
from sitl.world_config import CameraConfig, RadioLinkConfig
from vision.geodesy import GeodeticOrigin
from wireformat.signing import signing_key_of
from wireformat.video import FRONT_CAMERA, SIDE_CAMERA, CameraStream

UInt8Array = NDArray[np.uint8]

CAMERA_HEARTBEAT_HZ = 1.0
SNAPSHOT_FRACTIONS = (0.25, 0.5, 0.75)
"""Fractions of the planned duration at which each camera's frame is kept for the report."""

_COVARIANCE_UNKNOWN = 255


def video_link_config(link: RadioLinkConfig, seed: int = 0) -> DelayLineConfig:
    """The DelayLine of the video radio from the scenario's [link] section."""
    return with_bandwidth(DelayLineConfig(delay_s=link.video_delay_s, jitter_s=link.video_jitter_s,
                                          frame_drop=link.frame_drop,
                                          packet_loss=link.packet_loss, seed=seed),
                          link.video_bandwidth_bps, link.video_queue_bytes,
                          queue_s=DEFAULT_VIDEO_QUEUE_S)


def half_span_m(sim: Simulation) -> float:
    """Radius of the aircraft's collision sphere: half the wing span of its airframe.

    The kinematic model has no airframe of its own; it flies the Aerosonde's numbers, so the
    Aerosonde's span is used.
    """
    aircraft = sim.aircraft
    airframe = aircraft.airframe if isinstance(aircraft, SixDofBatch) else Airframe.aerosonde()
    return 0.5 * airframe.span_m


def distance_sensor_message(fields_cm: dict[str, int], time_boot_ms: int, noise_m: float,
                            sensor_id: int = 0,
                            quaternion: tuple[float, float, float, float] | None = None,
                            ) -> mavlink2.MAVLink_distance_sensor_message:
    """DISTANCE_SENSOR of one laser reading, distances in cm: a forward-looking laser
    (MAV_SENSOR_ROTATION_NONE, quaternion zero: "invalid" in common.xml) without
    `quaternion`, else MAV_SENSOR_ROTATION_CUSTOM with the sensor's orientation in the body
    frame (w, x, y, z; zero rotation along body x), which common.xml requires for CUSTOM.

    covariance is the range variance in cm^2 (uint8; 255 = unknown when it does not fit).
    """
    variance_cm2 = (noise_m * 100.0) ** 2
    covariance = (round(variance_cm2) if variance_cm2 < _COVARIANCE_UNKNOWN
                  else _COVARIANCE_UNKNOWN)
    return mavlink2.MAVLink_distance_sensor_message(
        time_boot_ms=time_boot_ms,
        min_distance=fields_cm["min_distance"],
        max_distance=fields_cm["max_distance"],
        current_distance=fields_cm["current_distance"],
        type=mavlink2.MAV_DISTANCE_SENSOR_LASER,
        id=sensor_id,
        orientation=(mavlink2.MAV_SENSOR_ROTATION_NONE if quaternion is None
                     else mavlink2.MAV_SENSOR_ROTATION_CUSTOM),
        covariance=covariance,
        quaternion=(0.0, 0.0, 0.0, 0.0) if quaternion is None else quaternion,
        signal_quality=fields_cm["signal_quality"],
    )


class VideoOutlet(Protocol):
    """Where packets leaving the video link go (the ground-station connections)."""

    def send_video(self, packets: Sequence[bytes]) -> None: ...


class TelemetryOutlet(Protocol):
    """Where autopilot messages go (the MAVLink layer's links and their delay models)."""

    def send_telemetry(self, message: mavlink2.MAVLink_message) -> None: ...


class ServerOutlet:
    """Both outlets over a `MavlinkServer`: video straight onto every connection, telemetry
    through `MavlinkVehicle.send` (the links' own delay and loss)."""

    def __init__(self, server: MavlinkServer) -> None:
        self.server = server

    def send_video(self, packets: Sequence[bytes]) -> None:
        vehicle = self.server.vehicle
        if vehicle is None or not packets:
            return
        for link in vehicle.links:
            for data in packets:
                link.connection.send(data)
            link.connection.flush()

    def send_telemetry(self, message: mavlink2.MAVLink_message) -> None:
        if self.server.vehicle is not None:
            self.server.vehicle.send(message)


@dataclass
class CameraCounters:
    """What one camera did over the run."""

    frames_sent: int = 0
    frames_dropped: int = 0
    frames_lost_packets: int = 0
    packets_sent: int = 0
    heartbeats: int = 0
    capture_times_s: list[float] = field(default_factory=list)


class CameraChannel:
    """One camera: renderer, MAVLink sender, frame and heartbeat schedules, snapshots."""

    def __init__(self, name: str, world: World, config: CameraConfig, stream: CameraStream,
                 system_id: int, seed: int, snapshot_times_s: Sequence[float] = (),
                 texture_seed: int | None = None,
                 stream_link: DelayLineConfig | None = None) -> None:
        self.name = name
        self.config = config
        self.spec = config.to_spec()
        # texture_seed: the ground texture, shared by the cameras of one world (they see the
        # same ground); seed: this camera's sensor noise.
        self.renderer = CameraRenderer(world, self.spec,
                                       RenderOptions(noise_std=config.noise, seed=seed,
                                                     texture_seed=texture_seed))
        self.sender = VideoSender(dataclasses.replace(stream, jpeg_quality=config.jpeg_quality),
                                  system_id)
        self.frames = RateSampler(config.fps)
        self.heartbeats = RateSampler(CAMERA_HEARTBEAT_HZ)
        self.counters = CameraCounters()
        self._snapshot_times_s = sorted(snapshot_times_s)
        self.snapshots: dict[float, UInt8Array] = {}
        self.last_image: UInt8Array | None = None
        self.stream: RtpJpegSender | None = None
        if config.stream is not None:
            self.stream = RtpJpegSender(parse_stream_url(config.stream),
                                        stream_link or DelayLineConfig(),
                                        ssrc=system_id << 8 | stream.component_id)

    @property
    def component_id(self) -> int:
        return self.sender.camera.component_id

    def step(self, time_s: float, time_boot_ms: int, state: KinematicState,
             origin: GeodeticOrigin, link: DelayLine[bytes]) -> None:
        """Send this step's heartbeat and frame, if due, into the video link."""
        if self.heartbeats.poll(time_s):
            link.push(time_s, self.sender.pack(self.sender.heartbeat()))
            self.counters.heartbeats += 1
        if not self.frames.poll(time_s):
            return
        position = np.array([state.north_m[0], state.east_m[0], state.down_m[0]], dtype=float)
        roll, pitch, yaw = (float(state.roll_rad[0]), float(state.pitch_rad[0]),
                            float(state.yaw_rad[0]))
        frame = self.renderer.render(position, roll, pitch, yaw, time_s, with_mask=False)
        if self.stream is not None:
            self._stream_frame(frame.image_bgr, time_s, time_boot_ms)
            return
        messages = self.sender.frame_messages(
            frame.image_bgr, time_boot_ms, float(position[0]), float(position[1]),
            float(position[2]), roll, pitch, yaw, origin)
        packets = self.sender.pack_all(messages)
        dropped_before = link.stats.groups_dropped + link.stats.groups_dropped_queue_full
        kept = link.push_group(time_s, packets, [len(p) for p in packets])
        counters = self.counters
        counters.frames_sent += 1
        counters.packets_sent += len(packets)
        counters.capture_times_s.append(time_s)
        if link.stats.groups_dropped + link.stats.groups_dropped_queue_full > dropped_before:
            counters.frames_dropped += 1
        elif kept < len(packets):
            counters.frames_lost_packets += 1
        self.last_image = frame.image_bgr
        while self._snapshot_times_s and time_s + 1e-9 >= self._snapshot_times_s[0]:
            self.snapshots[self._snapshot_times_s.pop(0)] = frame.image_bgr


    def _stream_frame(self, image: UInt8Array, time_s: float, time_boot_ms: int) -> None:
        """One frame onto the RTP stream instead of MAVLink (its timestamps: the capture)."""
        assert self.stream is not None
        ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY,
                                                self.config.jpeg_quality])
        if not ok:
            raise ValueError(f"camera {self.name}: JPEG encoding failed")
        counters = self.counters
        counters.frames_sent += 1
        counters.capture_times_s.append(time_boot_ms / 1000.0)
        if not self.stream.push_frame(jpeg.tobytes(), time_boot_ms / 1000.0):
            counters.frames_dropped += 1
        self.last_image = image
        while self._snapshot_times_s and time_s + 1e-9 >= self._snapshot_times_s[0]:
            self.snapshots[self._snapshot_times_s.pop(0)] = image

    def service_stream(self, time_s: float) -> None:
        """Send the stream's datagrams due by `time_s` (vehicle clock, as the pushes)."""
        if self.stream is not None:
            self.stream.service(time_s)


@dataclass
class SensorFigures:
    """The run's sensor and collision figures (report.json keys)."""

    collided: bool = False
    collision_time_s: float | None = None
    min_clearance_m: float = math.inf
    laser_samples: int = 0
    laser_returns: int = 0
    video_packets_delivered: int = 0


class SensorStreams:
    """The attachment: cameras, laser and collision checks on every simulation step."""

    def __init__(self, world: World, scenario: Scenario, *, system_id: int = 1,
                 origin: GeodeticOrigin = DEFAULT_ORIGIN,
                 video_outlet: VideoOutlet | None = None,
                 telemetry_outlet: TelemetryOutlet | None = None,
                 collision_radius_m: float | None = None) -> None:
        if collision_radius_m is not None and not (
                math.isfinite(collision_radius_m) and collision_radius_m >= 0.0):
            raise ValueError(f"collision_radius_m must be finite and >= 0, got "
                             f"{collision_radius_m}")
        self.world = world
        self.scenario = scenario
        self.origin = origin
        self.video_outlet = video_outlet
        self.telemetry_outlet = telemetry_outlet
        self.collision_radius_m = collision_radius_m
        self.video_link: DelayLine[bytes] = DelayLine(
            video_link_config(scenario.link, seed=scenario.seed))
        snapshots = [f * scenario.duration_s for f in SNAPSHOT_FRACTIONS]
        self.cameras: list[CameraChannel] = []
        if scenario.camera is not None:
            for index, (name, config, stream) in enumerate(
                    (("front", scenario.camera.front, FRONT_CAMERA),
                     ("side", scenario.camera.side, SIDE_CAMERA))):
                if config.enabled:
                    self.cameras.append(CameraChannel(
                        name, world, config, stream, system_id,
                        seed=scenario.seed * 16 + index, snapshot_times_s=snapshots,
                        texture_seed=scenario.seed,
                        stream_link=video_link_config(scenario.link, seed=scenario.seed)))
        self.laser_spec: LaserSpec | None = None
        self.laser: LaserRangefinder | None = None
        if scenario.laser is not None and scenario.laser.enabled:
            self.laser_spec = scenario.laser.to_spec()
            self.laser = LaserRangefinder(world, self.laser_spec, seed=scenario.seed + 7)
        self.figures = SensorFigures()
        self._sim: Simulation | None = None

    # ------------------------------------------------------------ attachment
    def start(self, sim: Simulation) -> None:
        if self.collision_radius_m is None:
            self.collision_radius_m = half_span_m(sim)
        self._sim = sim
        sim.add_step_hook(self.on_step)

    def stop(self, sim: Simulation) -> None:
        sim.report_extras.update(self.report_figures())
        for camera in self.cameras:
            if camera.stream is not None:
                camera.stream.close()
            for at_s, image in sorted(camera.snapshots.items()):
                sim.report_images[f"camera_{camera.name}_{at_s:06.1f}s"] = image
            if camera.last_image is not None:
                # The last frame shows what the camera saw at a collision or at the end.
                sim.report_images[f"camera_{camera.name}_last"] = camera.last_image

    # ------------------------------------------------------------------ step
    def on_step(self, time_s: float, state: KinematicState) -> None:
        """Everything one step does: collision, laser, camera frames, due video packets."""
        sim = self._sim
        if sim is None:
            raise ValueError("SensorStreams.on_step called before start()")
        position = np.array([[state.north_m[0], state.east_m[0], state.down_m[0]]], dtype=float)
        self._check_collision(sim, time_s, position)
        time_boot_ms = sim.time_boot_ms
        if self.laser is not None:
            self._sample_laser(time_s, time_boot_ms, position[0], state)
        for camera in self.cameras:
            camera.step(time_s, time_boot_ms, state, self.origin, self.video_link)
            camera.service_stream(time_boot_ms / 1000.0)
        due = self.video_link.pop_due(time_s)
        self.figures.video_packets_delivered += len(due)
        if due and self.video_outlet is not None:
            self.video_outlet.send_video(due)

    def _check_collision(self, sim: Simulation, time_s: float, position: NDArray[Any]) -> None:
        radius = self.collision_radius_m if self.collision_radius_m is not None else 0.0
        if self.world.obstacles:
            clearance = float(self.world.clearance_m(position)[0]) - radius
            self.figures.min_clearance_m = min(self.figures.min_clearance_m, clearance)
        # A ground start rolls on the ground, the floor of `sitl.ground`: only obstacles count.
        if not self.figures.collided and self.world.collides(
                position[0], radius, include_ground=not sim.ground_start):
            self.figures.collided = True
            self.figures.collision_time_s = time_s
            sim.request_stop("collision")

    def _sample_laser(self, time_s: float, time_boot_ms: int, position: NDArray[Any],
                      state: KinematicState) -> None:
        assert self.laser is not None and self.laser_spec is not None
        reading = self.laser.step(time_s, position, float(state.roll_rad[0]),
                                  float(state.pitch_rad[0]), float(state.yaw_rad[0]),
                                  state.velocity_ned_mps[0])
        if reading is None:
            return
        self.figures.laser_samples += 1
        if reading.range_m is not None:
            self.figures.laser_returns += 1
        if self.telemetry_outlet is not None:
            fields_cm = distance_sensor_fields(reading, self.laser_spec)
            self.telemetry_outlet.send_telemetry(
                distance_sensor_message(fields_cm, time_boot_ms, self.laser_spec.noise_m,
                                        quaternion=reading.quaternion))

    # --------------------------------------------------------------- figures
    def report_figures(self) -> dict[str, object]:
        """The keys this attachment adds to report.json."""
        f = self.figures
        return {
            "collided": f.collided,
            "collision_time_s": f.collision_time_s,
            "min_clearance_m": f.min_clearance_m if math.isfinite(f.min_clearance_m) else None,
            "frames_sent": sum(c.counters.frames_sent for c in self.cameras),
            "frames_dropped": sum(c.counters.frames_dropped for c in self.cameras),
            "laser_samples": f.laser_samples,
            "laser_returns": f.laser_returns,
            "cameras": {
                c.name: {
                    "component_id": c.component_id,
                    "fps": c.config.fps,
                    "width_px": c.spec.width_px,
                    "height_px": c.spec.height_px,
                    "frames_sent": c.counters.frames_sent,
                    "frames_dropped": c.counters.frames_dropped,
                    "frames_lost_packets": c.counters.frames_lost_packets,
                    "packets_sent": c.counters.packets_sent,
                    "heartbeats": c.counters.heartbeats,
                    **({} if c.stream is None else {
                        "stream": str(c.config.stream),
                        "stream_datagrams_sent": c.stream.datagrams_sent,
                        "stream_datagrams_refused": c.stream.datagrams_refused}),
                }
                for c in self.cameras
            },
            "video_link": {
                "delay_s": self.video_link.config.delay_s,
                "jitter_s": self.video_link.config.jitter_s,
                "frame_drop": self.video_link.config.frame_drop,
                "packet_loss": self.video_link.config.packet_loss,
                "packets_delivered": f.video_packets_delivered,
                "packets_lost": self.video_link.stats.items_lost,
                "bandwidth_bytes_per_s": self.video_link.config.bandwidth_bytes_per_s,
                "queue_bytes": self.video_link.config.queue_bytes,
                "frames_dropped_queue_full": self.video_link.stats.groups_dropped_queue_full,
                "bytes_dropped_queue_full": self.video_link.stats.bytes_dropped_queue_full,
            },
        }


def with_telemetry_delay(urls: Sequence[str], telemetry_delay_s: float,
                         link: RadioLinkConfig | None = None) -> list[Any]:
    """Parsed endpoint URLs, each given `telemetry_delay_s` both ways unless its own
    ``?delay=`` sets a delay, and [link] telemetry_bandwidth_bps / telemetry_queue_bytes
    unless it sets its own bandwidth (a serial device's baud rate, ``?bandwidth_bps=``): the
    URL, the more specific setting, wins."""
    parsed = [parse_endpoint_url(u) for u in urls]
    if telemetry_delay_s > 0.0:
        parsed = [dataclasses.replace(u, link=dataclasses.replace(u.link,
                                                                  delay_s=telemetry_delay_s))
                  if u.link.delay_s == 0.0 else u for u in parsed]
    if link is not None:
        parsed = [dataclasses.replace(u, link=with_bandwidth(
            u.link, link.telemetry_bandwidth_bps, link.telemetry_queue_bytes)) for u in parsed]
    return parsed


def vehicle_attachments(sim: Simulation, options: ServeOptions,
                        scenario: Scenario | None = None) -> list[Any]:
    """`sitl.cli` attachment factory: the MAVLink server of ``--mavlink`` (if any), then the
    sensor streams of the scenario (`options.scenario`, reloaded when not given)."""
    if scenario is None:
        scenario = load_scenario(options.scenario)
    system_id = options.sysid
    urls = tuple(options.mavlink)
    attachments: list[Any] = []
    outlet: ServerOutlet | None = None
    origin = scenario.site.origin()
    if urls:
        server = MavlinkServer(with_telemetry_delay(urls, scenario.link.telemetry_delay_s,
                                                   scenario.link),
                               system_id=system_id, origin=origin,
                               signing_key=signing_key_of(options),
                               lockstep=Lockstep() if options.lockstep
                               else None)
        attachments.append(server)
        outlet = ServerOutlet(server)
        origin = server.origin
    attachments.append(SensorStreams(scenario.world(), scenario, system_id=system_id,
                                     origin=origin, video_outlet=outlet,
                                     telemetry_outlet=outlet))
    return attachments

