"""asyncio byte transports of the ground station's MAVLink link, in pymavlink's URL spelling.

* ``udpin:HOST:PORT``   -- listen on HOST:PORT; `send` goes to `peer`, the address the link
  locked onto (`gcs.link`: the vehicle's first HEARTBEAT, or configuration), or -- only with
  `follow_sender` -- to the last address heard from; `send_to` to a given one. Nothing can be
  sent before a peer is known;
* ``udpout:HOST:PORT``  -- send to HOST:PORT from an ephemeral port, read the replies there;
* ``tcp:HOST:PORT``     -- a TCP client (ArduPilot SITL's ``tcpin`` server); after the peer
  closes, `recv` raises `TransportClosed` and the link re-opens it with backoff;
* ``serial:DEVICE:BAUD`` -- a serial port (pyserial), its file descriptor non-blocking and
  watched with ``loop.add_reader``.

A transport moves bytes only: `recv` returns the next chunk that arrived (with the sender's
address), `send` never blocks (bytes that cannot go are counted in `TransportStats.dropped`).
Inbound chunks wait in a bounded queue; when the reader falls behind the oldest are dropped and
counted, so a flood never grows memory.
"""

from __future__ import annotations

import asyncio
import contextlib
import difflib
import os
import socket
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, Literal

TransportKind = Literal["udpin", "udpout", "tcp", "serial"]
KINDS: tuple[TransportKind, ...] = ("udpin", "udpout", "tcp", "serial")
INBOUND_QUEUE_CHUNKS = 1024
DRAIN_MAX_DATAGRAMS = 1024
"""Datagrams a UDP transport takes from the kernel in one go (the backlog after a stall)."""
MAX_SEND_BACKLOG_BYTES = 256 * 1024
SERIAL_BACKLOG_S = 0.5
"""Seconds of a serial link's throughput (baud / 10 bytes a second, 8N1) the send backlog holds
beyond the kernel's buffer. A setpoint that waited longer would steer on stale telemetry:
256 KiB in front of a 57,600-baud radio were 45 s of queue, so the excess is dropped and counted
instead."""
_SERIAL_READ_BYTES = 4096


class TransportClosed(ConnectionError):
    """The transport's connection ended (TCP peer closed, serial device gone)."""


@dataclass(frozen=True)
class TransportUrl:
    """A parsed link URL: host and port for UDP/TCP, device and baud for serial."""

    kind: TransportKind
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"transport kind must be one of {', '.join(KINDS)}, got {self.kind!r}")
        if self.kind == "serial":
            if not self.device:
                raise ValueError("serial transport needs a device")
            if self.baud <= 0:
                raise ValueError(f"serial baud rate must be positive, got {self.baud}")
        else:
            if not self.host:
                raise ValueError(f"{self.kind} transport needs a host")
            if not 0 <= self.port <= 65535:
                raise ValueError(f"{self.kind} port must be 0..65535, got {self.port}")
            if self.kind != "udpin" and self.port == 0:
                raise ValueError(f"{self.kind} needs the peer's port, got 0")

    @property
    def reopenable(self) -> bool:
        """Whether closing and opening again can restore a lost link (a connection to redo)."""
        return self.kind in ("tcp", "serial")

    def __str__(self) -> str:
        if self.kind == "serial":
            return f"serial:{self.device}:{self.baud}"
        return f"{self.kind}:{self.host}:{self.port}"


