"""Two ground stations nobody here wrote fly the SITL over real sockets: MAVProxy (headless,
commands piped on stdin) and MAVSDK-Python (its bundled C++ core through ctypes)."""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
import queue
import re
import socket
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from tests.sitl.mavlink_harness import free_port, sitl_process, wait_for_tcp
from vision.geodesy import ned_from_geodetic

pytestmark = [pytest.mark.integration, pytest.mark.external, pytest.mark.timeout(150)]

ROOT = Path(__file__).resolve().parents[2]
# MAVProxy lives in its own tool environment (`make mavproxy`): its GUI OpenCV must not share the
# project's environment with opencv-python-headless.
MAVPROXY = Path(os.environ.get("MAVPROXY", ROOT / ".tools/mavproxy/bin/mavproxy.py"))


class Console:
    """MAVProxy's merged stdout, read on a thread, searched as one growing text."""

    def __init__(self, proc: subprocess.Popen[bytes]) -> None:
        self.proc = proc
        self.text = ""
        self._chunks: queue.Queue[bytes] = queue.Queue()
        threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self) -> None:
        assert self.proc.stdout is not None
        for line in iter(self.proc.stdout.readline, b""):
            self._chunks.put(line)

    def expect(self, pattern: str, timeout_s: float = 15.0, since: int = 0) -> re.Match[str]:
        deadline = time.monotonic() + timeout_s
        regex = re.compile(pattern)
        while True:
            found = regex.search(self.text, since)
            if found:
                return found
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f"MAVProxy never printed {pattern!r}; got:\n{self.text}")
            with contextlib.suppress(queue.Empty):
                self.text += self._chunks.get(timeout=min(left, 0.2)).decode(errors="replace")

    def send(self, line: str) -> int:
        """Type a command; returns the output position to search from."""
        assert self.proc.stdin is not None
        mark = len(self.text)
        self.proc.stdin.write((line + "\n").encode())
        self.proc.stdin.flush()
        return mark


