"""The ground station's MAVLink codec: identity, chunking, garbage, signing."""

from __future__ import annotations

import random
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.codec import CodecConfig, MavlinkCodec, SigningConfig, raw_packet

KEY = bytes(range(32))


def vehicle_packets(n: int, sysid: int = 1) -> list[bytes]:
    """Packets as a vehicle (its own pymavlink packer) would send them."""
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)
    packets = []
    for i in range(n):
        msg = (mav.attitude_encode(i * 20, 0.01 * i, -0.02 * i, 0.5, 0.0, 0.1, 0.0) if i % 2
               else mav.heartbeat_encode(1, 3, 1, 10, 4))
        packets.append(bytes(msg.pack(mav)))
        mav.seq = (mav.seq + 1) % 256
    return packets


def test_encode_uses_gcs_identity_and_increments_sequence() -> None:
    codec = MavlinkCodec()
    first = codec.encode(codec.mav.heartbeat_encode(6, 8, 0, 0, 4))
    second = codec.encode(codec.mav.heartbeat_encode(6, 8, 0, 0, 4))
    decoded = MavlinkCodec().decode(first + second)
    assert [m.get_srcSystem() for m in decoded] == [255, 255]
    assert [m.get_srcComponent() for m in decoded] == [mavlink2.MAV_COMP_ID_MISSIONPLANNER] * 2
    assert [m.get_seq() for m in decoded] == [0, 1]
    assert first[0] == 0xFD  # MAVLink 2


def test_decoded_message_keeps_its_raw_bytes() -> None:
    packets = vehicle_packets(4)
    decoded = MavlinkCodec().decode(b"".join(packets))
    assert [raw_packet(m) for m in decoded] == packets


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(min_value=1, max_value=400), min_size=1, max_size=20))
def test_any_chunking_of_the_stream_decodes_the_same_messages(cuts: list[int]) -> None:
    stream = b"".join(vehicle_packets(12))
    codec = MavlinkCodec()
    out = []
    position = 0
    for cut in cuts:
        out += codec.decode(stream[position:position + cut])
        position += cut
    out += codec.decode(stream[position:])
    assert [raw_packet(m) for m in out] == vehicle_packets(12)
    assert codec.stats.bad_packets == 0


@settings(max_examples=60, deadline=None)
@given(st.lists(st.binary(min_size=1, max_size=30).map(
    lambda b: bytes(x for x in b if x not in (0xFD, 0xFE)) or b"\x00"), min_size=12,
    max_size=12))
def test_garbage_between_packets_is_counted_and_packets_survive(garbage: list[bytes]) -> None:
    packets = vehicle_packets(12)
    codec = MavlinkCodec()
    decoded = codec.decode(b"".join(g + p for g, p in zip(garbage, packets, strict=True)))
    assert [raw_packet(m) for m in decoded] == packets
    assert codec.stats.bad_packets >= 1


def test_random_bytes_never_raise() -> None:
    rng = random.Random(11)
    codec = MavlinkCodec()
    for _ in range(300):
        codec.decode(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))))
    # The decoder still works afterwards.
    codec.decode(b"\x00" * 300)
    assert len(codec.decode(b"".join(vehicle_packets(3)))) >= 2
    assert codec.stats.bad_packets > 0


def test_truncated_packet_is_completed_by_the_next_chunk() -> None:
    packet = vehicle_packets(1)[0]
    codec = MavlinkCodec()
    assert codec.decode(packet[:7]) == []
    assert codec.pending_bytes() == 7
    assert [raw_packet(m) for m in codec.decode(packet[7:])] == [packet]


def test_broken_crc_is_dropped_with_reason() -> None:
    packet = bytearray(vehicle_packets(1)[0])
    packet[-1] ^= 0x55
    codec = MavlinkCodec()
    assert codec.decode(bytes(packet) + vehicle_packets(1)[0]) != []
    assert codec.stats.bad_packets == 1
    assert "CRC" in codec.stats.last_error


def test_signed_link_round_trip_and_refusals() -> None:
    signing = SigningConfig(KEY, link_id=3)
    sender = MavlinkCodec(CodecConfig(system_id=1, component_id=1, signing=signing))
    receiver = MavlinkCodec(CodecConfig(signing=signing))
    packet = sender.encode(sender.mav.heartbeat_encode(1, 3, 1, 10, 4))
    assert packet[2] & 0x01  # incompat flag: signed
    (msg,) = receiver.decode(packet)
    assert msg.get_signed() and msg.get_link_id() == 3

    wrong = MavlinkCodec(CodecConfig(signing=SigningConfig(bytes(32))))
    assert wrong.decode(packet) == []
    assert "signature" in wrong.stats.last_error.lower()

    unsigned = vehicle_packets(1)[0]
    strict = MavlinkCodec(CodecConfig(signing=signing))
    assert strict.decode(unsigned) == []
    lenient = MavlinkCodec(CodecConfig(signing=SigningConfig(KEY, accept_unsigned=True)))
    assert len(lenient.decode(unsigned)) == 1


@pytest.mark.parametrize("kwargs, words", [
    ({"system_id": 0}, "system_id"), ({"system_id": 256}, "system_id"),
    ({"component_id": -1}, "component_id"),
])
def test_bad_codec_config_is_refused(kwargs: dict[str, Any], words: str) -> None:
    with pytest.raises(ValueError, match=words):
        CodecConfig(**kwargs)


def test_signing_key_must_be_32_bytes() -> None:
    with pytest.raises(ValueError, match="32 bytes"):
        SigningConfig(b"short")
