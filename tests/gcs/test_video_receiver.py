"""Video receiver: byte-exact reassembly, pairing, timeouts, bounded memory, hostile input."""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.video_receiver import MavlinkVideoParser, ReceivedFrame, ReceiverLimits, VideoReceiver
from sitl.link_model import DelayLine, LinkConfig
from sitl.video_sender import VideoSender, encode_jpeg
from vision.frames import quaternion_from_euler
from vision.geodesy import GeodeticOrigin, geodetic_from_ned
from wireformat.video import FRONT_CAMERA, SIDE_CAMERA, CameraStream

HOME = GeodeticOrigin.from_degrees(40.2338, -111.6585, 1387.0)
SYSID = 1


@dataclass(frozen=True)
class SentFrame:
    """One frame as the sender produced it: its packets on the wire and what they carry."""

    image_index: int
    jpeg: bytes
    packets: tuple[bytes, ...]  # capture, handshake, data...
    pose: tuple[float, float, float, float, float, float]
    time_boot_ms: int


def _noise_frame(seed: int, width: int = 40, height: int = 30) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.integers(0, 256, (height, width, 3), dtype=np.uint8)


def _send(camera: CameraStream, n: int, seed: int = 0, sysid: int = SYSID) -> list[SentFrame]:
    sender = VideoSender(camera, system_id=sysid)
    frames = []
    for k in range(n):
        pose = (10.0 * k, -5.0 * k, -50.0 - k, 0.1 * k, -0.05, 0.3 + 0.2 * k)
        img = _noise_frame(seed * 100 + k)
        time_ms = 1000 + round(k * 1000 / 30)
        msgs = sender.frame_messages(img, time_ms, *pose, HOME)
        jpeg = encode_jpeg(img, camera.jpeg_quality)
        frames.append(SentFrame(k, jpeg, tuple(sender.pack_all(msgs)), pose, time_ms))
    return frames


FRAMES = _send(FRONT_CAMERA, 3)
SIDE_FRAMES = _send(SIDE_CAMERA, 3, seed=1)


def _feed_all(
    receiver: VideoReceiver, packets: list[bytes], t0: float = 0.0, dt: float = 1e-3
) -> list[ReceivedFrame]:
    out: list[ReceivedFrame] = []
    for i, p in enumerate(packets):
        out.extend(receiver.feed_bytes(p, t0 + i * dt))
    return out


def _assert_matches(frame: ReceivedFrame, sent: SentFrame, camera: CameraStream) -> None:
    assert frame.jpeg_bytes == sent.jpeg
    assert frame.image_index == sent.image_index
    assert (frame.sysid, frame.compid, frame.camera_id) == (
        SYSID,
        camera.component_id,
        camera.camera_id,
    )
    expected = cv2.imdecode(np.frombuffer(sent.jpeg, np.uint8), cv2.IMREAD_COLOR)
    np.testing.assert_array_equal(frame.image, expected)


def test_complete_frame_is_reassembled_byte_for_byte_with_its_capture_pose() -> None:
    receiver = VideoReceiver()
    sent = FRAMES[1]
    (frame,) = _feed_all(receiver, list(sent.packets), t0=5.0)
    _assert_matches(frame, sent, FRONT_CAMERA)
    north, east, down, roll, pitch, yaw = sent.pose
    lat, lon, alt = geodetic_from_ned(HOME, north, east, down)
    assert frame.capture_time_boot_ms == sent.time_boot_ms
    # degE7 and mm quantise the position to about 1 cm.
    assert frame.position.lat_rad == pytest.approx(lat, abs=1e-9)
    assert frame.position.lon_rad == pytest.approx(lon, abs=1e-9)
    assert frame.position.alt_m == pytest.approx(alt, abs=1e-3)
    assert frame.position.relative_alt_m == pytest.approx(-down, abs=1e-3)
    np.testing.assert_allclose(frame.attitude_q, quaternion_from_euler(roll, pitch, yaw), atol=1e-7)
    assert frame.received_at_s == pytest.approx(5.0 + (len(sent.packets) - 1) * 1e-3)
    assert receiver.stats.frames_completed == 1 and receiver.stats.frames_dropped == 0
    assert receiver.buffered_bytes == 0 and receiver.frames_in_flight == 0


