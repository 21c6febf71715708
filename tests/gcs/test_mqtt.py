"""The MQTT bridge (gcs.mqtt) against a real Mosquitto started by the test itself."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import shutil
import signal
import socket
import subprocess
import sys
import textwrap
from collections.abc import AsyncIterator, Callable
from pathlib import Path
from typing import Any

import aiomqtt
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from flighttest.fly import free_udp_port
from gcs.config import ConfigError, add_config_flags, build_config, config_as_dict, env_overrides
from gcs.daemon import Daemon
from gcs.mqtt import MqttBridge, MqttConfig, parse_mqtt_url
from gcs.mqtt_commands import CommandRejected, OperatorCommand, TrackTarget
from gcs.mqtt_messages import EventKind, Topics
from gcs.signing import write_key_file
from gcs.vehicle_state import AttitudeSample, HeartbeatSample, Telemetry
from tests.gcs.conftest import write_scenario
from tests.gcs.mosquitto_broker import MosquittoBroker, mosquitto_available

pytestmark = [
    pytest.mark.external, pytest.mark.integration, pytest.mark.timeout(60),
    pytest.mark.skipif(not mosquitto_available(),
                       reason="needs /usr/sbin/mosquitto and mosquitto_passwd "
                              "(Debian package mosquitto)"),
]

PREFIX = "t"
TOPICS = Topics(PREFIX, "g1")


def _config(url: str, **kw: Any) -> MqttConfig:
    base: dict[str, Any] = {"prefix": PREFIX, "gcs_id": "g1", "backoff_initial_s": 0.1,
                            "backoff_max_s": 0.4, "seed": 1, "keepalive_s": 5,
                            "connect_timeout_s": 2.0}
    base.update(kw)
    return MqttConfig(url, **base)


def _telemetry(system_id: int, t_ms: int) -> Telemetry:
    return Telemetry(system_id, t_ms,
                     heartbeat=HeartbeatSample(1, 3, 129, 15, 4),
                     attitude=AttitudeSample(t_ms, 0.1, -0.05, 1.0, 0.0, 0.0, 0.0))


class Operator:
    """An operator's MQTT client recording every message it sees."""

    def __init__(self, client: aiomqtt.Client) -> None:
        self.client = client
        self.messages: list[tuple[str, Any, bool]] = []

    def on(self, leaf: str) -> list[Any]:
        return [body for topic, body, _ in self.messages if topic.endswith(leaf)]

    async def send(self, system_id: int | str, payload: bytes | str | dict[str, Any]) -> None:
        raw = json.dumps(payload) if isinstance(payload, dict) else payload
        await self.client.publish(f"{PREFIX}/vehicle/{system_id}/command", raw, qos=1)

    async def wait(self, predicate: Callable[[], Any], timeout_s: float = 10.0) -> Any:
        return await _wait(predicate, timeout_s)


async def _wait(predicate: Callable[[], Any], timeout_s: float = 10.0) -> Any:
    async def poll() -> Any:
        while not (value := predicate()):
            await asyncio.sleep(0.02)
        return value
    return await asyncio.wait_for(poll(), timeout_s)


@contextlib.asynccontextmanager
async def _operator(port: int, username: str | None = None,
                    password: str | None = None) -> AsyncIterator[Operator]:
    async with aiomqtt.Client("127.0.0.1", port, username=username, password=password,
                              identifier=f"op-{username}-{id(object())}") as client:
        operator = Operator(client)
        await client.subscribe(f"{PREFIX}/#", qos=1)

        async def collect() -> None:
            async for msg in client.messages:
                raw = bytes(msg.payload) if isinstance(msg.payload, bytes | bytearray) else b""
                try:
                    body = json.loads(raw)
                except ValueError:
                    body = raw
                operator.messages.append((str(msg.topic), body, bool(msg.retain)))

        task = asyncio.create_task(collect())
        try:
            yield operator
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError, aiomqtt.MqttError):
                await task


