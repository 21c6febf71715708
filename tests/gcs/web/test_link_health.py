"""Counters in the open: what the links refused (peer, parse, ...) and the safety floor, in the
daemon's retained MQTT status (a real Mosquitto) and in the web page's link health (a real
headless chromium), against a live `sitl run` flight spoofed from a third address."""

from __future__ import annotations

import asyncio
import json
import socket
from pathlib import Path
from typing import Any

import aiomqtt
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.web.screenshot import CHROMIUM_ARGS, chromium_path
from tests.gcs.mosquitto_broker import MosquittoBroker, mosquitto_available
from tests.gcs.web.conftest import live_station

playwright = pytest.importorskip("playwright.sync_api", reason="needs Playwright for Python")

pytestmark = [
    pytest.mark.external, pytest.mark.integration, pytest.mark.timeout(240),
    pytest.mark.skipif(not Path("/usr/bin/chromium").exists(),
                       reason="needs /usr/bin/chromium (Debian package chromium; make chromium)"),
    pytest.mark.skipif(not mosquitto_available(), reason="needs mosquitto (Debian package)"),
]

STATUS_TOPIC = "t/gcs/g1/status"


def _spoof(port: int) -> None:
    """One HEARTBEAT and two ATTITUDE claiming system 1 from a third address (refused by peer
    locking: 3), and two corrupted packets (refused by the parser)."""
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as spoofer:
        spoofer.bind(("127.0.0.1", 0))
        target = ("127.0.0.1", port)
        spoofer.sendto(bytes(mav.heartbeat_encode(
            mavlink2.MAV_TYPE_FIXED_WING, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
            mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 11, mavlink2.MAV_STATE_ACTIVE
        ).pack(mav)), target)
        for i in range(2):
            spoofer.sendto(bytes(mav.attitude_encode(1000 + 20 * i, 0.5, 0, 0, 0, 0, 0)
                                 .pack(mav)), target)
        for _ in range(2):
            packet = bytearray(mav.attitude_encode(2000, 0.0, 0, 0, 0, 0, 0).pack(mav))
            packet[-1] ^= 0xFF
            spoofer.sendto(bytes(packet), target)


async def _status_until(port: int, predicate: Any, timeout_s: float = 20.0) -> dict[str, Any]:
    """The daemon's status messages (the retained one first) until one satisfies
    `predicate`."""
    async with aiomqtt.Client("127.0.0.1", port, identifier="op-health") as client:
        await client.subscribe(STATUS_TOPIC, qos=1)

        async def first() -> dict[str, Any]:
            async for msg in client.messages:
                body = json.loads(bytes(msg.payload))  # type: ignore[arg-type]
                if predicate(body):
                    return dict(body)
            raise AssertionError("subscription ended")

        return await asyncio.wait_for(first(), timeout_s)


def test_refusals_reach_the_mqtt_status_and_the_page_s_link_health(tmp_path: Path) -> None:
    (tmp_path / "broker").mkdir()
    with MosquittoBroker(tmp_path / "broker") as broker, live_station(
            tmp_path, duration_s=90.0,
            flags=["--mqtt", broker.url, "--mqtt-prefix", "t", "--mqtt-gcs-id", "g1"]
    ) as station:
        before = asyncio.run(_status_until(
            broker.port, lambda b: b.get("online") and "refusals" in b))
        assert before["refusals"]["peer"] == 0
        assert before["safety"]["1"]["trips"] == {}
        _spoof(station.udp_port)
        after = asyncio.run(_status_until(
            broker.port, lambda b: b.get("refusals", {}).get("peer", 0) >= 3
            and b["refusals"]["parse"] >= 2))
        assert after["online"] is True and after["refusals"]["peer"] == 3
        assert set(after["refusals"]) == {"signing", "peer", "clock", "parse", "system"}
        with playwright.sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=chromium_path(),
                                         args=list(CHROMIUM_ARGS))
            try:
                page = browser.new_page(viewport={"width": 1500, "height": 980})
                page.goto(station.base_url)
                page.wait_for_function(
                    "document.getElementById('refusals').textContent.includes('peer 3')",
                    timeout=20000)
                text = page.locator("#refusals").inner_text()
                parse = int(text.split("parse ")[1].split(",")[0])
                assert parse >= 2, text
                assert "signing 0" in text
                assert "no floor trips" in page.locator("#safety").inner_text()
            finally:
                browser.close()
