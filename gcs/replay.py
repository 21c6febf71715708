"""`gcs replay`: run a recorded session's messages through a fresh pipeline and compare the
setpoints it produces with the ones the live daemon sent.

The daemon's tlog holds every message its pipeline consumed, in consumption order, and every
message it sent (gcs.daemon). The pipeline is a deterministic function of that message
sequence on the vehicle clock (gcs.pipeline), so the replayed SET_ATTITUDE_TARGET messages
must equal the logged ones field for field after the same MAVLink encoding (float32); any
difference is a bug or a different configuration, and `first_mismatch` says where.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gcs.behaviours import create_behaviour
from gcs.codec import CodecConfig, MavlinkCodec
from gcs.config import DaemonConfig
from gcs.pipeline import Pipeline
from gcs.tlog import TlogReadStats, read_tlog

SETPOINT = "SET_ATTITUDE_TARGET"
MODE_COMMAND = "COMMAND_LONG"


@dataclass(frozen=True)
class ReplayResult:
    """What a replay found: the counts, and the first difference (None: identical)."""

    records: int
    messages_replayed: int
    setpoints_logged: int
    setpoints_reproduced: int
    setpoints_matched: int
    mode_commands_logged: int
    mode_commands_reproduced: int
    first_mismatch: str | None
    bad_records: int

    @property
    def identical(self) -> bool:
        return (self.first_mismatch is None
                and self.setpoints_logged == self.setpoints_reproduced == self.setpoints_matched)


def _fields(msg: Any) -> dict[str, Any]:
    data: dict[str, Any] = msg.to_dict()
    data.pop("mavpackettype", None)
    return data


def replay_tlog(path: str | Path, config: DaemonConfig) -> ReplayResult:
    """Replay `path` through a Pipeline built from `config` (see the module docstring)."""
    stats = TlogReadStats()
    gcs_id = CodecConfig().system_id
    pipeline = Pipeline(config.pipeline_config(), create_behaviour(config.gcs))
    # The reproduced messages go through the same encoding as the live ones did.
    packer = MavlinkCodec(CodecConfig(system_id=gcs_id))
    unpacker = MavlinkCodec(CodecConfig(system_id=gcs_id))
    logged: list[Any] = []
    reproduced: list[Any] = []
    modes_logged = modes_reproduced = replayed = 0
    for record in read_tlog(path, gcs_system_id=gcs_id, stats=stats):
        msg = record.msg
        if record.direction == "sent":
            if msg.get_type() == SETPOINT:
                logged.append(msg)
            elif msg.get_type() == MODE_COMMAND:
                modes_logged += 1
            continue
        replayed += 1
        for out in pipeline.on_message(msg, record.timestamp_s):
            if out.get_type() == SETPOINT:
                decoded = unpacker.decode(packer.encode(out))
                reproduced.extend(decoded)
            elif out.get_type() == MODE_COMMAND:
                modes_reproduced += 1
    matched = 0
    first: str | None = None
    for i, (a, b) in enumerate(zip(logged, reproduced, strict=False)):
        fa, fb = _fields(a), _fields(b)
        if fa != fb:
            first = f"setpoint {i}: logged {fa} but replay gave {fb}"
            break
        matched += 1
    if first is None and len(logged) != len(reproduced):
        first = (f"the log has {len(logged)} setpoints, the replay produced "
                 f"{len(reproduced)}")
    return ReplayResult(stats.records, replayed, len(logged), len(reproduced), matched,
                        modes_logged, modes_reproduced, first, stats.bad_records)
