"""Rewrite a log cut short (a killed run) into a complete, indexed MCAP file.

The input is read in file order up to the first record that is cut short or whose framing
is damaged (:class:`~hopper_rt.mcaplog.scan.Scan`); a chunk whose record is whole but whose
content is damaged (CRC, compression) is skipped and named, and the intact chunks after it
are kept. Every intact chunk's messages are kept with
their schemas, channels, times and sequence numbers, and every metadata record and
attachment before the break. The output gets its summary and indexes, plus one metadata
record ``hopper-rt.recovered`` saying what was done. A complete input is copied the same
way (and reported as complete).
"""

from __future__ import annotations

import io
import os
import struct
from dataclasses import dataclass, field

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Header, Message, Metadata, Schema

from hopper_rt.atomic import atomic_output
from hopper_rt.mcaplog.chunks import data_records, indexed_chunk_data, verify_chunks
from hopper_rt.mcaplog.errors import LogError, one_line
from hopper_rt.mcaplog.format import MAGIC, resolve_compression
from hopper_rt.mcaplog.mcapfile import GroupedWriter
from hopper_rt.mcaplog.scan import DamagedChunk, Scan, open_log, read_summary
from hopper_rt.mcaplog.topics import DEFAULT_CHUNK_SIZE

RECOVERED_METADATA = "hopper-rt.recovered"


@dataclass(frozen=True)
class RecoverReport:
    """What :func:`recover` kept.

    Attributes
    ----------
    path_in, path_out : str
        The files.
    input_complete : bool
        The input already ended with its summary (nothing was lost).
    problem : str or None
        Where and why reading the input stopped (one line), None if complete.
    messages : dict of str to int
        Messages kept per topic.
    start_ns, end_ns : int or None
        First and last log time kept.
    metadata : tuple of str
        Names of the metadata records kept.
    bytes_in, bytes_kept : int
        Input size and the part of it that was read (damaged chunks skipped included).
    skipped : tuple of DamagedChunk
        Chunks whose record was whole but whose content was damaged: left out, and every
        intact chunk after them kept.
    """

    path_in: str
    path_out: str
    input_complete: bool
    problem: str | None
    messages: dict[str, int] = field(default_factory=dict)
    start_ns: int | None = None
    end_ns: int | None = None
    metadata: tuple[str, ...] = ()
    bytes_in: int = 0
    bytes_kept: int = 0
    skipped: tuple[DamagedChunk, ...] = ()

    @property
    def total(self) -> int:
        """All messages kept."""
        return sum(self.messages.values())

    @property
    def span_s(self) -> float:
        """Log time from the first to the last message kept."""
        if self.start_ns is None or self.end_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) * 1e-9


def recover(path_in: str | os.PathLike, path_out: str | os.PathLike, *,
            chunk_size: int = DEFAULT_CHUNK_SIZE, compression: str = "auto") -> RecoverReport:
    """Rewrite ``path_in`` (complete or cut short) into a complete file ``path_out``.

    ``path_out`` is written through a temporary file (:func:`hopper_rt.atomic.atomic_output`)
    and renamed at the end, so a failure
    never leaves a half-written output.

    A complete file with damaged chunks is read through its index (a chunk whose length
    is broken hides nothing after it); any other through a scan in file order.

    Raises
    ------
    LogError
        ``path_in`` is not an MCAP log or holds no message that can be kept (nothing is
        written then), or ``path_out`` is the input or cannot be written.
    """
    src, dst = os.fspath(path_in), os.fspath(path_out)
    if os.path.abspath(src) == os.path.abspath(dst) or (
            os.path.exists(dst) and os.path.samefile(src, dst)):
        raise LogError(f"{dst}: recover needs an output file other than its input")
    indexed = _Indexed.of(src)
    if indexed is not None and not indexed.damaged:
        indexed = None  # nothing to skip: the scan keeps every record, in file order
    scan = indexed or Scan(src, skip_damaged=True)
    records = scan.records()
    first = next(records, None)  # LogError here: not an MCAP log at all
    try:
        with atomic_output(dst) as out:
            return _copy(scan, first, records, out, src, dst, chunk_size, compression)
    except OSError as err:
        raise LogError(f"{dst}: cannot write: {err.strerror or err}") from err


