"""Endpoint URLs and the non-blocking sockets behind them (loopback only)."""

from __future__ import annotations

import socket
import time

import pytest

from sitl.connection import Connection
from sitl.link_model import LinkConfig
from sitl.mavlink_transport import Endpoint, parse_endpoint_url


@pytest.mark.parametrize(("text", "kind", "host", "port", "link"), [
    ("tcpin:127.0.0.1:5760", "tcpin", "127.0.0.1", 5760, LinkConfig()),
    ("udpout:127.0.0.1:14550", "udpout", "127.0.0.1", 14550, LinkConfig()),
    ("udpin:0.0.0.0:14551?delay=0.3&loss=0.1&seed=4", "udpin", "0.0.0.0", 14551,
     LinkConfig(delay_s=0.3, packet_loss=0.1, seed=4)),
    ("tcpin:localhost:0?jitter=0.05", "tcpin", "localhost", 0, LinkConfig(jitter_s=0.05)),
])
def test_urls_parse_in_pymavlink_spelling(text: str, kind: str, host: str, port: int,
                                          link: LinkConfig) -> None:
    url = parse_endpoint_url(text)
    assert (url.kind, url.host, url.port, url.link) == (kind, host, port, link)


@pytest.mark.parametrize(("text", "words"), [
    ("", "empty"), ("tcp:127.0.0.1:5760", "kind"), ("tcpin:127.0.0.1", "KIND:HOST:PORT"),
    ("tcpin:127.0.0.1:http", "integer"), ("udpin:127.0.0.1:70000", "0..65535"),
    ("udpout:127.0.0.1:0", "ground station"), ("tcpin:127.0.0.1:5760?lag=1", "unknown option"),
    ("tcpin:127.0.0.1:5760?delay=x", "number"), ("tcpin:127.0.0.1:5760?loss=2", "probability"),
    ("tcpin:127.0.0.1:5760?delay=nan", "finite"),
])
def test_bad_urls_are_refused_naming_the_problem(text: str, words: str) -> None:
    with pytest.raises(ValueError, match=words):
        parse_endpoint_url(text)


def _recv_all(conn: Connection, timeout_s: float = 2.0) -> bytes:
    deadline = time.monotonic() + timeout_s
    data = b""
    while time.monotonic() < deadline and not data:
        data = b"".join(conn.recv())
        time.sleep(0.005)
    return data


def test_tcp_server_serves_several_clients_without_blocking() -> None:
    endpoint = Endpoint(parse_endpoint_url("tcpin:127.0.0.1:0"))
    try:
        assert endpoint.accept() == []
        clients = [socket.create_connection(("127.0.0.1", endpoint.local_port))
                   for _ in range(2)]
        deadline = time.monotonic() + 2.0
        conns: list[Connection] = []
        while len(conns) < 2 and time.monotonic() < deadline:
            conns += endpoint.accept()
        assert len(conns) == 2
        assert conns[0].recv() == []  # nothing sent yet: returns at once
        for i, (client, conn) in enumerate(zip(clients, conns, strict=True)):
            client.sendall(b"ping%d" % i)
            assert _recv_all(conn) == b"ping%d" % i
            assert conn.send(b"pong")
            conn.flush()
            assert client.recv(16) == b"pong"
        clients[0].close()
        deadline = time.monotonic() + 2.0
        while not conns[0].closed and time.monotonic() < deadline:
            conns[0].recv()
        assert conns[0].closed and not conns[1].closed
        clients[1].close()
    finally:
        endpoint.close()


def test_udpin_answers_the_last_sender_and_stays_silent_before() -> None:
    port_probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    port_probe.bind(("127.0.0.1", 0))
    port = port_probe.getsockname()[1]
    port_probe.close()
    endpoint = Endpoint(parse_endpoint_url(f"udpin:127.0.0.1:{port}"))
    try:
        (conn,) = endpoint.accept()
        assert not conn.send(b"nobody")
        gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        gcs.settimeout(2.0)
        gcs.sendto(b"hello", ("127.0.0.1", port))
        assert _recv_all(conn) == b"hello"
        assert conn.send(b"reply")
        assert gcs.recvfrom(16)[0] == b"reply"
        gcs.close()
    finally:
        endpoint.close()


def test_udpout_sends_to_the_ground_station_and_reads_its_replies() -> None:
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    gcs.settimeout(2.0)
    endpoint = Endpoint(parse_endpoint_url(f"udpout:127.0.0.1:{gcs.getsockname()[1]}"))
    try:
        (conn,) = endpoint.accept()
        assert conn.send(b"telemetry")
        data, vehicle = gcs.recvfrom(32)
        assert data == b"telemetry"
        gcs.sendto(b"command", vehicle)
        assert _recv_all(conn) == b"command"
    finally:
        endpoint.close()
        gcs.close()
