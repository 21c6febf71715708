"""Behaviour switches at run time (operator commands) and how the tlog records them.

An operator's ``start_behaviour`` / ``stop_behaviour`` (gcs.mqtt_daemon) changes what a
vehicle's pipeline flies: a `BehaviourSwitch` installs a new behaviour, built from the registry
with a `gcs.config_schema.GcsConfig` (``gcs`` None: keep the current one), and sets the pipeline's
operator hold. It happens between two consumed messages, at a moment the MQTT side chose; for
`gcs replay` to stay exact, the daemon records it in its tlog at that very point of the
message sequence, as STATUSTEXT messages it "sends to itself" (source: the ground station's
system id, so `gcs.tlog.read_tlog` files them as sent; never put on a link):

* the text is one JSON object (ASCII) prefixed with `SWITCH_TAG`, cut into 50-character
  STATUSTEXT chunks, all with the same nonzero ``id`` and ``chunk_seq`` 0, 1, ...;
* the daemon's shutdown hand-back (`Pipeline.release`) is recorded the same way
  (``release`` true), so a replay stops streaming where the flight did;
* the last chunk is shorter than 50 characters (a space pads a text of a multiple of 50,
  which JSON ignores), so a reader knows where the record ends.

An operator's ``track_target`` changes what the behaviour flies at a moment the MQTT side (or
the web view) chose, too: it is recorded the same way, as a switch that keeps the behaviour
and the hold and carries the command's arguments (``track_target``), and `apply_switch`
hands them to the behaviour, live and in the replay.

The daemon marks the other choice a replay must know the same way: a received message its
inbox dropped (the pipeline never saw it) follows a STATUSTEXT whose text is
`UNCONSUMED_TAG` (`unconsumed_marker`; `is_unconsumed_marker` tells it).

`SwitchAssembler` rebuilds the switches from such messages and `apply_switch` is the one code
path both the daemon and the replay take, so the replayed pipeline makes the very same
decisions (`gcs.pipeline.Pipeline.replace_behaviour`).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.behaviours import Behaviour, TargetTaker, create_behaviour
from gcs.config_schema import GcsConfig
from gcs.mqtt_commands import TrackTarget
from gcs.pipeline import Pipeline
from wireformat.dataclass_loader import load_dataclass

SWITCH_TAG = "gcs-switch:"
CHUNK_CHARS = 50
"""STATUSTEXT's text field: char[50]."""

UNCONSUMED_TAG = "gcs-unconsumed"
"""The text of the STATUSTEXT recorded before a received message no pipeline consumed."""

MAX_CHUNKS = 256
"""chunk_seq is a uint8: a record of more chunks cannot be written (or read)."""


@dataclass(frozen=True)
class BehaviourSwitch:
    """Vehicle `system_id`'s pipeline gets behaviour `gcs` (None: keeps its behaviour) and
    operator hold `operator_hold`; `reason` is passed to the old behaviour's hand_back.
    `release`: the daemon's shutdown instead (`Pipeline.release(reason)`: hand back now and
    never take command again), recorded so a replay stops streaming where the flight did.
    `handback_mode`: the ArduPlane mode an operator chose to hand back to (None: the mode
    command was taken from, `gcs.setpoints.ModeManager.handback_target`). `track_target`: an
    operator's ``track_target`` handed to the behaviour (`TargetTaker`) at this point."""

    system_id: int
    gcs: GcsConfig | None
    operator_hold: bool
    reason: str
    release: bool = False
    handback_mode: str | None = None
    track_target: TrackTarget | None = None

    def __post_init__(self) -> None:
        if not 1 <= self.system_id <= 255:
            raise ValueError(f"BehaviourSwitch.system_id must be 1..255, got {self.system_id}")
        if not self.reason:
            raise ValueError("BehaviourSwitch.reason must not be empty")

    def to_json(self) -> str:
        """The switch as one line of ASCII JSON (the tlog record's body)."""
        body = {"system_id": self.system_id, "operator_hold": self.operator_hold,
                "reason": self.reason, "release": self.release,
                "gcs": None if self.gcs is None else dataclasses.asdict(self.gcs)}
        if self.handback_mode is not None:
            body["handback_mode"] = self.handback_mode
        if self.track_target is not None:
            body["track_target"] = dataclasses.asdict(self.track_target)
        return json.dumps(body, separators=(",", ":"), allow_nan=False, ensure_ascii=True)

    @classmethod
    def from_json(cls, text: str) -> BehaviourSwitch:
        """The switch `to_json` wrote; ValueError naming what is wrong."""
        try:
            body = json.loads(text)
        except ValueError as exc:
            raise ValueError(f"behaviour switch record is not JSON: {exc}") from None
        keys = {"system_id", "operator_hold", "reason", "release", "gcs"}
        optional = {"handback_mode", "track_target"}
        if not isinstance(body, dict) or not keys <= set(body) <= keys | optional:
            raise ValueError(f"behaviour switch record needs exactly {', '.join(sorted(keys))}"
                             f" (and optionally {', '.join(sorted(optional))})")
        mode = body.get("handback_mode")
        if mode is not None and not isinstance(mode, str):
            raise ValueError("behaviour switch record: handback_mode must be a string")
        sid, hold, reason = body["system_id"], body["operator_hold"], body["reason"]
        release = body["release"]
        if (not isinstance(sid, int) or isinstance(sid, bool) or not isinstance(hold, bool)
                or not isinstance(reason, str) or not isinstance(release, bool)):
            raise ValueError("behaviour switch record: system_id must be an integer, "
                             "operator_hold and release booleans, reason a string")
        gcs = None if body["gcs"] is None else load_dataclass(GcsConfig, body["gcs"], "gcs")
        target = body.get("track_target")
        if target is not None and not isinstance(target, dict):
            raise ValueError("behaviour switch record: track_target must be an object")
        track = None if target is None else load_dataclass(TrackTarget, target, "track_target")
        return cls(sid, gcs, hold, reason, release, mode, track)


