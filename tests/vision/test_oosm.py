"""OOSM-EKF: a delayed measurement gives exactly the undelayed filter's estimate (seed Alg. 4,
generalised to timestamps, variable delay and out-of-order arrival), plus its bookkeeping."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vision.messages import BearingMeasurement, InertialSample
from vision.oosm import OosmConfig, OosmEkf, Outcome
from vision.range_bearing_ekf import RangeBearingEkf, RelativeModel

DT = 1 / 30
EKF = RangeBearingEkf(RelativeModel(object_radius_m=2.0))


def scenario(seed: int, n_steps: int = 90) -> tuple[list[InertialSample], list[BearingMeasurement]]:
    """Inertial samples at 30 Hz with a gentle weave; camera frames captured between them."""
    rng = np.random.default_rng(seed)
    samples, psi = [], 0.0
    for k in range(n_steps):
        u = InertialSample(k * DT, 13.0 + 0.3 * math.sin(0.4 * k * DT),
                           0.15 * math.sin(0.9 * k * DT), heading_rad=psi)
        samples.append(u)
        psi += DT * u.turn_rate_radps
    obj, pos = np.array([70.0, 8.0]), np.zeros(2)
    meas = []
    for k in range(1, n_steps - 1):
        t = k * DT + 0.37 * DT
        u = samples[k]
        pos = pos + DT * u.airspeed_mps * np.array([math.cos(u.heading_rad),
                                                    math.sin(u.heading_rad)])
        d = obj - pos
        eta = math.remainder(math.atan2(d[1], d[0]) - u.heading_rad, 2 * math.pi)
        meas.append(BearingMeasurement(
            t, eta + rng.normal(0, 0.003), 0.003,
            bearing_rate_radps=u.airspeed_mps / np.hypot(*d) * math.sin(eta)
            - u.turn_rate_radps + rng.normal(0, 0.01),
            bearing_rate_std_radps=0.01,
            size_rad=2 * math.asin(2.0 / np.hypot(*d)) + rng.normal(0, 0.002),
            size_std_rad=0.002,
        ))
    return samples, meas


def interval_inputs(samples: list[InertialSample]) -> list[InertialSample]:
    """Seed Alg. 3: S_k drives the interval ending at t_k; turn rate from the heading change."""
    out = [samples[0]]
    for prev, cur in itertools.pairwise(samples):
        rate = math.remainder(cur.heading_rad - prev.heading_rad, 2 * math.pi) / (
            cur.time_s - prev.time_s
        )
        out.append(replace(cur, heading_rate_radps=rate))
    return out


def reference(
    samples: list[InertialSample], init: BearingMeasurement, meas: list[BearingMeasurement],
    t_end: float,
) -> tuple[np.ndarray, np.ndarray]:
    """An independent undelayed EKF: events in time order, camera before inertial at ties."""
    inputs = interval_inputs(samples)
    t0 = init.capture_time_s
    events = [(s.time_s, 1, i) for i, s in enumerate(samples) if t0 < s.time_s <= t_end]
    events += [(m.capture_time_s, 0, i) for i, m in enumerate(meas)
               if t0 < m.capture_time_s <= t_end]
    x, p = EKF.initial_state([init])
    now = t0
    for t, kind, i in sorted(events):
        later = [k for k, s in enumerate(samples) if s.time_s >= t]
        u = inputs[later[0]] if later else inputs[-1]
        x, p = EKF.predict(x, p, u, t - now)
        now = t
        if kind == 0:
            res = EKF.update(x, p, meas[i], u)
            x, p = res.x, res.P
    return x, p


def run_delayed(
    samples: list[InertialSample], init: BearingMeasurement, meas: list[BearingMeasurement],
    arrival: list[float], window: int = 40,
) -> list[tuple[float, np.ndarray, np.ndarray, list[int], int]]:
    """Feed the OOSM-EKF: each measurement after the last inertial sample before its arrival.

    Returns (time, x, P, indices of measurements fused so far, samples received so far)
    after every inertial sample.
    """
    f = OosmEkf(EKF, OosmConfig(window_samples=window, lost_after_s=5.0,
                                max_abs_bearing_rad=1.0))
    f.add_inertial(samples[0])
    assert f.add_measurement(init) is Outcome.INITIALISED
    order = sorted(range(len(meas)), key=lambda i: (arrival[i], i))
    out, delivered, j = [], [], 0
    for n_received, s in enumerate(samples[1:], start=2):
        f.add_inertial(s)
        while j < len(order) and arrival[order[j]] < s.time_s + DT:
            outcome = f.add_measurement(meas[order[j]])
            assert outcome in (Outcome.FUSED, Outcome.GATED)
            delivered.append(order[j])
            j += 1
        state, now = f.state, f.time_s
        assert state is not None and now is not None
        out.append((now, state[0], state[1], sorted(delivered), n_received))
    return out


def check_equal_to_reference(samples, meas, arrival, stride: int = 7) -> None:  # type: ignore[no-untyped-def]
    init = BearingMeasurement(0.2 * DT, meas[0].bearing_rad, 0.003, size_rad=meas[0].size_rad,
                              size_std_rad=0.002)
    history = run_delayed(samples, init, meas, arrival)
    for t, x, p, fused, n in history[::stride] + history[-1:]:
        xr, pr = reference(samples[:n], init, [meas[i] for i in fused], t)
        np.testing.assert_allclose(x, xr, rtol=0, atol=1e-9)
        np.testing.assert_allclose(p, pr, rtol=0, atol=1e-9)


def test_fixed_delay_equals_undelayed_filter() -> None:
    samples, meas = scenario(1)
    arrival = [m.capture_time_s + 0.33 for m in meas]
    check_equal_to_reference(samples, meas, arrival)


def test_variable_delay_equals_undelayed_filter() -> None:
    samples, meas = scenario(2)
    rng = np.random.default_rng(7)
    arrival = [m.capture_time_s + rng.uniform(0.02, 0.9) for m in meas]
    check_equal_to_reference(samples, meas, arrival)


def test_out_of_order_arrival_equals_undelayed_filter() -> None:
    samples, meas = scenario(3)
    # Blocks of five frames arrive newest first, each block 0.2 s after its last capture.
    arrival = [0.0] * len(meas)
    for start in range(0, len(meas), 5):
        block = list(range(start, min(start + 5, len(meas))))
        last = meas[block[-1]].capture_time_s
        for rank, i in enumerate(reversed(block)):
            arrival[i] = last + 0.2 + 1e-4 * rank
    check_equal_to_reference(samples, meas, arrival)


@settings(max_examples=15, deadline=None)
@given(st.lists(st.floats(0.0, 1.0), min_size=88, max_size=88), st.integers(0, 1000))
def test_any_delays_within_window_equal_undelayed_filter(delays: list[float], seed: int) -> None:
    samples, meas = scenario(seed)
    arrival = [m.capture_time_s + d for m, d in zip(meas, delays, strict=True)]
    check_equal_to_reference(samples, meas, arrival, stride=29)


def test_seed_algorithm_4_fixed_integer_delay_is_the_special_case() -> None:
    """d = 10 samples, camera exactly on the inertial clock: Alg. 4's situation."""
    samples, meas = scenario(4)
    on_clock = [BearingMeasurement(round(m.capture_time_s / DT) * DT, m.bearing_rad, 0.003,
                                   bearing_rate_radps=m.bearing_rate_radps,
                                   bearing_rate_std_radps=0.01)
                for m in meas]
    check_equal_to_reference(samples, on_clock, [m.capture_time_s + 10 * DT for m in on_clock])


