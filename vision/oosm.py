"""The OOSM-EKF: fuse delayed camera measurements at their capture time (seed 3.4.1, Alg. 4).

Seed Algorithm 4 keeps (x, P) over a fixed delay of d samples, corrects at k - d with the
camera data and re-predicts to k with the stored inertial data; it assumes in-order arrival
and a constant integer delay. This filter drops both assumptions:

* the delay comes from timestamps: each `BearingMeasurement` carries its capture time and is
  fused at exactly that time (prediction to it under the inertial input held then);
* any delay, variable delay and out-of-order arrival: the window stores the inertial samples,
  a (x, P) snapshot after each, AND every measurement fused since the window's start; a late
  measurement is inserted in time order, the filter is restored to the last snapshot before
  its capture time, and every later event (inertial samples and stored measurements) is
  replayed. The result is therefore identical to the same filter having received all
  measurements on time in capture-time order (tested to 1e-9 -- in fact bit for bit);
* a measurement older than the window, or older than the current track, cannot be fused
  exactly and is discarded and counted; one too far in the future is rejected and counted.

Inputs and event order (the definition the equivalence holds for). As in seed Algorithm 3,
the prediction over an interval (t_k-1, t_k] uses the inertial sample S_k that ends it; with
``turn_rate_from_heading`` its turn rate is the measured heading change over the interval
divided by its length (the exact mean yaw rate, better than g/V tan(phi) at one end). A
measurement captured after the latest sample is fused at once with the latest input
(extrapolation) and re-fused with the right input when the sample that closes its interval
arrives -- so even an on-time filter replays, and delayed or not, every measurement ends up
fused with the same inputs. Events are processed by time; at equal times measurements come
before the inertial sample, and measurements with equal capture time in arrival order.
Gating (Mahalanobis) is re-decided on replay, as the undelayed filter would decide it.

The filter also initialises itself from the first detections (one per object, same capture
time), and declares the track lost -- resetting to uninitialised, counted -- when no
measurement has been fused for ``lost_after_s``, when the bearing estimate leaves the field
of view, or when the prediction becomes singular (range below min_range_m). It never
returns a NaN estimate: bad messages fail at construction (`vision.messages`), bad timing is
a counted `Outcome`.
"""

from __future__ import annotations

import bisect
import math
from collections import Counter
from dataclasses import dataclass, replace
from enum import Enum
from typing import Any, NamedTuple

import numpy as np

from vision.frames import FloatArray
from vision.messages import BearingMeasurement, InertialSample, RangeBearingEstimate
from vision.range_bearing_ekf import FlatInputs, RangeBearingEkf, flat_inputs


class Outcome(Enum):
    ACCEPTED = "accepted"  # inertial sample taken
    BACKWARDS = "backwards"  # inertial time not after the previous one: rejected
    FUSED = "fused"
    GATED = "gated"  # Mahalanobis outlier: stored but not fused
    INITIALISED = "initialised"
    PENDING_INIT = "pending_init"  # waiting for the other objects of the first frame
    TOO_OLD = "too_old"  # older than the window or than the track: discarded
    FUTURE = "future"  # capture time beyond latest inertial time + max_future_s
    NO_INERTIAL = "no_inertial"  # no inertial sample at or before the capture time
    EDGE_ONLY = "edge_only"  # an edge bearing reaching an uninitialised filter: discarded


@dataclass(frozen=True)
class OosmConfig:
    window_samples: int = 33
    max_future_s: float = 0.2
    lost_after_s: float = 1.0
    max_abs_bearing_rad: float = math.radians(45.0)
    turn_rate_from_heading: bool = True

    def __post_init__(self) -> None:
        if self.window_samples < 2:
            raise ValueError(f"window_samples must be >= 2, got {self.window_samples}")
        for name in ("max_future_s", "lost_after_s", "max_abs_bearing_rad"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"OosmConfig.{name} must be finite and > 0, got {value}")


State = Any
"""x or P as the filter holds them: arrays, or for the single-object filter the float
tuples of `RangeBearingEkf.predict_flat` (no array is built per replayed sample)."""


class _Snapshot(NamedTuple):
    # A NamedTuple, not a frozen dataclass: one is made per replayed sample, and building a
    # frozen dataclass costs as much as a third of the closed-form prediction (the replay
    # loop builds it with tuple.__new__, skipping the NamedTuple's keyword-handling __new__).
    time_s: float
    x: State
    P: State


