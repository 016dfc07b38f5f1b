"""Faults the fault campaign makes on the host's side: on the run's log writer.

The log is part of the safety chain (docs/controller.md, "Faults"): a writer that dies,
stops taking records or cannot write must stop the run in the safe state. These faults
are made from inside the control loop's tick, at the first sample whose board time
reaches WHEN, so they land at a known point of the run: the tick's ``step`` is wrapped for
the ``with`` block (the campaign runs one run at a time in its own process).

- ``writer-kill``: SIGKILL to the writer process;
- ``writer-stop``: SIGSTOP (the run's close wakes it with SIGCONT to finish the file);
- ``disk-full``: the writer's file-size limit (``RLIMIT_FSIZE``, via ``prlimit``) set to
  what it has written, so its next write fails with EFBIG as on a full disk.
"""

from __future__ import annotations

import contextlib
import os
import resource
import signal
import time
from collections.abc import Iterator

__all__ = ["HOST_KINDS", "host_fault"]

HOST_KINDS = ("writer-kill", "writer-stop", "disk-full")


@contextlib.contextmanager
def host_fault(kind: str, when_s: float) -> Iterator[dict]:
    """Make fault ``kind`` on the run's log writer at board time ``when_s``; yields its
    record, filled in when it acts: ``start_board_s``, ``start_monotonic_s`` and
    ``frames_affected`` (1 once it acted), as the emulator reports its own faults."""
    from hopper_rt.control.controller import HopperController
    from hopper_rt.mcaplog import LogWriter

    if kind not in HOST_KINDS:
        raise ValueError(f"host fault {kind!r}: one of {', '.join(HOST_KINDS)}")
    record = {"spec": f"{kind}@{when_s}", "kind": kind, "start_board_s": None,
              "start_monotonic_s": None, "frames_affected": 0}
    writers: list[LogWriter] = []
    real_start, real_step = LogWriter.start, HopperController.step
    when_us = round(when_s * 1e6)
    t0_us: list[int] = []

    def start(self, *args, **kwargs):
        writers.append(self)
        return real_start(self, *args, **kwargs)

    def step(self, raw):
        if not t0_us:
            t0_us.append(raw.board_time_us)
        if (record["start_monotonic_s"] is None and writers
                and raw.board_time_us - t0_us[0] >= when_us):
            _act(kind, writers[-1])
            record.update(start_board_s=(raw.board_time_us - t0_us[0]) * 1e-6,
                          start_monotonic_s=time.monotonic(), frames_affected=1)
        return real_step(self, raw)

    LogWriter.start, HopperController.step = start, step
    try:
        yield record
    finally:
        LogWriter.start, HopperController.step = real_start, real_step


def _act(kind: str, writer) -> None:
    pid = writer.writer_pid
    if pid is None:
        return
    if kind == "writer-kill":
        os.kill(pid, signal.SIGKILL)
    elif kind == "writer-stop":
        os.kill(pid, signal.SIGSTOP)
    else:
        written = os.path.getsize(writer.path) if os.path.exists(writer.path) else 0
        _, hard = resource.prlimit(pid, resource.RLIMIT_FSIZE)
        resource.prlimit(pid, resource.RLIMIT_FSIZE, (written, hard))
