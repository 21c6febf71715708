"""The bounded send backlog the SITL's stream peers share (sitl.connection.BackloggedConnection):
a peer that does not read gets at most MAX_BACKLOG_BYTES queued, what would overflow is dropped
whole and counted, the rest arrives in order once it reads; a failed write closes a TCP client
and loses a serial device's backlog."""

from __future__ import annotations

import os
import socket
import time
from collections.abc import Iterator

import pytest

from sitl.connection import MAX_BACKLOG_BYTES
from sitl.mavlink_transport import Endpoint, TcpConnection, parse_endpoint_url

CHUNK = bytes(range(256)) * 16  # 4 KiB


@pytest.fixture
def tcp_pair() -> Iterator[tuple[TcpConnection, socket.socket]]:
    with socket.create_server(("127.0.0.1", 0)) as server:
        client = socket.create_connection(server.getsockname())
        accepted, _ = server.accept()
    connection = TcpConnection(accepted, "test")
    try:
        yield connection, client
    finally:
        connection.close()
        client.close()


def test_a_client_that_does_not_read_gets_a_bounded_backlog_then_everything_in_order(
        tcp_pair: tuple[TcpConnection, socket.socket]) -> None:
    connection, client = tcp_pair
    accepted = 0
    while connection.send(CHUNK):
        accepted += 1
        assert accepted < 10_000, "the backlog never filled"
    assert connection.packets_dropped == 1
    assert 0 < len(connection._backlog) <= MAX_BACKLOG_BYTES
    assert len(connection._backlog) + len(CHUNK) > MAX_BACKLOG_BYTES
    received = bytearray()
    client.settimeout(2.0)
    deadline = time.monotonic() + 20.0
    while len(received) < accepted * len(CHUNK) and time.monotonic() < deadline:
        received += client.recv(1 << 20)
        connection.flush()
    assert received == CHUNK * accepted
    assert connection.bytes_sent == len(received) and not connection._backlog


def test_a_tcp_client_gone_closes_the_connection_on_the_next_write(
        tcp_pair: tuple[TcpConnection, socket.socket]) -> None:
    connection, client = tcp_pair
    client.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, b"\x01\x00\x00\x00\x00\x00\x00\x00")
    client.close()  # linger 0: a reset, so the next writes fail
    deadline = time.monotonic() + 5.0
    while not connection.closed and time.monotonic() < deadline:
        connection.send(b"x" * 1024)
        time.sleep(0.01)
    assert connection.closed and connection.fileno() is None
    assert not connection.send(b"late")


def test_a_serial_device_with_nobody_on_the_other_end_loses_its_backlog_and_counts_it() -> None:
    master, slave = os.openpty()
    try:
        endpoint = Endpoint(parse_endpoint_url(f"serial:{os.ttyname(slave)}:57600"))
        (connection,) = endpoint.accept()
        os.close(master)
        master = -1
        assert connection.send(b"\xfd nobody listens")  # queued, then the write fails (EIO)
        assert connection.packets_dropped == 1 and not connection.closed
        assert connection.bytes_sent == 0
        endpoint.close()
        connection.close()
    finally:
        if master >= 0:
            os.close(master)
        os.close(slave)
