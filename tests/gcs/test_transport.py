"""asyncio transports on real sockets and a pseudo-terminal; URL parsing and its errors."""

from __future__ import annotations

import asyncio
import os
import socket

import pytest

from gcs.transport import (
    SerialTransport,
    TcpTransport,
    TransportClosed,
    TransportUrl,
    UdpTransport,
    make_transport,
    parse_transport_url,
)


@pytest.mark.parametrize("text, expected", [
    ("udpin:127.0.0.1:14550", TransportUrl("udpin", host="127.0.0.1", port=14550)),
    ("udpout:localhost:14551", TransportUrl("udpout", host="localhost", port=14551)),
    ("tcp:127.0.0.1:5760", TransportUrl("tcp", host="127.0.0.1", port=5760)),
    ("serial:/dev/ttyUSB0:57600", TransportUrl("serial", device="/dev/ttyUSB0", baud=57600)),
])
def test_urls_parse(text: str, expected: TransportUrl) -> None:
    parsed = parse_transport_url(text)
    assert parsed == expected
    assert str(parsed) == text


@pytest.mark.parametrize("text, words", [
    ("udpn:127.0.0.1:14550", "did you mean 'udpin'"),
    ("tcpin:127.0.0.1:5760", "did you mean 'tcp'"),
    ("udpin:127.0.0.1", "expected udpin:HOST:PORT"),
    ("udpin:127.0.0.1:14x50", "port must be an integer"),
    ("udpout:127.0.0.1:70000", "0..65535"),
    ("tcp:127.0.0.1:0", "needs the peer's port"),
    ("serial:/dev/ttyS0:fast", "baud rate must be an integer"),
    ("", "empty"),
    ("14550", "expected KIND"),
])
def test_bad_urls_are_refused_with_the_problem_named(text: str, words: str) -> None:
    with pytest.raises(ValueError, match=words):
        parse_transport_url(text)


async def test_udpin_follows_the_last_sender_only_when_asked() -> None:
    locked = make_transport("udpin:127.0.0.1:0")
    assert isinstance(locked, UdpTransport)
    await locked.open()
    speaker = make_transport(f"udpout:127.0.0.1:{locked.local_port}")
    await speaker.open()
    try:
        assert speaker.send(b"hello")
        _, address = await asyncio.wait_for(locked.recv(), 2.0)
        assert address is not None and locked.peer is None
        assert not locked.send(b"nobody locked yet")
    finally:
        await speaker.close()
        await locked.close()
    server = make_transport("udpin:127.0.0.1:0", follow_sender=True)
    assert isinstance(server, UdpTransport)
    await server.open()
    assert not server.send(b"nobody yet")
    assert server.stats.send_dropped == 1
    client = make_transport(f"udpout:127.0.0.1:{server.local_port}")
    await client.open()
    try:
        assert client.send(b"hello")
        data, address = await asyncio.wait_for(server.recv(), 2.0)
        assert data == b"hello" and address is not None
        assert server.send(b"back")
        data, _ = await asyncio.wait_for(client.recv(), 2.0)
        assert data == b"back"
    finally:
        await client.close()
        await server.close()
    with pytest.raises(TransportClosed):
        await server.recv()


async def test_tcp_client_sees_peer_close_and_reopens() -> None:
    accepted: list[asyncio.StreamWriter] = []

    async def on_client(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        accepted.append(writer)
        writer.write(b"welcome")
        await writer.drain()

    server = await asyncio.start_server(on_client, "127.0.0.1", 0)
    port = server.sockets[0].getsockname()[1]
    transport = make_transport(f"tcp:127.0.0.1:{port}")
    assert isinstance(transport, TcpTransport) and transport.url.reopenable
    try:
        await transport.open()
        data, _ = await asyncio.wait_for(transport.recv(), 2.0)
        assert data == b"welcome"
        accepted[0].close()
        with pytest.raises(TransportClosed, match="closed"):
            await asyncio.wait_for(transport.recv(), 2.0)
        assert not transport.is_open and not transport.send(b"x")
        await transport.open()
        data, _ = await asyncio.wait_for(transport.recv(), 2.0)
        assert data == b"welcome" and transport.stats.opens == 2
    finally:
        await transport.close()
        server.close()
        await server.wait_closed()


async def test_tcp_open_to_a_closed_port_raises_oserror() -> None:
    probe = socket.socket()
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    with pytest.raises(OSError):
        await make_transport(f"tcp:127.0.0.1:{port}").open()


async def test_serial_transport_over_a_pseudo_terminal() -> None:
    master, slave = os.openpty()
    transport = make_transport(f"serial:{os.ttyname(slave)}:115200")
    assert isinstance(transport, SerialTransport)
    await transport.open()
    try:
        os.set_blocking(master, False)
        os.write(master, b"\xfd\x01\x02")
        data, address = await asyncio.wait_for(transport.recv(), 2.0)
        assert data == b"\xfd\x01\x02" and address is None
        assert transport.send(b"uplink")
        received = b""
        for _ in range(50):
            try:
                received += os.read(master, 100)
            except BlockingIOError:
                await asyncio.sleep(0.02)
            if received:
                break
        assert received == b"uplink"
    finally:
        await transport.close()
        os.close(master)
        os.close(slave)


async def test_serial_send_backlog_holds_half_a_second_of_the_baud_rate() -> None:
    """Nobody reads the far end: past the kernel's buffer the backlog takes 57,600 / 10 / 2 =
    2,880 bytes, then drops and counts what does not fit instead of queueing seconds."""
    master, slave = os.openpty()
    transport = make_transport(f"serial:{os.ttyname(slave)}:57600")
    assert isinstance(transport, SerialTransport)
    assert transport.max_backlog_bytes == 2880
    await transport.open()
    try:
        accepted = sum(transport.send(bytes(100)) for _ in range(2000))
        assert transport.stats.send_dropped == 2000 - accepted > 0
        assert len(transport._backlog) <= 2880
    finally:
        await transport.close()
        os.close(master)
        os.close(slave)


async def test_serial_device_that_does_not_exist_is_refused() -> None:
    with pytest.raises(OSError, match="cannot open serial device"):
        await make_transport("serial:/dev/does-not-exist-d1:57600").open()


async def test_inbound_flood_drops_oldest_chunks_counted() -> None:
    server = make_transport("udpin:127.0.0.1:0")
    await server.open()
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        assert isinstance(server, UdpTransport)
        for i in range(1100):
            sender.sendto(i.to_bytes(2, "big"), ("127.0.0.1", server.local_port))
            if i % 100 == 0:
                await asyncio.sleep(0.01)
        await asyncio.sleep(0.1)
        assert server.stats.recv_dropped > 0
        data, _ = await server.recv()
        assert int.from_bytes(data, "big") > 0  # the oldest went first
    finally:
        sender.close()
        await server.close()