def parse_transport_url(text: str) -> TransportUrl:
    """`TransportUrl` from ``udpin:H:P``, ``udpout:H:P``, ``tcp:H:P`` or ``serial:DEV:BAUD``.

    ValueError naming the problem (and the kind probably meant, for a typo) otherwise.
    """
    if not isinstance(text, str) or not text.strip():
        raise ValueError("link URL is empty (expected e.g. udpin:127.0.0.1:14550)")
    text = text.strip()
    kind, sep, rest = text.partition(":")
    if not sep:
        raise ValueError(f"link URL {text!r}: expected KIND:HOST:PORT or serial:DEVICE:BAUD")
    if kind not in KINDS:
        close = difflib.get_close_matches(kind, KINDS, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ValueError(f"link URL {text!r}: unknown kind {kind!r}{hint}; "
                         f"known: {', '.join(KINDS)}")
    address, sep, number = rest.rpartition(":")
    if not sep or not address:
        what = "DEVICE:BAUD" if kind == "serial" else "HOST:PORT"
        raise ValueError(f"link URL {text!r}: expected {kind}:{what}")
    try:
        value = int(number)
    except ValueError:
        what = "baud rate" if kind == "serial" else "port"
        raise ValueError(f"link URL {text!r}: {what} must be an integer, got {number!r}") from None
    try:
        if kind == "serial":
            return TransportUrl("serial", device=address, baud=value)
        return TransportUrl(kind, host=address, port=value)
    except ValueError as exc:
        raise ValueError(f"link URL {text!r}: {exc}") from None


@dataclass
class TransportStats:
    """Byte and chunk counters; `dropped` counts sends refused and inbound chunks discarded."""

    bytes_in: int = 0
    bytes_out: int = 0
    chunks_in: int = 0
    send_dropped: int = 0
    recv_dropped: int = 0
    opens: int = 0
    last_error: str = ""


Address = tuple[str, int] | None


class Transport(ABC):
    """A byte link; open it, then `recv` / `send`; `close` is idempotent."""

    def __init__(self, url: TransportUrl) -> None:
        self.url = url
        self.stats = TransportStats()
        self._inbound: asyncio.Queue[tuple[bytes, Address] | None] = asyncio.Queue(
            INBOUND_QUEUE_CHUNKS)
        self._open = False

    @property
    def is_open(self) -> bool:
        return self._open

    @abstractmethod
    async def open(self) -> None:
        """Bind, connect or open the device; OSError (or ValueError) when impossible."""

    @abstractmethod
    def send(self, data: bytes) -> bool:
        """Hand `data` to the kernel without blocking; False when it was dropped."""

    @abstractmethod
    async def _close_io(self) -> None:
        """Release the socket or device."""

    async def close(self) -> None:
        if self._open:
            self._open = False
            await self._close_io()
            self._push(None)

    async def recv(self) -> tuple[bytes, Address]:
        """The next inbound chunk and its sender; TransportClosed once the connection ended."""
        if not self._open and self._inbound.empty():
            raise TransportClosed(f"{self.url} is closed")
        item = await self._inbound.get()
        if item is None:
            raise TransportClosed(f"{self.url} closed: {self.stats.last_error or 'by peer'}")
        return item

    def _push(self, item: tuple[bytes, Address] | None) -> None:
        if item is not None:
            self.stats.bytes_in += len(item[0])
            self.stats.chunks_in += 1
        while True:
            try:
                self._inbound.put_nowait(item)
                return
            except asyncio.QueueFull:
                self._inbound.get_nowait()
                self.stats.recv_dropped += 1

    def _drain_stale(self) -> None:
        while not self._inbound.empty():
            self._inbound.get_nowait()


class _DatagramProtocol(asyncio.DatagramProtocol):
    def __init__(self, owner: UdpTransport) -> None:
        self.owner = owner

    def datagram_received(self, data: bytes, addr: Any) -> None:
        self.owner._on_datagram(data, (str(addr[0]), int(addr[1])))

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable after a send to a peer that is not up yet: not fatal for UDP.
        self.owner.stats.last_error = f"{type(exc).__name__}: {exc}"


UDP_RECEIVE_BUFFER_BYTES = 4 * 1024 * 1024


def _widen_receive_buffer(sock: socket.socket | None) -> None:
    """Ask for a 4 MiB receive buffer (the kernel caps it at net.core.rmem_max).

    A 640x480 frame arrives as some 100-150 datagrams in a burst; the default buffer
    (~200 KiB, counted with per-datagram overhead) holds about one such burst, so a
    daemon busy for a few milliseconds lost whole frames to missing chunks.
    """
    if sock is None:
        return
    with contextlib.suppress(OSError):
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UDP_RECEIVE_BUFFER_BYTES)


