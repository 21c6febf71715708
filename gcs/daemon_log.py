"""The daemon's structured logs: ``event=NAME key=value ...`` lines, or one JSON object per
line with ``log_format = "json"``, on stderr for the gcs.* loggers (`configure_logging`);
`log_event` writes one event of the daemon (logger ``gcs.daemon``), `log_session_events` a
vehicle's new mode and safety-floor events."""

from __future__ import annotations

import json
import logging
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from gcs.vehicle_session import VehicleSession

log = logging.getLogger("gcs.daemon")

SAFETY_EVENTS: dict[str, tuple[str, int]] = {
    "waiting": ("take_command_waiting", logging.WARNING),
    "cleared": ("take_command_cleared", logging.INFO),
    "floor": ("safety_floor", logging.WARNING),
    "no_progress": ("safety_no_progress", logging.WARNING),
    "recovered": ("safety_recovered", logging.WARNING),
}
"""gcs.safety_floor.SafetyEvent kind -> (log event, level)."""


class _KeyValueFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        fields = getattr(record, "fields", None)
        base = f"{self.formatTime(record)} {record.levelname.lower()} {record.name}"
        if isinstance(fields, dict):
            items = " ".join(f"{k}={_kv(v)}" for k, v in fields.items())
            return f"{base} event={record.getMessage()} {items}".rstrip()
        return f"{base} msg={_kv(record.getMessage())}"


class _JsonFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        fields = getattr(record, "fields", None)
        out: dict[str, Any] = {"time": record.created, "level": record.levelname.lower(),
                               "logger": record.name}
        if isinstance(fields, dict):
            out["event"] = record.getMessage()
            out.update(fields)
        else:
            out["msg"] = record.getMessage()
        return json.dumps(out, default=str)


def _kv(value: object) -> str:
    text = str(value)
    return json.dumps(text) if (" " in text or "=" in text or not text) else text


def configure_logging(log_format: str, level: int = logging.INFO) -> None:
    """Structured logs on stderr for the gcs.* loggers."""
    handler = logging.StreamHandler()
    handler.setFormatter(_JsonFormatter() if log_format == "json" else _KeyValueFormatter())
    root = logging.getLogger("gcs")
    root.handlers[:] = [handler]
    root.setLevel(level)
    root.propagate = False


def log_event(event: str, level: int = logging.INFO, **fields: object) -> None:
    log.log(level, event, extra={"fields": fields})


def log_session_events(session: VehicleSession) -> None:
    """Log the mode events (`gcs.setpoints.ModeEvent`) and safety-floor events
    (`gcs.safety_floor.SafetyEvent`) of `session` not logged yet."""
    events = session.pipeline.modes.events
    while session.events_logged < len(events):
        e = events[session.events_logged]
        session.events_logged += 1
        log_event("mode_" + e.kind, mode=e.mode, vehicle_time_s=f"{e.time_s:.3f}",
                  detail=e.detail, system_id=session.system_id)
    safety = session.pipeline.safety
    new = min(safety.events_total - session.safety_logged, len(safety.events))
    session.safety_logged = safety.events_total
    for s in safety.events[len(safety.events) - new:]:
        name, level = SAFETY_EVENTS[s.kind]
        log_event(name, level, reason=s.reason, detail=s.detail,
                  **({"action": s.action} if s.action else {}),
                  **({"held_back_ticks": s.held_back} if s.kind == "waiting" else {}),
                  vehicle_time_s=f"{s.time_s:.3f}", system_id=session.system_id)