def test_mavproxy_connects_shows_mode_fetches_params_and_flies_a_mission(
        tmp_path: Path) -> None:
    port = free_port()
    waypoints = tmp_path / "mission.txt"
    waypoints.write_text(
        "QGC WPL 110\n"
        "0\t1\t0\t16\t0\t0\t0\t0\t-35.363261\t149.165230\t584.0\t1\n"
        "1\t0\t3\t16\t0\t0\t0\t0\t-35.360000\t149.165230\t100.0\t1\n"
        "2\t0\t3\t16\t0\t0\t0\t0\t-35.360000\t149.170000\t110.0\t1\n"
        "3\t0\t3\t17\t0\t0\t0\t0\t-35.363261\t149.170000\t120.0\t1\n")
    assert MAVPROXY.exists(), f"no MAVProxy at {MAVPROXY}: `make mavproxy` installs it"
    with sitl_process(tmp_path, [f"tcpin:127.0.0.1:{port}"], speedup=5.0) as sitl:
        wait_for_tcp(port, sitl.proc)
        home = tmp_path / "home"
        home.mkdir()
        proc = subprocess.Popen(
            [str(MAVPROXY.with_name("python")), str(MAVPROXY), f"--master=tcp:127.0.0.1:{port}",
             f"--state-basedir={home}", "--default-modules=link,param,wp,mode,cmdlong"],
            cwd=home, env={**os.environ, "HOME": str(home)}, stdin=subprocess.PIPE,
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        try:
            console = Console(proc)
            detected = console.expect(r"Detected vehicle 1:1")
            t_detected = time.monotonic()
            console.expect(r"Mode AUTO")
            # MAVFTP refused at once: no 11 s wait for the classic parameter list.
            console.expect(r"Received (\d+) parameters", since=detected.start())
            assert time.monotonic() - t_detected < 9.0
            mark = console.send("param show ROLL_LIMIT_DEG")
            console.expect(r"ROLL_LIMIT_DEG\s+45", since=mark)
            mark = console.send("param set ROLL_LIMIT_DEG 500")
            console.expect(r"Param refused: ROLL_LIMIT_DEG", since=mark)
            mark = console.send(f"wp load {waypoints}")
            console.expect(r"MISSION_ACK: TYPE_MISSION: ACCEPTED", since=mark)
            mark = console.send("wp list")
            listed = console.expect(r"Saved (\d+) waypoints", since=mark)
            assert listed.group(1) == "4"
            console.expect(r"17 3 -35\.36326\d* 149\.16999\d* 120\.0", since=mark)
            mark = console.send("mode GUIDED")
            console.expect(r"Mode GUIDED", since=mark)
            mark = console.send("guided -35.3610 149.1660 120")
            console.expect(r"COMMAND_ACK: DO_REPOSITION: ACCEPTED", since=mark)
            mark = console.send("mode AUTO")
            console.expect(r"Mode AUTO", since=mark)
        finally:
            if proc.stdin is not None:
                proc.stdin.close()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        report = sitl.stop()
        assert report["mavlink_rejected_param"] >= 1
        assert report["final_mode"] == "AUTO"


async def _mavsdk_session(port: int) -> dict[str, Any]:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
    from mavsdk.plugins.mission_raw import MissionItem

    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as sdk:
        await sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await sdk.first_autopilot(20.0)
        assert system is not None
        telemetry = TelemetryAsync(system)
        await asyncio.sleep(1.0)
        position = await telemetry.position()
        attitude = await telemetry.attitude_euler()
        mode = await telemetry.flight_mode()
        mission = MissionRawAsync(system)
        items = [MissionItem(0, 0, 16, 0, 1, 0, 0, 0, 0, -353632610, 1491652300, 584.0, 0),
                 MissionItem(1, 6, 16, 1, 1, 0, 0, 0, 0, -353600000, 1491652300, 100.0, 0),
                 MissionItem(2, 6, 17, 0, 1, 0, 0, 0, 0, -353600000, 1491700000, 110.0, 0)]
        await mission.upload_mission(items)
        downloaded = await mission.download_mission()
        return {"position": position, "attitude": attitude, "mode": mode,
                "sent": items, "downloaded": downloaded}


def test_mavsdk_reads_telemetry_and_round_trips_a_raw_mission(tmp_path: Path) -> None:
    from mavsdk.plugins.telemetry import FlightMode

    from sitl.mavlink_vehicle import DEFAULT_ORIGIN

    port = free_port(socket.SOCK_DGRAM)
    with sitl_process(tmp_path, [f"udpout:127.0.0.1:{port}"], speedup=5.0) as sitl:
        result = asyncio.run(_mavsdk_session(port))
        report = sitl.stop()
    position = result["position"]
    north, east, _ = ned_from_geodetic(DEFAULT_ORIGIN, math.radians(position.latitude_deg),
                                       math.radians(position.longitude_deg),
                                       position.absolute_altitude_m)
    # The scenario's aircraft flies a 500 m triangle at 100 m above home.
    assert -200.0 < north < 700.0 and -200.0 < east < 700.0
    assert position.relative_altitude_m == pytest.approx(100.0, abs=15.0)
    assert position.absolute_altitude_m == pytest.approx(DEFAULT_ORIGIN.alt_m + 100.0, abs=15.0)
    assert abs(result["attitude"].roll_deg) <= 46.0
    assert result["mode"] == FlightMode.MISSION
    sent, got = result["sent"], result["downloaded"]
    assert len(got) == len(sent)
    assert got[0].seq == 0 and got[0].command == 16  # home at item 0, as ArduPilot keeps it
    assert [(i.command, i.x, i.y, i.z) for i in got[1:]] == [
        (i.command, i.x, i.y, i.z) for i in sent[1:]]
    assert report["mavlink_rejected_mission_item"] == 0
