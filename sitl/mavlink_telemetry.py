"""The telemetry messages of the SITL vehicle, built from the Simulation's state.

Each builder is a function of a `TelemetryContext` (the simulation, the geodetic origin of
its NED frame, the armed flag, the mission numbering) returning one pymavlink message, with
the fields and units ArduPlane sends. Every timestamp is the vehicle's clock: time_boot_ms
of the simulation, and a UTC time that is the simulated boot instant plus simulated time.

`STREAMED` maps each streamed message to its ArduPilot stream group (SRx_ parameters);
`ON_REQUEST` lists those only sent when asked (REQUEST_MESSAGE, SET_MESSAGE_INTERVAL).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl.mission import DoJump
from sitl.modes import FlightMode
from sitl.simulation import Simulation
from vision.frames import quaternion_from_euler
from vision.geodesy import GeodeticOrigin, geodetic_from_ned

SITL_UID = int.from_bytes(b"SITLPLNE", "big")
"""AUTOPILOT_VERSION.uid: MAVSDK keys its system on it; fixed, as one SITL is one board."""

# ArduPlane 4.7.0-dev (FIRMWARE_VERSION_TYPE_DEV = 0), as the reference SITL reports it.
FLIGHT_SW_VERSION = (4 << 24) | (7 << 16) | (0 << 8) | 0

CAPABILITIES = (mav.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
                | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mav.MAV_PROTOCOL_CAPABILITY_FTP
                | mav.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                | mav.MAV_PROTOCOL_CAPABILITY_TERRAIN
                | mav.MAV_PROTOCOL_CAPABILITY_COMPASS_CALIBRATION
                | mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | mav.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                | mav.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)
"""ArduPlane 4.7's 62319. Advertised as it is, though the SITL answers MAVFTP with NAKs (the
client falls back to the parameter protocol), fence and rally uploads with UNSUPPORTED, and
has no terrain or compass calibration: a client must already cope with each refusal on a
real ArduPlane built without those features."""

# The sensors a fixed-wing ArduPlane reports, all present, enabled and healthy in the SITL.
SENSORS = (mav.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | mav.MAV_SYS_STATUS_SENSOR_3D_MAG | mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
           | mav.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE | mav.MAV_SYS_STATUS_SENSOR_GPS
           | mav.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
           | mav.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
           | mav.MAV_SYS_STATUS_SENSOR_YAW_POSITION
           | mav.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
           | mav.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
           | mav.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | mav.MAV_SYS_STATUS_AHRS
           | mav.MAV_SYS_STATUS_PREARM_CHECK)


INITIALISING_MODE = 8
"""ArduPlane's custom_mode while it boots (Mode::Number::INITIALISING)."""

NAVIGATING_MODES = frozenset({FlightMode.AUTO, FlightMode.RTL, FlightMode.LOITER,
                              FlightMode.GUIDED, FlightMode.CIRCLE, FlightMode.TAKEOFF})
"""The modes ArduPlane's HEARTBEAT marks GUIDED_ENABLED."""


@dataclass
class TelemetryContext:
    """What the builders read besides the simulation."""

    sim: Simulation
    origin: GeodeticOrigin
    boot_unix_usec: int
    armed: bool = True
    has_mission: bool = True
    mission_count: int = 0  # items without home
    initialising: bool = False  # booting (ground start): HEARTBEAT says INITIALISING
    on_ground: bool = False

    @property
    def flying(self) -> bool:
        return not self.on_ground

    @property
    def home_geodetic(self) -> tuple[float, float, float]:
        home = self.sim.home
        return geodetic_from_ned(self.origin, home.north_m, home.east_m, -home.altitude_m)


def _deg_e7(rad: float) -> int:
    return round(math.degrees(rad) * 1e7)


def _heading_deg(yaw_rad: float) -> float:
    return math.degrees(yaw_rad) % 360.0


