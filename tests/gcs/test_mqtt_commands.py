"""Operator command schemas and validation (gcs.mqtt_commands) and the topic layout."""

from __future__ import annotations

import json
from dataclasses import dataclass

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.mqtt_commands import (
    MAX_MISSION_ITEMS,
    CommandRejected,
    CommandReply,
    CommandSpec,
    StartBehaviour,
    StopBehaviour,
    TrackTarget,
    UploadMission,
    parse_command,
    reply_payload,
)
from gcs.mqtt_messages import Topics, event_payload, json_bytes
from gcs.operator_commands import default_registry

REGISTRY = default_registry()


def _cmd(body: object) -> bytes:
    return json.dumps(body).encode()


def _rejected(payload: bytes, system_id: int = 1) -> CommandRejected:
    with pytest.raises(CommandRejected) as info:
        parse_command(payload, system_id, REGISTRY)
    assert info.value.reason
    return info.value


def test_start_behaviour_parses_name_and_params() -> None:
    cmd = parse_command(_cmd({"id": "op-1", "command": "start_behaviour",
                              "args": {"behaviour": "single_obstacle",
                                       "params": {"radius_m": 40}}}), 3, REGISTRY)
    assert cmd.system_id == 3 and cmd.request_id == "op-1" and cmd.name == "start_behaviour"
    assert cmd.args == StartBehaviour("single_obstacle", {"radius_m": 40})


def test_stop_behaviour_without_args_and_with_fallback_mode() -> None:
    assert parse_command(_cmd({"command": "stop_behaviour"}), 1, REGISTRY).args == \
        StopBehaviour(None)
    cmd = parse_command(_cmd({"command": "stop_behaviour", "args": {"fallback_mode": "rtl"}}),
                        1, REGISTRY)
    assert cmd.args == StopBehaviour("RTL")


def test_track_target_by_id_or_by_position_but_not_both() -> None:
    by_id = parse_command(_cmd({"command": "track_target", "args": {"target_id": 7}}), 1,
                          REGISTRY)
    assert by_id.args == TrackTarget(target_id=7)
    by_pos = parse_command(_cmd({"command": "track_target",
                                 "args": {"latitude_deg": 40.2, "longitude_deg": -111.6}}),
                           1, REGISTRY)
    assert by_pos.args == TrackTarget(latitude_deg=40.2, longitude_deg=-111.6)
    both = _rejected(_cmd({"command": "track_target",
                           "args": {"target_id": 1, "latitude_deg": 1.0,
                                    "longitude_deg": 2.0}}))
    assert "not both" in both.reason
    half = _rejected(_cmd({"command": "track_target", "args": {"latitude_deg": 1.0}}))
    assert "longitude_deg" in half.reason


def test_upload_mission_parses_waypoints_and_names_the_bad_one() -> None:
    wps = [{"latitude_deg": 40.0 + i * 1e-3, "longitude_deg": -111.0,
            "relative_altitude_m": 100.0} for i in range(3)]
    cmd = parse_command(_cmd({"command": "upload_mission", "args": {"waypoints": wps}}), 1,
                        REGISTRY)
    assert isinstance(cmd.args, UploadMission) and len(cmd.args.waypoints) == 3
    assert cmd.args.waypoints[1].latitude_deg == pytest.approx(40.001)
    wps[2]["latitude_deg"] = 91.0
    err = _rejected(_cmd({"command": "upload_mission", "args": {"waypoints": wps}}))
    assert "waypoints[2]" in err.reason and "latitude_deg" in err.reason
    too_many = [wps[0]] * (MAX_MISSION_ITEMS + 1)
    assert "waypoints" in _rejected(_cmd({"command": "upload_mission",
                                          "args": {"waypoints": too_many}})).reason
    assert "waypoints" in _rejected(_cmd({"command": "upload_mission",
                                          "args": {"waypoints": []}})).reason


@pytest.mark.parametrize(("payload", "fragment"), [
    (b"not json at all", "not valid JSON"),
    (b"\xff\xfe\x00", "not UTF-8"),
    (b"[1, 2, 3]", "JSON object"),
    (b'"start_behaviour"', "JSON object"),
    (b"{}", "'command' must be a string"),
    (b'{"command": 5}', "'command' must be a string"),
    (b'{"command": "self_destruct"}', "unknown command"),
    (b'{"command": "stop_behaviour", "extra": 1}', "unknown top-level"),
    (b'{"command": "stop_behaviour", "args": [1]}', "'args' must be an object"),
    (b'{"command": "track_target", "args": {"target_id": "seven"}}', "must be an integer"),
    (b'{"command": "track_target", "args": {"target_id": true}}', "must be an integer"),
    (b'{"command": "track_target", "args": {"target_id": -1}}', ">= 0"),
    (b'{"command": "track_target", "args": {"latitude_deg": NaN, "longitude_deg": 1}}',
     "NaN is not allowed"),
    (b'{"command": "start_behaviour", "args": {}}', "missing required field 'behaviour'"),
    (b'{"command": "start_behaviour", "args": {"behaviour": "Bad Name"}}', "lower_snake"),
    (b'{"command": "start_behaviour", "args": {"behaviour": "x", "parms": {}}}',
     "unknown field(s) 'parms'"),
    (b'{"id": 12, "command": "stop_behaviour"}', "id must be a string"),
])
def test_bad_payloads_are_refused_with_the_reason(payload: bytes, fragment: str) -> None:
    assert fragment in _rejected(payload).reason


