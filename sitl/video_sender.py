"""Encode one camera frame as the MAVLink message group that carries it to the ground.

Framing (documented for third-party receivers in docs/video-framing.md), all messages sent
by the camera's own component (MAV_COMP_ID_CAMERA = 100 for the front camera,
MAV_COMP_ID_CAMERA2 = 101 for the side camera) of the aircraft's system id:

1. CAMERA_IMAGE_CAPTURED: capture instant (time_boot_ms), camera_id, image_index, position
   (lat/lon degE7, alt and relative_alt mm) and the *aircraft body* attitude quaternion
   [w, x, y, z] at capture, from `vision.frames.quaternion_from_euler`;
2. DATA_TRANSMISSION_HANDSHAKE: type MAVLINK_DATA_STREAM_IMG_JPEG, size (JPEG bytes),
   width, height, packets = ceil(size / 253), payload = 253, jpg_quality;
3. ENCAPSULATED_DATA x packets: seqnr 0..packets-1, 253 bytes each, the last zero-padded.

The camera mounting (azimuth, depression) is a fixed, configured `vision.camera.CameraSpec`
known to both ends, which is why the body attitude rather than the camera's is sent: the
ground station then uses `vision.camera.project_points_ned(spec, ..., roll, pitch, yaw)`
with the decoded attitude directly.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from pymavlink.generator.mavcrc import x25crc

from vision.frames import quaternion_from_euler
from vision.geodesy import GeodeticOrigin, geodetic_from_ned
from wireformat.video import (
    ENCAPSULATED_PAYLOAD_BYTES,
    MAX_PACKETS_PER_IMAGE,
    CameraStream,
    check_quality,
)

_CAPTURE_RESULT_SUCCESS = 1

_MAVLINK2_STX = 0xFD
_ENCAPSULATED_ID = mavlink2.MAVLINK_MSG_ID_ENCAPSULATED_DATA
_ENCAPSULATED_CRC_EXTRA = mavlink2.MAVLink_encapsulated_data_message.crc_extra
_HEADER = struct.Struct("<BBBBBBBHB")
_SEQNR = struct.Struct("<H")
_CRC = struct.Struct("<H")
_ENCAPSULATED_CRC_EXTRA_BYTE = bytes((_ENCAPSULATED_CRC_EXTRA,))


@dataclass(frozen=True)
class CaptureInfo:
    """Where and when a frame was taken: what CAMERA_IMAGE_CAPTURED carries.

    Position is in the local NED frame around `origin` (the home point); attitude is the
    aircraft body's 3-2-1 Euler angles at the capture instant.
    """

    time_boot_ms: int
    image_index: int
    north_m: float
    east_m: float
    down_m: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    origin: GeodeticOrigin

    def __post_init__(self) -> None:
        if not (0 <= self.time_boot_ms < 2**32):
            raise ValueError(f"CaptureInfo.time_boot_ms must fit a uint32, got {self.time_boot_ms}")
        if not (0 <= self.image_index < 2**31):
            raise ValueError(
                f"CaptureInfo.image_index must fit a non-negative int32, got {self.image_index}"
            )
        for name in ("north_m", "east_m", "down_m", "roll_rad", "pitch_rad", "yaw_rad"):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ValueError(f"CaptureInfo.{name} must be finite, got {value}")


def encode_jpeg(frame_bgr: NDArray[np.uint8], quality: int) -> bytes:
    """JPEG bytes of a BGR uint8 frame (H, W, 3) or a grey one (H, W), with cv2.imencode."""
    check_quality(quality)
    if not isinstance(frame_bgr, np.ndarray) or frame_bgr.dtype != np.uint8:
        raise ValueError("encode_jpeg: the frame must be a uint8 numpy array")
    if frame_bgr.ndim not in (2, 3) or (frame_bgr.ndim == 3 and frame_bgr.shape[2] != 3):
        raise ValueError(f"encode_jpeg: expected (H, W, 3) or (H, W), got {frame_bgr.shape}")
    height, width = frame_bgr.shape[:2]
    if not (1 <= width <= 65_535 and 1 <= height <= 65_535):
        raise ValueError(f"encode_jpeg: {width}x{height} does not fit the handshake's uint16")
    ok, buf = cv2.imencode(".jpg", frame_bgr, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise ValueError(f"encode_jpeg: OpenCV could not encode a {frame_bgr.shape} frame")
    return bytes(buf.tobytes())


def camera_image_captured(
    camera: CameraStream, capture: CaptureInfo
) -> mavlink2.MAVLink_camera_image_captured_message:
    """The CAMERA_IMAGE_CAPTURED message announcing a frame: pose and time at capture."""
    lat_rad, lon_rad, alt_m = geodetic_from_ned(
        capture.origin, capture.north_m, capture.east_m, capture.down_m
    )
    q = quaternion_from_euler(capture.roll_rad, capture.pitch_rad, capture.yaw_rad)
    return mavlink2.MAVLink_camera_image_captured_message(
        time_boot_ms=capture.time_boot_ms,
        time_utc=0,
        camera_id=camera.camera_id,
        lat=round(math.degrees(lat_rad) * 1e7),
        lon=round(math.degrees(lon_rad) * 1e7),
        alt=round(alt_m * 1000.0),
        relative_alt=round(-capture.down_m * 1000.0),
        q=[float(v) for v in q],
        image_index=capture.image_index,
        capture_result=_CAPTURE_RESULT_SUCCESS,
        file_url=b"",
    )


def transfer_handshake(
    jpeg: bytes, width: int, height: int, jpg_quality: int
) -> mavlink2.MAVLink_data_transmission_handshake_message:
    """The DATA_TRANSMISSION_HANDSHAKE announcing `jpeg` (its size and packet count); a
    ValueError for an empty JPEG, a bad size or quality, or more packets than a seqnr counts."""
    check_quality(jpg_quality)
    if not jpeg:
        raise ValueError("image_transfer_messages: the JPEG is empty")
    if not (1 <= width <= 65_535 and 1 <= height <= 65_535):
        raise ValueError(f"image_transfer_messages: bad image size {width}x{height}")
    packets = -(-len(jpeg) // ENCAPSULATED_PAYLOAD_BYTES)
    if packets > MAX_PACKETS_PER_IMAGE:
        raise ValueError(
            f"image_transfer_messages: {len(jpeg)} bytes need {packets} packets, more than "
            f"the {MAX_PACKETS_PER_IMAGE} a uint16 seqnr can number"
        )
    return mavlink2.MAVLink_data_transmission_handshake_message(
        type=mavlink2.MAVLINK_DATA_STREAM_IMG_JPEG,
        size=len(jpeg),
        width=width,
        height=height,
        packets=packets,
        payload=ENCAPSULATED_PAYLOAD_BYTES,
        jpg_quality=jpg_quality,
    )


def _padded_chunks(jpeg: bytes) -> list[bytes]:
    """`jpeg` cut into ENCAPSULATED_DATA's 253-byte chunks, the last one zero-padded."""
    size = ENCAPSULATED_PAYLOAD_BYTES
    packets = -(-len(jpeg) // size)
    padded = jpeg + bytes(packets * size - len(jpeg))
    return [padded[start : start + size] for start in range(0, packets * size, size)]


def image_transfer_messages(
    jpeg: bytes, width: int, height: int, jpg_quality: int
) -> list[mavlink2.MAVLink_message]:
    """DATA_TRANSMISSION_HANDSHAKE then the ENCAPSULATED_DATA packets carrying `jpeg`."""
    messages: list[mavlink2.MAVLink_message] = [
        transfer_handshake(jpeg, width, height, jpg_quality)]
    for seqnr, chunk in enumerate(_padded_chunks(jpeg)):
        messages.append(mavlink2.MAVLink_encapsulated_data_message(seqnr=seqnr, data=chunk))
    return messages


def pack_encapsulated_data(seq: int, system_id: int, component_id: int, seqnr: int,
                           chunk: bytes) -> bytes:
    """MAVLink 2 wire bytes of one unsigned ENCAPSULATED_DATA packet, byte for byte what
    pymavlink's ``message.pack`` gives (payload seqnr uint16 + data[253], trailing zeros
    trimmed to at least one byte, X.25 CRC over header, payload and the CRC extra), without
    building the message object: a frame is ~25 of them, ~42,000 a sweep flight.
    """
    payload = (_SEQNR.pack(seqnr) + chunk).rstrip(b"\0") or b"\0"
    header = _HEADER.pack(_MAVLINK2_STX, len(payload), 0, 0, seq, system_id, component_id,
                          _ENCAPSULATED_ID & 0xFFFF, _ENCAPSULATED_ID >> 16)
    # The X.25 CRC runs over the bytes in order, so one pass over header, payload and the
    # CRC extra equals pymavlink's two.
    crc = x25crc(header[1:] + payload + _ENCAPSULATED_CRC_EXTRA_BYTE).crc
    return header + payload + _CRC.pack(crc)


def camera_heartbeat() -> mavlink2.MAVLink_heartbeat_message:
    """The HEARTBEAT a camera component sends at 1 Hz so the ground station discovers it.

    Which camera it announces is the component id of the packet header, set by the packing
    `VideoSender` of that camera.
    """
    return mavlink2.MAVLink_heartbeat_message(
        type=mavlink2.MAV_TYPE_CAMERA,
        autopilot=mavlink2.MAV_AUTOPILOT_INVALID,
        base_mode=0,
        custom_mode=0,
        system_status=mavlink2.MAV_STATE_ACTIVE,
        mavlink_version=3,
    )


class VideoSender:
    """One camera's MAVLink endpoint: numbers its frames and packs its messages to bytes.

    Holds the pymavlink `MAVLink` packer (sysid of the aircraft, compid of the camera) so
    that the sequence numbers of this component's packets run on across frames.
    """

    def __init__(self, camera: CameraStream, system_id: int = 1) -> None:
        if not (1 <= system_id <= 255):
            raise ValueError(f"VideoSender: system_id must be in 1..255, got {system_id}")
        self.camera = camera
        self.system_id = system_id
        self.next_image_index = 0
        self._mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=camera.component_id)

    def frame_messages(
        self,
        frame_bgr: NDArray[np.uint8],
        time_boot_ms: int,
        north_m: float,
        east_m: float,
        down_m: float,
        roll_rad: float,
        pitch_rad: float,
        yaw_rad: float,
        origin: GeodeticOrigin,
    ) -> list[mavlink2.MAVLink_message]:
        """The full message group of one BGR frame, JPEG-encoded at the camera's quality."""
        jpeg, capture = self._encode(frame_bgr, time_boot_ms, north_m, east_m, down_m,
                                     roll_rad, pitch_rad, yaw_rad, origin)
        height, width = frame_bgr.shape[:2]
        return self.jpeg_messages(jpeg, width, height, capture)

    def _encode(self, frame_bgr: NDArray[np.uint8], time_boot_ms: int, north_m: float,
                east_m: float, down_m: float, roll_rad: float, pitch_rad: float,
                yaw_rad: float, origin: GeodeticOrigin) -> tuple[bytes, CaptureInfo]:
        """The frame's JPEG at the camera's quality and its capture record (the next index)."""
        capture = CaptureInfo(
            time_boot_ms=time_boot_ms, image_index=self.next_image_index, north_m=north_m,
            east_m=east_m, down_m=down_m, roll_rad=roll_rad, pitch_rad=pitch_rad,
            yaw_rad=yaw_rad, origin=origin,
        )
        return encode_jpeg(frame_bgr, self.camera.jpeg_quality), capture

    def jpeg_messages(
        self, jpeg: bytes, width: int, height: int, capture: CaptureInfo
    ) -> list[mavlink2.MAVLink_message]:
        """The message group of an already encoded frame (capture, handshake, data).

        `capture.image_index` should be `next_image_index`; the counter then moves past it.
        """
        messages: list[mavlink2.MAVLink_message] = [camera_image_captured(self.camera, capture)]
        messages.extend(image_transfer_messages(jpeg, width, height, self.camera.jpeg_quality))
        self.next_image_index = capture.image_index + 1
        return messages

    def frame_packets(
        self,
        frame_bgr: NDArray[np.uint8],
        time_boot_ms: int,
        north_m: float,
        east_m: float,
        down_m: float,
        roll_rad: float,
        pitch_rad: float,
        yaw_rad: float,
        origin: GeodeticOrigin,
    ) -> list[bytes]:
        """The wire bytes of one frame's group: `pack_all(frame_messages(...))`, byte for
        byte and on the same sequence numbers, with the ENCAPSULATED_DATA packets packed
        straight from the JPEG's slices (`pack_encapsulated_data`) instead of through ~25
        message objects a frame. A signing packer takes the message path."""
        if self._mav.signing.sign_outgoing:
            return self.pack_all(self.frame_messages(
                frame_bgr, time_boot_ms, north_m, east_m, down_m, roll_rad, pitch_rad,
                yaw_rad, origin))
        jpeg, capture = self._encode(frame_bgr, time_boot_ms, north_m, east_m, down_m,
                                     roll_rad, pitch_rad, yaw_rad, origin)
        height, width = frame_bgr.shape[:2]
        handshake = transfer_handshake(jpeg, width, height, self.camera.jpeg_quality)
        out = [self.pack(camera_image_captured(self.camera, capture)), self.pack(handshake)]
        self.next_image_index = capture.image_index + 1
        mav = self._mav
        sysid, compid, seq = mav.srcSystem, mav.srcComponent, mav.seq
        for seqnr, chunk in enumerate(_padded_chunks(jpeg)):
            out.append(pack_encapsulated_data(seq, sysid, compid, seqnr, chunk))
            seq = (seq + 1) % 256
        mav.seq = seq
        return out

    def heartbeat(self) -> mavlink2.MAVLink_heartbeat_message:
        """This camera's HEARTBEAT message."""
        return camera_heartbeat()

    def pack(self, message: mavlink2.MAVLink_message) -> bytes:
        """MAVLink 2 wire bytes of one message from this camera's (sysid, compid)."""
        mav = self._mav
        if (isinstance(message, mavlink2.MAVLink_encapsulated_data_message)
                and not mav.signing.sign_outgoing and len(message.data) == 253):
            data = pack_encapsulated_data(mav.seq, mav.srcSystem, mav.srcComponent,
                                          int(message.seqnr), bytes(message.data))
        else:
            data = bytes(message.pack(mav))
        self._mav.seq = (self._mav.seq + 1) % 256
        return data

    def pack_all(self, messages: list[mavlink2.MAVLink_message]) -> list[bytes]:
        """Wire bytes of each message, in order, on consecutive MAVLink sequence numbers.

        The receiver's sequence rule (docs/video-framing.md) needs a frame's group packed in
        one call with nothing else from this component in between.
        """
        return [self.pack(m) for m in messages]
