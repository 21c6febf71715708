"""The SITL camera as an RTP/JPEG stream (RFC 2435) over UDP, as a bench camera sends video.

``[camera.front] stream = "rtp://HOST:PORT"`` sends every frame of that camera this way instead
of as MAVLink ENCAPSULATED_DATA: a real bench carries video on its own IP link (QGroundControl
listens for UDP video on port 5600), and the ground station reads it with FFmpeg
(`gcs.stream_camera`), which depacketises RFC 2435 with payload type 26 without an SDP file.

Packetising (RFC 2435 section 3): a baseline JPEG is split into its quantisation tables and the
entropy-coded scan (the bytes after the SOS segment, without EOI); each RTP packet carries the
8-byte JPEG header (fragment offset, type 0 = 4:2:2 / 1 = 4:2:0 luma sampling, Q = 255: tables
in band, width / 8, height / 8), the first packet of a frame also the quantisation-table header
and both 64-byte tables, then a slice of the scan; the last packet of a frame has the RTP marker
bit. The RTP timestamp is the capture time on the vehicle clock at 90 kHz, so the stream's own
timestamps space the frames as they were captured. The JPEG must use the standard Huffman
tables (libjpeg's default, not ``optimize``) and no restart markers, and be at most 2040 pixels
wide and high in multiples of 8 -- what RFC 2435's header can describe.

The datagrams go through the camera's video link model (`sitl.link_model.DelayLine`, [link]
video_delay_s, video_bandwidth_bps ...) as one group per frame, and leave when due.
"""

from __future__ import annotations

import contextlib
import socket
import struct
from dataclasses import dataclass
from urllib.parse import urlsplit

from sitl.link_model import DelayLine, LinkConfig

RTP_VERSION_BYTE = 0x80
JPEG_PAYLOAD_TYPE = 26
RTP_CLOCK_HZ = 90_000
DEFAULT_PAYLOAD_BYTES = 1400
"""RTP payload per datagram: under a 1500-byte Ethernet MTU with IP, UDP and RTP headers."""

_SOF0, _DQT, _SOS, _DRI = 0xC0, 0xDB, 0xDA, 0xDD


@dataclass(frozen=True)
class StreamUrl:
    """``rtp://HOST:PORT``: where the camera's RTP datagrams go."""

    host: str
    port: int


def parse_stream_url(text: str) -> StreamUrl:
    """`StreamUrl` of ``rtp://HOST:PORT``; ValueError naming the problem otherwise."""
    parts = urlsplit(text)
    if parts.scheme != "rtp":
        raise ValueError(f"camera stream {text!r}: only rtp://HOST:PORT (RTP/JPEG over UDP) "
                         f"is sent, got scheme {parts.scheme!r}")
    try:
        port = parts.port
    except ValueError:
        port = None
    if not parts.hostname or port is None or port == 0:
        raise ValueError(f"camera stream {text!r}: expected rtp://HOST:PORT")
    return StreamUrl(parts.hostname, port)


@dataclass(frozen=True)
class JpegParts:
    """What RFC 2435 carries of a baseline JPEG."""

    width_px: int
    height_px: int
    rtp_type: int
    tables: bytes
    scan: bytes


