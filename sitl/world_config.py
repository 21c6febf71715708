"""Scenario sections for the world and its sensors, as frozen dataclasses a TOML loader fills.

Fields are plain float / int / bool / str / Literal / nested dataclass / list of
dataclasses with defaults, so a generic loader can map TOML tables onto them:

    [[obstacles]]  shape, north_m, east_m, height_m, base_m, radius_m | length_m width_m yaw_deg,
                   color
    [[targets]]    north_m, east_m, size_m, color, velocity_north_mps, velocity_east_mps,
                   waypoints = [{north_m, east_m}, ...], loop
    [city]         street_width_m, building_width_m, mean_height_m, height_std_m,
                   blocks_north, blocks_east (0 x 0: no city), origin = {north_m, east_m}, seed,
                   no_roof_from_m, no_roof_to_m (a band of heights no roof takes)
    [camera.front], [camera.side]  enabled, width_px, height_px, hfov_deg, fps, azimuth_deg,
                   depression_deg, jpeg_quality, noise
    [laser]        enabled, rate_hz, range_m, noise_m
    [link]         video_delay_s, video_jitter_s, frame_drop, packet_loss, telemetry_delay_s

Degrees live only here; `to_*` methods build the runtime objects in radians. Every
validation error names the offending field as `section.field`. The front and side
cameras are separate classes so that each section has its own defaults when a loader
builds it from a partial table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from sitl.city import CitySpec, generate_city
from sitl.laser import LASER_MOUNTS, LaserSpec
from sitl.world import COLOR_RGB, Box, ColorName, Cylinder, Ground, Obstacle, Target, World
from vision.camera import CameraSpec


def _finite(section: str, obj: object, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"{section}.{name} must be a number, got {value!r}")
        if not math.isfinite(value):
            raise ValueError(f"{section}.{name} must be finite, got {value}")


def _positive(section: str, obj: object, *names: str) -> None:
    _finite(section, obj, *names)
    for name in names:
        if not getattr(obj, name) > 0:
            raise ValueError(f"{section}.{name} must be > 0, got {getattr(obj, name)}")


def _non_negative(section: str, obj: object, *names: str) -> None:
    _finite(section, obj, *names)
    for name in names:
        if getattr(obj, name) < 0:
            raise ValueError(f"{section}.{name} must be >= 0, got {getattr(obj, name)}")


def _probability(section: str, obj: object, *names: str) -> None:
    _finite(section, obj, *names)
    for name in names:
        if not 0.0 <= getattr(obj, name) <= 1.0:
            raise ValueError(f"{section}.{name} must be in [0, 1], got {getattr(obj, name)}")


def _color(section: str, value: str) -> None:
    if value not in COLOR_RGB:
        raise ValueError(f"{section}.color must be one of {sorted(COLOR_RGB)}, got {value!r}")


@dataclass(frozen=True)
class ObstacleConfig:
    """One [[obstacles]] entry: a cylinder (radius_m) or a box (length_m, width_m, yaw_deg)."""

    shape: Literal["cylinder", "box"] = "cylinder"
    north_m: float = 0.0
    east_m: float = 0.0
    height_m: float = 20.0
    base_m: float = 0.0
    radius_m: float = 5.0
    length_m: float = 20.0
    width_m: float = 20.0
    yaw_deg: float = 0.0
    color: ColorName = "red"

    def __post_init__(self) -> None:
        s = "obstacles"
        if self.shape not in ("cylinder", "box"):
            raise ValueError(f"{s}.shape must be 'cylinder' or 'box', got {self.shape!r}")
        _finite(s, self, "north_m", "east_m", "yaw_deg")
        _positive(s, self, "height_m")
        _non_negative(s, self, "base_m")
        if self.shape == "cylinder":
            _positive(s, self, "radius_m")
        else:
            _positive(s, self, "length_m", "width_m")
        _color(s, self.color)

    def to_obstacle(self) -> Obstacle:
        if self.shape == "cylinder":
            return Cylinder(self.north_m, self.east_m, self.radius_m, self.height_m, self.base_m,
                            self.color)
        return Box(self.north_m, self.east_m, self.length_m, self.width_m,
                   math.radians(self.yaw_deg), self.height_m, self.base_m, self.color)


@dataclass(frozen=True)
class WaypointConfig:
    """A north-east point of a target's own route."""

    north_m: float = 0.0
    east_m: float = 0.0

    def __post_init__(self) -> None:
        _finite("targets.waypoints", self, "north_m", "east_m")


@dataclass(frozen=True)
class TargetConfig:
    """One [[targets]] entry; with waypoints it drives them at the speed of its velocity."""

    north_m: float = 0.0
    east_m: float = 0.0
    size_m: float = 2.0
    color: ColorName = "red"
    velocity_north_mps: float = 0.0
    velocity_east_mps: float = 0.0
    waypoints: list[WaypointConfig] = field(default_factory=list)
    loop: bool = True

    def __post_init__(self) -> None:
        s = "targets"
        _finite(s, self, "north_m", "east_m", "velocity_north_mps", "velocity_east_mps")
        _positive(s, self, "size_m")
        _color(s, self.color)
        for i, wp in enumerate(self.waypoints):
            if not isinstance(wp, WaypointConfig):
                raise ValueError(f"{s}.waypoints[{i}] must be a waypoint table, got {wp!r}")

    def to_target(self) -> Target:
        return Target(
            self.north_m, self.east_m, self.size_m, self.color, self.velocity_north_mps,
            self.velocity_east_mps, tuple((w.north_m, w.east_m) for w in self.waypoints),
            self.loop,
        )


