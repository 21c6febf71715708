"""Operator behaviour switches over a real Mosquitto broker with a real SITL process: a daemon
started with behaviour 'none' is told to run step_response, takes GUIDED and streams, is
stopped back to AUTO, restarted with a new instance; bad names and gains are refused with the
reason; the SITL's roll follows from the first instant of GUIDED (no guided-loiter excursion);
the tlog replays identically across the switches."""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import signal
import subprocess
from collections.abc import AsyncIterator, Awaitable, Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from flighttest.fly import free_udp_port
from gcs.config import DaemonConfig, build_config
from gcs.daemon import Daemon
from gcs.replay import replay_tlog
from gcs.setpoints import CommandState
from gcs.tlog import read_tlog
from tests.gcs.conftest import sitl_process, write_scenario
from tests.gcs.mosquitto_broker import MosquittoBroker, mosquitto_available
from tests.gcs.synthetic_vehicle import roll_of
from tests.gcs.test_mqtt import PREFIX, _operator, _wait

pytestmark = [
    pytest.mark.external, pytest.mark.integration, pytest.mark.timeout(90),
    pytest.mark.skipif(not mosquitto_available(),
                       reason="needs /usr/sbin/mosquitto and mosquitto_passwd "
                              "(Debian package mosquitto)"),
]

FOLLOW_MARGIN_RAD = math.radians(4.0)
"""How far outside [roll at takeover, setpoint] the roll may go right after takeover (the
SITL's roll loop settles without overshoot; its guided loiter would bank to ROLL_LIMIT_DEG,
35 deg in this scenario)."""


@dataclass
class SwitchFlight:
    """A daemon on `broker` (its [gcs] table given) and the `sitl run` process it flies,
    MAVLink over UDP loopback at 4x speed; the daemon's tlog at `tlog`, the SITL's report in
    `report_dir`."""

    broker: MosquittoBroker
    config: DaemonConfig
    daemon: Daemon
    run: asyncio.Task[dict[str, Any]]
    sitl: subprocess.Popen[bytes]
    tlog: Path
    report_dir: Path

    async def stop(self) -> dict[str, Any]:
        """Stop the daemon (its report), then the SITL (it writes its report on SIGINT)."""
        self.daemon.request_stop("test")
        try:
            return await asyncio.wait_for(self.run, 30.0)
        finally:
            await self.close()

    async def close(self) -> None:
        """Stop whatever still runs, a failed test's flight too."""
        if not self.run.done():
            self.daemon.request_stop("test")
            with contextlib.suppress(Exception):
                await asyncio.wait_for(self.run, 30.0)
        if self.sitl.poll() is None:
            self.sitl.send_signal(signal.SIGINT)
        self.sitl.wait(timeout=30)
        if self.sitl.stderr is not None:
            self.sitl.stderr.close()


StartFlight = Callable[[dict[str, Any]], Awaitable[SwitchFlight]]
"""The `switch_flight` fixture: start(gcs table) -> its SwitchFlight."""


@pytest.fixture
async def switch_flight(tmp_path: Path, broker: MosquittoBroker) -> AsyncIterator[StartFlight]:
    """start(gcs table) -> a SwitchFlight on the conftest's 300 s kinematic scenario, the
    daemon started before the SITL; whatever is left running is stopped afterwards."""
    flights: list[SwitchFlight] = []

    async def start(gcs: dict[str, Any]) -> SwitchFlight:
        scenario = write_scenario(tmp_path / "s.toml", duration=300.0)
        port = free_udp_port()
        tlog = tmp_path / "flight.tlog"
        config = build_config(
            {"gcs": gcs},
            [{"connect": [f"udpin:127.0.0.1:{port}"], "tlog": str(tlog), "mqtt": broker.url,
              "mqtt_prefix": PREFIX, "mqtt_gcs_id": "g1"}])
        daemon = Daemon(config)
        run = asyncio.create_task(daemon.run(install_signal_handlers=False))
        await daemon.wait_started()
        sitl = sitl_process(scenario, port, tmp_path / "r", speedup=4.0)
        flights.append(SwitchFlight(broker, config, daemon, run, sitl, tlog, tmp_path / "r"))
        return flights[-1]

    yield start
    for flight in flights:
        await flight.close()


