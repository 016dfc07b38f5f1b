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

import os
from dataclasses import dataclass, field

from mcap.records import Attachment, Channel, Header, Message, Metadata, Schema
from mcap.writer import Writer

from hopper_rt.atomic import atomic_output
from hopper_rt.mcaplog.errors import LogError, one_line
from hopper_rt.mcaplog.scan import DamagedChunk, Scan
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

    Raises
    ------
    LogError
        ``path_in`` is not an MCAP log, or ``path_out`` is the input or cannot be written.
    """
    src, dst = os.fspath(path_in), os.fspath(path_out)
    if os.path.abspath(src) == os.path.abspath(dst) or (
            os.path.exists(dst) and os.path.samefile(src, dst)):
        raise LogError(f"{dst}: recover needs an output file other than its input")
    scan = Scan(src, skip_damaged=True)
    records = scan.records()
    first = next(records, None)  # LogError here: not an MCAP log at all
    try:
        with atomic_output(dst) as out:
            return _copy(scan, first, records, out, src, dst, chunk_size, compression)
    except OSError as err:
        raise LogError(f"{dst}: cannot write: {err.strerror or err}") from err


def _copy(scan: Scan, first, records, out, src: str, dst: str, chunk_size: int,
          compression: str) -> RecoverReport:
    from hopper_rt.mcaplog.sink import compression_type  # the writer process's module

    writer = Writer(out, chunk_size=chunk_size, compression=compression_type(compression))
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
            writer.add_message(channel_id=cid, log_time=record.log_time, data=record.data,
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
