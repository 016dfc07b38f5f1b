"""Opening logs and reading them robustly, complete or cut short.

:func:`open_log` checks that a path is an MCAP file at all (one-line :class:`LogError`
otherwise); :func:`read_summary` gives the summary of a complete file; :class:`Scan` reads
any file record by record in file order and stops cleanly at the first record that is cut
short or damaged, saying where and why in one line. Chunks are checked whole (their CRC,
which the writer always sets) before any of their messages is handed out, so a truncated
file yields exactly the messages of its complete chunks.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from typing import BinaryIO

from mcap.exceptions import EndOfFile
from mcap.reader import McapReader, make_reader
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Message,
    Metadata,
    Schema,
)
from mcap.stream_reader import StreamReader
from mcap.summary import Summary

from hopper_rt.inputs import InputFileError, open_regular
from hopper_rt.mcaplog.chunks import DamagedChunk, chunk_records
from hopper_rt.mcaplog.errors import LogError, one_line
from hopper_rt.mcaplog.format import MAGIC
from hopper_rt.mcaplog.summary import fast_summary

_FOOTER_BYTES = 1 + 8 + 20  # opcode, length, summary start, summary offset start, crc
_FOOTER_OPCODE = 0x02


def open_log(path: str | os.PathLike) -> BinaryIO:
    """``path`` opened for reading, after checking it starts like an MCAP file.

    Raises
    ------
    LogError
        The file cannot be read, is empty, or is not an MCAP file.
    """
    name = os.fspath(path)
    try:
        f = open_regular(name)  # a FIFO would block the open, a device feed it for ever
        size = os.fstat(f.fileno()).st_size
    except InputFileError as err:
        raise LogError(f"{name}: {err}; a log is a regular MCAP file") from None
    except OSError as err:
        raise LogError(f"{name}: cannot read: {err.strerror}") from err
    head = f.read(len(MAGIC))
    if size == 0:
        f.close()
        raise LogError(f"{name}: empty file, not an MCAP log")
    if head != MAGIC:
        f.close()
        if MAGIC.startswith(head):
            raise LogError(f"{name}: only {size} bytes, cut short before the MCAP header")
        raise LogError(f"{name}: not an MCAP file (it does not start with the MCAP magic)")
    f.seek(0)
    return f


def read_summary(f: BinaryIO) -> tuple[McapReader, Summary] | None:
    """Reader and summary of a complete, indexed file; None if it is cut short, has no
    summary or has messages outside chunks (then use :class:`Scan`). Read its messages with
    :func:`~hopper_rt.mcaplog.chunks.indexed_messages` (bounded chunks), not the reader's."""
    size = os.fstat(f.fileno()).st_size
    if size < 2 * len(MAGIC) + _FOOTER_BYTES:
        return None
    f.seek(size - len(MAGIC))
    if f.read(len(MAGIC)) != MAGIC:
        return None
    f.seek(size - len(MAGIC) - _FOOTER_BYTES)
    if f.read(1) != bytes([_FOOTER_OPCODE]):
        return None
    fast = fast_summary(f, size)
    try:
        f.seek(0)
        reader = make_reader(f)
        if fast is not None and getattr(reader, "_summary", False) is None:
            reader._summary = summary = fast  # mcap-py's SeekingReader caches it there
        else:
            summary = reader.get_summary()
    except Exception:  # any damage in the summary: fall back to a scan
        return None
    if summary is None or summary.statistics is None:
        return None
    if summary.statistics.message_count and not summary.chunk_indexes:
        return None  # messages outside chunks: only a scan reads them
    return reader, summary


