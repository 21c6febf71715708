"""Decoded MAVLink messages of a made-up vehicle and camera, for in-process pipeline tests.

Every message is packed by pymavlink as the vehicle (system 1, autopilot component) or its
camera (component 100, sitl.video_sender) would send it and decoded by the ground station's
codec, so the pipeline sees exactly the objects a live link hands it.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.codec import MavlinkCodec
from sitl.video_sender import VideoSender
from vision.frames import quaternion_from_euler
from vision.geodesy import GeodeticOrigin
from wireformat.video import FRONT_CAMERA

ORIGIN = GeodeticOrigin.from_degrees(-35.363261, 149.165230, 584.0)
MODES = {"AUTO": 10, "GUIDED": 15, "MANUAL": 0}


class SyntheticVehicle:
    def __init__(self, system_id: int = 1) -> None:
        self.system_id = system_id
        self._mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=1)
        self._codec = MavlinkCodec()
        self.camera = VideoSender(FRONT_CAMERA, system_id)

    def _decode(self, packets: list[bytes]) -> list[Any]:
        out: list[Any] = []
        for p in packets:
            out.extend(self._codec.decode(p))
        return out

    def _one(self, msg: Any) -> Any:
        data = bytes(msg.pack(self._mav))
        self._mav.seq = (self._mav.seq + 1) % 256
        (decoded,) = self._codec.decode(data)
        return decoded

    def heartbeat(self, mode: str) -> Any:
        return self._one(mavlink2.MAVLink_heartbeat_message(
            mavlink2.MAV_TYPE_FIXED_WING, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
            mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink2.MAV_MODE_FLAG_SAFETY_ARMED,
            MODES[mode], mavlink2.MAV_STATE_ACTIVE, 3))

    def attitude(self, t_s: float, roll: float = 0.0, pitch: float = 0.0,
                 yaw: float = 0.0) -> Any:
        return self._one(mavlink2.MAVLink_attitude_message(round(t_s * 1000), roll, pitch, yaw,
                                                           0.0, 0.0, 0.0))

    def vfr_hud(self, airspeed_mps: float = 13.0) -> Any:
        return self._one(mavlink2.MAVLink_vfr_hud_message(airspeed_mps, airspeed_mps, 0, 50,
                                                          100.0, 0.0))

    def position(self, t_s: float = 0.0, relative_alt_m: float = 100.0) -> Any:
        """GLOBAL_POSITION_INT over ORIGIN at `relative_alt_m` above home, at rest (the
        daemon takes command only of a vehicle it knows to be above its minimum height)."""
        lat = round(math.degrees(ORIGIN.lat_rad) * 1e7)
        lon = round(math.degrees(ORIGIN.lon_rad) * 1e7)
        return self._one(mavlink2.MAVLink_global_position_int_message(
            round(t_s * 1000), lat, lon, round((ORIGIN.alt_m + relative_alt_m) * 1000),
            round(relative_alt_m * 1000), 0, 0, 0, 65535))

    def param(self, name: str, value: float) -> Any:
        return self._one(mavlink2.MAVLink_param_value_message(
            name.encode("ascii"), value, mavlink2.MAV_PARAM_TYPE_REAL32, 3, 0))

    def limits(self, roll_deg: float = 40.0, pitch_max_deg: float = 15.0,
               pitch_min_deg: float = -20.0) -> list[Any]:
        return [self.param("ROLL_LIMIT_DEG", roll_deg),
                self.param("PTCH_LIM_MAX_DEG", pitch_max_deg),
                self.param("PTCH_LIM_MIN_DEG", pitch_min_deg)]

    def frame_packets(self, t_ms: int, column: float | None, roll: float = 0.0,
                      width: int = 640, height: int = 480, bar_px: int = 24) -> list[bytes]:
        """Wire packets of one frame: black, with a red vertical bar centred on `column`."""
        image = np.zeros((height, width, 3), dtype=np.uint8)
        if column is not None:
            lo = round(column - bar_px / 2)
            image[:, max(lo, 0):max(lo + bar_px, 0)] = (0, 0, 230)
        messages = self.camera.frame_messages(image, t_ms, 0.0, 0.0, -100.0, roll, 0.0, 0.0,
                                              ORIGIN)
        return self.camera.pack_all(messages)

    def frame(self, t_ms: int, column: float | None, roll: float = 0.0) -> list[Any]:
        return self._decode(self.frame_packets(t_ms, column, roll))

    @staticmethod
    def quaternion(roll: float, pitch: float, yaw: float) -> list[float]:
        return [float(v) for v in quaternion_from_euler(roll, pitch, yaw)]


def roll_of(msg: Any) -> float:
    w, x, y, z = (float(v) for v in msg.q)
    return math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
