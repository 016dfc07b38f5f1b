"""Crafted logs for tests of bad input: a copy of a real log with some of it changed."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from mcap.reader import make_reader
from mcap.writer import Writer

Payload = Callable[[str, bytes], bytes]


def copy_log(src: Path, dst: Path, *, payload: Payload | None = None,
             metadata: Callable[[str, dict], dict] | None = None) -> Path:
    """A copy of the log ``src`` at ``dst``, written by the ``mcap`` library: each
    message's bytes through ``payload(topic, data)`` and each metadata record's map
    through ``metadata(name, map)`` when given."""
    with open(src, "rb") as fin, open(dst, "wb") as f:
        reader = make_reader(fin)
        w = Writer(f)
        w.start()
        schemas, channels = {}, {}
        for schema, channel, msg in reader.iter_messages():
            if schema is not None and schema.id not in schemas:
                schemas[schema.id] = w.register_schema(schema.name, schema.encoding,
                                                       schema.data)
            if channel.id not in channels:
                channels[channel.id] = w.register_channel(
                    channel.topic, channel.message_encoding,
                    schemas.get(channel.schema_id, 0), channel.metadata)
            data = msg.data if payload is None else payload(channel.topic, msg.data)
            w.add_message(channels[channel.id], msg.log_time, data, msg.publish_time)
        fin.seek(0)
        for m in make_reader(fin).iter_metadata():
            data = dict(m.metadata)
            w.add_metadata(m.name, data if metadata is None else metadata(m.name, data))
        w.finish()
    return dst


def on_topic(topic: str, change: Callable[[bytes], bytes]) -> Payload:
    """A ``payload`` for :func:`copy_log` that changes the messages of ``topic`` only."""
    return lambda t, data: change(data) if t == topic else data
