"""The run log's MCAP writer: chunk groups, and messages packed without a Python object.

mcap-py's :class:`mcap.writer.Writer` builds a ``Message`` record object and writes it
field by field through a stream object for every message, about 4 µs each, three
quarters of the log writer's CPU; and it fills one chunk at a time, so every chunk holds
every topic. :class:`GroupedWriter` writes the same format (the spec's records, the rare
ones through mcap-py's record classes) with:

- **chunk groups**: each group of channels (:data:`~hopper_rt.mcaplog.topics.CHUNK_GROUPS`)
  fills chunks of its own, so a reader of the control topics decompresses only theirs;
  :meth:`GroupedWriter.flush` closes every group's open chunk, control first;
- **packed messages**: a message is one ``struct.pack`` of its header onto the group's
  buffer and one ``(log_time, offset)`` pair for its message index;
- **whole ticks**: a full chunk is closed when the next message has a later log time, so
  a tick's topics of one group share a chunk (replay pairs a chunk's samples and
  commands at once); only a timed :meth:`~GroupedWriter.flush` can part a tick.

Every group's first chunk starts with every schema and channel record, so a file cut
anywhere holds each channel's record before its first message. The summary (schemas,
channels, statistics, chunk and metadata indexes, summary offsets) and its CRC are as
mcap-py writes them; the data section CRC is 0 ("not computed", allowed by the spec).
"""

from __future__ import annotations

import struct
import zlib
from typing import BinaryIO

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

from hopper_rt.mcaplog.format import MAGIC, compressor

__all__ = ["GroupedWriter"]

_MESSAGE_HEAD = struct.Struct("<BQHIQQ")  # opcode, length, channel, sequence, times
_MESSAGE_FIXED = 2 + 4 + 8 + 8
_INDEX_HEAD = struct.Struct("<BQHI")  # opcode, length, channel, records' byte length


def _record_bytes(record) -> bytes:
    builder = RecordBuilder()
    record.write(builder)
    return builder.end()


class _Group:
    """One group's open chunk: its records, times and message indexes."""

    __slots__ = ("buf", "end", "first", "indexes", "n", "start")

    def __init__(self) -> None:
        self.buf = bytearray()
        self.first = True  # the group's first chunk: it carries the schemas and channels
        self.indexes: dict[int, list[int]] = {}  # channel -> [t0, offset0, t1, ...]
        self.start = self.end = 0
        self.n = 0


