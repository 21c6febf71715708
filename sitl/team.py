"""`sitl team --scenario FILE.toml [--mavlink URL ...] [--speedup X] [--report-dir DIR]`:
fly every [[team]] member of a scenario in one process, each its own MAVLink vehicle.

Each member is a whole `Simulation` (`sitl.scenario.team_member_scenario`: its start pose,
the mission shifted to it) with the attachments `sitl run` would give it, serving
``--mavlink`` as its own system id. The run loop steps all members in lock step on one
simulation clock and paces on it, so their truth logs share time stamps and the team report
can compare positions sample by sample (sitl.team_report).

Ports: a ``udpout:HOST:PORT`` URL is used as is by every member (one ground station listening
there tells them apart by system id and source port); ``tcpin`` / ``udpin`` URLs listen on
PORT + k for member k (in [[team]] order), so each member has its own port.

Report folder: one subfolder per member (its truth.csv, report.json, ground_track.png, as
`sitl run` writes them), team_track.png (every ground track and the targets), and
report.json of the team: members, ended_by, and the `sitl.team_report.team_figures`
(min_separation_m, flight_distance_m per member, targets_visited and arrival gaps over the
[allocation] targets, when the scenario has them). A member whose
simulation asks to stop (a collision) stops stepping; the others fly on. Exit status as
`sitl run`: 0 completed, 2 bad input, 1 failed, 130 / 143 on SIGINT / SIGTERM.
"""

from __future__ import annotations

import signal
import time
from dataclasses import dataclass, replace
from pathlib import Path
from types import FrameType
from typing import Any, TextIO

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from sitl.clock import WallPacer
from sitl.mavlink_transport import parse_endpoint_url
from sitl.report import REPORT_FILE, TRUTH_LOG_FILE, write_report
from sitl.scenario import Scenario, TeamMemberConfig, team_member_scenario
from sitl.simulation import Simulation
from sitl.team_report import Track, team_figures
from sitl.truth_log import read_truth_log
from wireformat.report_json import report_json

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_SIGNAL = {signal.SIGINT: 130, signal.SIGTERM: 143}
_SIGNAL_NAMES = {signal.SIGINT: "sigint", signal.SIGTERM: "sigterm"}
TEAM_TRACK_FILE = "team_track.png"


def member_url(url: str, index: int) -> str:
    """The URL member `index` serves: tcpin / udpin ports shifted by `index`, udpout as is."""
    parsed = parse_endpoint_url(url)
    if parsed.kind == "udpout" or index == 0:
        return url
    _, sep, query = url.strip().partition("?")
    port = parsed.port + index
    if parsed.port == 0:
        port = 0  # an ephemeral port stays ephemeral
    if port > 65535:
        raise ValueError(f"MAVLink URL {url!r}: member {index} would need port {port}")
    return f"{parsed.kind}:{parsed.host}:{port}{sep}{query}"


@dataclass
class _Member:
    config: TeamMemberConfig
    scenario: Scenario
    sim: Simulation
    report_dir: Path
    attachments: list[Any]
    ended_by: str = "duration"


def plot_team_tracks(tracks: list[Track], targets: dict[str, tuple[float, float]],
                     title: str, path: Path) -> None:
    """Every member's ground track (east right, north up), its start, and the targets."""
    fig, ax = plt.subplots(figsize=(7, 7))
    for track in tracks:
        (line,) = ax.plot(track.east_m, track.north_m, lw=1.2, label=track.name)
        if track.time_s.size:
            ax.plot(track.east_m[0], track.north_m[0], "o", color=line.get_color())
    for target_id, (north, east) in targets.items():
        ax.plot(east, north, "kx")
        ax.annotate(target_id, (east, north), textcoords="offset points", xytext=(4, 4))
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(title)
    ax.legend(loc="best")
    ax.grid(True, alpha=0.3)
    fig.savefig(path, dpi=100, bbox_inches="tight")
    plt.close(fig)


def team_report(report_dir: Path, scenario: Scenario, members: list[dict[str, Any]],
                ended_by: str, wall_s: float, speedup: float) -> dict[str, Any]:
    """report.json of the team run, figures computed from the members' truth logs."""
    tracks = []
    for m in members:
        path = report_dir / m["name"] / TRUTH_LOG_FILE
        if path.exists():
            log = read_truth_log(path)
            tracks.append(Track(m["name"], log["time_s"], log["north_m"], log["east_m"],
                                log["down_m"]))
    alloc = scenario.allocation
    targets = {t.id: (t.north_m, t.east_m) for t in alloc.targets} if alloc else {}
    radius = alloc.visit_radius_m if alloc else 1.0
    if tracks:
        plot_team_tracks(tracks, targets, f"{scenario.name}: {len(tracks)} aircraft",
                         report_dir / TEAM_TRACK_FILE)
    return {
        "scenario": scenario.name,
        "model": scenario.aircraft.model,
        "team": members,
        "ended_by": ended_by,
        "wall_time_s": wall_s,
        "speedup": speedup,
        "separation_margin_m": alloc.separation_margin_m if alloc else None,
        **team_figures(tracks, targets, radius),
    }