@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_chunks_out_of_order_within_a_frame_still_reassemble(data: st.DataObject) -> None:
    receiver = VideoReceiver()
    stream: list[bytes] = []
    for sent in FRAMES:
        chunks = data.draw(st.permutations(sent.packets[2:]))
        stream.extend([sent.packets[0], sent.packets[1], *chunks])
    out = _feed_all(receiver, stream)
    assert len(out) == len(FRAMES)
    for frame, sent in zip(out, FRAMES, strict=True):
        _assert_matches(frame, sent, FRONT_CAMERA)


@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_duplicated_packets_change_nothing(data: st.DataObject) -> None:
    receiver = VideoReceiver()
    stream: list[bytes] = []
    for sent in FRAMES:
        frame_packets = list(sent.packets)
        copies = data.draw(st.lists(st.integers(0, len(frame_packets) - 1), max_size=8))
        for idx in copies:
            # A repeat arrives some time after the original but before the next frame.
            later = data.draw(st.integers(idx + 1, len(frame_packets)))
            frame_packets.insert(later, sent.packets[idx])
        stream.extend(frame_packets)
    out = _feed_all(receiver, stream)
    assert [f.image_index for f in out] == [0, 1, 2]
    for frame, sent in zip(out, FRAMES, strict=True):
        _assert_matches(frame, sent, FRONT_CAMERA)
    assert receiver.stats.frames_dropped == 0


def _kind(packet: bytes) -> int:
    """Message id of a packed MAVLink 2 packet (bytes 7..9 of the header)."""
    return int.from_bytes(packet[7:10], "little")


CAPTURE_ID = mavlink2.MAVLINK_MSG_ID_CAMERA_IMAGE_CAPTURED
HANDSHAKE_ID = mavlink2.MAVLINK_MSG_ID_DATA_TRANSMISSION_HANDSHAKE


def _outcomes(frames: list[SentFrame], keep: list[list[bool]]) -> tuple[set[int], int, int]:
    """What an ideal receiver must do when only the kept packets arrive, in order.

    Returns (frames that complete, frames dropped incomplete, frames dropped unpaired).
    """
    complete, incomplete, unpaired = set(), 0, 0
    for sent, mask in zip(frames, keep, strict=True):
        capture, handshake, chunks = mask[0], mask[1], mask[2:]
        if capture and handshake and all(chunks):
            complete.add(sent.image_index)
        elif capture and handshake:
            incomplete += 1
        elif handshake:
            unpaired += 1
    return complete, incomplete, unpaired


@settings(max_examples=100, deadline=None)
@given(data=st.data())
def test_lost_packets_give_exactly_the_complete_frames_and_count_the_rest(
    data: st.DataObject,
) -> None:
    keep = [
        data.draw(st.lists(st.booleans(), min_size=len(s.packets), max_size=len(s.packets)))
        for s in FRAMES
    ]
    receiver = VideoReceiver()
    stream = [
        p for s, m in zip(FRAMES, keep, strict=True) for p, k in zip(s.packets, m, strict=True) if k
    ]
    out = _feed_all(receiver, stream)
    receiver.expire(1e6)
    complete, incomplete, unpaired = _outcomes(FRAMES, keep)
    assert {f.image_index for f in out} == complete
    for frame in out:
        _assert_matches(frame, FRAMES[frame.image_index], FRONT_CAMERA)
    s = receiver.stats
    assert s.dropped_missing_chunks + s.dropped_timeout == incomplete
    assert s.dropped_unpaired == unpaired
    assert receiver.buffered_bytes == 0