def _handlers(calls: list[OperatorCommand]) -> dict[str, Any]:
    async def track(cmd: OperatorCommand) -> dict[str, Any]:
        calls.append(cmd)
        assert isinstance(cmd.args, TrackTarget)
        if cmd.args.target_id == 99:
            raise CommandRejected("target 99 is not being estimated")
        return {"tracking": cmd.args.target_id}

    async def stop(cmd: OperatorCommand) -> dict[str, Any]:
        calls.append(cmd)
        return {"mode": cmd.args.fallback_mode or "LOITER"}

    return {"track_target": track, "stop_behaviour": stop}


async def test_telemetry_events_status_and_commands_round_trip(
        broker: MosquittoBroker) -> None:
    calls: list[OperatorCommand] = []
    clock = {"t": 0}

    def source() -> list[Telemetry]:
        clock["t"] += 200
        return [_telemetry(1, clock["t"]), _telemetry(2, clock["t"])]

    async with _operator(broker.port) as op, \
            MqttBridge(_config(broker.url), handlers=_handlers(calls),
                       vehicles=lambda: (1, 2), telemetry_source=source) as bridge:
        await bridge.wait_connected(10.0)
        await op.wait(lambda: len(op.on("/1/telemetry")) >= 3 and op.on("/2/telemetry"))
        sample = op.on("/1/telemetry")[-1]
        assert sample["system_id"] == 1 and sample["mode"] == "GUIDED"
        assert sample["roll_rad"] == pytest.approx(0.1) and sample["armed"] is True
        status = [b for t, b, _ in op.messages if t == TOPICS.status]
        assert status[-1]["online"] is True

        bridge.publish_event(EventKind.LINK_LOST, 2, "silent for 3 s", silent_s=3.0)
        bridge.publish_behaviour(1, "single_obstacle", {"radius_m": 40.0})
        bridge.publish_setpoint(1, 0.2, 0.05, 17.0)
        await op.wait(lambda: op.on("/2/events") and op.on("/1/behaviour")
                      and op.on("/1/setpoint"))
        event = op.on("/2/events")[0]
        assert event["kind"] == "link_lost" and event["silent_s"] == 3.0
        assert op.on("/1/behaviour")[0]["behaviour"] == "single_obstacle"

        await op.send(1, {"id": "a1", "command": "track_target", "args": {"target_id": 4}})
        await op.send(2, {"id": "a2", "command": "track_target", "args": {"target_id": 99}})
        await op.send(2, {"id": "a3", "command": "upload_mission",
                          "args": {"waypoints": [{"latitude_deg": 1.0, "longitude_deg": 2.0,
                                                  "relative_altitude_m": 50.0}]}})
        await op.wait(lambda: op.on("/1/reply") and len(op.on("/2/reply")) >= 2)
        ok = op.on("/1/reply")[0]
        assert ok == {**ok, "id": "a1", "accepted": True, "result": {"tracking": 4}}
        replies = {r["id"]: r for r in op.on("/2/reply")}
        assert replies["a2"]["accepted"] is False
        assert replies["a2"]["reason"] == "target 99 is not being estimated"
        assert "not available on this daemon" in replies["a3"]["reason"]
        assert [c.request_id for c in calls] == ["a1", "a2"]
    # A clean exit leaves a retained offline status behind.
    async with _operator(broker.port) as late:
        # The broker sends retained messages in no promised order: wait for each one read.
        await late.wait(lambda: [b for t, b, r in late.messages if t == TOPICS.status and r]
                        and late.on("/1/behaviour"))
        retained = [b for t, b, r in late.messages if t == TOPICS.status and r][-1]
        assert retained["online"] is False and retained["reason"] == "shutdown"
        assert late.on("/1/behaviour")[-1]["active"] is True


