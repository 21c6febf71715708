"""One daemon serving two SITL vehicles by system id (issue 6), their state never mixed.

The integration test runs two `python -m sitl run --scenario examples/step_response.toml`
processes (system ids 1 and 2, the second started later so the two vehicle clocks disagree),
both sending to the daemon's one udpin port, and the daemon in-process with
``--system-ids 1,2`` and the scenario's [gcs] table (step_response). Each vehicle must have
been switched GUIDED and back to AUTO by its own pipeline, received only setpoints addressed
to it, followed them, and the tlog must replay per vehicle.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import dataclasses
import json
import math
import subprocess
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import aiomqtt
import pytest

from flighttest.fly import free_udp_port
from flighttest.scenario import load_flight_scenario
from gcs.allocation_fleet import LinkFleet
from gcs.config import (
    ConfigError,
    add_config_flags,
    build_config,
    config_as_dict,
    env_overrides,
    flag_overrides,
    load_config,
)
from gcs.daemon import Daemon
from gcs.replay import replay_tlog
from gcs.tlog import read_tlog
from tests.gcs.conftest import PYTHON, ROOT
from tests.gcs.mosquitto_broker import MosquittoBroker, mosquitto_available

SCENARIO = ROOT / "examples/step_response.toml"
SPEEDUP = 5.0
STAGGER_S = 1.5
"""Wall seconds between the two SITL starts: vehicle 2's clock runs ~7.5 s behind."""


def _flags(argv: list[str]) -> dict[str, Any]:
    parser = argparse.ArgumentParser()
    add_config_flags(parser)
    return flag_overrides(parser.parse_args(argv))


# -- configuration ---------------------------------------------------------------------------


def test_system_ids_are_settable_from_the_file_the_environment_and_a_flag(
        tmp_path: Path) -> None:
    path = tmp_path / "gcs.toml"
    path.write_text("system_ids = [3, 4]\n")
    assert load_config(path, {}, {}).vehicle_ids() == (3, 4)
    assert load_config(path, {"GCS_SYSTEM_IDS": "5,6"}, {}).vehicle_ids() == (5, 6)
    assert load_config(path, {"GCS_SYSTEM_IDS": "5,6"},
                       _flags(["--system-ids", "[1, 2]"])).vehicle_ids() == (1, 2)
    assert load_config(path, {}, _flags(["--system-ids", "7"])).vehicle_ids() == (7,)
    assert load_config(path, {}, _flags(["--system-ids", "any"])).vehicle_ids() is None
    assert build_config({}, [env_overrides({"GCS_SYSTEM_IDS": "any"})]).system_ids == []


def test_without_system_ids_the_daemon_serves_target_system_alone() -> None:
    config = build_config({"target_system": 9})
    assert config.vehicle_ids() == (9,)
    assert config.pipeline_config().target_system == 9
    assert "system_ids" not in config_as_dict(config)


def test_system_ids_round_trip_through_the_written_config() -> None:
    for table in ({"system_ids": [2, 1]}, {"system_ids": "any"}):
        config = build_config(table)
        assert build_config(config_as_dict(config)) == config


@pytest.mark.parametrize(("table", "needle"), [
    ({"system_ids": [1, 256]}, "system_ids: each must be 1..255"),
    ({"system_ids": [2, 2]}, "system_ids: [2] given more than once"),
    ({"system_ids": "all"}, "system_ids: expected an array of system ids"),
    ({"system_ids": [1.5]}, "system_ids[0]: expected an integer"),
])
def test_bad_system_ids_are_refused_naming_the_key(table: dict[str, Any], needle: str) -> None:
    with pytest.raises(ConfigError) as info:
        build_config(table)
    assert needle in str(info.value)


