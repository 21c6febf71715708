"""MAVLink 2 encoding and decoding for the ground station, over pymavlink's generated core.

The codec is a byte-in/messages-out object with no I/O of its own: the asyncio transports
(`gcs.transport`) feed it what the sockets return and the tlog reader (`gcs.tlog`) feeds it
the packets stored in a file, so live traffic and replay go through one decoder.

Decoding uses `MAVLink.parse_buffer` with robust parsing, so garbage, truncated packets,
CRC failures and unknown message ids never raise: they are counted in `CodecStats` (with the
last reason kept as text) and dropped. Encoding packs a message with the ground station's
own system and component ids (default 255 / MAV_COMP_ID_MISSIONPLANNER 190) and the codec's
packet sequence number.

Signing: pass a `SigningConfig` to sign what the codec sends and verify what it receives
with pymavlink's MAVLink 2 signing (a 32-byte secret key, HMAC-SHA256 truncated to 48 bits).
Key management (where the key comes from, SETUP_SIGNING to the vehicle) is the caller's
concern; the codec only applies the key it is given.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from pymavlink.dialects.v20.ardupilotmega import MAVLink_message as MAVLinkMessage

from wireformat.signing import SigningCounters, install_signing

__all__ = ["GCS_COMPONENT_ID", "GCS_SYSTEM_ID", "CodecConfig", "CodecStats", "MAVLinkMessage",
           "MavlinkCodec", "SigningConfig", "raw_packet"]

GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = mavlink2.MAV_COMP_ID_MISSIONPLANNER


@dataclass(frozen=True)
class SigningConfig:
    """MAVLink 2 signing of one link.

    secret_key: the 32-byte shared key.
    link_id: this link's id in the signature (0..255).
    sign_outgoing: sign every packet the codec encodes.
    accept_unsigned: also accept unsigned packets (a vehicle not yet set up); signed packets
        with a wrong signature are refused either way.
    """

    secret_key: bytes = field(repr=False)
    link_id: int = 0
    sign_outgoing: bool = True
    accept_unsigned: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.secret_key, bytes) or len(self.secret_key) != 32:
            raise ValueError("SigningConfig.secret_key must be exactly 32 bytes")
        if not 0 <= self.link_id <= 255:
            raise ValueError(f"SigningConfig.link_id must be 0..255, got {self.link_id}")


@dataclass(frozen=True)
class CodecConfig:
    """Identity of the ground station on the link and its optional signing."""

    system_id: int = GCS_SYSTEM_ID
    component_id: int = GCS_COMPONENT_ID
    signing: SigningConfig | None = None

    def __post_init__(self) -> None:
        if not 1 <= self.system_id <= 255:
            raise ValueError(f"CodecConfig.system_id must be 1..255, got {self.system_id}")
        if not 0 <= self.component_id <= 255:
            raise ValueError(f"CodecConfig.component_id must be 0..255, got {self.component_id}")


@dataclass
class CodecStats:
    """Counters of one codec; `last_error` says why the latest bad packet was dropped."""

    bytes_in: int = 0
    packets_in: int = 0
    packets_out: int = 0
    bad_packets: int = 0
    last_error: str = ""


class MavlinkCodec:
    """Stateful MAVLink 2 parser and packer for one byte stream."""

    def __init__(self, config: CodecConfig | None = None,
                 wall_clock: Callable[[], float] = time.time) -> None:
        self.config = config if config is not None else CodecConfig()
        self.stats = CodecStats()
        self._wall_clock = wall_clock
        self._mav = mavlink2.MAVLink(None, srcSystem=self.config.system_id,
                                     srcComponent=self.config.component_id)
        self._mav.robust_parsing = True
        self.signing_counters: SigningCounters | None = None
        """What the signature verifier refused and why (None without signing)."""
        if self.config.signing is not None:
            self._apply_signing(self.config.signing)

    def _apply_signing(self, signing: SigningConfig) -> None:
        # The strict verifier (signature checked before the replay state is touched, a clock
        # that follows the wall clock, bounded streams, counted refusals): wireformat.signing.
        self.signing_counters = install_signing(
            self._mav, signing.secret_key, signing.link_id,
            sign_outgoing=signing.sign_outgoing,
            accept_unsigned=(lambda _msg_id: True) if signing.accept_unsigned else None,
            wall_clock=self._wall_clock)

    def decode(self, data: bytes) -> list[MAVLinkMessage]:
        """The complete, valid messages in `data` (plus bytes kept from earlier calls).

        A packet split across calls is completed by the next call; bad bytes are counted in
        `stats` and skipped, never raised.
        """
        self.stats.bytes_in += len(data)
        try:
            parsed = self._mav.parse_buffer(data)
        except Exception as exc:  # pymavlink raises on a few malformed headers even when robust
            self._mav.buf = bytearray()
            self._mav.buf_index = 0
            self._mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
            self.stats.bad_packets += 1
            self.stats.last_error = f"parser reset after {type(exc).__name__}: {exc}"
            return []
        if not parsed:
            return []
        good: list[MAVLinkMessage] = []
        for msg in parsed:
            if msg.get_type() == "BAD_DATA":
                self.stats.bad_packets += 1
                self.stats.last_error = str(getattr(msg, "reason", "bad data"))
                continue
            good.append(msg)
        self.stats.packets_in += len(good)
        return good

    def encode(self, msg: MAVLinkMessage) -> bytes:
        """The wire bytes of `msg` sent as this ground station (own ids, next sequence number)."""
        packet = msg.pack(self._mav)
        self._mav.seq = (self._mav.seq + 1) % 256
        self.stats.packets_out += 1
        return bytes(packet)

    def pending_bytes(self) -> int:
        """Bytes held for a packet not yet complete."""
        return int(self._mav.buf_len())

    @property
    def mav(self) -> Any:
        """pymavlink's MAVLink object, to build messages: ``codec.mav.heartbeat_encode(...)``."""
        return self._mav


def raw_packet(msg: MAVLinkMessage) -> bytes:
    """The bytes a message was received as (or packed to), signature included."""
    return bytes(msg.get_msgbuf())