@pytest.mark.parametrize(("system_id", "payload", "fragment"), [
    (1, b"{not json", "not valid JSON"),
    (1, b'{"command": "stop_behaviour", "args": {"fallback_mode": "' + b"A" * 70000 + b'"}}',
     "exceeds the limit"),
    (1, b'{"id": "w", "command": "track_target", "args": {"target_id": "seven"}}',
     "must be an integer"),
    (1, b'{"id": "u", "command": "launch_missiles"}', "unknown command"),
    (9, b'{"id": "v", "command": "stop_behaviour"}', "unknown vehicle 9"),
    ("abc", b'{"command": "stop_behaviour"}', "does not name a vehicle"),
])
async def test_bad_commands_are_refused_with_a_reason_and_the_daemon_goes_on(
        broker: MosquittoBroker, system_id: int | str, payload: bytes, fragment: str) -> None:
    calls: list[OperatorCommand] = []
    async with _operator(broker.port) as op, \
            MqttBridge(_config(broker.url), handlers=_handlers(calls),
                       vehicles=lambda: (1,)) as bridge:
        await bridge.wait_connected(10.0)
        await op.send(system_id, payload)
        reply = (await op.wait(lambda: op.on(f"/{system_id}/reply")))[0]
        assert reply["accepted"] is False and fragment in reply["reason"]
        assert calls == []
        await op.send(1, {"id": "after", "command": "stop_behaviour"})
        await op.wait(lambda: [r for r in op.on("/1/reply") if r["id"] == "after"])
        assert [c.request_id for c in calls] == ["after"]
        assert bridge.stats.commands_refused == 1 and bridge.stats.commands_accepted == 1