def base_mode(mode: FlightMode, armed: bool, initialising: bool = False) -> int:
    """ArduPlane's HEARTBEAT base_mode (GCS_MAVLINK_Plane::base_mode): CUSTOM_MODE_ENABLED;
    GUIDED_ENABLED in the navigating modes; STABILIZE_ENABLED in all but MANUAL;
    MANUAL_INPUT_ENABLED in all (stick mixing is on by default); SAFETY_ARMED when armed --
    none but CUSTOM_MODE_ENABLED while initialising. AUTO armed: 217, MANUAL disarmed: 65."""
    base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if initialising:
        return int(base)
    base |= mav.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    if mode != FlightMode.MANUAL:
        base |= mav.MAV_MODE_FLAG_STABILIZE_ENABLED
    if mode in NAVIGATING_MODES:
        base |= mav.MAV_MODE_FLAG_GUIDED_ENABLED
    if armed:
        base |= mav.MAV_MODE_FLAG_SAFETY_ARMED
    return int(base)


def heartbeat(ctx: TelemetryContext) -> mav.MAVLink_message:
    """ArduPlane's HEARTBEAT: custom_mode = mode number (INITIALISING = 8 while booting),
    `base_mode`, and system_status as GCS_Plane::vehicle_system_status: CALIBRATING while
    initialising, ACTIVE while flying (armed or not), STANDBY on the ground."""
    mode = ctx.sim.mode
    if ctx.initialising:
        return mav.MAVLink_heartbeat_message(mav.MAV_TYPE_FIXED_WING,
                                             mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                             base_mode(mode, False, True), INITIALISING_MODE,
                                             mav.MAV_STATE_CALIBRATING, 3)
    status = mav.MAV_STATE_ACTIVE if ctx.flying else mav.MAV_STATE_STANDBY
    return mav.MAVLink_heartbeat_message(mav.MAV_TYPE_FIXED_WING, mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                         base_mode(mode, ctx.armed), int(mode), status, 3)


def sys_status(ctx: TelemetryContext) -> mav.MAVLink_message:
    """SYS_STATUS. No fence is configured: like ArduPilot's AC_Fence then, the GEOFENCE bit
    is neither present nor enabled but is set in health (MAVProxy reads a clear health bit
    as a breach)."""
    health = SENSORS | mav.MAV_SYS_STATUS_GEOFENCE
    return mav.MAVLink_sys_status_message(SENSORS, SENSORS, health, 100, 12600, -1, -1,
                                          0, 0, 0, 0, 0, 0)


def system_time(ctx: TelemetryContext) -> mav.MAVLink_message:
    sim = ctx.sim
    return mav.MAVLink_system_time_message(ctx.boot_unix_usec + round(sim.time_s * 1e6),
                                           sim.time_boot_ms)


def attitude(ctx: TelemetryContext) -> mav.MAVLink_message:
    s = ctx.sim.state
    return mav.MAVLink_attitude_message(ctx.sim.time_boot_ms, float(s.roll_rad[0]),
                                        float(s.pitch_rad[0]), float(s.yaw_rad[0]),
                                        float(s.p_radps[0]), float(s.q_radps[0]),
                                        float(s.r_radps[0]))


def attitude_quaternion(ctx: TelemetryContext) -> mav.MAVLink_message:
    s = ctx.sim.state
    q = quaternion_from_euler(float(s.roll_rad[0]), float(s.pitch_rad[0]), float(s.yaw_rad[0]))
    return mav.MAVLink_attitude_quaternion_message(
        ctx.sim.time_boot_ms, float(q[0]), float(q[1]), float(q[2]), float(q[3]),
        float(s.p_radps[0]), float(s.q_radps[0]), float(s.r_radps[0]), [0.0, 0.0, 0.0, 0.0])


def global_position_int(ctx: TelemetryContext) -> mav.MAVLink_message:
    s = ctx.sim.state
    lat, lon, alt = geodetic_from_ned(ctx.origin, float(s.north_m[0]), float(s.east_m[0]),
                                      float(s.down_m[0]))
    v = s.velocity_ned_mps[0]
    relative = -float(s.down_m[0]) - ctx.sim.home.altitude_m
    return mav.MAVLink_global_position_int_message(
        ctx.sim.time_boot_ms, _deg_e7(lat), _deg_e7(lon), round(alt * 1000.0),
        round(relative * 1000.0), round(float(v[0]) * 100.0), round(float(v[1]) * 100.0),
        round(float(v[2]) * 100.0), round(_heading_deg(float(s.yaw_rad[0])) * 100.0) % 36000)