def _forge(mav: mavlink2.MAVLink, draw: st.DataObject) -> bytes:
    """A syntactically valid but hostile packet: random fields in every video message."""
    kind = draw.draw(st.sampled_from(["capture", "handshake", "chunk"]))
    u16 = st.integers(0, 65_535)
    if kind == "chunk":
        payload = draw.draw(st.binary(min_size=253, max_size=253))
        msg: mavlink2.MAVLink_message = mavlink2.MAVLink_encapsulated_data_message(
            draw.draw(u16), payload
        )
    elif kind == "handshake":
        msg = mavlink2.MAVLink_data_transmission_handshake_message(
            draw.draw(st.integers(0, 255)),
            draw.draw(st.one_of(st.integers(0, 5000), st.integers(0, 2**32 - 1))),
            draw.draw(u16),
            draw.draw(u16),
            draw.draw(st.one_of(st.integers(0, 25), u16)),
            draw.draw(st.sampled_from([253, 0, 100, 255])),
            draw.draw(st.integers(0, 100)),
        )
    else:
        msg = mavlink2.MAVLink_camera_image_captured_message(
            draw.draw(st.integers(0, 2**32 - 1)), 0, draw.draw(st.integers(0, 255)),
            0, 0, 0, 0, [1.0, 0.0, 0.0, 0.0], draw.draw(st.integers(0, 5)), 1, b"",
        )  # fmt: skip
    return bytes(msg.pack(mav))


@settings(max_examples=100, deadline=None)
@given(data=st.data())
def test_hostile_stream_never_crashes_and_never_exceeds_the_memory_bound(
    data: st.DataObject,
) -> None:
    limits = ReceiverLimits(max_frame_bytes=4096, max_frames_in_flight=2, max_sources=4)
    receiver = VideoReceiver(limits)
    bound = limits.max_frames_in_flight * limits.max_frame_bytes
    forgers = [mavlink2.MAVLink(None, srcSystem=SYSID, srcComponent=c) for c in (100, 101, 102)]
    stream = [p for s in FRAMES + SIDE_FRAMES for p in s.packets]
    if data.draw(st.booleans()):
        stream = data.draw(st.permutations(stream))
    t = 0.0
    for packet in stream:
        action = data.draw(
            st.sampled_from(["keep", "drop", "duplicate", "forge", "truncate", "junk"])
        )
        if action == "drop":
            continue
        if action == "duplicate":
            receiver.feed_bytes(packet, t)
        if action == "forge":
            packet = _forge(data.draw(st.sampled_from(forgers)), data)
        elif action == "truncate":
            packet = packet[: data.draw(st.integers(0, len(packet) - 1))]
        elif action == "junk":
            packet = data.draw(st.binary(max_size=64)) + packet
        t += data.draw(st.floats(0.0, 0.5))
        out = receiver.feed_bytes(packet, t)
        assert receiver.buffered_bytes <= bound
        assert receiver.frames_in_flight <= limits.max_frames_in_flight
        for frame in out:
            assert frame.image.dtype == np.uint8 and frame.image.ndim == 3
            assert len(frame.jpeg_bytes) <= limits.max_frame_bytes
        st_ = receiver.stats
        assert st_.handshakes_received == (
            st_.frames_completed
            + st_.frames_dropped
            + st_.handshakes_refused
            + receiver.frames_in_flight
        )


@settings(max_examples=60, deadline=None)
@given(junk=st.binary(min_size=1, max_size=3000))
def test_random_bytes_through_the_parser_leave_the_receiver_working(junk: bytes) -> None:
    receiver = VideoReceiver()
    receiver.feed_bytes(junk, 0.0)
    # The parser may still be inside a phantom packet started by the junk; it resynchronises
    # within a frame, so the frame after the first must come through whole.
    out = _feed_all(receiver, [p for s in FRAMES for p in s.packets], t0=1.0)
    assert FRAMES[2].jpeg in {f.jpeg_bytes for f in out}
    assert receiver.buffered_bytes == 0


def _packet(msg: mavlink2.MAVLink_message, seq: int, compid: int = 100) -> bytes:
    """`msg` packed as the front camera would, with MAVLink packet sequence number `seq`."""
    mav = mavlink2.MAVLink(None, srcSystem=SYSID, srcComponent=compid)
    mav.seq = seq % 256
    return bytes(msg.pack(mav))


def _handshake(size: int, packets: int, width: int = 40, height: int = 30, **kw: int) -> bytes:
    """A handshake following FRAMES[0]'s capture message (seq 0), so at seq 1."""
    fields = dict(type=mavlink2.MAVLINK_DATA_STREAM_IMG_JPEG, size=size, width=width,
                  height=height, packets=packets, payload=253, jpg_quality=75)  # fmt: skip
    fields.update(kw)
    return _packet(mavlink2.MAVLink_data_transmission_handshake_message(**fields), seq=1)


