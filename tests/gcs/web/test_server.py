"""The web view's endpoints answering from a live `gcs run --web` flying against a real
`sitl run` process over UDP, and its refusals: no token, a wrong token, malformed WebSocket
messages, a non-loopback bind without a token."""

from __future__ import annotations

import asyncio
import json
import socket
import time
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

import aiohttp
import cv2
import numpy as np
import pytest

from flighttest.fly import free_udp_port
from gcs.cli import main
from gcs.config import build_config
from gcs.daemon import Daemon
from tests.gcs.web.conftest import (
    ROOT,
    TOKEN,
    LiveStation,
    free_tcp_port,
    wait_for,
)

pytestmark = [pytest.mark.integration, pytest.mark.timeout(180)]

STEPS = [{"roll_deg": 10, "hold_s": 600}]


@asynccontextmanager
async def websocket(base_url: str) -> AsyncIterator[Any]:
    async with aiohttp.ClientSession() as http, http.ws_connect(base_url + "ws") as ws:
        yield ws


async def receive(ws: Any, kind: str, timeout_s: float = 10.0,
                  match: Any = None) -> dict[str, Any]:
    """The next message of type `kind` (and satisfying `match`), skipping the others."""
    deadline = time.monotonic() + timeout_s
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            raise AssertionError(f"no {kind!r} message within {timeout_s} s")
        msg = await ws.receive(timeout=left)
        assert msg.type == aiohttp.WSMsgType.TEXT, msg
        data = json.loads(msg.data)
        if data["type"] == kind and (match is None or match(data)):
            return dict(data)


def command(name: str, args: dict[str, Any], request_id: str, token: str | None = TOKEN,
            system_id: Any = 1) -> dict[str, Any]:
    body: dict[str, Any] = {"type": "command", "system_id": system_id,
                            "command": {"id": request_id, "command": name, "args": args}}
    if token is not None:
        body["token"] = token
    return body


def test_vehicles_endpoint_reports_the_flying_vehicle(station: LiveStation) -> None:
    vehicles = station.vehicles()
    assert [v["system_id"] for v in vehicles] == [1]
    v = vehicles[0]
    for key in ("system_id", "mode", "armed", "lat", "lon", "alt_m", "airspeed_mps", "roll_rad",
                "pitch_rad", "behaviour", "in_command", "last_setpoint", "estimates", "link"):
        assert key in v, key
    assert v["mode"] == "AUTO" and v["armed"] is True
    assert v["behaviour"] == "none" and v["in_command"] is False
    assert v["last_setpoint"] is None
    assert abs(v["airspeed_mps"] - 13.0) < 1.0 and abs(v["alt_m"] - 40.0) < 3.0
    assert -90 <= v["lat"] <= 90 and -180 <= v["lon"] <= 180
    assert v["link"]["connected"] and v["link"]["alive"] and v["link"]["messages"] > 10
    assert v["cameras"] == [1]
    # The mission, downloaded over the link: the scenario's square, in the local frame whose
    # origin is the first fix (the start point, give or take one telemetry period).
    wps = wait_for(lambda: station.vehicles()[0]["waypoints"], 20.0, "the mission")
    corners = [(w["north_m"], w["east_m"]) for w in wps]
    expected = [(260, 0), (260, 260), (0, 260), (0, 0)]
    assert len(corners) == 4
    for (n, e), (n0, e0) in zip(corners, expected, strict=True):
        assert abs(n - n0) < 5.0 and abs(e - e0) < 1.0, corners


def test_estimates_carry_position_covariance_and_ellipse(station: LiveStation) -> None:
    def with_estimate() -> Any:
        v = station.vehicles()[0]
        located = [e for e in v["estimates"] if e["north_m"] is not None]
        return located and located[0]

    e = wait_for(with_estimate, 40.0, "an estimate of the red column")
    assert e["source"] == "ekf" and e["range_m"] > 0
    cov = np.array(e["covariance_ne"], dtype=float)
    assert cov.shape == (2, 2) and np.allclose(cov, cov.T, atol=1e-3)
    assert np.all(np.linalg.eigvalsh(cov) >= -1e-6)
    assert e["ellipse"]["major_m"] >= e["ellipse"]["minor_m"] >= 0.0


async def test_mjpeg_stream_carries_overlaid_camera_frames(station: LiveStation) -> None:
    frames: list[np.ndarray] = []
    async with aiohttp.ClientSession() as http, \
            http.get(station.base_url + "video/1/1.mjpg") as response:
        assert response.status == 200
        assert response.headers["Content-Type"].startswith("multipart/x-mixed-replace")
        assert "boundary=frame" in response.headers["Content-Type"]
        reader = aiohttp.MultipartReader.from_response(response)
        while len(frames) < 3:
            part = await asyncio.wait_for(reader.next(), 15.0)
            assert part is not None
            assert part.headers["Content-Type"] == "image/jpeg"
            data = await part.read()
            assert int(part.headers["Content-Length"]) == len(data)
            image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
            assert image is not None and image.shape == (240, 320, 3)
            frames.append(image)
    # New frames, not one picture sent again.
    assert not np.array_equal(frames[0], frames[-1])


