"""The `gcs` command: ``gcs run``, ``gcs fly``, ``gcs replay`` (and whatever registers later).

* ``gcs run --connect URL [--config gcs.toml] [--tlog FILE] [--steps ...] [--KEY VALUE ...]``
  runs the daemon until SIGINT / SIGTERM (every config key is also a flag and a GCS_*
  variable, gcs.config);
* ``gcs fly --scenario S.toml [--speedup X] [--report-dir DIR]`` flies a scenario against a
  SITL process (flighttest.fly);
* ``gcs replay FILE.tlog [--config C | --scenario S]`` re-runs a recording and checks that it
  reproduces the logged setpoints (gcs.replay); without either option it reads the
  gcs-config.json that `gcs fly` or `gcs run --tlog` wrote beside the tlog.

Subcommands live in `SUBCOMMANDS`; another package adds one with `register_subcommand` (the
guidance engineers' ``gcs sweep``). Exit status: 0 done, 2 bad input (message on stderr, no
traceback), 1 a replay that does not reproduce the log or a failed run.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import os
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2

from gcs.exit_status import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK, BadInput

__all__ = ["EXIT_BAD_INPUT", "EXIT_FAILED", "EXIT_OK", "SUBCOMMANDS", "BadInput", "main",
           "make_parser", "register_subcommand"]


@dataclass(frozen=True)
class Subcommand:
    help: str
    configure: Callable[[argparse.ArgumentParser], object]
    handler: Callable[[argparse.Namespace, Mapping[str, str]], int]


SUBCOMMANDS: dict[str, Subcommand] = {}


def register_subcommand(name: str, help: str,
                        configure: Callable[[argparse.ArgumentParser], object],
                        handler: Callable[[argparse.Namespace, Mapping[str, str]], int]) -> None:
    """Add ``gcs NAME``; `handler(args, environ)` returns the exit status (raise BadInput for
    exit 2)."""
    if name in SUBCOMMANDS:
        raise ValueError(f"gcs subcommand {name!r} is already registered")
    SUBCOMMANDS[name] = Subcommand(help, configure, handler)


DASH_VALUE_FLAGS = frozenset({"--steps"})
"""Flags whose value may start with '-' (``--steps "-25,0,30;..."``): argparse would take such
a value for an option, so the parser joins it to its flag (``--steps=-25,0,30;...``)."""


def _join_dash_values(args: Sequence[str]) -> list[str]:
    out: list[str] = []
    i = 0
    while i < len(args):
        if args[i] in DASH_VALUE_FLAGS and i + 1 < len(args) and args[i + 1].startswith("-") \
                and not args[i + 1].startswith("--"):
            out.append(f"{args[i]}={args[i + 1]}")
            i += 2
            continue
        out.append(args[i])
        i += 1
    return out


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise BadInput(f"{self.prog}: {message}")

    def parse_known_args(self, args: Sequence[str] | None = None,  # type: ignore[override]
                         namespace: argparse.Namespace | None = None
                         ) -> tuple[argparse.Namespace, list[str]]:
        if args is not None:
            args = _join_dash_values(args)
        return super().parse_known_args(args, namespace)


def _speedup(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value) or value <= 0.0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


# -- gcs run ---------------------------------------------------------------------------------


def _configure_run(parser: argparse.ArgumentParser) -> None:
    from gcs.config import add_config_flags

    parser.add_argument("--config", type=Path, default=None, help="TOML config file")
    parser.add_argument("--steps", default=None, metavar="R,P,HOLD;...",
                        help="step_response steps: roll deg, pitch deg, hold s; ...")
    parser.add_argument("--report", type=Path, default=None, metavar="FILE",
                        help="write the daemon's report (JSON) there when it stops")
    add_config_flags(parser)


def _run_config(args: argparse.Namespace, environ: Mapping[str, str]) -> Any:
    from gcs.behaviours.step_response import parse_steps
    from gcs.config import ConfigError, flag_overrides, load_config

    try:
        flags = flag_overrides(args)
        if args.steps is not None:
            steps = parse_steps(args.steps)
            flags["gcs.steps"] = [{"roll_deg": math.degrees(s.roll_rad),
                                   "pitch_deg": math.degrees(s.pitch_rad), "hold_s": s.hold_s}
                                  for s in steps]
            flags.setdefault("gcs.behaviour", "step_response")
        return load_config(args.config, environ, flags)
    except (ConfigError, ValueError) as exc:
        raise BadInput(str(exc)) from None


def _run(args: argparse.Namespace, environ: Mapping[str, str]) -> int:
    from gcs.behaviours import create_behaviour
    from gcs.daemon import Daemon
    from gcs.daemon_log import configure_logging

    config = _run_config(args, environ)
    try:
        behaviour = create_behaviour(config.gcs)
    except ValueError as exc:
        raise BadInput(str(exc)) from None
    configure_logging(config.log_format)
    if config.tlog is not None:
        _write_replay_config(config)
    daemon = Daemon(config, behaviour)
    try:
        report = asyncio.run(daemon.run())
    except OSError as exc:
        sys.stderr.write(f"gcs run: {exc}\n")
        return EXIT_FAILED
    if args.report is not None:
        from wireformat.report_json import report_json

        args.report.write_text(report_json(report), encoding="utf-8")
    for line in _step_lines(report):
        print(line)
    return EXIT_OK


def _write_replay_config(config: Any) -> None:
    """The configuration beside the tlog, for `gcs replay` (gcs.replay.CONFIG_FILE)."""
    import json

    from gcs.config import config_as_dict
    from gcs.replay import CONFIG_FILE

    path = Path(config.tlog).parent / CONFIG_FILE
    try:
        path.write_text(json.dumps(config_as_dict(config), indent=2) + "\n", encoding="utf-8")
    except OSError as exc:
        raise BadInput(f"--tlog {config.tlog}: cannot write {path}: {exc.strerror}") from None


def _step_lines(report: Mapping[str, Any]) -> list[str]:
    """The step-response figures of each vehicle the report has (none for other behaviours)."""
    from gcs.behaviours.step_response import step_summary_lines

    vehicles = report.get("vehicles")
    if vehicles is None:
        return step_summary_lines(report.get("behaviour_report") or {})
    lines = []
    for sid, figures in vehicles.items():
        steps = step_summary_lines(figures.get("behaviour_report") or {})
        if steps:
            lines.append(f"vehicle {sid}:")
            lines.extend(steps)
    return lines


# -- gcs fly ---------------------------------------------------------------------------------


def _configure_fly(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", required=True, type=Path, help="scenario TOML file")
    parser.add_argument("--speedup", type=_speedup, default=1.0,
                        help="simulation speed over wall time (> 0)")
    parser.add_argument("--report-dir", type=Path, default=None,
                        help="report folder (default reports/<scenario name>)")
    parser.add_argument("--log-format", choices=("kv", "json"), default="kv")
    parser.add_argument("--web", default=None, metavar="HOST:PORT",
                        help="serve the live web view there (GCS_WEB; token: GCS_WEB_TOKEN)")


def _fly(args: argparse.Namespace, environ: Mapping[str, str]) -> int:
    # The flight test (and with it the SITL) is imported here only: the daemon never needs it.
    from flighttest.fly import fly
    from flighttest.scenario import load_flight_scenario
    from flighttest.team_flight import fly_team
    from gcs.daemon_log import configure_logging
    from wireformat.dataclass_loader import LoadError

    try:
        scenario = load_flight_scenario(args.scenario)
    except LoadError as exc:
        raise BadInput(str(exc)) from None
    report_dir = args.report_dir or Path("reports") / scenario.name
    try:
        report_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BadInput(f"--report-dir {report_dir}: {exc.strerror}") from None
    configure_logging(args.log_format)
    # Several aircraft: `sitl team` and the task-allocation service (flighttest.team_flight).
    try:
        if scenario.team:
            if _fly_web(args, environ):
                sys.stderr.write("gcs fly: --web is not served for team flights (yet)\n")
            return asyncio.run(fly_team(args.scenario, scenario, args.speedup, report_dir,
                                        sys.stdout, sys.stderr))
        return asyncio.run(fly(args.scenario, scenario, args.speedup, report_dir, sys.stdout,
                               sys.stderr, _fly_web(args, environ)))
    except ValueError as exc:
        raise BadInput(f"{args.scenario}: {exc}") from None


def _fly_web(args: argparse.Namespace, environ: Mapping[str, str]) -> dict[str, str]:
    """The web view settings of `gcs fly`: --web or GCS_WEB, the token from GCS_WEB_TOKEN
    only (a command line is visible to every user of the machine)."""
    web = args.web or environ.get("GCS_WEB")
    out = {} if not web else {"web": web}
    if web and environ.get("GCS_WEB_TOKEN"):
        out["web_token"] = environ["GCS_WEB_TOKEN"]
    return out


# -- gcs replay ------------------------------------------------------------------------------


def _configure_replay(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("tlog", type=Path, help="the daemon's .tlog")
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--config", type=Path, default=None, help="daemon config (TOML/JSON)")
    which.add_argument("--scenario", type=Path, default=None,
                       help="scenario whose [gcs] table the flight used")


def _replay(args: argparse.Namespace, environ: Mapping[str, str]) -> int:
    from gcs.config import ConfigError, build_config, load_config, read_config_file
    from gcs.replay import CONFIG_FILE, replay_tlog
    from wireformat.dataclass_loader import LoadError

    if not args.tlog.is_file():
        raise BadInput(f"{args.tlog}: tlog not found")
    try:
        if args.scenario is not None:
            # Only the scenario's [gcs] table configured the daemon; the rest is the SITL's.
            gcs = read_config_file(args.scenario).get("gcs", {})
            config = build_config({"gcs": gcs}, source=str(args.scenario))
        else:
            path = args.config or args.tlog.parent / CONFIG_FILE
            if not path.is_file():
                raise BadInput(f"{path}: no config (give --config or --scenario)")
            config = load_config(path, {}, {})
        result = replay_tlog(args.tlog, config)
    except (ConfigError, LoadError, ValueError) as exc:
        raise BadInput(str(exc)) from None
    print(f"replayed {result.messages_replayed} messages of {result.records} records: "
          f"{result.setpoints_matched}/{result.setpoints_logged} logged setpoints reproduced "
          f"({result.setpoints_reproduced} produced); mode commands logged "
          f"{result.mode_commands_logged}, reproduced {result.mode_commands_reproduced}")
    if not result.identical:
        print(f"MISMATCH: {result.first_mismatch}")
        return EXIT_FAILED
    print("identical")
    return EXIT_OK


# -- gcs sweep (flighttest.sweep, the avoidance Monte Carlo; flighttest.tracking_sweep) ------


def _configure_sweep(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", required=True, type=Path, help="scenario TOML file")
    parser.add_argument("--runs", type=int, default=10, help="number of randomised runs")
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON line")
    parser.add_argument("--scheduler", default=None, help="existing Dask scheduler address")
    parser.add_argument("--workers", type=int, default=None,
                        help="local Dask workers (default: one per core; 0: in process)")
    parser.add_argument("--duration", type=float, default=None,
                        help="seconds flown per run (default: the scenario's duration)")
    parser.add_argument("--gain", action="append", default=[], metavar="NAME=VALUE",
                        help="override one [gcs.gains] entry (e.g. k1_per_s=0.01)")
    parser.add_argument("--max-wind", type=float, default=None,
                        help="max wind speed, m/s (default: 8 for avoidance, 5 for tracking)")
    parser.add_argument("--required-clearance", type=float, default=None,
                        help="clearance (m) of the wing-span sphere a run must keep (default: "
                        "the scenario's [success], else half the gains' safety_margin_m)")
    parser.add_argument("--ground-floor", type=float, default=None,
                        help="altitude (m) a run must stay above (default: [success], 10)")
    parser.add_argument("--seed", type=int, default=0, help="base seed of the randomisation")
    parser.add_argument("--index", type=int, action="append", default=[], metavar="I",
                        help="fly only run I of the sweep (repeatable; e.g. a worst seed)")
    parser.add_argument("--report-dir", type=Path, default=None,
                        help="write runs.jsonl (as runs finish), sweep.json and the report "
                        "folders of the failed and the 5 lowest-clearance runs (runs/) here")


def _sweep(args: argparse.Namespace, environ: Mapping[str, str]) -> int:
    # The flight test (and with it the SITL) is imported here only: the daemon never needs it.
    from flighttest.scenario import load_flight_scenario
    from flighttest.sweep import handle_sweep
    from flighttest.tracking_sweep import handle_tracking_sweep
    from wireformat.dataclass_loader import LoadError

    try:
        scenario = load_flight_scenario(args.scenario)
    except LoadError as exc:
        raise BadInput(str(exc)) from None
    if scenario.gcs is not None and scenario.gcs.behaviour == "track_target":
        # Target tracking sweeps the wind, not the obstacles.
        return handle_tracking_sweep(args, scenario)
    return handle_sweep(args, scenario)


register_subcommand("run", "run the ground-station daemon", _configure_run, _run)
register_subcommand("fly", "fly a scenario against a SITL process", _configure_fly, _fly)
register_subcommand("replay", "re-run a recorded tlog and compare the setpoints",
                    _configure_replay, _replay)
register_subcommand("sweep", "fly a scenario over randomised runs (success rate)",
                    _configure_sweep, _sweep)


def make_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="gcs", description="MAVLink ground-station companion service.")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser)
    for name, command in SUBCOMMANDS.items():
        command.configure(sub.add_parser(name, help=command.help))
    return parser


def main(argv: Sequence[str] | None = None, environ: Mapping[str, str] | None = None) -> int:
    """Entry point of the `gcs` command and `python -m gcs`."""
    args_list = list(sys.argv[1:] if argv is None else argv)
    env = os.environ if environ is None else environ
    # Frames are processed one at a time on the event loop's thread; OpenCV's worker threads
    # only add hand-off waits (measured: 1.85 -> 1.66 ms CPU per 640x480 frame with one).
    cv2.setNumThreads(1)
    try:
        parser = make_parser()
        args = parser.parse_args(args_list)
        if args.command is None:
            raise BadInput(parser.format_usage().strip() + "\ngcs: error: expected a command: "
                           + ", ".join(SUBCOMMANDS))
        return SUBCOMMANDS[args.command].handler(args, env)
    except BadInput as exc:
        sys.stderr.write(f"{exc}\n")
        return EXIT_BAD_INPUT