def test_handshake_claiming_4_gb_is_refused_and_counted_without_allocating() -> None:
    receiver = VideoReceiver()
    size = 2**32 - 1
    _feed_all(receiver, [FRAMES[0].packets[0], _handshake(size, 65_535)])
    _feed_all(receiver, list(FRAMES[0].packets[2:]), t0=0.01)
    assert receiver.stats.refused_oversize == 1
    assert receiver.stats.chunks_orphan == len(FRAMES[0].packets) - 2
    assert receiver.buffered_bytes == 0 and receiver.frames_in_flight == 0


@pytest.mark.parametrize(
    ("handshake", "counter"),
    [
        (_handshake(1000, 3), "refused_inconsistent_handshake"),  # needs 4 packets
        (_handshake(1000, 4, payload=200), "refused_inconsistent_handshake"),
        (_handshake(0, 0), "refused_inconsistent_handshake"),
        (_handshake(1000, 4, width=0), "refused_inconsistent_handshake"),
        (
            _handshake(1000, 4, type=mavlink2.MAVLINK_DATA_STREAM_IMG_PNG),
            "refused_unsupported_type",
        ),
    ],
)
def test_inconsistent_or_foreign_handshakes_are_refused_and_counted(
    handshake: bytes, counter: str
) -> None:
    receiver = VideoReceiver()
    _feed_all(receiver, [FRAMES[0].packets[0], handshake])
    assert getattr(receiver.stats, counter) == 1
    assert receiver.frames_in_flight == 0


def test_incomplete_frame_times_out_on_the_receiver_clock() -> None:
    limits = ReceiverLimits(frame_timeout_s=0.5)
    receiver = VideoReceiver(limits)
    _feed_all(receiver, list(FRAMES[0].packets[:-1]), t0=10.0)
    assert receiver.frames_in_flight == 1 and receiver.buffered_bytes > 0
    assert receiver.expire(10.4) == 0 and receiver.frames_in_flight == 1
    assert receiver.expire(10.6) == 1
    assert receiver.stats.dropped_timeout == 1
    assert receiver.buffered_bytes == 0 and receiver.frames_in_flight == 0
    # The last chunk arriving after the timeout belongs to no frame.
    assert receiver.feed_bytes(FRAMES[0].packets[-1], 10.7) == []
    assert receiver.stats.chunks_orphan == 1


def test_next_capture_ends_an_incomplete_frame_as_missing_chunks() -> None:
    receiver = VideoReceiver()
    lossy = [p for i, p in enumerate(FRAMES[0].packets) if i != 3]
    out = _feed_all(receiver, lossy + list(FRAMES[1].packets))
    assert [f.image_index for f in out] == [1]
    assert receiver.stats.dropped_missing_chunks == 1


def test_valid_framing_of_a_corrupt_jpeg_is_dropped_as_bad_jpeg() -> None:
    receiver = VideoReceiver()
    garbage = bytes(range(256)) * 4
    chunks = [
        _packet(mavlink2.MAVLink_encapsulated_data_message(
            i, garbage[i * 253 : (i + 1) * 253].ljust(253, b"\0")), seq=2 + i)
        for i in range(5)
    ]  # fmt: skip
    out = _feed_all(receiver, [FRAMES[0].packets[0], _handshake(len(garbage), 5), *chunks])
    assert out == [] and receiver.stats.dropped_bad_jpeg == 1


def test_jpeg_whose_size_differs_from_the_handshake_is_dropped() -> None:
    receiver = VideoReceiver()
    sent = FRAMES[0]
    packets = list(sent.packets)
    packets[1] = _handshake(len(sent.jpeg), len(packets) - 2, width=41)
    assert _feed_all(receiver, packets) == []
    assert receiver.stats.dropped_size_mismatch == 1


