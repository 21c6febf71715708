"""Mapping a vehicle's clock to the ground station's monotonic clock from TIMESYNC exchanges.

One exchange: we send TIMESYNC(tc1=0, ts1=our send time) at local time t0, the vehicle answers
with tc1 = its clock t_v, and the answer arrives at local time t1. With the same delay both
ways the vehicle read its clock at the local midpoint (t0 + t1) / 2; an asymmetric delay
moves that point by at most half the round trip (t1 - t0) / 2, so exchanges with the shortest
round trips are the trustworthy ones.

The vehicle clock need not tick at the local rate (the SITL runs `--speedup` times faster than
the wall clock; a real autopilot's crystal drifts by ppm), so the map is affine,
``vehicle_s = offset_s + rate * local_s``, fitted by least squares to the recent exchanges whose
round trip is within `rtt_slack_s` of the shortest one. With a single usable exchange, or
exchanges too close together in time to fix a rate, the rate is taken as `nominal_rate`.

A vehicle clock that goes backwards by more than the two exchanges' round trips can explain
(plus `reboot_tolerance_s`) means the vehicle rebooted: the history is dropped and the
fit restarts (`epoch` counts the restarts).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass


@dataclass(frozen=True)
class TimeSyncConfig:
    """window: exchanges kept; rtt_slack_s: how much longer than the shortest round trip an
    exchange may take and still be fitted; min_span_s: local time the fitted exchanges must
    span before a rate is estimated; nominal_rate: vehicle seconds per local second assumed
    until then; reboot_tolerance_s: vehicle seconds the vehicle clock may seem to step back
    (replies overtaking each other) before it counts as a reboot."""

    window: int = 16
    rtt_slack_s: float = 0.01
    min_span_s: float = 1.0
    nominal_rate: float = 1.0
    reboot_tolerance_s: float = 0.5

    def __post_init__(self) -> None:
        if self.window < 2:
            raise ValueError(f"TimeSyncConfig.window must be >= 2, got {self.window}")
        if not (math.isfinite(self.rtt_slack_s) and self.rtt_slack_s >= 0.0):
            raise ValueError(f"TimeSyncConfig.rtt_slack_s must be >= 0, got {self.rtt_slack_s}")
        if not (math.isfinite(self.min_span_s) and self.min_span_s > 0.0):
            raise ValueError(f"TimeSyncConfig.min_span_s must be > 0, got {self.min_span_s}")
        if not (math.isfinite(self.nominal_rate) and self.nominal_rate > 0.0):
            raise ValueError(f"TimeSyncConfig.nominal_rate must be > 0, got {self.nominal_rate}")
        if not (math.isfinite(self.reboot_tolerance_s) and self.reboot_tolerance_s >= 0.0):
            raise ValueError(f"TimeSyncConfig.reboot_tolerance_s must be >= 0, "
                             f"got {self.reboot_tolerance_s}")


@dataclass(frozen=True)
class ClockMap:
    """vehicle_s = offset_s + rate * local_s, and how good the underlying exchanges were."""

    offset_s: float
    rate: float
    best_rtt_s: float
    samples: int
    epoch: int

    def vehicle_s(self, local_s: float) -> float:
        return self.offset_s + self.rate * local_s

    def local_s(self, vehicle_s: float) -> float:
        return (vehicle_s - self.offset_s) / self.rate

    def local_s_from_time_boot_ms(self, time_boot_ms: int) -> float:
        """Local monotonic time at which the vehicle's clock read `time_boot_ms`."""
        return self.local_s(time_boot_ms / 1000.0)


class ClockSync:
    """Accumulates TIMESYNC exchanges of one vehicle; `clock_map` is the current fit or None."""

    def __init__(self, config: TimeSyncConfig | None = None) -> None:
        self.config = config if config is not None else TimeSyncConfig()
        self._samples: deque[tuple[float, float, float]] = deque(maxlen=self.config.window)
        self._map: ClockMap | None = None
        self.epoch = 0
        self.rejected = 0

    def add_exchange(self, local_send_s: float, vehicle_s: float, local_recv_s: float) -> bool:
        """Fold one exchange in; False (and counted) when it is impossible (negative or
        non-finite round trip, non-finite or negative vehicle time)."""
        rtt = local_recv_s - local_send_s
        if not (math.isfinite(rtt) and math.isfinite(vehicle_s)) or rtt < 0.0 or vehicle_s < 0.0:
            self.rejected += 1
            return False
        if self._samples:
            last_vehicle_s, last_rtt = self._samples[-1][1], self._samples[-1][2]
            rate = self._map.rate if self._map is not None else self.config.nominal_rate
            explained = rate * (rtt + last_rtt) + self.config.reboot_tolerance_s
            if vehicle_s < last_vehicle_s - explained:
                self._samples.clear()
                self.epoch += 1
        self._samples.append((0.5 * (local_send_s + local_recv_s), vehicle_s, rtt))
        self._map = self._fit()
        return True

    def _fit(self) -> ClockMap:
        best_rtt = min(sample[2] for sample in self._samples)
        used = [s for s in self._samples if s[2] <= best_rtt + self.config.rtt_slack_s]
        local = [s[0] for s in used]
        vehicle = [s[1] for s in used]
        rate = self.config.nominal_rate
        if len(used) >= 2 and max(local) - min(local) >= self.config.min_span_s:
            mean_l = math.fsum(local) / len(local)
            mean_v = math.fsum(vehicle) / len(vehicle)
            sxx = math.fsum((x - mean_l) ** 2 for x in local)
            sxy = math.fsum((x - mean_l) * (y - mean_v) for x, y in zip(local, vehicle,
                                                                          strict=True))
            if sxx > 0.0 and sxy > 0.0:
                rate = sxy / sxx
            offset = mean_v - rate * mean_l
        else:
            best = min(used, key=lambda s: s[2])
            offset = best[1] - rate * best[0]
        return ClockMap(offset, rate, best_rtt, len(used), self.epoch)

    @property
    def clock_map(self) -> ClockMap | None:
        return self._map