def _takeover_excursions(tlog: Path, window_s: float = 2.0) -> list[float]:
    """For each GUIDED request of the flight: how far (rad) the vehicle's roll left the band
    between its roll at the request and the first setpoint after it, over `window_s` of
    vehicle time from the request (the mode changes a link delay after it)."""
    attitude: list[tuple[float, float]] = []
    takeovers: list[tuple[float, float]] = []
    request_s: float | None = None
    for record in read_tlog(tlog):
        msg = record.msg
        if record.direction == "received" and msg.get_type() == "ATTITUDE":
            attitude.append((msg.time_boot_ms / 1000.0, float(msg.roll)))
        elif (record.direction == "sent" and msg.get_type() == "COMMAND_LONG"
              and int(msg.param2) == 15 and msg.confirmation == 0 and attitude):
            request_s = attitude[-1][0]  # a first DO_SET_MODE GUIDED, not a retry
        elif (record.direction == "sent" and msg.get_type() == "SET_ATTITUDE_TARGET"
              and request_s is not None):
            takeovers.append((request_s, roll_of(msg)))
            request_s = None
    out = []
    for t0, target in takeovers:
        roll0 = [r for t, r in attitude if t <= t0][-1]
        low, high = min(roll0, target), max(roll0, target)
        window = [r for t, r in attitude if t0 <= t <= t0 + window_s]
        assert len(window) > 10
        out.append(max(max(low - r, r - high, 0.0) for r in window))
    return out


async def test_operator_switches_behaviours_on_a_sitl_through_mosquitto(
        switch_flight: StartFlight) -> None:
    flight = await switch_flight({"behaviour": "none"})
    daemon = flight.daemon
    async with _operator(flight.broker.port) as op:
        def reply(request_id: str) -> Any:
            return next((r for r in op.on("/1/reply") if r["id"] == request_id), None)

        async def ask(request_id: str, args: dict[str, Any],
                      command: str = "start_behaviour") -> Any:
            await op.send(1, {"id": request_id, "command": command, "args": args})
            return await op.wait(lambda: reply(request_id), 20.0)

        await _wait(lambda: daemon.sessions[1].limits_read, 40.0)
        await op.wait(lambda: op.on("/1/telemetry"), 20.0)
        pipeline = daemon.pipeline

        bad = await ask("bad-name", {"behaviour": "orbit"})
        assert bad["accepted"] is False
        assert "orbit" in bad["reason"] and "step_response" in bad["reason"]
        bad = await ask("bad-gain", {"behaviour": "step_response",
                                     "gains": {"k_psi": 2.0},
                                     "steps": [{"roll_deg": 10, "hold_s": 5}]})
        assert bad["accepted"] is False and "unknown gain" in bad["reason"]
        bad = await ask("bad-steps", {"behaviour": "step_response"})
        assert bad["accepted"] is False and "at least one step" in bad["reason"]
        assert daemon.behaviour.name == "none"
        assert pipeline.modes.state is CommandState.AUTOPILOT

        started = await ask("start-1", {"behaviour": "step_response",
                                        "steps": [{"roll_deg": 10, "hold_s": 600}]})
        assert started["accepted"] is True, started
        assert started["result"]["replaced"] == "none"
        assert started["result"]["new_instance"] is True
        await _wait(lambda: pipeline.modes.in_command, 20.0)
        await op.wait(lambda: [t for t in op.on("/1/telemetry")
                               if t.get("mode") == "GUIDED"], 20.0)
        streamed = pipeline.stats.setpoints_sent
        t_guided = pipeline.vehicle_time_s or 0.0
        await _wait(lambda: (pipeline.vehicle_time_s or 0.0) > t_guided + 3.0, 20.0)
        assert pipeline.stats.setpoints_sent > streamed + 50
        assert op.on("/1/setpoint")

        stopped = await ask("stop-1", {}, "stop_behaviour")
        assert stopped["accepted"] is True
        assert stopped["result"]["stopped"] == "step_response"
        await _wait(lambda: pipeline.modes.state is CommandState.AUTOPILOT, 20.0)
        await op.wait(lambda: [t for t in op.on("/1/telemetry")[-3:]
                               if t.get("mode") == "AUTO"], 20.0)
        assert daemon.behaviour.name == "none"
        first = daemon.vehicle_report(daemon.sessions[1])
        assert first["behaviour"] == "none"

        again = await ask("start-2", {"behaviour": "step_response",
                                      "steps": [{"roll_deg": -10, "hold_s": 600}]})
        assert again["accepted"] is True and again["result"]["new_instance"] is True
        await _wait(lambda: pipeline.modes.in_command, 20.0)
        t_again = pipeline.vehicle_time_s or 0.0
        await _wait(lambda: (pipeline.vehicle_time_s or 0.0) > t_again + 2.5, 20.0)
        assert daemon.behaviour.name == "step_response"
    report = await flight.stop()
    assert report["daemon"]["pipeline_errors"] == 0 and report["daemon"]["handed_back"]
    sitl_report = json.loads((flight.report_dir / "report.json").read_text())
    changes = [(c["from"], c["to"]) for c in sitl_report["mode_changes"]]
    assert changes == [("AUTO", "GUIDED"), ("GUIDED", "AUTO")] * 2
    # The setpoint is there when GUIDED begins: the roll heads for it at once.
    excursions = _takeover_excursions(flight.tlog)
    assert len(excursions) == 2
    assert max(excursions) < FOLLOW_MARGIN_RAD, [math.degrees(e) for e in excursions]
    # The switches are in the tlog, so the replay reproduces every setpoint across them.
    result = replay_tlog(flight.tlog, flight.config)
    assert result.identical, result.first_mismatch
    assert result.setpoints_logged > 100


