"""Where batch work runs: local processes or a Dask cluster, behind one small seam.

``sweep``, ``calibrate``, ``replay`` and the benches that fan out hand their tasks to an
:class:`Executor`: ``submit(fn, *args)`` gives a future (``result()``, ``cancel()``),
:meth:`Executor.as_completed` yields futures as they finish and :meth:`Executor.wait_first`
returns those done so far (waiting for one), in the style of :mod:`concurrent.futures`.
:func:`open_executor` picks the backend by what the user asked:

- ``scheduler=None``: local worker processes (:class:`LocalExecutor`), started with
  *spawn*, so a worker inherits no real-time scheduling, no MuJoCo state, no BLAS thread
  pool half-forked; ``jobs`` of them (default: the CPUs).
- ``scheduler="tcp://HOST:8786"``: the tasks go to that Dask distributed scheduler
  (:class:`DaskExecutor`, the optional extra ``pip install 'hopper-rt[cluster]'``); any
  worker with the same hopper-rt installed runs them.

A task is a module-level function and picklable, self-contained arguments (a config as
TOML text, a seed, a scenario), so its result is the same bit for bit whichever executor
ran it. Transport failures become :class:`ExecutorError`, one line each.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import multiprocessing
import os
import re
import signal
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from hopper_rt.errors import HopperError
from hopper_rt.held_signals import (
    STOP_SIGNALS,
    Stopped,
    release_stop_signals,
    stop_signals_held,
)

#: How long to wait for a Dask scheduler to answer, s.
CONNECT_TIMEOUT_S = 10.0
#: How much longer than its own timeout the Dask client is waited for, s.
CONNECT_GRACE_S = 5.0
CLUSTER_EXTRA = "pip install 'hopper-rt[cluster]'"
_ADDRESS = re.compile(r"^(tcp|tls|inproc|ws|wss)://[^\s/]+(:\d+)?/?$")


class ExecutorError(HopperError):
    """The executor cannot run the work: no Dask installed, no scheduler, a dead worker."""


class Executor:
    """What every executor offers (see the module docstring).

    Attributes
    ----------
    description : str
        For progress lines: ``"2 local processes"``, ``"Dask at tcp://...: 4 workers"``.
    workers : int
        How many tasks can run at once (for an ETA).
    """

    description = ""
    workers = 1

    def submit(self, fn: Callable, /, *args: Any):  # pragma: no cover - interface
        raise NotImplementedError

    def as_completed(self, futures: Iterable) -> Iterator:  # pragma: no cover
        raise NotImplementedError

    def wait_first(self, futures: Iterable) -> set:  # pragma: no cover
        """The futures of ``futures`` that are done, after waiting for at least one."""
        raise NotImplementedError

    def map(self, fn: Callable, *iterables: Iterable) -> list:
        """``[fn(*args) ...]`` in order (the first task's error is raised)."""
        futures = [self.submit(fn, *args) for args in zip(*iterables, strict=True)]
        try:
            return [f.result() for f in futures]
        except BaseException:
            for f in futures:
                f.cancel()
            raise

    def close(self) -> None:
        pass

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None and issubclass(exc_type, KeyboardInterrupt):
            self.interrupt()  # stopped: so are the tasks still running
        self.close()

    def interrupt(self) -> None:
        """Stop the tasks running now, as a Ctrl-C would (local workers only)."""


class LocalExecutor(Executor):
    """Worker processes on this machine (spawned), or the calling process for ``jobs=1``.

    Parameters
    ----------
    jobs : int
        Worker processes; 1 runs each task in the caller at ``submit`` (no pool: the
        simplest to debug, and what the tests' mocks can see).
    initializer : callable, optional
        Run once in each worker process (signal handlers).
    """

    def __init__(self, jobs: int, initializer: Callable[[], None] | None = None) -> None:
        self.workers = max(1, int(jobs))
        self._initializer = initializer
        self._pool = None
        if self.workers > 1:
            self._pool = self._new_pool()
            self.description = f"{self.workers} local processes"
        else:
            self.description = "this process"

    def _new_pool(self) -> cf.ProcessPoolExecutor:
        # (Its queues' locks may start multiprocessing's resource tracker: held too.)
        with stop_signals_held():
            return cf.ProcessPoolExecutor(
                max_workers=self.workers, mp_context=multiprocessing.get_context("spawn"),
                initializer=_worker_start, initargs=(self._initializer,))

    def submit(self, fn: Callable, /, *args: Any) -> cf.Future:
        if self._pool is not None:
            # A submit may spawn a worker: it starts with the stop signals held.
            with stop_signals_held():
                try:
                    return self._pool.submit(_run_task, fn, args)
                except cf.process.BrokenProcessPool:
                    # A worker died (killed, out of memory): the tasks the pool had get
                    # that error from result(); the ones still to come run on a new pool.
                    self._pool.shutdown(wait=False, cancel_futures=True)
                    self._pool = self._new_pool()
                    return self._pool.submit(_run_task, fn, args)
        future: cf.Future = cf.Future()
        try:
            future.set_result(fn(*args))
        except Exception as err:  # the caller sees it from result(), as from a pool
            future.set_exception(err)
        return future

    def as_completed(self, futures: Iterable) -> Iterator:
        return cf.as_completed(list(futures))

    def wait_first(self, futures: Iterable) -> set:
        return cf.wait(list(futures), return_when=cf.FIRST_COMPLETED).done

    def interrupt(self) -> None:
        # A worker spawned after the group's signal never had it, and would run the tasks
        # queued for it to their end while close() waits.
        for pid in list(getattr(self._pool, "_processes", None) or ()):
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGINT)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


