"""The log's fast paths (issue 16): chunk groups in the writer, the reader that walks a
chunk's records without mcap-py objects and decodes a channel's messages as one batch,
and what each must keep: the same messages as mcap-py's own reader, bit for bit; the
errors of a damaged chunk; topics of a cut file that end together."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import orjson
import pytest
from mcap.reader import make_reader

from hopper_rt.config import load_config
from hopper_rt.mcaplog import LogError, log_info, read_messages, recover
from hopper_rt.mcaplog.fastread import chunk_payloads, decode_json_batch
from hopper_rt.mcaplog.topics import CHUNK_GROUPS, chunk_group
from hopper_rt.run import RunOptions, execute

CFG = load_config()


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("fast") / "run.mcap"
    execute(CFG, RunOptions(driver="sim", fast=True, duration_s=3.0, seed=2,
                            log_path=path, print_hops=False))
    return path


def _plain(path: Path) -> dict[str, list[tuple[int, dict]]]:
    """Every message through mcap-py's reader, decoded one by one."""
    out: dict[str, list] = {}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=False):
            out.setdefault(channel.topic, []).append((message.log_time,
                                                      orjson.loads(message.data)))
    return out


def test_each_chunk_holds_one_group_of_topics(sim_log):
    with open(sim_log, "rb") as f:
        summary = make_reader(f).get_summary()
    topic = {c.id: c.topic for c in summary.channels.values()}
    groups = [{chunk_group(topic[cid]) for cid in index.message_index_offsets}
              for index in summary.chunk_indexes]
    assert all(len(g) == 1 for g in groups)
    # All three groups have chunks of their own: control, /state, /sim/truth.
    assert {next(iter(g)) for g in groups} == set(range(len(CHUNK_GROUPS)))


def test_the_fast_reader_gives_what_mcap_py_reads(sim_log):
    plain = _plain(sim_log)
    fast: dict[str, list] = {}
    for topic, t_ns, message in read_messages(sim_log):
        fast.setdefault(topic, []).append((t_ns, message))
    assert fast.keys() == plain.keys()
    for name, messages in plain.items():
        assert [t for t, _ in fast[name]] == [t for t, _ in messages], name
        for (_, mine), (_, theirs) in zip(fast[name], messages, strict=True):
            for key, value in theirs.items():
                assert mine[key] == value or (isinstance(value, float)
                                              and math.isnan(value)), (name, key)
    # The topics interleaved again in file order, as mcap-py's reader gives them.
    with open(sim_log, "rb") as f:
        files = [(c.topic, m.log_time)
                 for _, c, m in make_reader(f).iter_messages(log_time_order=False)]
    assert [(topic, t) for topic, t, _ in read_messages(sim_log)] == files


def test_replay_opens_only_the_control_chunks(sim_log, monkeypatch):
    from hopper_rt.mcaplog import chunks
    from replay import replay

    opened = []
    real = chunks.chunk_data

    def counting(chunk, **kw):
        opened.append(kw.get("where"))
        return real(chunk, **kw)

    monkeypatch.setattr(chunks, "chunk_data", counting)
    with open(sim_log, "rb") as f:
        summary = make_reader(f).get_summary()
    assert replay(sim_log).identical
    topic = {c.id: c.topic for c in summary.channels.values()}
    control = [i for i in summary.chunk_indexes
               if {chunk_group(topic[c]) for c in i.message_index_offsets} == {0}]
    assert len(opened) == len(control) < len(summary.chunk_indexes) / 2


def test_a_record_running_past_the_chunk_is_one_line():
    record = bytes([0x05]) + (1000).to_bytes(8, "little") + b"\0" * 30
    with pytest.raises(LogError, match=r"the chunk at byte 9 holds a damaged record .*past"):
        chunk_payloads(record, None, "the chunk at byte 9")
    short = bytes([0x05]) + (4).to_bytes(8, "little") + b"\0" * 4
    with pytest.raises(LogError, match="a message of 4 bytes"):
        chunk_payloads(short, None, "the chunk at byte 9")


def test_a_batch_with_a_bad_message_names_it():
    assert decode_json_batch([b'{"a":1}', b'{"a":2}'], "c") == [{"a": 1}, {"a": 2}]
    # "1,2" would parse as two items of the joined array: caught, decoded one by one.
    with pytest.raises(LogError, match="c: message 0 of its channel is not JSON"):
        decode_json_batch([b"1,2", b"3"], "c")
    with pytest.raises(LogError, match="c: message 1 of its channel is not JSON"):
        decode_json_batch([b'{"a":1}', b'{"a":'], "c")


