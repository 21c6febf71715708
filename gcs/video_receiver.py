"""Reassemble camera frames carried over MAVLink, with bounded memory and counted failures.

Shared by the ground-station daemon and the tests. Feed it every decoded MAVLink message
(`feed`) or raw link bytes (`feed_bytes`), together with the receiver's clock `now_s`; call
`expire(now_s)` now and then so that incomplete frames time out even on a silent link.
The framing it expects is `wireformat.video`'s, the one `sitl.video_sender` produces and
docs/video-framing.md specifies: per source (sysid, compid), CAMERA_IMAGE_CAPTURED, then
DATA_TRANSMISSION_HANDSHAKE (JPEG), then ENCAPSULATED_DATA packets indexed by seqnr.

Pairing rule: a handshake takes the CAMERA_IMAGE_CAPTURED received from the same source
immediately before it (no ENCAPSULATED_DATA or handshake of that source in between), at
most `pairing_window_s` earlier and not already paired (a repeated capture message with
the image_index just paired is ignored). A frame without such a capture message has no
pose, is useless to the estimators, and is dropped as `unpaired`. A new capture message
(new image_index) while a frame is still being assembled ends that frame: the camera
has moved on, so the frame lost a chunk and is dropped as `missing_chunks`.

Sequence rule: the messages of the image transfer protocol carry no frame number, so
nothing in them ties a handshake to its capture message or a data packet to its
handshake. Our sender therefore emits a frame's group on consecutive MAVLink packet
sequence numbers of the camera component (capture at s, handshake at s+1, chunk i at
s+2+i, modulo 256), and with `require_consecutive_seq` (the default) the receiver pairs a
handshake only with a capture at seq-1 and accepts chunk i only at handshake seq+1+i.
Without it, losing a frame's handshake could let that frame's chunks fill the gaps of the
frame before, or give the next frame a stale pose; with it, that needs the frame length
to be a multiple of 256 packets as well.

Memory: data chunks are stored as they arrive, never pre-allocated from what a handshake
claims, a handshake above `max_frame_bytes` is refused, and at most `max_frames_in_flight`
frames are assembled at once, so buffered image data never exceeds
``max_frames_in_flight * max_frame_bytes`` whatever arrives.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any, TypeVar

import cv2
import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from pymavlink.generator.mavcrc import mcrf4xx, x25crc

from wireformat.video import ENCAPSULATED_PAYLOAD_BYTES

Source = tuple[int, int]
"""(MAVLink system id, component id) of the camera sending a stream."""


_ENCAPSULATED_ID = mavlink2.MAVLINK_MSG_ID_ENCAPSULATED_DATA
_ENCAPSULATED_HEADER_ID = bytes((_ENCAPSULATED_ID & 0xFF, (_ENCAPSULATED_ID >> 8) & 0xFF,
                                 _ENCAPSULATED_ID >> 16))
_ENCAPSULATED_CRC_EXTRA = bytes((mavlink2.MAVLink_encapsulated_data_message.crc_extra,))
_ENCAPSULATED_PAYLOAD_LEN = 2 + ENCAPSULATED_PAYLOAD_BYTES


def _crc_with_extra(crc_bytes: bytes, extra: bytes) -> int:
    """X.25 CRC (CRC-16/MCRF4XX) of a packet's bytes after the magic, then its CRC extra."""
    if mcrf4xx is not None:
        return int(mcrf4xx(extra, mcrf4xx(crc_bytes, 0xFFFF)))
    return int(x25crc(crc_bytes + extra).crc)


