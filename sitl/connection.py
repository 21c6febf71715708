"""One peer of a MAVLink endpoint as the vehicle layer sees it: bytes in, bytes out, never
blocking. The socket kinds live in `sitl.mavlink_transport`, the serial port in
`sitl.serial_link`."""

from __future__ import annotations

from abc import ABC, abstractmethod

MAX_BACKLOG_BYTES = 512 * 1024
"""Bytes queued for a slow peer (a TCP client, a serial device) beyond which new packets are
dropped (as a full UART drops them on a real autopilot) instead of growing memory."""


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


class BackloggedConnection(Connection):
    """A peer whose writes may be partial (a stream socket, a serial device): the bytes the
    kernel does not take yet wait in a backlog of at most `MAX_BACKLOG_BYTES`, and a packet
    that would overflow it is dropped whole and counted."""

    def __init__(self, name: str) -> None:
        super().__init__(name)
        self._backlog = bytearray()

    @abstractmethod
    def _write(self, data: bytearray) -> int:
        """Hand `data` to the kernel; the number of bytes it took. BlockingIOError or
        InterruptedError when it takes none now, another OSError when the peer is gone."""

    @abstractmethod
    def _write_failed(self) -> None:
        """What a failed write (an OSError other than would-block) does to this peer."""

    def send(self, data: bytes) -> bool:
        if self.closed:
            return False
        if len(self._backlog) + len(data) > MAX_BACKLOG_BYTES:
            self.packets_dropped += 1
            return False
        self._backlog.extend(data)
        self.flush()
        return True

    def flush(self) -> None:
        while self._backlog and not self.closed:
            try:
                written = self._write(self._backlog)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                self._write_failed()
                return
            self.bytes_sent += written
            del self._backlog[:written]
