"""Stop signals held while a helper process starts, so it is never caught half-born.

Ctrl-C and a closed terminal's SIGHUP reach the whole process group: the log writer, the
local workers of a sweep or a calibration, and the resource tracker that
:mod:`multiprocessing` starts for the log's shared memory. A child spawned now starts
with Python's default handlers until its own code sets its own: a SIGINT then was a
``KeyboardInterrupt`` traceback from the spawn bootstrap ("Process SpawnProcess-1:
Traceback ..."), and a SIGHUP killed the resource tracker (its warning, then a
``KeyError`` traceback when the ring was unlinked).

A blocked signal stays blocked across ``fork`` and ``exec``, and stays pending: a child
started inside :func:`stop_signals_held` receives a signal sent to the group only once it
unblocks it (:func:`release_stop_signals`, after setting its handlers), and a child that
never unblocks it (the resource tracker) never receives it. The parent's own mask is put
back at once, and a signal it got meanwhile is delivered then: none is lost.
"""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Iterator

#: The signals that stop a run (Ctrl-C, ``kill``, a closed terminal).
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


#: Sections of :func:`stop_signals_held` open now, and the stop signal that came in one.
_held = 0
_deferred: int | None = None


@contextlib.contextmanager
def stop_signals_held() -> Iterator[None]:
    """Block :data:`STOP_SIGNALS` in this thread (and so in any child started here), and
    hold this process's own stop (:func:`stop_like_ctrl_c`) until the block ends: a
    signal another thread takes still runs the handler, and an exception raised halfway
    through a spawn left the child reading half its start-up data ("EOFError: Ran out
    of input")."""
    global _held, _deferred
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    _held += 1
    try:
        yield
    finally:
        _held -= 1
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)
        if not _held and _deferred is not None:
            signum, _deferred = _deferred, None
            if signal.getsignal(signum) is _on_stop:  # (not a run loop's handler now)
                raise _stop_exception(signum)


def release_stop_signals() -> None:
    """In a child started in :func:`stop_signals_held`: its handlers are set, deliver."""
    signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)


class Stopped(KeyboardInterrupt):
    """SIGTERM or SIGHUP outside a run's loop (which has its own handlers): unwound like
    Ctrl-C (every ``finally`` runs: workers stopped, logs closed), with the status
    128 + the signal's number."""

    def __init__(self, signum: int) -> None:
        self.signum = signum
        super().__init__(f"stopped by {signal.Signals(signum).name}")

    @property
    def exit_status(self) -> int:
        return 128 + self.signum

    def __reduce__(self):  # a worker's stop travels to its parent with its signal
        return type(self), (self.signum,)


def stop_like_ctrl_c() -> None:
    """In this process, SIGTERM and SIGHUP raise :class:`Stopped` as SIGINT raises
    ``KeyboardInterrupt`` (the command line's main: by default they ended the process at
    once, its workers left running); inside :func:`stop_signals_held`, when it ends."""
    for sig in STOP_SIGNALS:
        signal.signal(sig, _on_stop)


def _on_stop(signum, frame) -> None:
    global _deferred
    if _held:
        _deferred = _deferred or signum
        return
    raise _stop_exception(signum)


def _stop_exception(signum: int) -> KeyboardInterrupt:
    return KeyboardInterrupt() if signum == signal.SIGINT else Stopped(signum)


def interrupted_status(err: KeyboardInterrupt) -> tuple[int, str]:
    """Exit status and words for a command stopped by ``err`` (Ctrl-C or :class:`Stopped`)."""
    if isinstance(err, Stopped):
        return err.exit_status, str(err)
    return 130, "interrupted"