def run_team(scenario_path: Path, scenario: Scenario, urls: tuple[str, ...], speedup: float,
             report_dir: Path, stderr: TextIO, options_factory: Any,
             build_attachments: Any) -> int:
    """Fly the team; `options_factory(member_index, member, urls)` gives the `RunOptions` of a
    member and `build_attachments(sim, options)` its attachments (sitl.cli owns both types).
    ValueError for a scenario without [[team]]."""
    if not scenario.team:
        raise ValueError("the scenario has no [[team]]: use `sitl run` for one aircraft")
    member_urls = [tuple(member_url(u, k) for u in urls) for k in range(len(scenario.team))]
    members: list[_Member] = []
    stop_signal: list[int] = []

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop_signal.append(signum)
        for m in members:  # a member holding in lockstep ends its step now (sitl.lockstep)
            m.sim.request_stop(_SIGNAL_NAMES[signal.Signals(signum)])

    previous = {s: signal.signal(s, on_signal) for s in EXIT_SIGNAL}
    status = EXIT_OK
    wall_start = time.monotonic()
    ended_by = "duration"
    try:
        for k, cfg in enumerate(scenario.team):
            member_scenario = team_member_scenario(scenario, cfg)
            folder = report_dir / cfg.name
            folder.mkdir(parents=True, exist_ok=True)
            sim = Simulation.from_scenario(member_scenario, folder / TRUTH_LOG_FILE)
            members.append(_Member(cfg, member_scenario, sim, folder, []))
            options = options_factory(k, cfg, member_urls[k])
            members[-1].attachments = build_attachments(sim, options)
            for attachment in members[-1].attachments:
                attachment.start(sim)
        pacer = WallPacer(speedup)
        pacer.pace(members[0].sim.time_s)
        end_steps = round(scenario.duration_s / members[0].sim.control_period_s)
        while not stop_signal:
            flying = [m for m in members
                      if m.sim.stop_reason is None and m.sim.clock.steps < end_steps]
            if not flying:
                break
            for m in flying:
                m.sim.step()
                if m.sim.stop_reason is not None:
                    m.ended_by = m.sim.stop_reason
            pacer.pace(max(m.sim.time_s for m in flying))
        if stop_signal:
            ended_by = _SIGNAL_NAMES[signal.Signals(stop_signal[0])]
            status = EXIT_SIGNAL.get(signal.Signals(stop_signal[0]), EXIT_FAILED)
            for m in members:
                if m.sim.stop_reason in (None, ended_by):
                    m.ended_by = ended_by
        elif all(m.sim.stop_reason is not None for m in members):
            ended_by = "all_stopped"
        elif any(m.sim.stop_reason is not None for m in members):
            ended_by = "duration_some_stopped"
    except Exception as exc:  # the reports still get written; the message says what failed
        t = members[0].sim.time_s if members else 0.0
        stderr.write(f"sitl team: simulation failed at t = {t:.2f} s: "
                     f"{type(exc).__name__}: {exc}\n")
        status = EXIT_FAILED
        ended_by = "error"
    finally:
        for m in members:
            for attachment in reversed(m.attachments):
                try:
                    attachment.stop(m.sim)
                except Exception as exc:
                    stderr.write(f"sitl team: stopping {type(attachment).__name__} of "
                                 f"{m.config.name} failed: {exc}\n")
            m.sim.close()
        for s, handler in previous.items():
            signal.signal(s, handler)
    wall_s = time.monotonic() - wall_start
    summaries = []
    for m, urls_k in zip(members, member_urls, strict=False):
        member_end = "error" if status == EXIT_FAILED else m.ended_by
        write_report(m.report_dir, m.sim, m.scenario, wall_s, member_end, speedup)
        summaries.append({"name": m.config.name, "system_id": m.config.system_id,
                          "mavlink": list(urls_k), "ended_by": member_end,
                          "duration_s": m.sim.time_s,
                          "report": f"{m.config.name}/{REPORT_FILE}"})
    report = team_report(report_dir, scenario, summaries, ended_by, wall_s, speedup)
    (report_dir / REPORT_FILE).write_text(report_json(report), encoding="utf-8")
    return status



def with_member(options: Any, member: TeamMemberConfig, urls: tuple[str, ...]) -> Any:
    """`options` (a sitl.cli.RunOptions) for one member: its system id and URLs."""
    return replace(options, mavlink=urls, sysid=member.system_id)
