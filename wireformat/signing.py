"""MAVLink 2 message signing on a pymavlink `MAVLink` object, with the checks pymavlink lacks.

Both ends of the link use this module: the SITL vehicle (`sitl.mavlink_vehicle`) and the
ground station (`gcs.signing`, through `gcs.codec`); it lives in ``wireformat``, which both
``sitl`` and ``gcs`` may import while neither imports the other.

A signed packet carries ``link_id`` (1 byte), a 48-bit timestamp in units of 10 us since
2015-01-01 00:00 UTC, and the first 6 bytes of SHA-256(secret_key + header + payload + CRC +
link_id + timestamp). The MAVLink signing specification asks the receiver to keep, per stream
(link_id, system id, component id), the last timestamp accepted and refuse any that is not
larger (replay), and to accept a new stream only when its timestamp is at most one minute
behind the receiver's own clock.

pymavlink 2.4's `MAVLink.check_signature` implements the per-stream rule and the one-minute
window, but

1. it records a stream's timestamp BEFORE checking the signature, so one forged packet with a
   huge timestamp (no key needed) poisons the stream and every genuine packet after it is
   refused as a replay -- a denial of service by anyone on the link; it also lets forged
   packets grow the stream table without bound;
2. its own timestamp starts at 0 (or where the caller put it) and only moves when a packet is
   sent or accepted, so the "one minute behind our clock" window is measured against a clock
   that stands still while the link is quiet.

`install_signing` replaces both: the HMAC is checked first (in constant time) and only an
authentic packet can touch the stream table (bounded to `MAX_STREAMS` streams); the local
timestamp is ``max(last used + 1, wall clock)``, monotonic per link and never behind real
time, for what we send and for the window. It also counts what it refuses and why
(`SigningCounters`); keys are never logged or included in a repr.
"""

from __future__ import annotations

import hashlib
import hmac
import struct
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

__all__ = ["ARDUPILOT_UNSIGNED_ALLOWED", "KEY_BYTES", "MAX_STREAMS", "REPLAY_WINDOW_TICKS",
           "SIGNING_EPOCH_UNIX_S", "SigningCounters", "accept_message_ids", "install_signing",
           "is_disable_key", "key_from_hex", "load_key_file", "remove_signing",
           "signing_key_of", "signing_timestamp"]

SIGNING_EPOCH_UNIX_S = 1_420_070_400
"""2015-01-01 00:00:00 UTC, the origin of signing timestamps."""

TICKS_PER_S = 100_000
REPLAY_WINDOW_TICKS = 60 * TICKS_PER_S
"""A new stream's first timestamp may be at most one minute behind our clock."""

MAX_STREAMS = 64

KEY_BYTES = 32
_MAX_KEY_FILE_BYTES = 4096

ARDUPILOT_UNSIGNED_ALLOWED: frozenset[int] = frozenset({
    mavlink2.MAVLINK_MSG_ID_RADIO_STATUS, mavlink2.MAVLINK_MSG_ID_RADIO})
"""What ArduPilot accepts unsigned once signing is on: the radios' own link reports."""

_TIMESTAMP = struct.Struct("<IH")


def signing_timestamp(unix_s: float) -> int:
    """The signing timestamp (10 us ticks since 2015) of a Unix time."""
    return max(0, int((unix_s - SIGNING_EPOCH_UNIX_S) * TICKS_PER_S))


def key_from_hex(text: str, where: str) -> bytes:
    """The 32 bytes of a 64-character hex key; ValueError naming `where`, never the text."""
    cleaned = text.strip()
    if len(cleaned) != 2 * KEY_BYTES:
        raise ValueError(f"{where}: a signing key is 64 hexadecimal characters, got "
                         f"{len(cleaned)} characters")
    try:
        return bytes.fromhex(cleaned)
    except ValueError:
        raise ValueError(f"{where}: the signing key is not hexadecimal") from None


def load_key_file(path: str | Path) -> bytes:
    """The 32-byte key in file `path` (64 hex characters, or 32 raw bytes).

    ValueError naming the file and the problem (never the content) otherwise; OSError when
    it cannot be read.
    """
    file = Path(path)
    with file.open("rb") as handle:
        data = handle.read(_MAX_KEY_FILE_BYTES + 1)
    if len(data) > _MAX_KEY_FILE_BYTES:
        raise ValueError(f"signing key file {file}: too large to be a key")
    if len(data) == KEY_BYTES:
        try:
            text = data.decode("ascii")
        except UnicodeDecodeError:
            return data
        if len(text.strip()) != 2 * KEY_BYTES:
            return data
    try:
        text = data.decode("ascii")
    except UnicodeDecodeError:
        raise ValueError(f"signing key file {file}: expected 64 hexadecimal characters "
                         f"or exactly 32 bytes, got {len(data)} bytes") from None
    return key_from_hex(text, f"signing key file {file}")


class SigningOptions(Protocol):
    """Run options that may name a signing key file (`sitl.cli.RunOptions`)."""

    @property
    def signing_key_file(self) -> Path | None: ...


def signing_key_of(options: SigningOptions) -> bytes | None:
    """The key of the options' ``signing_key_file`` (None: no signing)."""
    path = options.signing_key_file
    return None if path is None else load_key_file(path)


def is_disable_key(secret_key: bytes, initial_timestamp: int) -> bool:
    """True for SETUP_SIGNING's "switch signing off" request: an all-zero key and timestamp."""
    return initial_timestamp == 0 and not any(secret_key)


@dataclass
class SigningCounters:
    """What the verifier decided, by reason."""

    accepted_signed: int = 0
    accepted_unsigned: int = 0
    refused_unsigned: int = 0
    refused_bad_signature: int = 0
    refused_replay: int = 0
    refused_stale_stream: int = 0
    refused_stream_table_full: int = 0

    @property
    def refused(self) -> int:
        return (self.refused_unsigned + self.refused_bad_signature + self.refused_replay
                + self.refused_stale_stream + self.refused_stream_table_full)


