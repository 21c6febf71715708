"""`gcs fly` for a scenario with a [[team]]: the SITL team, the allocation service, one report.

    python -m sitl team --scenario S --mavlink udpout:127.0.0.1:PORT --speedup X --report-dir D
    LinkManager(udpin:127.0.0.1:PORT, the team's system ids) -> AllocationService

Once every member is heard with a position, the service allocates the scenario's
[allocation] targets to the members from their present poses (the request an operator would
send over MQTT: `gcs.allocation_service`), uploads each route as its mission and flies it in
AUTO. The flight ends `end_after_s` of vehicle time after the last target was visited (or at
the scenario's duration): the SITL is then interrupted (SIGINT, exit 130, which is the normal
end here). report.json is the SITL team report (min_separation_m, flight_distance_m per
member over the whole flight, targets_visited, target_visits, arrival_gaps_s,
min_arrival_gap_s; sitl.team_report) plus the allocation: the plans flown (`allocations`),
`separation_ok` (min_separation_m >= separation_margin_m), `distance_m` per member (flown
from the upload to its last visit; None if it visited nothing), `planned_route_m` (the
first plan's Dubins lengths), `allocation_started_s` (vehicle time of the upload) and
`sitl_exit_status`.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import signal
import sys
from pathlib import Path
from typing import Any, TextIO

from flighttest.fly import REPORT_FILE, TLOG_FILE, free_udp_port
from flighttest.scenario import FlightScenario as Scenario
from gcs.allocation_fleet import LinkFleet
from gcs.allocation_request import AllocationRequest, VehiclePose, cost_weights
from gcs.allocation_service import AllocationService
from gcs.link import LinkConfig, LinkManager
from guidance.allocation_problem import Target
from sitl.report import TRUTH_LOG_FILE
from sitl.team_report import Track, path_length_m
from sitl.truth_log import read_truth_log
from wireformat.report_json import report_json

# The SITL exits with 130 when interrupted: here that is how a completed flight ends.
_INTERRUPTED = 130
TEAM_RATES_HZ = {"GLOBAL_POSITION_INT": 10.0, "ATTITUDE": 4.0, "VFR_HUD": 2.0}


def _request(scenario: Scenario, fleet: LinkFleet) -> AllocationRequest:
    alloc = scenario.allocation
    assert alloc is not None
    vehicles = []
    for member in scenario.team:
        now = fleet.position(member.system_id)
        if now is None:
            raise ValueError(f"member {member.name} (system {member.system_id}) has no "
                             f"position yet")
        vehicles.append(VehiclePose(member.system_id, now[0], now[1], now[2],
                                    scenario.aircraft.airspeed_mps, alloc.turn_radius_m))
    targets = tuple(Target(t.id, t.north_m, t.east_m) for t in alloc.targets)
    return AllocationRequest(tuple(vehicles), targets,
                             cost_weights(alloc.cost, alloc.beta_m3, alloc.gamma_m_s2),
                             alloc.time_limit_s)


async def _wait_positions(fleet: LinkFleet, ids: list[int], proc: Any,
                          timeout_s: float) -> None:
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    while not all(fleet.position(s) is not None for s in ids):
        if proc.returncode is not None:
            raise RuntimeError(f"the SITL team exited ({proc.returncode}) before every "
                               f"member was heard")
        if loop.time() > deadline:
            missing = [s for s in ids if fleet.position(s) is None]
            raise RuntimeError(f"no position from system(s) {missing} after {timeout_s:g} s")
        await asyncio.sleep(0.05)


def _vehicle_time_s(manager: LinkManager) -> float:
    times = [v.telemetry.time_boot_ms for v in manager.vehicles.values()]
    known = [t for t in times if t is not None]
    return max(known) / 1000.0 if known else 0.0


def merge_team_report(report_dir: Path, scenario: Scenario, service: AllocationService,
                      upload_time_s: float | None, sitl_status: int,
                      error: str | None) -> dict[str, Any]:
    """report.json of the SITL team plus the allocation figures (module docstring)."""
    path = report_dir / REPORT_FILE
    merged: dict[str, Any] = {}
    if path.exists():
        with contextlib.suppress(OSError, json.JSONDecodeError):
            merged = json.loads(path.read_text(encoding="utf-8"))
    alloc = scenario.allocation
    margin = alloc.separation_margin_m if alloc else None
    sep = merged.get("min_separation_m")
    merged["separation_ok"] = (sep is not None and margin is not None and sep >= margin)
    merged["allocations"] = service.history
    merged["allocation_error"] = error
    planned: dict[str, float] = {}
    if service.history:
        first = service.history[0]["result"]
        names = {m.system_id: m.name for m in scenario.team}
        planned = {names.get(a["system_id"], str(a["system_id"])): a["dubins_m"]
                   for a in first["assignment"]}
    merged["planned_route_m"] = planned
    visits = merged.get("target_visits", [])
    route: dict[str, float | None] = {}
    for member in scenario.team:
        truth = report_dir / member.name / TRUTH_LOG_FILE
        last = [v["time_s"] for v in visits if v["vehicle"] == member.name]
        if not truth.exists() or upload_time_s is None or not last:
            route[member.name] = None
            continue
        log = read_truth_log(truth)
        track = Track(member.name, log["time_s"], log["north_m"], log["east_m"],
                      log["down_m"])
        route[member.name] = path_length_m(track, upload_time_s, max(last))
    merged["distance_m"] = route
    merged["allocation_started_s"] = upload_time_s
    merged["sitl_exit_status"] = sitl_status
    path.write_text(report_json(merged), encoding="utf-8")
    return merged



def summary_lines(report: dict[str, Any]) -> list[str]:
    sep = report.get("min_separation_m")
    lines = [
        f"team flight: {report.get('scenario', '?')} ended by {report.get('ended_by', '?')} "
        f"(sitl exit {report.get('sitl_exit_status')})",
        f"targets visited: {report.get('targets_visited')}/{report.get('targets_total')}; "
        f"min separation {'-' if sep is None else f'{sep:.1f}'} m "
        f"(margin {report.get('separation_margin_m')} m, ok {report.get('separation_ok')})",
        "route flown: " + ", ".join(f"{k} {'-' if v is None else f'{v:.0f}'} m"
                                    for k, v in report.get("distance_m", {}).items()),
    ]
    gap = report.get("min_arrival_gap_s")
    lines.append(f"min arrival gap: {'-' if gap is None else f'{gap:.1f}'} s")
    if report.get("allocation_error"):
        lines.append(f"allocation error: {report['allocation_error']}")
    return lines


async def fly_team(scenario_path: Path, scenario: Scenario, speedup: float, report_dir: Path,
                   stdout: TextIO, stderr: TextIO) -> int:
    """Fly a team scenario (module docstring); exit status 0 when it flew, 2 bad input,
    1 when the allocation or the SITL failed."""
    if scenario.allocation is None:
        raise ValueError("a [[team]] flight needs an [allocation] table (the targets)")
    report_dir.mkdir(parents=True, exist_ok=True)
    (report_dir / REPORT_FILE).unlink(missing_ok=True)
    ids = [m.system_id for m in scenario.team]
    port = free_udp_port()
    config = LinkConfig(f"udpin:127.0.0.1:{port}", allowed_system_ids=frozenset(ids),
                        message_rates_hz=TEAM_RATES_HZ, tlog_path=report_dir / TLOG_FILE,
                        max_vehicles=max(16, len(ids)))
    error: str | None = None
    upload_time_s: float | None = None
    async with LinkManager(config) as manager:
        # The scenario's targets are NED metres from the simulation's origin: the harness,
        # which knows the truth, fixes the team's frame there.
        fleet = LinkFleet([manager], scenario.site.origin())
        service = AllocationService(fleet, visit_radius_m=scenario.allocation.visit_radius_m)
        watcher = asyncio.create_task(service.run([manager]))
        proc = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "sitl", "team", "--scenario", str(scenario_path),
            "--mavlink", f"udpout:127.0.0.1:{port}", "--speedup", repr(speedup), "--lockstep",
            "--report-dir", str(report_dir), stdin=asyncio.subprocess.DEVNULL,
            stderr=asyncio.subprocess.PIPE)
        assert proc.stderr is not None
        sitl_err = asyncio.create_task(proc.stderr.read())
        try:
            try:
                await _wait_positions(fleet, ids, proc, 30.0)
                upload_time_s = _vehicle_time_s(manager)
                await service.allocate(_request(scenario, fleet), reason="gcs fly")
                failed = {k: v for k, v in service.history[-1]["result"]["uploads"].items()
                          if v != "ok"}
                if failed:
                    error = f"mission upload failed: {failed}"
            except (RuntimeError, ValueError) as exc:
                error = str(exc)
            done_at: float | None = None
            end_after = scenario.allocation.end_after_s
            while proc.returncode is None:
                if error is not None:
                    break
                now = _vehicle_time_s(manager)
                if done_at is None and not service.unvisited:
                    done_at = now
                if done_at is not None and now >= done_at + end_after:
                    break
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(proc.wait(), 0.1)
            if proc.returncode is None:
                with contextlib.suppress(ProcessLookupError):
                    proc.send_signal(signal.SIGINT)
                try:
                    await asyncio.wait_for(proc.wait(), 60.0)
                except TimeoutError:
                    proc.kill()
                    await proc.wait()
        finally:
            if proc.returncode is None:
                proc.kill()
                await proc.wait()
            watcher.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await watcher
            service.close()
    status = proc.returncode if proc.returncode is not None else 1
    text = (await sitl_err).decode("utf-8", "replace")
    if text.strip():
        stderr.write(text if text.endswith("\n") else text + "\n")
    merged = merge_team_report(report_dir, scenario, service, upload_time_s, status, error)
    for line in summary_lines(merged):
        stdout.write(line + "\n")
    stdout.write(f"report: {report_dir / REPORT_FILE}\n")
    if error is not None:
        return 1
    if status in (0, _INTERRUPTED):
        return 0
    return 2 if status == 2 else status
