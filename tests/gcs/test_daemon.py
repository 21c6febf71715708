"""The daemon against real processes: a SITL and a camera process, over UDP loopback."""

from __future__ import annotations

import asyncio
import json
import subprocess
from pathlib import Path
from typing import Any

import pytest

from flighttest.fly import free_udp_port
from gcs.config import build_config
from gcs.daemon import Daemon
from tests.gcs.conftest import PYTHON, ROOT, sitl_process, write_scenario


async def _until(predicate: object, timeout_s: float) -> bool:
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    while loop.time() < deadline:
        if predicate():  # type: ignore[operator]
            return True
        await asyncio.sleep(0.05)
    return False


def test_daemon_flies_the_sitl_with_video_and_hands_back_on_stop(tmp_path: Path) -> None:
    """Telemetry, video (with forged and broken frames), GUIDED, setpoints the SITL follows,
    and AUTO again when the daemon is stopped while in command."""
    scenario = write_scenario(tmp_path / "s.toml", duration=14.0)
    gcs_port, proxy_port = free_udp_port(), free_udp_port()
    config = build_config(
        {"gcs": {"behaviour": "step_response", "start_s": 2.0,
                 "steps": [{"roll_deg": 20.0, "hold_s": 3.0}, {"roll_deg": -10.0,
                                                               "hold_s": 60.0}]},
         "vision": {"width_px": 160, "height_px": 120}},
        [{"connect": [f"udpin:127.0.0.1:{gcs_port}"], "tlog": str(tmp_path / "d.tlog")}])
    daemon = Daemon(config)

    async def session() -> dict[str, Any]:
        task = asyncio.create_task(daemon.run(install_signal_handlers=False))
        await daemon.wait_started()
        proxy = subprocess.Popen([PYTHON, str(ROOT / "tests/gcs/camera_proxy.py"),
                                  str(proxy_port), str(gcs_port), "--forge"], cwd=ROOT,
                                 stdout=subprocess.PIPE, stdin=subprocess.DEVNULL)
        assert proxy.stdout is not None and proxy.stdout.readline().strip() == b"ready"
        sitl = sitl_process(scenario, proxy_port, tmp_path / "r", lockstep=True)
        try:
            assert await _until(lambda: (daemon.pipeline.vehicle_time_s or 0.0) >= 9.0, 30.0)
            assert daemon.pipeline.modes.in_command
            daemon.request_stop("test")
            report = await task
        finally:
            sitl.wait(timeout=30)
            proxy.terminate()
            proxy.wait(timeout=10)
        return report

    report = asyncio.run(session())
    pipeline = report["pipeline"]
    assert isinstance(pipeline, dict)
    assert pipeline["frames_processed"] > 5  # video arrived and was segmented
    assert pipeline["measurements_fused"] > 0
    receiver = report["video_receiver"]
    assert isinstance(receiver, dict)
    assert receiver["chunks_wrong_sequence"] > 0 and receiver["chunks_orphan"] > 0
    # In lockstep the daemon answers every step's ATTITUDE before the next (7 s in command).
    assert report["setpoints_sent"] > 60
    assert report["setpoint_rate_hz"] is not None and report["setpoint_rate_hz"] >= 10.0
    daemon_counters = report["daemon"]
    assert isinstance(daemon_counters, dict) and daemon_counters["handed_back"] is True
    steps = report["behaviour_report"]["steps"]
    roll_step = next(m for m in steps if m["index"] == 0 and m["axis"] == "roll")
    assert abs(roll_step["steady_state_error_rad"]) < 0.02  # the SITL followed the setpoint
    sitl_report = json.loads((tmp_path / "r/report.json").read_text())
    changes = [(c["from"], c["to"]) for c in sitl_report["mode_changes"]]
    assert changes == [("AUTO", "GUIDED"), ("GUIDED", "AUTO")]
    assert sitl_report["final_mode"] == "AUTO"
    assert sitl_report["mavlink_rejected_attitude_target"] == 0


def test_stop_ends_the_daemon_though_a_task_loses_its_first_cancel(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """A cancel that `asyncio.wait_for` loses (CPython gh-86296: the awaited future completes
    as the cancel arrives) leaves the task running, and a task group that cancelled it once
    waits for it for ever. That is what the fresh-clone run of 0de95fd looked like: 300 s
    idle after "stopping", the links still running, in
    test_any_vehicle_daemon_lists_both_over_mqtt_and_allocates_a_route_to_each (not
    reproduced in 6 runs alone). Here the watchdog swallows its first cancel, as a lost one
    would leave it."""
    config = build_config({}, [{"connect": [f"udpin:127.0.0.1:{free_udp_port()}"]}])
    daemon = Daemon(config)
    cancels = []

    async def watchdog() -> None:
        while True:
            try:
                await asyncio.sleep(0.1)
            except asyncio.CancelledError:
                cancels.append(True)
                if len(cancels) > 1:
                    raise

    monkeypatch.setattr(daemon, "_watchdog", watchdog)

    async def session() -> None:
        task = asyncio.create_task(daemon.run(install_signal_handlers=False))
        await daemon.wait_started()
        daemon.request_stop("test")
        await asyncio.wait_for(task, 10.0)

    asyncio.run(session())
    assert len(cancels) == 2
