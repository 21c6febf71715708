"""DelayLine: delivered delay, jitter distribution, loss rates, ordering, bandwidth, seeding."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sitl.link_model import DelayLine, LinkConfig


def _binomial_bounds(n: int, p: float, sigmas: float = 5.0) -> tuple[float, float]:
    """Count interval around n p that a correct binomial leaves with probability < 1e-6."""
    half = sigmas * math.sqrt(n * p * (1.0 - p))
    return n * p - half, n * p + half


def test_item_arrives_exactly_after_configured_delay_on_sim_clock() -> None:
    line: DelayLine[str] = DelayLine(LinkConfig(delay_s=0.33))
    line.push(10.0, "a")
    assert line.pop_due(10.329) == []
    delivered = line.pop_due_timed(10.33)
    assert [d.item for d in delivered] == ["a"]
    assert delivered[0].arrival_time_s - delivered[0].send_time_s == pytest.approx(0.33, abs=1e-12)


@settings(max_examples=50, deadline=None)
@given(
    delay_s=st.floats(0.0, 2.0),
    send_times=st.lists(st.floats(0.0, 100.0), min_size=1, max_size=30),
)
def test_without_jitter_every_delay_equals_configured_delay(
    delay_s: float, send_times: list[float]
) -> None:
    line: DelayLine[int] = DelayLine(LinkConfig(delay_s=delay_s))
    for i, t in enumerate(sorted(send_times)):
        line.push(t, i)
    delivered = line.pop_due_timed(1e9)
    assert [d.item for d in delivered] == list(range(len(send_times)))
    for d in delivered:
        assert d.arrival_time_s - d.send_time_s == pytest.approx(delay_s, abs=1e-9)


def test_jitter_is_uniform_on_delay_to_delay_plus_jitter() -> None:
    n = 4000
    cfg = LinkConfig(delay_s=0.1, jitter_s=0.05, preserve_order=False, seed=7)
    line: DelayLine[int] = DelayLine(cfg)
    for i in range(n):
        line.push(float(i), i)
    extra = np.array([d.arrival_time_s - d.send_time_s - 0.1 for d in line.pop_due_timed(1e9)])
    assert extra.min() >= 0.0 and extra.max() <= 0.05
    u = np.sort(extra / 0.05)
    # Kolmogorov-Smirnov distance to U(0, 1); 1.95 / sqrt(n) is the 0.1 % critical value.
    ecdf_hi = np.arange(1, n + 1) / n
    ks = max(np.max(ecdf_hi - u), np.max(u - (ecdf_hi - 1.0 / n)))
    assert ks < 1.95 / math.sqrt(n)


def test_preserve_order_keeps_fifo_under_jitter_and_never_arrives_early() -> None:
    line: DelayLine[int] = DelayLine(LinkConfig(delay_s=0.05, jitter_s=0.2, seed=3))
    for i in range(500):
        line.push(i * 0.01, i)
    delivered = line.pop_due_timed(1e9)
    assert [d.item for d in delivered] == list(range(500))
    arrivals = [d.arrival_time_s for d in delivered]
    assert arrivals == sorted(arrivals)
    assert all(d.arrival_time_s >= d.send_time_s + 0.05 for d in delivered)


def test_without_preserve_order_jitter_reorders_but_pop_due_is_sorted_by_arrival() -> None:
    line: DelayLine[int] = DelayLine(
        LinkConfig(delay_s=0.0, jitter_s=1.0, preserve_order=False, seed=1)
    )
    for i in range(200):
        line.push(i * 0.01, i)
    delivered = line.pop_due_timed(1e9)
    items = [d.item for d in delivered]
    assert sorted(items) == list(range(200)) and items != list(range(200))
    arrivals = [d.arrival_time_s for d in delivered]
    assert arrivals == sorted(arrivals)


def test_pop_due_returns_only_due_items_and_next_arrival_reports_the_earliest() -> None:
    line: DelayLine[str] = DelayLine(LinkConfig(delay_s=1.0))
    line.push(0.0, "a")
    line.push(0.5, "b")
    assert line.next_arrival_s() == pytest.approx(1.0)
    assert line.pop_due(1.2) == ["a"]
    assert len(line) == 1 and line.next_arrival_s() == pytest.approx(1.5)
    assert line.pop_due(2.0) == ["b"]
    assert line.next_arrival_s() is None and len(line) == 0


def test_whole_frame_drop_rate_within_binomial_bounds() -> None:
    n, p = 3000, 0.2
    line: DelayLine[tuple[int, int]] = DelayLine(LinkConfig(frame_drop=p, seed=11))
    survivors = [line.push_group(float(g), [(g, k) for k in range(5)]) for g in range(n)]
    # A group lives or dies whole: 0 or 5 survivors, never in between.
    assert set(survivors) <= {0, 5}
    lo, hi = _binomial_bounds(n, p)
    assert lo <= line.stats.groups_dropped <= hi
    assert survivors.count(0) == line.stats.groups_dropped
    assert line.stats.items_in_dropped_groups == 5 * line.stats.groups_dropped
    assert len(line) == 5 * (n - line.stats.groups_dropped)


def test_single_packet_loss_rate_within_binomial_bounds() -> None:
    n, p = 20000, 0.03
    line: DelayLine[int] = DelayLine(LinkConfig(packet_loss=p, seed=5))
    kept = sum(line.push(i * 1e-3, i) for i in range(n))
    lo, hi = _binomial_bounds(n, p)
    assert lo <= line.stats.items_lost <= hi
    assert kept == n - line.stats.items_lost == len(line)


def test_bandwidth_serialises_back_to_back_packets() -> None:
    line: DelayLine[int] = DelayLine(LinkConfig(delay_s=0.1, bandwidth_bytes_per_s=1000.0))
    line.push_group(0.0, [0, 1, 2], sizes_bytes=[100, 100, 100])
    arrivals = [d.arrival_time_s for d in line.pop_due_timed(10.0)]
    assert arrivals == pytest.approx([0.2, 0.3, 0.4])
    # An idle link starts transmitting at the send time, not at the last busy instant.
    line.push(5.0, 3, size_bytes=50)
    assert line.pop_due_timed(10.0)[0].arrival_time_s == pytest.approx(5.15)


def test_same_seed_same_deliveries_and_different_seed_differs() -> None:
    def run(seed: int) -> list[tuple[int, float]]:
        cfg = LinkConfig(delay_s=0.1, jitter_s=0.1, packet_loss=0.2, frame_drop=0.2, seed=seed)
        line: DelayLine[int] = DelayLine(cfg)
        for g in range(100):
            line.push_group(g * 0.1, list(range(g * 4, g * 4 + 4)))
        return [(d.item, d.arrival_time_s) for d in line.pop_due_timed(1e9)]

    assert run(42) == run(42)
    assert run(42) != run(43)


@pytest.mark.parametrize(
    ("kwargs", "word"),
    [
        ({"delay_s": -0.1}, "delay_s"),
        ({"jitter_s": math.nan}, "jitter_s"),
        ({"frame_drop": 1.5}, "frame_drop"),
        ({"packet_loss": -0.01}, "packet_loss"),
        ({"bandwidth_bytes_per_s": 0.0}, "bandwidth"),
        ({"seed": -1}, "seed"),
    ],
)
def test_invalid_config_is_refused_with_a_message_naming_the_field(
    kwargs: dict[str, float], word: str
) -> None:
    with pytest.raises(ValueError, match=word):
        LinkConfig(**kwargs)  # type: ignore[arg-type]


def test_push_refuses_time_going_backwards_and_non_finite_times() -> None:
    line: DelayLine[int] = DelayLine()
    line.push(1.0, 0)
    with pytest.raises(ValueError, match="before the previous push"):
        line.push(0.5, 1)
    with pytest.raises(ValueError, match="finite"):
        line.push(math.inf, 2)
    with pytest.raises(ValueError, match="finite"):
        line.pop_due(math.nan)
    with pytest.raises(ValueError, match="sizes"):
        line.push_group(2.0, [1, 2], sizes_bytes=[1])


def test_scenario_bandwidths_become_queued_links_and_bad_ones_are_refused() -> None:
    from pathlib import Path

    from sitl.link_model import with_bandwidth
    from sitl.scenario import ScenarioError, parse_scenario
    from sitl.sensor_streams import video_link_config, with_telemetry_delay

    text = (Path(__file__).resolve().parents[2] / "examples" / "square.toml").read_text()
    assert "[link]" not in text
    link = parse_scenario(text + "[link]\ntelemetry_bandwidth_bps = 57600\n"
                          "video_bandwidth_bps = 400000\n").link
    (udp, serial, own) = with_telemetry_delay(
        ["udpout:127.0.0.1:14550", "serial:/dev/ttyUSB0:115200",
         "udpin:0.0.0.0:14551?bandwidth_bps=9600"], 0.0, link)
    assert udp.link.bandwidth_bytes_per_s == 5760.0 and udp.link.queue_bytes == 5760
    assert serial.link.bandwidth_bytes_per_s == 11520.0  # the device's own baud rate wins
    assert own.link.bandwidth_bytes_per_s == 960.0
    video = video_link_config(link)
    assert video.bandwidth_bytes_per_s == 40000.0 and video.queue_bytes == 10000
    assert with_bandwidth(LinkConfig(delay_s=0.1), None) == LinkConfig(delay_s=0.1)
    with pytest.raises(ScenarioError, match="telemetry_bandwidth_bps"):
        parse_scenario(text + "[link]\ntelemetry_bandwidth_bps = -5\n")
