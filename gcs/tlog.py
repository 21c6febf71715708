"""Telemetry logs (``.tlog``): every MAVLink packet sent and received, as MAVProxy writes them.

The format is a bare sequence of records, each an 8-byte big-endian unsigned count of
microseconds since the Unix epoch (wall clock at record time) followed by one raw MAVLink
packet (v1 or v2, signature included). pymavlink's ``mavutil.mavlink_connection(path)``,
MAVProxy and the log tools read it.

The format has no direction field. The ground station's own packets carry its system id
(`gcs.codec.GCS_SYSTEM_ID` unless configured otherwise) and the vehicles' carry theirs, so
`read_tlog` tells sent from received by the source system id.
"""

from __future__ import annotations

import struct
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import BinaryIO, Literal

from gcs.codec import GCS_SYSTEM_ID, CodecConfig, MavlinkCodec, MAVLinkMessage

_STAMP = struct.Struct(">Q")
_V1_MAGIC = 0xFE
_V2_MAGIC = 0xFD
_V2_SIGNED_FLAG = 0x01
_V2_SIGNATURE_BYTES = 13

Direction = Literal["sent", "received"]


class TlogWriter:
    """Appends timestamped packets to a ``.tlog`` file (buffered; `flush` or close to persist)."""

    def __init__(self, path: str | Path, wall_clock: Callable[[], float] = time.time,
                 append: bool = False) -> None:
        self.path = Path(path)
        self._wall_clock = wall_clock
        self._file: BinaryIO | None = open(self.path, "ab" if append else "wb")  # noqa: SIM115
        self.records = 0

    def write(self, packet: bytes, timestamp_us: int | None = None) -> None:
        """Record one raw packet, stamped now (or at `timestamp_us`, Unix epoch)."""
        if self._file is None:
            raise ValueError(f"tlog {self.path} is closed")
        if not packet:
            raise ValueError("tlog record needs a non-empty packet")
        stamp = int(self._wall_clock() * 1e6) if timestamp_us is None else timestamp_us
        if stamp < 0:
            raise ValueError(f"tlog timestamp must be >= 0 us, got {stamp}")
        self._file.write(_STAMP.pack(stamp))
        self._file.write(packet)
        self.records += 1

    def flush(self) -> None:
        if self._file is not None:
            self._file.flush()

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


@dataclass(frozen=True)
class TlogRecord:
    """One decoded record: when it was logged, the message, and whether we sent it."""

    timestamp_us: int
    msg: MAVLinkMessage
    direction: Direction

    @property
    def timestamp_s(self) -> float:
        return self.timestamp_us / 1e6


@dataclass
class TlogReadStats:
    """What `read_tlog` skipped: bad records (resynchronised byte by byte) and a cut tail."""

    records: int = 0
    bad_records: int = 0
    truncated_tail_bytes: int = 0
    last_error: str = ""


def _packet_length(data: bytes, start: int) -> int | None:
    """Length of the MAVLink packet starting at `start`, or None if no magic byte is there."""
    if start + 3 > len(data):
        return None
    magic = data[start]
    payload = data[start + 1]
    if magic == _V2_MAGIC:
        signed = data[start + 2] & _V2_SIGNED_FLAG
        return 12 + payload + (_V2_SIGNATURE_BYTES if signed else 0)
    if magic == _V1_MAGIC:
        return 8 + payload
    return None


def read_tlog(path: str | Path, gcs_system_id: int = GCS_SYSTEM_ID,
              stats: TlogReadStats | None = None) -> Iterator[TlogRecord]:
    """Decode a ``.tlog`` with the ground station's codec, record by record.

    `direction` is "sent" for packets whose source system id is `gcs_system_id`. Records that do
    not decode are skipped (one byte at a time, until a record decodes again) and counted in
    `stats`, as is an incomplete last record (a log cut by a crash).
    """
    data = Path(path).read_bytes()
    counters = stats if stats is not None else TlogReadStats()
    codec = MavlinkCodec(CodecConfig(system_id=gcs_system_id))
    offset = 0
    while offset + _STAMP.size < len(data):
        start = offset + _STAMP.size
        length = _packet_length(data, start)
        if length is not None and start + length > len(data):
            counters.truncated_tail_bytes = len(data) - offset
            return
        messages = codec.decode(data[start:start + length]) if length is not None else []
        if len(messages) != 1 or codec.pending_bytes():
            counters.bad_records += 1
            counters.last_error = codec.stats.last_error or f"no MAVLink packet at byte {start}"
            codec = MavlinkCodec(CodecConfig(system_id=gcs_system_id))
            offset += 1
            continue
        (stamp,) = _STAMP.unpack_from(data, offset)
        msg = messages[0]
        direction: Direction = "sent" if msg.get_srcSystem() == gcs_system_id else "received"
        counters.records += 1
        yield TlogRecord(int(stamp), msg, direction)
        offset = start + length  # type: ignore[operator]
    if offset < len(data):
        counters.truncated_tail_bytes = len(data) - offset
