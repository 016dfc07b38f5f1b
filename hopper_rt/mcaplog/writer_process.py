"""The writer process seen from the loop's side, for :class:`LogWriter`
(:mod:`~hopper_rt.mcaplog.writer`): its state and CPU time from /proc, waiting for its
replies on the pipe, stopping it.
"""

from __future__ import annotations

import contextlib
import os
import signal
import time


def _process_stat(pid: int) -> tuple[str, float] | None:
    """``(state letter, CPU seconds used)`` of process ``pid``, from Linux's /proc; None
    without /proc (or once the process is gone)."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            fields = f.read().rsplit(b")", 1)[1].split()  # after the command's name
    except (OSError, IndexError):
        return None
    utime, stime = int(fields[11]), int(fields[12])  # fields 14 and 15, in clock ticks
    return fields[0].decode(), (utime + stime) / os.sysconf("SC_CLK_TCK")


def _wait_reply(conn, process, timeout_s: float, want: str | None = None):
    """The writer's next message (``(kind, data)``), ``("dead", exit code)`` if it exited
    without one, or None if the time ran out."""
    deadline = time.monotonic() + timeout_s
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            return None
        try:
            if conn.poll(min(left, 0.05)):
                reply = conn.recv()
                if want is None or reply[0] == want or reply[0] == "error":
                    return reply
                continue
        except (EOFError, OSError):
            process.join(timeout=1.0)
            return ("dead", process.exitcode)
        if not process.is_alive():
            with contextlib.suppress(EOFError, OSError):
                if conn.poll(0):
                    continue
            return ("dead", process.exitcode)


def _stop(process) -> None:
    """SIGTERM (the writer then finishes the file), then SIGKILL if it does not exit."""
    with contextlib.suppress(OSError):
        os.kill(process.pid, signal.SIGCONT)  # a stopped process takes SIGTERM only then
    process.terminate()
    process.join(timeout=5.0)
    if process.is_alive():
        process.kill()
        process.join(timeout=5.0)
