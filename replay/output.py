"""Writing a replay next to its recording: the original messages plus ``/replay/command``
and ``/replay/hop`` (same JSON schemas as ``/command`` and ``/hop``) in one complete,
indexed MCAP file, so a viewer shows recorded and replayed commands side by side."""

from __future__ import annotations

import os
from pathlib import Path

from hopper_rt import __version__
from hopper_rt.atomic import atomic_output
from hopper_rt.mcaplog import LogError, layout_of, log_info
from hopper_rt.mcaplog.chunks import indexed_messages
from hopper_rt.mcaplog.errors import one_line
from hopper_rt.mcaplog.format import resolve_compression
from hopper_rt.mcaplog.mcapfile import GroupedWriter
from hopper_rt.mcaplog.scan import Scan, open_log, read_summary, scan_messages
from hopper_rt.mcaplog.topics import record_json
from hopper_rt.records import CommandRecord, HopRecord
from replay.engine import ReplayReport

#: Chunk size of a replay output (the records of a chunk before compression), bytes:
#: mcap-py's default, which this output was written with before.
OUTPUT_CHUNK_BYTES = 1024 * 1024

REPLAY_COMMAND, REPLAY_HOP = "/replay/command", "/replay/hop"


def _originals(path: str):
    with open_log(path) as f:
        found = read_summary(f)
        if found is not None:
            _, summary = found
            for schema, channel, message in indexed_messages(f, summary, name=path):
                yield channel, schema, message
            return
    yield from scan_messages(Scan(path))


def write_replay_log(report: ReplayReport, out: str | os.PathLike) -> int:
    """Write ``report``'s log with the replayed records added (``replay(...,
    keep_records=True)``); returns the messages written.

    Raises
    ------
    LogError
        The output cannot be written (one line).
    """
    src, dst = report.path, os.fspath(out)
    if Path(dst).resolve() == Path(src).resolve():
        raise LogError(f"{dst}: the output must differ from the log replayed")
    metadata = log_info(src).metadata
    try:
        with atomic_output(dst) as fh:  # created exclusively: no planted symlink followed
            return _write(fh, src, metadata, report)
    except OSError as err:
        raise LogError(f"{dst}: cannot write: {err.strerror or one_line(err)}") from err


def _write(fh, src: str, metadata: dict, report: ReplayReport) -> int:
    writer = GroupedWriter(fh, groups=1, chunk_size=OUTPUT_CHUNK_BYTES,
                           compression=resolve_compression("auto"))
    writer.start(profile="", library=f"hopper-rt {__version__} replay")
    schemas: dict[int, int] = {}
    channels: dict[int, int] = {}

    def replay_channel(topic: str, cls: type) -> int:
        layout = layout_of(cls)
        sid = writer.register_schema(layout.title, "jsonschema", layout.schema)
        return writer.register_channel(topic, "json", sid)

    cmd_ch = replay_channel(REPLAY_COMMAND, CommandRecord)
    hop_ch = replay_channel(REPLAY_HOP, HopRecord)
    replayed = sorted([(t, 0, i, r) for i, (t, r) in enumerate(report.replayed_commands)]
                      + [(t, 1, i, r) for i, (t, r) in enumerate(report.replayed_hops)],
                      key=lambda x: (x[0], x[1], x[2]))
    k = seq = 0
    count = 0

    def flush_until(t: int | None) -> None:
        nonlocal k, seq, count
        while k < len(replayed) and (t is None or replayed[k][0] < t):
            time_ns, kind, _, rec = replayed[k]
            writer.add_message(0, cmd_ch if kind == 0 else hop_ch, time_ns, record_json(rec),
                               time_ns, seq)
            k += 1
            seq += 1
            count += 1

    for channel, schema, message in _originals(src):
        flush_until(message.log_time)
        cid = channels.get(channel.id)
        if cid is None:
            sid = 0
            if schema is not None:
                sid = schemas.get(schema.id)
                if sid is None:
                    sid = schemas[schema.id] = writer.register_schema(
                        schema.name, schema.encoding, schema.data)
            cid = channels[channel.id] = writer.register_channel(
                channel.topic, channel.message_encoding, sid, dict(channel.metadata))
        writer.add_message(0, cid, message.log_time, message.data, message.publish_time,
                           message.sequence)
        count += 1
    flush_until(None)
    for name, data in metadata.items():
        writer.add_metadata(name, data)
    writer.add_metadata("hopper-rt.replay", {
        "from": src, "config_override": report.config_override or "",
        "calibration": report.calibration or "", "ticks": str(report.ticks),
        "identical": str(report.identical).lower(), "hopper_rt_version": __version__})
    writer.finish()
    return count
