"""Run the board emulator on a pseudo-terminal until told to stop, for a host in another
process (``hopper-rt emulate``, a fault-campaign benchmark, a test).

:func:`serve` opens a pty, optionally links a stable path to it, runs
:class:`~drivers.serial.emulator.BoardEmulator` (free running by default: the real board's
behaviour) and, when it stops, writes the board's :meth:`~BoardEmulator.report` as JSON.
It can be the target of a ``multiprocessing.Process`` (fork): pass ``on_ready`` a queue's
``put`` to learn the device name, or wait for ``port_link``; stop it with ``stop.set()``
or ``Process.terminate()`` (SIGTERM) and read ``report_path``.
"""

from __future__ import annotations

import contextlib
import gc
import os
import select
import signal
import threading
import time
import tty
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Protocol

import orjson

from drivers.errors import DriverError
from drivers.serial.emulator import BOARD_DAC, BoardEmulator, PtyMaster, open_pty
from drivers.serial.faults import FaultSpec
from hopper_rt.atomic import atomic_output
from hopper_rt.config.schema import Config, DacScaling

__all__ = ["serve"]

# Wake this long before a tick and poll from there: select()'s wake-up is late by tens of
# µs (more on a loaded VM), and a tick late by that much is still well inside 1 ms.
_SPIN_S = 0.0002
_IDLE_S = 0.005  # longest wait with nothing scheduled (select wakes at once on bytes)
_STOP_POLL_S = 0.005  # how often a (possibly cross-process) stop event is checked


class _Event(Protocol):
    def is_set(self) -> bool: ...


def serve(config: Config, *, port_link: Path | None = None, faults: Sequence[FaultSpec] = (),
          lockstep: bool = False, duration_s: float | None = None,
          report_path: Path | None = None, on_ready: Callable[[str], None] | None = None,
          stop: _Event | None = None, dac: DacScaling = BOARD_DAC,
          sim_options: dict | None = None) -> dict:
    """Emulate the board on a new pseudo-terminal until ``duration_s``, ``stop``, SIGTERM
    or SIGINT; return (and write) the board's report.

    Parameters
    ----------
    config : Config
        The resolved configuration (the sim behind the board, the sample rate).
    port_link : Path, optional
        Make this symlink to the pty's device (an existing symlink is replaced); removed
        at the end if it still points there.
    faults : sequence of FaultSpec
        Faults to inject, times in board seconds (:mod:`drivers.serial.faults`).
    lockstep : bool
        True: one tick per COMMAND (deterministic, as fast as the host). False (default):
        free running by the wall clock at the configured rate.
    duration_s : float, optional
        Stop after this many wall-clock seconds; None: until stopped.
    report_path : Path, optional
        Write the report here as JSON (atomically: a reader never sees half a file).
    on_ready : callable, optional
        Called with the device name once the board listens (after the link is made).
    stop : threading.Event or multiprocessing.Event, optional
        Stop when it is set (checked every 5 ms).
    dac : DacScaling
        The board's valve DACs (its own hardware, not ``config.rig.scaling.dac``).
    sim_options : dict, optional
        Options of the simulated rig behind the board (``--driver-option``: ``seed``,
        ``ground``, ``drop_height_m``, ...).

    Returns
    -------
    dict
        :meth:`BoardEmulator.report` plus ``device``, ``port_link``, ``wall_time_s`` (s
        served) and ``tx_overflow_bytes`` (bytes discarded because nobody read them).

    Raises
    ------
    FileExistsError
        If ``port_link`` exists and is not a symlink (never overwrite a real file).
    """
    master, name, slave_fd = open_pty()
    # Raw from the start: a cooked slave would echo the board's own frames back to it
    # until a host opens the port in raw mode (pyserial does; `cat` would not).
    tty.setraw(slave_fd)
    stopping = threading.Event()
    restore = _install_signal_handlers(stopping)
    linked = False
    board: BoardEmulator | None = None
    t0 = time.monotonic()
    try:
        # The board first, then the link: a host that sees the link finds a board listening.
        board = BoardEmulator(config, master, lockstep=lockstep, faults=faults, dac=dac,
                              sim_options=sim_options)
        if port_link is not None:
            _link(port_link, name)
            linked = True
        if on_ready is not None:
            on_ready(name)
        end = None if duration_s is None else time.monotonic() + duration_s
        # Keep the collector off what lives for the whole run (the sim, and in a forked
        # child everything the parent had): a full collection over a big inherited heap
        # stops the board for 50-250 ms, which the host rightly calls a stale sample.
        gc.collect()
        gc.freeze()
        _ordinary_scheduling()
        try:
            _run(board, master, end, stop, stopping)
        finally:
            gc.unfreeze()
    finally:
        report = None
        if board is not None:
            report = board.report()
            report["stopped_by_signal"] = getattr(stopping, "signal", None)
            report.update(device=name, port_link=None if port_link is None else str(port_link),
                          wall_time_s=time.monotonic() - t0,
                          tx_overflow_bytes=master.overflow_bytes)
            if report_path is not None:
                _write_json(Path(report_path), report)
        restore()
        if linked:
            _unlink(port_link, name)
        master.close()
        os.close(slave_fd)
    return report


