"""A pseudo-terminal as a serial port, for the board emulator: :class:`PtyMaster` (the
master end as a minimal port: read/write/in_waiting) and :func:`open_pty` (a master/slave
pair; the host opens the slave by name with pyserial).
"""

from __future__ import annotations

import fcntl
import os
import termios
import time

__all__ = ["PtyMaster", "open_pty"]


class PtyMaster:
    """The master end of a pseudo-terminal as a minimal port (read/write/in_waiting).

    Parameters
    ----------
    fd : int
        The master's file descriptor (made non-blocking).
    write_timeout_s : float
        Longest wait for room in the pty's buffer, s. A UART has no back-pressure: when
        nobody reads (the host exited, or stalls for longer), the bytes that do not fit are
        discarded and counted in :attr:`overflow_bytes`, and later writes do not wait until
        one goes through again, so a free-running board never blocks on an absent host.
    """

    def __init__(self, fd: int, write_timeout_s: float = 0.25) -> None:
        self.fd = fd
        self.write_timeout_s = write_timeout_s
        self.overflow_bytes = 0
        self._stalled = False
        os.set_blocking(fd, False)

    @property
    def in_waiting(self) -> int:
        buf = fcntl.ioctl(self.fd, termios.FIONREAD, b"\0\0\0\0")
        return int.from_bytes(buf, "little")

    def read(self, n: int = 1) -> bytes:
        try:
            return os.read(self.fd, n)
        except (BlockingIOError, OSError):
            return b""

    def write(self, data: bytes) -> int:
        view = memoryview(data)
        deadline = None
        while view:
            try:
                sent = os.write(self.fd, view)
            except BlockingIOError:
                now = time.monotonic()
                deadline = now + self.write_timeout_s if deadline is None else deadline
                if self._stalled or now >= deadline:
                    self._stalled = True
                    self.overflow_bytes += len(view)
                    return len(data) - len(view)
                time.sleep(0.0001)
                continue
            self._stalled = False
            view = view[sent:]
        return len(data)

    def close(self) -> None:
        os.close(self.fd)

def open_pty() -> tuple[PtyMaster, str, int]:
    """A pseudo-terminal pair: (master port, slave device name, slave fd).

    Open the slave by name with pyserial (``serial.serial_for_url(name)``), which puts it
    in raw mode; keep ``slave_fd`` open while the pair is used, close it afterwards.
    """
    master, slave = os.openpty()
    return PtyMaster(master), os.ttyname(slave), slave

