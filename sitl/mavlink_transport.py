"""Non-blocking sockets of the SITL's MAVLink endpoints, in pymavlink's URL spelling.

An endpoint URL is one of

* ``tcpin:HOST:PORT``  -- a TCP server (ArduPilot SITL's default is ``tcpin:127.0.0.1:5760``);
  every accepted client is its own `Connection`;
* ``udpout:HOST:PORT`` -- datagrams sent to HOST:PORT from an ephemeral local port, replies
  read on that port (a ground station listening with ``udpin``);
* ``udpin:HOST:PORT``  -- a bound UDP port; the vehicle answers the last address heard from,
  as pymavlink's ``udpin`` does, and sends nothing until someone has spoken;
* ``serial:DEVICE:BAUD`` -- a serial device (a telemetry radio, a pseudo-terminal), its
  throughput limited to BAUD / 10 bytes per second on the simulation clock
  (`sitl.serial_link`);

optionally followed by link-model options as a query string, applied to both directions of
every connection of that endpoint (`sitl.link_model.LinkConfig`):
``?delay=0.2&jitter=0.05&loss=0.1&seed=3&bandwidth_bps=57600&queue=5760`` (seconds of the
simulation clock, probability of losing each MAVLink message, the link's throughput in bits
per second of an 8N1 UART -- 10 bits a byte -- and its transmit queue in bytes).

Nothing here blocks: `poll` returns what arrived, `send` queues what the kernel cannot take
yet. The MAVLink vehicle layer calls both from its step hook, so the simulation loop is the
only loop.
"""

from __future__ import annotations

import contextlib
import socket
from dataclasses import dataclass, field
from typing import Literal
from urllib.parse import parse_qs

from sitl.connection import BackloggedConnection, Connection
from sitl.link_model import UART_BITS_PER_BYTE, LinkConfig, uart_link_config

EndpointKind = Literal["tcpin", "udpout", "udpin", "serial"]
ENDPOINT_KINDS: tuple[EndpointKind, ...] = ("tcpin", "udpout", "udpin", "serial")
DEFAULT_ENDPOINT = "tcpin:127.0.0.1:5760"

_RECV_BYTES = 65536
_MAX_READS_PER_POLL = 64

_QUERY_KEYS = {"delay": "delay_s", "jitter": "jitter_s", "loss": "packet_loss", "seed": "seed",
               "bandwidth_bps": "bandwidth_bytes_per_s", "queue": "queue_bytes"}
_INTEGER_KEYS = ("seed", "queue")


UDP_BUFFER_BYTES = 4 * 1024 * 1024


def _widen_buffers(sock: socket.socket) -> None:
    """Ask for 4 MiB send and receive buffers (capped by the kernel's rmem/wmem_max).

    A camera frame leaves as a burst of 100-150 datagrams; the default buffers hold about
    one burst, so a busy peer lost chunks and the receiver dropped whole frames.
    """
    for option in (socket.SO_SNDBUF, socket.SO_RCVBUF):
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.SOL_SOCKET, option, UDP_BUFFER_BYTES)


@dataclass(frozen=True)
class EndpointUrl:
    """A parsed ``--mavlink`` URL (serial: `host` is the device, `port` the baud rate)."""

    kind: EndpointKind
    host: str
    port: int
    link: LinkConfig = field(default_factory=LinkConfig)

    def __post_init__(self) -> None:
        if self.kind not in ENDPOINT_KINDS:
            raise ValueError(f"endpoint kind must be one of {', '.join(ENDPOINT_KINDS)}, "
                             f"got {self.kind!r}")
        if not self.host:
            raise ValueError("endpoint host (serial: device) must not be empty")
        if self.kind == "serial":
            if self.port <= 0:
                raise ValueError(f"serial baud rate must be positive, got {self.port}")
        elif not 0 <= self.port <= 65535:
            raise ValueError(f"endpoint port must be 0..65535, got {self.port}")

    @property
    def device(self) -> str:
        return self.host

    @property
    def baud(self) -> int:
        return self.port

    def __str__(self) -> str:
        return f"{self.kind}:{self.host}:{self.port}"