class _ClockedSigning(mavlink2.MAVLinkSigning):  # type: ignore[misc]
    """pymavlink's signing state whose `timestamp` never falls behind the wall clock.

    pymavlink reads ``signing.timestamp`` to sign and then does ``signing.timestamp += 1``;
    with the property the value read is ``max(stored, now)``, so consecutive packets get
    strictly increasing timestamps that track real time.
    """

    def __init__(self, wall_clock: Callable[[], float]) -> None:
        self._stored = 0
        self._wall_clock = wall_clock
        super().__init__()
        self.counters = SigningCounters()
        self.last_refusal = ""
        self._pending_refusal = False

    @property
    def timestamp(self) -> int:
        return max(self._stored, signing_timestamp(self._wall_clock()))

    @timestamp.setter
    def timestamp(self, value: int) -> None:
        self._stored = max(self._stored, int(value))

    def __repr__(self) -> str:
        return (f"<MAVLink signing link_id={self.link_id} sign_outgoing={self.sign_outgoing} "
                f"key={'set' if self.secret_key else 'none'}>")


def accept_message_ids(ids: Iterable[int]) -> Callable[[int], bool]:
    """An unsigned-acceptance policy letting through exactly the message ids `ids`."""
    allowed = frozenset(ids)
    return lambda msg_id: msg_id in allowed


def install_signing(mav: Any, secret_key: bytes, link_id: int, *, sign_outgoing: bool = True,
                    accept_unsigned: Callable[[int], bool] | None = None,
                    wall_clock: Callable[[], float] = time.time,
                    counters: SigningCounters | None = None) -> SigningCounters:
    """Turn signing on for pymavlink object `mav` (a `MAVLink` of the v2.0 dialects).

    Outgoing packets are signed with `link_id` when `sign_outgoing`; incoming ones must be
    signed with `secret_key`, except the message ids `accept_unsigned` returns True for
    (None: none) when they come unsigned; a packet with a bad signature or a replayed
    timestamp is refused whatever its type. Returns the counters the verifier updates
    (`counters` when given, so that several parsers of one vehicle share one set).
    """
    if not isinstance(secret_key, bytes) or len(secret_key) != 32:
        raise ValueError("a MAVLink signing key must be exactly 32 bytes")
    if not 0 <= link_id <= 255:
        raise ValueError(f"signing link_id must be 0..255, got {link_id}")
    previous = getattr(mav, "signing", None)
    state = _ClockedSigning(wall_clock)
    if isinstance(previous, _ClockedSigning):
        # A new key on a running link (SETUP_SIGNING) keeps counting and never reuses a
        # timestamp already sent.
        state.counters = previous.counters
        state.timestamp = previous.timestamp
    if counters is not None:
        state.counters = counters
    state.secret_key = secret_key
    state.link_id = link_id
    state.sign_outgoing = sign_outgoing
    policy = accept_unsigned if accept_unsigned is not None else (lambda _msg_id: False)
    counters = state.counters

    def allow_unsigned(_mav: Any, msg_id: int) -> bool:
        if state._pending_refusal:
            # pymavlink asks this callback about badly signed and replayed packets too; they
            # are refused whatever their type (counted already, by reason).
            state._pending_refusal = False
            return False
        if policy(msg_id):
            counters.accepted_unsigned += 1
            return True
        counters.refused_unsigned += 1
        state.last_refusal = f"unsigned message id {msg_id}"
        return False

    state.allow_unsigned_callback = allow_unsigned
    mav.signing = state
    mav.check_signature = lambda msgbuf, src_system, src_component: _check_signature(
        state, msgbuf, src_system, src_component)
    return counters


def remove_signing(mav: Any) -> None:
    """Switch signing off on `mav` (SETUP_SIGNING with an all-zero key): sign nothing,
    accept everything."""
    mav.signing = mavlink2.MAVLinkSigning()
    if "check_signature" in vars(mav):
        del mav.check_signature


def _check_signature(state: _ClockedSigning, msgbuf: bytearray, src_system: int,
                     src_component: int) -> bool:
    counters = state.counters
    expected = hashlib.sha256(state.secret_key + bytes(msgbuf[:-6])).digest()[:6]
    if not hmac.compare_digest(expected, bytes(msgbuf[-6:])):
        counters.refused_bad_signature += 1
        state.last_refusal = f"bad signature from {src_system}/{src_component}"
        state._pending_refusal = True
        return False
    link_id = msgbuf[-13]
    low, high = _TIMESTAMP.unpack(bytes(msgbuf[-12:-6]))
    stamp = low + (high << 32)
    key = (link_id, src_system, src_component)
    last = state.stream_timestamps.get(key)
    if last is not None:
        if stamp <= last:
            counters.refused_replay += 1
            state.last_refusal = (f"replayed or reordered packet from "
                                  f"{src_system}/{src_component} link {link_id}")
            state._pending_refusal = True
            return False
    else:
        if stamp + REPLAY_WINDOW_TICKS < state.timestamp:
            counters.refused_stale_stream += 1
            state.last_refusal = (f"new stream {src_system}/{src_component} link {link_id} "
                                  f"more than a minute in the past")
            state._pending_refusal = True
            return False
        if len(state.stream_timestamps) >= MAX_STREAMS:
            counters.refused_stream_table_full += 1
            state.last_refusal = "stream table full"
            state._pending_refusal = True
            return False
    state.stream_timestamps[key] = stamp
    state.timestamp = stamp
    counters.accepted_signed += 1
    return True
