"""The SITL's serial endpoint: URL, UART throughput, and bytes both ways over a pseudo-terminal."""

from __future__ import annotations

import os
import time

import pytest

from sitl.link_model import DelayLine, LinkConfig, uart_bytes_per_s, uart_link_config
from sitl.mavlink_transport import Endpoint, parse_endpoint_url


def test_serial_url_gives_the_uart_throughput_and_a_queue_of_one_second() -> None:
    url = parse_endpoint_url("serial:/dev/ttyUSB0:57600")
    assert (url.kind, url.device, url.baud) == ("serial", "/dev/ttyUSB0", 57600)
    assert url.link.bandwidth_bytes_per_s == pytest.approx(5760.0)
    assert url.link.queue_bytes == 5760
    assert str(url) == "serial:/dev/ttyUSB0:57600"


def test_serial_url_options_override_the_uart_defaults() -> None:
    url = parse_endpoint_url("serial:/dev/ttyS1:115200?bandwidth_bps=9600&queue=500&delay=0.1")
    assert url.link.bandwidth_bytes_per_s == pytest.approx(960.0)
    assert url.link.queue_bytes == 500
    assert url.link.delay_s == pytest.approx(0.1)


@pytest.mark.parametrize("text, words", [
    ("serial:/dev/ttyUSB0:0", "baud rate must be positive"),
    ("serial:/dev/ttyUSB0:fast", "baud rate must be an integer"),
    ("serial::57600", "expected KIND:HOST:PORT"),
    ("udpin:127.0.0.1:9000?queue=0", "queue_bytes must be > 0"),
])
def test_bad_serial_urls_are_refused_naming_the_problem(text: str, words: str) -> None:
    with pytest.raises(ValueError, match=words):
        parse_endpoint_url(text)


def test_ten_bits_on_the_wire_per_byte() -> None:
    assert uart_bytes_per_s(57600) == 5760.0
    line: DelayLine[int] = DelayLine(uart_link_config(LinkConfig(), 57600))
    # 5,760 bytes take one second at 57,600 baud: the last arrives at t = 1 s.
    for i in range(10):
        assert line.push(0.0, i, 576)
    assert line.pop_due(0.999) == list(range(9))
    assert line.pop_due(1.0 + 1e-9) == [9]


def test_a_full_queue_drops_what_does_not_fit_and_counts_it() -> None:
    line: DelayLine[int] = DelayLine(LinkConfig(bandwidth_bytes_per_s=1000.0, queue_bytes=1000))
    assert line.push(0.0, 0, 600)
    assert not line.push(0.0, 1, 600)  # 600 + 600 > 1000 waiting
    assert line.push(0.0, 2, 400)
    assert line.push_group(0.5, [3, 4], [300, 300]) == 0  # 500 waiting + 600 > 1000
    assert line.push(0.5, 5, 500)
    assert line.stats.items_dropped_queue_full == 3
    assert line.stats.groups_dropped_queue_full == 1
    assert line.stats.bytes_dropped_queue_full == 1200
    assert [d.item for d in line.pop_due_timed(10.0)] == [0, 2, 5]


def test_serial_endpoint_moves_bytes_both_ways_over_a_pseudo_terminal() -> None:
    master, slave = os.openpty()
    try:
        endpoint = Endpoint(parse_endpoint_url(f"serial:{os.ttyname(slave)}:57600"))
        (connection,) = endpoint.accept()
        assert endpoint.accept() == []
        assert connection.send(b"\xfd hello vehicle")
        assert os.read(master, 100) == b"\xfd hello vehicle"
        os.write(master, b"from the ground")
        received = b""
        deadline = time.monotonic() + 2.0
        while len(received) < 15 and time.monotonic() < deadline:
            received += b"".join(connection.recv())
        assert received == b"from the ground"
        assert connection.fileno() is not None
        endpoint.close()
        connection.close()
        assert connection.fileno() is None and not connection.send(b"x")
    finally:
        os.close(master)
        os.close(slave)


def test_a_serial_device_that_does_not_exist_is_refused() -> None:
    with pytest.raises(OSError, match="cannot open serial device"):
        Endpoint(parse_endpoint_url("serial:/dev/does-not-exist-w22:57600"))
