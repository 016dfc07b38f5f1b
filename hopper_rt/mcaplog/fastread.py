"""The messages of a decompressed chunk without a Python object per record.

mcap-py's reader builds a :class:`mcap.records.Message` (and reads it through a stream
object) for every record of every chunk, wanted or not; replay wants two topics of the
five a tick writes. Here a chunk's records are walked with :func:`struct.unpack_from`
over the decompressed bytes: a record whose channel is not wanted costs one unpack, and a
wanted one is a ``(channel_id, log_time_ns, payload)`` tuple. The payloads of one channel
in one chunk are then decoded together (:func:`decode_json_batch`: one ``orjson`` call
over a JSON array of them), which halves the per-message cost of many small messages.

MCAP record layout (the spec): ``opcode u8 | length u64 | body``; a Message body is
``channel_id u16 | sequence u32 | log_time u64 | publish_time u64 | data``.
"""

from __future__ import annotations

import struct
from collections.abc import Container

import numpy as np
import orjson

from hopper_rt.mcaplog.errors import LogError

__all__ = ["chunk_payloads", "decode_json_batch", "indexed_payloads"]

_RECORD = struct.Struct("<BQ")
_MESSAGE = struct.Struct("<HIQQ")
_MESSAGE_OPCODE = 0x05
_HEAD = _RECORD.size  # 9
_MESSAGE_HEAD = _MESSAGE.size  # 22
_INDEX = struct.Struct("<BQHI")  # a message index: opcode, length, channel, pairs' bytes
_INDEX_OPCODE = 0x07


def chunk_payloads(data: bytes, wanted: Container[int] | None, where: str
                   ) -> dict[int, tuple[list[int], list[bytes]]]:
    """The wanted messages of one decompressed chunk, per channel id: their log times
    (ns) and payloads, in the chunk's order.

    Parameters
    ----------
    data : bytes
        The chunk's records, decompressed (and CRC-checked by the caller).
    wanted : container of int or None
        Channel ids to keep (None: every channel).
    where : str
        How to name the chunk in an error.

    Raises
    ------
    LogError
        A record runs past the chunk's end, or a message record is shorter than its
        header.
    """
    out: dict[int, tuple[list[int], list[bytes]]] = {}
    order: list[int] = []
    unpack_record, unpack_message = _RECORD.unpack_from, _MESSAGE.unpack_from
    end, pos = len(data), 0
    try:
        while pos < end:
            opcode, length = unpack_record(data, pos)
            body = pos + _HEAD
            pos = body + length
            if pos > end:
                raise LogError(f"{where} holds a damaged record (it runs {pos - end} bytes "
                               "past the chunk's end)")
            if opcode != _MESSAGE_OPCODE:
                continue  # schemas and channels: the summary has them
            if length < _MESSAGE_HEAD:
                raise LogError(f"{where} holds a damaged record (a message of {length} "
                               "bytes)")
            channel, _, log_time, _ = unpack_message(data, body)
            if wanted is not None and channel not in wanted:
                continue
            times, payloads = out.get(channel) or out.setdefault(channel, ([], []))
            times.append(log_time)
            payloads.append(data[body + _MESSAGE_HEAD:pos])
            order.append(channel)
    except struct.error:
        raise LogError(f"{where} holds a damaged record (cut inside its header)") from None
    return out, order


def index_times(indexes: bytes, pos: int, channel: int) -> list[int]:
    """The log times of the message index record of ``channel`` at ``pos`` in
    ``indexes`` (empty when the record there is not that channel's index)."""
    if pos < 0 or pos + 15 > len(indexes):
        return []
    opcode, _, cid, nbytes = _INDEX.unpack_from(indexes, pos)
    if opcode != _INDEX_OPCODE or cid != channel or pos + 15 + nbytes > len(indexes):
        return []
    pairs = np.frombuffer(indexes, dtype="<u8", count=nbytes // 16 * 2, offset=pos + 15)
    return pairs[0::2].tolist()


def indexed_payloads(data: bytes, indexes: bytes, index_start: int,
                     offsets: dict[int, int], wanted: Container[int]
                     ) -> tuple[dict[int, tuple[list[int], list[bytes]]], list[int]] | None:
    """:func:`chunk_payloads` through the chunk's message indexes: only the wanted
    channels' records are touched, their offsets and times read with numpy.

    ``indexes`` are the message index records that follow the chunk (starting at file
    offset ``index_start``), ``offsets`` the chunk index's ``message_index_offsets``.
    Returns None when an index does not match the records (a file from another writer,
    or damaged): the caller then walks the records.
    """
    arr = np.frombuffer(data, dtype=np.uint8)
    per: dict[int, tuple[list[int], list[bytes]]] = {}
    starts_all, channels_all = [], []
    for channel, at in offsets.items():
        if channel not in wanted:
            continue
        pos = at - index_start
        if pos < 0 or pos + 15 > len(indexes):
            return None
        opcode, _, cid, nbytes = _INDEX.unpack_from(indexes, pos)
        if opcode != _INDEX_OPCODE or cid != channel or pos + 15 + nbytes > len(indexes):
            return None
        pairs = np.frombuffer(indexes, dtype="<u8", count=nbytes // 8, offset=pos + 15)
        times, starts = pairs[0::2], pairs[1::2].astype(np.int64)
        if starts.size and (starts.max() + _HEAD + _MESSAGE_HEAD > len(data)):
            return None
        head = arr[starts[:, None] + np.arange(_HEAD + 2)]  # opcode, length, channel
        lengths = head[:, 1:9].copy().view("<u8").ravel().astype(np.int64)
        ids = head[:, 9:11].copy().view("<u2").ravel()
        ends = starts + _HEAD + lengths
        if ((head[:, 0] != _MESSAGE_OPCODE).any() or (ids != channel).any()
                or (lengths < _MESSAGE_HEAD).any() or (ends > len(data)).any()):
            return None
        body = (starts + _HEAD + _MESSAGE_HEAD).tolist()
        per[channel] = (times.tolist(), [data[a:b] for a, b in zip(body, ends.tolist(),
                                                                 strict=True)])
        starts_all.append(starts)
        channels_all.append(np.full(starts.size, channel, dtype=np.int64))
    if not starts_all:
        return per, []
    order = np.concatenate(channels_all)[np.argsort(np.concatenate(starts_all),
                                                    kind="stable")]
    return per, order.tolist()


def decode_json_batch(payloads: list[bytes], where: str) -> list:
    """The JSON messages ``payloads`` decoded with one ``orjson`` call (as the array
    ``[p0,p1,...]``); if that fails (a damaged or non-JSON message), one by one, so the
    error names the message.

    Raises
    ------
    LogError
        A payload is not JSON.
    """
    try:
        batch = orjson.loads(b"[" + b",".join(payloads) + b"]")
        if len(batch) == len(payloads):  # (a payload "1,2" would be two items)
            return batch
    except orjson.JSONDecodeError:
        pass
    out = []
    for i, payload in enumerate(payloads):
        try:
            out.append(orjson.loads(payload))
        except orjson.JSONDecodeError as err:
            raise LogError(f"{where}: message {i} of its channel is not JSON ({err})") from None
    return out
