"""`sitl run --scenario FILE.toml [--mavlink URL ...] [--speedup X] [--report-dir DIR]
[--sysid N] [--signing-key-file FILE]`: fly a scenario, write the truth log and the report.

`run` builds the `Simulation`, then the *attachments* -- components started before and
stopped after the run loop, which hook into the simulation (step hooks, commands) while it
flies. Each factory in `ATTACHMENT_FACTORIES` receives the simulation and the parsed
`RunOptions` and returns the attachments it wants (none when its options are absent); the
MAVLink vehicle layer serves `options.mavlink` as `options.sysid`, and the sensor streams
(`sitl.sensor_streams`: cameras, laser, collisions) send through it.

`sitl team --scenario FILE.toml [--mavlink URL ...] [--speedup X] [--report-dir DIR]` flies
every [[team]] member of a scenario in one process, each with its own system id
(`sitl.team`, docs/task-allocation.md).

Exit status: 0 when the run completed its duration (or an attachment ended it, e.g. a
collision: report ended_by = "collision"), 2 on bad input (message on stderr, no
traceback), 1 when the simulation itself failed, 130 / 143 when SIGINT / SIGTERM ended the
run early. The report is written in every case but bad input.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import Protocol, TextIO

from sitl.clock import WallPacer
from sitl.mavlink_transport import DEFAULT_ENDPOINT, parse_endpoint_url
from sitl.report import TRUTH_LOG_FILE, write_report
from sitl.scenario import Scenario, ScenarioError, load_scenario
from sitl.sensor_streams import vehicle_attachments
from sitl.simulation import Simulation
from wireformat.signing import load_key_file

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_SIGNAL = {signal.SIGINT: 130, signal.SIGTERM: 143}


@dataclass(frozen=True)
class RunOptions:
    """The parsed options of `sitl run`."""

    scenario: Path
    mavlink: tuple[str, ...] = ()
    speedup: float = 1.0
    report_dir: Path | None = None
    sysid: int = 1
    signing_key_file: Path | None = None
    lockstep: bool = False


class Attachment(Protocol):
    """Something that lives around the run loop (a MAVLink endpoint, a video sender)."""

    def start(self, sim: Simulation) -> None: ...

    def stop(self, sim: Simulation) -> None: ...


AttachmentFactory = Callable[[Simulation, RunOptions], Sequence[Attachment]]

# `vehicle_attachments` builds the MAVLink layer (`sitl.mavlink_vehicle.MavlinkServer`, with
# the scenario's telemetry delay) and then the sensor streams that send through it.
ATTACHMENT_FACTORIES: list[AttachmentFactory] = [vehicle_attachments]


def build_attachments(sim: Simulation, options: RunOptions) -> list[Attachment]:
    """Every registered factory's attachments for this run, in registration order."""
    attachments: list[Attachment] = []
    for factory in ATTACHMENT_FACTORIES:
        attachments.extend(factory(sim, options))
    return attachments