def test_conflicting_chunk_for_a_seqnr_drops_the_frame_as_forged() -> None:
    receiver = VideoReceiver()
    sent = FRAMES[0]
    # A forger that also gets the sequence number right (seq 2 is chunk 0's).
    forged = _packet(mavlink2.MAVLink_encapsulated_data_message(0, bytes(253)), seq=2)
    out = _feed_all(receiver, [*sent.packets[:3], forged, *sent.packets[3:]])
    assert out == [] and receiver.stats.dropped_conflicting_chunks == 1
    assert receiver.stats.chunks_orphan == len(sent.packets) - 3


def test_chunk_off_the_handshake_sequence_cannot_fill_a_gap() -> None:
    receiver = VideoReceiver()
    sent = FRAMES[0]
    # The frame misses chunk 2 (packet 4); a chunk 2 at the wrong sequence number arrives.
    stranger = _packet(mavlink2.MAVLink_encapsulated_data_message(2, bytes(253)), seq=40)
    out = _feed_all(receiver, [*sent.packets[:4], stranger, *sent.packets[5:]])
    assert out == [] and receiver.stats.chunks_wrong_sequence == 1
    assert receiver.frames_in_flight == 1
    # The real chunk still completes the frame.
    (frame,) = receiver.feed_bytes(sent.packets[4], 0.1)
    _assert_matches(frame, sent, FRONT_CAMERA)


def test_capture_whose_frame_vanished_is_not_paired_with_the_next_handshake() -> None:
    receiver = VideoReceiver()
    # Frame 0's capture arrives, then everything else of frame 0 and frame 1's capture is
    # lost: order alone would pair frame 1's image with frame 0's pose.
    out = _feed_all(receiver, [FRAMES[0].packets[0], *FRAMES[1].packets[1:]])
    assert out == []
    assert receiver.stats.dropped_unpaired == 1 and receiver.stats.frames_completed == 0


def test_chunk_with_seqnr_beyond_the_handshake_is_ignored() -> None:
    receiver = VideoReceiver()
    sent = FRAMES[0]
    stray = _packet(mavlink2.MAVLink_encapsulated_data_message(500, bytes(253)), seq=2)
    out = _feed_all(receiver, [*sent.packets[:2], stray, *sent.packets[2:]])
    assert [f.image_index for f in out] == [0]
    assert receiver.stats.chunks_out_of_range == 1


def test_front_and_side_cameras_interleaved_reassemble_per_component() -> None:
    receiver = VideoReceiver()
    stream: list[bytes] = []
    for front, side in zip(FRAMES, SIDE_FRAMES, strict=True):
        a, b = list(front.packets), list(side.packets)
        while a or b:
            if a:
                stream.append(a.pop(0))
            if b:
                stream.append(b.pop(0))
    out = _feed_all(receiver, stream)
    fronts = [f for f in out if f.compid == FRONT_CAMERA.component_id]
    sides = [f for f in out if f.compid == SIDE_CAMERA.component_id]
    for frame, sent in zip(fronts, FRAMES, strict=True):
        _assert_matches(frame, sent, FRONT_CAMERA)
    for frame, sent in zip(sides, SIDE_FRAMES, strict=True):
        _assert_matches(frame, sent, SIDE_CAMERA)


def test_frames_in_flight_are_capped_across_sources() -> None:
    receiver = VideoReceiver(ReceiverLimits(max_frames_in_flight=1))
    front, side = FRAMES[0], SIDE_FRAMES[0]
    out = _feed_all(receiver, [*front.packets[:2], *side.packets, *front.packets[2:]])
    assert [f.compid for f in out] == [FRONT_CAMERA.component_id]
    assert receiver.stats.refused_in_flight_limit == 1


def test_handshake_without_a_recent_capture_is_dropped_unpaired() -> None:
    receiver = VideoReceiver(ReceiverLimits(pairing_window_s=0.2))
    sent = FRAMES[0]
    assert _feed_all(receiver, list(sent.packets[1:])) == []
    receiver.feed_bytes(sent.packets[0], 1.0)
    assert _feed_all(receiver, list(sent.packets[1:]), t0=1.5) == []
    assert receiver.stats.dropped_unpaired == 2