def test_measurement_older_than_window_is_discarded_and_counted() -> None:
    samples, meas = scenario(5)
    f = OosmEkf(EKF, OosmConfig(window_samples=10, lost_after_s=5.0, max_abs_bearing_rad=1.0))
    for s in samples[:3]:
        f.add_inertial(s)
    assert f.add_measurement(meas[0]) is Outcome.INITIALISED
    for s in samples[3:40]:
        f.add_inertial(s)
    before = f.state
    assert f.add_measurement(meas[5]) is Outcome.TOO_OLD  # 1.1 s old, window is 0.33 s
    after = f.state
    assert before is not None and after is not None
    np.testing.assert_array_equal(before[0], after[0])
    np.testing.assert_array_equal(before[1], after[1])
    assert f.stats["too_old"] == 1


def test_future_capture_time_is_rejected_and_counted() -> None:
    samples, _meas = scenario(6)
    f = OosmEkf(EKF, OosmConfig(max_future_s=0.1))
    f.add_inertial(samples[0])
    future = BearingMeasurement(5.0, 0.1, 0.003)
    assert f.add_measurement(future) is Outcome.FUTURE
    assert f.stats["future"] == 1 and not f.initialised


def test_measurement_slightly_ahead_of_inertial_is_fused_then_sample_replayed_in_order() -> None:
    samples, meas = scenario(7)
    init = BearingMeasurement(0.5 * DT, meas[0].bearing_rad, 0.003)
    f = OosmEkf(EKF, OosmConfig(window_samples=20, lost_after_s=5.0))
    f.add_inertial(samples[0])
    f.add_measurement(init)
    f.add_inertial(samples[1])
    ahead = BearingMeasurement(samples[1].time_s + 1.5 * DT, meas[2].bearing_rad, 0.003)
    assert f.add_measurement(ahead) is Outcome.FUSED
    f.add_inertial(samples[2])  # earlier than the fused measurement: replayed in time order
    f.add_inertial(samples[3])
    xr, pr = reference(samples[:4], init, [ahead], samples[3].time_s)
    state = f.state
    assert state is not None
    np.testing.assert_allclose(state[0], xr, atol=1e-9)
    np.testing.assert_allclose(state[1], pr, atol=1e-9)


