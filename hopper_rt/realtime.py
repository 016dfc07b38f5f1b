"""Real-time privileges of the loop's process: asked for, reported, and put back.

SCHED_FIFO at ``loop.realtime_priority``, locked memory (``mlockall``) and a pinned CPU,
each asked for at the start of a real-time run with a warning line for what was refused
(:func:`request_realtime`, :func:`privileges_warning`), and the process's scheduling as it
was restored at the end (:func:`saved_scheduling`).
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import os
from collections.abc import Callable

from hopper_rt.config.schema import LoopConfig

__all__ = ["privileges_warning", "request_realtime", "saved_scheduling"]


def saved_scheduling() -> Callable[[], None]:
    """The process's scheduling policy, CPU affinity and memory locking as they are now,
    as a function that puts them back. A run must not leave its process SCHED_FIFO:
    everything it forks or spawns afterwards (a board emulator, replay workers) would
    inherit the policy, and real-time tasks that spin starve each other and get
    throttled by the kernel for tens of ms at a time."""
    try:
        policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
        affinity = os.sched_getaffinity(0)
    except (OSError, AttributeError):
        return lambda: None

    def restore() -> None:
        with contextlib.suppress(OSError, AttributeError):
            os.sched_setscheduler(0, policy, param)
        with contextlib.suppress(OSError, AttributeError):
            os.sched_setaffinity(0, affinity)
        libc_name = ctypes.util.find_library("c")
        if libc_name:
            ctypes.CDLL(libc_name).munlockall()

    return restore


def request_realtime(cfg: LoopConfig) -> list[str]:
    """Ask for SCHED_FIFO, locked memory and a pinned CPU; a warning line for each refused.
    (:func:`saved_scheduling` first, to put things back afterwards.)"""
    warnings = []
    if cfg.realtime_priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(cfg.realtime_priority))
        except (OSError, AttributeError) as err:
            warnings.append(f"no SCHED_FIFO priority {cfg.realtime_priority}: {_why(err)}")
    if cfg.lock_memory:
        libc_name = ctypes.util.find_library("c")
        libc = ctypes.CDLL(libc_name, use_errno=True) if libc_name else None
        if libc is None or libc.mlockall(3) != 0:  # MCL_CURRENT | MCL_FUTURE
            err = os.strerror(ctypes.get_errno()) if libc else "no libc"
            warnings.append(f"memory not locked (mlockall): {err}")
    if cfg.cpu >= 0:
        try:
            os.sched_setaffinity(0, {cfg.cpu})
        except (OSError, AttributeError) as err:
            warnings.append(f"not pinned to CPU {cfg.cpu}: {_why(err)}")
    return warnings


def privileges_warning(lacking: list[str], cfg: LoopConfig, plant_on_wall_clock: bool) -> str:
    """The one line a real-time run says at its start when it lacks privileges: what,
    what that means here, and how to grant them."""
    means = ("a late tick leaves the last command acting: runs may fault on overruns"
             if plant_on_wall_clock else "the sim only pauses through a late tick")
    return (f"running without real-time privileges ({'; '.join(lacking)}): {means}; to "
            f"grant them, /etc/security/limits.d/hopper-rt.conf with '@GROUP - rtprio "
            f"{max(cfg.realtime_priority, 1)}' and '@GROUP - memlock unlimited' for your "
            "group (then log in again), or a root shell's 'ulimit -r 99 -l unlimited' "
            "before the run")


def _why(err: BaseException) -> str:
    return err.strerror if isinstance(err, OSError) and err.strerror else str(err)