class Scan:
    """The records of a log in file order, up to the first damaged one.

    Iterate :meth:`records` (Header, Schema, Channel, Message, Metadata, Attachment; the
    summary section and the indexes are left out, they only repeat the data). Afterwards
    :attr:`complete` says whether the file ended properly and :attr:`problem` says, in one
    line, why reading stopped early.

    Parameters
    ----------
    path : str or os.PathLike
        The log.
    skip_damaged : bool
        A chunk whose record is whole but whose content is damaged is skipped and noted
        in :attr:`damaged` (recover, info), instead of ending the scan there (read).
    align : bool
        Leave out the messages after the common end of the chunk groups
        (:data:`~hopper_rt.mcaplog.topics.CHUNK_GROUPS`): the writer closes every group's
        chunk at each flush, but a group that fills its chunk sooner (the sim's truth)
        may have one more on disk when the run is killed; trimmed to before the last time
        every group reached (which may be only part there), the topics of a cut file end
        together, each tick with all its topics or none. :attr:`trimmed` counts
        them. Costs a first pass over the file.
    """

    def __init__(self, path: str | os.PathLike, *, skip_damaged: bool = False,
                 align: bool = True):
        self.path = os.fspath(path)
        self.skip_damaged = skip_damaged
        self.align = align
        self.trimmed = 0
        self._end_ns: int | None = None
        self.damaged: list[DamagedChunk] = []
        self.complete = False
        self.problem: str | None = None
        self.good_bytes = 0  # the end of the last complete record read
        self.size = 0
        self.chunks = 0

    def records(self) -> Iterator[McapRecord]:
        """The records (see the class docstring). Raises LogError only for a file that is
        not an MCAP log at all (:func:`open_log`)."""
        if self.align:
            self._end_ns = self._common_end()
        with open_log(self.path) as f:
            self.size = os.fstat(f.fileno()).st_size
            for record in self._records(f):
                if (isinstance(record, Message) and self._end_ns is not None
                        and record.log_time >= self._end_ns):
                    self.trimmed += 1
                    continue
                yield record

    def _common_end(self) -> int | None:
        """The earliest of the chunk groups' last log times, the first time left out; None
        for a file that ended properly, has one group, or mixes groups in a chunk (written
        before the groups: its topics end together already).

        That time itself goes too: a group's chunk can close between two topics of a tick
        (full, or at a timed flush), so the group that reached it last may hold only part
        of it before the cut. Every time before it is whole in every group."""
        from hopper_rt.mcaplog.topics import chunk_group

        group_of: dict[int, int] = {}
        last: dict[int, int] = {}
        chunk_group_seen: dict[int, int] = {}  # chunk number -> its group
        first_pass = Scan(self.path, skip_damaged=self.skip_damaged, align=False)
        for record in first_pass.records():
            if isinstance(record, Channel):
                group_of.setdefault(record.id, chunk_group(record.topic))
            elif isinstance(record, Message) and record.channel_id in group_of:
                g = group_of[record.channel_id]
                if chunk_group_seen.setdefault(first_pass.chunks, g) != g:
                    return None  # a chunk with two groups: the old layout
                if record.log_time > last.get(g, -1):
                    last[g] = record.log_time
        if first_pass.complete or len(last) < 2:
            return None
        return min(last.values())

    def _records(self, f: BinaryIO) -> Iterator[McapRecord]:
        it = iter(StreamReader(f, emit_chunks=True, record_size_limit=max(self.size, 1))
                  .records)
        in_summary = footer = False
        while True:
            pos = f.tell()
            try:
                record = next(it)
            except StopIteration:
                self.complete = footer
                return
            except Exception as err:  # EndOfFile, struct.error from a short read, ...
                if pos >= self.size:
                    self._stop(f"ends at byte {pos} without its summary (the run was killed?)")
                elif isinstance(err, EndOfFile) or f.tell() >= self.size:
                    self._stop(f"the record at byte {pos} of {self.size} is cut short "
                               "(the run was killed?)")
                else:
                    self._stop(f"the record at byte {pos} of {self.size} is damaged "
                               f"({type(err).__name__}: {err})")
                return
            if isinstance(record, Chunk):
                self.chunks += 1
                try:
                    inner = chunk_records(record, where=f"the chunk at byte {pos} of "
                                                        f"{self.size}")
                except LogError as err:
                    if not self.skip_damaged:
                        self._stop(str(err))
                        return
                    self.damaged.append(DamagedChunk(
                        self.chunks, pos, record.message_start_time,
                        record.message_end_time, str(err)))
                    self.good_bytes = f.tell()
                    continue
                self.good_bytes = f.tell()
                yield from inner
                continue
            self.good_bytes = f.tell()
            if isinstance(record, DataEnd):
                in_summary = True
            elif isinstance(record, Footer):
                footer = True
            elif isinstance(record, Header | Metadata | Attachment | Message) or (
                    isinstance(record, Schema | Channel) and not in_summary):
                yield record

    def _stop(self, what: str) -> None:
        self.problem = one_line(f"{self.path}: {what}")


def scan_messages(scan: Scan) -> Iterator[tuple[Channel, Schema | None, Message]]:
    """``(channel, schema, message)`` of every message a :class:`Scan` yields."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    for record in scan.records():
        if isinstance(record, Message):
            channel = channels.get(record.channel_id)
            if channel is not None:
                yield channel, schemas.get(channel.schema_id), record
        elif isinstance(record, Channel):
            channels.setdefault(record.id, record)
        elif isinstance(record, Schema):
            schemas.setdefault(record.id, record)
