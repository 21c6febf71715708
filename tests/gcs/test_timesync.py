"""TIMESYNC clock mapping: recovers an affine vehicle clock, robust to slow exchanges."""

from __future__ import annotations

import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.timesync import ClockSync, TimeSyncConfig


def exchange(sync: ClockSync, t0: float, offset: float, rate: float, up: float,
             down: float) -> None:
    """One exchange against a vehicle clock offset + rate * local, with one-way delays."""
    sync.add_exchange(t0, offset + rate * (t0 + up), t0 + up + down)


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, 1e5), st.floats(0.2, 20.0), st.floats(0.0, 0.05))
def test_symmetric_delays_recover_the_affine_clock_exactly(offset: float, rate: float,
                                                           delay: float) -> None:
    sync = ClockSync()
    for k in range(8):
        exchange(sync, 100.0 + 0.5 * k, offset, rate, delay, delay)
    clock = sync.clock_map
    assert clock is not None
    assert clock.rate == pytest.approx(rate, rel=1e-9)
    for local in (100.0, 250.0):
        assert clock.vehicle_s(local) == pytest.approx(offset + rate * local, abs=1e-6 * rate)
        assert clock.local_s(clock.vehicle_s(local)) == pytest.approx(local, abs=1e-9)


def test_error_bounded_by_half_round_trip_with_asymmetric_delay() -> None:
    rng = random.Random(2)
    sync = ClockSync(TimeSyncConfig(rtt_slack_s=0.002))
    rate = 5.0
    for k in range(16):
        up, down = rng.uniform(0.0, 0.004), rng.uniform(0.0, 0.004)
        if k % 4 == 0:
            up += 0.3  # a stalled exchange, ignored by the round-trip filter
        exchange(sync, 10.0 + 0.25 * k, 7.0, rate, up, down)
    clock = sync.clock_map
    assert clock is not None and clock.best_rtt_s < 0.008
    error_s = abs(clock.local_s(7.0 + rate * 12.0) - 12.0)
    assert error_s <= 0.5 * (clock.best_rtt_s + 0.002) + 1e-9


def test_single_exchange_assumes_the_nominal_rate() -> None:
    sync = ClockSync(TimeSyncConfig(nominal_rate=2.0))
    exchange(sync, 5.0, 1.0, 2.0, 0.01, 0.01)
    clock = sync.clock_map
    assert clock is not None and clock.rate == 2.0
    assert clock.local_s_from_time_boot_ms(round((1.0 + 2.0 * 6.0) * 1000)) == pytest.approx(6.0)


def test_vehicle_reboot_restarts_the_fit() -> None:
    sync = ClockSync()
    for k in range(5):
        exchange(sync, float(k), 1000.0, 1.0, 0.001, 0.001)
    exchange(sync, 6.0, -5.5, 1.0, 0.001, 0.001)  # clock now reads ~0.5 s: rebooted
    clock = sync.clock_map
    assert clock is not None and clock.epoch == 1 and clock.samples == 1
    assert clock.vehicle_s(6.001) == pytest.approx(0.501)


def test_impossible_exchanges_are_rejected() -> None:
    sync = ClockSync()
    assert not sync.add_exchange(2.0, 1.0, 1.0)
    assert not sync.add_exchange(1.0, float("nan"), 2.0)
    assert sync.rejected == 2 and sync.clock_map is None


def test_bad_config_refused() -> None:
    with pytest.raises(ValueError, match="window"):
        TimeSyncConfig(window=1)
    with pytest.raises(ValueError, match="nominal_rate"):
        TimeSyncConfig(nominal_rate=0.0)