def test_oversized_payload_is_refused_before_decoding() -> None:
    payload = b'{"command": "stop_behaviour", "args": {"fallback_mode": "' + b"A" * 70000 + b'"}}'
    err = _rejected(payload)
    assert "exceeds the limit" in err.reason
    assert err.request_id is None


def test_rejection_carries_request_id_and_command_once_known() -> None:
    err = _rejected(_cmd({"id": "q-9", "command": "track_target", "args": {"target_id": "x"}}))
    assert err.request_id == "q-9" and err.command == "track_target"


def test_registry_is_open_for_a_later_service() -> None:
    @dataclass(frozen=True)
    class Allocate:
        vehicles: int

    def parse(args: object) -> Allocate:
        n = args.integer("vehicles")  # type: ignore[attr-defined]
        args.done()  # type: ignore[attr-defined]
        return Allocate(n)

    registry = default_registry()
    registry.register(CommandSpec("allocate_tasks", parse, "assign targets to vehicles"))
    cmd = parse_command(_cmd({"command": "allocate_tasks", "args": {"vehicles": 3}}), 1,
                        registry)
    assert cmd.args == Allocate(3)
    assert "allocate_tasks" not in REGISTRY
    with pytest.raises(ValueError, match="already registered"):
        registry.register(CommandSpec("allocate_tasks", parse, "again"))


_json = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=8),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(
        st.sampled_from(["id", "command", "args", "behaviour", "target_id", "waypoints",
                         "latitude_deg", "params", "x"]), children, max_size=4),
    max_leaves=20)


@settings(max_examples=100, deadline=None)
@given(body=st.fixed_dictionaries({"command": st.sampled_from(REGISTRY.names())},
                                  optional={"id": _json, "args": _json}))
def test_any_json_is_either_a_valid_command_or_refused_with_a_reason(
        body: dict[str, object]) -> None:
    try:
        cmd = parse_command(_cmd(body), 5, REGISTRY)
    except CommandRejected as exc:
        assert exc.reason
    else:
        assert cmd.name == body["command"] and cmd.system_id == 5


@settings(max_examples=100, deadline=None)
@given(payload=st.binary(max_size=64))
def test_arbitrary_bytes_never_escape_as_another_exception(payload: bytes) -> None:
    try:
        parse_command(payload, 1, REGISTRY)
    except CommandRejected as exc:
        assert exc.reason


def test_reply_payload_is_json_with_reason_or_result() -> None:
    refused = json.loads(reply_payload(CommandReply(2, "a", "track_target", False, "why"), 10.0))
    assert refused == {"id": "a", "command": "track_target", "system_id": 2, "accepted": False,
                       "time_unix_s": 10.0, "reason": "why"}
    ok = json.loads(reply_payload(CommandReply(2, None, "stop_behaviour", True,
                                               result={"mode": "RTL"}), 1.5))
    assert ok["accepted"] is True and ok["result"] == {"mode": "RTL"}
    with pytest.raises(ValueError, match="reason"):
        CommandReply(1, None, None, False)


def test_topic_layout_and_command_topic_parsing() -> None:
    topics = Topics("fleet/a", "ground-1")
    assert topics.status == "fleet/a/gcs/ground-1/status"
    assert topics.telemetry(7) == "fleet/a/vehicle/7/telemetry"
    assert topics.command_system_id("fleet/a/vehicle/7/command") == 7
    for bad in ("fleet/a/vehicle/0/command", "fleet/a/vehicle/256/command",
                "fleet/a/vehicle/x/command", "fleet/a/vehicle/7/reply",
                "other/vehicle/7/command", "fleet/a/vehicle/0007/command"):
        assert topics.command_system_id(bad) is None
    for prefix in ("", "a/#", "a/+/b", "/a", "a/"):
        with pytest.raises(ValueError, match="prefix"):
            Topics(prefix)
    with pytest.raises(ValueError, match="system id"):
        topics.telemetry(0)


def test_payloads_never_carry_nan() -> None:
    body = json.loads(json_bytes({"a_m": float("nan"), "b": [float("inf"), 1.0]}))
    assert body == {"a_m": None, "b": [None, 1.0]}
    with pytest.raises(ValueError, match="clashes"):
        event_payload("link_lost", 1, 0.0, kind="x")