def test_each_served_vehicle_gets_its_own_pipeline_and_behaviour() -> None:
    config = build_config({"system_ids": [2, 1], "gcs": {
        "behaviour": "step_response", "steps": [{"roll_deg": 10.0, "hold_s": 2.0}]}})
    daemon = Daemon(config)
    assert list(daemon.sessions) == [2, 1]
    one, two = daemon.sessions[1], daemon.sessions[2]
    assert one.pipeline is not two.pipeline and one.behaviour is not two.behaviour
    assert one.pipeline.modes is not two.pipeline.modes
    assert one.pipeline.latency is not two.pipeline.latency
    assert (one.pipeline.config.target_system, two.pipeline.config.target_system) == (1, 2)
    assert daemon.pipeline is two.pipeline  # the first listed is the primary vehicle
    links = daemon._link_configs()
    assert links[0].allowed_system_ids == frozenset({1, 2})
    assert set(daemon.report()["vehicles"]) == {"1", "2"}


def test_any_opens_no_session_until_a_vehicle_is_heard() -> None:
    daemon = Daemon(build_config({"system_ids": "any"}))
    assert daemon.sessions == {}
    assert daemon._link_configs()[0].allowed_system_ids is None
    with pytest.raises(LookupError, match="no vehicle has been heard"):
        _ = daemon.pipeline
    assert daemon.behaviour.name == "none"
    report = daemon.report()
    assert report["vehicles"] == {} and report["setpoints_sent"] == 0


# -- two SITL vehicles on one daemon ---------------------------------------------------------


def _sitl(port: int, sysid: int, report_dir: Path) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [PYTHON, "-m", "sitl", "run", "--scenario", str(SCENARIO), "--mavlink",
         f"udpout:127.0.0.1:{port}", "--sysid", str(sysid), "--speedup", str(SPEEDUP),
         "--report-dir", str(report_dir)],
        cwd=ROOT, stdin=subprocess.DEVNULL, stderr=subprocess.PIPE)


async def _fly_two(daemon: Daemon, port: int, tmp_path: Path) -> dict[str, Any]:
    task = asyncio.create_task(daemon.run(install_signal_handlers=False))
    await daemon.wait_started()
    procs = [_sitl(port, 1, tmp_path / "r1")]
    await asyncio.sleep(STAGGER_S)
    procs.append(_sitl(port, 2, tmp_path / "r2"))
    try:
        deadline = time.monotonic() + 45.0
        while any(p.poll() is None for p in procs) and time.monotonic() < deadline:
            await asyncio.sleep(0.1)
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.wait(timeout=10)
    for p in procs:
        assert p.returncode == 0, (p.stderr.read() if p.stderr else b"").decode()
    daemon.handback_timeout_s = 0.0  # the vehicles are gone
    daemon.request_stop("test")
    return await task


