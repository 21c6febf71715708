"""`gcs fly`: a SITL process and the daemon, connected by MAVLink over UDP loopback, flying one
scenario; then one report folder with the SITL's report.json merged with the daemon's figures.

The daemon listens on ``udpin:127.0.0.1:PORT`` (a free port) and the SITL is started as
``python -m sitl run --scenario S --mavlink udpout:127.0.0.1:PORT --speedup X --report-dir D``;
the scenario's ``[gcs]`` table (gcs.config_schema.GcsConfig) chooses the behaviour. The folder
gets the SITL's files plus ``flight.tlog`` (the daemon's recording, for `gcs replay`) and
``gcs-config.json`` (the daemon configuration it ran with, which `gcs replay` reads).
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import json
import math
import signal
import socket
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from flighttest.avoidance_plots import write_truth_figures
from flighttest.prior_map import prior_map
from flighttest.scenario import FlightScenario as Scenario
from gcs.behaviours import PriorMapUser, ReportWriter, create_behaviour
from gcs.behaviours.step_response import step_summary_lines
from gcs.behaviours.vision_avoidance import ESTIMATE_COLUMNS, VisionAvoidance
from gcs.config import DaemonConfig, build_config, config_as_dict
from gcs.config_schema import GcsConfig
from gcs.daemon import Daemon
from gcs.flight_status import LiveStatus
from gcs.replay import CONFIG_FILE
from gcs.web.screenshot import report_screenshot
from gcs.web.snapshot import WebScene
from wireformat.report_json import report_json
from wireformat.video import SIDE_CAMERA

TLOG_FILE = "flight.tlog"
REPORT_FILE = "report.json"


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def fly_config(scenario: Scenario, port: int, report_dir: Path,
               web: Mapping[str, str] | None = None) -> DaemonConfig:
    """The daemon configuration of a `gcs fly` run (ValueError on a bad [gcs] table);
    `web`: the ``web`` and ``web_token`` settings of the live web view, if any."""
    gcs = scenario.gcs if scenario.gcs is not None else GcsConfig()
    table: dict[str, Any] = {"gcs": dataclasses.asdict(gcs)}
    vision = scenario_vision(scenario)
    if vision is not None:
        table["vision"] = vision
    return build_config(table,
                        [{"connect": [f"udpin:127.0.0.1:{port}"],
                          "tlog": str(report_dir / TLOG_FILE)}, dict(web or {})],
                        source="[gcs]")


def scenario_vision(scenario: Scenario) -> dict[str, Any] | None:
    """The [vision] table matching the scenario's camera when only the side camera is
    enabled (camera_id 2, its mount and optics); None keeps the default front camera."""
    cameras = scenario.camera
    if cameras is None or cameras.front.enabled or not cameras.side.enabled:
        return None
    side = cameras.side
    return {"camera_id": SIDE_CAMERA.camera_id, "width_px": side.width_px,
            "height_px": side.height_px, "hfov_deg": side.hfov_deg,
            "azimuth_deg": side.azimuth_deg, "depression_deg": side.depression_deg}


def merge_reports(report_dir: Path, daemon_report: dict[str, Any],
                  sitl_status: int) -> dict[str, Any]:
    """report.json of the SITL with the daemon's figures added (top level and under "gcs")."""
    path = report_dir / REPORT_FILE
    merged: dict[str, Any] = {}
    if path.exists():
        try:
            merged = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError):
            merged = {}
    for key in ("setpoint_rate_hz", "loop_latency_ms_p99", "mode_switches", "frames_received",
                "frames_dropped", "setpoints_sent"):
        merged[key] = daemon_report[key]
    # A behaviour's headline figures (its report's "report_fields") join the top level.
    fields = daemon_report.get("behaviour_report", {}).get("report_fields", {})
    if isinstance(fields, dict):
        merged.update(fields)
    merged["sitl_exit_status"] = sitl_status
    merged["gcs"] = daemon_report
    path.write_text(report_json(merged), encoding="utf-8")
    return merged



def summary_lines(report: dict[str, Any]) -> list[str]:
    """The end-of-run summary for a human."""
    rate = report.get("setpoint_rate_hz")
    p99 = report.get("loop_latency_ms_p99")
    lines = [
        f"flight: {report.get('scenario', '?')} ended by {report.get('ended_by', '?')} "
        f"(sitl exit {report.get('sitl_exit_status')})",
        f"setpoints: {report['setpoints_sent']} at "
        f"{'-' if rate is None else f'{rate:.1f}'} Hz; loop latency p99 "
        f"{'-' if p99 is None else f'{p99:.2f}'} ms",
        f"frames: {report['frames_received']} received, {report['frames_dropped']} dropped",
        "mode switches: " + (", ".join(f"{e['kind']} {e['mode']} @ {e['time_s']:.1f} s"
                                       for e in report["mode_switches"]) or "none"),
    ]
    lines.extend(step_summary_lines(report.get("gcs", {}).get("behaviour_report", {})))
    return lines