def test_the_topics_of_a_cut_file_end_together(sim_log, tmp_path):
    """Before the chunk groups every chunk held every topic; now the truth group fills
    its chunks faster, so a cut file may hold truth past the last control chunk: info,
    read and recover trim every topic to the end all groups reached."""
    with open(sim_log, "rb") as f:
        summary = make_reader(f).get_summary()
    data = sim_log.read_bytes()
    indexes = sorted(summary.chunk_indexes, key=lambda i: i.chunk_start_offset)
    topic = {c.id: c.topic for c in summary.channels.values()}
    # Cut inside the last control chunk that has a truth chunk written before it.
    cut_at = next(i for i in reversed(indexes)
                  if {chunk_group(topic[c]) for c in i.message_index_offsets} == {0})
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:cut_at.chunk_start_offset + cut_at.chunk_length // 2])
    info = log_info(cut)
    assert not info.complete
    ends = {}
    for name, t_ns, _ in read_messages(cut, ["/sensors/raw", "/state", "/sim/truth"]):
        ends[name] = max(ends.get(name, 0), t_ns)
    # Each per-tick topic ends within one tick of the others, none past the file's end.
    assert max(ends.values()) - min(ends.values()) <= 1_000_000 + 1
    assert max(ends.values()) <= info.end_ns
    report = recover(cut, tmp_path / "fixed.mcap")
    assert report.end_ns == info.end_ns


