"""Figures of a team flight from its members' truth logs: closest approach of any two aircraft,
distance flown, first visit of each target and the gaps between those arrivals.

Pure functions over `Track`s (arrays on one simulation clock: `sitl team` steps every member in
lock step, so their truth-log rows share their time stamps). The separation is the minimum over
the logged samples; between two samples two aircraft closing at V_rel can be at most
V_rel * dt / 2 closer (0.26 m for two 13 m/s aircraft head on at the 50 Hz control rate).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from vision.frames import FloatArray


@dataclass(frozen=True)
class Track:
    """One aircraft's logged positions: time (s, increasing) and NED metres."""

    name: str
    time_s: FloatArray
    north_m: FloatArray
    east_m: FloatArray
    down_m: FloatArray

    def __post_init__(self) -> None:
        n = self.time_s.shape[0]
        for label in ("north_m", "east_m", "down_m"):
            if getattr(self, label).shape != (n,):
                raise ValueError(f"Track {self.name!r}: {label} must have {n} samples")
        if n and not np.all(np.isfinite(self.time_s)):
            raise ValueError(f"Track {self.name!r}: time_s must be finite")
        if n > 1 and np.any(np.diff(self.time_s) <= 0.0):
            raise ValueError(f"Track {self.name!r}: time_s must increase")

    def positions_at(self, times_s: FloatArray) -> FloatArray:
        """(K, 3) NED positions at `times_s` (linear interpolation inside the track)."""
        return np.stack([np.interp(times_s, self.time_s, axis)
                         for axis in (self.north_m, self.east_m, self.down_m)], axis=1)


@dataclass(frozen=True)
class ClosestApproach:
    """Smallest distance between two aircraft (m, 3-D), when (s) and which pair."""

    distance_m: float
    time_s: float | None
    pair: tuple[str, str] | None


@dataclass(frozen=True)
class Visit:
    """First time (s) an aircraft came within the visit radius of a target (horizontal m)."""

    target_id: str
    time_s: float
    vehicle: str
    distance_m: float


def closest_approach(tracks: Sequence[Track]) -> ClosestApproach:
    """Minimum 3-D distance over every pair while both are logged (inf with < 2 tracks).

    The second track of a pair is interpolated onto the first one's samples, which is exact
    for tracks logged on the same clock.
    """
    best = ClosestApproach(math.inf, None, None)
    for a, b in itertools.combinations(tracks, 2):
        if a.time_s.size == 0 or b.time_s.size == 0:
            continue
        lo, hi = max(a.time_s[0], b.time_s[0]), min(a.time_s[-1], b.time_s[-1])
        sel = (a.time_s >= lo) & (a.time_s <= hi)
        if not np.any(sel):
            continue
        times = a.time_s[sel]
        diff = a.positions_at(times) - b.positions_at(times)
        dist = np.sqrt(np.einsum("ij,ij->i", diff, diff))
        k = int(np.argmin(dist))
        if dist[k] < best.distance_m:
            best = ClosestApproach(float(dist[k]), float(times[k]), (a.name, b.name))
    return best


def path_length_m(track: Track, start_s: float = -math.inf, end_s: float = math.inf) -> float:
    """3-D length of the logged path between start_s and end_s (sum of sample-to-sample
    chords: a lower bound on the flown length, within O(dt^2) of it)."""
    sel = (track.time_s >= start_s) & (track.time_s <= end_s)
    pts = np.stack([track.north_m[sel], track.east_m[sel], track.down_m[sel]], axis=1)
    if pts.shape[0] < 2:
        return 0.0
    steps = np.diff(pts, axis=0)
    return float(np.sum(np.sqrt(np.einsum("ij,ij->i", steps, steps))))


def target_visits(tracks: Sequence[Track], targets: Mapping[str, tuple[float, float]],
                  radius_m: float) -> list[Visit]:
    """First visit of each target (id -> (north_m, east_m)) by any aircraft, sorted by time;
    a target nobody came within `radius_m` of (horizontally) is not in the list."""
    if not (math.isfinite(radius_m) and radius_m > 0.0):
        raise ValueError(f"radius_m must be a positive number, got {radius_m}")
    visits = []
    for target_id, (north, east) in targets.items():
        first: Visit | None = None
        for track in tracks:
            dist = np.hypot(track.north_m - north, track.east_m - east)
            inside = np.nonzero(dist <= radius_m)[0]
            if inside.size == 0:
                continue
            k = int(inside[0])
            if first is None or track.time_s[k] < first.time_s:
                first = Visit(target_id, float(track.time_s[k]), track.name, float(dist[k]))
        if first is not None:
            visits.append(first)
    return sorted(visits, key=lambda v: v.time_s)


def arrival_gaps_s(visits: Sequence[Visit]) -> list[float]:
    """Gaps between consecutive first-visit times, in time order (the 5.13 erratum's t_ab for
    neighbouring arrivals, whichever aircraft made them)."""
    times = sorted(v.time_s for v in visits)
    return [b - a for a, b in itertools.pairwise(times)]


def team_figures(tracks: Sequence[Track], targets: Mapping[str, tuple[float, float]],
                 radius_m: float) -> dict[str, Any]:
    """The report.json figures of a team flight (JSON-ready; inf becomes None)."""
    approach = closest_approach(tracks)
    visits = target_visits(tracks, targets, radius_m) if targets else []
    gaps = arrival_gaps_s(visits)
    return {
        "min_separation_m": approach.distance_m if math.isfinite(approach.distance_m)
        else None,
        "min_separation_time_s": approach.time_s,
        "min_separation_pair": list(approach.pair) if approach.pair else None,
        "flight_distance_m": {t.name: path_length_m(t) for t in tracks},
        "targets_total": len(targets),
        "targets_visited": len(visits),
        "target_visits": [{"target": v.target_id, "time_s": v.time_s, "vehicle": v.vehicle,
                           "distance_m": v.distance_m} for v in visits],
        "arrival_gaps_s": gaps,
        "min_arrival_gap_s": min(gaps) if gaps else None,
    }