async def fly(scenario_path: Path, scenario: Scenario, speedup: float, report_dir: Path,
              stdout: TextIO, stderr: TextIO, web: Mapping[str, str] | None = None) -> int:
    """Run the flight of one aircraft (a team flies with `flighttest.team_flight.fly_team`);
    the exit status (0 flown, 2 bad input, else the SITL's failure). `web` (``web``,
    ``web_token``): serve the live web view and save a screenshot of it."""
    port = free_udp_port()
    config = fly_config(scenario, port, report_dir, web)
    behaviour = create_behaviour(config.gcs)  # a bad [gcs] table fails here, first
    if isinstance(behaviour, PriorMapUser):
        behaviour.use_prior_map(prior_map(scenario))  # the scenario's map, relative to home
    report_dir.mkdir(parents=True, exist_ok=True)
    # A report left by an earlier run must not pass for this one's.
    (report_dir / REPORT_FILE).unlink(missing_ok=True)
    (report_dir / CONFIG_FILE).write_text(json.dumps(config_as_dict(config), indent=2) + "\n",
                                          encoding="utf-8")
    site = scenario.site.origin()
    scene = WebScene.from_scenario(scenario, math.degrees(site.lat_rad),
                                   math.degrees(site.lon_rad))
    daemon = Daemon(config, behaviour=behaviour, web_scene=scene)
    daemon_task = asyncio.create_task(daemon.run(install_signal_handlers=True))
    await daemon.wait_started()
    shot: asyncio.Task[tuple[Path | None, str]] | None = None
    if daemon.web is not None:
        stdout.write(f"web view: {daemon.web.url}\n")
        stdout.flush()
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "sitl", "run", "--scenario", str(scenario_path), "--mavlink",
        f"udpout:127.0.0.1:{port}", "--speedup", repr(speedup), "--lockstep", "--report-dir",
        str(report_dir), stdin=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.PIPE)
    progress = LiveStatus(stderr, scenario.duration_s, scene)
    if daemon.web is not None:
        # The browser starts with the flight; the picture is taken at 60 % of the duration,
        # or when the flight ends earlier.
        shot = asyncio.create_task(report_screenshot(
            daemon.web.url, report_dir, lambda: proc.returncode is not None
            or (daemon.pipeline.vehicle_time_s or 0.0) >= 0.6 * scenario.duration_s))
    assert proc.stderr is not None
    sitl_err = asyncio.create_task(proc.stderr.read())
    try:
        while proc.returncode is None:
            if daemon_task.done():
                with contextlib.suppress(ProcessLookupError):
                    proc.send_signal(signal.SIGINT)
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(proc.wait(), 0.25)
            progress.update(daemon)
        if shot is not None:
            saved, why = await shot
            stdout.write(f"web view screenshot: {saved}\n" if saved is not None
                         else f"web view screenshot not saved: {why}\n")
    finally:
        if shot is not None and not shot.done():
            shot.cancel()
        if proc.returncode is None:
            proc.kill()
            await proc.wait()
        progress.finish()
    sitl_status = proc.returncode if proc.returncode is not None else 1
    text = (await sitl_err).decode("utf-8", "replace")
    if text.strip():
        stderr.write(text if text.endswith("\n") else text + "\n")
    # The vehicle is gone: nothing to hand control back to.
    daemon.handback_timeout_s = 0.0
    daemon.request_stop("sitl_exit")
    daemon_report = await daemon_task
    merged = merge_reports(report_dir, daemon_report, sitl_status)
    if isinstance(daemon.behaviour, ReportWriter):
        daemon.behaviour.write_report_files(report_dir)
    if isinstance(daemon.behaviour, VisionAvoidance):
        # Estimate errors against the SITL truth log and the world, and the flight's plots.
        write_truth_figures(report_dir, scenario, np.asarray(
            daemon.behaviour.estimate_log, dtype=float).reshape(-1, ESTIMATE_COLUMNS))
    for line in summary_lines(merged):
        stdout.write(line + "\n")
    stdout.write(f"report: {report_dir / REPORT_FILE}\n")
    if sitl_status == 0:
        return 0
    return 2 if sitl_status == 2 else sitl_status
