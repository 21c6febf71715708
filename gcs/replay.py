"""`gcs replay`: run a recorded session's messages through a fresh pipeline and compare the
setpoints it produces with the ones the live daemon sent.

The daemon's tlog holds every message it received and sent (gcs.daemon); the replay feeds the
pipelines what they consumed: every received record, in the order consumed, except one the
daemon marked as dropped by its inbox (`gcs.behaviour_switch.UNCONSUMED_TAG`). Of the sent
records, the setpoints and the DO_SET_MODE commands are compared and counted; the links'
own traffic (heartbeats, TIMESYNC, parameter, stream, command and mission messages) is not
the pipeline's and is passed over. The pipeline is a deterministic function of that message
sequence on the vehicle clock (gcs.pipeline), so the replayed SET_ATTITUDE_TARGET messages
must equal the logged ones field for field after the same MAVLink encoding (float32); any
difference is a bug or a different configuration, and `first_mismatch` says where.

A daemon serving several vehicles (`DaemonConfig.system_ids`) ran one pipeline per vehicle,
each fed only that vehicle's messages; the replay does the same (with ``"any"``, a pipeline per
source system in the order the log first shows it) and compares each vehicle's setpoints --
those whose target_system is that vehicle -- with its own reproduced ones.

Behaviour switches by an operator (start_behaviour / stop_behaviour over MQTT) are in the
log as the ground station's own STATUSTEXT records (gcs.behaviour_switch) at the point of the
message sequence where the live daemon made them; the replay applies each one to its
vehicle's pipeline there, through the same `apply_switch`, so setpoints match across it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.behaviour_switch import SwitchAssembler, apply_switch, is_unconsumed_marker
from gcs.behaviours import create_behaviour
from gcs.codec import CodecConfig, MavlinkCodec
from gcs.config import DaemonConfig
from gcs.pipeline import Pipeline
from gcs.tlog import TlogReadStats, read_tlog

CONFIG_FILE = "gcs-config.json"
"""The daemon configuration a recorded flight ran with, beside its tlog (`gcs fly` writes it)."""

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


def _is_mode_command(msg: Any) -> bool:
    return bool(msg.get_type() == MODE_COMMAND
                and msg.command == mavlink2.MAV_CMD_DO_SET_MODE)


def replay_tlog(path: str | Path, config: DaemonConfig) -> ReplayResult:
    """Replay `path` through a Pipeline built from `config` (see the module docstring)."""
    stats = TlogReadStats()
    gcs_id = CodecConfig().system_id
    fixed = config.vehicle_ids()
    pipelines: dict[int, Pipeline] = {
        sid: Pipeline(config.pipeline_config(sid), create_behaviour(config.gcs))
        for sid in fixed or ()}
    # The reproduced messages go through the same encoding as the live ones did.
    packer = MavlinkCodec(CodecConfig(system_id=gcs_id))
    unpacker = MavlinkCodec(CodecConfig(system_id=gcs_id))
    logged: dict[int, list[Any]] = {}
    reproduced: dict[int, list[Any]] = {}
    modes_logged = modes_reproduced = replayed = 0
    switches = SwitchAssembler()
    skip_next = False
    for record in read_tlog(path, gcs_system_id=gcs_id, stats=stats):
        msg = record.msg
        answers: list[Any] = []
        if record.direction == "sent":
            if msg.get_type() == SETPOINT:
                logged.setdefault(msg.target_system, []).append(msg)
            elif _is_mode_command(msg):
                modes_logged += 1
            elif is_unconsumed_marker(msg):
                skip_next = True
                continue
            switch = switches.feed(msg)
            if switch is None:
                continue
            pipeline = pipelines.get(switch.system_id)
            if pipeline is None:
                pipeline = pipelines[switch.system_id] = Pipeline(
                    config.pipeline_config(switch.system_id), create_behaviour(config.gcs))
            answers = apply_switch(pipeline, switch)
        elif skip_next:
            skip_next = False
            continue
        else:
            replayed += 1
            source = msg.get_srcSystem()
            pipeline = pipelines.get(source)
            if pipeline is None:
                if fixed is not None:
                    continue  # the live daemon did not serve it either
                pipeline = pipelines[source] = Pipeline(config.pipeline_config(source),
                                                        create_behaviour(config.gcs))
            answers = pipeline.on_message(msg, record.timestamp_s)
        for out in answers:
            if out.get_type() == SETPOINT:
                decoded = unpacker.decode(packer.encode(out))
                reproduced.setdefault(out.target_system, []).extend(decoded)
            elif _is_mode_command(out):
                modes_reproduced += 1
    several = len(set(logged) | set(reproduced) | set(pipelines)) > 1
    matched = 0
    first: str | None = None
    for sid in sorted(set(logged) | set(reproduced)):
        mine, theirs = logged.get(sid, []), reproduced.get(sid, [])
        where = f"vehicle {sid} " if several else ""
        found: str | None = None
        for i, (a, b) in enumerate(zip(mine, theirs, strict=False)):
            fa, fb = _fields(a), _fields(b)
            if fa != fb:
                found = f"{where}setpoint {i}: logged {fa} but replay gave {fb}"
                break
            matched += 1
        if found is None and len(mine) != len(theirs):
            found = (f"the log has {len(mine)} setpoints{' for ' + where.strip() if where else ''}"
                     f", the replay produced {len(theirs)}")
        first = first or found
    n_logged = sum(len(v) for v in logged.values())
    n_reproduced = sum(len(v) for v in reproduced.values())
    return ReplayResult(stats.records, replayed, n_logged, n_reproduced, matched,
                        modes_logged, modes_reproduced, first, stats.bad_records)