@dataclass(frozen=True)
class OriginConfig:
    """South-west corner of the city's first building."""

    north_m: float = 0.0
    east_m: float = 0.0

    def __post_init__(self) -> None:
        _finite("city.origin", self, "north_m", "east_m")


@dataclass(frozen=True)
class CityConfig:
    """[city]: the seed's random city (2.1.4); zero blocks means no city."""

    street_width_m: float = 20.0
    building_width_m: float = 20.0
    mean_height_m: float = 30.0
    height_std_m: float = 10.0
    blocks_north: int = 0
    blocks_east: int = 0
    origin: OriginConfig = field(default_factory=OriginConfig)
    seed: int = 0
    # Heights (m, up) no roof may take: redrawn (sitl.city); empty when to <= from.
    no_roof_from_m: float = 0.0
    no_roof_to_m: float = 0.0

    def __post_init__(self) -> None:
        s = "city"
        _finite(s, self, "no_roof_from_m", "no_roof_to_m")
        _positive(s, self, "street_width_m", "building_width_m", "mean_height_m")
        _non_negative(s, self, "height_std_m")
        for name in ("blocks_north", "blocks_east", "seed"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"{s}.{name} must be an integer >= 0, got {value!r}")

    def to_spec(self) -> CitySpec:
        return CitySpec(
            street_width_m=self.street_width_m, building_width_m=self.building_width_m,
            mean_height_m=self.mean_height_m, height_std_m=self.height_std_m,
            blocks_north=self.blocks_north, blocks_east=self.blocks_east,
            origin_north_m=self.origin.north_m, origin_east_m=self.origin.east_m,
            seed=self.seed, min_height_m=min(3.0, self.mean_height_m),
            no_roof_from_m=self.no_roof_from_m, no_roof_to_m=self.no_roof_to_m,
        )


@dataclass(frozen=True)
class CameraConfig:
    """[camera.front] / [camera.side]; noise is the pixel noise 1-sigma in grey levels."""

    enabled: bool = True
    width_px: int = 640
    height_px: int = 480
    hfov_deg: float = 60.0
    fps: float = 15.0
    azimuth_deg: float = 0.0
    depression_deg: float = 0.0
    jpeg_quality: int = 80
    noise: float = 2.0
    # rtp://HOST:PORT: send the frames as an RTP/JPEG stream there instead of over MAVLink
    # (sitl.rtp_stream); the width and height must then be multiples of 8 up to 2040.
    stream: str | None = None

    def __post_init__(self) -> None:
        s = "camera"
        for name in ("width_px", "height_px", "jpeg_quality"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int):
                raise ValueError(f"{s}.{name} must be an integer, got {value!r}")
        if self.width_px < 2 or self.height_px < 2:
            raise ValueError(f"{s}.width_px and {s}.height_px must be >= 2, got "
                             f"{self.width_px}x{self.height_px}")
        _positive(s, self, "hfov_deg", "fps")
        if not self.hfov_deg < 180.0:
            raise ValueError(f"{s}.hfov_deg must be < 180, got {self.hfov_deg}")
        _finite(s, self, "azimuth_deg", "depression_deg")
        if not -90.0 < self.depression_deg < 90.0:
            raise ValueError(f"{s}.depression_deg must be in (-90, 90), got "
                             f"{self.depression_deg}")
        if not 1 <= self.jpeg_quality <= 100:
            raise ValueError(f"{s}.jpeg_quality must be in [1, 100], got {self.jpeg_quality}")
        _non_negative(s, self, "noise")
        if self.stream is not None:
            from sitl.rtp_stream import parse_stream_url

            parse_stream_url(self.stream)
            if (self.width_px % 8 or self.height_px % 8 or self.width_px > 2040
                    or self.height_px > 2040):
                raise ValueError(f"{s}.stream: RTP/JPEG carries sizes in multiples of 8 up "
                                 f"to 2040, got {self.width_px}x{self.height_px}")

    def to_spec(self) -> CameraSpec:
        return CameraSpec(self.width_px, self.height_px, math.radians(self.hfov_deg),
                          math.radians(self.azimuth_deg), math.radians(self.depression_deg))


@dataclass(frozen=True)
class FrontCameraConfig(CameraConfig):
    """[camera.front]: the forward avoidance camera (seed 3.5: optical axis along body x)."""


@dataclass(frozen=True)
class SideCameraConfig(CameraConfig):
    """[camera.side]: the tracking camera out of the right wing, 30 deg down (seed 4.2).

    Its own defaults, so a section that only says `enabled = true` gets the seed's mount.
    """

    enabled: bool = False
    azimuth_deg: float = 90.0
    depression_deg: float = 30.0


