"""One peer of a MAVLink endpoint as the vehicle layer sees it: bytes in, bytes out, never
blocking. The socket kinds live in `sitl.mavlink_transport`, the serial port in
`sitl.serial_link`."""

from __future__ import annotations

from abc import ABC, abstractmethod

MAX_TCP_BACKLOG_BYTES = 512 * 1024
"""Bytes queued for a slow TCP client beyond which new packets are dropped (as a full UART
drops them on a real autopilot) instead of growing memory."""


class Connection(ABC):
    """One peer of an endpoint: bytes in, bytes out, without blocking."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.closed = False
        self.bytes_sent = 0
        self.bytes_received = 0
        self.packets_dropped = 0

    @abstractmethod
    def recv(self) -> list[bytes]:
        """Everything that has arrived since the last call (possibly nothing)."""

    @abstractmethod
    def send(self, data: bytes) -> bool:
        """Queue `data` for the peer; False when it had to be dropped."""

    @abstractmethod
    def flush(self) -> None:
        """Push queued bytes into the kernel, as far as it takes them."""

    def fileno(self) -> int | None:
        """The socket to wait on for input (None: nothing to wait on)."""
        return None

    def close(self) -> None:
        self.closed = True