class _Gate:
    """A TCP forwarder between the bridge and the broker that the test can shut: while shut
    it accepts and at once drops every connection, so the bridge fails to connect exactly as
    it does against a dead broker, but the test decides when it may come back. A forwarded
    connection ends when either side ends it."""

    def __init__(self, broker_port: int) -> None:
        self.broker_port = broker_port
        self.is_open = True
        self._server: asyncio.Server | None = None
        self._pipes: set[asyncio.Task[None]] = set()

    @property
    def url(self) -> str:
        assert self._server is not None
        return f"mqtt://127.0.0.1:{self._server.sockets[0].getsockname()[1]}"

    async def __aenter__(self) -> _Gate:
        self._server = await asyncio.start_server(self._serve, "127.0.0.1", 0)
        return self

    async def __aexit__(self, *_: object) -> None:
        assert self._server is not None
        self._server.close()
        for task in list(self._pipes):
            task.cancel()
        await asyncio.gather(*self._pipes, return_exceptions=True)

    async def _serve(self, down_r: asyncio.StreamReader, down_w: asyncio.StreamWriter) -> None:
        if not self.is_open:
            down_w.close()
            return
        try:
            up_r, up_w = await asyncio.open_connection("127.0.0.1", self.broker_port)
        except OSError:
            down_w.close()
            return

        async def pipe(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
            with contextlib.suppress(OSError):
                while data := await reader.read(65536):
                    writer.write(data)
                    await writer.drain()

        tasks = {asyncio.create_task(pipe(down_r, up_w)), asyncio.create_task(pipe(up_r, down_w))}
        self._pipes |= tasks
        try:
            await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for task in tasks:
                task.cancel()
            self._pipes -= tasks
            up_w.close()
            down_w.close()


async def test_broker_killed_and_restarted_bridge_survives_bounded_and_resumes(
        broker: MosquittoBroker) -> None:
    ticks = {"n": 0}

    def source() -> list[Telemetry]:
        ticks["n"] += 1
        return [_telemetry(1, ticks["n"] * 200)]

    async with _Gate(broker.port) as gate:
        config = _config(gate.url, queue_size=20, telemetry_rate_hz=20.0,
                         backoff_initial_s=0.3, backoff_max_s=1.0)
        async with MqttBridge(config, vehicles=lambda: (1,),
                              telemetry_source=source) as bridge:
            await bridge.wait_connected(10.0)
            # The gate stays shut until the operator has subscribed to the restarted broker,
            # so no event the bridge flushes on reconnecting can go before anyone listens,
            # however slowly the broker restarts.
            gate.is_open = False
            broker.stop()
            await _wait(lambda: not bridge.connected)
            before = ticks["n"]
            for i in range(200):
                bridge.publish_event(EventKind.FRAMES_DROPPED, 1, f"burst {i}", frames=i)
                bridge.publish_setpoint(1, 0.0, 0.0)
                assert bridge.queued() <= config.queue_size
            await _wait(lambda: ticks["n"] > before + 5)  # sampling goes on without a broker
            assert bridge.stats.dropped_queue_full == 200 - config.queue_size
            assert bridge.stats.dropped_offline >= 200
            await _wait(lambda: bridge.stats.connect_failures >= 3)
            broker.start()
            async with _operator(broker.port) as op:
                gate.is_open = True
                await bridge.wait_connected(10.0)
                await op.wait(lambda: len(op.on("/1/telemetry")) >= 2)
                await op.wait(lambda: len(op.on("/1/events")) >= config.queue_size)
            # The newest queued events survived the outage, in order; the oldest were dropped.
            assert [e["frames"] for e in op.on("/1/events")] == list(range(180, 200))
            assert bridge.stats.connects == 2 and bridge.queued() <= config.queue_size
            assert bridge.stats.disconnects == 1


async def test_a_frozen_broker_never_blocks_the_publisher_and_service_resumes(
        broker: MosquittoBroker) -> None:
    ticks = {"n": 0}

    def source() -> list[Telemetry]:
        ticks["n"] += 1
        return [_telemetry(1, ticks["n"] * 100)]

    config = _config(broker.url, queue_size=50, telemetry_rate_hz=20.0, publish_timeout_s=0.3,
                     keepalive_s=1)
    async with MqttBridge(config, vehicles=lambda: (1,), telemetry_source=source) as bridge:
        await bridge.wait_connected(10.0)
        broker.pause()
        try:
            for i in range(500):
                bridge.publish_event(EventKind.MODE_SWITCH, 1, f"{i}")
                assert bridge.queued() <= config.queue_size
            before = ticks["n"]
            await _wait(lambda: ticks["n"] > before + 10)
        finally:
            broker.resume()
        async with _operator(broker.port) as op:
            await op.wait(lambda: len(op.on("/1/telemetry")) >= 2, 20.0)
        assert bridge.stats.dropped_queue_full > 0


async def test_a_shutdown_whose_cancel_is_lost_still_ends_and_leaves_the_status_offline(
        broker: MosquittoBroker, monkeypatch: pytest.MonkeyPatch) -> None:
    # On Python 3.11 a TaskGroup whose child fails as it is cancelled raises the child's error
    # in the cancel's place (and asyncio.wait_for can lose a cancel outright): the session
    # below does the same every time. Once, a frozen-broker run hung here for 60 s.
    real_session = MqttBridge._session

    async def session_losing_its_cancel(self: MqttBridge, on_up: Callable[[], None]) -> None:
        try:
            await real_session(self, on_up)
        except asyncio.CancelledError:
            raise aiomqtt.MqttError("a child's error in the cancel's place") from None

    monkeypatch.setattr(MqttBridge, "_session", session_losing_its_cancel)

    async def run() -> None:
        async with MqttBridge(_config(broker.url)) as bridge:
            await bridge.wait_connected(10.0)

    runner = asyncio.create_task(run())
    done, _ = await asyncio.wait({runner}, timeout=15.0)
    assert runner in done, "the bridge's shutdown waits for ever on a lost cancel"
    runner.result()
    async with _operator(broker.port) as op:
        retained = await op.wait(lambda: [b for t, b, retain in op.messages
                                          if t == TOPICS.status and retain])
        await asyncio.sleep(1.0)  # a session started after the shutdown would show by now
        statuses = [b for t, b, _ in op.messages if t == TOPICS.status]
    assert not retained[-1]["online"] and retained[-1]["reason"] == "shutdown"
    assert all(not b["online"] for b in statuses), statuses


async def test_last_will_reports_offline_when_the_daemon_dies(broker: MosquittoBroker,
                                                              tmp_path: Path) -> None:
    script = textwrap.dedent(f"""
        import asyncio, sys
        from gcs.mqtt import MqttBridge, MqttConfig
        async def main():
            cfg = MqttConfig({broker.url!r}, prefix={PREFIX!r}, gcs_id="g1", keepalive_s=5)
            async with MqttBridge(cfg) as bridge:
                await bridge.wait_connected(10)
                print("up", flush=True)
                await asyncio.sleep(60)
        asyncio.run(main())
    """)
    async with _operator(broker.port) as op:
        proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE,
                                cwd=Path(__file__).resolve().parents[2])
        try:
            assert proc.stdout is not None
            line = await asyncio.get_running_loop().run_in_executor(None, proc.stdout.readline)
            assert line.strip() == b"up"
            await op.wait(lambda: [b for t, b, _ in op.messages
                                   if t == TOPICS.status and b["online"]])
            proc.kill()
            proc.wait(timeout=10)
            offline = await op.wait(lambda: [b for t, b, _ in op.messages
                                             if t == TOPICS.status and not b["online"]])
            assert offline[-1]["reason"] == "connection lost"
        finally:
            if proc.poll() is None:
                proc.kill()
            proc.wait(timeout=10)
            if proc.stdout is not None:
                proc.stdout.close()


