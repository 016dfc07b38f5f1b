"""A complete file's summary section read in one go, its chunk indexes with ``struct``.

mcap-py's reader parses the summary field by field from the file (a ``read`` call per
integer): on a 60 s log, whose summary holds a chunk index per chunk (about 900, each with
a message-index offset per channel), that was a tenth of a replay. :func:`fast_summary`
reads the section's bytes at once, parses the chunk indexes with ``struct`` and leaves every
other record (schemas, channels, statistics, metadata and attachment indexes: a few) to
mcap-py's own record classes, so the :class:`~mcap.summary.Summary` is the one mcap-py would
build (a test compares them). Anything unexpected returns None: the caller then uses
mcap-py's reader.
"""

from __future__ import annotations

import io
import struct
from typing import BinaryIO

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import (
    AttachmentIndex,
    Channel,
    ChunkIndex,
    MetadataIndex,
    Schema,
    Statistics,
)
from mcap.summary import Summary

_FOOTER = struct.Struct("<BQQQI")  # opcode, record length, summary start, offset start, crc
_RECORD_HEAD = struct.Struct("<BQ")
_CHUNK_INDEX_HEAD = struct.Struct("<QQQQI")
_OFFSET = struct.Struct("<HQ")
_U64, _U32 = struct.Struct("<Q"), struct.Struct("<I")
_SIZES = struct.Struct("<QQ")
_OTHERS = {Opcode.SCHEMA: Schema, Opcode.CHANNEL: Channel, Opcode.STATISTICS: Statistics,
           Opcode.METADATA_INDEX: MetadataIndex, Opcode.ATTACHMENT_INDEX: AttachmentIndex}
_MAGIC_BYTES = 8


def fast_summary(f: BinaryIO, size: int) -> Summary | None:
    """The summary of a complete file of ``size`` bytes, or None (no summary section, or
    anything this parser does not expect)."""
    try:
        f.seek(size - _MAGIC_BYTES - _FOOTER.size)
        opcode, _, start, _, _ = _FOOTER.unpack(f.read(_FOOTER.size))
        end = size - _MAGIC_BYTES - _FOOTER.size
        if opcode != Opcode.FOOTER or not 0 < start <= end:
            return None
        f.seek(start)
        data = f.read(end - start)
        return _parse(data) if len(data) == end - start else None
    except (OSError, struct.error, ValueError, KeyError, UnicodeDecodeError):
        return None


def _parse(data: bytes) -> Summary | None:
    summary = Summary()
    pos, n = 0, len(data)
    while pos < n:
        opcode, length = _RECORD_HEAD.unpack_from(data, pos)
        body_start = pos + _RECORD_HEAD.size
        pos = body_start + length
        if pos > n:
            return None
        if opcode == Opcode.CHUNK_INDEX:
            summary.chunk_indexes.append(_chunk_index(data, body_start, pos))
            continue
        if opcode == Opcode.SUMMARY_OFFSET:
            continue
        kind = _OTHERS.get(opcode)
        if kind is None:
            return None
        record = kind.read(ReadDataStream(io.BytesIO(data[body_start:pos])))
        if isinstance(record, Statistics):
            summary.statistics = record
        elif isinstance(record, Schema):
            summary.schemas[record.id] = record
        elif isinstance(record, Channel):
            summary.channels[record.id] = record
        elif isinstance(record, MetadataIndex):
            summary.metadata_indexes.append(record)
        else:
            summary.attachment_indexes.append(record)
    return summary


def _chunk_index(data: bytes, pos: int, end: int) -> ChunkIndex:
    start_ns, end_ns, offset, length, offsets_bytes = _CHUNK_INDEX_HEAD.unpack_from(data, pos)
    pos += _CHUNK_INDEX_HEAD.size
    offsets = dict(_OFFSET.iter_unpack(data[pos:pos + offsets_bytes]))
    pos += offsets_bytes
    (index_length,) = _U64.unpack_from(data, pos)
    (name_bytes,) = _U32.unpack_from(data, pos + 8)
    pos += 12
    compression = data[pos:pos + name_bytes].decode()
    compressed, uncompressed = _SIZES.unpack_from(data, pos + name_bytes)
    if pos + name_bytes + _SIZES.size != end:
        raise ValueError("a chunk index of an unexpected length")
    return ChunkIndex(message_start_time=start_ns, message_end_time=end_ns,
                      chunk_start_offset=offset, chunk_length=length,
                      message_index_offsets=offsets, message_index_length=index_length,
                      compression=compression, compressed_size=compressed,
                      uncompressed_size=uncompressed)
