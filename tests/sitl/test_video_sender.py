"""Video sender: JPEG encoding and the exact MAVLink framing of one camera frame."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.video_sender import (
    CaptureInfo,
    VideoSender,
    camera_heartbeat,
    camera_image_captured,
    encode_jpeg,
    image_transfer_messages,
    pack_encapsulated_data,
)
from vision.frames import euler_from_quaternion, quaternion_from_euler
from vision.geodesy import GeodeticOrigin, geodetic_from_ned
from wireformat.video import ENCAPSULATED_PAYLOAD_BYTES, FRONT_CAMERA, SIDE_CAMERA, CameraStream

HOME = GeodeticOrigin.from_degrees(40.2338, -111.6585, 1387.0)


def _scene(width: int = 64, height: int = 48, seed: int = 0) -> np.ndarray:
    """Smooth gradient with a red block: JPEG-friendly content with a known layout."""
    rng = np.random.default_rng(seed)
    img = np.zeros((height, width, 3), dtype=np.uint8)
    img[..., 0] = np.linspace(80, 220, width, dtype=np.uint8)[None, :]
    img[..., 1] = np.linspace(40, 160, height, dtype=np.uint8)[:, None]
    x0, y0 = int(rng.integers(0, width // 2)), int(rng.integers(0, height // 2))
    img[y0 : y0 + height // 3, x0 : x0 + width // 3] = (0, 0, 230)
    return img


def _parse(data: bytes) -> list[mavlink2.MAVLink_message]:
    parser = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    return parser.parse_buffer(data) or []


def test_encode_jpeg_round_trips_close_to_the_frame_and_quality_sets_size() -> None:
    frame = _scene(160, 120)
    jpeg_hi = encode_jpeg(frame, 95)
    jpeg_lo = encode_jpeg(frame, 20)
    assert jpeg_hi[:2] == b"\xff\xd8" and jpeg_hi[-2:] == b"\xff\xd9"
    decoded = cv2.imdecode(np.frombuffer(jpeg_hi, np.uint8), cv2.IMREAD_COLOR)
    assert decoded is not None and decoded.shape == frame.shape
    assert np.mean(np.abs(decoded.astype(int) - frame.astype(int))) < 3.0
    assert len(jpeg_lo) < len(jpeg_hi)


@pytest.mark.parametrize(
    ("frame", "quality", "word"),
    [
        (np.zeros((8, 8, 3), dtype=np.float32), 75, "uint8"),
        (np.zeros((8, 8, 4), dtype=np.uint8), 75, "expected"),
        (np.zeros((8, 8, 3), dtype=np.uint8), 0, "quality"),
        (np.zeros((8, 8, 3), dtype=np.uint8), 101, "quality"),
    ],
)
def test_encode_jpeg_refuses_bad_frames_and_qualities(
    frame: np.ndarray, quality: int, word: str
) -> None:
    with pytest.raises(ValueError, match=word):
        encode_jpeg(frame, quality)


@settings(max_examples=60, deadline=None)
@given(size=st.integers(1, 5 * ENCAPSULATED_PAYLOAD_BYTES + 3), seed=st.integers(0, 2**16))
def test_packets_carry_the_bytes_in_seqnr_order_with_only_the_last_zero_padded(
    size: int, seed: int
) -> None:
    payload = np.random.default_rng(seed).integers(0, 256, size, dtype=np.uint8).tobytes()
    messages = image_transfer_messages(payload, 640, 480, 80)
    handshake, chunks = messages[0], messages[1:]
    assert handshake.get_type() == "DATA_TRANSMISSION_HANDSHAKE"
    assert handshake.type == mavlink2.MAVLINK_DATA_STREAM_IMG_JPEG
    assert (handshake.size, handshake.width, handshake.height) == (size, 640, 480)
    assert handshake.payload == ENCAPSULATED_PAYLOAD_BYTES and handshake.jpg_quality == 80
    assert handshake.packets == len(chunks) == math.ceil(size / ENCAPSULATED_PAYLOAD_BYTES)
    assert [c.seqnr for c in chunks] == list(range(len(chunks)))
    assert all(len(bytes(c.data)) == ENCAPSULATED_PAYLOAD_BYTES for c in chunks)
    joined = b"".join(bytes(c.data) for c in chunks)
    assert joined[:size] == payload
    assert joined[size:] == bytes(len(joined) - size)
    assert len(joined) - size < ENCAPSULATED_PAYLOAD_BYTES


def test_image_needing_more_packets_than_a_uint16_seqnr_is_refused() -> None:
    with pytest.raises(ValueError, match="uint16"):
        image_transfer_messages(bytes(65_536 * ENCAPSULATED_PAYLOAD_BYTES), 10, 10, 75)
    with pytest.raises(ValueError, match="empty"):
        image_transfer_messages(b"", 10, 10, 75)


def test_capture_message_carries_geodetic_position_and_body_quaternion_over_the_wire() -> None:
    capture = CaptureInfo(
        time_boot_ms=123_456,
        image_index=17,
        north_m=250.0,
        east_m=-120.0,
        down_m=-60.0,
        roll_rad=0.3,
        pitch_rad=-0.1,
        yaw_rad=2.5,
        origin=HOME,
    )
    msg = camera_image_captured(SIDE_CAMERA, capture)
    sender = VideoSender(SIDE_CAMERA, system_id=3)
    (parsed,) = _parse(sender.pack(msg))
    lat, lon, alt = geodetic_from_ned(HOME, 250.0, -120.0, -60.0)
    assert parsed.get_type() == "CAMERA_IMAGE_CAPTURED"
    assert (parsed.time_boot_ms, parsed.image_index, parsed.camera_id) == (123_456, 17, 2)
    assert parsed.lat == round(math.degrees(lat) * 1e7)
    assert parsed.lon == round(math.degrees(lon) * 1e7)
    assert parsed.alt == round(alt * 1000) == round((1387.0 + 60.0) * 1000)
    assert parsed.relative_alt == 60_000
    q = np.array(parsed.q)
    np.testing.assert_allclose(q, quaternion_from_euler(0.3, -0.1, 2.5), atol=1e-7)
    np.testing.assert_allclose(euler_from_quaternion(q), (0.3, -0.1, 2.5), atol=1e-6)
    assert (parsed.get_srcSystem(), parsed.get_srcComponent()) == (3, 101)


def test_capture_info_refuses_non_finite_pose_and_out_of_range_counters() -> None:
    good = dict(
        time_boot_ms=0, image_index=0, north_m=0.0, east_m=0.0, down_m=0.0,
        roll_rad=0.0, pitch_rad=0.0, yaw_rad=0.0, origin=HOME,
    )  # fmt: skip
    with pytest.raises(ValueError, match="roll_rad"):
        CaptureInfo(**{**good, "roll_rad": math.nan})  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="time_boot_ms"):
        CaptureInfo(**{**good, "time_boot_ms": 2**32})  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="image_index"):
        CaptureInfo(**{**good, "image_index": -1})  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="component_id"):
        CameraStream(camera_id=1, component_id=0)


@pytest.mark.parametrize(("camera", "compid"), [(FRONT_CAMERA, 100), (SIDE_CAMERA, 101)])
def test_frame_group_is_capture_handshake_then_data_from_the_camera_component(
    camera: CameraStream, compid: int
) -> None:
    sender = VideoSender(camera, system_id=7)
    frame = _scene(80, 60)
    messages = sender.frame_messages(frame, 5000, 1.0, 2.0, -30.0, 0.1, 0.0, 1.0, HOME)
    wire = b"".join(sender.pack_all(messages))
    parsed = _parse(wire)
    kinds = [m.get_type() for m in parsed]
    assert kinds[0] == "CAMERA_IMAGE_CAPTURED" and kinds[1] == "DATA_TRANSMISSION_HANDSHAKE"
    assert set(kinds[2:]) == {"ENCAPSULATED_DATA"} and len(kinds) == 2 + parsed[1].packets
    assert {(m.get_srcSystem(), m.get_srcComponent()) for m in parsed} == {(7, compid)}
    # Each packet takes the next MAVLink sequence number of this component.
    assert [m.get_seq() for m in parsed] == list(range(len(parsed)))
    assert (parsed[1].width, parsed[1].height) == (80, 60)
    jpeg = b"".join(bytes(m.data) for m in parsed[2:])[: parsed[1].size]
    assert jpeg == encode_jpeg(frame, camera.jpeg_quality)
    assert parsed[0].camera_id == camera.camera_id and parsed[0].image_index == 0
    sender.frame_messages(frame, 5033, 1.0, 2.0, -30.0, 0.1, 0.0, 1.0, HOME)
    assert sender.next_image_index == 2
    # A pre-encoded JPEG with an explicit index moves the counter past that index.
    capture = CaptureInfo(6000, 9, 0.0, 0.0, -30.0, 0.0, 0.0, 0.0, HOME)
    group = sender.jpeg_messages(jpeg, 80, 60, capture)
    assert group[0].image_index == 9 and group[1].size == len(jpeg)
    assert sender.next_image_index == 10


def test_camera_heartbeat_announces_a_camera_component() -> None:
    sender = VideoSender(FRONT_CAMERA, system_id=1)
    (hb,) = _parse(sender.pack(camera_heartbeat()))
    assert hb.get_type() == "HEARTBEAT"
    assert hb.type == mavlink2.MAV_TYPE_CAMERA
    assert hb.autopilot == mavlink2.MAV_AUTOPILOT_INVALID
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, mavlink2.MAV_COMP_ID_CAMERA)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 255), st.integers(1, 255), st.integers(1, 255), st.integers(0, 65_535),
       st.binary(max_size=253), st.booleans())
def test_direct_encapsulated_data_packing_is_byte_for_byte_pymavlinks(
        seq: int, sysid: int, compid: int, seqnr: int, head: bytes, zero_tail: bool) -> None:
    chunk = (head + (bytes(253) if zero_tail else b"\x01" * 253))[:253]
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.seq = seq
    expected = bytes(mavlink2.MAVLink_encapsulated_data_message(seqnr=seqnr, data=chunk).pack(mav))
    assert pack_encapsulated_data(seq, sysid, compid, seqnr, chunk) == expected


@pytest.mark.parametrize("signed", [False, True])
def test_frame_packets_are_byte_for_byte_the_packed_message_group(signed: bool) -> None:
    direct, generic = VideoSender(FRONT_CAMERA, system_id=3), VideoSender(FRONT_CAMERA, 3)
    if signed:
        for sender in (direct, generic):
            sender._mav.signing.secret_key = bytes(range(32))
            sender._mav.signing.sign_outgoing = True
            sender._mav.signing.timestamp = 1
    # Started near the end of the sequence numbers, which wrap past 255 on the way.
    direct._mav.seq = generic._mav.seq = 250
    for k in range(12):
        frame = _scene(160, 120, seed=k)
        pose = (5000 + 67 * k, 1.0, 2.0, -30.0, 0.1, 0.0, 1.0, HOME)
        assert direct.frame_packets(frame, *pose) == generic.pack_all(
            generic.frame_messages(frame, *pose))
        assert direct.next_image_index == generic.next_image_index == k + 1
    with pytest.raises(ValueError, match="uint8"):
        direct.frame_packets(np.zeros((4, 4, 3)), *pose)