ACL = textwrap.dedent(f"""
    user daemon
    topic readwrite {PREFIX}/#

    user operator
    topic read {PREFIX}/#
    topic write {PREFIX}/vehicle/+/command

    user viewer
    topic read {PREFIX}/#
""")


async def test_acl_refuses_a_client_without_rights_and_bad_passwords(tmp_path: Path) -> None:
    users = {"daemon": "d-secret", "operator": "o-secret", "viewer": "v-secret"}
    calls: list[OperatorCommand] = []
    with MosquittoBroker(tmp_path, users=users, acl=ACL) as broker:
        config = _config(broker.url).with_environment(
            {"GCS_MQTT_USERNAME": "daemon", "GCS_MQTT_PASSWORD": "d-secret"})
        assert "d-secret" not in repr(config)
        async with MqttBridge(config, handlers=_handlers(calls), vehicles=lambda: (1,)) as b, \
                _operator(broker.port, "viewer", "v-secret") as viewer, \
                _operator(broker.port, "operator", "o-secret") as operator:
            await b.wait_connected(10.0)
            await viewer.send(1, {"id": "from-viewer", "command": "stop_behaviour"})
            await operator.send(1, {"id": "from-operator", "command": "stop_behaviour"})
            await operator.wait(lambda: operator.on("/1/reply"))
            assert [c.request_id for c in calls] == ["from-operator"]
            assert [r["id"] for r in viewer.on("/1/reply")] == ["from-operator"]
            assert b.stats.commands_received == 1

        with pytest.raises(aiomqtt.MqttError):
            async with _operator(broker.port, "operator", "wrong"):
                pass
        intruder = MqttBridge(_config(broker.url, username="daemon", password="wrong"))
        async with intruder:
            await _wait(lambda: intruder.stats.connect_failures >= 2)
            assert not intruder.connected
            assert "wrong" not in intruder.stats.last_error
    assert "d-secret" not in broker.log() and "v-secret" not in broker.log()


@pytest.mark.skipif(shutil.which("openssl") is None,
                    reason="the TLS broker's certificate is made with the openssl program")
async def test_tls_broker_with_its_ca_connects_and_without_it_is_refused(
        tmp_path: Path) -> None:
    with MosquittoBroker(tmp_path, tls=True) as broker:
        assert broker.certificate is not None
        good = MqttBridge(_config(broker.tls_url, tls_ca_file=str(broker.certificate)),
                          vehicles=lambda: (1,))
        async with good:
            await good.wait_connected(10.0)
        untrusted = MqttBridge(_config(broker.tls_url))
        async with untrusted:
            # The refusal names the certificate (an attempt may also time out on a busy host).
            await _wait(lambda: "CERTIFICATE" in untrusted.stats.last_error.upper(), 20.0)
            assert not untrusted.connected and untrusted.stats.connects == 0


def test_urls_and_config_refuse_credentials_on_the_command_line() -> None:
    assert parse_mqtt_url("mqtt://127.0.0.1").port == 1883
    assert parse_mqtt_url("mqtts://broker.local").port == 8883
    for bad, fragment in [("mqtt://u:p@127.0.0.1:1883", "credentials"),
                          ("http://127.0.0.1:1883", "mqtt://"), ("mqtt://:1883", "host"),
                          ("mqtt://127.0.0.1:99999", "port"), ("", "empty"),
                          ("mqtt://127.0.0.1:1883/x", "path")]:
        with pytest.raises(ValueError, match=fragment):
            parse_mqtt_url(bad)
    with pytest.raises(ValueError, match="mqtts"):
        MqttConfig("mqtt://127.0.0.1:1883", tls_ca_file="ca.pem")
    with pytest.raises(ValueError, match="telemetry_rate_hz"):
        MqttConfig("mqtt://127.0.0.1:1883", telemetry_rate_hz=0.0)
    config = MqttConfig("mqtt://127.0.0.1:1883", username="me", password="pw")
    assert "pw" not in repr(config)
    assert config.with_environment({"GCS_MQTT_PASSWORD": "other"}).password == "pw"
    assert MqttConfig("mqtt://h:1").with_environment({}).username is None