def test_backwards_inertial_time_is_rejected_and_counted() -> None:
    samples, _ = scenario(8)
    f = OosmEkf(EKF)
    assert f.add_inertial(samples[3]) is Outcome.ACCEPTED
    assert f.add_inertial(samples[2]) is Outcome.BACKWARDS
    assert f.add_inertial(samples[3]) is Outcome.BACKWARDS
    assert f.stats["backwards"] == 2


def test_outlier_is_gated_in_the_oosm_filter_and_equality_still_holds() -> None:
    samples, meas = scenario(9)
    meas[20] = BearingMeasurement(meas[20].capture_time_s, meas[20].bearing_rad + 0.3, 0.003)
    arrival = [m.capture_time_s + 0.25 for m in meas]
    init = BearingMeasurement(0.2 * DT, meas[0].bearing_rad, 0.003, size_rad=meas[0].size_rad,
                              size_std_rad=0.002)
    f = OosmEkf(EKF, OosmConfig(window_samples=40, lost_after_s=5.0, max_abs_bearing_rad=1.0))
    f.add_inertial(samples[0])
    f.add_measurement(init)
    outcomes = {}
    j = 0
    for s in samples[1:]:
        f.add_inertial(s)
        while j < len(meas) and arrival[j] < s.time_s + DT:
            outcomes[j] = f.add_measurement(meas[j])
            j += 1
    assert outcomes[20] is Outcome.GATED
    assert sum(o is Outcome.FUSED for o in outcomes.values()) >= len(outcomes) - 3
    xr, pr = reference(samples, init, meas[:j], samples[-1].time_s)
    state = f.state
    assert state is not None
    np.testing.assert_allclose(state[0], xr, atol=1e-9)
    np.testing.assert_allclose(state[1], pr, atol=1e-9)