async def test_video_of_an_unknown_vehicle_or_camera_is_not_found(station: LiveStation) -> None:
    async with aiohttp.ClientSession() as http:
        async with http.get(station.base_url + "video/9/1.mjpg") as response:
            assert response.status == 404
            assert "vehicle 9" in await response.text()
        async with http.get(station.base_url + "video/1/999.mjpg") as response:
            assert response.status == 404


async def test_websocket_says_hello_then_pushes_state_at_5_hz_or_more(
        station: LiveStation) -> None:
    async with websocket(station.base_url) as ws:
        hello = await receive(ws, "hello")
        assert hello["commands_enabled"] is True
        assert "step_response" in hello["behaviours"]
        assert hello["vehicles"][0]["system_id"] == 1
        assert hello["scene"]["true_obstacles_known"] is False
        await receive(ws, "state")
        times = []
        start = time.monotonic()
        while time.monotonic() - start < 2.0:
            state = await receive(ws, "state")
            times.append(state["vehicles"][0]["vehicle_time_s"])
        assert len(times) >= 10  # 2 s at 5 Hz, the floor (the server pushes at 10)
        assert times[-1] > times[0]


async def test_malformed_websocket_messages_get_an_error_and_change_nothing(
        station: LiveStation) -> None:
    good = command("start_behaviour", {"behaviour": "step_response", "steps": STEPS}, "x")
    bad_messages: list[Any] = [
        "not json at all", "[1, 2, 3]", '{"type": "command", "token": NaN}',
        json.dumps({"type": "subscribe"}),
        json.dumps({**good, "extra": 1}),
        json.dumps({**good, "system_id": "one"}),
        json.dumps({**good, "system_id": 0}),
        json.dumps({**good, "command": "start_behaviour"}),
        b"\x00\x01binary",
    ]
    async with websocket(station.base_url) as ws:
        await receive(ws, "hello")
        for message in bad_messages:
            if isinstance(message, bytes):
                await ws.send_bytes(message)
            else:
                await ws.send_str(message)
            error = await receive(ws, "error")
            assert error["reason"], message
        state = await receive(ws, "state")
    v = state["vehicles"][0]
    assert v["behaviour"] == "none" and not v["operator_hold"] and v["mode"] == "AUTO"
    assert v["setpoints_sent"] == 0


async def test_commands_without_the_right_token_are_refused(station: LiveStation) -> None:
    start = {"behaviour": "step_response", "steps": STEPS}
    async with websocket(station.base_url) as ws:
        await receive(ws, "hello")
        await ws.send_json(command("start_behaviour", start, "no-token", token=None))
        error = await receive(ws, "error")
        assert error["id"] == "no-token" and "token" in error["reason"]
        await ws.send_json(command("start_behaviour", start, "bad-token",
                                   token=TOKEN[:-1] + "X"))
        error = await receive(ws, "error")
        assert error["id"] == "bad-token" and "token" in error["reason"]
        await ws.send_json(command("start_behaviour", start, "int-token", token=12345))
        assert "token" in (await receive(ws, "error"))["reason"]
        await asyncio.sleep(0.5)
        state = await receive(ws, "state")
    assert state["vehicles"][0]["behaviour"] == "none"
    assert state["vehicles"][0]["mode"] == "AUTO"


async def test_invalid_commands_are_refused_with_the_validators_reason(
        station: LiveStation) -> None:
    async with websocket(station.base_url) as ws:
        await receive(ws, "hello")
        await ws.send_json(command("start_behaviour", {"behaviour": "orbit"}, "bad-name"))
        reply = await receive(ws, "reply", match=lambda r: r["id"] == "bad-name")
        assert reply["accepted"] is False
        assert "orbit" in reply["reason"] and "step_response" in reply["reason"]
        await ws.send_json(command("start_behaviour", {"behaviour": "step_response"},
                                   "no-steps"))
        reply = await receive(ws, "reply", match=lambda r: r["id"] == "no-steps")
        assert reply["accepted"] is False and "at least one step" in reply["reason"]
        await ws.send_json(command("launch_missiles", {}, "unknown"))
        reply = await receive(ws, "reply", match=lambda r: r["id"] == "unknown")
        assert reply["accepted"] is False and "unknown command" in reply["reason"]
        await ws.send_json(command("start_behaviour", {"behaviour": "step_response",
                                                      "steps": STEPS}, "other", system_id=7))
        reply = await receive(ws, "reply", match=lambda r: r["id"] == "other")
        assert reply["accepted"] is False and "not served" in reply["reason"]
        state = await receive(ws, "state")
    assert state["vehicles"][0]["behaviour"] == "none"