def parse_endpoint_url(text: str) -> EndpointUrl:
    """`EndpointUrl` from ``KIND:HOST:PORT[?delay=S&jitter=S&loss=P&seed=N...]`` or
    ``serial:DEVICE:BAUD[?...]``; ValueError naming the problem otherwise."""
    if not isinstance(text, str) or not text.strip():
        raise ValueError("MAVLink URL is empty")
    body, _, query = text.strip().partition("?")
    kind, _, rest = body.partition(":")
    host, _, port_text = rest.rpartition(":")
    if not host or (kind != "serial" and ":" in host):
        raise ValueError(f"MAVLink URL {text!r}: expected KIND:HOST:PORT "
                         f"(e.g. {DEFAULT_ENDPOINT}) or serial:DEVICE:BAUD")
    if kind not in ENDPOINT_KINDS:
        raise ValueError(f"MAVLink URL {text!r}: kind must be one of "
                         f"{', '.join(ENDPOINT_KINDS)}, got {kind!r}")
    what = "baud rate" if kind == "serial" else "port"
    try:
        port = int(port_text)
    except ValueError:
        raise ValueError(f"MAVLink URL {text!r}: {what} must be an integer, "
                         f"got {port_text!r}") from None
    if kind == "serial":
        if port <= 0:
            raise ValueError(f"MAVLink URL {text!r}: baud rate must be positive, got {port}")
    elif not 0 <= port <= 65535:
        raise ValueError(f"MAVLink URL {text!r}: port must be 0..65535, got {port}")
    if kind == "udpout" and port == 0:
        raise ValueError(f"MAVLink URL {text!r}: udpout needs the ground station's port")
    options: dict[str, float | int] = {}
    for key, values in parse_qs(query, keep_blank_values=True, strict_parsing=False).items():
        if key not in _QUERY_KEYS:
            known = ", ".join(sorted(_QUERY_KEYS))
            raise ValueError(f"MAVLink URL {text!r}: unknown option {key!r} (known: {known})")
        try:
            value: float | int = (int(values[-1]) if key in _INTEGER_KEYS
                                  else float(values[-1]))
        except ValueError:
            raise ValueError(f"MAVLink URL {text!r}: option {key} must be a number, "
                             f"got {values[-1]!r}") from None
        if key == "bandwidth_bps":
            value = value / UART_BITS_PER_BYTE
        options[_QUERY_KEYS[key]] = value
    try:
        link = LinkConfig(**options)  # type: ignore[arg-type]
        if kind == "serial":
            link = uart_link_config(link, port)
    except ValueError as exc:
        raise ValueError(f"MAVLink URL {text!r}: {exc}") from None
    return EndpointUrl(kind, host, port, link)


class LoopbackConnection(Connection):
    """An in-memory connection: `inject` plays the ground station's bytes, `take` returns
    what the vehicle sent. Feeds the vehicle layer's byte handler without sockets."""

    def __init__(self, name: str = "loopback") -> None:
        super().__init__(name)
        self._inbox: list[bytes] = []
        self._outbox: list[bytes] = []

    def inject(self, data: bytes) -> None:
        self._inbox.append(bytes(data))

    def take(self) -> list[bytes]:
        out, self._outbox = self._outbox, []
        return out

    def recv(self) -> list[bytes]:
        chunks, self._inbox = self._inbox, []
        self.bytes_received += sum(len(c) for c in chunks)
        return chunks

    def send(self, data: bytes) -> bool:
        if self.closed:
            return False
        self._outbox.append(bytes(data))
        self.bytes_sent += len(data)
        return True

    def flush(self) -> None:
        """Nothing is ever queued: `send` hands bytes over at once."""


