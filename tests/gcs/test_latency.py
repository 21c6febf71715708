"""The loop-latency tracker: which frames close a loop, and the percentiles."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.latency import LatencyTracker, percentiles_ms


def test_percentiles_match_numpy_in_milliseconds() -> None:
    rng = np.random.default_rng(4)
    samples = list(rng.exponential(0.01, 1000))
    got = percentiles_ms(samples)
    for level in (50, 90, 99):
        assert got[f"p{level}"] == pytest.approx(np.percentile(samples, level) * 1e3)
    assert percentiles_ms([]) == {"p50": None, "p90": None, "p99": None}


def test_only_the_newest_frame_waiting_closes_the_loop() -> None:
    tracker = LatencyTracker()
    tracker.frame_received(10.0, captured_s=9.7)
    tracker.frame_received(10.1, captured_s=9.8)  # replaces the first: it never got a setpoint
    tracker.setpoint_sent(10.104)
    tracker.setpoint_sent(10.2)  # no frame waiting: no sample
    tracker.frame_received(11.0)
    tracker.frame_unused()
    tracker.setpoint_sent(11.5)
    s = tracker.summary()
    assert s.loops_closed == 1 and s.frames_without_setpoint == 2
    assert s.received_to_sent_ms["p50"] == pytest.approx(4.0)
    assert s.capture_to_sent_ms["p50"] == pytest.approx(304.0)
    assert s.capture_to_received_ms["p99"] == pytest.approx(300.0)
