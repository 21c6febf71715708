"""The SITL aircraft's MAVLink layer: ArduPlane's streams and protocols over a `Simulation`.

`MavlinkVehicle` is the autopilot component (system `system_id`, component 1) as a ground
station sees it. It never touches the aircraft directly: it reads `Simulation` state for the
streams and calls the Simulation's commands (`set_mode`, `set_attitude_target`,
`set_mission`, `params.set` ...), which refuse bad requests with a ValueError the layer turns
into the COMMAND_ACK / MISSION_ACK / PARAM_VALUE + STATUSTEXT answer ArduPlane gives.

Links: every connection of every ``--mavlink`` endpoint is a `GcsLink` with its own parser
(pymavlink's generated `MAVLink.parse_buffer`, robust mode), its own packers (MAVLink
sequence numbers per link and component) and two `sitl.link_model.DelayLine`s -- uplink
messages and downlink packets -- configured from the endpoint URL (`?delay=&loss=`), so
delay and loss act per message on the simulation clock. Replies go to the link a request
came on; PARAM_VALUE after a set, STATUSTEXT and streams go to every link. Stream rates
(MAVn_* parameters, REQUEST_DATA_STREAM, SET_MESSAGE_INTERVAL) are per endpoint n.

`service()` is the whole loop body: accept, read, parse, deliver due uplink messages, run
the mission-upload retries, send due streams, deliver due downlink packets. The attachment
`sitl.mavlink_server.MavlinkServer` calls it from a simulation step hook; tests may call
`receive_bytes` and `service` on in-memory `LoopbackConnection`s.

Other components of the same system (the cameras, MAV_COMP_ID_CAMERA = 100 / 101) send
through `send(msg, compid)` or, already packed, `send_packed(packets)`, which pushes one
video frame's packets as one group through each link's delay model.

The parts: `sitl.mavlink_link` (a link, its schedule, an upload), `sitl.mavlink_vehicle_base`
(links, output, loop, streams, dispatch), `sitl.mavlink_mission_protocol` (mission
transfers), `sitl.mavlink_commands` (MAV_CMDs, SET_MODE); this module adds parameters,
attitude targets, TIMESYNC and MAVFTP and the message table.

Protocol timeouts (mission upload re-requests) run on the wall clock: they are about the
ground station's responsiveness, which does not speed up with ``--speedup``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl.autopilot import rudder_fraction_from_yaw
from sitl.mavlink_commands import CommandHandlers
from sitl.mavlink_link import GcsLink
from sitl.mavlink_mission_protocol import MissionProtocol
from sitl.mavlink_params import DATA_STREAM_GROUPS
from sitl.mavlink_transport import LoopbackConnection
from sitl.mavlink_vehicle_base import (
    COUNTERS,
    DEFAULT_ORIGIN,
    QUATERNION_NORM_TOLERANCE,
    VehicleBase,
)
from sitl.modes import FlightMode, attitude_target_axes
from vision.frames import euler_from_quaternion

# ATTITUDE_TARGET_TYPEMASK bits: set = "ignore this input".
_IGNORE_THROTTLE = 64
_FTP_OPCODE_NAK = 129
_FTP_OPCODE_OPEN_FILE_RO = 4
_FTP_ERR_FILE_NOT_FOUND = 10
_FTP_ERR_UNKNOWN_COMMAND = 7


class MavlinkVehicle(CommandHandlers):
    """ArduPlane's MAVLink behaviour over one `Simulation`; see the module docstring."""

    # ------------------------------------------------------------- parameters
    def _param_value(self, name: str, by_name: bool = False) -> mav.MAVLink_message:
        """PARAM_VALUE of `name` with its ArduPlane type; a read by name is answered with
        param_index 65535, as ArduPilot does (it does not look the index up)."""
        value = self.params.get(name)
        index = self.params.index_of(name)
        assert value is not None and index is not None
        return mav.MAVLink_param_value_message(name.encode(), value,
                                               self.params.param_type(name),
                                               len(self.params), 65535 if by_name else index)

    def _on_param_request_list(self, link: GcsLink, msg: Any) -> None:
        for name in self.params.names:
            self.send(self._param_value(name), link=link)

    def _on_param_request_read(self, link: GcsLink, msg: Any) -> None:
        by_name = msg.param_index < 0
        name = _param_name(msg.param_id) if by_name else self.params.name_at(msg.param_index)
        if name is None or self.params.get(name) is None:
            self.counters["mavlink_rejected_param"] += 1
            return
        self.send(self._param_value(name, by_name), link=link)

    def _on_param_set(self, link: GcsLink, msg: Any) -> None:
        name = _param_name(msg.param_id)
        value = float(msg.param_value)
        reason = self.params.check(name, value)
        if reason is not None:
            self.counters["mavlink_rejected_param"] += 1
            self.statustext(mav.MAV_SEVERITY_WARNING, f"Param refused: {reason}", link)
            if self.params.get(name) is not None:
                self.send(self._param_value(name, by_name=True), link=link)
            return
        self.params.set(name, value)
        # ArduPilot's send_parameter_value after a set also carries index -1 (65535).
        self.send(self._param_value(name, by_name=True))


    # --------------------------------------------------------- other messages
    def _on_request_data_stream(self, link: GcsLink, msg: Any) -> None:
        groups = DATA_STREAM_GROUPS.get(int(msg.req_stream_id))
        if groups is None:
            self.counters["mavlink_ignored_unhandled"] += 1
            return
        rate = float(msg.req_message_rate) if msg.start_stop else 0.0
        for group in groups:
            self.params.set_stream_rate_hz(link.endpoint_index, group, rate)

    def _on_set_attitude_target(self, link: GcsLink, msg: Any) -> None:
        """ArduPlane's handling: GUIDED only; which of q's roll, pitch and yaw count is
        `attitude_target_axes` (71: all three, yaw a direct rudder demand; 196: roll and
        pitch, the rudder stays the autopilot's); thrust only when bit 64 is clear. The
        Simulation clamps to ROLL_LIMIT_DEG / PTCH_LIM_* and times out."""
        if self.sim.mode != FlightMode.GUIDED:
            self.counters["mavlink_ignored_attitude_target_not_guided"] += 1
            return
        mask = int(msg.type_mask)
        uses = attitude_target_axes(mask)
        if not (uses.roll and uses.pitch):
            self.counters["mavlink_ignored_unhandled"] += 1
            return
        q = [float(v) for v in msg.q]
        norm = math.sqrt(sum(v * v for v in q)) if all(math.isfinite(v) for v in q) else math.nan
        if not (math.isfinite(norm) and abs(norm - 1.0) <= QUATERNION_NORM_TOLERANCE):
            self.counters["mavlink_rejected_attitude_target"] += 1
            self.statustext(mav.MAV_SEVERITY_WARNING,
                            f"Attitude refused: |q|={norm:.3g} not unit quaternion",
                            link)
            return
        thrust: float | None = None
        if not mask & _IGNORE_THROTTLE:
            thrust = float(msg.thrust)
            if not (math.isfinite(thrust) and 0.0 <= thrust <= 1.0):
                self.counters["mavlink_rejected_attitude_target"] += 1
                self.statustext(mav.MAV_SEVERITY_WARNING,
                                f"Attitude refused: thrust {thrust:.3g} not in [0, 1]",
                                link)
                return
        roll, pitch, yaw = euler_from_quaternion(np.array(q) / norm)
        self.sim.set_attitude_target(roll, pitch, thrust,
                                     rudder_fraction_from_yaw(yaw) if uses.yaw else None)
        self.setpoints.record(self.sim.time_s, int(msg.time_boot_ms))

    def _on_timesync(self, link: GcsLink, msg: Any) -> None:
        if msg.tc1 != 0:
            return  # a reply to someone else's request
        self.send(mav.MAVLink_timesync_message(round(self.sim.time_s * 1e9), msg.ts1),
                  link=link)

    def _on_file_transfer_protocol(self, link: GcsLink, msg: Any) -> None:
        """MAVFTP is not offered: NAK every request (FileNotFound for opens), so MAVProxy
        falls back to the parameter protocol at once."""
        if msg.target_system not in (0, self.system_id):
            return
        payload = bytes(msg.payload)
        if len(payload) < 12:
            self.counters["mavlink_ignored_unhandled"] += 1
            return
        seq = int.from_bytes(payload[0:2], "little")
        session, opcode = payload[2], payload[3]
        error = (_FTP_ERR_FILE_NOT_FOUND if opcode == _FTP_OPCODE_OPEN_FILE_RO
                 else _FTP_ERR_UNKNOWN_COMMAND)
        reply = bytearray(251)
        reply[0:2] = ((seq + 1) % 65536).to_bytes(2, "little")
        reply[2] = session
        reply[3] = _FTP_OPCODE_NAK
        reply[4] = 1
        reply[5] = opcode
        reply[12] = error
        self.send(mav.MAVLink_file_transfer_protocol_message(
            0, msg.get_srcSystem(), msg.get_srcComponent(), list(reply)), link=link)

    _HANDLERS: ClassVar[dict[str, Callable[[MavlinkVehicle, GcsLink, Any], None]]] = {
        "PARAM_REQUEST_LIST": _on_param_request_list,
        "PARAM_REQUEST_READ": _on_param_request_read,
        "PARAM_SET": _on_param_set,
        "MISSION_REQUEST_LIST": MissionProtocol._on_mission_request_list,
        "MISSION_REQUEST_INT": MissionProtocol._on_mission_request,
        "MISSION_REQUEST": MissionProtocol._on_mission_request,
        "MISSION_COUNT": MissionProtocol._on_mission_count,
        "MISSION_ITEM_INT": MissionProtocol._on_mission_item,
        "MISSION_ITEM": MissionProtocol._on_mission_item,
        "MISSION_CLEAR_ALL": MissionProtocol._on_mission_clear_all,
        "MISSION_SET_CURRENT": MissionProtocol._on_mission_set_current,
        "COMMAND_LONG": CommandHandlers._on_command_long,
        "COMMAND_INT": CommandHandlers._on_command_int,
        "SET_MODE": CommandHandlers._on_set_mode,
        "REQUEST_DATA_STREAM": _on_request_data_stream,
        "SET_ATTITUDE_TARGET": _on_set_attitude_target,
        "TIMESYNC": _on_timesync,
        "FILE_TRANSFER_PROTOCOL": _on_file_transfer_protocol,
        "SETUP_SIGNING": VehicleBase._on_setup_signing,
    }


def _param_name(raw: object) -> str:
    text = raw.decode("ascii", "replace") if isinstance(raw, bytes) else str(raw)
    return text.split("\0", 1)[0]


__all__ = [
    "COUNTERS",
    "DEFAULT_ORIGIN",
    "GcsLink",
    "LoopbackConnection",
    "MavlinkVehicle",
]
