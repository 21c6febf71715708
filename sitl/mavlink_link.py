"""One ground station connection of the SITL vehicle: parser, packers, the link model both
ways, the per-endpoint stream schedule, and a mission upload in progress on a link."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl.connection import Connection
from sitl.link_model import DelayLine, LinkConfig
from sitl.mavlink_mission import WireItem
from wireformat.signing import (
    ARDUPILOT_UNSIGNED_ALLOWED,
    SigningCounters,
    accept_message_ids,
    install_signing,
    remove_signing,
)


@dataclass
class StreamSchedule:
    """Per-endpoint overrides of the stream rates and when each message last went out."""

    interval_s: dict[int, float] = field(default_factory=dict)  # -1 = disabled
    next_due_s: dict[int, float] = field(default_factory=dict)


class GcsLink:
    """One ground station connection: parser, packers and the link model both ways."""

    def __init__(self, link_id: int, endpoint_index: int, connection: Connection,
                 config: LinkConfig, system_id: int, signing_key: bytes | None = None,
                 signing_counters: SigningCounters | None = None) -> None:
        self.link_id = link_id
        self.endpoint_index = endpoint_index
        self.connection = connection
        self.system_id = system_id
        self.signing_key = signing_key
        self.signing_counters = signing_counters if signing_counters is not None else \
            SigningCounters()
        self._packers: dict[int, mav.MAVLink] = {}
        self.parser = self.new_parser()
        self.uplink: DelayLine[Any] = DelayLine(
            dataclasses.replace(config, seed=config.seed * 1000 + 2 * link_id))
        self.downlink: DelayLine[bytes] = DelayLine(
            dataclasses.replace(config, seed=config.seed * 1000 + 2 * link_id + 1))

    def send_now(self, data: bytes) -> None:
        """Send `data` at once, past the downlink model (the lockstep's own requests)."""
        self.connection.send(data)
        self.connection.flush()

    def fileno(self) -> int | None:
        return self.connection.fileno()

    def new_parser(self) -> mav.MAVLink:
        """A fresh robust parser of this link, verifying signatures when a key is set."""
        parser = mav.MAVLink(None, srcSystem=self.system_id, srcComponent=1)
        parser.robust_parsing = True
        self._secure(parser)
        return parser

    def _secure(self, obj: mav.MAVLink) -> None:
        if self.signing_key is not None:
            # As ArduPilot: everything signed but the radios' own RADIO_STATUS / RADIO.
            install_signing(obj, self.signing_key, self.link_id % 256,
                            accept_unsigned=accept_message_ids(ARDUPILOT_UNSIGNED_ALLOWED),
                            counters=self.signing_counters)

    def set_signing_key(self, key: bytes | None, initial_timestamp: int = 0) -> None:
        """Sign and verify with `key` from now on, never signing with a timestamp below
        `initial_timestamp` (None: signing off, accept everything)."""
        self.signing_key = key
        for obj in (self.parser, *self._packers.values()):
            if key is None:
                remove_signing(obj)
            else:
                self._secure(obj)
                obj.signing.timestamp = initial_timestamp

    def pack(self, msg: mav.MAVLink_message, compid: int) -> bytes:
        packer = self._packers.get(compid)
        if packer is None:
            packer = mav.MAVLink(None, srcSystem=self.system_id, srcComponent=compid)
            self._secure(packer)
            self._packers[compid] = packer
        data = bytes(msg.pack(packer))
        packer.seq = (packer.seq + 1) % 256
        return data


@dataclass
class MissionUpload:
    """A mission upload in progress (the vehicle drives it with MISSION_REQUEST)."""

    link: GcsLink
    peer: tuple[int, int]
    count: int
    items: list[WireItem] = field(default_factory=list)
    requested_wall_s: float = 0.0
    started_wall_s: float = 0.0
    last_progress_wall_s: float = 0.0
    retries: int = 0