# ----------------------------------------------- the daemon, a signed SITL and a real broker
def _intruder_packets() -> list[bytes]:
    intruder = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    rtl = intruder.command_long_encode(1, 1, mavlink2.MAV_CMD_DO_SET_MODE, 0, 1, 11,
                                       0, 0, 0, 0, 0)
    level = intruder.set_attitude_target_encode(0, 1, 1, 71, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 0)
    return [bytes(rtl.pack(intruder)), bytes(level.pack(intruder))]


async def test_daemon_flies_signed_sitl_through_a_broker_restart_and_obeys_operator(
        broker: MosquittoBroker, tmp_path: Path) -> None:
    key_file = tmp_path / "fleet.key"
    write_key_file(key_file, bytes(range(1, 33)))
    scenario = write_scenario(tmp_path / "s.toml", duration=300.0)
    port = free_udp_port()
    config = build_config(
        {"gcs": {"behaviour": "step_response", "start_s": 2.0,
                 "steps": [{"roll_deg": 15.0, "hold_s": 600.0}]}},
        [{"connect": [f"udpin:127.0.0.1:{port}"], "mqtt": broker.url, "mqtt_prefix": PREFIX,
          "mqtt_gcs_id": "g1", "signing_key_file": str(key_file)}])
    daemon = Daemon(config)
    run = asyncio.create_task(daemon.run(install_signal_handlers=False))
    await daemon.wait_started()
    sitl = subprocess.Popen(
        [sys.executable, "-m", "sitl", "run", "--scenario", str(scenario), "--mavlink",
         f"udpout:127.0.0.1:{port}", "--speedup", "4", "--report-dir", str(tmp_path / "r"),
         "--signing-key-file", str(key_file)],
        cwd=Path(__file__).resolve().parents[2], stdin=subprocess.DEVNULL,
        stderr=subprocess.PIPE)
    try:
        async with _operator(broker.port) as op:
            await _wait(lambda: daemon.pipeline.modes.in_command, 40.0)
            await op.wait(lambda: [t for t in op.on("/1/telemetry") if t.get("mode") == "GUIDED"]
                          and op.on("/1/setpoint"), 20.0)
            await op.wait(lambda: [e for e in op.on("/1/events")
                                   if e["kind"] == "mode_switch" and e["mode"] == "GUIDED"],
                          20.0)
            assert daemon.mqtt is not None
            bridge = daemon.mqtt.bridge

            # An unsigned intruder on the same link: the SITL's own UDP port.
            transport = daemon.managers[0].transport
            sitl_address = getattr(transport, "peer", None)
            assert sitl_address is not None
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rogue:
                for packet in _intruder_packets() * 3:
                    rogue.sendto(packet, sitl_address)

            broker.stop()
            await _wait(lambda: not bridge.connected)
            sent_before = daemon.pipeline.stats.setpoints_sent
            vehicle_time_before = daemon.pipeline.vehicle_time_s or 0.0
            await _wait(lambda: (daemon.pipeline.vehicle_time_s or 0.0)
                        > vehicle_time_before + 4.0, 30.0)
            # The flight went on without the broker: still in command, setpoints streaming.
            assert daemon.pipeline.modes.in_command
            assert daemon.pipeline.stats.setpoints_sent > sent_before + 20
            assert bridge.queued() <= bridge.config.queue_size
            assert bridge.stats.dropped_offline > 0
        broker.start()
        async with _operator(broker.port) as op:
            await bridge.wait_connected(20.0)
            await op.wait(lambda: op.on("/1/telemetry"), 20.0)

            def events(kind: str) -> list[Any]:
                return [e for e in op.on("/1/events") if e["kind"] == kind]

            def reply(request_id: str) -> Any:
                return next((r for r in op.on("/1/reply") if r["id"] == request_id), None)

            # The pilot takes the aircraft (a mode switch the daemon did not ask for).
            vehicle = daemon.vehicle
            assert vehicle is not None
            await vehicle.set_mode("LOITER")
            await op.wait(lambda: events("override_start"), 20.0)
            assert not daemon.pipeline.modes.in_command
            # The step response is one-shot: once overridden it cannot be started again.
            await op.send(1, {"id": "start-1", "command": "start_behaviour",
                              "args": {"behaviour": "step_response"}})
            again = await op.wait(lambda: reply("start-1"), 20.0)
            assert again["accepted"] is False and "finished" in again["reason"]
            # The operator stops it for good and sends the aircraft back to its mission.
            await op.send(1, {"id": "stop-1", "command": "stop_behaviour",
                              "args": {"fallback_mode": "AUTO"}})
            stopped = await op.wait(lambda: reply("stop-1"), 30.0)
            assert stopped["accepted"] is True and stopped["result"]["mode"] == "AUTO"
            await op.wait(lambda: [t for t in op.on("/1/telemetry")[-3:]
                                   if t.get("mode") == "AUTO"], 30.0)
            await op.send(1, {"id": "bad", "command": "start_behaviour",
                              "args": {"behaviour": "orbit"}})
            bad = await op.wait(lambda: reply("bad"))
            assert bad["accepted"] is False and "not loaded" in bad["reason"]
            behaviour = op.on("/1/behaviour")[-1]
            assert behaviour["active"] is False and behaviour["state"]["operator_hold"] is True
            assert bridge.stats.connects == 2
        daemon.request_stop("test")
        report = await asyncio.wait_for(run, 30.0)
    finally:
        if not run.done():
            daemon.request_stop("test")
            with contextlib.suppress(Exception):
                await asyncio.wait_for(run, 30.0)
        if sitl.poll() is None:
            sitl.send_signal(signal.SIGINT)
        sitl.wait(timeout=30)
        if sitl.stderr is not None:
            sitl.stderr.close()
    assert report["daemon"]["pipeline_errors"] == 0
    counters = daemon.managers[0].codec.signing_counters
    assert counters is not None and counters.accepted_signed > 100 and counters.refused == 0
    sitl_report = json.loads((tmp_path / "r" / "report.json").read_text())
    assert sitl_report["signing_refused_unsigned"] >= 6
    assert sitl_report["signing_accepted_signed"] > 100
    changes = [(c["from"], c["to"]) for c in sitl_report["mode_changes"]]
    # Never RTL: the intruder's commands were ignored.
    assert changes == [("AUTO", "GUIDED"), ("GUIDED", "LOITER"), ("LOITER", "AUTO")]