class MavlinkVideoParser(mavlink2.MAVLink):  # type: ignore[misc]
    """pymavlink's MAVLink 2 parser, with whole unsigned packets decoded without its state
    machine and unsigned ENCAPSULATED_DATA packets decoded directly.

    A flight's video is ~40,000 ENCAPSULATED_DATA packets; pymavlink's generic path steps a
    state machine per call and unpacks each packet into 255 integers to rebuild the data as
    a list. This one checks the same things (length, X.25 CRC with the message's CRC extra,
    computed once over the packet) and builds the same message, with `data` as the 253
    bytes themselves (`VideoReceiver` takes either), and keeps the parser's counters as
    pymavlink would. A buffer holding exactly one whole unsigned MAVLink 2 packet (what a
    link delivers datagram by datagram), of any message, skips the state machine: it goes
    to `decode` (pymavlink's for every other message) as the state machine would hand it
    over. Everything else -- a signed packet, a bad CRC or any other decode error, a cut,
    joined or junk-prefixed buffer, every packet while bytes are pending or a signing key is
    set -- goes through pymavlink's own code, errors and counters included.
    """

    def _decode_encapsulated(self, buf: Any) -> Any:
        """The ENCAPSULATED_DATA message of one whole unsigned packet, or None."""
        if not (len(buf) >= 13 and buf[0] == mavlink2.PROTOCOL_MARKER_V2 and buf[2] == 0
                and buf[7:10] == _ENCAPSULATED_HEADER_ID and buf[1] == len(buf) - 12
                and self.signing.secret_key is None):
            return None
        crc = buf[-2] | (buf[-1] << 8)
        if crc != _crc_with_extra(bytes(buf[1:-2]), _ENCAPSULATED_CRC_EXTRA):
            return None
        payload = bytes(buf[10:-2]).ljust(_ENCAPSULATED_PAYLOAD_LEN, b"\0")
        msg = mavlink2.MAVLink_encapsulated_data_message(
            payload[0] | (payload[1] << 8), payload[2:_ENCAPSULATED_PAYLOAD_LEN])
        msgbuf = bytearray(buf)
        msg._signed = False
        msg._msgbuf = msgbuf
        msg._payload = msgbuf[6:-2]
        msg._crc = crc
        msg._header = mavlink2.MAVLink_header(
            _ENCAPSULATED_ID, 0, buf[3], buf[1], buf[4], buf[5], buf[6])
        return msg

    def decode(self, msgbuf: bytearray) -> Any:
        msg = self._decode_encapsulated(msgbuf)
        return msg if msg is not None else super().decode(msgbuf)

    def _decode_whole_packet(self, s: Any) -> Any:
        """The message of a buffer that is exactly one whole unsigned MAVLink 2 packet
        decoding without error, as pymavlink's state machine would return it; else None."""
        n = len(s)
        if not (n >= 12 and s[0] == mavlink2.PROTOCOL_MARKER_V2 and s[2] == 0
                and s[1] == n - 12 and self.signing.secret_key is None):
            return None
        msg = self._decode_encapsulated(s)
        if msg is not None:
            return msg
        try:
            # Unsigned and no key: pymavlink's decode changes no parser state, so after an
            # error the buffer can still go through the state machine from the start.
            return super().decode(bytearray(s))
        except mavlink2.MAVError:
            return None

    def parse_buffer(self, s: Any) -> Any:
        msg = self._decode_whole_packet(s) if self.buf_len() == 0 else None
        if msg is None:
            return super().parse_buffer(s)
        # What pymavlink's parse_char and its legacy state machine leave behind for it.
        self.have_prefix_error = False
        self.expected_length = mavlink2.HEADER_LEN_V2 + 2
        self.total_bytes_received += len(s)
        self.total_packets_received += 1
        if self.callback is not None and self.callback_args is not None \
                and self.callback_kwargs is not None:
            self.callback(msg, *self.callback_args, **self.callback_kwargs)
        return [msg]


@dataclass(frozen=True)
class ReceiverLimits:
    """Bounds and timeouts of a `VideoReceiver`.

    max_frame_bytes: largest JPEG accepted; a bigger handshake is refused (default 2 MiB).
    max_frames_in_flight: frames being assembled at once, over all sources.
    frame_timeout_s: an incomplete frame is dropped this long after its handshake arrived.
    pairing_window_s: how old a CAMERA_IMAGE_CAPTURED may be when its handshake arrives.
    max_sources: sources whose latest capture message is remembered.
    require_consecutive_seq: enforce the framing's sequence rule (see the module docstring);
        turn off only for a sender that interleaves other messages into a frame group.
    """

    max_frame_bytes: int = 2 * 1024 * 1024
    max_frames_in_flight: int = 8
    frame_timeout_s: float = 1.0
    pairing_window_s: float = 1.0
    max_sources: int = 32
    require_consecutive_seq: bool = True

    def __post_init__(self) -> None:
        if not (1 <= self.max_frame_bytes <= 65_535 * ENCAPSULATED_PAYLOAD_BYTES):
            raise ValueError(
                "ReceiverLimits.max_frame_bytes must be in 1..65535*253 (uint16 seqnr), "
                f"got {self.max_frame_bytes}"
            )
        for name in ("max_frames_in_flight", "max_sources"):
            if getattr(self, name) < 1:
                raise ValueError(f"ReceiverLimits.{name} must be >= 1, got {getattr(self, name)}")
        for name in ("frame_timeout_s", "pairing_window_s"):
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0.0:
                raise ValueError(f"ReceiverLimits.{name} must be finite and > 0, got {value}")


