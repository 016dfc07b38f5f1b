"""Run logs: MCAP files written by a separate process, readable when a run was killed.

Log format
==========

Every run writes one MCAP file (profile ``""``): JSON messages (message encoding
``json``) with a JSON Schema (schema encoding ``jsonschema``, draft-07) on every
channel, the form Foxglove, PlotJuggler and the ``mcap`` CLI take without a plugin.

Topics
------

========================  =======  ==================  ====================================
topic                     rate     schema (record)     holds
========================  =======  ==================  ====================================
``/sensors/raw``          tick     ``RawSample``       board time (µs), sequence, encoder,
                                                       string-pot and accelerometer counts,
                                                       status flags
``/state``                tick     ``StateRecord``     estimated state and phase (0 flight,
                                                       1 stance)
``/command``              tick     ``CommandRecord``   valve commands (V) after the clamps,
                                                       arm state, stance command ``v_c``
``/loop``                 1 Hz     ``LoopStatsRecord`` ticks, overruns, lateness and compute
                                                       time p50/p99/max (µs), dropped records
``/hop``                  hop      ``HopRecord``       hop index, touchdown time, period,
                                                       demand, error, ``v_c`` and its terms,
                                                       gains, saturation
``/events``               event    ``foxglove.Log``    ``timestamp`` (its log time),
                                                       ``level`` (from the kind), ``name``
                                                       (the kind: phase, fault, operator,
                                                       scenario, overrun, warning, info),
                                                       ``message`` (one line), ``t_s``
``/sim/truth``            tick     ``SimTruth``        sim only: true heights, speeds, foot
                                                       force, joint angles, cylinder
                                                       extensions, chamber pressures,
                                                       ground, belt speed
========================  =======  ==================  ====================================

The fields of each message (but ``/events``) are exactly the fields of its record dataclass
(:mod:`hopper_rt.records`, :class:`drivers.base.RawSample`,
:class:`drivers.sim.backend.SimTruth`, :class:`~hopper_rt.mcaplog.topics.LoopStatsRecord`)
with the same names; the unit is the name's suffix (``_s`` seconds, ``_us``
microseconds, ``_m`` metres, ``_m_s`` m/s, ``_m_s2`` m/s², ``_rad`` radians, ``_rad_s``
rad/s, ``_v`` volts, ``_v_per_s`` V/s, ``_n`` newtons, ``_n_m`` N/m, ``_n_s_m`` N·s/m,
``_pa`` pascals, ``_counts`` raw counts; ``v_c`` is volts) and each schema property's
``description`` says it. Types: ``int`` -> JSON integer (64-bit), ``float`` -> JSON number
written with the shortest exact decimal (a reader gets back the same double), ``bool`` ->
JSON boolean, ``str`` -> JSON string of at most 240 bytes of UTF-8 (longer text is cut at a
character boundary). JSON has no NaN: a non-finite float is left out of its message, so
float properties are not ``required`` (``/hop`` ``error_s`` of hop 0 is one); readers here
give NaN for it. Each property has ONE JSON type (what Foxglove's and Lichtblick's schema
parser accepts), a ``title`` and its own ``description``; ``/state`` ``phase`` lists its values
(FLIGHT, STANCE) as ``oneOf`` of ``const`` and ``title``. Schemas declare draft-07.

The loop logs one ``TimingRecord`` per tick on the internal topic ``/loop/tick``; it is
not in the file: the writer turns it into one ``/loop`` row per second of log time (the
row's log time is that of the window's last tick; the last row covers what is left).

Times and sequence numbers
--------------------------

``log_time`` and ``publish_time`` are the same: the nanosecond time stamp the loop gave
the record: the board time of the tick's sample, in ns (sim time on the sim;
``/sim/truth``, sampled after the tick's step, carries its own time, a period later). Records
have no separate ``timestamp`` field (besides ``/events``' foxglove.Log one): the log time is
theirs, viewers plot against it, and it stays monotonic; the wall clock is one metadata
value away (``hopper-rt`` ``start_unix_ns``: Unix time of the run's set-up, just before
log time 0). A message's
``sequence`` is the record's position in the loop's hand-off stream over all topics,
``/loop/tick`` included (modulo 2**32), so it orders records of different topics logged
with the same time; ``/loop`` rows count from 0. Records the ring had to drop are counted
in ``/loop`` (``dropped``) and at the end (``hopper-rt.log``).

Metadata
--------

- ``hopper-rt``: ``start_unix_ns`` (the wall-clock anchor), ``host``, ``version``,
  ``git_commit``, ``driver``, ``seed`` (and whatever else the run adds);
- ``config``: ``toml``, the resolved configuration; calibration results likewise;
- ``hopper-rt.log``, written last: ``ended`` (``closed``, ``terminated``,
  ``parent-died``, ``error``), ``messages``, ``ticks``, ``dropped``,
  ``dropped_by_topic`` (JSON), ``corrupt``, ``error``. A file without it was cut short;
- ``hopper-rt.recovered``, added by recovery: ``from``, ``input_complete``, ``problem``,
  ``messages``, ``bytes_kept``.

The metadata given at the start are written before the first chunk, so they survive any
kill.

Chunking, compression, crash safety
-----------------------------------

Messages go in chunks of about 64 KiB (``[log] chunk_size_bytes``, before compression),
compressed with zstd if ``zstandard`` is installed, else lz4, else not at all; chunks carry
the CRC32 of their content and are followed by their message indexes. Topics go in chunk
groups of their own: the control topics (``/sensors/raw``, ``/command``, ``/hop``, ``/events``,
``/loop``, ...), ``/state``, and ``/sim/truth`` (the bulk of the bytes), so a reader of the
control topics (replay) decompresses only their chunks. The writer closes every group's
open chunk (control first) and flushes the file to the OS at least every 0.2 s
(``flush_interval_s``), so a SIGKILL of the loop and the writer together loses at most that
plus what the ring buffer held, normally a few milliseconds: about 0.2 s in all. A group
that fills its chunk sooner (the truth) may then hold a little more than the others:
readers of a cut file trim every topic to before the last time all the groups reached (a
chunk can close between two topics of a tick, so that tick may be only part there): its
topics end together, each tick with all its topics or none. If only the loop dies, the
writer drains the ring and finishes the file normally. On close the file gets its
summary (schemas, channels, statistics, chunk and metadata indexes): a complete, indexed
MCAP. Logs written before the groups (every topic in every chunk) read the same.

Recovery
--------

A file cut short has no summary. :func:`recover` (``hopper-rt log recover``) reads it
record by record up to the first incomplete or damaged one (each chunk checked against its
CRC before any of its messages is kept) and writes every message of the complete chunks,
with all schemas, channels and metadata, to a new complete, indexed file.
:func:`log_info` and :func:`read_messages` read cut files directly too, flagging them
``complete=False``.

A log is untrusted input: every reader here (info, read, replay, recover) decompresses a
chunk by streaming, at most 64 MiB and at most what the chunk declares
(:mod:`~hopper_rt.mcaplog.chunks`), so a small file whose frame claims gigabytes is one
line about that chunk, not an allocation of what it claims.

How it runs
===========

:class:`LogWriter` (in the loop's process) packs each record with :mod:`struct` into a
single-producer single-consumer ring in shared memory (:mod:`~hopper_rt.mcaplog.ring`)
and returns: in a real-time run it never blocks, and a full ring is a fault (or, with
``[log] on_overflow = "drop"``, a dropped and counted record); a lockstep run waits for room
instead and never drops. The
writer process (:mod:`~hopper_rt.mcaplog.sink`) decodes them, encodes JSON with
:mod:`orjson` and writes the file with its own chunk writer
(:mod:`~hopper_rt.mcaplog.mcapfile`: a message is one ``struct.pack`` onto its group's
chunk; the rare records go through mcap-py's record classes). Readers walk a chunk's
records with ``struct`` and decode a channel's messages in one ``orjson`` call
(:mod:`~hopper_rt.mcaplog.fastread`), one chunk at a time: memory does not grow with the
file.
"""

from hopper_rt.mcaplog.errors import LogError, TruncatedLogError
from hopper_rt.mcaplog.info import LogInfo, LogMessages, log_info, read_messages
from hopper_rt.mcaplog.recover import RecoverReport, recover
from hopper_rt.mcaplog.topics import (
    TOPICS,
    Layout,
    LoopStatsRecord,
    Topic,
    layout_of,
    run_topics,
)

#: Imported when first asked for: the writer (shared memory, its process) is not a
#: reader's business, and replay should not pay for it.
_LAZY = {"LogStats": "writer", "LogWriter": "writer"}


def __getattr__(name: str):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    import importlib

    return getattr(importlib.import_module(f"{__name__}.{module}"), name)

__all__ = [
    "TOPICS",
    "Layout",
    "LogError",
    "LogInfo",
    "LogMessages",
    "LogStats",
    "LogWriter",
    "LoopStatsRecord",
    "RecoverReport",
    "Topic",
    "TruncatedLogError",
    "layout_of",
    "log_info",
    "read_messages",
    "recover",
    "run_topics",
]
