"""The step-response behaviour and its metrics, checked against closed-form responses."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.behaviours import BehaviourInputs, create_behaviour
from gcs.behaviours.step_response import (
    SetpointStep,
    StepResponseBehaviour,
    parse_steps,
    step_metrics,
)
from gcs.config_schema import GcsConfig, GcsStepConfig
from gcs.link import AttitudeLimits
from gcs.vehicle_state import AttitudeSample, Telemetry

LIMITS = AttitudeLimits(math.radians(45.0), math.radians(20.0), math.radians(-25.0))


def first_order(t: np.ndarray, tau: float, y0: float, r: float) -> np.ndarray:
    return r + (y0 - r) * np.exp(-t / tau)


def second_order(t: np.ndarray, zeta: float, wn: float) -> np.ndarray:
    """Unit step response of wn^2 / (s^2 + 2 zeta wn s + wn^2), 0 < zeta < 1."""
    wd = wn * math.sqrt(1 - zeta**2)
    phase = math.acos(zeta)
    return 1 - np.exp(-zeta * wn * t) * np.sin(wd * t + phase) / math.sqrt(1 - zeta**2)


@pytest.mark.parametrize("tau", [0.1, 0.35, 1.2])
def test_rise_time_of_a_first_order_lag_is_tau_ln9(tau: float) -> None:
    t = np.linspace(0.0, 10 * tau, 20001)
    m = step_metrics(t, first_order(t, tau, 0.0, 0.3), index=0, axis="roll", start_time_s=0.0,
                     end_time_s=10 * tau + 1e-9, initial_rad=0.0, target_rad=0.3)
    assert m.rise_time_s == pytest.approx(tau * math.log(9.0), rel=1e-4)
    assert m.overshoot_pct == 0.0
    assert m.steady_state_error_rad == pytest.approx(0.0, abs=1e-3 * 0.3)


@pytest.mark.parametrize("zeta", [0.2, 0.5, 0.7])
def test_overshoot_of_a_second_order_system_matches_the_closed_form(zeta: float) -> None:
    t = np.linspace(0.0, 20.0, 40001)
    m = step_metrics(t, 0.25 * second_order(t, zeta, 3.0), index=0, axis="pitch",
                     start_time_s=0.0, end_time_s=20.0, initial_rad=0.0, target_rad=0.25)
    expected = 100.0 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2))
    assert m.overshoot_pct == pytest.approx(expected, rel=1e-3)


def test_steady_state_error_is_the_gap_left_at_the_end_of_the_hold() -> None:
    t = np.linspace(0.0, 8.0, 801)
    y = first_order(t, 0.2, 0.0, 0.9 * 0.4)  # settles at 90 % of the target
    m = step_metrics(t, y, index=0, axis="roll", start_time_s=0.0, end_time_s=8.0,
                     initial_rad=0.0, target_rad=0.4)
    assert m.steady_state_error_rad == pytest.approx(0.04, rel=1e-6)


def test_a_response_that_never_reaches_90_percent_has_no_rise_time() -> None:
    t = np.linspace(0.0, 5.0, 501)
    m = step_metrics(t, first_order(t, 0.3, 0.0, 0.5 * 0.2), index=1, axis="roll",
                     start_time_s=0.0, end_time_s=5.0, initial_rad=0.0, target_rad=0.2)
    assert m.rise_time_s is None


@settings(max_examples=60, deadline=None)
@given(tau=st.floats(0.05, 2.0), y0=st.floats(-0.5, 0.5), delta=st.floats(0.05, 0.8),
       sign=st.sampled_from([-1.0, 1.0]), shift=st.floats(0.0, 1000.0))
def test_metrics_do_not_depend_on_direction_size_or_start_of_the_step(
        tau: float, y0: float, delta: float, sign: float, shift: float) -> None:
    t = np.linspace(0.0, 8 * tau, 4001)
    r = y0 + sign * delta
    a = step_metrics(t + shift, first_order(t, tau, y0, r), index=0, axis="roll",
                     start_time_s=shift, end_time_s=shift + 8 * tau + 1e-9, initial_rad=y0,
                     target_rad=r)
    assert a.rise_time_s == pytest.approx(tau * math.log(9.0), rel=2e-3)
    assert a.overshoot_pct == pytest.approx(0.0, abs=1e-9)
    assert abs(a.steady_state_error_rad or 0.0) <= 0.01 * delta


def test_bad_samples_are_refused() -> None:
    t = np.array([0.0, 1.0, 0.5])
    with pytest.raises(ValueError, match="must not decrease"):
        step_metrics(t, np.zeros(3), index=0, axis="roll", start_time_s=0.0, end_time_s=2.0,
                     initial_rad=0.0, target_rad=0.1)
    with pytest.raises(ValueError, match="finite"):
        step_metrics(np.arange(3.0), np.array([0.0, math.nan, 0.0]), index=0, axis="roll",
                     start_time_s=0.0, end_time_s=2.0, initial_rad=0.0, target_rad=0.1)


def test_parse_steps_reads_degrees_and_names_a_bad_step() -> None:
    steps = parse_steps("20,0,5; -20, 0, 5;0,5,4")
    assert steps[1] == SetpointStep(math.radians(-20.0), 0.0, 5.0)
    assert len(steps) == 3
    with pytest.raises(ValueError, match=r"steps\[1\]"):
        parse_steps("20,0,5;20,0")
    with pytest.raises(ValueError, match=r"steps\[0\].*hold_s"):
        parse_steps("20,0,0")


def _inputs(t: float, roll: float, pitch: float) -> BehaviourInputs:
    att = AttitudeSample(round(t * 1000), roll, pitch, 0.0, 0.0, 0.0, 0.0)
    return BehaviourInputs(t, Telemetry(1, att.time_boot_ms, attitude=att), None, LIMITS)


def test_behaviour_flies_the_sequence_then_hands_back_with_metrics() -> None:
    """A first-order attitude loop (tau 0.25 s) driven at 25 Hz: the reported rise times are
    the plant's tau ln 9 within the sample spacing, and the roll target is clamped."""
    config = GcsConfig(behaviour="step_response", start_s=1.0,
                       steps=[GcsStepConfig(hold_s=3.0, roll_deg=30.0),
                              GcsStepConfig(hold_s=3.0, roll_deg=60.0, pitch_deg=5.0)])
    behaviour = create_behaviour(config)
    assert isinstance(behaviour, StepResponseBehaviour)
    dt, tau = 0.04, 0.25
    roll = pitch = 0.0
    t = 0.0
    commanded = None
    while t < 10.0:
        inputs = _inputs(t, roll, pitch)
        if behaviour.wants_command(inputs):
            sp = behaviour.step(inputs)
            commanded = None if sp is None else (sp.roll_rad, sp.pitch_rad)
        if commanded is not None:
            a = 1 - math.exp(-dt / tau)
            roll += a * (commanded[0] - roll)
            pitch += a * (commanded[1] - pitch)
        t = round(t + dt, 6)
    assert behaviour.finished and behaviour.ended_by == "done"
    report = behaviour.report()
    steps = report["steps"]
    assert isinstance(steps, list)
    by_key = {(m["index"], m["axis"]): m for m in steps}
    assert set(by_key) == {(0, "roll"), (1, "roll"), (1, "pitch")}
    assert by_key[(1, "roll")]["target_rad"] == pytest.approx(LIMITS.roll_max_rad)
    for m in by_key.values():
        assert m["rise_time_s"] == pytest.approx(tau * math.log(9.0), abs=2 * dt)
        assert abs(m["steady_state_error_rad"]) < 1e-3


def test_unknown_gain_is_refused_by_name() -> None:
    with pytest.raises(ValueError, match=r"gcs\.gains\.settle"):
        create_behaviour(GcsConfig(behaviour="step_response", gains={"settle": 0.1},
                                   steps=[GcsStepConfig(hold_s=1.0)]))
    with pytest.raises(ValueError, match="did you mean 'step_response'"):
        create_behaviour(GcsConfig(behaviour="step_responce"))