class UdpTransport(Transport):
    """``udpin`` (bound, replying to its locked peer) or ``udpout`` (fixed peer).

    `follow_sender` (udpin only) makes `send` answer whoever spoke last: any host that can
    reach the port then takes the replies, so it is opt-in (`LinkConfig.follow_sender`)."""

    def __init__(self, url: TransportUrl, follow_sender: bool = False) -> None:
        super().__init__(url)
        self._transport: asyncio.DatagramTransport | None = None
        self._sock: socket.socket | None = None
        self.follow_sender = follow_sender and url.kind == "udpin"
        self.peer: tuple[str, int] | None = (
            (url.host, url.port) if url.kind == "udpout" else None)

    async def open(self) -> None:
        loop = asyncio.get_running_loop()
        host, port = (self.url.host, self.url.port) if self.url.kind == "udpin" else ("0.0.0.0", 0)
        infos = await loop.getaddrinfo(host, port, type=socket.SOCK_DGRAM)
        if not infos:
            raise OSError(f"cannot resolve {host!r}")
        family, kind, proto, _, address = infos[0]
        sock = socket.socket(family, kind, proto)
        try:
            sock.setblocking(False)
            sock.bind(address)
        except OSError:
            sock.close()
            raise
        _widen_receive_buffer(sock)
        transport, _ = await loop.create_datagram_endpoint(
            lambda: _DatagramProtocol(self), sock=sock)
        self._transport = transport
        self._sock = sock
        self._drain_stale()
        self._open = True
        self.stats.opens += 1

    @property
    def local_port(self) -> int:
        """The bound port (useful with ``udpin:127.0.0.1:0`` in tests)."""
        if self._transport is None:
            return self.url.port
        return int(self._transport.get_extra_info("sockname")[1])

    def _on_datagram(self, data: bytes, addr: tuple[str, int]) -> None:
        self._accept(data, addr)
        # Take what else the kernel holds now, not one datagram per turn of the event loop:
        # after a stall (a paused or overloaded process) the reader then sees the whole
        # backlog at once and the daemon can skip the stale part of it (gcs.daemon).
        sock = self._sock
        for _ in range(DRAIN_MAX_DATAGRAMS):
            if sock is None or not self._open:
                return
            try:
                more, sender = sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                self.stats.last_error = f"{type(exc).__name__}: {exc}"
                return
            self._accept(more, (str(sender[0]), int(sender[1])))

    def _accept(self, data: bytes, addr: tuple[str, int]) -> None:
        if self.follow_sender:
            self.peer = addr
        self._push((data, addr))

    def send(self, data: bytes) -> bool:
        return self.send_to(data, self.peer)

    def send_to(self, data: bytes, address: tuple[str, int] | None) -> bool:
        """Send to `address` (a udpin link with several vehicles answers each at its own
        address); False when dropped."""
        if self._transport is None or not self._open or address is None:
            self.stats.send_dropped += 1
            return False
        try:
            self._transport.sendto(data, address)
        except OSError as exc:
            self.stats.send_dropped += 1
            self.stats.last_error = f"{type(exc).__name__}: {exc}"
            return False
        self.stats.bytes_out += len(data)
        return True

    async def _close_io(self) -> None:
        self._sock = None
        if self._transport is not None:
            self._transport.close()
            self._transport = None


class _StreamProtocol(asyncio.Protocol):
    def __init__(self, owner: TcpTransport) -> None:
        self.owner = owner

    def data_received(self, data: bytes) -> None:
        self.owner._push((data, self.owner.peer))

    def connection_lost(self, exc: Exception | None) -> None:
        self.owner._on_lost(exc)


