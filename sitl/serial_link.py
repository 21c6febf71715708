"""The SITL's end of a serial telemetry link: a UART device (a USB radio, a pseudo-terminal).

``--mavlink serial:DEVICE:BAUD`` opens DEVICE with pyserial (8N1, no flow control), makes its
descriptor non-blocking and serves it as one `sitl.connection.BackloggedConnection`, as a
flight controller serves the radio on its TELEM port.

The baud rate is a throughput limit, modelled at the sender on the simulation clock: a UART
sends 10 bits on the wire per byte (start bit, 8 data bits, stop bit), so the link carries
``baud / 10`` bytes per second. `sitl.link_model.uart_link_config` puts that rate into both
`DelayLine`s of the link (``bandwidth_bytes_per_s``) with a bounded queue, so a pseudo-terminal,
which moves bytes as fast as the kernel copies them, behaves like a 57,600-baud radio: packets
take their serialisation time, queue behind each other, and are dropped when the queue is full.
Limiting on the simulation clock rather than the wall clock keeps a flight's outcome
independent of the machine's load (``--lockstep`` and ``--speedup`` runs see the same link).

The lockstep's own TIMESYNC requests and answers (`sitl.lockstep`) bypass the link model: they
are the simulation's clock hold, which a real bench does not have, so they must not take the
modelled radio's capacity.
"""

from __future__ import annotations

import contextlib
import os
from typing import Any

from sitl.connection import BackloggedConnection

_READ_BYTES = 4096


class SerialConnection(BackloggedConnection):
    """A serial device, read and written through its non-blocking file descriptor; a failed
    write loses the backlog (nobody on the other end: a radio with no ground station loses
    the bytes) and counts one drop."""

    def __init__(self, device: str, baud: int, name: str) -> None:
        super().__init__(name)
        import serial  # pyserial: a runtime dependency, imported only by serial endpoints

        try:
            self._port: Any = serial.Serial(device, baud, timeout=0, write_timeout=0,
                                            rtscts=False, xonxoff=False)
        except (serial.SerialException, ValueError) as exc:
            raise OSError(f"cannot open serial device {device!r}: {exc}") from exc
        self._fd = int(self._port.fileno())
        os.set_blocking(self._fd, False)

    def recv(self) -> list[bytes]:
        chunks: list[bytes] = []
        while not self.closed:
            try:
                data = os.read(self._fd, _READ_BYTES)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                # EIO: the other end of a pseudo-terminal is not open (yet, or any more).
                break
            if not data:
                break
            self.bytes_received += len(data)
            chunks.append(data)
            if len(data) < _READ_BYTES:
                break
        return chunks

    def _write(self, data: bytearray) -> int:
        return os.write(self._fd, data)

    def _write_failed(self) -> None:
        self.packets_dropped += 1
        self._backlog.clear()

    def fileno(self) -> int | None:
        return None if self.closed else self._fd

    def close(self) -> None:
        if not self.closed:
            super().close()
            with contextlib.suppress(Exception):
                self._port.close()
