"""The time an avoidance's detours cost a mission, measured on the flown track (issue 16).

A sweep run must reach every waypoint due in its flight (`flighttest.sweep.waypoints_due`), and
the straight legs that make a waypoint due do not allow for the detours the avoidance must fly.
This measures what they cost. At a ground speed V_g along a course chi, the distance to the
next waypoint shrinks at V_g cos(chi - beta), with beta the bearing of the waypoint from the
aircraft. Flying straight at it loses nothing, so a detour loses the time

    T_lost = integral of (1 - cos(chi - beta)) dt

over the time it commands and the return after it. A swerve of delta for T out and T back, far
from the waypoint, loses 2 T (1 - cos delta). The return ends when the course is again within
`SETTLED_RAD` of the waypoint's bearing, or when the next event begins. Each event counts at
most `cap_s` (one turn circle at the roll limit in the sweep), so a detour that loops on is
late all the same. Time lost outside the events, at corners or to the wind, is not excused:
the due margin covers that.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

SETTLED_RAD = math.radians(5.0)
"""The return to the route is over when the course is within this of the waypoint's bearing."""


def detour_time_s(time_s: FloatArray, north_m: FloatArray, east_m: FloatArray,
                  pass_times_s: Sequence[float], waypoints_ne: Sequence[tuple[float, float]],
                  events: Sequence[Mapping[str, Any]], cap_s: float) -> float:
    """The mission time the avoidance `events` (``start_s``, ``end_s``) cost a flight whose
    track is (time_s, north_m, east_m), with waypoint k the target until the k-th time of
    `pass_times_s` (module docstring: each event's integral of 1 - cos(chi - beta), the return
    included, at most `cap_s`)."""
    t = np.asarray(time_s, dtype=np.float64)
    if t.size < 2 or not waypoints_ne:
        return 0.0
    n = np.asarray(north_m, dtype=np.float64)
    e = np.asarray(east_m, dtype=np.float64)
    dt = np.diff(t)
    course = np.arctan2(np.diff(e), np.diff(n))
    moving = np.hypot(np.diff(n), np.diff(e)) > 1e-9
    passed = np.searchsorted(np.asarray(sorted(pass_times_s), dtype=np.float64), t[:-1],
                             side="right")
    target = np.minimum(passed, len(waypoints_ne) - 1)
    wp = np.asarray(waypoints_ne, dtype=np.float64)[target]
    bearing = np.arctan2(wp[:, 1] - e[:-1], wp[:, 0] - n[:-1])
    off = np.abs(np.angle(np.exp(1j * (course - bearing))))
    loss = np.where(moving & (passed < len(waypoints_ne)), 1.0 - np.cos(off), 0.0) * dt

    ordered = sorted(events, key=lambda ev: float(ev["start_s"]))
    starts = [float(ev["start_s"]) for ev in ordered]
    total_s = 0.0
    for k, ev in enumerate(ordered):
        start, end = float(ev["start_s"]), max(float(ev["end_s"]), float(ev["start_s"]))
        limit = starts[k + 1] if k + 1 < len(starts) else math.inf
        commanded = (t[:-1] >= start) & (t[:-1] < min(end, limit))
        lost_s = float(np.sum(loss[commanded]))
        after = np.flatnonzero((t[:-1] >= end) & (t[:-1] < limit))
        settled = after[off[after] <= SETTLED_RAD]
        if settled.size:
            after = after[after < settled[0]]
        lost_s += float(np.sum(loss[after]))
        total_s += min(lost_s, cap_s)
    return total_s


__all__ = ["SETTLED_RAD", "detour_time_s"]