def test_two_sitl_vehicles_on_one_daemon_are_served_apart(tmp_path: Path) -> None:
    port = free_udp_port()
    scenario = load_flight_scenario(SCENARIO)
    assert scenario.gcs is not None
    tlog = tmp_path / "two.tlog"
    config = load_config(None, {}, {
        "gcs": dataclasses.asdict(scenario.gcs),
        **_flags(["--connect", f"udpin:127.0.0.1:{port}", "--system-ids", "1,2",
                  "--tlog", str(tlog)])})
    daemon = Daemon(config)
    report = asyncio.run(_fly_two(daemon, port, tmp_path))

    assert report["system_ids"] == [1, 2]
    assert report["daemon"]["other_systems"] == 0
    assert report["daemon"]["pipeline_errors"] == 0
    hold_s = sum(s.hold_s for s in scenario.gcs.steps)
    for sid in (1, 2):
        sitl = json.loads((tmp_path / f"r{sid}/report.json").read_text())
        # The vehicle's own GUIDED / AUTO switches, from its own pipeline's commands ...
        assert [(c["from"], c["to"]) for c in sitl["mode_changes"]] == [
            ("AUTO", "GUIDED"), ("GUIDED", "AUTO")], sitl["mode_changes"]
        # ... and only setpoints addressed to it, every one taken.
        assert sitl["mavlink_rejected_wrong_target"] == 0
        assert sitl["mavlink_rejected_attitude_target"] == 0
        mine = report["vehicles"][str(sid)]
        assert mine["pipeline"]["other_systems"] == 0
        assert mine["limits_read"] is True
        switches = {e["kind"]: e["time_s"] for e in mine["mode_switches"]}
        guided_s = sitl["mode_changes"][0]["time_s"]
        auto_s = sitl["mode_changes"][1]["time_s"]
        # The pipeline's events are on this vehicle's clock (the other one's is ~7 s off).
        assert abs(switches["confirmed"] - guided_s) < 1.5, (switches, guided_s)
        assert abs(switches["resumed"] - auto_s) < 1.5, (switches, auto_s)
        assert auto_s - guided_s == pytest.approx(hold_s, abs=1.5)
        assert mine["setpoints_sent"] > 10 * hold_s
        assert mine["setpoint_rate_hz"] is not None and mine["setpoint_rate_hz"] >= 10.0
        steps = mine["behaviour_report"]["steps"]
        roll = [m for m in steps if m["axis"] == "roll"]
        assert roll and all(abs(m["steady_state_error_rad"]) < 0.05 for m in roll), roll

    # The tlog holds both vehicles: what each pipeline consumed and sent, apart.
    sent: dict[int, int] = {1: 0, 2: 0}
    received: set[int] = set()
    for record in read_tlog(tlog):
        msg = record.msg
        if record.direction == "sent":
            if msg.get_type() == "SET_ATTITUDE_TARGET":
                sent[msg.target_system] += 1
        else:
            received.add(msg.get_srcSystem())
    assert received == {1, 2}
    assert sent == {sid: report["vehicles"][str(sid)]["setpoints_sent"] for sid in (1, 2)}
    result = replay_tlog(tlog, config)
    assert result.identical, result.first_mismatch
    assert result.setpoints_matched == result.setpoints_logged == sum(sent.values())
    assert result.mode_commands_reproduced == result.mode_commands_logged
    # Replayed as one vehicle, the other's setpoints cannot be reproduced.
    alone = replay_tlog(tlog, dataclasses.replace(config, system_ids=[1]))
    assert not alone.identical and alone.setpoints_matched == sent[1]


# -- MQTT and the allocation service over the daemon's vehicles (issue 11) -------------------

_LOITER_SCENARIO = """
name = "two_vehicles_{sysid}"
duration_s = 120
seed = {sysid}
[aircraft]
model = "kinematic"
airspeed_mps = 13.0
altitude_m = 70.0
east_m = {east}
[mission]
end_action = "loiter"
[[waypoints]]
north_m = 0.0
east_m = {east}
altitude_m = 70.0
action = "loiter_unlimited"
"""
_PREFIX = "two"


async def _until(predicate: Callable[[], Any], timeout_s: float) -> Any:
    async def poll() -> Any:
        while not (value := predicate()):
            await asyncio.sleep(0.05)
        return value
    return await asyncio.wait_for(poll(), timeout_s)


