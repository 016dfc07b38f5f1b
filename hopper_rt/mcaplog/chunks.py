"""Chunks decompressed within a bound, and the messages of an indexed file read through it.

A log is untrusted input: an 18 kB file whose zstd frame declares 860 MB decompresses to
860 MB in ``mcap``'s own reader (``zstandard.decompress`` allocates what the frame says,
whatever bound it is given). Here every chunk is decompressed by streaming, at most
:data:`MAX_CHUNK_BYTES` (and at most what the chunk record declares), then CRC-checked.
A run's chunks are about 64 KiB (``[log] chunk_size_bytes``); the bound leaves room for
other tools' (the mcap CLI writes 4 MiB chunks by default).
"""

from __future__ import annotations

import io
import os
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import BinaryIO

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, ChunkIndex, McapRecord, Message, Schema
from mcap.summary import Summary

from hopper_rt.mcaplog.errors import LogError
from hopper_rt.mcaplog.fastread import chunk_payloads
from hopper_rt.mcaplog.format import known_compressions

__all__ = ["MAX_CHUNK_BYTES", "chunk_data", "chunk_records", "indexed_chunk_data",
           "indexed_messages", "message_index_bytes", "verify_chunks"]

#: The largest decompressed chunk read, bytes.
MAX_CHUNK_BYTES = 64 << 20
_READ_BYTES = 1 << 20
_CHUNK_HEADER_MAX = 1 << 10  # a chunk record's fields besides its data


def chunk_records(chunk: Chunk, *, where: str = "a chunk",
                  limit_bytes: int | None = None) -> list[McapRecord]:
    """The Schema, Channel and Message records of ``chunk``.

    Parameters
    ----------
    chunk : mcap.records.Chunk
        The chunk record.
    where : str
        How to name the chunk in an error ("the chunk at byte 1234 of f.mcap").
    limit_bytes : int, optional
        The most decompressed bytes accepted (default :data:`MAX_CHUNK_BYTES`).

    Raises
    ------
    LogError
        The chunk declares or decompresses to more than ``limit_bytes`` or than it
        declares, its compression is unknown, its data is damaged or its CRC is wrong.
    """
    return data_records(chunk_data(chunk, where=where, limit_bytes=limit_bytes), where)


def chunk_data(chunk: Chunk, *, where: str = "a chunk", limit_bytes: int | None = None
               ) -> bytes:
    """The decompressed, CRC-checked records of ``chunk`` (the checks of
    :func:`chunk_records`, which raises the same errors)."""
    limit_bytes = MAX_CHUNK_BYTES if limit_bytes is None else limit_bytes
    declared = chunk.uncompressed_size
    if declared > limit_bytes:
        raise LogError(f"{where} declares {declared} bytes uncompressed, more than the "
                       f"{limit_bytes} bytes a chunk may have here")
    data = _decompress(chunk, declared, where)
    if len(data) != declared:
        raise LogError(f"{where} decompresses to {len(data)}{'+' * (len(data) > declared)} "
                       f"bytes, not the {declared} it declares")
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise LogError(f"{where} fails its CRC (damaged)")
    return data


def _decompress(chunk: Chunk, declared: int, where: str) -> bytes:
    """At most ``declared + 1`` bytes of the chunk's data, decompressed by streaming."""
    most = declared + 1
    try:
        if chunk.compression == "":
            return bytes(chunk.data[:most])
        if chunk.compression == "zstd":
            import zstandard

            reader = zstandard.ZstdDecompressor().stream_reader(io.BytesIO(chunk.data))
            return _read_up_to(reader, most)
        if chunk.compression == "lz4":
            import lz4.frame

            return lz4.frame.LZ4FrameDecompressor().decompress(chunk.data, max_length=most)
    except ImportError as err:
        raise LogError(f"{where} is {chunk.compression}-compressed and {err.name} is not "
                       "installed") from None
    except Exception as err:  # zstd/lz4 errors on damaged data
        raise LogError(f"{where} does not decompress ({type(err).__name__}: {err})") from None
    raise LogError(f"{where} has unknown compression {chunk.compression!r} (known: "
                   f"{known_compressions()})")


def _read_up_to(reader, most: int) -> bytes:
    out = bytearray()
    while len(out) < most:
        part = reader.read(min(_READ_BYTES, most - len(out)))
        if not part:
            break
        out += part
    return bytes(out)


def data_records(data: bytes, where: str) -> list[McapRecord]:
    stream = ReadDataStream(io.BytesIO(data))
    records: list[McapRecord] = []
    try:
        while stream.count < len(data):
            opcode = stream.read1()
            length = stream.read8()
            if opcode == Opcode.MESSAGE:
                records.append(Message.read(stream, length))
            elif opcode == Opcode.CHANNEL:
                records.append(Channel.read(stream))
            elif opcode == Opcode.SCHEMA:
                records.append(Schema.read(stream))
            else:  # a record type this reader does not know: skip it
                stream.read(length)
    except Exception as err:  # a short read or a bad field inside the chunk
        raise LogError(f"{where} holds a damaged record ({type(err).__name__}: {err})") from None
    return records


