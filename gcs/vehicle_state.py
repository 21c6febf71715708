"""Per-vehicle telemetry snapshots built from decoded MAVLink messages.

`TelemetryBuilder.update(msg)` folds one message of ONE vehicle into its state;
`snapshot()` returns an immutable `Telemetry` made of the latest sample of each kind:

* `HeartbeatSample` -- HEARTBEAT of the autopilot component (mode, armed, type);
* `AttitudeSample` -- ATTITUDE (rad, rad/s);
* `PositionSample` -- GLOBAL_POSITION_INT (deg, m above MSL and home, NED velocity m/s);
* `AirDataSample` -- VFR_HUD (airspeed, groundspeed, climb, throttle);
* `HomeSample` -- the vehicle's home: HOME_POSITION when it sent one, else its first
  GLOBAL_POSITION_INT fix (at the altitude of home: alt - relative_alt), the local frame's
  origin for whatever in the daemon needs one;
* `LandedStateSample` -- EXTENDED_SYS_STATE's landed_state (MAV_LANDED_STATE), when the
  vehicle sends it (ArduPlane's HEARTBEAT system_status says STANDBY on the ground instead);
* `WindSample` -- ArduPilot's WIND (direction the wind blows FROM, as the message has it, plus
  the NED vector it blows TO for kinematics).

Times are the vehicle's clock (`time_boot_ms`) where the message carries one; VFR_HUD and
WIND carry none and take the time_boot_ms of the latest message that did. The builder has no
clock, sockets or globals; a message with a non-finite field is refused with ValueError and
changes nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from vision.geodesy import GeodeticOrigin

PLANE_MODE_NAMES: dict[int, str] = dict(mavutil.mode_mapping_apm)
"""ArduPlane custom_mode number -> name (pymavlink's table: 10 AUTO, 15 GUIDED ...)."""

AUTOPILOT_COMPONENT_ID = mavlink2.MAV_COMP_ID_AUTOPILOT1


def _finite(name: str, *values: float) -> None:
    for value in values:
        if not math.isfinite(value):
            raise ValueError(f"{name}: non-finite value {value!r}")


@dataclass(frozen=True)
class HeartbeatSample:
    """The autopilot's HEARTBEAT: vehicle type, autopilot, mode and armed state."""

    mav_type: int
    autopilot: int
    base_mode: int
    custom_mode: int
    system_status: int

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def mode_name(self) -> str:
        return PLANE_MODE_NAMES.get(self.custom_mode, f"MODE{self.custom_mode}")


@dataclass(frozen=True)
class AttitudeSample:
    time_boot_ms: int
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    rollspeed_radps: float
    pitchspeed_radps: float
    yawspeed_radps: float

    def __post_init__(self) -> None:
        _finite("ATTITUDE", self.roll_rad, self.pitch_rad, self.yaw_rad, self.rollspeed_radps,
                self.pitchspeed_radps, self.yawspeed_radps)


@dataclass(frozen=True)
class PositionSample:
    time_boot_ms: int
    latitude_deg: float
    longitude_deg: float
    altitude_msl_m: float
    relative_altitude_m: float
    velocity_ned_mps: tuple[float, float, float]
    heading_rad: float | None
    """None when the vehicle reports heading unknown (UINT16_MAX)."""

    def __post_init__(self) -> None:
        if not (-90.0 <= self.latitude_deg <= 90.0 and -180.0 <= self.longitude_deg <= 180.0):
            raise ValueError(f"GLOBAL_POSITION_INT: impossible position "
                             f"{self.latitude_deg}, {self.longitude_deg}")


@dataclass(frozen=True)
class HomeSample:
    """Where the vehicle's home is (deg, m above MSL) and what said so: "HOME_POSITION", or
    "first fix" until the vehicle sends one."""

    latitude_deg: float
    longitude_deg: float
    altitude_msl_m: float
    source: str

    def __post_init__(self) -> None:
        _finite("home", self.latitude_deg, self.longitude_deg, self.altitude_msl_m)
        if not (-90.0 <= self.latitude_deg <= 90.0 and -180.0 <= self.longitude_deg <= 180.0):
            raise ValueError(f"{self.source}: impossible home "
                             f"{self.latitude_deg}, {self.longitude_deg}")

    def origin(self) -> GeodeticOrigin:
        """The NED frame whose origin is this home."""
        return GeodeticOrigin.from_degrees(self.latitude_deg, self.longitude_deg,
                                           self.altitude_msl_m)


@dataclass(frozen=True)
class AirDataSample:
    time_boot_ms: int
    airspeed_mps: float
    groundspeed_mps: float
    climb_rate_mps: float
    throttle_percent: int
    altitude_m: float

    def __post_init__(self) -> None:
        _finite("VFR_HUD", self.airspeed_mps, self.groundspeed_mps, self.climb_rate_mps,
                self.altitude_m)


@dataclass(frozen=True)
class WindSample:
    time_boot_ms: int
    from_direction_rad: float
    """Direction the wind blows FROM, clockwise from north (meteorological, as WIND sends it)."""
    speed_mps: float
    vertical_speed_mps: float
    """WIND.speed_z as sent (ArduPilot: positive up)."""

    def __post_init__(self) -> None:
        _finite("WIND", self.from_direction_rad, self.speed_mps, self.vertical_speed_mps)
        if self.speed_mps < 0.0:
            raise ValueError(f"WIND: negative speed {self.speed_mps}")

    @property
    def velocity_to_ned_mps(self) -> tuple[float, float]:
        """Horizontal wind vector (north, east) the air moves TO, for kinematics."""
        to_rad = self.from_direction_rad + math.pi
        return (self.speed_mps * math.cos(to_rad), self.speed_mps * math.sin(to_rad))


@dataclass(frozen=True)
class LandedStateSample:
    """EXTENDED_SYS_STATE.landed_state (MAV_LANDED_STATE: 0 undefined, 1 on the ground, 2 in
    the air, 3 taking off, 4 landing), at the time_boot_ms of the latest timed message."""

    time_boot_ms: int
    landed_state: int

    @property
    def name(self) -> str:
        entry = mavlink2.enums["MAV_LANDED_STATE"].get(self.landed_state)
        return entry.name if entry is not None else f"MAV_LANDED_STATE {self.landed_state}"


@dataclass(frozen=True)
class Telemetry:
    """Latest known state of one vehicle; a sample is None until its message has arrived."""

    system_id: int
    time_boot_ms: int | None
    heartbeat: HeartbeatSample | None = None
    attitude: AttitudeSample | None = None
    position: PositionSample | None = None
    air_data: AirDataSample | None = None
    wind: WindSample | None = None
    home: HomeSample | None = None
    landed: LandedStateSample | None = None

    def __post_init__(self) -> None:
        if not 1 <= self.system_id <= 255:
            raise ValueError(f"Telemetry.system_id must be 1..255, got {self.system_id}")

    @property
    def mode_name(self) -> str | None:
        return None if self.heartbeat is None else self.heartbeat.mode_name


class TelemetryBuilder:
    """Folds one vehicle's messages into `Telemetry` snapshots."""

    def __init__(self, system_id: int) -> None:
        self.system_id = system_id
        self._time_boot_ms: int | None = None
        self._heartbeat: HeartbeatSample | None = None
        self._attitude: AttitudeSample | None = None
        self._position: PositionSample | None = None
        self._air_data: AirDataSample | None = None
        self._wind: WindSample | None = None
        self._home: HomeSample | None = None
        self._landed: LandedStateSample | None = None
        self._snapshot: Telemetry | None = None

    def update(self, msg: Any) -> bool:
        """Fold `msg` in; True when it changed the state. ValueError for a message of another
        vehicle or with non-finite fields (the state is then unchanged)."""
        if msg.get_srcSystem() != self.system_id:
            raise ValueError(f"message of system {msg.get_srcSystem()} fed to the telemetry "
                             f"of system {self.system_id}")
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            if (msg.get_srcComponent() != AUTOPILOT_COMPONENT_ID
                    or msg.type == mavlink2.MAV_TYPE_GCS):
                return False
            self._heartbeat = HeartbeatSample(msg.type, msg.autopilot, msg.base_mode,
                                              msg.custom_mode, msg.system_status)
        elif kind == "ATTITUDE":
            self._attitude = AttitudeSample(msg.time_boot_ms, msg.roll, msg.pitch, msg.yaw,
                                            msg.rollspeed, msg.pitchspeed, msg.yawspeed)
            self._time_boot_ms = msg.time_boot_ms
        elif kind == "GLOBAL_POSITION_INT":
            heading = None if msg.hdg == 65535 else math.radians(msg.hdg / 100.0)
            self._position = PositionSample(
                msg.time_boot_ms, msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3,
                msg.relative_alt * 1e-3, (msg.vx * 0.01, msg.vy * 0.01, msg.vz * 0.01), heading)
            self._time_boot_ms = msg.time_boot_ms
            if self._home is None:
                self._home = HomeSample(self._position.latitude_deg,
                                        self._position.longitude_deg,
                                        self._position.altitude_msl_m
                                        - self._position.relative_altitude_m, "first fix")
        elif kind == "HOME_POSITION":
            self._home = HomeSample(msg.latitude * 1e-7, msg.longitude * 1e-7,
                                    msg.altitude * 1e-3, "HOME_POSITION")
        elif kind == "VFR_HUD":
            self._air_data = AirDataSample(self._time_boot_ms or 0, msg.airspeed,
                                           msg.groundspeed, msg.climb, msg.throttle, msg.alt)
        elif kind == "EXTENDED_SYS_STATE":
            self._landed = LandedStateSample(self._time_boot_ms or 0, int(msg.landed_state))
        elif kind == "WIND":
            _finite("WIND", msg.direction)
            self._wind = WindSample(self._time_boot_ms or 0, math.radians(msg.direction % 360.0),
                                    msg.speed, msg.speed_z)
        else:
            return False
        self._snapshot = None
        return True

    def snapshot(self) -> Telemetry:
        """The current state (the same object until the next change)."""
        if self._snapshot is None:
            self._snapshot = Telemetry(self.system_id, self._time_boot_ms, self._heartbeat,
                                       self._attitude, self._position, self._air_data,
                                       self._wind, self._home, self._landed)
        return self._snapshot