@pytest.mark.skipif(not mosquitto_available(), reason="needs /usr/sbin/mosquitto")
def test_any_vehicle_daemon_lists_both_over_mqtt_and_allocates_a_route_to_each(
        broker: MosquittoBroker, tmp_path: Path) -> None:
    port = free_udp_port()
    config = build_config({}, [{"connect": [f"udpin:127.0.0.1:{port}"], "system_ids": "any",
                                "mqtt": broker.url, "mqtt_prefix": _PREFIX,
                                "mqtt_gcs_id": "g2"}])
    daemon = Daemon(config, handback_timeout_s=0.0)
    targets = [{"id": f"t{k}", "north_m": 2500.0 + 150.0 * k, "east_m": 200.0 * (k - 1)}
               for k in range(3)]

    async def session() -> tuple[dict[str, Any], dict[int, int], list[tuple[str, Any]]]:
        task = asyncio.create_task(daemon.run(install_signal_handlers=False))
        await daemon.wait_started()
        procs = []
        for sysid, east in ((1, -300.0), (2, 300.0)):
            path = tmp_path / f"v{sysid}.toml"
            path.write_text(_LOITER_SCENARIO.format(sysid=sysid, east=east))
            procs.append(subprocess.Popen(
                [PYTHON, "-m", "sitl", "run", "--scenario", str(path), "--mavlink",
                 f"udpout:127.0.0.1:{port}", "--sysid", str(sysid), "--speedup", "3",
                 "--report-dir", str(tmp_path / f"r{sysid}")],
                cwd=ROOT, stdin=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        seen: list[tuple[str, Any]] = []
        try:
            async with aiomqtt.Client("127.0.0.1", broker.port, identifier="op2") as client:
                await client.subscribe(f"{_PREFIX}/#", qos=1)

                async def collect() -> None:
                    with contextlib.suppress(aiomqtt.MqttError):
                        async for msg in client.messages:
                            raw = (msg.payload if isinstance(msg.payload, bytes | bytearray)
                                   else b"")
                            with contextlib.suppress(ValueError):
                                seen.append((str(msg.topic), json.loads(bytes(raw))))

                collector = asyncio.create_task(collect())

                def reply(rid: str) -> Any:
                    return next((b for t, b in seen if t.endswith("/reply")
                                 and b.get("id") == rid), None)

                fleet = LinkFleet(daemon.managers)  # the daemon's frame: system 1's home
                await _until(lambda: all(fleet.position(s) for s in (1, 2)), 30.0)
                await client.publish(f"{_PREFIX}/vehicle/5/command", json.dumps(
                    {"id": "u1", "command": "stop_behaviour", "args": {}}), qos=1)
                unknown = await _until(lambda: reply("u1"), 10.0)
                vehicles = []
                for sid in (1, 2):
                    pos = fleet.position(sid)
                    assert pos is not None
                    north, east, heading = pos[:3]
                    vehicles.append({"system_id": sid, "north_m": north, "east_m": east,
                                     "heading_deg": math.degrees(heading), "speed_mps": 13.0})
                await client.publish(f"{_PREFIX}/vehicle/2/command", json.dumps(
                    {"id": "a1", "command": "allocate", "args": {
                        "vehicles": vehicles, "targets": targets, "time_limit_s": 1.0}}),
                    qos=1)
                allocated = await _until(lambda: reply("a1"), 20.0)
                items = {}
                for sid in (1, 2):
                    link = daemon.vehicle_link(sid)
                    assert link is not None
                    items[sid] = len(await link.download_mission())
                # Telemetry goes out at 5 Hz per vehicle; give both a fair window on a busy box
                # (the assertion below still fails if one vehicle is never published).
                with contextlib.suppress(TimeoutError):
                    await _until(lambda: all(
                        any(t == f"{_PREFIX}/vehicle/{sid}/telemetry" for t, _ in seen)
                        for sid in (1, 2)), 10.0)
                collector.cancel()
                with contextlib.suppress(asyncio.CancelledError, aiomqtt.MqttError):
                    await collector
        finally:
            for p in procs:
                p.kill()
                p.wait(timeout=10)
            daemon.request_stop("test")
            report = await task
        assert "known: [1, 2]" in unknown["reason"], unknown
        return {"allocated": allocated, "report": report}, items, seen

    out, items, seen = asyncio.run(session())
    allocated, report = out["allocated"], out["report"]
    assert allocated["accepted"], allocated
    result = allocated["result"]
    assert result["uploads"] == {"1": "ok", "2": "ok"}
    shares = {a["system_id"]: a["targets"] for a in result["assignment"]}
    assert sorted(t for ts in shares.values() for t in ts) == ["t0", "t1", "t2"]
    for sid in (1, 2):
        # Each vehicle flies its own route: home + its targets + the final loiter.
        assert items[sid] == len(shares.get(sid, [])) + 2
        assert any(t == f"{_PREFIX}/vehicle/{sid}/telemetry" for t, _ in seen)
    assert sorted(report["system_ids"]) == [1, 2]
    assert set(report["vehicles"]) == {"1", "2"}