def gcs_config(behaviour: str, gains: dict[str, float] | None = None,
               steps: list[dict[str, float]] | None = None, start_s: float = 0.0,
               setpoint_rate_hz: float = 25.0, where: str = "args") -> GcsConfig:
    """A `GcsConfig` from loose values, validated as the ``[gcs]`` table is (types, ranges,
    unknown keys); `wireformat.dataclass_loader.LoadError` (a ValueError) naming the key under
    `where`."""
    table: dict[str, Any] = {"behaviour": behaviour, "start_s": start_s,
                             "setpoint_rate_hz": setpoint_rate_hz, "gains": dict(gains or {}),
                             "steps": [dict(s) for s in steps or []]}
    return load_dataclass(GcsConfig, table, where)


def switch_messages(switch: BehaviourSwitch, record_id: int) -> list[Any]:
    """The STATUSTEXT chunks recording `switch` (module docstring); `record_id` 1..65535."""
    if not 1 <= record_id <= 0xFFFF:
        raise ValueError(f"record_id must be 1..65535, got {record_id}")
    text = SWITCH_TAG + switch.to_json()
    if len(text) % CHUNK_CHARS == 0:
        text += " "
    chunks = [text[i:i + CHUNK_CHARS] for i in range(0, len(text), CHUNK_CHARS)]
    if len(chunks) > MAX_CHUNKS:
        raise ValueError(f"behaviour switch record of {len(text)} characters exceeds "
                         f"{MAX_CHUNKS} STATUSTEXT chunks")
    return [mavlink2.MAVLink_statustext_message(mavlink2.MAV_SEVERITY_INFO,
                                                chunk.encode("ascii"), record_id, seq)
            for seq, chunk in enumerate(chunks)]


def unconsumed_marker() -> Any:
    """The STATUSTEXT that tells a replay to skip the next received record."""
    return mavlink2.MAVLink_statustext_message(mavlink2.MAV_SEVERITY_DEBUG,
                                               UNCONSUMED_TAG.encode("ascii"), 0, 0)


def is_unconsumed_marker(msg: Any) -> bool:
    if msg.get_type() != "STATUSTEXT":
        return False
    text = msg.text.decode("ascii", "replace") if isinstance(msg.text, bytes) else msg.text
    return bool(text.rstrip("\x00") == UNCONSUMED_TAG)


class SwitchAssembler:
    """Rebuilds `BehaviourSwitch` records from STATUSTEXT chunks (others are ignored)."""

    def __init__(self) -> None:
        self._parts: dict[int, list[str]] = {}
        self.errors = 0
        self.last_error = ""

    def feed(self, msg: Any) -> BehaviourSwitch | None:
        """The switch `msg` completes (None: not a switch chunk, or not the last one)."""
        if msg.get_type() != "STATUSTEXT":
            return None
        record_id, seq = int(getattr(msg, "id", 0)), int(getattr(msg, "chunk_seq", 0))
        text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode("ascii",
                                                                                "replace")
        if record_id == 0:
            return None
        if seq == 0:
            if not text.startswith(SWITCH_TAG):
                return None
            self._parts[record_id] = [text]
        else:
            parts = self._parts.get(record_id)
            if parts is None:
                return None
            if seq != len(parts):
                del self._parts[record_id]
                self._fail(f"behaviour switch record {record_id}: chunk {seq} after "
                           f"{len(parts)} chunks")
                return None
            parts.append(text)
        if len(text) == CHUNK_CHARS:
            return None
        whole = "".join(self._parts.pop(record_id))
        try:
            return BehaviourSwitch.from_json(whole[len(SWITCH_TAG):])
        except ValueError as exc:
            self._fail(f"behaviour switch record {record_id}: {exc}")
            return None

    def _fail(self, error: str) -> None:
        self.errors += 1
        self.last_error = error


def apply_switch(pipeline: Pipeline, switch: BehaviourSwitch,
                 behaviour: Behaviour | None = None) -> list[Any]:
    """Apply `switch` to `pipeline` now; the messages to send. `behaviour` is the one built
    from ``switch.gcs`` when the caller built it already (the daemon validates the command
    with it); otherwise it is built here (the replay)."""
    if switch.handback_mode is not None:
        pipeline.modes.handback_mode = switch.handback_mode
    if switch.track_target is not None:
        if not isinstance(pipeline.behaviour, TargetTaker):
            raise ValueError(f"the active behaviour {pipeline.behaviour.name!r} does not take "
                             f"targets")
        pipeline.behaviour.track_target(switch.track_target)
        return []
    if switch.release:
        return pipeline.release(switch.reason)
    pipeline.operator_hold = switch.operator_hold
    if switch.gcs is None:
        return []
    new = behaviour if behaviour is not None else create_behaviour(switch.gcs)
    return pipeline.replace_behaviour(new, switch.reason)