def test_bad_limits_and_clock_values_are_refused() -> None:
    with pytest.raises(ValueError, match="max_frame_bytes"):
        ReceiverLimits(max_frame_bytes=2**32)
    with pytest.raises(ValueError, match="frame_timeout_s"):
        ReceiverLimits(frame_timeout_s=0.0)
    with pytest.raises(ValueError, match="now_s"):
        VideoReceiver().feed_bytes(b"", math.nan)


def test_lossy_delayed_link_delivers_complete_frames_late_by_the_link_delay() -> None:
    frames = _send(FRONT_CAMERA, 40, seed=3)
    line: DelayLine[tuple[int, int, bytes]] = DelayLine(
        LinkConfig(delay_s=0.1, jitter_s=0.02, packet_loss=0.01, frame_drop=0.1, seed=9)
    )
    receiver = VideoReceiver()
    delivered: list[list[bool]] = [[False] * len(f.packets) for f in frames]
    out: list[ReceivedFrame] = []
    for k, sent in enumerate(frames):
        t_send = k / 30.0
        line.push_group(t_send, [(k, i, p) for i, p in enumerate(sent.packets)])
        for frame_k, i, p in line.pop_due(t_send):
            delivered[frame_k][i] = True
            out.extend(receiver.feed_bytes(p, t_send))
    for frame_k, i, p in line.pop_due(100.0):
        delivered[frame_k][i] = True
        out.extend(receiver.feed_bytes(p, 2.0))
    receiver.expire(100.0)
    complete, incomplete, unpaired = _outcomes(frames, delivered)
    assert {f.image_index for f in out} == complete
    assert incomplete > 0  # this seed loses single packets inside delivered frames
    assert receiver.stats.dropped_missing_chunks + receiver.stats.dropped_timeout == incomplete
    assert receiver.stats.dropped_unpaired == unpaired
    polled = [f for f in out if f.received_at_s < 2.0]
    assert len(polled) > len(out) // 2
    for frame in out:
        assert frame.jpeg_bytes == frames[frame.image_index].jpeg
    for frame in polled:
        # Polled once per 1/30 s frame, so a frame shows up within one poll of its delay
        # (capture time_boot_ms is 1000 ms at sim time 0).
        latency = frame.received_at_s - (frame.capture_time_boot_ms - 1000) / 1000.0
        assert 0.1 <= latency <= 0.1 + 0.02 + 1 / 30 + 1e-9


