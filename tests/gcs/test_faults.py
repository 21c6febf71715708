"""The daemon under faults, as separate processes over UDP loopback: a `sitl run` vehicle and
a `gcs run` daemon (no lockstep), the probes of issue 21."""

from __future__ import annotations

import asyncio
import gc
import itertools
import json
import os
import signal
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from flighttest.fly import free_udp_port
from gcs.config import build_config
from gcs.daemon import Daemon
from gcs.tlog import read_tlog
from tests.gcs.conftest import PYTHON, ROOT, sitl_process, write_scenario
from tests.gcs.mosquitto_broker import mosquitto_available

PAUSE_S = 5.0


def _stop(proc: subprocess.Popen[bytes], timeout_s: float = 15.0) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(5)


@pytest.mark.integration
@pytest.mark.slow
def test_paused_daemon_resumes_with_fresh_setpoints_not_a_stale_burst(tmp_path: Path) -> None:
    """SIGSTOP the commanding daemon for 5 s, SIGCONT: its next setpoint is computed from the
    vehicle's newest state, and no burst of one setpoint per queued ATTITUDE follows."""
    scenario = write_scenario(tmp_path / "s.toml", duration=30.0)
    port = free_udp_port()
    tlog = tmp_path / "d.tlog"
    daemon = subprocess.Popen(
        [PYTHON, "-m", "gcs", "run", "--connect", f"udpin:127.0.0.1:{port}", "--tlog",
         str(tlog), "--gcs-behaviour", "step_response", "--gcs-start-s", "1.0",
         "--steps", "10,0,60", "--report", str(tmp_path / "report.json")],
        cwd=ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE)
    lines: list[str] = []
    in_command = threading.Event()
    started = threading.Event()

    def read_log() -> None:
        assert daemon.stderr is not None
        for raw in daemon.stderr:
            line = raw.decode(errors="replace")
            lines.append(line)
            if "event=started" in line:
                started.set()
            if "event=mode_confirmed mode=GUIDED" in line:
                in_command.set()

    reader = threading.Thread(target=read_log, daemon=True)
    reader.start()
    sitl = None
    try:
        assert started.wait(60.0), "".join(lines)[-2000:]
        sitl = sitl_process(scenario, port, tmp_path / "r", speedup=1.0)
        assert in_command.wait(60.0), "".join(lines)[-2000:]
        time.sleep(1.0)
        os.kill(daemon.pid, signal.SIGSTOP)
        time.sleep(PAUSE_S)
        os.kill(daemon.pid, signal.SIGCONT)
        time.sleep(2.0)
    finally:
        if daemon.poll() is None:
            os.kill(daemon.pid, signal.SIGCONT)
        _stop(daemon)
        if sitl is not None:
            _stop(sitl)
    reader.join(10.0)
    log = "".join(lines)
    assert tlog.exists(), log[-3000:]
    setpoints = [(r.timestamp_s, r.msg.time_boot_ms) for r in read_tlog(tlog)
                 if r.direction == "sent" and r.msg.get_type() == "SET_ATTITUDE_TARGET"]
    assert len(setpoints) > 50, log[-2000:]
    gaps = [(b[0] - a[0], i) for i, (a, b) in enumerate(itertools.pairwise(setpoints))]
    gap_s, index = max(gaps)
    assert gap_s > 0.8 * PAUSE_S, f"no pause in the setpoints: largest gap {gap_s:.2f} s"
    before_ms = setpoints[index][1]
    after = setpoints[index + 1:]
    # A stop that lands while the daemon computes a setpoint (between reading an ATTITUDE and
    # sending its answer) sends that one setpoint after the pause: it was computed from the
    # newest state there was. One such, then setpoints of after the pause, not of before it.
    in_flight = list(itertools.takewhile(
        lambda s: s[1] - before_ms < 0.8 * PAUSE_S * 1000.0, after))
    assert len(in_flight) <= 1, (before_ms, [ms for _, ms in after[:6]])
    assert len(after) > len(in_flight), "no setpoint after the pause"
    resumed_s, first_ms = after[len(in_flight)]
    assert first_ms - before_ms > 0.8 * PAUSE_S * 1000.0, (before_ms, first_ms)
    burst = [ms for t, ms in after[len(in_flight):] if t - resumed_s < 0.1]
    assert len(burst) <= 4, f"{len(burst)} setpoints in 0.1 s after the pause"
    assert max(burst) - min(burst) <= 200


