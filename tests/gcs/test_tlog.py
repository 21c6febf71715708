"""tlog recording and replay: our reader and pymavlink's agree, direction by system id."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.codec import CodecConfig, MavlinkCodec, raw_packet
from gcs.tlog import TlogReadStats, TlogWriter, read_tlog


def _messages(n: int) -> list[tuple[bytes, str]]:
    vehicle = MavlinkCodec(CodecConfig(system_id=1, component_id=1))
    gcs = MavlinkCodec()
    out = []
    for i in range(n):
        if i % 3 == 0:
            out.append((gcs.encode(gcs.mav.heartbeat_encode(6, 8, 0, 0, 4)), "sent"))
        else:
            out.append((vehicle.encode(vehicle.mav.attitude_encode(
                i, 0.1 * i, 0.0, 0.2, 0.0, 0.0, 0.0)), "received"))
    return out


def _fields(msg: mavlink2.MAVLink_message) -> tuple[object, ...]:
    return (msg.get_type(), msg.get_srcSystem(), msg.get_srcComponent(), msg.get_seq(),
            tuple(sorted(msg.to_dict().items())))


def test_pymavlink_and_our_reader_see_identical_messages(tmp_path: Path) -> None:
    path = tmp_path / "flight.tlog"
    records = _messages(30)
    with TlogWriter(path) as writer:
        for i, (packet, _) in enumerate(records):
            writer.write(packet, timestamp_us=1_700_000_000_000_000 + 1000 * i)
    ours = list(read_tlog(path))
    assert [r.direction for r in ours] == [d for _, d in records]
    assert [raw_packet(r.msg) for r in ours] == [p for p, _ in records]

    conn = mavutil.mavlink_connection(str(path))
    theirs = []
    while (msg := conn.recv_match()) is not None:
        theirs.append(msg)
    assert [_fields(m) for m in theirs] == [_fields(r.msg) for r in ours]
    assert [round(m._timestamp * 1e6) for m in theirs] == [r.timestamp_us for r in ours]


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.integers(1, 254), st.floats(-3.0, 3.0)), min_size=1, max_size=25),
       st.integers(min_value=1, max_value=2**40))
def test_written_records_read_back_in_order(tmp_path_factory: pytest.TempPathFactory,
                                            rows: list[tuple[int, float]], t0: int) -> None:
    path = tmp_path_factory.mktemp("tlog") / "x.tlog"
    packets = []
    with TlogWriter(path) as writer:
        for i, (sysid, roll) in enumerate(rows):
            codec = MavlinkCodec(CodecConfig(system_id=sysid, component_id=1))
            packet = codec.encode(codec.mav.attitude_encode(i, roll, 0, 0, 0, 0, 0))
            writer.write(packet, timestamp_us=t0 + i)
            packets.append(packet)
    back = list(read_tlog(path))
    assert [raw_packet(r.msg) for r in back] == packets
    assert [r.timestamp_us for r in back] == [t0 + i for i in range(len(rows))]
    assert all(r.direction == "received" for r in back)


def test_corrupt_record_is_skipped_and_cut_tail_counted(tmp_path: Path) -> None:
    path = tmp_path / "bad.tlog"
    records = _messages(6)
    with TlogWriter(path) as writer:
        for packet, _ in records:
            writer.write(packet, timestamp_us=123)
    data = bytearray(path.read_bytes())
    first_len = 8 + len(records[0][0])
    data[first_len + 8 + 12] ^= 0xFF  # inside the payload of record 2: CRC fails
    data = data[:-5]  # a crash cut the last record
    path.write_bytes(bytes(data))
    stats = TlogReadStats()
    back = list(read_tlog(path, stats=stats))
    expected = [records[0][0], *[p for p, _ in records[2:5]]]
    assert [raw_packet(r.msg) for r in back] == expected
    assert stats.bad_records >= 1 and stats.truncated_tail_bytes > 0


def test_writer_refuses_bad_records(tmp_path: Path) -> None:
    writer = TlogWriter(tmp_path / "w.tlog")
    with pytest.raises(ValueError, match="non-empty"):
        writer.write(b"")
    with pytest.raises(ValueError, match=">= 0"):
        writer.write(b"\xfd", timestamp_us=-1)
    writer.close()
    with pytest.raises(ValueError, match="closed"):
        writer.write(b"\xfd")