def gps_raw_int(ctx: TelemetryContext) -> mav.MAVLink_message:
    s = ctx.sim.state
    lat, lon, alt = geodetic_from_ned(ctx.origin, float(s.north_m[0]), float(s.east_m[0]),
                                      float(s.down_m[0]))
    cog = math.degrees(float(s.course_rad[0])) % 360.0
    return mav.MAVLink_gps_raw_int_message(
        round(ctx.sim.time_s * 1e6), mav.GPS_FIX_TYPE_3D_FIX, _deg_e7(lat), _deg_e7(lon),
        round(alt * 1000.0), 80, 120, round(float(s.groundspeed_mps[0]) * 100.0),
        round(cog * 100.0) % 36000, 12)


def local_position_ned(ctx: TelemetryContext) -> mav.MAVLink_message:
    """LOCAL_POSITION_NED in the simulation's NED frame (its origin is `ctx.origin`)."""
    s = ctx.sim.state
    v = s.velocity_ned_mps[0]
    return mav.MAVLink_local_position_ned_message(
        ctx.sim.time_boot_ms, float(s.north_m[0]), float(s.east_m[0]), float(s.down_m[0]),
        float(v[0]), float(v[1]), float(v[2]))


def vfr_hud(ctx: TelemetryContext) -> mav.MAVLink_message:
    s = ctx.sim.state
    return mav.MAVLink_vfr_hud_message(
        float(s.airspeed_mps[0]), float(s.groundspeed_mps[0]),
        round(_heading_deg(float(s.yaw_rad[0]))) % 360, round(float(s.throttle[0]) * 100.0),
        ctx.origin.alt_m - float(s.down_m[0]), float(s.climb_rate_mps[0]))


def wind(ctx: TelemetryContext) -> mav.MAVLink_message:
    """WIND as ArduPilot sends it: the direction the wind blows FROM, degrees in (-180, 180]
    (atan2 of the negated blowing-to vector), horizontal speed, and the vertical component
    (NED, positive down)."""
    n, e, d = (float(x) for x in ctx.sim.last_wind_ned_mps)
    direction = math.degrees(math.atan2(-e, -n)) if math.hypot(n, e) > 0.0 else 0.0
    return mav.MAVLink_wind_message(direction, math.hypot(n, e), d)


def _target(ctx: TelemetryContext) -> tuple[float, float, float] | None:
    """(north, east, altitude) the autopilot is flying to, None when no point applies."""
    sim = ctx.sim
    if sim.mode == FlightMode.AUTO:
        item = sim.mission.items[sim.current_item]
        if isinstance(item, DoJump):
            return None
        return item.north_m, item.east_m, item.altitude_m
    if sim.mode == FlightMode.GUIDED:
        g = sim.guided_point
        return g.north_m, g.east_m, g.altitude_m
    if sim.mode == FlightMode.RTL:
        return sim.home.north_m, sim.home.east_m, sim.position.altitude_m
    return None


def nav_controller_output(ctx: TelemetryContext) -> mav.MAVLink_message:
    sim = ctx.sim
    c = sim.last_command
    pos = sim.position
    target = _target(ctx)
    bearing, distance, alt_error = 0, 0, 0.0
    if target is not None:
        dn, de = target[0] - pos.north_m, target[1] - pos.east_m
        bearing = round(math.degrees(math.atan2(de, dn)))
        distance = min(round(math.hypot(dn, de)), 65535)
        alt_error = target[2] - pos.altitude_m
    aspd_error = (c.airspeed_mps - float(sim.state.airspeed_mps[0])) * 100.0
    return mav.MAVLink_nav_controller_output_message(
        math.degrees(c.roll_rad), math.degrees(c.pitch_rad), bearing, bearing, distance,
        alt_error, aspd_error, 0.0)


def mission_current(ctx: TelemetryContext) -> mav.MAVLink_message:
    """MISSION_CURRENT in ArduPilot's numbering (home = 0, items from 1)."""
    seq = ctx.sim.current_item + 1 if ctx.has_mission else 0
    state = (mav.MISSION_STATE_NO_MISSION if not ctx.has_mission
             else mav.MISSION_STATE_ACTIVE if ctx.sim.mode == FlightMode.AUTO
             else mav.MISSION_STATE_PAUSED)
    return mav.MAVLink_mission_current_message(
        seq, ctx.mission_count + 1 if ctx.has_mission else 0, state,
        1 if ctx.sim.mode == FlightMode.AUTO else 0)


