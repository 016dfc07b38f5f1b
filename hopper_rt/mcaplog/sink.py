"""The writer process: ring buffer in, MCAP file out.

:func:`writer_main` is the process's entry point (started by
:class:`~hopper_rt.mcaplog.writer.LogWriter`; importable, so ``spawn`` and ``forkserver``
work). It drains the ring, decodes each record to a dict, encodes it as JSON with
:mod:`orjson` and writes it with :class:`~hopper_rt.mcaplog.mcapfile.GroupedWriter` (chunk
groups, messages packed without an object each); it turns the loop's per-tick
``/loop/tick`` timings into the 1 Hz ``/loop`` rows, and can print each ``/hop`` as a
table row so the loop never touches the terminal.

Crash safety: every ``flush_interval_s`` every group's open chunk is closed and written
with its message indexes, and the file flushed to the OS. A SIGKILL of
both processes therefore loses at most the last interval plus what the ring still held.
If the parent dies without closing the log, the writer notices (its parent pid changes, or
the control pipe reaches end of file), drains the ring and finishes the file cleanly.
"""

from __future__ import annotations

import contextlib
import os
import signal
import struct
import sys
import time
from dataclasses import dataclass
from math import isfinite, nan

import orjson

from hopper_rt.held_signals import release_stop_signals
from hopper_rt.mcaplog.errors import LogError, one_line
from hopper_rt.mcaplog.format import resolve_compression
from hopper_rt.mcaplog.loopstats import LoopStats
from hopper_rt.mcaplog.mcapfile import GroupedWriter
from hopper_rt.mcaplog.ring import SLOT_HEADER_BYTES, Ring
from hopper_rt.mcaplog.topics import (
    CHUNK_GROUPS,
    END_METADATA,
    FOXGLOVE_LOG,
    LOOP,
    LOOP_TICK,
    Layout,
    chunk_group,
    decode_str,
    event_log_message,
)
from hopper_rt.stdout import print_or_discard

HOP_TOPIC = "/hop"
_POLL_S = 0.002  # idle sleep between ring polls
_BATCH = 4096
_DRAIN_S = 10.0  # at most this long to drain the ring at the end


@dataclass(frozen=True)
class WriterJob:
    """Everything the writer process needs, as plain picklable data.

    ``topics[i]`` is ``(name, layout, internal)`` of topic id ``i``.
    """

    path: str
    ring_name: str
    topics: tuple[tuple[str, Layout, bool], ...]
    metadata: dict[str, dict[str, str]]
    chunk_size: int
    compression: str
    flush_interval_s: float
    fsync: bool
    print_hops: bool
    parent_pid: int  # the LogWriter's process (for diagnostics)
    library: str
    live: tuple[str, int] | None = None  # serve the channels live here (host, port)


