"""The control loop's side of logging: :class:`LogWriter`.

::

    from hopper_rt.mcaplog import LogWriter, run_topics

    log = LogWriter("logs/run.mcap", {"hopper-rt": {"version": v, "driver": "sim",
                                                    "seed": "1"}},
                    run_topics(sim=True))
    log.start()                                 # spawns the writer process
    ...
    log.log("/state", t_ns, state_record)       # per tick: never blocks
    log.log("/loop/tick", t_ns, timing_record)  # the writer makes the 1 Hz /loop rows
    ...
    stats = log.close()                         # drains, finishes the indexed file

``log()`` packs the record's fields into the shared-memory ring (see
:mod:`hopper_rt.mcaplog.ring`) and returns; everything else (JSON, MCAP, compression, the
file) happens in the writer process (:mod:`hopper_rt.mcaplog.sink`). Start the writer
before the loop takes a real-time priority or pins itself to a CPU: the writer process
inherits both (it drops an inherited real-time policy, but not the CPU mask).
"""

from __future__ import annotations

import atexit
import contextlib
import multiprocessing
import operator
import os
import signal
import struct
import time
from collections.abc import Mapping, Sequence

from hopper_rt import __version__
from hopper_rt.held_signals import stop_signals_held
from hopper_rt.mcaplog.errors import LogError, WriterLost, one_line
from hopper_rt.mcaplog.format import resolve_compression
from hopper_rt.mcaplog.ring import MAX_TOPICS, Ring, slot_size_for
from hopper_rt.mcaplog.sink import WriterJob, writer_main
from hopper_rt.mcaplog.topics import (
    DEFAULT_CHUNK_SIZE,
    LOOP,
    LOOP_TICK,
    Topic,
    encode_str,
    run_topics,
)
from hopper_rt.mcaplog.writer_process import _process_stat, _stop, _wait_reply
from hopper_rt.mcaplog.writer_stats import LogStats

DEFAULT_RING_SLOTS = 32768
"""6.5 s of 5 records per tick at 1 kHz (16 MiB with the 512-byte slots of /events)."""
"""Chunk size in bytes, before compression; the timed flush usually closes chunks first."""