def home_position(ctx: TelemetryContext) -> mav.MAVLink_message:
    lat, lon, alt = ctx.home_geodetic
    home = ctx.sim.home
    return mav.MAVLink_home_position_message(
        _deg_e7(lat), _deg_e7(lon), round(alt * 1000.0), home.north_m, home.east_m,
        -home.altitude_m, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
        round(ctx.sim.time_s * 1e6))


def autopilot_version(ctx: TelemetryContext) -> mav.MAVLink_message:
    return mav.MAVLink_autopilot_version_message(
        CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
        SITL_UID, [0] * 18)


def extended_sys_state(ctx: TelemetryContext) -> mav.MAVLink_message:
    """EXTENDED_SYS_STATE as ArduPlane 4.7 fills it (GCS_MAVLINK_Plane::landed_state): no
    VTOL state; ON_GROUND unless flying, then TAKEOFF while taking off, LANDING while
    landing (a NAV_LAND before touchdown), IN_AIR otherwise."""
    nav = ctx.sim.navigator
    if not ctx.flying:
        landed = mav.MAV_LANDED_STATE_ON_GROUND
    elif nav.is_taking_off:
        landed = mav.MAV_LANDED_STATE_TAKEOFF
    elif nav.is_landing:
        landed = mav.MAV_LANDED_STATE_LANDING
    else:
        landed = mav.MAV_LANDED_STATE_IN_AIR
    return mav.MAVLink_extended_sys_state_message(mav.MAV_VTOL_STATE_UNDEFINED, landed)


Builder = Callable[[TelemetryContext], mav.MAVLink_message]

BUILDERS: Mapping[int, Builder] = {
    mav.MAVLINK_MSG_ID_HEARTBEAT: heartbeat,
    mav.MAVLINK_MSG_ID_SYS_STATUS: sys_status,
    mav.MAVLINK_MSG_ID_SYSTEM_TIME: system_time,
    mav.MAVLINK_MSG_ID_ATTITUDE: attitude,
    mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: attitude_quaternion,
    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: global_position_int,
    mav.MAVLINK_MSG_ID_GPS_RAW_INT: gps_raw_int,
    mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: local_position_ned,
    mav.MAVLINK_MSG_ID_VFR_HUD: vfr_hud,
    mav.MAVLINK_MSG_ID_WIND: wind,
    mav.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT: nav_controller_output,
    mav.MAVLINK_MSG_ID_MISSION_CURRENT: mission_current,
    mav.MAVLINK_MSG_ID_HOME_POSITION: home_position,
    mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION: autopilot_version,
    mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: extended_sys_state,
}

STREAMED: Mapping[int, str] = {
    mav.MAVLINK_MSG_ID_SYS_STATUS: "EXT_STAT",
    mav.MAVLINK_MSG_ID_GPS_RAW_INT: "EXT_STAT",
    mav.MAVLINK_MSG_ID_MISSION_CURRENT: "EXT_STAT",
    mav.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT: "EXT_STAT",
    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: "POSITION",
    mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: "POSITION",
    mav.MAVLINK_MSG_ID_ATTITUDE: "EXTRA1",
    mav.MAVLINK_MSG_ID_VFR_HUD: "EXTRA2",
    mav.MAVLINK_MSG_ID_WIND: "EXTRA3",
    mav.MAVLINK_MSG_ID_SYSTEM_TIME: "EXTRA3",
}
"""Streamed message -> ArduPlane stream group (GCS_Mavlink.cpp's STREAM_* lists)."""

ON_REQUEST = frozenset(set(BUILDERS) - set(STREAMED) - {mav.MAVLINK_MSG_ID_HEARTBEAT})
"""Messages with a builder but no default stream (HOME_POSITION, AUTOPILOT_VERSION,
ATTITUDE_QUATERNION, EXTENDED_SYS_STATE -- in none of ArduPlane's stream groups either):
sent on REQUEST_MESSAGE or at a SET_MESSAGE_INTERVAL rate."""