class TcpTransport(Transport):
    """A TCP client; the link re-opens it after the peer goes away."""

    def __init__(self, url: TransportUrl) -> None:
        super().__init__(url)
        self._transport: asyncio.Transport | None = None
        self.peer: tuple[str, int] = (url.host, url.port)

    async def open(self) -> None:
        loop = asyncio.get_running_loop()
        transport, _ = await loop.create_connection(
            lambda: _StreamProtocol(self), self.url.host, self.url.port)
        self._transport = transport
        _widen_receive_buffer(transport.get_extra_info("socket"))
        self._drain_stale()
        self._open = True
        self.stats.opens += 1

    def _on_lost(self, exc: Exception | None) -> None:
        self.stats.last_error = f"connection lost: {exc}" if exc else "connection closed by peer"
        if self._open:
            self._open = False
            self._transport = None
            self._push(None)

    def send(self, data: bytes) -> bool:
        transport = self._transport
        if transport is None or not self._open or transport.is_closing():
            self.stats.send_dropped += 1
            return False
        if transport.get_write_buffer_size() + len(data) > MAX_SEND_BACKLOG_BYTES:
            self.stats.send_dropped += 1
            return False
        transport.write(data)
        self.stats.bytes_out += len(data)
        return True

    async def _close_io(self) -> None:
        if self._transport is not None:
            self._transport.close()
            self._transport = None


class SerialTransport(Transport):
    """A serial device opened with pyserial, read and written through its non-blocking fd."""

    def __init__(self, url: TransportUrl) -> None:
        super().__init__(url)
        self._serial: Any = None
        self._fd = -1
        self._backlog = bytearray()
        self._loop: asyncio.AbstractEventLoop | None = None
        self.max_backlog_bytes = min(MAX_SEND_BACKLOG_BYTES,
                                     max(round(url.baud / 10 * SERIAL_BACKLOG_S), 512))

    async def open(self) -> None:
        import serial  # pyserial: imported here so UDP/TCP users never need it

        try:
            port = serial.Serial(self.url.device, self.url.baud, timeout=0, write_timeout=0)
        except (serial.SerialException, ValueError) as exc:
            raise OSError(f"cannot open serial device {self.url.device!r}: {exc}") from exc
        self._serial = port
        self._fd = port.fileno()
        os.set_blocking(self._fd, False)
        self._loop = asyncio.get_running_loop()
        self._loop.add_reader(self._fd, self._on_readable)
        self._drain_stale()
        self._open = True
        self.stats.opens += 1

    def _on_readable(self) -> None:
        try:
            data = os.read(self._fd, _SERIAL_READ_BYTES)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:
            self._fail(exc)
            return
        if not data:
            self._fail(None)
            return
        self._push((data, None))

    def _on_writable(self) -> None:
        self._flush()

    def _flush(self) -> None:
        while self._backlog and self._open:
            try:
                written = os.write(self._fd, self._backlog)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:
                self._fail(exc)
                return
            self.stats.bytes_out += written
            del self._backlog[:written]
        if self._loop is not None and self._fd >= 0:
            if self._backlog:
                self._loop.add_writer(self._fd, self._on_writable)
            else:
                self._loop.remove_writer(self._fd)

    def _fail(self, exc: OSError | None) -> None:
        self.stats.last_error = f"serial device error: {exc}" if exc else "serial device closed"
        if self._open:
            self._open = False
            self._release()
            self._push(None)

    def send(self, data: bytes) -> bool:
        if not self._open or len(self._backlog) + len(data) > self.max_backlog_bytes:
            self.stats.send_dropped += 1
            return False
        self._backlog.extend(data)
        self._flush()
        return True

    def _release(self) -> None:
        if self._loop is not None and self._fd >= 0:
            self._loop.remove_reader(self._fd)
            self._loop.remove_writer(self._fd)
        if self._serial is not None:
            with contextlib.suppress(Exception):
                self._serial.close()
        self._serial = None
        self._fd = -1
        self._backlog.clear()

    async def _close_io(self) -> None:
        self._release()


def make_transport(url: TransportUrl | str, follow_sender: bool = False) -> Transport:
    """A closed transport for `url` (a `TransportUrl` or its text); `open` it before use.
    `follow_sender`: see `UdpTransport` (udpin only)."""
    parsed = parse_transport_url(url) if isinstance(url, str) else url
    if parsed.kind in ("udpin", "udpout"):
        return UdpTransport(parsed, follow_sender)
    if parsed.kind == "tcp":
        return TcpTransport(parsed)
    return SerialTransport(parsed)