class LogWriter:
    """Hands records to a writer process that writes them to an MCAP file.

    One producer: call :meth:`log` from one thread only (the loop's). Usable as a context
    manager (started on entry, closed on exit).

    Parameters
    ----------
    path : str or os.PathLike
        The MCAP file to write (replaced if it exists).
    metadata : mapping of str to mapping of str to str, optional
        MCAP metadata records, name -> key -> value, written at the start of the file, e.g.
        ``{"hopper-rt": {"version": ..., "driver": ..., "seed": ...},
        "config": {"toml": ...}}``.
    topics : sequence of Topic, optional
        The topics of this run (default :func:`run_topics` without ``/sim/truth``).
    chunk_size : int
        MCAP chunk size in bytes (before compression).
    flush_interval_s : float
        The open chunk is closed and the file flushed at least this often: the most a
        SIGKILL of both processes can lose, beyond what the ring held.
    compression : str
        ``"auto"`` (zstd if installed, else lz4, else none), ``"zstd"``, ``"lz4"``,
        ``"none"``.
    ring_slots : int
        Ring capacity in records (a power of two).
    print_hops : bool
        The writer prints each ``/hop`` as a table row on stdout.
    fsync : bool
        Also ``fsync`` the file at every flush (survives power loss, costs disk time).
    start_method : str
        ``multiprocessing`` start method of the writer process (``"spawn"`` or
        ``"forkserver"``; never ``"fork"`` from a threaded loop).
    wait_when_full : bool
        :meth:`log` waits for room in a full ring instead of dropping the record (a
        lockstep run, which has no deadline and must never drop); it still never waits
        on a writer that is dead or has stopped taking records (:meth:`health`).
    stall_s : float
        The writer has not taken a record for this long while records waited: stalled
        (stopped, hung, or stuck on a full disk). With ``wait_when_full`` (no deadline)
        only if it is also stopped or spent this much CPU meanwhile (hung): one that a
        busy machine did not schedule is slow, not stalled.
    fault_on_drop : bool
        A record dropped from a full ring is a fault of the run (:attr:`fault_on_drop`,
        read by the loop); False lets a run go on with a gap in its record.
    live : (str, int), optional
        Also serve every channel live over the Foxglove WebSocket protocol at (host, port),
        from the writer process (:mod:`~hopper_rt.mcaplog.live`); :attr:`live_port` is the
        port once started.
    """

    def __init__(self, path: str | os.PathLike, metadata: Mapping | None = None,
                 topics: Sequence[Topic] | None = None, *,
                 chunk_size: int = DEFAULT_CHUNK_SIZE, flush_interval_s: float = 0.2,
                 compression: str = "auto", ring_slots: int = DEFAULT_RING_SLOTS,
                 print_hops: bool = False, fsync: bool = False, start_method: str = "spawn",
                 wait_when_full: bool = False, stall_s: float = 0.5,
                 fault_on_drop: bool = False, live: tuple[str, int] | None = None):
        self.path = os.path.abspath(os.fspath(path))
        self.metadata = _check_metadata(metadata or {}, self.path)
        self.topics = tuple(run_topics() if topics is None else topics)
        names = [t.name for t in self.topics]
        if len(set(names)) != len(names):
            raise LogError(f"{self.path}: a topic is listed twice in {names}")
        if len(names) > MAX_TOPICS:
            raise LogError(f"{self.path}: at most {MAX_TOPICS} topics, not {len(names)}")
        if chunk_size < 1024 or not flush_interval_s > 0:
            raise LogError(f"{self.path}: chunk_size must be >= 1024 and flush_interval_s > 0")
        self.chunk_size = chunk_size
        self.flush_interval_s = float(flush_interval_s)
        resolve_compression(compression)  # LogError now for an unknown or missing one
        self.compression = compression
        self.ring_slots = ring_slots
        self.print_hops = print_hops
        self.fsync = fsync
        self.start_method = start_method
        self.wait_when_full, self.stall_s = wait_when_full, float(stall_s)
        self.live = live
        #: The live view's port once started (``live`` given; port 0 picks a free one).
        self.live_port: int | None = None
        self.fault_on_drop = fault_on_drop and not wait_when_full
        self._progress = (-1, 0.0)  # (records consumed, monotonic time it was seen)
        self._overdue_cpu_s: float | None = None  # the writer's CPU time when overdue
        self._layouts = [t.layout for t in self.topics]  # LogError for a bad record type
        self._entries: dict[str, tuple] = {}
        for tid, (topic, layout) in enumerate(zip(self.topics, self._layouts, strict=True)):
            if topic.name == LOOP.name:
                continue  # written by the writer process from /loop/tick
            getter = operator.attrgetter(*layout.fields)
            if len(layout.fields) == 1:
                getter = _one_tuple(getter)
            packer = struct.Struct("<HHQq" + layout.fmt[1:])
            self._entries[topic.name] = (tid, packer, getter, layout.size, layout.str_indices,
                                         topic.record_class, len(layout.fields))
        self._ring: Ring | None = None
        self._process = None
        self._conn = None
        self._final = None  # the exited writer's last message, once health() read it
        self.stats: LogStats | None = None

    # lifecycle --------------------------------------------------------------------------
    def start(self, timeout_s: float = 30.0) -> LogWriter:
        """Create the ring, start the writer process and wait until the file is open.

        Raises
        ------
        LogError
            Already started, the file cannot be created, or the writer did not come up.
        """
        if self._ring is not None or self.stats is not None:
            raise LogError(f"{self.path}: the log writer was already started")
        ctx = multiprocessing.get_context(self.start_method)
        ring = Ring.create(self.ring_slots, slot_size_for([la.size for la in self._layouts]))
        job = WriterJob(
            path=self.path, ring_name=ring.name,
            topics=tuple((t.name, la, t.internal)
                         for t, la in zip(self.topics, self._layouts, strict=True)),
            metadata=self.metadata, chunk_size=self.chunk_size,
            compression=self.compression, flush_interval_s=self.flush_interval_s,
            fsync=self.fsync, print_hops=self.print_hops, parent_pid=os.getpid(),
            library=f"hopper-rt {__version__}", live=self.live,
        )
        parent_conn, child_conn = ctx.Pipe(duplex=True)
        process = ctx.Process(target=writer_main, args=(job, child_conn),
                              name="hopper-rt-log", daemon=False)
        try:
            try:
                with stop_signals_held():  # the writer's until it has set its handlers
                    process.start()
            except Exception as err:
                raise LogError(one_line(f"{self.path}: cannot start the log writer: {err}")) \
                    from err
            child_conn.close()
            reply = _wait_reply(parent_conn, process, timeout_s)
        except BaseException:  # also stopped (Ctrl-C, SIGTERM, SIGHUP) while it came up
            if process.pid is not None:  # (one stopped inside start() sees us gone)
                _stop(process)
            ring.close(unlink=True)
            raise
        if reply is None or reply[0] != "ready":
            if reply is None:
                why = f"{self.path}: the log writer did not start within {timeout_s:g} s"
            elif reply[0] == "dead":
                why = f"{self.path}: the log writer exited (code {reply[1]}) before it was ready"
            else:
                why = reply[1]
            _stop(process)
            ring.close(unlink=True)
            raise LogError(one_line(why))
        self._ring, self._process, self._conn = ring, process, parent_conn
        self.live_port = (reply[1] or {}).get("live_port")
        atexit.register(self._at_exit)
        return self

    def __enter__(self) -> LogWriter:
        if self._ring is None:
            self.start()
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        try:
            self.close()
        except LogError as close_err:
            if exc is None:
                raise
            exc.add_note(f"and closing the log failed: {close_err}")  # keep the first error
        return False

    # the fast path ----------------------------------------------------------------------
    def log(self, topic: str, log_time_ns: int, record) -> bool:
        """Hand one record to the writer; never blocks.

        Parameters
        ----------
        topic : str
            A topic name of this writer (``/loop`` rows come from ``/loop/tick``).
        log_time_ns : int
            The record's log time, ns (MCAP ``log_time`` and ``publish_time``).
        record : dataclass instance or tuple
            The topic's record, or a plain tuple of its field values in field order.

        Returns
        -------
        bool
            False if the ring was full and the record dropped (and counted).

        Raises
        ------
        LogError
            Not started, unknown topic, or a record that does not fit the topic.
        """
        try:
            tid, packer, getter, size, strs, cls, n = self._entries[topic]
        except KeyError:
            raise self._unknown(topic) from None
        ring = self._ring
        if ring is None:
            raise LogError(f"{self.path}: log() before start() or after close()")
        kind = type(record)
        if kind is tuple:
            values = record
        elif kind is cls:
            values = getter(record)
        else:
            raise LogError(f"{topic}: expected a {cls.__name__} or a tuple, got {kind.__name__}")
        if self.wait_when_full and not ring.has_room():
            self._wait_for_room()
        try:
            if strs:
                values = list(values)
                for i in strs:
                    values[i] = encode_str(values[i])
            return ring.push(tid, log_time_ns, packer, size, values)
        except (struct.error, TypeError, AttributeError, IndexError) as err:
            raise LogError(one_line(f"{topic}: record does not fit {cls.__name__} ({n} fields): "
                                    f"{err}")) from err

    def _wait_for_room(self) -> None:
        """Wait while the writer drains a full ring (lockstep); LogError if it cannot."""
        while not self._ring.has_room():
            problem = self.health()
            if problem is not None:
                raise WriterLost(problem)
            time.sleep(0.0005)

    def health(self, now_s: float | None = None) -> str | None:
        """Why the writer can no longer keep the record, or None while it can: the process
        is gone, or records have waited ``stall_s`` without it taking one. A system call
        (is the process alive): every few ticks, not every tick."""
        ring, process = self._ring, self._process
        if ring is None:
            return None
        if not process.is_alive():
            error = self._exit_error()
            if error is not None:  # it wrote what it could, finished the file and exited
                return (f"the log writer stopped on an error ({error}): the run's record "
                        "is lost from here on")
            return (f"the log writer died (exit code {process.exitcode}): the run's record "
                    "is lost from here on")
        now = time.monotonic() if now_s is None else now_s
        consumed = ring.consumed
        if consumed != self._progress[0] or ring.head == consumed:
            self._progress = (consumed, now)
            self._overdue_cpu_s = None
        elif now - self._progress[1] > self.stall_s and self._stalled():
            return (f"the log writer has taken no record for {now - self._progress[1]:.2f} s "
                    f"with {ring.head - consumed} waiting (stopped, hung or disk full; "
                    f"limit {self.stall_s:g} s)")
        return None

    def _stalled(self) -> bool:
        """Whether the writer, overdue by the wall clock, has stalled. In real time, yes:
        the run's deadlines are the wall clock's. A lockstep run (``wait_when_full``) has
        none: only a writer stopped (SIGSTOP) or burning ``stall_s`` of CPU without taking
        a record (hung) has stalled, not one that a busy machine left unscheduled (which
        ended --fast runs as "the log writer has taken no record for 0.53 s")."""
        if not self.wait_when_full:
            return True
        stat = _process_stat(self._process.pid)
        if stat is None:  # no /proc here: the wall clock is all there is to go by
            return True
        state, cpu_s = stat
        if self._overdue_cpu_s is None:
            self._overdue_cpu_s = cpu_s
        return state in "Tt" or cpu_s - self._overdue_cpu_s >= self.stall_s

    def _exit_error(self) -> str | None:
        """The error an exited writer reported in its last message (kept for close())."""
        if self._final is None:
            with contextlib.suppress(EOFError, OSError):
                if self._conn.poll(0):
                    self._final = self._conn.recv()
        final = self._final
        if final is not None and final[0] == "done" and isinstance(final[1], dict):
            return final[1].get("error")
        return final[1] if final is not None and final[0] == "error" else None

    @property
    def dropped(self) -> int:
        """Records dropped so far because the ring was full."""
        if self._ring is not None:
            return self._ring.dropped
        return self.stats.dropped if self.stats is not None else 0

    @property
    def shm_name(self) -> str | None:
        """Name of the ring's shared-memory segment while started (for diagnostics)."""
        return self._ring.name if self._ring is not None else None

    @property
    def writer_pid(self) -> int | None:
        """Process id of the writer process once started."""
        return self._process.pid if self._process is not None else None

    @property
    def running(self) -> bool:
        """Whether the writer process is alive (a system call: not for every tick)."""
        return self._process is not None and self._process.is_alive()

    # the end ----------------------------------------------------------------------------
    def close(self, timeout_s: float = 10.0) -> LogStats:
        """Tell the writer to drain the ring and finish the file; wait for it.

        Idempotent. Returns the stats (also kept as :attr:`stats`).

        Raises
        ------
        LogError
            The writer failed or did not finish within ``timeout_s`` (it is then
            terminated, which still finishes the file when the process can).
        """
        if self.stats is not None:
            return self.stats
        ring, process, conn = self._ring, self._process, self._conn
        if ring is None:
            self.stats = LogStats(self.path, ended="never-started")
            return self.stats
        with contextlib.suppress(AttributeError):
            atexit.unregister(self._at_exit)
        with contextlib.suppress(OSError):
            os.kill(process.pid, signal.SIGCONT)  # a stopped writer can still finish the file
            conn.send("close")  # after the last head store: the pipe orders them
        reply = self._final or _wait_reply(conn, process, timeout_s, want="done")
        process.join(timeout=5.0 if reply is not None and reply[0] == "done" else 0.1)
        if process.is_alive():
            _stop(process)
        dropped = ring.dropped
        ring.close(unlink=True)
        conn.close()
        self._ring = None
        if reply is None or reply[0] != "done":
            self.stats = LogStats(self.path, dropped=dropped, ended="error")
            if reply is None:
                why = f"the log writer did not finish within {timeout_s:g} s"
            elif reply[0] == "dead":
                why = f"the log writer died (exit code {reply[1]})"
            else:
                why = f"the log writer failed: {reply[1]}"
            raise LogError(one_line(f"{self.path}: {why}; if the file is incomplete, recover "
                                    "it with `hopper-rt log recover`"))
        data = reply[1]
        error = data.pop("error", None)
        self.stats = LogStats(**{k: v for k, v in data.items()
                                 if k in LogStats.__dataclass_fields__})
        if error:
            raise LogError(one_line(f"{self.path}: the log writer failed: {error}"))
        return self.stats

    def _at_exit(self) -> None:
        with contextlib.suppress(Exception):
            self.close()

    def _unknown(self, topic) -> LogError:
        if topic == LOOP.name:
            return LogError(f"{LOOP.name} is computed by the log writer; log TimingRecords on "
                            f"{LOOP_TICK.name}")
        known = ", ".join(self._entries)
        return LogError(f"unknown log topic {topic!r}; known: {known}")


def _one_tuple(getter):
    return lambda record: (getter(record),)


def _check_metadata(metadata: Mapping, path: str) -> dict[str, dict[str, str]]:
    out = {}
    for name, data in metadata.items():
        if not isinstance(name, str) or not isinstance(data, Mapping):
            raise LogError(f"{path}: metadata must map names to dicts of str, "
                           f"got {name!r}: {type(data).__name__}")
        for key, value in data.items():
            if not (isinstance(key, str) and isinstance(value, str)):
                raise LogError(f"{path}: metadata {name!r}: keys and values must be str, "
                               f"got {key!r}: {type(value).__name__}")
        out[name] = dict(data)
    return out
