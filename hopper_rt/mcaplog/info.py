"""What a log holds: :func:`log_info` (:class:`LogInfo`).

It works on complete files (through the summary and the chunk indexes) and on files cut
short by a kill (a linear scan up to the last complete chunk, flagged ``complete=False``).
Its messages as dicts (:func:`read_messages`, :class:`LogMessages`) are read by
:mod:`~hopper_rt.mcaplog.messages`, re-exported here.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import orjson
from mcap.records import Channel, Message, Metadata

from hopper_rt.mcaplog.chunks import indexed_chunk_data, message_index_bytes, verify_chunks
from hopper_rt.mcaplog.errors import one_line
from hopper_rt.mcaplog.fastread import chunk_payloads, index_times
from hopper_rt.mcaplog.messages import LogMessages, in_file_order, read_messages
from hopper_rt.mcaplog.scan import DamagedChunk, Scan, open_log, read_summary
from hopper_rt.mcaplog.topics import END_METADATA, EVENTS, HOP, SENSORS_RAW

# Names of this module, with the message readers of :mod:`~hopper_rt.mcaplog.messages`
# (there, not here, is where to change ``INDEX_PATH_MIN_PER_CHANNEL``).
__all__ = ["RUN_METADATA", "LogInfo", "LogMessages", "in_file_order", "log_info",
           "read_messages"]

RUN_METADATA = "hopper-rt"  #: metadata record with the run's version, driver and seed


@dataclass(frozen=True)
class LogInfo:
    """A summary of one log.

    Attributes
    ----------
    path : str
        The file.
    complete : bool
        It ends with its summary and index (False: cut short, e.g. by a kill).
    problem : str or None
        Why reading stopped early, one line (None when complete).
    topics : dict of str to int
        Messages per topic.
    start_ns, end_ns : int or None
        First and last log time (None without messages).
    hops : int
        ``/hop`` messages.
    faults : list of (int, str)
        ``/events`` of kind ``"fault"``: log time, text.
    metadata : dict of str to dict of str to str
        The metadata records by name.
    bytes : int
        File size.
    damaged : tuple of DamagedChunk
        Chunks whose content is damaged (CRC, compression): every chunk is checked. A cut
        file's :attr:`topics` leave their messages out; a complete file's count them (they
        come from its statistics).
    stops : list of (int, str)
        ``/events`` of kind ``"operator"``: the run was stopped from outside (a signal).
    samples_ns : tuple of (int, int) or None
        Log times of the first and last ``/sensors/raw`` message (None without one).
    """

    path: str
    complete: bool
    problem: str | None
    topics: dict[str, int]
    start_ns: int | None
    end_ns: int | None
    hops: int
    faults: list[tuple[int, str]] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    bytes: int = 0
    damaged: tuple[DamagedChunk, ...] = ()
    stops: list[tuple[int, str]] = field(default_factory=list)
    samples_ns: tuple[int, int] | None = None

    @property
    def duration_s(self) -> float:
        """The run's duration: from its first to its last sample (start-up events are
        stamped 0, a real board's clock does not start at 0); without samples, from the
        first to the last log time."""
        if self.samples_ns is not None:
            return (self.samples_ns[1] - self.samples_ns[0]) * 1e-9
        if self.start_ns is None or self.end_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) * 1e-9

    @property
    def messages(self) -> int:
        """All messages."""
        return sum(self.topics.values())

    def _run(self, key: str) -> str | None:
        return self.metadata.get(RUN_METADATA, {}).get(key)

    @property
    def version(self) -> str | None:
        """``hopper-rt`` metadata: software version."""
        return self._run("version")

    @property
    def driver(self) -> str | None:
        """``hopper-rt`` metadata: the driver (backend) of the run."""
        return self._run("driver")

    @property
    def seed(self) -> str | None:
        """``hopper-rt`` metadata: the sim seed."""
        return self._run("seed")

    @property
    def ended(self) -> str | None:
        """How the writer ended the file (``closed``, ``parent-died``, ...); None if it
        never did (killed)."""
        return self.metadata.get(END_METADATA, {}).get("ended")


def log_info(path: str | os.PathLike, *, verify: bool = True, faults: bool = True) -> LogInfo:
    """Topics, counts, times, hops, faults and metadata of a log, complete or not.

    ``verify``: decompress and check every chunk of a complete file, to list the damaged
    ones (:attr:`LogInfo.damaged`). Replay passes False: it reads only the chunks of the
    topics it needs, and each is checked as it is read. ``faults``: read a complete
    file's ``/events`` for :attr:`LogInfo.faults` (replay reads them with its ticks).

    Raises
    ------
    LogError
        Not a readable MCAP file (one line).
    """
    name = os.fspath(path)
    with open_log(name) as f:
        size = os.fstat(f.fileno()).st_size
        found = read_summary(f)
        if found is not None:
            reader, summary = found
            damaged = tuple(verify_chunks(f, summary, name=name)) if verify else ()
            stats = summary.statistics
            topics: dict[str, int] = {}
            for cid, channel in summary.channels.items():
                count = stats.channel_message_counts.get(cid, 0)
                topics[channel.topic] = topics.get(channel.topic, 0) + count
            metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            ended = _Ended()
            events = {c.id for c in summary.channels.values() if c.topic == EVENTS.name}
            if events and faults:
                skip = {d.offset for d in damaged}
                for data, where, _ in indexed_chunk_data(f, summary, events, name=name,
                                                         skip_offsets=skip):
                    for times, payloads in chunk_payloads(data, events, where)[0].values():
                        for t_ns, payload in zip(times, payloads, strict=True):
                            ended.add(t_ns, payload)
            has = stats.message_count > 0
            return LogInfo(name, True, _damage_problem(name, damaged), topics,
                           stats.message_start_time if has else None,
                           stats.message_end_time if has else None,
                           topics.get(HOP.name, 0), ended.faults, metadata, size, damaged,
                           ended.stops, _sample_span(f, summary, damaged))
    scan = Scan(name, skip_damaged=True)
    topics, metadata, channels = {}, {}, {}
    ended = _Ended()
    start = end = None
    samples: list[int] = []  # the first and the latest sample's time
    for record in scan.records():
        if isinstance(record, Message):
            channel = channels.get(record.channel_id)
            if channel is None:
                continue
            topics[channel.topic] = topics.get(channel.topic, 0) + 1
            t = record.log_time
            start = t if start is None or t < start else start
            end = t if end is None or t > end else end
            if channel.topic == EVENTS.name:
                ended.add(record.log_time, record.data)
            elif channel.topic == SENSORS_RAW.name:
                samples[1:] = [t] if samples else [t, t]
        elif isinstance(record, Channel):
            channels.setdefault(record.id, record)
            topics.setdefault(record.topic, 0)
        elif isinstance(record, Metadata):
            metadata[record.name] = dict(record.metadata)
    damaged = tuple(scan.damaged)
    problem = "; ".join(p for p in (scan.problem, _damage_problem(name, damaged)) if p) or None
    return LogInfo(name, scan.complete, problem, topics, start, end,
                   topics.get(HOP.name, 0), ended.faults, metadata, scan.size, damaged,
                   ended.stops, (samples[0], samples[1]) if samples else None)


def _damage_problem(name: str, damaged: tuple[DamagedChunk, ...]) -> str | None:
    if not damaged:
        return None
    more = f" (and {len(damaged) - 1} more)" if len(damaged) > 1 else ""
    return one_line(f"{name}: {len(damaged)} damaged chunk(s), their messages lost: "
                    f"{damaged[0].describe()}{more}; `hopper-rt log recover` keeps the rest")


class _Ended:
    """The ``/events`` that say how a run ended: faults, and stops from outside."""

    def __init__(self) -> None:
        self.faults: list[tuple[int, str]] = []
        self.stops: list[tuple[int, str]] = []

    def add(self, log_time_ns: int, data: bytes) -> None:
        try:
            event = orjson.loads(data)
        except orjson.JSONDecodeError:
            return
        if not isinstance(event, dict):
            return
        kind = event.get("kind", event.get("name"))  # this project's, or foxglove.Log's
        found = {"fault": self.faults, "operator": self.stops}.get(kind)
        if found is not None:
            found.append((log_time_ns, str(event.get("text", event.get("message", "")))))


def _sample_span(f, summary, damaged) -> tuple[int, int] | None:
    """First and last ``/sensors/raw`` log time of a complete file, from the message
    indexes of the first and the last chunk that hold the topic (None: no sample, or an
    index that does not read)."""
    raw = {c.id for c in summary.channels.values() if c.topic == SENSORS_RAW.name}
    skip = {d.offset for d in damaged}
    chunks = [i for i in summary.chunk_indexes if raw & set(i.message_index_offsets)
              and i.chunk_start_offset not in skip]
    if not raw or not chunks:
        return None
    times = []
    for index in (min(chunks, key=lambda i: i.message_start_time),
                  max(chunks, key=lambda i: i.message_end_time)):
        indexes, at = message_index_bytes(f, index)
        for cid in raw & set(index.message_index_offsets):
            times += index_times(indexes, index.message_index_offsets[cid] - at, cid)
    return (min(times), max(times)) if times else None