@dataclass(frozen=True)
class CamerasConfig:
    """[camera]: the forward (avoidance) and side (tracking) cameras."""

    front: FrontCameraConfig = field(default_factory=FrontCameraConfig)
    side: SideCameraConfig = field(default_factory=SideCameraConfig)


@dataclass(frozen=True)
class LaserConfig:
    """[laser]: the single-beam rangefinder (seed 2.1: 2-3 Hz). mount = "fixed" is body x;
    "gimbal" holds the beam level along the ground course within +-gimbal_pan_limit_deg of
    pan and +-gimbal_tilt_limit_deg of tilt, panned +-gimbal_sweep_deg about the course
    over four samples (0 = no sweep) (`sitl.laser`), reported in DISTANCE_SENSOR as
    MAV_SENSOR_ROTATION_CUSTOM with its quaternion."""

    enabled: bool = True
    rate_hz: float = 3.0
    range_m: float = 150.0
    noise_m: float = 0.1
    mount: Literal["fixed", "gimbal"] = "fixed"
    gimbal_pan_limit_deg: float = 60.0
    gimbal_tilt_limit_deg: float = 45.0
    gimbal_sweep_deg: float = 0.0

    def __post_init__(self) -> None:
        _positive("laser", self, "rate_hz", "range_m")
        _non_negative("laser", self, "noise_m")
        if self.mount not in LASER_MOUNTS:
            raise ValueError(f"laser.mount must be one of {', '.join(LASER_MOUNTS)}, "
                             f"got {self.mount!r}")
        _finite("laser", self, "gimbal_pan_limit_deg", "gimbal_tilt_limit_deg",
                "gimbal_sweep_deg")
        for name in ("gimbal_pan_limit_deg", "gimbal_tilt_limit_deg", "gimbal_sweep_deg"):
            if not 0.0 <= getattr(self, name) <= 90.0:
                raise ValueError(f"laser.{name} must be in [0, 90], got {getattr(self, name)}")

    def to_spec(self) -> LaserSpec:
        return LaserSpec(range_m=self.range_m, noise_m=self.noise_m, rate_hz=self.rate_hz,
                         min_range_m=min(0.2, 0.5 * self.range_m), mount=self.mount,
                         pan_limit_rad=math.radians(self.gimbal_pan_limit_deg),
                         tilt_limit_rad=math.radians(self.gimbal_tilt_limit_deg),
                         sweep_rad=math.radians(self.gimbal_sweep_deg))


@dataclass(frozen=True)
class RadioLinkConfig:
    """[link]: video and telemetry impairments (seed 3.5: 0.33 s video delay in simulation).

    Named apart from `sitl.link_model.LinkConfig` (one direction of one DelayLine), which
    `sitl.sensor_streams` builds from these fields; `LinkConfig` stays as an alias.
    """

    video_delay_s: float = 0.33
    video_jitter_s: float = 0.0
    frame_drop: float = 0.0
    packet_loss: float = 0.0
    telemetry_delay_s: float = 0.0
    # Throughputs in bits per second of an 8N1 link (10 bits a byte, sitl.link_model), None =
    # unlimited; queues in bytes, None = 1 s (telemetry) / 0.25 s (video) of the throughput
    # (sitl.link_model DEFAULT_QUEUE_S, DEFAULT_VIDEO_QUEUE_S).
    telemetry_bandwidth_bps: float | None = None
    video_bandwidth_bps: float | None = None
    telemetry_queue_bytes: int | None = None
    video_queue_bytes: int | None = None

    def __post_init__(self) -> None:
        _non_negative("link", self, "video_delay_s", "video_jitter_s", "telemetry_delay_s")
        _probability("link", self, "frame_drop", "packet_loss")
        for name in ("telemetry_bandwidth_bps", "video_bandwidth_bps", "telemetry_queue_bytes",
                     "video_queue_bytes"):
            value = getattr(self, name)
            if value is not None:
                _finite("link", self, name)
                if value <= 0:
                    raise ValueError(f"link.{name} must be > 0 (or left out), got {value}")


LinkConfig = RadioLinkConfig
"""Backwards-compatible name of `RadioLinkConfig`."""


@dataclass(frozen=True)
class WorldConfig:
    """The world and sensor sections of a scenario."""

    obstacles: list[ObstacleConfig] = field(default_factory=list)
    targets: list[TargetConfig] = field(default_factory=list)
    city: CityConfig = field(default_factory=CityConfig)
    camera: CamerasConfig = field(default_factory=CamerasConfig)
    laser: LaserConfig = field(default_factory=LaserConfig)
    link: RadioLinkConfig = field(default_factory=RadioLinkConfig)
    ground_down_m: float = 0.0

    def __post_init__(self) -> None:
        _finite("world", self, "ground_down_m")

    def to_world(self) -> World:
        """The World: the listed obstacles followed by the city's buildings, then the targets."""
        obstacles = [o.to_obstacle() for o in self.obstacles]
        obstacles.extend(generate_city(self.city.to_spec()))
        return World(obstacles=tuple(obstacles),
                     targets=tuple(t.to_target() for t in self.targets),
                     ground=Ground(self.ground_down_m))