class FileSink:
    """The MCAP side of the writer process: channels, messages, ``/loop`` rows, the end.

    Raises
    ------
    LogError
        The file cannot be created.
    """

    def __init__(self, job: WriterJob, ring: Ring):
        self.job = job
        self.ring = ring
        # The live server first: if it cannot start, no log file is left behind.
        self.live = self.live_index = None
        if job.live is not None:
            from hopper_rt.mcaplog.live import LiveServer

            shown = [(tid, name, layout) for tid, (name, layout, internal)
                     in enumerate(job.topics) if not internal]
            self.live = LiveServer(*job.live, [(name, layout.title, layout.schema)
                                               for _, name, layout in shown])
            self.live_index = {tid: i for i, (tid, _, _) in enumerate(shown)}
        try:
            # Exclusively: a second run given the same path must not overwrite the first.
            self.file = open(job.path, "xb")  # noqa: SIM115 - closed in finish()
        except FileExistsError:
            raise LogError(f"{job.path}: exists; a run never overwrites a log (another run "
                           "writes or wrote it): choose another --log or move it") from None
        except OSError as err:
            raise LogError(f"cannot write the log {job.path}: {err.strerror}") from err
        self.mcap = GroupedWriter(self.file, groups=len(CHUNK_GROUPS),
                                  chunk_size=job.chunk_size,
                                  compression=resolve_compression(job.compression))
        self.mcap.start(profile="", library=job.library)
        n = len(job.topics)
        self.names = [layout.fields for _, layout, _ in job.topics]
        self.strs = [layout.str_indices for _, layout, _ in job.topics]
        self.floats = [tuple(i for i, k in enumerate(layout.kinds) if k == "float")
                       for _, layout, _ in job.topics]
        self.unpack = [struct.Struct(layout.fmt).unpack_from for _, layout, _ in job.topics]
        self.channel: list[int | None] = [None] * n
        self.counts = [0] * n
        for tid, (name, layout, internal) in enumerate(job.topics):
            if internal:
                continue
            schema_id = self.mcap.register_schema(name=layout.title, encoding="jsonschema",
                                                  data=layout.schema)
            self.channel[tid] = self.mcap.register_channel(topic=name, message_encoding="json",
                                                           schema_id=schema_id)
        self.group = [chunk_group(name) for name, _, _ in job.topics]
        ids = {name: tid for tid, (name, _, _) in enumerate(job.topics)}
        self.tick_id = ids.get(LOOP_TICK.name, -1)
        self.loop_id = ids.get(LOOP.name, -1)
        self.hop_id = ids.get(HOP_TOPIC, -1) if job.print_hops else -1
        # Topics whose records go out as foxglove.Log (/events).
        self.as_log = {tid for tid, (_, layout, _) in enumerate(job.topics)
                       if layout.title == FOXGLOVE_LOG}
        self.loop_stats = LoopStats(ring.dropped_total)
        self.loop_rows = 0
        self.ticks = 0
        self.clamped_times = 0
        for name, data in job.metadata.items():
            self.mcap.add_metadata(name, data)
        self.file.flush()
        self._last_hop: dict | None = None  # the table's hop that has begun

    # per record ---------------------------------------------------------------------------
    def handle(self, topic_id: int, stamp: int, log_time_ns: int, slot: bytes) -> None:
        """One record from the ring (see :meth:`Ring.consume`)."""
        values = self.unpack[topic_id](slot, SLOT_HEADER_BYTES)
        if topic_id == self.tick_id:
            self.ticks += 1
            row = self.loop_stats.add(log_time_ns, *values)
            if row is not None:
                self._write_loop_row(row)
            return
        if self.channel[topic_id] is None:
            return
        self.write(topic_id, log_time_ns, values, stamp - 1)
        if topic_id == self.hop_id:
            self.print_hop(dict(zip(self.names[topic_id], values, strict=True)))

    def write(self, topic_id: int, log_time_ns: int, values: tuple, sequence: int) -> None:
        """Write one message (``values`` in field order, ``str`` fields still bytes)."""
        names = self.names[topic_id]
        message = dict(zip(names, values, strict=True))
        for i in self.strs[topic_id]:
            message[names[i]] = decode_str(values[i])
        for i in self.floats[topic_id]:
            if not isfinite(values[i]):  # JSON has no NaN: left out (the schema says so)
                del message[names[i]]
        if log_time_ns < 0:  # MCAP times are unsigned
            log_time_ns = 0
            self.clamped_times += 1
        if topic_id in self.as_log:
            message = event_log_message(log_time_ns, message.get("t_s", nan),
                                        message["kind"], message["text"])
        data = orjson.dumps(message)
        self.mcap.add_message(self.group[topic_id], self.channel[topic_id], log_time_ns,
                              data, log_time_ns, sequence & 0xFFFFFFFF)
        self.counts[topic_id] += 1
        if self.live is not None:
            self.live.log(self.live_index[topic_id], data, log_time_ns)

    def _write_loop_row(self, row: tuple[int, tuple]) -> None:
        if self.loop_id >= 0:
            self.write(self.loop_id, row[0], row[1], self.loop_rows)
            self.loop_rows += 1

    def print_hop(self, hop: dict) -> None:
        """A table row on stdout for the hop that ended at this ``/hop`` record (the header
        and its legend before the first): each row is ONE hop, touchdown to touchdown,
        numbered as the log's ``/hop`` and ``hopper-rt plot`` number it: the demand it was
        given, the period it hopped, the error, and the ``V_c`` it got at its touchdown."""
        rows = []
        began, self._last_hop = self._last_hop, hop
        if began is None:
            rows += [f"{'hop':>6} {'demand s':>9} {'period s':>9} {'error ms':>9} "
                     f"{'V_c V':>7} {'saturated':>9}",
                     "       (a row per hop, touchdown to touchdown; error = demand - "
                     "period; V_c: its stance command)"]
        else:
            clipped = " clipped" if began["demand_clipped"] else ""
            rows.append(f"{began['hop']:>6d} {hop['demand_s']:>9.4f} {hop['period_s']:>9.4f} "
                        f"{hop['error_s'] * 1e3:>9.2f} {began['v_c']:>7.3f} "
                        f"{'yes' if began['saturated'] else 'no':>9}{clipped}")
        # A reader that went away (`run | head`) ends the table, never the log.
        if not print_or_discard(print, "\n".join(rows), flush=True):
            self.hop_id = -1

    # over time ------------------------------------------------------------------------
    def flush(self) -> None:
        """Close the open chunk, write it and flush the file to the OS (and to disk if
        ``fsync``)."""
        self.mcap.flush()
        if self.job.fsync:
            os.fsync(self.file.fileno())

    def finish(self, ended: str, error: str | None) -> dict:
        """Write the last ``/loop`` row, the end metadata and the summary; close the file.

        Returns the run's stats as a plain dict (see :class:`LogStats`).
        """
        row = self.loop_stats.flush()
        if row is not None:
            self._write_loop_row(row)
        names = [name for name, _, _ in self.job.topics]
        dropped_by = dict(zip(names, self.ring.dropped_by_topic(len(names)), strict=True))
        dropped_by = {k: v for k, v in dropped_by.items() if v}
        messages = {name: self.counts[tid] for tid, name in enumerate(names)
                    if self.channel[tid] is not None}
        stats = {
            "path": self.job.path,
            "messages": messages,
            "ticks": self.ticks,
            "dropped": self.ring.dropped_total(),
            "dropped_by_topic": dropped_by,
            "corrupt": self.ring.corrupt,
            "ended": ended,
            "error": error,
        }
        # The last chunk first: a file cut right after the closing metadata then holds
        # every message that metadata counts.
        self.flush()
        self.mcap.add_metadata(END_METADATA, {
            "ended": ended,
            "messages": str(sum(messages.values())),
            "ticks": str(self.ticks),
            "dropped": str(stats["dropped"]),
            "dropped_by_topic": orjson.dumps(dropped_by).decode(),
            "corrupt": str(self.ring.corrupt),
            "error": error or "",
        })
        self.mcap.finish()
        self.file.flush()
        with contextlib.suppress(OSError):
            os.fsync(self.file.fileno())
        self.file.close()
        if self.live is not None:  # after the file: a viewer never holds up the record
            self.live.close()
        stats["bytes"] = os.path.getsize(self.job.path)
        return stats