class _BadInput(Exception):
    """An input problem to report on stderr with exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise _BadInput(f"{self.prog}: {message}")


def _speedup(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value) or value < 0.0:
        raise argparse.ArgumentTypeError(f"must be >= 0 (0 = as fast as possible), got {text}")
    return value


def _sysid(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if not 1 <= value <= 255:
        raise argparse.ArgumentTypeError(f"MAVLink system ids are 1..255, got {value}")
    return value


def _mavlink_url(text: str) -> str:
    try:
        parse_endpoint_url(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def _signing_key_file(text: str) -> Path:
    try:
        load_key_file(text)
    except (OSError, ValueError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise argparse.ArgumentTypeError(f"{text}: {reason}") from None
    return Path(text)


def make_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="sitl", description="Pure-Python SITL fixed-wing aircraft.")
    sub = parser.add_subparsers(dest="command")
    run = sub.add_parser("run", help="fly a scenario and write its report")
    run.add_argument("--scenario", required=True, type=Path, help="scenario TOML file")
    run.add_argument("--mavlink", action="append", default=[], metavar="URL", nargs="?",
                     const=DEFAULT_ENDPOINT, type=_mavlink_url,
                     help="MAVLink endpoint to serve (repeatable): tcpin:HOST:PORT, "
                          "udpout:HOST:PORT, udpin:HOST:PORT or serial:DEVICE:BAUD, optionally "
                          "?delay=S&jitter=S&loss=P&seed=N&bandwidth_bps=B&queue=BYTES; "
                          f"bare --mavlink = {DEFAULT_ENDPOINT}")
    run.add_argument("--speedup", type=_speedup, default=1.0,
                     help="simulation speed over wall time; 0 = as fast as possible")
    run.add_argument("--report-dir", type=Path, default=None,
                     help="report folder (default reports/<scenario name>)")
    run.add_argument("--sysid", type=_sysid, default=1, help="MAVLink system id (1..255)")
    run.add_argument("--signing-key-file", type=_signing_key_file, default=None, metavar="FILE",
                     help="MAVLink 2 signing key (64 hex characters or 32 bytes): sign "
                          "everything, ignore unsigned messages but RADIO_STATUS "
                          "(docs/signing.md)")
    run.add_argument("--lockstep", action="store_true",
                     help="end every step with a TIMESYNC request and wait for the ground "
                          "station's answer, so a loaded machine cannot change the flight "
                          "(sitl.lockstep; gcs fly uses it)")
    team = sub.add_parser("team", help="fly every [[team]] member of a scenario (sitl.team)")
    team.add_argument("--scenario", required=True, type=Path, help="scenario TOML file")
    team.add_argument("--mavlink", action="append", default=[], metavar="URL",
                      type=_mavlink_url,
                      help="MAVLink endpoint of every member (repeatable): udpout as is, "
                           "tcpin / udpin on PORT + member index")
    team.add_argument("--speedup", type=_speedup, default=1.0,
                      help="simulation speed over wall time; 0 = as fast as possible")
    team.add_argument("--report-dir", type=Path, default=None,
                      help="report folder (default reports/<scenario name>)")
    team.add_argument("--signing-key-file", type=_signing_key_file, default=None,
                      metavar="FILE", help="MAVLink 2 signing key shared by the members")
    team.add_argument("--lockstep", action="store_true",
                      help="every member holds at the end of each step for the ground "
                           "station's TIMESYNC answer (sitl.lockstep)")
    return parser


def parse_run_options(argv: Sequence[str]) -> RunOptions:
    """RunOptions from the command line; _BadInput on a usage error."""
    parser = make_parser()
    args = parser.parse_args(list(argv))
    if args.command != "run":
        raise _BadInput(parser.format_usage().strip()
                        + "\nsitl: error: expected a command: run, team")
    return RunOptions(scenario=args.scenario, mavlink=tuple(args.mavlink), speedup=args.speedup,
                      report_dir=args.report_dir, sysid=args.sysid,
                      signing_key_file=args.signing_key_file, lockstep=args.lockstep)


class _Progress:
    """A one-line progress bar on a terminal; silent otherwise."""

    def __init__(self, stream: TextIO, total_s: float) -> None:
        self.stream = stream
        self.enabled = stream.isatty()
        self.total_s = total_s
        self._last_wall = 0.0

    def update(self, sim_s: float, wall_s: float, force: bool = False) -> None:
        if not self.enabled or (not force and wall_s - self._last_wall < 0.25):
            return
        self._last_wall = wall_s
        width = 30
        filled = int(width * min(sim_s / self.total_s, 1.0))
        rate = sim_s / wall_s if wall_s > 0 else 0.0
        self.stream.write(f"\r[{'#' * filled}{'.' * (width - filled)}] "
                          f"{sim_s:7.1f}/{self.total_s:.1f} s  x{rate:5.1f}")
        self.stream.flush()

    def finish(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


def fly(sim: Simulation, scenario: Scenario, options: RunOptions, stop_signal: list[int],
        progress: _Progress) -> tuple[str, float]:
    """The run loop: step, pace, until the duration or a stop signal. Returns (ended_by,
    wall seconds)."""
    pacer = WallPacer(options.speedup)
    pacer.pace(sim.time_s)
    end_steps = round(scenario.duration_s / sim.control_period_s)
    while sim.clock.steps < end_steps:
        if stop_signal or sim.stop_reason is not None:
            break
        sim.step()
        pacer.pace(sim.time_s)
        progress.update(sim.time_s, pacer.wall_elapsed_s())
    progress.update(sim.time_s, pacer.wall_elapsed_s(), force=True)
    progress.finish()
    if stop_signal:
        return ("sigint" if stop_signal[0] == signal.SIGINT else "sigterm"), pacer.wall_elapsed_s()
    if sim.stop_reason is not None:
        return sim.stop_reason, pacer.wall_elapsed_s()
    return "duration", pacer.wall_elapsed_s()


def run(options: RunOptions, stderr: TextIO) -> int:
    """`sitl run`: returns the exit status."""
    try:
        scenario = load_scenario(options.scenario)
    except ScenarioError as exc:
        raise _BadInput(str(exc)) from None
    report_dir = options.report_dir or Path("reports") / scenario.name
    try:
        report_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise _BadInput(f"--report-dir {report_dir}: {exc.strerror}") from None
    try:
        sim = Simulation.from_scenario(scenario, report_dir / TRUTH_LOG_FILE)
    except ValueError as exc:
        raise _BadInput(f"{options.scenario}: {exc}") from None

    stop_signal: list[int] = []

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop_signal.append(signum)
        # Also through the simulation, so a step holding in lockstep ends now (sitl.lockstep).
        sim.request_stop("sigint" if signum == signal.SIGINT else "sigterm")

    previous = {s: signal.signal(s, on_signal) for s in EXIT_SIGNAL}
    attachments: list[Attachment] = []
    status = EXIT_OK
    ended_by = "error"
    wall_start = time.monotonic()
    wall_s = 0.0
    try:
        attachments = build_attachments(sim, options)
        for attachment in attachments:
            attachment.start(sim)
        ended_by, wall_s = fly(sim, scenario, options, stop_signal,
                               _Progress(stderr, scenario.duration_s))
        if stop_signal:
            status = EXIT_SIGNAL.get(signal.Signals(stop_signal[0]), EXIT_FAILED)
    except Exception as exc:  # the report still gets written; the message says what failed
        stderr.write(f"sitl: simulation failed at t = {sim.time_s:.2f} s: "
                     f"{type(exc).__name__}: {exc}\n")
        status = EXIT_FAILED
        wall_s = time.monotonic() - wall_start
    finally:
        for attachment in reversed(attachments):
            try:
                attachment.stop(sim)
            except Exception as exc:
                stderr.write(f"sitl: stopping {type(attachment).__name__} failed: {exc}\n")
        sim.close()
        for s, handler in previous.items():
            signal.signal(s, handler)
    write_report(report_dir, sim, scenario, wall_s, ended_by, options.speedup)
    return status


def run_team_command(argv: Sequence[str], stderr: TextIO) -> int:
    """`sitl team`: every [[team]] member in one process (sitl.team); the exit status."""
    from sitl.team import run_team, with_member

    args = make_parser().parse_args(list(argv))
    try:
        scenario = load_scenario(args.scenario)
    except ScenarioError as exc:
        raise _BadInput(str(exc)) from None
    if not scenario.team:
        raise _BadInput(f"{args.scenario}: no [[team]] table: `sitl team` needs one "
                        f"(use `sitl run` for one aircraft)")
    report_dir = args.report_dir or Path("reports") / scenario.name
    try:
        report_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise _BadInput(f"--report-dir {report_dir}: {exc.strerror}") from None
    base = RunOptions(scenario=args.scenario, speedup=args.speedup, report_dir=report_dir,
                      signing_key_file=args.signing_key_file, lockstep=args.lockstep)
    try:
        return run_team(args.scenario, scenario, tuple(args.mavlink), args.speedup, report_dir,
                        stderr, lambda k, member, urls: with_member(base, member, urls),
                        build_attachments)
    except ValueError as exc:
        raise _BadInput(f"{args.scenario}: {exc}") from None


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `sitl` command and `python -m sitl`."""
    args = sys.argv[1:] if argv is None else argv
    try:
        if list(args[:1]) == ["team"]:
            return run_team_command(args, sys.stderr)
        return run(parse_run_options(args), sys.stderr)
    except _BadInput as exc:
        sys.stderr.write(f"{exc}\n")
        return EXIT_BAD_INPUT