def _cut_old_layout(tmp_path) -> Path:
    """A log in the layout before the chunk groups (every topic in every chunk), cut."""
    from mcap.writer import Writer

    path = tmp_path / "old.mcap"
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=2000)
        w.start()
        sid = w.register_schema("s", "jsonschema", b"{}")
        ids = [w.register_channel(t, "json", sid) for t in ("/sensors/raw", "/sim/truth")]
        for tick in range(500):
            for i, cid in enumerate(ids):  # truth stamped a tick later, as the sim's is
                t = (tick + i) * 1_000_000
                w.add_message(cid, log_time=t, data=b'{"x":1}', publish_time=t)
        w.finish()
    data = path.read_bytes()
    cut = tmp_path / "old-cut.mcap"
    cut.write_bytes(data[:len(data) // 2])
    return cut


def test_a_log_in_the_old_layout_is_not_trimmed(tmp_path):
    from hopper_rt.mcaplog.scan import Scan

    scan = Scan(_cut_old_layout(tmp_path))
    n = sum(1 for _ in scan.records())
    assert n > 0 and scan.trimmed == 0 and not scan.complete


def test_a_complete_grouped_log_is_not_trimmed(sim_log):
    from hopper_rt.mcaplog.scan import Scan

    scan = Scan(sim_log)
    messages = sum(1 for r in scan.records() if type(r).__name__ == "Message")
    assert scan.complete and scan.trimmed == 0
    assert messages == log_info(sim_log).messages


def test_plot_reads_only_the_state_chunks_of_its_window(sim_log, monkeypatch):
    from hopper_rt.mcaplog import chunks
    from hopper_rt.plots import load_run

    read = []  # byte offsets of the chunks read (time ranges can repeat across groups)
    real = chunks._read_chunk

    def counting(f, offset, where):
        read.append(offset)
        return real(f, offset, where)

    monkeypatch.setattr(chunks, "_read_chunk", counting)
    with open(sim_log, "rb") as f:
        summary = make_reader(f).get_summary()
    topic = {c.id: c.topic for c in summary.channels.values()}
    state = [i for i in summary.chunk_indexes
             if {topic[c] for c in i.message_index_offsets} == {"/state"}]
    data = load_run(sim_log, (1.0, 1.5))
    t0 = summary.statistics.message_start_time
    lo, hi = t0 + 1_000_000_000, t0 + 1_500_000_000
    overlapping = {i.chunk_start_offset for i in state
                   if i.message_end_time >= lo and i.message_start_time <= hi}
    state_read = {o for o in read if o in {i.chunk_start_offset for i in state}}
    assert state_read == overlapping and len(overlapping) < len(state)
    times = [t for topic_, t, _ in data["ticks"] if topic_ == "/state"]
    assert times and min(times) >= 1.0 and max(times) <= 1.5
    assert len(times) == 501  # every tick of the window, both ends included


@pytest.mark.parametrize("compression", ["zstd", "lz4", ""])
def test_the_grouped_writer_writes_what_mcap_py_reads_through_its_indexes(tmp_path,
                                                                           compression):
    from hopper_rt.mcaplog.mcapfile import GroupedWriter

    path = tmp_path / "g.mcap"
    with open(path, "wb") as f:
        w = GroupedWriter(f, groups=2, chunk_size=3000, compression=compression)
        w.start(library="test")
        sid = w.register_schema("s", "jsonschema", b'{"type":"object"}')
        a = w.register_channel("/a", "json", sid)
        b = w.register_channel("/b", "json", sid, {"k": "v"})
        w.add_metadata("m", {"x": "1"})
        for t in range(400):
            w.add_message(0, a, t * 1000, orjson.dumps({"t": t}), t * 1000, t)
            w.add_message(1, b, t * 1000 + 1, orjson.dumps({"t": t, "pad": "x" * 40}),
                          t * 1000 + 1, t)
            if t % 150 == 149:
                w.flush()
        w.finish()
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        got = [(c.topic, m.log_time, m.sequence, orjson.loads(m.data)["t"])
               for _, c, m in reader.iter_messages(log_time_order=True)]
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    s = summary.statistics
    assert s.message_count == 800 and s.channel_message_counts == {a: 400, b: 400}
    assert (s.message_start_time, s.message_end_time) == (0, 399_001)
    assert s.chunk_count == len(summary.chunk_indexes) > 4
    # Each chunk holds one group's channel; the messages come back in log-time order.
    assert all(len(i.message_index_offsets) == 1 for i in summary.chunk_indexes)
    expected = sorted([("/a", t * 1000, t, t) for t in range(400)]
                      + [("/b", t * 1000 + 1, t, t) for t in range(400)],
                      key=lambda m: m[1])
    assert got == expected
    assert meta == {"m": {"x": "1"}}
    assert summary.channels[b].metadata == {"k": "v"}


def test_the_message_index_path_finds_what_the_walk_finds(sim_log):
    from hopper_rt.mcaplog.chunks import indexed_chunk_data, message_index_bytes
    from hopper_rt.mcaplog.fastread import indexed_payloads
    from hopper_rt.mcaplog.scan import open_log, read_summary

    with open_log(sim_log) as f:
        _, summary = read_summary(f)
        wanted = {c.id for c in summary.channels.values()
                  if c.topic in ("/sensors/raw", "/command", "/events")}
        chunks = 0
        for data, where, index in indexed_chunk_data(f, summary, wanted):
            indexes, at = message_index_bytes(f, index)
            assert indexed_payloads(data, indexes, at, index.message_index_offsets,
                                    wanted) == chunk_payloads(data, wanted, where)
            # An index that points elsewhere (another writer's, or damaged): not used.
            shifted = {c: o + 1 for c, o in index.message_index_offsets.items()}
            assert indexed_payloads(data, indexes, at, shifted, wanted) is None
            chunks += 1
    assert chunks > 10


def test_two_channels_of_one_topic_read_in_file_order(tmp_path):
    """Another writer's file may put one topic on two channels: merged, in file order."""
    from mcap.writer import Writer

    path = tmp_path / "dup.mcap"
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=100_000)
        w.start()
        sid = w.register_schema("s", "jsonschema", b'{"type":"object"}')
        a, b = (w.register_channel("/t", "json", sid) for _ in range(2))
        for i in range(200):
            w.add_message(a if i % 3 else b, i, orjson.dumps({"x": i}), i)
        w.finish()
    assert [(t, m["x"]) for _, t, m in read_messages(path)] == [(i, i) for i in range(200)]


@pytest.mark.damaged_logs
def test_the_fast_summary_is_mcap_pys(sim_log, tmp_path):
    """The summary read in one go (chunk indexes by struct) equals mcap-py's, record for
    record; a file whose summary is not what it expects gets None (mcap-py's then)."""
    from hopper_rt.mcaplog.summary import fast_summary

    with open(sim_log, "rb") as f:
        fast = fast_summary(f, sim_log.stat().st_size)
        f.seek(0)
        plain = make_reader(f).get_summary()
    assert fast is not None and len(fast.chunk_indexes) > 10
    for name in ("chunk_indexes", "channels", "schemas", "statistics", "metadata_indexes",
                 "attachment_indexes"):
        assert getattr(fast, name) == getattr(plain, name), name
    data = bytearray(sim_log.read_bytes())
    opcode_at = len(data) - 8 - 29  # the footer record's opcode
    data[opcode_at] = 0x01  # a header's opcode where the footer's should be
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with open(bad, "rb") as f:
        assert fast_summary(f, len(data)) is None


def test_a_tick_split_across_two_chunks_of_a_group_is_not_half_recovered(tmp_path):
    """A group's chunk can close between two topics of one tick (full, or a timed
    flush). Cut in the chunk holding the rest of that tick, the tick is dropped from
    every topic: recovered, a tick has all its topics or none."""
    from hopper_rt.mcaplog.mcapfile import GroupedWriter

    path = tmp_path / "split.mcap"
    with open(path, "wb") as f:
        w = GroupedWriter(f, groups=2, chunk_size=1 << 20, compression="")
        w.start()
        sid = w.register_schema("s", "jsonschema", b"{}")
        raw, command, truth = (w.register_channel(t, "json", sid)
                               for t in ("/sensors/raw", "/command", "/sim/truth"))
        for tick in range(10):
            t = tick * 1_000_000
            w.add_message(1, truth, t, b'{"x":1}', t, tick)
            w.add_message(0, raw, t, b'{"x":1}', t, tick)
            if tick == 6:
                w.flush()  # tick 6's /command goes in the next chunk
            w.add_message(0, command, t, b'{"x":1}', t, tick)
        w.finish()
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    last_control = max((i for i in summary.chunk_indexes if command in i.message_index_offsets
                        and truth not in i.message_index_offsets),
                       key=lambda i: i.chunk_start_offset)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[:last_control.chunk_start_offset + 20])
    kept = {}
    for topic, t_ns, _ in read_messages(cut):
        kept.setdefault(topic, []).append(t_ns // 1_000_000)
    assert kept == {name: list(range(6)) for name in ("/sensors/raw", "/command",
                                                       "/sim/truth")}
    assert log_info(cut).end_ns == 5_000_000
    report = recover(cut, tmp_path / "fixed.mcap")
    assert report.end_ns == 5_000_000 and report.messages == {
        "/sensors/raw": 6, "/command": 6, "/sim/truth": 6}


def _chunk_spans(path, channel) -> list[tuple[int, int, int]]:
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    return sorted((i.chunk_start_offset, i.message_start_time, i.message_end_time)
                  for i in summary.chunk_indexes if channel in i.message_index_offsets)


def test_a_full_chunk_closes_at_the_end_of_its_tick(tmp_path):
    """A tick's topics of one group share a chunk: a full chunk waits for a later log
    time; a stream that never leaves one time is still cut at twice the chunk size."""
    from hopper_rt.mcaplog.mcapfile import GroupedWriter

    path = tmp_path / "ticks.mcap"
    payload = b'{"x":"' + b"y" * 90 + b'"}'
    with open(path, "wb") as f:
        w = GroupedWriter(f, groups=1, chunk_size=3000, compression="")
        w.start()
        sid = w.register_schema("s", "jsonschema", b"{}")
        raw, command = (w.register_channel(t, "json", sid) for t in ("/sensors/raw",
                                                                    "/command"))
        for tick in range(400):
            w.add_message(0, raw, tick, payload, tick, tick)
            w.add_message(0, command, tick, payload, tick, tick)
        for i in range(200):  # one time, forever
            w.add_message(0, raw, 400, payload, 400, i)
        w.finish()
    spans = _chunk_spans(path, raw)
    assert len(spans) > 10
    ticked = [s for s in spans if s[2] < 400]
    assert all(a[2] < b[1] for a, b in itertools.pairwise(ticked))
    assert [s[1:] for s in spans if s[1] == 400] and all(
        length <= 2 * 3000 + 200 for length in _uncompressed_sizes(path))


def _uncompressed_sizes(path) -> list[int]:
    with open(path, "rb") as f:
        return [i.uncompressed_size for i in make_reader(f).get_summary().chunk_indexes]