class GroupedWriter:
    """An MCAP file written in chunk groups (see the module docstring).

    Parameters
    ----------
    stream : binary file
        Opened for writing; :meth:`finish` does not close it.
    groups : int
        Number of chunk groups; :meth:`add_message` names one by index.
    chunk_size : int
        A group's chunk is closed once its records exceed this many bytes, at the next
        message with a later log time.
    compression : str
        ``"zstd"``, ``"lz4"`` or ``""``.
    """

    def __init__(self, stream: BinaryIO, *, groups: int, chunk_size: int,
                 compression: str) -> None:
        self.stream = stream
        self.chunk_size = chunk_size
        self.compression = compression
        self._compress = compressor(compression)
        self.groups = [_Group() for _ in range(groups)]
        self.schemas: list[Schema] = []
        self.channels: list[Channel] = []
        self._head = b""  # the schema and channel records every group's first chunk holds
        self.chunk_indexes: list[ChunkIndex] = []
        self.metadata_indexes: list[MetadataIndex] = []
        self.attachment_indexes: list[AttachmentIndex] = []
        self.counts: dict[int, int] = {}
        self.messages = 0
        self.start_ns = self.end_ns = 0

    # set-up ------------------------------------------------------------------------------
    def start(self, profile: str = "", library: str = "") -> None:
        """The magic and the header record."""
        self.stream.write(MAGIC + _record_bytes(Header(profile=profile, library=library)))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        """A new schema's id (from 1)."""
        schema = Schema(id=len(self.schemas) + 1, data=data, encoding=encoding, name=name)
        self.schemas.append(schema)
        self._add_to_head(_record_bytes(schema))
        return schema.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: dict[str, str] | None = None) -> int:
        """A new channel's id (from 1)."""
        channel = Channel(id=len(self.channels) + 1, topic=topic,
                          message_encoding=message_encoding, metadata=dict(metadata or {}),
                          schema_id=schema_id)
        self.channels.append(channel)
        self._add_to_head(_record_bytes(channel))
        self.counts[channel.id] = 0
        return channel.id

    def _add_to_head(self, record: bytes) -> None:
        """A schema or channel record: in every group's first chunk, and, registered late
        (a copy's channels, as their first message comes), in each started group's open
        chunk too, ahead of any message of it (a streaming reader needs it first)."""
        self._head += record
        for g in self.groups:
            if not g.first or g.buf:
                g.buf += record

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """A metadata record, written now (between chunks) and indexed."""
        record = _record_bytes(Metadata(name=name, metadata=dict(data)))
        self.metadata_indexes.append(MetadataIndex(offset=self.stream.tell(),
                                                   length=len(record), name=name))
        self.stream.write(record)

    def add_attachment(self, create_time: int, log_time: int, name: str, media_type: str,
                       data: bytes) -> None:
        """An attachment record, written now (between chunks) and indexed (a recovered
        file keeps the attachments it had)."""
        record = _record_bytes(Attachment(create_time=create_time, log_time=log_time,
                                          name=name, media_type=media_type, data=data))
        self.attachment_indexes.append(AttachmentIndex(
            offset=self.stream.tell(), length=len(record), log_time=log_time,
            create_time=create_time, data_size=len(data), name=name, media_type=media_type))
        self.stream.write(record)

    # per message -------------------------------------------------------------------------
    def add_message(self, group: int, channel_id: int, log_time: int, data: bytes,
                    publish_time: int, sequence: int) -> None:
        """One message into ``group``'s open chunk (closed and written when full)."""
        g = self.groups[group]
        if len(g.buf) > self.chunk_size and (log_time > g.end
                                             or len(g.buf) > 2 * self.chunk_size):
            self._close(g)  # full, and the last tick is whole (or it never ends)
        buf = g.buf
        if not buf and g.first:
            buf += self._head
        index = g.indexes.get(channel_id)
        if index is None:
            index = g.indexes[channel_id] = []
        index.append(log_time)
        index.append(len(buf))
        buf += _MESSAGE_HEAD.pack(Opcode.MESSAGE, _MESSAGE_FIXED + len(data), channel_id,
                                  sequence, log_time, publish_time)
        buf += data
        if g.n == 0:
            g.start = g.end = log_time
        elif log_time < g.start:
            g.start = log_time
        elif log_time > g.end:
            g.end = log_time
        g.n += 1
        self.counts[channel_id] += 1
        if self.messages == 0 or log_time < self.start_ns:
            self.start_ns = log_time
        if log_time > self.end_ns:
            self.end_ns = log_time
        self.messages += 1

    # chunks ------------------------------------------------------------------------------
    def flush(self) -> None:
        """Close and write every group's open chunk, in group order, and flush."""
        for g in self.groups:
            self._close(g)
        self.stream.flush()

    def _close(self, g: _Group) -> None:
        if g.n == 0:
            return
        data = bytes(g.buf)
        packed = self._compress(data) if self._compress is not None else data
        chunk = _record_bytes(Chunk(compression=self.compression, data=packed,
                                    message_end_time=g.end, message_start_time=g.start,
                                    uncompressed_crc=zlib.crc32(data),
                                    uncompressed_size=len(data)))
        offset = self.stream.tell()
        self.stream.write(chunk)
        index_start = offset + len(chunk)
        indexes = bytearray()
        offsets = {}
        for channel, pairs in g.indexes.items():
            offsets[channel] = index_start + len(indexes)
            indexes += _INDEX_HEAD.pack(Opcode.MESSAGE_INDEX, 2 + 4 + 8 * len(pairs), channel,
                                        8 * len(pairs))
            indexes += struct.pack(f"<{len(pairs)}Q", *pairs)
        self.stream.write(indexes)
        self.chunk_indexes.append(ChunkIndex(
            chunk_length=len(chunk), chunk_start_offset=offset, compression=self.compression,
            compressed_size=len(packed), message_end_time=g.end,
            message_index_length=len(indexes), message_index_offsets=offsets,
            message_start_time=g.start, uncompressed_size=len(data)))
        g.buf = bytearray()
        g.first = False
        g.indexes = {}
        g.n = 0

    # the end -----------------------------------------------------------------------------
    def finish(self) -> None:
        """Close every chunk; write the data end, the summary, the footer, the magic."""
        self.flush()
        self.stream.write(_record_bytes(DataEnd(data_section_crc=0)))
        summary_start = self.stream.tell()
        summary, offsets = bytearray(), []

        def group(opcode: int, records) -> None:
            start = len(summary)
            for record in records:
                summary.extend(_record_bytes(record))
            offsets.append(SummaryOffset(group_opcode=opcode,
                                         group_start=summary_start + start,
                                         group_length=len(summary) - start))

        group(Opcode.SCHEMA, self.schemas)
        group(Opcode.CHANNEL, self.channels)
        group(Opcode.STATISTICS, [Statistics(
            attachment_count=len(self.attachment_indexes), channel_count=len(self.channels),
            channel_message_counts=dict(self.counts), chunk_count=len(self.chunk_indexes),
            message_count=self.messages, message_end_time=self.end_ns,
            message_start_time=self.start_ns, metadata_count=len(self.metadata_indexes),
            schema_count=len(self.schemas))])
        group(Opcode.CHUNK_INDEX, self.chunk_indexes)
        if self.attachment_indexes:
            group(Opcode.ATTACHMENT_INDEX, self.attachment_indexes)
        group(Opcode.METADATA_INDEX, self.metadata_indexes)
        offset_start = summary_start + len(summary)
        for offset in offsets:
            summary.extend(_record_bytes(offset))
        crc = zlib.crc32(bytes(summary))
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start,
                                     offset_start), crc)
        self.stream.write(bytes(summary))
        self.stream.write(_record_bytes(Footer(summary_start=summary_start,
                                               summary_offset_start=offset_start,
                                               summary_crc=crc)))
        self.stream.write(MAGIC)