TRACKING_ON_COMMAND = {
    "behaviour": "track_target", "setpoint_rate_hz": 25.0,
    "gains": {"settle_s": 30.0, "k1_per_s": 3.0, "eta_bar_deg": 30.0, "phi_bar_deg": 20.0,
              "design_airspeed_mps": 13.0, "design_wind_mps": 0.0, "design_altitude_m": 60.0,
              "camera_depression_deg": 30.0, "camera_width_px": 480, "camera_height_px": 360,
              "on_command": 1.0}}


async def test_replay_of_an_mqtt_track_target_run_reproduces_its_setpoints(
        switch_flight: StartFlight) -> None:
    # The tracking behaviour waits for the operator; track_target (a ground point, the
    # vehicle's search point) makes it take command. The command is in the tlog, so a
    # replay does the same at the same point of the message sequence.
    flight = await switch_flight(TRACKING_ON_COMMAND)
    daemon = flight.daemon
    async with _operator(flight.broker.port) as op:
        await _wait(lambda: daemon.sessions[1].limits_read, 40.0)
        await op.wait(lambda: op.on("/1/telemetry"), 20.0)
        pipeline = daemon.pipeline
        t0 = pipeline.vehicle_time_s or 0.0
        await _wait(lambda: (pipeline.vehicle_time_s or 0.0) > t0 + 2.0, 20.0)
        assert pipeline.stats.setpoints_sent == 0  # waiting for the operator
        link = daemon.vehicle_link(1)
        assert link is not None and link.telemetry.position is not None
        pos = link.telemetry.position
        await op.send(1, {"id": "t1", "command": "track_target", "args": {
            "latitude_deg": pos.latitude_deg + 0.002,
            "longitude_deg": pos.longitude_deg}})
        answer = await op.wait(lambda: next(
            (r for r in op.on("/1/reply") if r["id"] == "t1"), None), 20.0)
        assert answer["accepted"] is True, answer
        await _wait(lambda: pipeline.stats.setpoints_sent > 100, 30.0)
    await flight.stop()
    result = replay_tlog(flight.tlog, flight.config)
    assert result.setpoints_logged > 100
    assert result.identical, result.first_mismatch