def test_daemon_config_takes_secrets_from_file_and_environment_never_flags(
        tmp_path: Path) -> None:
    parser = argparse.ArgumentParser()
    add_config_flags(parser)
    flags = {a for action in parser._actions for a in action.option_strings}
    assert {"--mqtt", "--mqtt-password-file", "--signing-key-file"} <= flags
    assert not {"--mqtt-password", "--mqtt-username", "--signing-key"} & flags

    password_file = tmp_path / "pw"
    password_file.write_text("s3cret\n")
    env = env_overrides({"GCS_MQTT": "mqtt://127.0.0.1:1883", "GCS_MQTT_USERNAME": "gcs",
                         "GCS_MQTT_PASSWORD_FILE": str(password_file),
                         "GCS_SIGNING_KEY": "ab" * 32})
    config = build_config({}, [env])
    mqtt = config.mqtt_config()
    assert mqtt is not None and mqtt.username == "gcs" and mqtt.password == "s3cret"
    assert config.signing_secret() == bytes([0xAB]) * 32
    assert "ab" * 32 not in repr(config) and "s3cret" not in repr(mqtt)
    table = config_as_dict(config)
    assert "signing_key" not in table and "mqtt_username" not in table
    assert table["mqtt"] == "mqtt://127.0.0.1:1883"

    with pytest.raises(ConfigError, match="credentials"):
        build_config({"mqtt": "mqtt://u:p@127.0.0.1:1883"})
    with pytest.raises(ConfigError, match="signing_key"):
        build_config({"signing_key": "00"})
    with pytest.raises(ConfigError, match="mqtt_password_file"):
        build_config({"mqtt": "mqtt://127.0.0.1:1883",
                      "mqtt_password_file": str(tmp_path / "missing")})