class DaskExecutor(Executor):
    """Tasks on a Dask distributed cluster, through its scheduler at ``address``.

    Raises
    ------
    ExecutorError
        ``dask.distributed`` is not installed (the ``cluster`` extra), the address is
        malformed, or the scheduler does not answer within ``timeout_s``.
    """

    def __init__(self, address: str, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
        if not _ADDRESS.match(address):
            raise ExecutorError(f"--scheduler {address}: not a Dask scheduler address "
                                "(expected tcp://HOST:PORT, e.g. tcp://10.0.0.5:8786)")
        try:
            import distributed
        except ImportError as err:
            raise ExecutorError(f"--scheduler needs Dask's distributed client, which is not "
                                f"installed: {CLUSTER_EXTRA}") from err
        self._distributed = distributed
        self._client = _connect(distributed, address, timeout_s)
        self.workers = max(1, sum(w.get("nthreads", 1) for w in
                                  self._client.scheduler_info()["workers"].values()))
        self.description = f"Dask at {address}: {self.workers} worker thread(s)"

    def submit(self, fn: Callable, /, *args: Any):
        # pure=False: two equal tasks (the same point asked twice) are two runs, not one
        # cached result.
        return self._client.submit(fn, *args, pure=False)

    def as_completed(self, futures: Iterable) -> Iterator:
        return self._distributed.as_completed(list(futures), loop=self._client.loop)

    def wait_first(self, futures: Iterable) -> set:
        futures = list(futures)
        done = {f for f in futures if f.done()}
        if not done:  # (distributed.wait would look for a default client: there is none)
            done = {next(iter(self.as_completed(futures)))}
        return done | {f for f in futures if f.done()}

    def close(self) -> None:
        self._client.close()


def _connect(distributed, address: str, timeout_s: float):
    """A Dask client of the scheduler at ``address``, or :class:`ExecutorError` within
    about ``timeout_s``: the client is made in a thread that is waited for no longer (a
    listener that accepts and never speaks held ``Client(timeout=...)`` for minutes; one
    that answers garbage raised ``ValueError`` after 22 s)."""
    outcome: list = []

    def connect() -> None:
        try:
            outcome.append(distributed.Client(address, timeout=timeout_s,
                                              set_as_default=False))
        except BaseException as err:  # handed to the caller below
            outcome.append(err)

    worker = threading.Thread(target=connect, name="dask-connect", daemon=True)
    worker.start()
    worker.join(timeout_s + CONNECT_GRACE_S)
    hint = "start one with `dask scheduler` and workers with `dask worker ADDRESS`"
    if not outcome:
        raise ExecutorError(f"--scheduler {address}: no Dask scheduler answered within "
                            f"{timeout_s:g} s (something accepted the connection and said "
                            f"nothing); {hint}")
    got = outcome[0]
    if isinstance(got, (OSError, TimeoutError)):
        raise ExecutorError(f"--scheduler {address}: no Dask scheduler answered within "
                            f"{timeout_s:g} s ({got}); {hint}") from got
    if isinstance(got, BaseException):
        said = (str(got).splitlines() or [""])[0][:200]
        raise ExecutorError(f"--scheduler {address}: what answered is not a Dask scheduler "
                            f"({type(got).__name__}: {said}); {hint}") from got
    return got


# --- in a local worker process --------------------------------------------------------

#: In a local worker: a task is running (a stop signal outside one is only noted), and
#: the stop signal it got, if any.
_task_running = False
_stopped_by: int | None = None
#: How often a local worker checks that its parent is alive, s.
ORPHAN_CHECK_S = 1.0


def _worker_start(initializer: Callable[[], None] | None) -> None:
    """A local worker's first code: a stop signal during a task ends the task, one while
    it is idle the tasks it is handed afterwards (the pool's queue holds a few more than
    it runs: its parent is stopping); then ``initializer`` (its own handlers, if any),
    then the signals held since its spawn are let through."""
    for sig in STOP_SIGNALS:
        signal.signal(sig, _stop_in_task)
    if initializer is not None:
        initializer()
    release_stop_signals()
    threading.Thread(target=_exit_when_orphaned, args=(os.getppid(),), daemon=True,
                     name="hopper-rt-parent-watch").start()


def _exit_when_orphaned(parent: int) -> None:
    """A pool's idle worker waits on its queue for ever once its parent is gone (killed):
    it ends then, within :data:`ORPHAN_CHECK_S`."""
    while os.getppid() == parent:
        time.sleep(ORPHAN_CHECK_S)
    os._exit(1)


def _stop_in_task(signum, frame) -> None:
    global _stopped_by
    _stopped_by = signum
    if _task_running:  # the pool hands it back, signal and all, as the task's result
        raise Stopped(signum)


def note_stopped(signum: int) -> None:
    """In a local worker: a task that caught a stop signal itself (a control loop's own
    handlers) says so, so the tasks the worker is still handed end too, as after a signal
    this module caught."""
    global _stopped_by
    _stopped_by = signum


def _run_task(fn: Callable, args: tuple) -> Any:
    global _task_running
    if _stopped_by is not None:  # stopped while idle: the tasks it is still handed end
        raise Stopped(_stopped_by)
    _task_running = True
    try:
        return fn(*args)
    finally:
        _task_running = False


def open_executor(jobs: int | None = None, scheduler: str | None = None,
                  initializer: Callable[[], None] | None = None,
                  max_useful: int | None = None) -> Executor:
    """The executor the user asked for (see the module docstring).

    Parameters
    ----------
    jobs : int, optional
        Local worker processes (default: the CPUs, at most ``max_useful``).
    scheduler : str, optional
        A Dask scheduler's address; then ``jobs`` must be None.
    initializer : callable, optional
        Run in each local worker process (not on Dask workers, which the cluster owns).
    max_useful : int, optional
        The number of tasks: no more local workers than that.
    """
    if scheduler is not None:
        if jobs is not None:
            raise ExecutorError("--jobs and --scheduler: choose one (the cluster decides "
                                "how many tasks run at once)")
        return DaskExecutor(scheduler)
    if jobs is None:
        jobs = os.cpu_count() or 1
        if max_useful is not None:
            jobs = max(1, min(jobs, max_useful))
    return LocalExecutor(jobs, initializer)


def worker_died(err: BaseException) -> bool:
    """Whether ``err`` says a worker process died (not that the task raised)."""
    if isinstance(err, cf.process.BrokenProcessPool):
        return True
    return type(err).__name__ == "KilledWorker"  # distributed's, without importing it