class _SocketConnection(Connection):
    """A connection over one socket it owns: waited on through it, closed with it."""

    sock: socket.socket

    def fileno(self) -> int | None:
        return None if self.closed else self.sock.fileno()

    def close(self) -> None:
        if not self.closed:
            super().close()
            self.sock.close()


class TcpConnection(_SocketConnection, BackloggedConnection):
    """An accepted TCP client; a failed write closes it."""

    def __init__(self, sock: socket.socket, name: str) -> None:
        super().__init__(name)
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock = sock

    def recv(self) -> list[bytes]:
        chunks: list[bytes] = []
        for _ in range(_MAX_READS_PER_POLL):
            if self.closed:
                break
            try:
                data = self.sock.recv(_RECV_BYTES)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                self.close()
                break
            if not data:
                self.close()
                break
            self.bytes_received += len(data)
            chunks.append(data)
        return chunks

    def _write(self, data: bytearray) -> int:
        return self.sock.send(data)

    def _write_failed(self) -> None:
        self.close()

class UdpConnection(_SocketConnection):
    """A UDP socket with a peer: fixed (udpout) or the last one heard from (udpin)."""

    def __init__(self, sock: socket.socket, name: str,
                 peer: tuple[str, int] | None, follow_sender: bool) -> None:
        super().__init__(name)
        sock.setblocking(False)
        self.sock = sock
        self.peer = peer
        self.follow_sender = follow_sender

    def recv(self) -> list[bytes]:
        chunks: list[bytes] = []
        for _ in range(_MAX_READS_PER_POLL):
            try:
                data, address = self.sock.recvfrom(_RECV_BYTES)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:
                # An ICMP port-unreachable from an earlier send: the peer is not up yet.
                continue
            except OSError:
                break
            if self.follow_sender:
                self.peer = (address[0], address[1])
            self.bytes_received += len(data)
            chunks.append(data)
        return chunks

    def send(self, data: bytes) -> bool:
        if self.closed or self.peer is None:
            return False
        try:
            self.sock.sendto(data, self.peer)
        except OSError:
            # Full buffers, an unreachable peer, a refused port: a radio would lose the
            # packet too, and the simulation must not stop for it.
            self.packets_dropped += 1
            return False
        self.bytes_sent += len(data)
        return True

    def flush(self) -> None:
        """Datagrams are never queued: a full socket buffer drops them in `send`."""


class Endpoint:
    """The sockets behind one ``--mavlink`` URL; `accept` yields new connections."""

    def __init__(self, url: EndpointUrl) -> None:
        self.url = url
        self._server: socket.socket | None = None
        self._pending: list[Connection] = []
        if url.kind == "tcpin":
            server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            server.bind((url.host, url.port))
            server.listen(8)
            server.setblocking(False)
            self._server = server
        elif url.kind == "serial":
            from sitl.serial_link import SerialConnection

            self._pending.append(SerialConnection(url.device, url.baud, str(url)))
        elif url.kind == "udpin":
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            _widen_buffers(sock)
            sock.bind((url.host, url.port))
            self._pending.append(UdpConnection(sock, str(url), None, follow_sender=True))
        else:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            _widen_buffers(sock)
            sock.bind(("127.0.0.1" if url.host.startswith("127.") else "0.0.0.0", 0))
            self._pending.append(UdpConnection(sock, str(url), (url.host, url.port),
                                               follow_sender=False))

    @property
    def local_port(self) -> int:
        """The bound port (useful with port 0 in tests)."""
        if self._server is not None:
            return int(self._server.getsockname()[1])
        return self.url.port

    def accept(self) -> list[Connection]:
        """Connections that appeared since the last call (UDP: its one, the first time)."""
        fresh, self._pending = self._pending, []
        if self._server is None:
            return fresh
        while True:
            try:
                sock, address = self._server.accept()
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            fresh.append(TcpConnection(sock, f"{self.url} <- {address[0]}:{address[1]}"))
        return fresh

    def close(self) -> None:
        if self._server is not None:
            self._server.close()
            self._server = None
        for connection in self._pending:
            connection.close()
        self._pending = []