def _ordinary_scheduling() -> None:
    """The emulator is a simulation, not the real-time side: never SCHED_FIFO (a process
    forked from a running host loop would inherit it, and two spinning real-time tasks on
    few cores starve each other and the log writer, then get throttled by the kernel)."""
    with contextlib.suppress(OSError, AttributeError):
        if os.sched_getscheduler(0) != os.SCHED_OTHER:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


def _run(board: BoardEmulator, master: PtyMaster, end: float | None, stop: _Event | None,
         stopping: threading.Event) -> None:
    """The board's loop: step, then wait for bytes or until just before the next tick."""
    fd = master.fd
    next_check = 0.0
    while not stopping.is_set():
        now = time.monotonic()
        if end is not None and now >= end:
            return
        if stop is not None and now >= next_check:
            if stop.is_set():
                return
            next_check = now + _STOP_POLL_S
        board.step()
        tick = board.next_tick_s
        now = time.monotonic()
        wait = _IDLE_S if tick is None else tick - now - _SPIN_S
        if end is not None:
            wait = min(wait, end - now)
        if wait > 0:
            # Wakes at once when the host writes: a lockstep COMMAND is answered at once.
            select.select([fd], [], [], wait)


def _install_signal_handlers(stopping: threading.Event) -> Callable[[], None]:
    """SIGTERM/SIGINT/SIGHUP set ``stopping`` and its ``signal`` (main thread only: Python
    allows no other); returns the function that puts the previous handlers back."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    previous = {sig: signal.getsignal(sig) for sig in (signal.SIGTERM, signal.SIGINT,
                                                       signal.SIGHUP)}

    def stop(signum, frame) -> None:
        stopping.signal = signum  # the caller's exit status says which
        stopping.set()

    for sig in previous:
        signal.signal(sig, stop)

    def restore() -> None:
        for sig, handler in previous.items():
            signal.signal(sig, handler)

    return restore


def _link(path: Path, target: str) -> None:
    """Point the symlink ``path`` at ``target``, replacing an existing symlink atomically."""
    if path.exists() and not path.is_symlink():
        raise FileExistsError(f"port link {path} exists and is not a symlink: not replaced")
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.unlink(missing_ok=True)
        tmp.symlink_to(target)
        os.replace(tmp, path)
    except OSError as err:
        raise DriverError(f"port link {path}: cannot make it there: "
                          f"{err.strerror or err}") from err


def _unlink(path: Path, target: str) -> None:
    """Remove the symlink ``path`` if it still points at ``target`` (another emulator may
    have taken it over since)."""
    try:
        if path.is_symlink() and os.readlink(path) == target:
            path.unlink()
    except OSError:
        pass


def _write_json(path: Path, data: dict) -> None:
    with atomic_output(path) as fh:  # created exclusively: no planted symlink followed
        fh.write(orjson.dumps(data, option=orjson.OPT_INDENT_2))