def test_sources_filling_max_size_frames_stay_within_the_memory_bound() -> None:
    limits = ReceiverLimits(max_frame_bytes=4000, max_frames_in_flight=2)
    receiver = VideoReceiver(limits)
    packets = -(-limits.max_frame_bytes // 253)
    for compid in (100, 101, 102):
        capture = mavlink2.MAVLink_camera_image_captured_message(
            0, 0, 1, 0, 0, 0, 0, [1.0, 0.0, 0.0, 0.0], 0, 1, b""
        )
        handshake = mavlink2.MAVLink_data_transmission_handshake_message(
            mavlink2.MAVLINK_DATA_STREAM_IMG_JPEG, limits.max_frame_bytes, 10, 10, packets, 253, 75
        )
        stream = [_packet(capture, 0, compid), _packet(handshake, 1, compid)]
        # Every chunk but one, so that nothing completes and everything stays buffered.
        stream += [
            _packet(mavlink2.MAVLink_encapsulated_data_message(i, bytes([7]) * 253), 2 + i, compid)
            for i in range(1, packets)
        ]
        _feed_all(receiver, stream)
        assert receiver.buffered_bytes <= limits.max_frames_in_flight * limits.max_frame_bytes
    assert receiver.frames_in_flight == 2 and receiver.stats.refused_in_flight_limit == 1
    assert receiver.buffered_bytes == 2 * (limits.max_frame_bytes - 253)


def test_heartbeats_between_groups_keep_the_sequence_rule_satisfied() -> None:
    sender = VideoSender(SIDE_CAMERA, system_id=SYSID)
    receiver = VideoReceiver()
    out: list[ReceivedFrame] = []
    for k in range(3):
        receiver.feed_bytes(sender.pack(sender.heartbeat()), k * 0.1)
        group = sender.frame_messages(_noise_frame(k), 1000, 0.0, 0.0, -40.0, 0.0, 0.0, 0.0, HOME)
        out.extend(_feed_all(receiver, sender.pack_all(group), t0=k * 0.1 + 0.01))
    assert [f.image_index for f in out] == [0, 1, 2]
    assert receiver.stats.chunks_wrong_sequence == 0 and receiver.stats.frames_dropped == 0


def _telemetry_packets() -> list[bytes]:
    """Non-video packets a ground station also parses: telemetry, a string field, arrays, a
    MAVLink 1 packet, a signed one and an id no dialect knows (decoded as unknown)."""
    mav = mavlink2.MAVLink(None, srcSystem=SYSID, srcComponent=1)
    out = [mav.heartbeat_encode(1, 3, 81, 10, 4).pack(mav),
           mav.attitude_encode(1234, 0.1, -0.2, 1.5, 0.01, 0.02, -0.03).pack(mav),
           mav.param_value_encode(b"ROLL_LIMIT_DEG", 45.0, 9, 300, 7).pack(mav),
           mav.mission_current_encode(2).pack(mav),
           mav.heartbeat_encode(1, 3, 81, 10, 4).pack(mav, force_mavlink1=True)]
    unknown = bytearray(out[3])
    unknown[7:10] = bytes((0x39, 0x30, 0x00))  # msgid 12345: not in the dialect
    out.append(bytes(unknown))
    signer = mavlink2.MAVLink(None, srcSystem=SYSID, srcComponent=1)
    signer.signing.secret_key = bytes(range(32))
    signer.signing.sign_outgoing = True
    out.append(signer.attitude_encode(99, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0).pack(signer))
    return out


TELEMETRY = _telemetry_packets()


def _parse_chunks(parser: mavlink2.MAVLink, chunks: list[bytes]) -> list[mavlink2.MAVLink_message]:
    out: list[mavlink2.MAVLink_message] = []
    for chunk in chunks:
        out.extend(parser.parse_buffer(chunk) or [])
    return out


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_video_parser_decodes_what_pymavlink_decodes_with_the_same_counters(
        data: st.DataObject) -> None:
    packets = [p for f in FRAMES + SIDE_FRAMES for p in f.packets]
    for i, t in enumerate(TELEMETRY):
        packets.insert(data.draw(st.integers(0, len(packets)), label=f"at{i}"), t)
    chunks: list[bytes] = []
    for p in packets[: data.draw(st.integers(1, len(packets)), label="n")]:
        action = data.draw(st.sampled_from(["keep", "keep", "flip", "cut", "junk", "join"]))
        if action == "flip":
            i = data.draw(st.integers(0, len(p) - 1))
            p = p[:i] + bytes([p[i] ^ 0x10]) + p[i + 1 :]
        elif action == "cut":
            p = p[: data.draw(st.integers(0, len(p)))]
        elif action == "junk":
            p = data.draw(st.binary(max_size=20)) + p
        elif action == "join" and chunks:
            p = chunks.pop() + p
        chunks.append(p)
    reference = mavlink2.MAVLink(None)
    fast = MavlinkVideoParser(None)
    reference.robust_parsing = fast.robust_parsing = True
    expected, got = _parse_chunks(reference, chunks), _parse_chunks(fast, chunks)
    assert [m.get_type() for m in got] == [m.get_type() for m in expected]
    for a, b in zip(expected, got, strict=True):
        assert bytes(a.get_msgbuf()) == bytes(b.get_msgbuf())
        if a.get_type() == "ENCAPSULATED_DATA":
            assert (b.seqnr, bytes(b.data), b.get_seq(), b.get_srcSystem(),
                    b.get_srcComponent()) == (a.seqnr, bytes(a.data), a.get_seq(),
                                              a.get_srcSystem(), a.get_srcComponent())
        elif a.get_type() not in ("BAD_DATA", "UNKNOWN_12345"):
            assert b.to_dict() == a.to_dict() and vars(b.get_header()) == vars(a.get_header())
            assert (b.get_crc(), b.get_payload(), b.get_signed()) == (
                a.get_crc(), a.get_payload(), a.get_signed())
    for counter in ("total_packets_received", "total_receive_errors", "total_bytes_received"):
        assert getattr(fast, counter) == getattr(reference, counter)