async def test_operator_switches_behaviour_and_hands_back_over_the_websocket(
        station: LiveStation) -> None:
    async with websocket(station.base_url) as ws:
        await receive(ws, "hello")
        await ws.send_json(command("start_behaviour", {"behaviour": "step_response",
                                                      "steps": STEPS}, "start-1"))
        reply = await receive(ws, "reply", match=lambda r: r["id"] == "start-1")
        assert reply["accepted"] is True, reply
        assert reply["result"]["replaced"] == "none"
        state = await receive(ws, "state", 30.0, lambda s: s["vehicles"][0]["mode"] == "GUIDED")
        v = state["vehicles"][0]
        assert v["behaviour"] == "step_response"
        state = await receive(ws, "state", 10.0,
                              lambda s: s["vehicles"][0]["last_setpoint"] is not None)
        assert abs(state["vehicles"][0]["last_setpoint"]["roll_rad"] - np.radians(10)) < 1e-3
        await ws.send_json(command("stop_behaviour", {}, "stop-1"))
        reply = await receive(ws, "reply", match=lambda r: r["id"] == "stop-1")
        assert reply["accepted"] is True and reply["result"]["stopped"] == "step_response"
        state = await receive(ws, "state", 30.0, lambda s: s["vehicles"][0]["mode"] == "AUTO")
        v = state["vehicles"][0]
        assert v["behaviour"] == "none" and v["operator_hold"] is True
    async with websocket(station.base_url) as ws:
        hello = await receive(ws, "hello")
    kinds = [e["kind"] for e in hello["events"]]
    for kind in ("command_accepted", "behaviour_switch", "mode_confirmed", "mode_handback"):
        assert kind in kinds, kinds


async def test_a_websocket_from_another_origin_is_refused(station: LiveStation) -> None:
    async with aiohttp.ClientSession() as http:
        with pytest.raises(aiohttp.WSServerHandshakeError) as refused:
            await http.ws_connect(station.base_url + "ws",
                                  headers={"Origin": "http://evil.example"})
        assert refused.value.status == 403
        own = station.base_url.rstrip("/")
        async with http.ws_connect(station.base_url + "ws", headers={"Origin": own}) as ws:
            assert (await receive(ws, "hello"))["type"] == "hello"


def test_a_web_port_in_use_fails_the_start_with_its_reason(
        capsys: pytest.CaptureFixture[str]) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        status = main(["run", "--connect", f"udpin:127.0.0.1:{free_udp_port()}", "--web",
                       f"127.0.0.1:{port}"], {})
    assert status == 1 and "address already in use" in capsys.readouterr().err.lower()


def test_non_loopback_web_without_a_token_is_refused_at_start(
        capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    udp = f"udpin:127.0.0.1:{free_udp_port()}"
    assert main(["run", "--connect", udp, "--web", f"0.0.0.0:{free_tcp_port()}"], {}) == 2
    err = capsys.readouterr().err
    assert "without a token" in err and "GCS_WEB_TOKEN" in err
    assert main(["fly", "--scenario", str(ROOT / "examples/single_obstacles.toml"), "--web",
                 "0.0.0.0:8080", "--report-dir", str(tmp_path / "r")], {}) == 2
    assert "without a token" in capsys.readouterr().err
    # The token never comes from the command line.
    assert main(["run", "--connect", udp, "--web", "0.0.0.0:8080", "--web-token", TOKEN],
                {}) == 2
    assert "--web-token" in capsys.readouterr().err


async def test_a_view_only_web_view_refuses_every_command_and_reports_warnings() -> None:
    port = free_tcp_port()
    config = build_config({}, [{"connect": [f"udpin:127.0.0.1:{free_udp_port()}"],
                                "web": f"127.0.0.1:{port}"}])
    daemon = Daemon(config)
    run = asyncio.create_task(daemon.run(install_signal_handlers=False))
    try:
        await daemon.wait_started()
        async with websocket(f"http://127.0.0.1:{port}/") as ws:
            hello = await receive(ws, "hello")
            assert hello["commands_enabled"] is False
            await ws.send_json(command("stop_behaviour", {}, "s1", token="anything-at-all-x"))
            error = await receive(ws, "error")
            assert "no web_token" in error["reason"]
            # The daemon's own warnings reach the event log.
            daemon.counters.pipeline_errors += 2
            daemon.counters.last_error = "ValueError: a bad message"
            event = (await receive(ws, "event", match=lambda e: e["event"]["kind"]
                                   == "pipeline_error"))["event"]
            assert event["level"] == "warning" and "2 more" in event["detail"]
            assert "a bad message" in event["detail"]
        assert daemon.web.stats.token_refused == 1
        assert daemon.behaviour.name == "none" and not daemon.pipeline.operator_hold
    finally:
        daemon.request_stop("test")
        await asyncio.wait_for(run, 20.0)