def test_initialises_from_first_detection_with_range_from_known_size() -> None:
    samples, meas = scenario(10)
    f = OosmEkf(EKF)
    assert f.estimate() is None
    f.add_inertial(samples[0])
    f.add_inertial(samples[1])
    f.add_inertial(samples[2])
    assert f.add_measurement(meas[0]) is Outcome.INITIALISED  # captured before samples[2]
    est = f.estimate()
    assert est is not None
    assert est.time_s == samples[2].time_s
    assert est.range_m == pytest.approx(70.0, rel=0.15)


def test_an_edge_bearing_does_not_start_a_track_and_is_fused_once_one_exists() -> None:
    samples, meas = scenario(10)
    f = OosmEkf(EKF)
    for s in samples[:3]:
        f.add_inertial(s)
    edge = replace(meas[0], size_rad=None, edge_sign=1)
    assert f.add_measurement(edge) is Outcome.EDGE_ONLY
    assert f.estimate() is None and f.stats["edge_only"] == 1
    assert f.add_measurement(meas[1]) is Outcome.INITIALISED
    est = f.estimate()
    assert est is not None
    later = replace(meas[2], size_rad=None, edge_sign=1, bearing_rad=est.bearing_rad
                                + math.asin(2.0 / est.range_m))
    f.add_inertial(samples[3])
    assert f.add_measurement(later) is Outcome.FUSED


def test_two_obstacle_filter_waits_for_both_objects_of_the_first_frame() -> None:
    f = OosmEkf(RangeBearingEkf(RelativeModel(n_objects=2)))
    f.add_inertial(InertialSample(0.0, 13.0, 0.0))
    assert f.add_measurement(BearingMeasurement(0.01, -0.2, 0.003, object_index=0)) is (
        Outcome.PENDING_INIT
    )
    assert f.add_measurement(BearingMeasurement(0.01, 0.2, 0.003, object_index=1)) is (
        Outcome.INITIALISED
    )
    right = f.estimate(1)
    assert right is not None and right.bearing_rad == pytest.approx(0.2)


def test_track_is_lost_when_measurements_stop_and_reinitialises_later() -> None:
    samples, meas = scenario(11)
    f = OosmEkf(EKF, OosmConfig(lost_after_s=0.5))
    f.add_inertial(samples[0])
    f.add_measurement(BearingMeasurement(0.01, 0.1, 0.003))
    assert f.initialised
    for s in samples[1:25]:
        f.add_inertial(s)
    assert not f.initialised and f.stats["tracks_lost"] == 1
    assert f.add_measurement(BearingMeasurement(0.1, 0.1, 0.003)) is Outcome.TOO_OLD
    assert f.add_measurement(meas[24]) is Outcome.INITIALISED


def test_track_is_lost_when_bearing_leaves_field_of_view() -> None:
    f = OosmEkf(EKF, OosmConfig(max_abs_bearing_rad=0.5, lost_after_s=10.0))
    f.add_inertial(InertialSample(0.0, 13.0, 0.0))
    f.add_measurement(BearingMeasurement(0.0, 0.45, 0.003, size_rad=0.2, size_std_rad=0.002))
    t = 0.0
    while f.initialised and t < 3.0:
        t += DT
        f.add_inertial(InertialSample(t, 13.0, 0.0))
    assert not f.initialised and f.stats["tracks_lost"] == 1


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(["imu", "cam"]), st.floats(-0.5, 3.0),
                          st.floats(-1.5, 1.5), st.floats(0.05, 0.7)), max_size=60))