def jpeg_parts(jpeg: bytes) -> JpegParts:
    """Split a baseline JPEG into size, RFC 2435 type, quantisation tables and scan data."""
    if jpeg[:2] != b"\xff\xd8":
        raise ValueError("not a JPEG (no SOI marker)")
    tables: dict[int, bytes] = {}
    size: tuple[int, int] | None = None
    rtp_type: int | None = None
    i = 2
    while i + 4 <= len(jpeg):
        if jpeg[i] != 0xFF:
            raise ValueError(f"JPEG marker expected at byte {i}")
        marker = jpeg[i + 1]
        (length,) = struct.unpack(">H", jpeg[i + 2:i + 4])
        segment = jpeg[i + 4:i + 2 + length]
        if marker == _DQT:
            j = 0
            while j + 65 <= len(segment):
                if segment[j] >> 4:
                    raise ValueError("16-bit quantisation tables are not carried")
                tables[segment[j] & 0x0F] = segment[j + 1:j + 65]
                j += 65
        elif marker == _DRI:
            raise ValueError("restart markers are not carried (RFC 2435 types 0 and 1)")
        elif marker == _SOF0:
            height, width = struct.unpack(">HH", segment[1:5])
            size = (width, height)
            luma_sampling = segment[7]
            rtp_type = {0x21: 0, 0x22: 1}.get(luma_sampling)
            if rtp_type is None:
                raise ValueError(f"luma sampling {luma_sampling:#x} is not 4:2:2 or 4:2:0")
        elif marker == _SOS:
            if size is None or rtp_type is None or len(tables) < 2:
                raise ValueError("JPEG without a baseline frame header or its tables")
            width, height = size
            if width % 8 or height % 8 or not (8 <= width <= 2040 and 8 <= height <= 2040):
                raise ValueError(f"{width}x{height}: RFC 2435 carries multiples of 8 up to "
                                 f"2040 pixels")
            scan = jpeg[i + 2 + length:]
            if scan.endswith(b"\xff\xd9"):
                scan = scan[:-2]
            return JpegParts(width, height, rtp_type,
                             b"".join(tables[k] for k in sorted(tables)[:2]), scan)
        i += 2 + length
    raise ValueError("JPEG without a scan")


class RtpJpegPacketizer:
    """RTP/JPEG datagrams of successive frames of one source (sequence numbers run on)."""

    def __init__(self, ssrc: int, payload_bytes: int = DEFAULT_PAYLOAD_BYTES) -> None:
        if payload_bytes < 200:
            raise ValueError(f"payload_bytes must be >= 200, got {payload_bytes}")
        self.ssrc = ssrc & 0xFFFFFFFF
        self.payload_bytes = payload_bytes
        self.sequence = 0

    def packets(self, jpeg: bytes, capture_time_s: float) -> list[bytes]:
        """The datagrams of one frame captured at `capture_time_s` (vehicle clock)."""
        parts = jpeg_parts(jpeg)
        timestamp = round(capture_time_s * RTP_CLOCK_HZ) & 0xFFFFFFFF
        out: list[bytes] = []
        offset = 0
        while offset < len(parts.scan) or offset == 0:
            header = struct.pack(">I", offset & 0xFFFFFF) + bytes(
                (parts.rtp_type, 255, parts.width_px // 8, parts.height_px // 8))
            if offset == 0:
                header += struct.pack(">BBH", 0, 0, len(parts.tables)) + parts.tables
            chunk = parts.scan[offset:offset + self.payload_bytes - len(header)]
            offset += len(chunk)
            last = offset >= len(parts.scan)
            rtp = struct.pack(">BBHII", RTP_VERSION_BYTE,
                              (0x80 if last else 0) | JPEG_PAYLOAD_TYPE, self.sequence,
                              timestamp, self.ssrc)
            self.sequence = (self.sequence + 1) & 0xFFFF
            out.append(rtp + header + chunk)
            if last:
                break
        return out


class RtpJpegSender:
    """One camera's stream: frames into its video link model, due datagrams out of a UDP
    socket. Nothing blocks: a datagram the kernel refuses is counted and lost, as on Wi-Fi."""

    def __init__(self, url: StreamUrl, link: LinkConfig, ssrc: int) -> None:
        self.url = url
        self.link: DelayLine[bytes] = DelayLine(link)
        self.packetizer = RtpJpegPacketizer(ssrc)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.datagrams_sent = 0
        self.datagrams_refused = 0

    def push_frame(self, jpeg: bytes, capture_time_s: float) -> bool:
        """Queue one frame; False when the link dropped it whole (full queue, frame_drop)."""
        packets = self.packetizer.packets(jpeg, capture_time_s)
        return self.link.push_group(capture_time_s, packets, [len(p) for p in packets]) > 0

    def service(self, time_s: float) -> None:
        """Send every datagram due by `time_s`."""
        for datagram in self.link.pop_due(time_s):
            try:
                self.sock.sendto(datagram, (self.url.host, self.url.port))
                self.datagrams_sent += 1
            except OSError:
                self.datagrams_refused += 1

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.sock.close()