def indexed_messages(f: BinaryIO, summary: Summary, topics: Iterable[str] | None = None,
                     *, name: str = "the log", skip_offsets: set[int] | frozenset = frozenset()
                     ) -> Iterator[tuple[Schema | None, Channel, Message]]:
    """``(schema, channel, message)`` of a complete, indexed file, chunk by chunk in file
    order (this writer's file order is log-time order), each chunk through
    :func:`chunk_records`: memory stays at one chunk whatever the file's size.

    ``skip_offsets``: chunks (by byte offset) to leave out, e.g. those
    :func:`verify_chunks` found damaged.

    Raises
    ------
    LogError
        A chunk is over the bound, damaged, or not where its index says.
    """
    wanted = None if topics is None else set(topics)
    channels = summary.channels
    ids = None if wanted is None else {c.id for c in channels.values() if c.topic in wanted}
    for index in sorted(summary.chunk_indexes, key=lambda i: i.chunk_start_offset):
        if index.chunk_start_offset in skip_offsets or (
                ids is not None and not ids.intersection(index.message_index_offsets)):
            continue
        where = f"{name}: the chunk at byte {index.chunk_start_offset}"
        for record in chunk_records(_read_chunk(f, index.chunk_start_offset, where),
                                    where=where):
            if not isinstance(record, Message):
                continue
            channel = channels.get(record.channel_id)
            if channel is None or (ids is not None and channel.id not in ids):
                continue
            yield summary.schemas.get(channel.schema_id), channel, record


def indexed_chunk_data(f: BinaryIO, summary: Summary, channel_ids: set[int] | None, *,
                       name: str = "the log", skip_offsets: set[int] | frozenset = frozenset()
                       ) -> Iterator[tuple[bytes, str, ChunkIndex]]:
    """``(records, where, chunk index)`` of each chunk holding one of ``channel_ids`` (all
    chunks for None), in file order, decompressed and checked one at a time
    (:func:`chunk_data`): for :mod:`~hopper_rt.mcaplog.fastread`, which reads the records
    without mcap-py."""
    for index in sorted(summary.chunk_indexes, key=lambda i: i.chunk_start_offset):
        if index.chunk_start_offset in skip_offsets or (
                channel_ids is not None and not channel_ids.intersection(
                    index.message_index_offsets)):
            continue
        where = f"{name}: the chunk at byte {index.chunk_start_offset}"
        data = chunk_data(_read_chunk(f, index.chunk_start_offset, where), where=where)
        yield data, where, index


def message_index_bytes(f: BinaryIO, index) -> tuple[bytes, int]:
    """The message index records after a chunk, and their file offset (read at most
    what the file holds and :data:`MAX_CHUNK_BYTES`)."""
    start = index.chunk_start_offset + index.chunk_length
    size = os.fstat(f.fileno()).st_size
    f.seek(start)
    return f.read(max(0, min(index.message_index_length, size - start, MAX_CHUNK_BYTES))), start


def _read_chunk(f: BinaryIO, offset: int, where: str) -> Chunk:
    """The chunk record at ``offset``, its length checked against the file and the bound
    before anything is read (a length field of 2**60 must not become an allocation)."""
    size = os.fstat(f.fileno()).st_size
    f.seek(offset)
    head = f.read(9)
    if len(head) != 9 or head[0] != Opcode.CHUNK:
        raise LogError(f"{where} is not a chunk (the index is wrong)")
    length = int.from_bytes(head[1:], "little")
    if length > min(size - offset - 9, MAX_CHUNK_BYTES + _CHUNK_HEADER_MAX):
        raise LogError(f"{where} claims {length} bytes, more than the file or a chunk has")
    body = f.read(length)
    try:
        return Chunk.read(ReadDataStream(io.BytesIO(body)))
    except Exception as err:
        raise LogError(f"{where} is damaged ({type(err).__name__}: {err})") from None


@dataclass(frozen=True)
class DamagedChunk:
    """A chunk whose record is whole but whose content is not (CRC, compression, a bad
    record inside): its messages are lost, the chunks around it are not.

    Attributes
    ----------
    number : int
        The chunk's place in the file, from 1.
    offset : int
        Its byte offset.
    start_ns, end_ns : int
        The log-time range its record (or index) declares for its messages.
    why : str
        What is wrong, one line.
    """

    number: int
    offset: int
    start_ns: int
    end_ns: int
    why: str

    def describe(self) -> str:
        """``chunk 12 (log time 3.201-3.399 s): ...``"""
        return (f"chunk {self.number} (log time {self.start_ns * 1e-9:.3f}-"
                f"{self.end_ns * 1e-9:.3f} s, byte {self.offset}): {self.why}")


def verify_chunks(f: BinaryIO, summary: Summary, *, name: str = "the log") -> list:
    """Every chunk of an indexed file decompressed, CRC-checked and its records' framing
    walked (:func:`chunk_data`, one at a time); the damaged ones as
    :class:`DamagedChunk`, numbered in file order from 1."""
    damaged = []
    indexes = sorted(summary.chunk_indexes, key=lambda i: i.chunk_start_offset)
    for number, index in enumerate(indexes, 1):
        where = f"{name}: the chunk at byte {index.chunk_start_offset}"
        try:
            data = chunk_data(_read_chunk(f, index.chunk_start_offset, where), where=where)
            chunk_payloads(data, frozenset(), where)  # the records' framing, no objects
        except LogError as err:
            damaged.append(DamagedChunk(number, index.chunk_start_offset,
                                        index.message_start_time, index.message_end_time,
                                        str(err).removeprefix(f"{where} ")))
    return damaged
