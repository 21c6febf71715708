"""COMMAND_LONG / COMMAND_INT and SET_MODE handling of the SITL vehicle."""


from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, ClassVar

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl import mavlink_telemetry as telemetry
from sitl.arming import FORCE_ARM_MAGIC, prearm_failures
from sitl.mavlink_link import GcsLink
from sitl.mavlink_mission_protocol import MissionProtocol
from sitl.mavlink_vehicle_base import FORCE_DISARM_MAGIC
from sitl.modes import FlightMode
from vision.geodesy import ned_from_geodetic


class CommandHandlers(MissionProtocol):
    """The MAV_CMDs `MavlinkVehicle` answers."""

    def _ack(self, link: GcsLink, msg: Any, command: int, result: int) -> None:
        if result != mav.MAV_RESULT_ACCEPTED:
            self.counters["mavlink_rejected_command"] += 1
        self.send(mav.MAVLink_command_ack_message(command, result, 0, 0, msg.get_srcSystem(),
                                                  msg.get_srcComponent()), link=link)
        # Requested messages follow their ACK, as ArduPilot queues them.
        for reply, target in self._after_ack:
            self.send(reply, link=target)
        self._after_ack.clear()

    def _on_command_long(self, link: GcsLink, msg: Any) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                  msg.param7)
        result = self._command(link, int(msg.command), params, None)
        self._ack(link, msg, int(msg.command), result)

    def _on_command_int(self, link: GcsLink, msg: Any) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x / 1e7, msg.y / 1e7,
                  msg.z)
        result = self._command(link, int(msg.command), params, int(msg.frame))
        self._ack(link, msg, int(msg.command), result)

    def _command(self, link: GcsLink, command: int, p: tuple[float, ...],
                 frame: int | None) -> int:
        """Run one MAV_CMD; returns its MAV_RESULT."""
        handler = self._COMMANDS.get(command)
        if handler is None:
            return int(mav.MAV_RESULT_UNSUPPORTED)
        return handler(self, link, p, frame)

    def _cmd_arm_disarm(self, link: GcsLink, p: tuple[float, ...], frame: int | None) -> int:
        """ArduPlane's arm / disarm (`sitl.arming`): pre-arm checks unless forced; a disarm
        in flight needs the force magic."""
        if p[0] == 1.0:
            if self.ctx.armed:
                return int(mav.MAV_RESULT_ACCEPTED)
            if p[1] != FORCE_ARM_MAGIC:
                failures = prearm_failures(self.sim, self.params.get("ARMING_CHECK") or 0.0)
                if failures:
                    for reason in failures:
                        self.statustext(mav.MAV_SEVERITY_CRITICAL, f"PreArm: {reason}", link)
                    return int(mav.MAV_RESULT_FAILED)
            self.ctx.armed = True
            self.sim.set_armed(True)
            return int(mav.MAV_RESULT_ACCEPTED)
        if p[0] != 0.0:
            return int(mav.MAV_RESULT_DENIED)
        if self.sim.on_ground:
            self.ctx.armed = False
            self.sim.set_armed(False)
            return int(mav.MAV_RESULT_ACCEPTED)
        if p[1] != FORCE_DISARM_MAGIC:
            self.statustext(mav.MAV_SEVERITY_WARNING, "Disarm refused: flying (force with "
                            "param2 = 21196)", link)
            return int(mav.MAV_RESULT_FAILED)
        self.ctx.armed = False
        self.sim.set_armed(False)
        if not self.sim.ground_start:
            self.statustext(mav.MAV_SEVERITY_WARNING, "Disarmed in flight: the SITL has no "
                            "engine cut, the autopilot keeps flying", link)
        return int(mav.MAV_RESULT_ACCEPTED)

    def _set_mode(self, link: GcsLink, base_mode: float, custom_mode: float) -> int:
        if not int(base_mode) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            self.statustext(mav.MAV_SEVERITY_WARNING, "Mode change needs a custom mode", link)
            return int(mav.MAV_RESULT_UNSUPPORTED)
        if not (math.isfinite(custom_mode) and custom_mode == int(custom_mode)):
            return int(mav.MAV_RESULT_DENIED)
        try:
            self.sim.set_mode(int(custom_mode))
        except ValueError as exc:
            self.statustext(mav.MAV_SEVERITY_WARNING, f"Mode refused: {exc}", link)
            return int(mav.MAV_RESULT_FAILED)
        return int(mav.MAV_RESULT_ACCEPTED)

    def _cmd_do_set_mode(self, link: GcsLink, p: tuple[float, ...], frame: int | None) -> int:
        return self._set_mode(link, p[0], p[1])

    def _on_set_mode(self, link: GcsLink, msg: Any) -> None:
        result = self._set_mode(link, float(msg.base_mode), float(msg.custom_mode))
        # ArduPilot acknowledges SET_MODE with the message id in COMMAND_ACK.command.
        self._ack(link, msg, mav.MAVLINK_MSG_ID_SET_MODE, result)

    def _cmd_request_message(self, link: GcsLink, p: tuple[float, ...],
                             frame: int | None) -> int:
        msg_id = p[0]
        if not (math.isfinite(msg_id) and msg_id == int(msg_id)):
            return int(mav.MAV_RESULT_DENIED)
        msg = self._build(int(msg_id))
        if msg is None:
            return int(mav.MAV_RESULT_FAILED)
        self._after_ack.append((msg, link))
        return int(mav.MAV_RESULT_ACCEPTED)

    def _cmd_request_autopilot_version(self, link: GcsLink, p: tuple[float, ...],
                                       frame: int | None) -> int:
        return self._cmd_request_message(
            link, (float(mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION), *p[1:]), frame)

    def _cmd_get_home_position(self, link: GcsLink, p: tuple[float, ...],
                               frame: int | None) -> int:
        return self._cmd_request_message(
            link, (float(mav.MAVLINK_MSG_ID_HOME_POSITION), *p[1:]), frame)

    def _cmd_set_message_interval(self, link: GcsLink, p: tuple[float, ...],
                                  frame: int | None) -> int:
        msg_id, interval_us = p[0], p[1]
        if not (math.isfinite(msg_id) and msg_id == int(msg_id) and math.isfinite(interval_us)):
            return int(mav.MAV_RESULT_DENIED)
        if int(msg_id) not in telemetry.BUILDERS:
            return int(mav.MAV_RESULT_FAILED)
        schedule = self.schedules[link.endpoint_index]
        schedule.next_due_s.pop(int(msg_id), None)
        if interval_us == 0.0:
            schedule.interval_s.pop(int(msg_id), None)
        elif interval_us < 0.0:
            schedule.interval_s[int(msg_id)] = -1.0
        else:
            # Faster than the control loop cannot be honoured: ArduPilot caps the same way.
            schedule.interval_s[int(msg_id)] = max(interval_us * 1e-6,
                                                   self.sim.control_period_s)
        return int(mav.MAV_RESULT_ACCEPTED)

    def _cmd_get_message_interval(self, link: GcsLink, p: tuple[float, ...],
                                  frame: int | None) -> int:
        msg_id = p[0]
        if not (math.isfinite(msg_id) and msg_id == int(msg_id)):
            return int(mav.MAV_RESULT_DENIED)
        interval = self._interval_s(link.endpoint_index, int(msg_id))
        if int(msg_id) == mav.MAVLINK_MSG_ID_HEARTBEAT:
            interval = 1.0
        interval_us = -1 if interval is None else round(interval * 1e6)
        self._after_ack.append((mav.MAVLink_message_interval_message(int(msg_id), interval_us),
                                link))
        return int(mav.MAV_RESULT_ACCEPTED)

    def _cmd_change_speed(self, link: GcsLink, p: tuple[float, ...], frame: int | None) -> int:
        speed_type, speed = p[0], p[1]
        if speed_type != 0.0:
            self.statustext(mav.MAV_SEVERITY_WARNING, "Only airspeed (type 0) can be set", link)
            return int(mav.MAV_RESULT_DENIED)
        if speed in (-1.0, -2.0):
            return int(mav.MAV_RESULT_ACCEPTED)
        try:
            self.sim.set_cruise_airspeed(speed)
        except ValueError as exc:
            self.statustext(mav.MAV_SEVERITY_WARNING, f"Speed refused: {exc}", link)
            return int(mav.MAV_RESULT_DENIED)
        return int(mav.MAV_RESULT_ACCEPTED)

    def _cmd_reposition(self, link: GcsLink, p: tuple[float, ...], frame: int | None) -> int:
        flags, lat_deg, lon_deg, alt = p[1], p[4], p[5], p[6]
        change_mode = math.isfinite(flags) and int(flags) & mav.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
        if not change_mode and self.sim.mode != FlightMode.GUIDED:
            return int(mav.MAV_RESULT_FAILED)
        if not (math.isfinite(lat_deg) and math.isfinite(lon_deg)
                and abs(lat_deg) <= 90.0 and abs(lon_deg) <= 180.0):
            return int(mav.MAV_RESULT_DENIED)
        north, east, _ = ned_from_geodetic(self.origin, math.radians(lat_deg),
                                           math.radians(lon_deg), self.origin.alt_m)
        if not math.isfinite(alt):
            altitude = self.sim.position.altitude_m
        elif frame in (mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_INT):
            altitude = alt - self.origin.alt_m
        else:
            altitude = alt
        if math.hypot(north, east) > 100_000.0:
            return int(mav.MAV_RESULT_DENIED)
        try:
            self.sim.set_guided_point(north, east, altitude)
        except ValueError as exc:
            self.statustext(mav.MAV_SEVERITY_WARNING, f"Reposition refused: {exc}", link)
            return int(mav.MAV_RESULT_DENIED)
        return int(mav.MAV_RESULT_ACCEPTED)

    def _cmd_set_mission_current(self, link: GcsLink, p: tuple[float, ...],
                                 frame: int | None) -> int:
        seq = p[0]
        if not (math.isfinite(seq) and seq == int(seq)):
            return int(mav.MAV_RESULT_DENIED)
        reason = self._set_current_seq(int(seq))
        if reason is not None:
            self.statustext(mav.MAV_SEVERITY_WARNING, f"Set current refused: {reason}", link)
            return int(mav.MAV_RESULT_DENIED)
        return int(mav.MAV_RESULT_ACCEPTED)

    def _cmd_mission_start(self, link: GcsLink, p: tuple[float, ...], frame: int | None) -> int:
        if not self.wire_items:
            return int(mav.MAV_RESULT_FAILED)
        self.sim.set_mode(FlightMode.AUTO)
        return int(mav.MAV_RESULT_ACCEPTED)

    def _cmd_rtl(self, link: GcsLink, p: tuple[float, ...], frame: int | None) -> int:
        self.sim.set_mode(FlightMode.RTL)
        return int(mav.MAV_RESULT_ACCEPTED)

    _COMMANDS: ClassVar[dict[int, Callable[
        [CommandHandlers, GcsLink, tuple[float, ...], int | None], int]]] = {
        mav.MAV_CMD_COMPONENT_ARM_DISARM: _cmd_arm_disarm,
        mav.MAV_CMD_DO_SET_MODE: _cmd_do_set_mode,
        mav.MAV_CMD_REQUEST_MESSAGE: _cmd_request_message,
        mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: _cmd_request_autopilot_version,
        mav.MAV_CMD_GET_HOME_POSITION: _cmd_get_home_position,
        mav.MAV_CMD_SET_MESSAGE_INTERVAL: _cmd_set_message_interval,
        mav.MAV_CMD_GET_MESSAGE_INTERVAL: _cmd_get_message_interval,
        mav.MAV_CMD_DO_CHANGE_SPEED: _cmd_change_speed,
        mav.MAV_CMD_DO_REPOSITION: _cmd_reposition,
        mav.MAV_CMD_DO_SET_MISSION_CURRENT: _cmd_set_mission_current,
        mav.MAV_CMD_MISSION_START: _cmd_mission_start,
        mav.MAV_CMD_NAV_RETURN_TO_LAUNCH: _cmd_rtl,
    }