@dataclass(frozen=True)
class CapturePosition:
    """Position at capture as CAMERA_IMAGE_CAPTURED carries it, in SI units.

    Convert to the local NED frame with `vision.geodesy.ned_from_geodetic`.
    """

    lat_rad: float
    lon_rad: float
    alt_m: float
    relative_alt_m: float


@dataclass(frozen=True)
class ReceivedFrame:
    """One camera frame received whole, with the pose and time of its capture.

    attitude_q is the aircraft body attitude [w, x, y, z] at capture (see
    `vision.frames.euler_from_quaternion`); image is the decoded BGR uint8 frame;
    received_at_s is the receiver clock when its last chunk arrived.
    """

    sysid: int
    compid: int
    camera_id: int
    image_index: int
    capture_time_boot_ms: int
    position: CapturePosition
    attitude_q: NDArray[np.float64]
    image: NDArray[np.uint8]
    jpeg_bytes: bytes
    received_at_s: float


@dataclass
class ReceiverStats:
    """What the receiver did, counted by outcome.

    Every handshake lands in exactly one place: ``handshakes_received == frames_completed +
    frames_dropped + handshakes_refused + frames in flight``.
    """

    handshakes_received: int = 0
    frames_completed: int = 0
    dropped_timeout: int = 0
    dropped_missing_chunks: int = 0
    dropped_bad_jpeg: int = 0
    dropped_unpaired: int = 0
    dropped_conflicting_chunks: int = 0
    dropped_size_mismatch: int = 0
    refused_oversize: int = 0
    refused_inconsistent_handshake: int = 0
    refused_unsupported_type: int = 0
    refused_in_flight_limit: int = 0
    handshakes_duplicate: int = 0
    captures_duplicate: int = 0
    captures_unused: int = 0
    chunks_accepted: int = 0
    chunks_duplicate: int = 0
    chunks_orphan: int = 0
    chunks_out_of_range: int = 0
    chunks_wrong_sequence: int = 0
    link_errors: int = 0

    @property
    def handshakes_refused(self) -> int:
        """Handshakes that never started a frame: refused, or repeats of an accepted one."""
        return (
            self.refused_oversize
            + self.refused_inconsistent_handshake
            + self.refused_unsupported_type
            + self.refused_in_flight_limit
            + self.handshakes_duplicate
        )

    @property
    def frames_dropped(self) -> int:
        """Frames whose handshake was accepted but which were never delivered."""
        return (
            self.dropped_timeout
            + self.dropped_missing_chunks
            + self.dropped_bad_jpeg
            + self.dropped_unpaired
            + self.dropped_conflicting_chunks
            + self.dropped_size_mismatch
        )


@dataclass
class _Capture:
    message: Any
    received_at_s: float
    seq: int


@dataclass
class _Assembly:
    size: int
    width: int
    height: int
    packets: int
    started_at_s: float
    capture: _Capture
    handshake_seq: int
    chunks: dict[int, bytes] = field(default_factory=dict)


_V = TypeVar("_V")


def _remember(
    table: OrderedDict[Source, _V], source: Source, value: _V, limits: ReceiverLimits
) -> None:
    """Store per-source state, forgetting the least recently updated source beyond the cap."""
    table[source] = value
    table.move_to_end(source)
    while len(table) > limits.max_sources:
        table.popitem(last=False)


