"""A log's messages as dicts: :func:`read_messages` (:class:`LogMessages`).

It works on complete files (through the summary and the chunk indexes, a chunk at a time)
and on files cut short by a kill (a linear scan up to the last complete chunk, flagged
``complete=False``). :mod:`~hopper_rt.mcaplog.info` re-exports these names.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Iterator

import orjson
from mcap.records import Channel, Message, Schema

from hopper_rt.mcaplog.chunks import indexed_chunk_data, message_index_bytes
from hopper_rt.mcaplog.decode import json_kind
from hopper_rt.mcaplog.errors import LogError, TruncatedLogError
from hopper_rt.mcaplog.fastread import chunk_payloads, decode_json_batch, indexed_payloads
from hopper_rt.mcaplog.scan import Scan, open_log, read_summary, scan_messages
from hopper_rt.mcaplog.topics import FOXGLOVE_LOG


class LogMessages:
    """The messages of a log as ``(topic, log_time_ns, dict)``; see :func:`read_messages`.

    Attributes
    ----------
    path : str
        The file.
    complete : bool
        The file is complete; messages come in log-time order through its index.
    problem : str or None
        For a file cut short: why the stream stopped (set once iteration reaches it).
    """

    def __init__(self, path: str | os.PathLike, topics: Iterable[str] | None, strict: bool,
                 window_ns: tuple[int, int] | None = None,
                 window_topics: Iterable[str] = ()):
        self.path = os.fspath(path)
        self.topics = None if topics is None else set(topics)
        self.strict = strict
        self.window_ns = window_ns
        self.window_topics = frozenset(window_topics) if window_ns is not None else frozenset()
        with open_log(self.path) as f:
            found = read_summary(f)
            self._size = os.fstat(f.fileno()).st_size
        self.complete = found is not None
        self._summary = found[1] if found is not None else None
        self.problem: str | None = None

    def __iter__(self) -> Iterator[tuple[str, int, dict]]:
        decoders: dict[int, _Decoder] = {}
        if self.complete:
            with open_log(self.path) as f:
                yield from self._indexed(f, self._same_summary(f))
            return
        scan = Scan(self.path)
        for channel, schema, message in scan_messages(scan):
            if ((self.topics is None or channel.topic in self.topics)
                    and not self._outside(channel.topic, message.log_time)):
                yield self._decode(decoders, channel, schema, message)
        self.problem = scan.problem
        if self.strict and self.problem:
            raise TruncatedLogError(f"{self.problem}; recover it with `hopper-rt log recover`")

    def batches(self) -> Iterator[tuple[dict[str, tuple[list[int], list[dict]]], list[str]]]:
        """The messages a chunk at a time: ``(per_topic, order)``, ``per_topic`` mapping a
        topic to its log times and messages in the chunk, ``order`` the topic of each
        message in file order (replay pairs a chunk's samples and commands at once). A cut
        file comes a message at a time."""
        if not self.complete:
            for topic, t_ns, message in self:
                yield {topic: ([t_ns], [message])}, [topic]
            return
        with open_log(self.path) as f:
            yield from self._chunk_batches(f, self._same_summary(f))

    def _same_summary(self, f):
        """The summary read when the file was opened, if it has not changed since (its
        size), else read again (a complete file that changed is an error)."""
        if os.fstat(f.fileno()).st_size == self._size:
            return self._summary
        found = read_summary(f)
        if found is None:
            raise LogError(f"{self.path}: changed while being read")
        return found[1]

    def _indexed(self, f, summary) -> Iterator[tuple[str, int, dict]]:
        for per_topic, order in self._chunk_batches(f, summary):
            for topic, i in in_file_order(order):
                times, messages = per_topic[topic]
                yield topic, times[i], messages[i]

    def _chunk_batches(self, f, summary):
        """A complete file's messages, chunk by chunk in file order (the writer writes in
        the loop's hand-off order, which is log-time order): each chunk's records walked
        without mcap-py objects, each channel's messages decoded as one batch
        (:mod:`~hopper_rt.mcaplog.fastread`), then interleaved again in file order."""
        channels = {c.id: c for c in summary.channels.values()
                    if self.topics is None or c.topic in self.topics}
        decoders = {cid: self._decoder(c, summary.schemas.get(c.schema_id))
                    for cid, c in channels.items()}
        topic = {cid: c.topic for cid, c in channels.items()}
        windowed = {cid for cid, name in topic.items() if name in self.window_topics}
        skip = set()
        if windowed:  # chunks of windowed topics only, wholly outside the window
            lo, hi = self.window_ns
            skip = {i.chunk_start_offset for i in summary.chunk_indexes
                    if set(i.message_index_offsets) & set(channels) <= windowed
                    and (i.message_end_time < lo or i.message_start_time > hi)}
        for data, where, index in indexed_chunk_data(f, summary, set(channels),
                                                     name=self.path, skip_offsets=skip):
            found = None
            if _many_per_channel(index):
                indexes, at = message_index_bytes(f, index)
                found = indexed_payloads(data, indexes, at, index.message_index_offsets,
                                         channels)
            per, order = found if found is not None else chunk_payloads(data, channels, where)
            if windowed:
                per, order = self._in_window(per, order, windowed)
            # (One topic, one channel: this writer's logs; a topic on two channels would
            # merge here, in file order either way.)
            if len({topic[cid] for cid in per}) < len(per):
                per = _merge_by_topic(per, order, topic)
                yield ({name: (times, [decoders[cid].decode_one(p, where) for cid, p in msgs])
                        for name, (times, msgs) in per.items()},
                       [topic[cid] for cid in order])
                continue
            yield ({topic[cid]: (times, decoders[cid].batch(payloads, where))
                    for cid, (times, payloads) in per.items()},
                   [topic[cid] for cid in order])

    def _in_window(self, per, order, windowed):
        """``per``/``order`` without the windowed channels' messages outside the window."""
        lo, hi = self.window_ns
        keep_per, keep_order = {}, []
        for cid, i in in_file_order(order):
            t = per[cid][0][i]
            if cid in windowed and not lo <= t <= hi:
                continue
            times, payloads = keep_per.setdefault(cid, ([], []))
            times.append(t)
            payloads.append(per[cid][1][i])
            keep_order.append(cid)
        return keep_per, keep_order

    def _outside(self, topic: str, t_ns: int) -> bool:
        """A message of a windowed topic outside the window."""
        if topic not in self.window_topics:
            return False
        lo, hi = self.window_ns
        return not lo <= t_ns <= hi

    def _decoder(self, channel: Channel, schema: Schema | None) -> _Decoder:
        if channel.message_encoding != "json":
            raise LogError(f"{self.path}: {channel.topic} is encoded as "
                           f"{channel.message_encoding!r}, not JSON")
        return _Decoder(schema)

    def _decode(self, decoders: dict, channel: Channel, schema: Schema | None,
                message: Message) -> tuple[str, int, dict]:
        decoder = decoders.get(channel.id)
        if decoder is None:
            decoder = decoders[channel.id] = self._decoder(channel, schema)
        return channel.topic, message.log_time, decoder(message.data,
                                                        f"{self.path}: {channel.topic}")


class _Decoder:
    """JSON -> dict, non-finite floats back to NaN: a float field left out of the message
    (``"type": "number"``, not required), or ``null`` (``["number", "null"]``, logs
    written before that rule)."""

    def __init__(self, schema: Schema | None):
        self.nan_fields: list[str] = []
        self.n_props = -1  # a message with this many fields lacks none
        # /events as foxglove.Log: readers here get its kind and text by those names too.
        self.as_event = schema is not None and schema.name == FOXGLOVE_LOG
        if schema is not None and schema.encoding == "jsonschema":
            try:
                doc = orjson.loads(schema.data)
                props = doc.get("properties", {})
                required = set(doc.get("required", ()))
            except (orjson.JSONDecodeError, AttributeError, TypeError):
                props, required = {}, set()
            self.n_props = len(props)
            for name, prop in props.items():
                kind = prop.get("type") if isinstance(prop, dict) else None
                if ((kind == "number" and name not in required)
                        or (isinstance(kind, list) and "number" in kind and "null" in kind)):
                    self.nan_fields.append(name)

    def __call__(self, data: bytes, where: str) -> dict:
        """One message; ``where`` names it in an error (:class:`LogError`: not a JSON
        object)."""
        try:
            message = orjson.loads(data)
        except orjson.JSONDecodeError as err:
            raise LogError(f"{where}: a message is not JSON ({err})") from None
        if type(message) is not dict:
            raise LogError(f"{where}: a message is {json_kind(message)}, not a JSON object")
        return self._fix(message)

    decode_one = __call__

    def batch(self, payloads: list[bytes], where: str) -> list[dict]:
        """Many messages of this channel at once (one ``orjson`` call).

        Raises
        ------
        LogError
            A message is not JSON, or not a JSON object (every record is one)."""
        messages = decode_json_batch(payloads, where)
        for i, message in enumerate(messages):
            if type(message) is not dict:
                raise LogError(f"{where}: message {i} of its channel is "
                               f"{json_kind(message)}, not a JSON object")
        if self.as_event:
            for message in messages:
                self._fix(message)
        elif self.nan_fields:
            full = self.n_props
            for message in messages:
                if len(message) != full:  # a non-finite float was left out
                    self._fix(message)
        return messages

    def _fix(self, message: dict) -> dict:
        for name in self.nan_fields:
            if message.get(name) is None:
                message[name] = math.nan
        if self.as_event:
            message["kind"], message["text"] = message.get("name", ""), message.get("message", "")
        return message


#: Through the message indexes when a chunk's channels average this many messages: the
#: numpy path costs per channel, the record walk per record (a chunk group's chunk holds
#: hundreds per channel, a chunk of every topic a few dozen: there the walk is faster).
INDEX_PATH_MIN_PER_CHANNEL = 48


def _many_per_channel(index) -> bool:
    channels = len(index.message_index_offsets)
    messages = (index.message_index_length - 15 * channels) // 16  # 16 bytes each
    return channels > 0 and messages >= INDEX_PATH_MIN_PER_CHANNEL * channels


def in_file_order(order: list) -> Iterator[tuple[object, int]]:
    """``(key, i)`` for each message of a chunk in file order: ``order`` holds each
    message's key (channel or topic), ``i`` is its place among that key's messages."""
    at: dict = {}
    for key in order:
        i = at.get(key, 0)
        at[key] = i + 1
        yield key, i


def _merge_by_topic(per, order, topic):
    """Channels of the same topic merged in file order: ``{topic: (times, [(channel,
    payload), ...])}``."""
    merged: dict[str, tuple[list[int], list]] = {}
    for cid, i in in_file_order(order):
        times, msgs = merged.setdefault(topic[cid], ([], []))
        times.append(per[cid][0][i])
        msgs.append((cid, per[cid][1][i]))
    return merged


def read_messages(path: str | os.PathLike, topics: Iterable[str] | None = None, *,
                  strict: bool = False, window_ns: tuple[int, int] | None = None,
                  window_topics: Iterable[str] = ()) -> LogMessages:
    """The messages of a log, for replay and plotting.

    Parameters
    ----------
    path : str or os.PathLike
        The log.
    topics : iterable of str, optional
        Only these topics (default all).
    strict : bool
        Raise :class:`TruncatedLogError` at the end of a file cut short, instead of only
        setting :attr:`LogMessages.problem`.
    window_ns, window_topics : optional
        Of the ``window_topics``, only the messages with a log time in ``window_ns``
        (inclusive, ns); a complete file's chunks holding nothing else and lying outside
        the window are not read at all (``plot --window``).

    Returns
    -------
    LogMessages
        Iterable of ``(topic, log_time_ns, dict)``: in file order (the writer's, which is
        log-time order) through the index
        when the file is complete (``.complete``), else in file order up to the last
        complete chunk (``.complete`` False, ``.problem`` set when the end is reached).
        Non-finite floats (written as ``null``) come back as NaN.

    Raises
    ------
    LogError
        Not a readable MCAP file (one line), or a channel that is not JSON.
    """
    return LogMessages(path, topics, strict, window_ns, window_topics)