class OosmEkf:
    """Out-of-sequence-measurement EKF around a `RangeBearingEkf` core."""

    def __init__(self, ekf: RangeBearingEkf, config: OosmConfig | None = None) -> None:
        self.ekf = ekf
        self.config = config or OosmConfig()
        # The single-object filter's closed form runs on floats end to end (same numbers).
        self._flat = ekf.model.n_objects == 1 and not ekf.use_filterpy
        self.stats: Counter[str] = Counter()
        self._samples: list[InertialSample] = []
        self._times: list[float] = []
        self._inputs: list[InertialSample] = []  # input of the interval ending at each sample
        self._flat_inputs: list[FlatInputs] = []  # the same as the flat prediction reads them
        self._snapshots: list[_Snapshot | None] = []  # state after all events <= sample time
        self._anchor: _Snapshot | None = None  # the initial state, at its capture time
        self._meas: list[tuple[float, int, BearingMeasurement]] = []
        self._seq = 0
        self._pending: dict[float, dict[int, BearingMeasurement]] = {}
        self._live: _Snapshot | None = None
        self._estimate_memo: tuple[_Snapshot, int, RangeBearingEstimate] | None = None
        self._lost_at_s: float | None = None
        self._last_fused_s = -math.inf

    @property
    def initialised(self) -> bool:
        return self._live is not None

    @property
    def time_s(self) -> float | None:
        return None if self._live is None else self._live.time_s

    @property
    def state(self) -> tuple[FloatArray, FloatArray] | None:
        """(x, P) copies at the filter's current time, or None before initialisation."""
        if self._live is None:
            return None
        return self._arrays(self._live)

    def estimate(self, object_index: int = 0) -> RangeBearingEstimate | None:
        """Range and bearing of one object at the filter's current time. The estimate (its
        covariance read-only) is built once per filter state: the tracker asks for it several
        times between two inertial samples."""
        live = self._live
        if live is None:
            return None
        memo = self._estimate_memo
        if memo is not None and memo[0] is live and memo[1] == object_index:
            return memo[2]
        if self._flat and object_index == 0:
            p = live.P
            cov = np.array(((p[0], p[1]), (p[2], p[3])), dtype=np.float64)
            est = RangeBearingEstimate(time_s=live.time_s, range_m=live.x[0],
                                       bearing_rad=live.x[1], covariance=cov, object_index=0)
        else:
            est = self._estimate_from_arrays(live, object_index)
        est.covariance.setflags(write=False)
        self._estimate_memo = (live, object_index, est)
        return est

    def _estimate_from_arrays(self, live: _Snapshot, object_index: int) -> RangeBearingEstimate:
        i = object_index
        sl = slice(2 * i, 2 * i + 2)
        x, p = self._arrays(live)
        return RangeBearingEstimate(
            time_s=live.time_s,
            range_m=float(x[2 * i]),
            bearing_rad=float(x[2 * i + 1]),
            covariance=p[sl, sl].copy(),
            object_index=i,
        )

    def _arrays(self, snap: _Snapshot) -> tuple[FloatArray, FloatArray]:
        """(x, P) of a snapshot as new arrays."""
        if self._flat:
            p = snap.P
            return np.array(snap.x, dtype=np.float64), np.array(
                [[p[0], p[1]], [p[2], p[3]]], dtype=np.float64)
        return snap.x.copy(), snap.P.copy()

    def _predict(self, x: State, p: State, u: InertialSample, dt_s: float
                 ) -> tuple[State, State]:
        if self._flat:
            return self.ekf.flat_predictor(x, p, flat_inputs(u), dt_s)
        return self.ekf.predict(x, p, u, dt_s)

    def _update(self, x: State, p: State, z: BearingMeasurement, u: InertialSample
                ) -> tuple[State, State, bool]:
        if self._flat:
            x, p, accepted, _ = self.ekf.update_flat(x, p, z, u)
            return x, p, accepted
        result = self.ekf.update(x, p, z, u)
        return result.x, result.P, result.accepted

    # --- inertial data -------------------------------------------------------------------

    def add_inertial(self, u: InertialSample) -> Outcome:
        """Take the next inertial sample and predict to its time (seed Alg. 4, line 4)."""
        if self._samples and u.time_s <= self._times[-1]:
            return self._count(Outcome.BACKWARDS)
        self._inputs.append(self._interval_input(u))
        self._flat_inputs.append(flat_inputs(self._inputs[-1]))
        self._samples.append(u)
        self._times.append(u.time_s)
        self._snapshots.append(None)
        if self._live is not None:
            previous = self._times[-2] if len(self._times) > 1 else -math.inf
            if self._live.time_s <= previous:
                try:
                    x, p = self._predict(
                        self._live.x, self._live.P, self._inputs[-1],
                        u.time_s - self._live.time_s,
                    )
                except ValueError:
                    self._lose_track(numerical=True)
                else:
                    self._live = _Snapshot(u.time_s, x, p)
                    self._snapshots[-1] = self._live
            else:
                # Measurements after the previous sample were fused with an extrapolated
                # input; this sample closes their interval, so re-fuse them with its input.
                self._replay(u.time_s)
        self._trim()
        self._check_track(u.time_s)
        return self._count(Outcome.ACCEPTED)

    # --- camera data ---------------------------------------------------------------------

    def add_measurement(self, z: BearingMeasurement) -> Outcome:
        """Fuse a camera measurement at its capture time, however late it arrives."""
        if z.object_index >= self.ekf.model.n_objects:
            raise ValueError(
                f"object_index {z.object_index} out of range for {self.ekf.model.n_objects}"
            )
        t = z.capture_time_s
        if not self._samples:
            return self._count(Outcome.NO_INERTIAL)
        if t < self._times[0]:
            return self._count(Outcome.TOO_OLD)
        if t > self._times[-1] + self.config.max_future_s:
            return self._count(Outcome.FUTURE)
        if self._live is None:
            if z.edge_sign != 0:
                return self._count(Outcome.EDGE_ONLY)
            return self._count(self._try_initialise(z))
        if t <= self._earliest_restore_time():
            return self._count(Outcome.TOO_OLD)
        key = (t, self._seq)
        self._seq += 1
        bisect.insort(self._meas, (t, key[1], z))
        late = t < self._live.time_s
        outcome = self._replay(t, watch=key) if late else self._fuse_live(z)
        if outcome is Outcome.FUSED:
            self._last_fused_s = max(self._last_fused_s, t)
        self._check_track(self._times[-1])
        return self._count(outcome)

    # --- internals -----------------------------------------------------------------------

    def _count(self, outcome: Outcome) -> Outcome:
        self.stats[outcome.value] += 1
        return outcome

    def _interval_input(self, u: InertialSample) -> InertialSample:
        if not self.config.turn_rate_from_heading or not self._samples:
            return u
        prev = self._samples[-1]
        change = math.remainder(u.heading_rad - prev.heading_rad, 2.0 * math.pi)
        return replace(u, heading_rate_radps=change / (u.time_s - prev.time_s))

    def _input_for(self, t: float) -> InertialSample:
        """Input of the interval containing t: the first sample at or after t, else the last."""
        k = bisect.bisect_left(self._times, t)
        return self._inputs[k] if k < len(self._inputs) else self._inputs[-1]

    def _try_initialise(self, z: BearingMeasurement) -> Outcome:
        t = z.capture_time_s
        if self._lost_at_s is not None and t <= self._lost_at_s:
            return Outcome.TOO_OLD
        group = self._pending.setdefault(t, {})
        group[z.object_index] = z
        if len(group) < self.ekf.model.n_objects:
            return Outcome.PENDING_INIT
        self._pending.clear()
        x0, p0 = self.ekf.initial_state(list(group.values()))
        if self._flat:
            self._anchor = _Snapshot(t, (float(x0[0]), float(x0[1])),
                                     tuple(float(v) for v in p0.ravel()))
        else:
            self._anchor = _Snapshot(t, x0, p0)
        self._snapshots = [None] * len(self._samples)
        self._meas.clear()
        self._last_fused_s = t
        self._live = self._anchor
        self._run(self._anchor, bisect.bisect_left(self._times, t))
        return Outcome.INITIALISED if self._live is not None else Outcome.TOO_OLD

    def _earliest_restore_time(self) -> float:
        times = [s.time_s for s in self._snapshots if s is not None]
        if self._anchor is not None:
            times.append(self._anchor.time_s)
        return min(times)

    def _restore_point(self, t: float) -> tuple[_Snapshot, int] | None:
        """The state to replay from for an event at t, and the index of the first sample to
        replay: the latest snapshot strictly before t, or the anchor if it is later (an
        anchor at t itself is the state after every event at t that can still arrive)."""
        k = bisect.bisect_left(self._times, t) - 1
        while k >= 0 and self._snapshots[k] is None:
            k -= 1
        best = self._snapshots[k] if k >= 0 else None
        anchor = self._anchor
        if anchor is not None and anchor.time_s <= t and (
            best is None or anchor.time_s > best.time_s
        ):
            return anchor, bisect.bisect_left(self._times, anchor.time_s)
        if best is None:
            return None
        return best, k + 1

    def _fuse_live(self, z: BearingMeasurement) -> Outcome:
        assert self._live is not None
        live = self._live
        u = self._input_for(z.capture_time_s)
        try:
            x, p = self._predict(live.x, live.P, u, z.capture_time_s - live.time_s)
        except ValueError:
            self._lose_track(numerical=True)
            return Outcome.GATED
        x, p, accepted = self._update(x, p, z, u)
        self._live = _Snapshot(z.capture_time_s, x, p)
        if z.capture_time_s == self._times[-1]:
            self._snapshots[-1] = self._live
        return Outcome.FUSED if accepted else Outcome.GATED

    def _replay(self, t: float, watch: tuple[float, int] | None = None) -> Outcome:
        """Restore the last snapshot before t and replay every later event (Alg. 4, 1-3)."""
        self.stats["replays"] += 1
        restore = self._restore_point(t)
        if restore is None:
            self._lose_track(numerical=True)
            return Outcome.TOO_OLD
        return self._run(restore[0], restore[1], watch)

    def _run(
        self, start: _Snapshot, k: int, watch: tuple[float, int] | None = None
    ) -> Outcome:
        """From `start`, process samples k.. and the stored measurements after it, in order."""
        x, p, now = start.x, start.P, start.time_s
        meas, times, snapshots = self._meas, self._times, self._snapshots
        j = bisect.bisect_right(meas, (start.time_s, math.inf))
        n_samples, n_meas = len(times), len(meas)
        # The flat filter's samples are predicted from their floats, directly.
        if self._flat:
            predict: Any = self.ekf.flat_predictor
            inputs: list[Any] = self._flat_inputs
        else:
            predict, inputs = self._predict, self._inputs
        samples_in = self._inputs
        update = self._update
        new_snapshot = tuple.__new__
        outcome = Outcome.FUSED
        try:
            while True:
                # The samples before the next stored measurement (one at a sample's time
                # comes first), then that measurement.
                next_meas = meas[j][0] if j < n_meas else math.inf
                while k < n_samples:
                    t = times[k]
                    if t >= next_meas:
                        break
                    x, p = predict(x, p, inputs[k], t - now)
                    now = t
                    snapshots[k] = new_snapshot(_Snapshot, (now, x, p))
                    k += 1
                if j >= n_meas:
                    break
                mt, seq, z = meas[j]
                ku = bisect.bisect_left(times, mt)
                if ku >= n_samples:
                    ku = n_samples - 1
                x, p = predict(x, p, inputs[ku], mt - now)
                x, p, accepted = update(x, p, z, samples_in[ku])
                now = mt
                if watch == (mt, seq):
                    outcome = Outcome.FUSED if accepted else Outcome.GATED
                j += 1
        except ValueError:
            self._lose_track(numerical=True)
            return Outcome.GATED
        self._live = _Snapshot(now, x, p)
        return outcome

    def _trim(self) -> None:
        excess = len(self._samples) - self.config.window_samples
        if excess <= 0:
            return
        del self._samples[:excess]
        del self._times[:excess]
        del self._inputs[:excess]
        del self._flat_inputs[:excess]
        del self._snapshots[:excess]
        base = self._times[0]
        # Measurements up to the oldest snapshot are already folded into it.
        cut = bisect.bisect_right(self._meas, (base, math.inf))
        del self._meas[:cut]
        if self._anchor is not None and self._anchor.time_s < base:
            self._anchor = None
        for t in [t for t in self._pending if t < base]:
            del self._pending[t]

    def _check_track(self, now_s: float) -> None:
        if self._live is None:
            return
        bearings = self._live.x[1::2]
        limit = self.config.max_abs_bearing_rad
        if now_s - self._last_fused_s > self.config.lost_after_s or (
            abs(bearings[0]) > limit if self._flat else np.any(np.abs(bearings) > limit)
        ):
            self._lose_track(numerical=False)

    def _lose_track(self, numerical: bool) -> None:
        self.stats["numerical_resets" if numerical else "tracks_lost"] += 1
        self._live = None
        self._anchor = None
        self._meas.clear()
        self._pending.clear()
        self._snapshots = [None] * len(self._samples)
        self._lost_at_s = self._times[-1] if self._times else None
