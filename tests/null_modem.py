"""A null-modem cable between two pseudo-terminals, for tests that fly over a serial link.

Each end is a pty pair: its slave device (/dev/pts/N) is what a process opens, as it would open
/dev/ttyUSB0; a thread copies bytes between the two master sides, so the two processes talk as
over a cable (and neither pty needs a path to the other). A pty has no baud rate: the link's
throughput limit is the SITL's model (`sitl.serial_link`), not this cable's.
"""

from __future__ import annotations

import contextlib
import os
import select
import termios
import threading
import tty
from collections.abc import Iterator


class NullModem:
    """Two pty devices, `device_a` and `device_b`, wired to each other."""

    def __init__(self) -> None:
        self._masters: list[int] = []
        self._slaves: list[int] = []
        for _ in range(2):
            master, slave = os.openpty()
            tty.setraw(slave, termios.TCSANOW)
            self._masters.append(master)
            self._slaves.append(slave)
        self.device_a = os.ttyname(self._slaves[0])
        self.device_b = os.ttyname(self._slaves[1])
        self.bytes_a_to_b = 0
        self.bytes_b_to_a = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="null-modem", daemon=True)

    def _run(self) -> None:
        a, b = self._masters
        while not self._stop.is_set():
            readable, _, _ = select.select([a, b], [], [], 0.05)
            for fd in readable:
                try:
                    data = os.read(fd, 65536)
                except OSError:
                    # EIO while the device end is closed: nobody is there yet.
                    continue
                other = b if fd == a else a
                view = memoryview(data)
                while view and not self._stop.is_set():
                    try:
                        view = view[os.write(other, view):]
                    except BlockingIOError:
                        select.select([], [other], [], 0.05)
                if fd == a:
                    self.bytes_a_to_b += len(data)
                else:
                    self.bytes_b_to_a += len(data)

    def start(self) -> NullModem:
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        for fd in self._masters + self._slaves:
            with contextlib.suppress(OSError):
                os.close(fd)


@contextlib.contextmanager
def null_modem() -> Iterator[NullModem]:
    modem = NullModem().start()
    try:
        yield modem
    finally:
        modem.close()
