"""The step-response behaviour: a scripted sequence of roll/pitch setpoints, and how the
autopilot followed each one (rise time 10-90 %, overshoot, steady-state error).

This is the hardware-in-the-loop check of an autopilot's attitude loops (seed A.4: the inner
loops are tuned by successive loop closure, and the ground station only ever commands roll and
pitch, so their response is what the guidance laws rely on). The sequence comes from
``[[gcs.steps]]`` tables (hold_s, roll_deg, pitch_deg) or from the command line
(`parse_steps`, ``"ROLL_DEG,PITCH_DEG,HOLD_S;..."``). Every measurement is an ATTITUDE sample
on the vehicle clock (time_boot_ms), never the wall clock: a SITL at --speedup 10 and a real
aircraft give the same figures.

Definitions (`step_metrics`), for a step from the measured value y0 at the step's start to the
target r, with the response normalised as n(t) = (y(t) - y0) / (r - y0):

* rise time: t(n = 0.9) - t(n = 0.1), each crossing the first one, linearly interpolated
  between samples; None when the response never reaches 90 % within the hold;
* overshoot: 100 max(0, max n - 1) percent;
* steady-state error: r minus the mean of y over the last `settle_fraction` of the hold (rad,
  signed: positive = the response stays short of the target).

The step's start is the vehicle time the behaviour first commanded it, so link delay and the
autopilot's command latency are part of the rise time, as they are for a guidance law.
The first step's setpoint streams from the GUIDED request on (gcs.pipeline), but the holds are
timed from the first tick the HEARTBEAT shows GUIDED, so a lost or late mode request does not
shorten the first step.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any, Literal

import numpy as np

from gcs.behaviours.interface import BehaviourInputs
from gcs.config_schema import GcsConfig
from guidance.messages import AttitudeSetpoint

Axis = Literal["roll", "pitch"]
MIN_STEP_RAD = math.radians(0.5)
"""A change of target below this is a hold, not a step: no metrics for that axis."""


@dataclass(frozen=True)
class SetpointStep:
    """One scripted setpoint held for hold_s seconds of vehicle time."""

    roll_rad: float
    pitch_rad: float
    hold_s: float

    def __post_init__(self) -> None:
        for name in ("roll_rad", "pitch_rad", "hold_s"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"SetpointStep.{name} must be finite, got {getattr(self, name)}")
        if abs(self.roll_rad) >= math.pi / 2 or abs(self.pitch_rad) >= math.pi / 2:
            raise ValueError("SetpointStep roll and pitch must lie within +-90 deg")
        if self.hold_s <= 0.0:
            raise ValueError(f"SetpointStep.hold_s must be > 0, got {self.hold_s}")


def parse_steps(text: str) -> tuple[SetpointStep, ...]:
    """Steps from ``"ROLL_DEG,PITCH_DEG,HOLD_S;..."`` (e.g. ``"20,0,5;-20,0,5;0,5,4"``);
    ValueError naming the bad step."""
    steps: list[SetpointStep] = []
    parts = [p.strip() for p in text.split(";") if p.strip()]
    if not parts:
        raise ValueError("steps: expected ROLL_DEG,PITCH_DEG,HOLD_S;... , got nothing")
    for i, part in enumerate(parts):
        fields = [f.strip() for f in part.split(",")]
        if len(fields) != 3:
            raise ValueError(f"steps[{i}] {part!r}: expected ROLL_DEG,PITCH_DEG,HOLD_S")
        try:
            roll_deg, pitch_deg, hold_s = (float(f) for f in fields)
        except ValueError:
            raise ValueError(f"steps[{i}] {part!r}: not three numbers") from None
        try:
            steps.append(SetpointStep(math.radians(roll_deg), math.radians(pitch_deg), hold_s))
        except ValueError as exc:
            raise ValueError(f"steps[{i}] {part!r}: {exc}") from None
    return tuple(steps)


@dataclass(frozen=True)
class StepMetrics:
    """The response of one axis to one step (angles in rad, times in vehicle seconds)."""

    index: int
    axis: Axis
    start_time_s: float
    initial_rad: float
    target_rad: float
    rise_time_s: float | None
    overshoot_pct: float
    steady_state_error_rad: float | None
    samples: int


def _first_crossing(t: np.ndarray, n: np.ndarray, level: float) -> float | None:
    above = np.nonzero(n >= level)[0]
    if len(above) == 0:
        return None
    k = int(above[0])
    if k == 0:
        return float(t[0])
    # Linear interpolation between the last sample below the level and the first above it.
    frac = (level - n[k - 1]) / (n[k] - n[k - 1])
    return float(t[k - 1] + frac * (t[k] - t[k - 1]))


def step_metrics(times_s: np.ndarray, values_rad: np.ndarray, *, index: int, axis: Axis,
                 start_time_s: float, end_time_s: float, initial_rad: float,
                 target_rad: float, settle_fraction: float = 0.25) -> StepMetrics:
    """Rise time (10-90 %), overshoot and steady-state error of samples (t, y) of one step
    from `initial_rad` to `target_rad` held over [start_time_s, end_time_s) (module docstring).
    ValueError for an empty step, non-finite samples or unsorted times."""
    t = np.asarray(times_s, dtype=float)
    y = np.asarray(values_rad, dtype=float)
    if t.shape != y.shape or t.ndim != 1:
        raise ValueError(f"step_metrics: times and values must be equal 1-D arrays, got "
                         f"{t.shape} and {y.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(y))):
        raise ValueError("step_metrics: samples must be finite")
    if np.any(np.diff(t) < 0):
        raise ValueError("step_metrics: sample times must not decrease")
    if not end_time_s > start_time_s:
        raise ValueError(f"step_metrics: empty step [{start_time_s}, {end_time_s})")
    if not 0.0 < settle_fraction <= 1.0:
        raise ValueError(f"settle_fraction must be in (0, 1], got {settle_fraction}")
    delta = target_rad - initial_rad
    if abs(delta) < 1e-12:
        raise ValueError("step_metrics: target equals the initial value, not a step")
    inside = (t >= start_time_s) & (t < end_time_s)
    t, y = t[inside], y[inside]
    rise: float | None = None
    overshoot = 0.0
    sse: float | None = None
    if len(t):
        n = (y - initial_rad) / delta
        t10, t90 = _first_crossing(t, n, 0.1), _first_crossing(t, n, 0.9)
        if t10 is not None and t90 is not None:
            rise = t90 - t10
        overshoot = 100.0 * max(0.0, float(n.max()) - 1.0)
        settle_from = end_time_s - settle_fraction * (end_time_s - start_time_s)
        tail = y[t >= settle_from]
        if len(tail):
            sse = float(target_rad - tail.mean())
    return StepMetrics(index, axis, start_time_s, initial_rad, target_rad, rise, overshoot,
                       sse, len(t))


class StepResponseBehaviour:
    """Flies the steps in order from `start_s` (vehicle clock), then hands back."""

    name = "step_response"

    def __init__(self, steps: tuple[SetpointStep, ...], start_s: float = 0.0,
                 settle_fraction: float = 0.25) -> None:
        if not steps:
            raise ValueError("step_response needs at least one step ([[gcs.steps]] or --steps)")
        if not (math.isfinite(start_s) and start_s >= 0.0):
            raise ValueError(f"step_response start_s must be >= 0, got {start_s}")
        if not 0.0 < settle_fraction <= 1.0:
            raise ValueError(f"settle_fraction must be in (0, 1], got {settle_fraction}")
        self.steps = steps
        self.start_s = start_s
        self.settle_fraction = settle_fraction
        self.metrics: list[StepMetrics] = []
        self.finished = False
        self.ended_by: str | None = None
        self._t0: float | None = None
        self._current = -1
        self._step_start_s = 0.0
        self._initial = (0.0, 0.0)
        self._previous_target: tuple[float, float] | None = None
        self._target = (0.0, 0.0)
        self._times: list[float] = []
        self._rolls: list[float] = []
        self._pitches: list[float] = []
        self._last_sample_ms = -1
        self._ends = np.cumsum([s.hold_s for s in steps])

    @classmethod
    def from_config(cls, config: GcsConfig) -> StepResponseBehaviour:
        """From ``[gcs]``: steps from ``[[gcs.steps]]``, gain ``settle_fraction`` optional."""
        unknown = sorted(set(config.gains) - {"settle_fraction"})
        if unknown:
            raise ValueError(f"gcs.gains.{unknown[0]}: unknown gain for step_response "
                             f"(known: settle_fraction)")
        steps = tuple(SetpointStep(math.radians(s.roll_deg), math.radians(s.pitch_deg),
                                   s.hold_s) for s in config.steps)
        return cls(steps, config.start_s, config.gains.get("settle_fraction", 0.25))

    # -- Behaviour protocol ---------------------------------------------------------------

    def wants_command(self, state: BehaviourInputs) -> bool:
        return not self.finished and state.time_s >= self.start_s

    def step(self, inputs: BehaviourInputs) -> AttitudeSetpoint | None:
        if self.finished:
            return None
        t = inputs.time_s
        self._record(inputs)
        if self._t0 is None:
            if self._current < 0:
                self._open_step(0, t, inputs)
            mode = inputs.telemetry.mode_name
            if mode is not None and mode != "GUIDED":
                # Stepped from the GUIDED request on (gcs.pipeline streams before the
                # HEARTBEAT confirms it); the holds are timed from the confirmed GUIDED, so a
                # lost or late request does not eat into the first step.
                return AttitudeSetpoint(self._target[0], self._target[1], t)
            self._t0 = t
        k = int(np.searchsorted(self._ends, t - self._t0, side="right"))
        if k != self._current:
            self._close_step(t)
            if k >= len(self.steps):
                self.finished = True
                self.ended_by = "done"
                return None
            self._open_step(k, t, inputs)
        return AttitudeSetpoint(self._target[0], self._target[1], t)

    def hand_back(self, inputs: BehaviourInputs, reason: str) -> None:
        if not self.finished:
            self._record(inputs)
            self._close_step(inputs.time_s)
            self.finished = True
            self.ended_by = reason

    def report(self) -> dict[str, object]:
        return {"ended_by": self.ended_by, "steps_flown": len({m.index for m in self.metrics}),
                "steps": [asdict(m) for m in self.metrics]}

    # -- internals ------------------------------------------------------------------------

    def _record(self, inputs: BehaviourInputs) -> None:
        att = inputs.telemetry.attitude
        if att is not None and att.time_boot_ms > self._last_sample_ms:
            self._last_sample_ms = att.time_boot_ms
            self._times.append(att.time_boot_ms / 1000.0)
            self._rolls.append(att.roll_rad)
            self._pitches.append(att.pitch_rad)

    def _open_step(self, k: int, t: float, inputs: BehaviourInputs) -> None:
        step = self.steps[k]
        lim = inputs.limits
        self._current = k
        self._step_start_s = t
        self._previous_target = None if k == 0 else self._target
        self._target = (min(max(step.roll_rad, -lim.roll_max_rad), lim.roll_max_rad),
                        min(max(step.pitch_rad, lim.pitch_min_rad), lim.pitch_max_rad))
        att = inputs.telemetry.attitude
        self._initial = (0.0, 0.0) if att is None else (att.roll_rad, att.pitch_rad)
        # Samples before this step are of no further use.
        keep = [i for i, ts in enumerate(self._times) if ts >= t - 1.0]
        self._times = [self._times[i] for i in keep]
        self._rolls = [self._rolls[i] for i in keep]
        self._pitches = [self._pitches[i] for i in keep]

    def _close_step(self, t_end: float) -> None:
        if self._current < 0 or t_end <= self._step_start_s:
            return
        times = np.array(self._times)
        reference = self._previous_target or self._initial
        for axis, values, initial, target, ref in (
                ("roll", self._rolls, self._initial[0], self._target[0], reference[0]),
                ("pitch", self._pitches, self._initial[1], self._target[1], reference[1])):
            if abs(target - ref) < MIN_STEP_RAD or abs(target - initial) < 1e-9:
                continue
            self.metrics.append(step_metrics(
                times, np.array(values), index=self._current, axis=axis,  # type: ignore[arg-type]
                start_time_s=self._step_start_s, end_time_s=t_end, initial_rad=initial,
                target_rad=target, settle_fraction=self.settle_fraction))


def step_summary_lines(behaviour_report: Mapping[str, Any]) -> list[str]:
    """One line per step of a step_response report (`StepResponse.report`): rise time,
    overshoot and hold (steady-state) error, in degrees; [] for another behaviour's report."""
    lines = []
    for m in behaviour_report.get("steps", []):
        rise = "-" if m["rise_time_s"] is None else f"{m['rise_time_s']:.2f} s"
        sse = ("-" if m["steady_state_error_rad"] is None
               else f"{math.degrees(m['steady_state_error_rad']):+.2f} deg")
        lines.append(f"  step {m['index']} {m['axis']}: {math.degrees(m['initial_rad']):+.1f} -> "
                     f"{math.degrees(m['target_rad']):+.1f} deg, rise {rise}, overshoot "
                     f"{m['overshoot_pct']:.1f} %, steady-state error {sse}")
    return lines