async def _objects_after(seconds: float) -> int:
    await asyncio.sleep(seconds)
    gc.collect()
    return len(gc.get_objects())


def test_a_flood_leaves_the_daemon_s_retained_objects_flat(tmp_path: Path) -> None:
    """bench/flood_memory.py's flooder (garbage, absurd values, backward and forged stamps, a
    spoofing second address, fresh system ids) at 2000 datagrams a second against an
    in-process daemon: the objects it retains stop growing once its bounded queues and
    counters are full (counted by the garbage collector, not timed)."""
    port = free_udp_port()
    config = build_config({}, [{"connect": [f"udpin:127.0.0.1:{port}"]}])
    daemon = Daemon(config)

    async def session() -> tuple[list[int], dict[str, Any]]:
        task = asyncio.create_task(daemon.run(install_signal_handlers=False))
        await daemon.wait_started()
        flooder = await asyncio.create_subprocess_exec(
            PYTHON, str(ROOT / "bench/flood_memory.py"), "--send-only", str(port),
            "--duration-s", "14", "--rate", "2000", cwd=ROOT, stdout=asyncio.subprocess.PIPE)
        try:
            counts = [await _objects_after(4.0)]  # queues, histories and gates fill up
            counts.append(await _objects_after(4.0))
            counts.append(await _objects_after(4.0))
            await flooder.wait()
        finally:
            if flooder.returncode is None:
                flooder.kill()
                await flooder.wait()
            daemon.request_stop("test")
        return counts, await task

    counts, report = asyncio.run(session())
    growth = [b - a for a, b in itertools.pairwise(counts)]
    # 8,000 datagrams between counts; one retained object per thousand would be 8 a count.
    assert max(growth) < 2000, counts
    refusals = report["refusals"]
    assert refusals["peer"] > 1000 and refusals["parse"] > 1000 and refusals["clock"] > 1000
    assert refusals["system"] > 1000
    assert report["daemon"]["pipeline_errors"] == 0


def test_an_unsigned_network_link_is_warned_about_at_start_a_loopback_one_is_not() -> None:
    """`gcs run` on an unsigned udpin bound to every address warns once at start; the same
    on loopback does not; the stopped line carries the refusal counters."""
    logs = {}
    for host in ("0.0.0.0", "127.0.0.1"):
        daemon = subprocess.Popen(
            [PYTHON, "-m", "gcs", "run", "--connect", f"udpin:{host}:{free_udp_port()}"],
            cwd=ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE)
        assert daemon.stderr is not None
        lines = []
        for raw in daemon.stderr:
            lines.append(raw.decode(errors="replace"))
            if "event=started" in lines[-1]:
                break
        daemon.send_signal(signal.SIGTERM)
        _, rest = daemon.communicate(timeout=20)
        logs[host] = "".join(lines) + rest.decode(errors="replace")
    warned = [line for line in logs["0.0.0.0"].splitlines() if "event=unsigned_link" in line]
    assert len(warned) == 1 and "signing_key_file" in warned[0]
    assert "event=unsigned_link" not in logs["127.0.0.1"]
    assert "refused_peer=0" in logs["127.0.0.1"] and "refused_signing=0" in logs["127.0.0.1"]


@pytest.mark.integration
@pytest.mark.slow
@pytest.mark.skipif(not mosquitto_available(), reason="needs mosquitto (Debian package)")
def test_the_fault_bench_s_spoof_link_cut_and_broker_cut_probes_pass_against_a_live_sitl(
        ) -> None:
    """bench/faults.py, short: the spoof, link-cut and broker-cut probes (the pause and flood
    probes run above as tests of their own)."""
    done = subprocess.run([PYTHON, str(ROOT / "bench/faults.py"), "--probes",
                           "spoof,linkcut,brokercut", "--cut-s", "4", "--broker-cut-s", "4",
                           "--json"], cwd=ROOT, capture_output=True, text=True, timeout=500)
    figures = json.loads(done.stdout.strip().splitlines()[-1])
    assert figures["passed"] is True and done.returncode == 0, figures
    assert figures["spoof"]["refused_peer"] == 6
    assert figures["spoof"]["datagrams_to_spoofer"] == 0
    assert figures["linkcut"]["heard_again_after_s"] < 3.0
    # The broker killed for 4 s while the daemon commands: the setpoints go on, MQTT comes back.
    assert figures["brokercut"]["rate_ratio"] >= 0.95
    assert figures["brokercut"]["mqtt_back_after_s"] < 10.0