# --- the process ----------------------------------------------------------------------


class _Flags:
    terminate = False
    ppid = 0


def _settle(flags: _Flags) -> None:
    """Signals and scheduling of the writer process.

    Ctrl-C (and a closed terminal's SIGHUP) reaches the whole foreground process group: the
    writer ignores SIGINT and SIGHUP and lets the loop decide (it closes the log). SIGTERM
    drains and finishes the file. A real-time policy inherited from the loop is dropped:
    the writer must never compete with it.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGHUP, signal.SIG_IGN)  # a closed terminal: the loop decides too

    def on_term(signum, frame):
        flags.terminate = True

    signal.signal(signal.SIGTERM, on_term)
    release_stop_signals()  # held from the spawn (hopper_rt.held_signals)
    if hasattr(os, "sched_getscheduler"):
        with contextlib.suppress(OSError):
            if os.sched_getscheduler(0) in (os.SCHED_FIFO, os.SCHED_RR):
                os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


def writer_main(job: WriterJob, conn) -> None:
    """Entry point of the writer process (``conn``: its end of the control pipe)."""
    flags = _Flags()
    flags.ppid = os.getppid()  # the LogWriter's process (spawn) or the fork server
    _settle(flags)
    try:
        ring = Ring.attach(job.ring_name)
    except LogError as err:
        _tell(conn, ("error", str(err)))
        return
    try:
        sink = FileSink(job, ring)
    except Exception as err:  # report at start(), in one line
        text = str(err) if isinstance(err, LogError) else f"{job.path}: {type(err).__name__}: {err}"
        _tell(conn, ("error", one_line(text)))
        ring.close()
        return
    cpu_start = time.process_time()  # user + system of this process, from here
    ended, error = "closed", None
    try:
        conn.send(("ready", {"live_port": None if sink.live is None else sink.live.port}))
    except OSError:  # the parent went before the run began (stopped): finish the file
        ended = "parent-died"
    try:
        if ended != "parent-died":
            ended = _run(job, ring, sink, conn, flags)
    except Exception as err:  # keep what was written: finish the file below
        ended, error = "error", one_line(f"{type(err).__name__}: {err}")
    try:
        stats = sink.finish(ended, error)
    except Exception as err:  # the first error is the one to report (a full disk fails
        # the run's writes first, then the finish)
        stats = {"path": job.path, "ended": "error",
                 "error": error or one_line(f"finishing the file: {type(err).__name__}: {err}")}
    stats["cpu_s"] = time.process_time() - cpu_start
    if ended == "parent-died":
        ring.close(unlink=True)  # nobody else will
    else:
        ring.close()
        with contextlib.suppress(OSError):
            conn.send(("done", stats))
    sys.stdout.flush()


def _tell(conn, message: tuple) -> None:
    """``message`` to the LogWriter, if it is still there to hear it (a run stopped
    while its writer came up has gone: the ring is unlinked already, nothing to say)."""
    with contextlib.suppress(OSError):
        conn.send(message)


def _run(job: WriterJob, ring: Ring, sink: FileSink, conn, flags: _Flags) -> str:
    """Poll the ring until told to stop; returns why it stopped."""
    interval = job.flush_interval_s
    next_flush = time.monotonic() + interval
    while True:
        n = ring.consume(sink.handle, _BATCH)
        now = time.monotonic()
        if now >= next_flush:
            sink.flush()
            next_flush = now + interval
        if n == _BATCH:
            continue  # more is waiting
        reason = _stop_reason(job, conn, flags)
        if reason is not None:
            _drain(ring, sink)
            return reason
        if n == 0:
            time.sleep(_POLL_S)


def _stop_reason(job: WriterJob, conn, flags: _Flags) -> str | None:
    try:
        if conn.poll():
            message = conn.recv()
            if message == "close":
                return "closed"
    except (EOFError, OSError):
        return "parent-died"  # the parent's end of the pipe is gone
    if flags.terminate:
        return "terminated"
    if os.getppid() != flags.ppid:  # reparented: the parent (or the fork server) is gone
        return "parent-died"
    return None


def _drain(ring: Ring, sink: FileSink) -> None:
    deadline = time.monotonic() + _DRAIN_S
    while ring.pending() > 0 and time.monotonic() < deadline:
        if ring.consume(sink.handle, _BATCH) == 0:
            time.sleep(0.001)