class _Indexed:
    """A complete file's records through its summary and chunk indexes, the damaged
    chunks skipped: a chunk whose own length is broken stops a scan in file order (and
    everything after it would be lost) but not a reader that seeks (``replay``)."""

    def __init__(self, src: str, summary, metadata: list, damaged: list, size: int):
        self.src, self.summary, self.metadata = src, summary, metadata
        self.damaged, self.size, self.complete, self.problem = damaged, size, True, None
        self.good_bytes = size - sum(_length(i) for i in summary.chunk_indexes
                                     if i.chunk_start_offset in {d.offset for d in damaged})

    @classmethod
    def of(cls, src: str) -> _Indexed | None:
        """The file read through its index, or None when it has no readable one."""
        with open_log(src) as f:
            found = read_summary(f)
            if found is None:
                return None
            reader, summary = found
            try:
                metadata = list(reader.iter_metadata())
            except Exception:  # a damaged metadata index: let the scan try
                return None
            damaged = verify_chunks(f, summary, name=src)
            return cls(src, summary, metadata, damaged, os.fstat(f.fileno()).st_size)

    def records(self):
        yield _original_header(self.src)
        yield from self.summary.schemas.values()
        yield from self.summary.channels.values()
        skip = {d.offset for d in self.damaged}
        with open_log(self.src) as f:
            for data, where, _ in indexed_chunk_data(f, self.summary, None, name=self.src,
                                                     skip_offsets=skip):
                yield from (r for r in data_records(data, where) if isinstance(r, Message))
        yield from self.metadata


#: The longest header record read back from a file's start (profile and library), bytes.
_MAX_HEADER_BYTES = 1 << 16


def _original_header(src: str) -> Header:
    """The file's own header (its profile and the library that wrote it), read from its
    start; a plain one when that is not a readable header."""
    try:
        with open_log(src) as f:
            f.seek(len(MAGIC))
            head = f.read(9)
            length = int.from_bytes(head[1:], "little")
            if len(head) == 9 and head[0] == Opcode.HEADER and length <= _MAX_HEADER_BYTES:
                return Header.read(ReadDataStream(io.BytesIO(f.read(length))))
    except (OSError, ValueError, EOFError, LogError, McapError, struct.error):
        pass
    return Header(profile="", library="hopper-rt recover")


def _length(index) -> int:
    return index.chunk_length + index.message_index_length


def _copy(scan: Scan, first, records, out, src: str, dst: str, chunk_size: int,
          compression: str) -> RecoverReport:
    writer = GroupedWriter(out, groups=1, chunk_size=chunk_size,
                           compression=resolve_compression(compression))
    if isinstance(first, Header):
        writer.start(profile=first.profile, library=first.library)
        pending = []
    else:  # cut before the header's end: write a plain one
        writer.start(profile="", library="hopper-rt recover")
        pending = [] if first is None else [first]
    schema_ids: dict[int, int] = {0: 0}
    channels: dict[int, tuple[int, str]] = {}
    counts: dict[str, int] = {}
    names: list[str] = []
    start = end = None
    orphans = 0

    def take(record) -> None:
        nonlocal start, end, orphans
        if isinstance(record, Message):
            target = channels.get(record.channel_id)
            if target is None:
                orphans += 1
                return
            cid, topic = target
            writer.add_message(0, channel_id=cid, log_time=record.log_time, data=record.data,
                               publish_time=record.publish_time, sequence=record.sequence)
            counts[topic] += 1
            t = record.log_time
            start = t if start is None or t < start else start
            end = t if end is None or t > end else end
        elif isinstance(record, Channel):
            if record.id not in channels and record.schema_id in schema_ids:
                cid = writer.register_channel(record.topic, record.message_encoding,
                                              schema_ids[record.schema_id],
                                              dict(record.metadata))
                channels[record.id] = (cid, record.topic)
                counts.setdefault(record.topic, 0)
        elif isinstance(record, Schema):
            if record.id not in schema_ids:
                schema_ids[record.id] = writer.register_schema(record.name, record.encoding,
                                                               record.data)
        elif isinstance(record, Metadata):
            writer.add_metadata(record.name, dict(record.metadata))
            names.append(record.name)
        elif isinstance(record, Attachment):
            writer.add_attachment(record.create_time, record.log_time, record.name,
                                  record.media_type, record.data)

    for record in pending:
        take(record)
    for record in records:
        take(record)
    problem = scan.problem
    skipped = tuple(scan.damaged)
    if skipped:
        what = "; ".join(d.describe() for d in skipped)
        problem = one_line(f"{problem + '; ' if problem else ''}skipped {len(skipped)} "
                           f"damaged chunk(s): {what}")
    if orphans and problem is None:
        problem = one_line(f"{src}: {orphans} messages on channels never defined were left out")
    if not any(counts.values()):  # an output of nothing is no recovery: write none
        why = problem or "the file holds none"
        raise LogError(one_line(f"{src}: no message could be recovered ({why}); {dst} not "
                                "written"))
    writer.add_metadata(RECOVERED_METADATA, {
        "from": src,
        "input_complete": "true" if scan.complete else "false",
        "problem": problem or "",
        "messages": str(sum(counts.values())),
        "bytes_kept": f"{scan.good_bytes} of {scan.size}",
        "skipped_chunks": ",".join(str(d.number) for d in skipped),
    })
    writer.finish()
    return RecoverReport(src, dst, scan.complete, problem, counts, start, end, tuple(names),
                         scan.size, scan.good_bytes, skipped)
