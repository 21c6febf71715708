"""Run-time behaviour switches (Pipeline.replace_behaviour, gcs.behaviour_switch) and the
GUIDED-entry stream, in process on synthesised vehicle messages."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.behaviour_switch import (
    CHUNK_CHARS,
    BehaviourSwitch,
    SwitchAssembler,
    apply_switch,
    gcs_config,
    switch_messages,
)
from gcs.behaviours import IdleBehaviour, create_behaviour
from gcs.codec import CodecConfig, MavlinkCodec, raw_packet
from gcs.config import build_config
from gcs.config_schema import GcsConfig
from gcs.mqtt_commands import CommandRejected, parse_command
from gcs.operator_commands import default_registry
from gcs.pipeline import Pipeline, PipelineConfig
from gcs.replay import replay_tlog
from gcs.setpoints import CommandState
from gcs.tlog import TlogWriter
from tests.gcs.synthetic_vehicle import SyntheticVehicle, roll_of

STEP_20 = gcs_config("step_response", steps=[{"roll_deg": 20.0, "hold_s": 30.0}])


class Vehicle:
    """A made-up ArduPlane on the vehicle clock: ATTITUDE at 25 Hz, HEARTBEAT at 1 Hz (phase
    `heartbeat_phase_s`), commands reaching it `latency_s` after they were sent; it switches
    mode on DO_SET_MODE and, like ArduPlane, ignores SET_ATTITUDE_TARGET outside GUIDED."""

    def __init__(self, pipeline: Pipeline, latency_s: float = 0.03,
                 heartbeat_phase_s: float = 0.0) -> None:
        self.pipeline = pipeline
        self.synthetic = SyntheticVehicle()
        self.latency_s = latency_s
        self.phase_s = heartbeat_phase_s
        self.mode = "AUTO"
        self.t_s = 0.0
        self.in_flight: list[tuple[float, Any]] = []
        self.mode_changes: list[tuple[float, str]] = []
        self.accepted: list[tuple[float, Any]] = []
        self.sent: list[Any] = []
        self.consumed: list[Any] = []
        self.events: list[tuple[str, int]] = []  # (what, index in self.sent when it happened)
        # A vehicle's first HEARTBEAT comes before its streams: the daemon takes command only
        # of a vehicle it knows to be armed and flying (gcs.safety_floor).
        self._feed_all([*self.synthetic.limits(), self.synthetic.vfr_hud(),
                        self.synthetic.heartbeat(self.mode), self.synthetic.position()])

    def _feed_all(self, messages: list[Any]) -> None:
        for msg in messages:
            self.feed(msg)

    def feed(self, msg: Any) -> None:
        self.consumed.append(msg)
        self.take(self.pipeline.on_message(msg))

    def take(self, out: list[Any]) -> None:
        for m in out:
            self.sent.append(m)
            self.in_flight.append((self.t_s + self.latency_s, m))

    def _deliver(self, until_s: float) -> None:
        due = [(t, m) for t, m in self.in_flight if t <= until_s]
        self.in_flight = [(t, m) for t, m in self.in_flight if t > until_s]
        for t, m in due:
            if m.get_type() == "COMMAND_LONG":
                mode = "GUIDED" if int(m.param2) == 15 else "AUTO"
                if mode != self.mode:
                    self.mode = mode
                    self.mode_changes.append((t, mode))
            elif m.get_type() == "SET_ATTITUDE_TARGET" and self.mode == "GUIDED":
                self.accepted.append((t, m))

    def fly(self, until_s: float) -> None:
        while self.t_s < until_s - 1e-9:
            self.t_s = round(self.t_s + 0.04, 6)
            self._deliver(self.t_s)
            self.feed(self.synthetic.attitude(self.t_s))
            if math.isclose((self.t_s - self.phase_s) % 1.0, 0.0, abs_tol=1e-6) or \
                    math.isclose((self.t_s - self.phase_s) % 1.0, 1.0, abs_tol=1e-6):
                before = len(self.sent)
                self.feed(self.synthetic.heartbeat(self.mode))
                self.events.append((f"heartbeat {self.mode}", before))


def _pipeline(gcs: GcsConfig = STEP_20) -> Pipeline:
    return Pipeline(PipelineConfig(), create_behaviour(gcs))


@settings(max_examples=30, deadline=None)
@given(latency_s=st.sampled_from([0.0, 0.02, 0.1, 0.3]),
       phase_s=st.sampled_from([0.04, 0.2, 0.52, 0.96]))
def test_first_setpoint_goes_with_the_guided_request_before_the_confirming_heartbeat(
        latency_s: float, phase_s: float) -> None:
    pipeline = _pipeline()
    vehicle = Vehicle(pipeline, latency_s, phase_s)
    vehicle.fly(4.0)
    kinds = [m.get_type() for m in vehicle.sent]
    request = kinds.index("COMMAND_LONG")
    first_setpoint = kinds.index("SET_ATTITUDE_TARGET")
    # Sent in the same batch, right behind DO_SET_MODE GUIDED ...
    assert first_setpoint == request + 1
    # ... and before the pipeline consumed the HEARTBEAT that confirms GUIDED.
    confirming = next(index for what, index in vehicle.events if what == "heartbeat GUIDED")
    assert first_setpoint < confirming
    # At the vehicle the first setpoint is there the instant the mode changes: no stretch
    # of GUIDED without a target (the SITL / ArduPlane would loiter at up to 45 deg bank).
    (changed_s, mode), = vehicle.mode_changes
    assert mode == "GUIDED"
    assert vehicle.accepted[0][0] == pytest.approx(changed_s, abs=1e-9)
    assert roll_of(vehicle.accepted[0][1]) == pytest.approx(math.radians(20.0), abs=1e-6)
    # Then the stream goes on at the setpoint rate and the pipeline is in command.
    assert pipeline.modes.in_command
    assert pipeline.setpoint_rate_hz() == pytest.approx(25.0, rel=0.02)


def test_setpoints_stop_when_the_guided_request_is_refused() -> None:
    pipeline = Pipeline(PipelineConfig(mode_retry_s=0.5), create_behaviour(STEP_20))
    vehicle = Vehicle(pipeline)
    vehicle.latency_s = 1e9  # the commands never arrive: GUIDED is never confirmed
    vehicle.fly(4.0)
    assert pipeline.modes.state is CommandState.AUTOPILOT
    assert pipeline.mode_events()[-1]["kind"] == "refused"
    sent_before = pipeline.stats.setpoints_sent
    assert sent_before > 0
    vehicle.fly(6.0)
    assert pipeline.stats.setpoints_sent == sent_before


def test_replace_hands_back_the_behaviour_in_command_and_the_new_one_takes_over() -> None:
    pipeline = _pipeline()
    vehicle = Vehicle(pipeline)
    vehicle.fly(2.0)
    assert pipeline.modes.in_command
    old = pipeline.behaviour
    second = gcs_config("step_response", steps=[{"roll_deg": -10.0, "hold_s": 30.0}])
    out = pipeline.replace_behaviour(create_behaviour(second), "operator start")
    vehicle.take(out)
    assert [(m.get_type(), int(m.param2)) for m in out] == [("COMMAND_LONG", 10)]  # AUTO
    assert old.report()["ended_by"] == "operator start"
    assert pipeline.behaviour is not old
    assert pipeline.modes.state is CommandState.RELEASING
    n = len(vehicle.sent)
    vehicle.fly(6.0)
    later = vehicle.sent[n:]
    rolls = [roll_of(m) for m in later if m.get_type() == "SET_ATTITUDE_TARGET"]
    # No setpoint of the new behaviour before the autopilot is back in AUTO, then GUIDED
    # again with the new behaviour's roll only.
    assert [mode for _, mode in vehicle.mode_changes] == ["GUIDED", "AUTO", "GUIDED"]
    assert rolls and all(r == pytest.approx(math.radians(-10.0), abs=1e-6) for r in rolls)
    kinds = [e["kind"] for e in pipeline.mode_events()]
    assert kinds == ["request", "confirmed", "handback", "resumed", "request", "confirmed"]


def test_replacing_with_idle_hands_back_and_a_finished_one_shot_restarts_as_new() -> None:
    pipeline = _pipeline(gcs_config("step_response", steps=[{"roll_deg": 15.0,
                                                             "hold_s": 1.0}]))
    vehicle = Vehicle(pipeline)
    # The HEARTBEAT at 3 s shows AUTO again; the pipeline acts on it at the next ATTITUDE.
    vehicle.fly(3.04)
    first = pipeline.behaviour
    assert first.report()["ended_by"] == "done" and pipeline.modes.state is \
        CommandState.AUTOPILOT
    # An idle pipeline (nothing in command) swaps without a mode command.
    assert pipeline.replace_behaviour(IdleBehaviour(GcsConfig()), "operator stop") == []
    vehicle.fly(4.0)
    assert pipeline.modes.state is CommandState.AUTOPILOT
    vehicle.take(pipeline.replace_behaviour(create_behaviour(STEP_20), "operator start"))
    vehicle.fly(6.0)
    assert pipeline.modes.in_command and pipeline.behaviour is not first
    assert [mode for _, mode in vehicle.mode_changes] == ["GUIDED", "AUTO", "GUIDED"]


def _switch_round_trip(switch: BehaviourSwitch, record_id: int = 7) -> BehaviourSwitch | None:
    packer = MavlinkCodec(CodecConfig())
    unpacker = MavlinkCodec(CodecConfig(system_id=200))
    assembler = SwitchAssembler()
    result = None
    for msg in switch_messages(switch, record_id):
        (decoded,) = unpacker.decode(packer.encode(msg))
        assert result is None  # complete only at the last chunk
        result = assembler.feed(decoded)
    assert assembler.errors == 0
    return result


@settings(max_examples=60, deadline=None)
@given(gains=st.dictionaries(st.sampled_from(["settle_fraction", "k_psi", "radius_m"]),
                             st.floats(-1e6, 1e6, allow_nan=False), max_size=3),
       steps=st.lists(st.tuples(st.floats(0.01, 3600.0), st.floats(-80.0, 80.0),
                                st.floats(-45.0, 45.0)), max_size=12),
       hold=st.booleans(), reason_pad=st.integers(0, 60))
def test_switch_records_survive_the_wire_exactly(gains: dict[str, float],
                                                 steps: list[tuple[float, float, float]],
                                                 hold: bool, reason_pad: int) -> None:
    config = gcs_config("step_response", gains,
                        [{"hold_s": h, "roll_deg": r, "pitch_deg": p} for h, r, p in steps])
    # The reason's length walks the text over every length modulo the chunk size.
    switch = BehaviourSwitch(3, config, hold, "operator start" + "x" * reason_pad)
    assert _switch_round_trip(switch) == switch
    assert _switch_round_trip(BehaviourSwitch(200, None, hold, "r" * (1 + reason_pad))) == \
        BehaviourSwitch(200, None, hold, "r" * (1 + reason_pad))


def test_a_switch_text_of_exactly_whole_chunks_still_ends() -> None:
    for pad in range(CHUNK_CHARS):
        switch = BehaviourSwitch(1, None, True, "x" * (1 + pad))
        messages = switch_messages(switch, 1)
        assert len(messages[-1].text) < CHUNK_CHARS
        assert _switch_round_trip(switch) == switch


def test_the_assembler_ignores_other_texts_and_counts_broken_records() -> None:
    switch = BehaviourSwitch(1, STEP_20, False, "operator start")
    chunks = switch_messages(switch, 9)
    assert len(chunks) > 2
    assembler = SwitchAssembler()
    foreign = switch_messages(switch, 9)[0]
    foreign.text = "PreArm: not ready"
    assert assembler.feed(foreign) is None
    assert assembler.feed(chunks[0]) is None
    assert assembler.feed(chunks[2]) is None  # chunk 1 lost
    assert assembler.errors == 1 and "chunk 2 after 1" in assembler.last_error
    for chunk in chunks[1:]:  # the rest of a record whose start was dropped
        assert assembler.feed(chunk) is None
    assert assembler.errors == 1
    with pytest.raises(ValueError, match="record_id"):
        switch_messages(switch, 0)


def _record_flight(path: Path, with_records: bool) -> Pipeline:
    """What the daemon does, in process: every consumed and sent message into a tlog, and
    three operator switches (start step_response, stop, start a new instance)."""
    pipeline = Pipeline(PipelineConfig(), IdleBehaviour(GcsConfig()))
    writer = TlogWriter(path)
    codec = MavlinkCodec(CodecConfig())
    record_ids = iter(range(1, 100))

    class Recorded(Vehicle):
        def feed(self, msg: Any) -> None:
            writer.write(raw_packet(msg))
            super().feed(msg)

        def take(self, out: list[Any]) -> None:
            for m in out:
                writer.write(codec.encode(m))
            super().take(out)

    vehicle = Recorded(pipeline)
    script = [(1.0, STEP_20, False), (4.0, gcs_config("none"), True),
              (5.02, gcs_config("step_response", steps=[{"roll_deg": -5.0, "hold_s": 2.0}]),
               False)]
    for at_s, config, hold in script:
        vehicle.fly(at_s)
        switch = BehaviourSwitch(1, config, hold, "operator")
        if with_records:
            for msg in switch_messages(switch, next(record_ids)):
                writer.write(codec.encode(msg))
        vehicle.take(apply_switch(pipeline, switch))
    vehicle.fly(9.0)
    writer.close()
    return pipeline


def test_replay_reproduces_the_setpoints_across_recorded_switches(tmp_path: Path) -> None:
    config = build_config({"gcs": {"behaviour": "none"}}, [{"connect": ["udpin:127.0.0.1:1"]}])
    live = _record_flight(tmp_path / "switch.tlog", with_records=True)
    result = replay_tlog(tmp_path / "switch.tlog", config)
    assert live.stats.setpoints_sent > 100
    assert result.identical, result.first_mismatch
    assert result.setpoints_logged == live.stats.setpoints_sent
    assert result.mode_commands_reproduced == result.mode_commands_logged > 3
    # Without the records the replay cannot know about the switches: it must notice.
    _record_flight(tmp_path / "bare.tlog", with_records=False)
    bare = replay_tlog(tmp_path / "bare.tlog", config)
    assert not bare.identical and bare.setpoints_reproduced == 0


def _start(args: dict[str, Any]) -> Any:
    payload = json.dumps({"command": "start_behaviour", "args": args}).encode()
    return parse_command(payload, 1, default_registry()).args


def test_start_behaviour_parses_gains_steps_and_start_time() -> None:
    args = _start({"behaviour": "step_response", "gains": {"settle_fraction": 0.5},
                   "steps": [{"roll_deg": 20, "hold_s": 5}, {"hold_s": 1, "pitch_deg": 3}],
                   "start_s": 2})
    assert args.gains == {"settle_fraction": 0.5} and args.start_s == 2.0
    assert [(s.roll_deg, s.pitch_deg, s.hold_s) for s in args.steps] == [(20, 0, 5), (0, 3, 1)]
    assert args.has_arguments and not _start({"behaviour": "x"}).has_arguments


@pytest.mark.parametrize(("args", "reason"), [
    ({"behaviour": "step_response", "gains": {"k": "high"}}, "args.gains.k must be a number"),
    ({"behaviour": "step_response", "gains": {"k": 1}, "params": {"k": 1}}, "not both"),
    ({"behaviour": "step_response", "steps": [{"roll_deg": 20}]},
     "args.steps[0]: missing required field 'hold_s'"),
    ({"behaviour": "step_response", "steps": [{"hold_s": 1, "roll_deg": 95}]}, "roll_deg"),
    ({"behaviour": "step_response", "steps": [{"hold_s": 1, "yaw_deg": 5}]}, "yaw_deg"),
    ({"behaviour": "step_response", "steps": [{"hold_s": 1}] * 101}, "at most 100"),
    ({"behaviour": "step_response", "start_s": -1}, "start_s"),
])
def test_start_behaviour_refuses_bad_arguments_naming_them(args: dict[str, Any],
                                                           reason: str) -> None:
    with pytest.raises(CommandRejected) as refused:
        _start(args)
    assert reason in refused.value.reason


def test_gcs_config_names_the_bad_gain_and_the_factory_refuses_unknown_ones() -> None:
    with pytest.raises(ValueError, match=r"args\.steps\[0\]\.hold_s"):
        gcs_config("step_response", steps=[{"hold_s": 0.0}])
    with pytest.raises(ValueError, match="unknown gain for step_response"):
        create_behaviour(gcs_config("step_response", {"k_psi": 1.0},
                                    [{"hold_s": 1.0}]))
