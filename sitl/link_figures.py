"""What the vehicle's links did over a run, for report.json: setpoints as they arrived, and what
the link models dropped.

`SetpointArrivals` records every GUIDED attitude setpoint the vehicle obeyed: its arrival on the
simulation clock and its age then, ``arrival - time_boot_ms / 1000`` -- SET_ATTITUDE_TARGET
carries the vehicle time of the telemetry the ground station computed it from
(`gcs.pipeline`), so the age is the whole loop as the aircraft sees it: telemetry downlink,
queueing behind other telemetry, the ground station's work and the uplink back. On a thin radio
link this is the figure that grows first.

`link_report` sums the link models' counters (`sitl.link_model.LinkStats`) of every ground
station link: items lost to radio errors and dropped because a bandwidth-limited queue was full.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from sitl.link_model import DelayLine

_LEVELS = (50, 90, 99)


@dataclass
class SetpointArrivals:
    """Arrival times and ages (both s, simulation clock) of the setpoints the vehicle obeyed."""

    arrival_s: list[float] = field(default_factory=list)
    age_s: list[float] = field(default_factory=list)

    def record(self, arrival_s: float, time_boot_ms: int) -> None:
        """One setpoint arriving at `arrival_s` computed from telemetry of `time_boot_ms`."""
        self.arrival_s.append(arrival_s)
        self.age_s.append(arrival_s - time_boot_ms / 1000.0)

    def rate_hz(self) -> float | None:
        """Setpoints per second between the first and last arrival (None below two)."""
        if len(self.arrival_s) < 2:
            return None
        span = self.arrival_s[-1] - self.arrival_s[0]
        return (len(self.arrival_s) - 1) / span if span > 0.0 else None

    def report(self) -> dict[str, Any]:
        ages = np.asarray(self.age_s, dtype=float) * 1e3
        percentiles = ({f"p{p}": None for p in _LEVELS} if ages.size == 0 else
                       {f"p{p}": float(v) for p, v in
                        zip(_LEVELS, np.percentile(ages, _LEVELS), strict=True)})
        rate = self.rate_hz()
        return {"setpoints_received": len(self.arrival_s),
                "setpoint_rate_received_hz": None if rate is None else round(rate, 3),
                "setpoint_age_ms": {k: None if v is None or not math.isfinite(v)
                                    else round(v, 2) for k, v in percentiles.items()}}


class _ModelledLink(Protocol):
    uplink: DelayLine[Any]
    downlink: DelayLine[bytes]


def delay_line_report(line: DelayLine[Any]) -> dict[str, Any]:
    """The counters of one link direction that say what it did not deliver."""
    s = line.stats
    return {"items_pushed": s.items_pushed, "items_lost": s.items_lost,
            "items_dropped_queue_full": s.items_dropped_queue_full,
            "groups_dropped_queue_full": s.groups_dropped_queue_full,
            "bytes_dropped_queue_full": s.bytes_dropped_queue_full,
            "bandwidth_bytes_per_s": line.config.bandwidth_bytes_per_s,
            "queue_bytes": line.config.queue_bytes}


def link_report(links: Iterable[_ModelledLink]) -> dict[str, Any]:
    """``telemetry_links``: per link (in order) the downlink and uplink figures."""
    return {"telemetry_links": [{"downlink": delay_line_report(link.downlink),
                                 "uplink": delay_line_report(link.uplink)}
                                for link in links]}