class VideoReceiver:
    """Per-source reassembly of JPEG frames sent with the MAVLink image transmission protocol."""

    def __init__(self, limits: ReceiverLimits | None = None) -> None:
        self.limits = limits if limits is not None else ReceiverLimits()
        self.stats = ReceiverStats()
        self._assemblies: dict[Source, _Assembly] = {}
        self._captures: OrderedDict[Source, _Capture] = OrderedDict()
        self._last_paired_index: OrderedDict[Source, int] = OrderedDict()
        self._last_handshake: OrderedDict[Source, tuple[int, int, int]] = OrderedDict()
        self._parser = MavlinkVideoParser(None, srcSystem=255, srcComponent=190)
        self._parser.robust_parsing = True

    @property
    def buffered_bytes(self) -> int:
        """Image data currently held in incomplete frames."""
        return sum(len(c) for a in self._assemblies.values() for c in a.chunks.values())

    @property
    def frames_in_flight(self) -> int:
        """Frames currently being assembled."""
        return len(self._assemblies)

    def feed_bytes(self, data: bytes, now_s: float) -> list[ReceivedFrame]:
        """Parse raw link bytes with pymavlink and feed every message decoded from them."""
        self._check_time(now_s)
        out: list[ReceivedFrame] = []
        pending = bytes(data)
        # Every parse round consumes input or stops, so len(data) + 2 rounds always suffice;
        # the bound only guards against a parser that would not make progress.
        for _ in range(len(pending) + 2):
            try:
                messages = self._parser.parse_buffer(pending)
            except mavlink2.MAVError:
                # robust_parsing turns most errors into BAD_DATA; the rest is link noise too,
                # and the parser keeps its place, so drain what is left after it.
                self.stats.link_errors += 1
                pending = b""
                continue
            pending = b""
            if not messages:
                break
            for msg in messages:
                out.extend(self.feed(msg, now_s))
        return out

    def feed(self, msg: Any, now_s: float) -> list[ReceivedFrame]:
        """Consume one decoded MAVLink message received at `now_s`; frames it completes."""
        self.expire(now_s)
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self.stats.link_errors += 1
            return []
        source: Source = (int(msg.get_srcSystem()), int(msg.get_srcComponent()))
        if kind == "ENCAPSULATED_DATA":
            # Checked first: ~23 of a frame's 25 packets.
            frame = self._on_chunk(source, msg, now_s)
            return [] if frame is None else [frame]
        if kind == "CAMERA_IMAGE_CAPTURED":
            self._on_capture(source, msg, now_s)
        elif kind == "DATA_TRANSMISSION_HANDSHAKE":
            self._on_handshake(source, msg, now_s)
        return []

    def expire(self, now_s: float) -> int:
        """Drop the incomplete frames whose timeout has passed at `now_s`; how many it dropped."""
        self._check_time(now_s)
        if not self._assemblies:
            return 0
        timeout = self.limits.frame_timeout_s
        late = [s for s, a in self._assemblies.items() if now_s - a.started_at_s > timeout]
        for source in late:
            del self._assemblies[source]
        self.stats.dropped_timeout += len(late)
        return len(late)

    def _check_time(self, now_s: float) -> None:
        if not math.isfinite(now_s):
            raise ValueError(f"VideoReceiver: now_s must be finite, got {now_s}")

    def _on_capture(self, source: Source, msg: Any, now_s: float) -> None:
        pending = self._captures.get(source)
        if self._last_paired_index.get(source) == msg.image_index or (
            pending is not None and pending.message.image_index == msg.image_index
        ):
            # A repeat of a capture message already seen: pairing it again would give a
            # later frame a stale pose.
            self.stats.captures_duplicate += 1
            return
        current = self._assemblies.get(source)
        if current is not None and current.capture.message.image_index != msg.image_index:
            # The camera has moved on to its next frame, so the one in progress lost a chunk.
            del self._assemblies[source]
            self.stats.dropped_missing_chunks += 1
        if self._captures.pop(source, None) is not None:
            self.stats.captures_unused += 1
        _remember(self._captures, source, _Capture(msg, now_s, int(msg.get_seq())), self.limits)

    def _on_handshake(self, source: Source, msg: Any, now_s: float) -> None:
        # Whatever this handshake turns out to be, the capture message before it is spent:
        # pairing rule, it may only go with the handshake immediately after it.
        capture = self._captures.pop(source, None)
        self.stats.handshakes_received += 1
        if msg.type != mavlink2.MAVLINK_DATA_STREAM_IMG_JPEG:
            self.stats.refused_unsupported_type += 1
            return
        size, packets, payload = int(msg.size), int(msg.packets), int(msg.payload)
        width, height = int(msg.width), int(msg.height)
        if size > self.limits.max_frame_bytes:
            self.stats.refused_oversize += 1
            return
        if (
            size <= 0
            or payload != ENCAPSULATED_PAYLOAD_BYTES
            or packets != -(-size // ENCAPSULATED_PAYLOAD_BYTES)
            or width <= 0
            or height <= 0
        ):
            self.stats.refused_inconsistent_handshake += 1
            return
        if capture is None and self._last_handshake.get(source) == (size, width, height):
            # The accepted handshake again with no new capture announced: a repeated packet.
            self.stats.handshakes_duplicate += 1
            return
        if self._assemblies.pop(source, None) is not None:
            # A new frame began before the last one completed: one of its chunks was lost.
            self.stats.dropped_missing_chunks += 1
        if (
            capture is None
            or now_s - capture.received_at_s > self.limits.pairing_window_s
            or (
                self.limits.require_consecutive_seq
                and (int(msg.get_seq()) - capture.seq) % 256 != 1
            )
        ):
            self.stats.dropped_unpaired += 1
            return
        if len(self._assemblies) >= self.limits.max_frames_in_flight:
            self.stats.refused_in_flight_limit += 1
            return
        _remember(self._last_paired_index, source, capture.message.image_index, self.limits)
        _remember(self._last_handshake, source, (size, width, height), self.limits)
        self._assemblies[source] = _Assembly(
            size=size,
            width=width,
            height=height,
            packets=packets,
            started_at_s=now_s,
            capture=capture,
            handshake_seq=int(msg.get_seq()),
        )

    def _on_chunk(self, source: Source, msg: Any, now_s: float) -> ReceivedFrame | None:
        assembly = self._assemblies.get(source)
        if assembly is None:
            self.stats.chunks_orphan += 1
            if self._captures.pop(source, None) is not None:
                # Data after a capture message means that capture's handshake was lost; kept,
                # it would pair with the next frame's handshake and give it a stale pose.
                self.stats.captures_unused += 1
            return None
        seqnr = int(msg.seqnr)
        if not (0 <= seqnr < assembly.packets):
            self.stats.chunks_out_of_range += 1
            return None
        if self.limits.require_consecutive_seq and (
            int(msg.get_seq()) - assembly.handshake_seq - 1 - seqnr
        ) % 256:
            # Not sent right after this frame's handshake: a chunk of another frame of this
            # source (whose own handshake was lost) or a forgery. It must not fill a gap here.
            self.stats.chunks_wrong_sequence += 1
            return None
        raw = msg.data
        if type(raw) is not bytes:  # pymavlink's decode gives a list of ints
            raw = bytes(raw)
        if len(raw) != ENCAPSULATED_PAYLOAD_BYTES:
            self.stats.chunks_out_of_range += 1
            return None
        # Padding is not image data: storing only `size` bytes keeps the memory bound exact.
        data = raw[: assembly.size - seqnr * ENCAPSULATED_PAYLOAD_BYTES]
        known = assembly.chunks.get(seqnr)
        if known is not None:
            if known == data:
                self.stats.chunks_duplicate += 1
                return None
            # Two different payloads for one seqnr: a forged or cross-frame packet. Either
            # could be the real one, so the frame cannot be trusted.
            del self._assemblies[source]
            self.stats.dropped_conflicting_chunks += 1
            return None
        assembly.chunks[seqnr] = data
        self.stats.chunks_accepted += 1
        if len(assembly.chunks) < assembly.packets:
            return None
        del self._assemblies[source]
        return self._finish(source, assembly, now_s)

    def _finish(self, source: Source, assembly: _Assembly, now_s: float) -> ReceivedFrame | None:
        jpeg = b"".join(assembly.chunks[i] for i in range(assembly.packets))
        image = cv2.imdecode(np.frombuffer(jpeg, dtype=np.uint8), cv2.IMREAD_COLOR)
        if image is None:
            self.stats.dropped_bad_jpeg += 1
            return None
        if image.shape[0] != assembly.height or image.shape[1] != assembly.width:
            self.stats.dropped_size_mismatch += 1
            return None
        cap = assembly.capture.message
        self.stats.frames_completed += 1
        return ReceivedFrame(
            sysid=source[0],
            compid=source[1],
            camera_id=int(cap.camera_id),
            image_index=int(cap.image_index),
            capture_time_boot_ms=int(cap.time_boot_ms),
            position=CapturePosition(
                lat_rad=math.radians(cap.lat * 1e-7),
                lon_rad=math.radians(cap.lon * 1e-7),
                alt_m=cap.alt * 1e-3,
                relative_alt_m=cap.relative_alt * 1e-3,
            ),
            attitude_q=np.asarray(cap.q, dtype=np.float64),
            image=np.asarray(image, dtype=np.uint8),
            jpeg_bytes=jpeg,
            received_at_s=now_s,
        )