def test_arbitrary_event_streams_never_produce_nan_or_crash(events) -> None:  # type: ignore[no-untyped-def]
    f = OosmEkf(EKF, OosmConfig(window_samples=12))
    for kind, t, value, roll in events:
        if kind == "imu":
            f.add_inertial(InertialSample(t, 13.0, roll))
        else:
            f.add_measurement(BearingMeasurement(t, value, 0.003, size_rad=0.05,
                                                 bearing_rate_radps=value / 10))
        est = f.estimate()
        if est is not None:
            assert math.isfinite(est.range_m) and math.isfinite(est.bearing_rad)
            assert np.all(np.isfinite(est.covariance))


def test_bad_object_index_is_a_value_error() -> None:
    f = OosmEkf(EKF)
    with pytest.raises(ValueError, match="object_index"):
        f.add_measurement(BearingMeasurement(0.0, 0.1, 0.01, object_index=3))


def test_two_obstacle_oosm_with_variable_delay_equals_undelayed_two_obstacle_filter() -> None:
    ekf2 = RangeBearingEkf(RelativeModel(n_objects=2))
    samples, meas = scenario(12)
    rng = np.random.default_rng(12)
    both = []
    for m in meas:
        both.append(replace(m, size_rad=None, object_index=0))
        both.append(replace(m, bearing_rad=m.bearing_rad + 0.2, size_rad=None,
                            capture_time_s=m.capture_time_s + 0.1 * DT, object_index=1))
    arrival = [m.capture_time_s + rng.uniform(0.0, 0.7) for m in both]
    inits = [BearingMeasurement(0.2 * DT, 0.1, 0.003, object_index=0),
             BearingMeasurement(0.2 * DT, 0.3, 0.003, object_index=1)]
    f = OosmEkf(ekf2, OosmConfig(window_samples=40, lost_after_s=5.0, max_abs_bearing_rad=1.0))
    f.add_inertial(samples[0])
    assert f.add_measurement(inits[0]) is Outcome.PENDING_INIT
    assert f.add_measurement(inits[1]) is Outcome.INITIALISED
    order = sorted(range(len(both)), key=lambda i: arrival[i])
    j = 0
    for s in samples[1:]:
        f.add_inertial(s)
        while j < len(order) and arrival[order[j]] < s.time_s + DT:
            f.add_measurement(both[order[j]])
            j += 1
    delivered = [both[i] for i in order[:j]]
    inputs = interval_inputs(samples)
    events = sorted([(s.time_s, 1, i) for i, s in enumerate(samples) if s.time_s > 0.2 * DT]
                    + [(m.capture_time_s, 0, i) for i, m in enumerate(delivered)])
    x, p = ekf2.initial_state(inits)
    now = 0.2 * DT
    for t, kind, i in events:
        later = [k for k, s in enumerate(samples) if s.time_s >= t]
        u = inputs[later[0]] if later else inputs[-1]
        x, p = ekf2.predict(x, p, u, t - now)
        now = t
        if kind == 0:
            res = ekf2.update(x, p, delivered[i], u)
            x, p = res.x, res.P
    state = f.state
    assert state is not None
    np.testing.assert_allclose(state[0], x, atol=1e-9)
    np.testing.assert_allclose(state[1], p, atol=1e-9)


def test_estimate_is_built_once_per_state_and_equals_the_state_arrays() -> None:
    samples, measurements = scenario(3)
    f = OosmEkf(EKF)
    for u in samples[:3]:
        f.add_inertial(u)
    assert f.add_measurement(measurements[0]) is Outcome.INITIALISED
    for u, z in zip(samples[3:20], measurements[2:], strict=False):
        f.add_inertial(u)
        f.add_measurement(z)
        est = f.estimate()
        assert est is not None and f.estimate() is est
        state = f.state
        assert state is not None
        x, p = state
        assert (est.range_m, est.bearing_rad) == (x[0], x[1])
        np.testing.assert_array_equal(est.covariance, p)
        with pytest.raises(ValueError, match="read-only"):
            est.covariance[0, 0] = 0.0
    before = f.estimate()
    f.add_inertial(samples[20])
    assert f.estimate() is not before
