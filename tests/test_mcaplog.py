"""Run logs: topics and schemas, the ring buffer, the writer process, info, recovery.

Real behaviour throughout: the writer runs as its own process, files are read back with
the plain ``mcap`` reader, and the crash test SIGKILLs a logging process group.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import random
import signal
import subprocess
import sys
import textwrap
import time
from multiprocessing import shared_memory

import jsonschema
import pytest
from hypothesis import given
from hypothesis import strategies as st
from mcap.reader import make_reader
from viewer_rules import check_schema

from drivers.base import RawSample
from hopper_rt.errors import HopperError
from hopper_rt.mcaplog import (
    TOPICS,
    LogError,
    LogWriter,
    LoopStatsRecord,
    TruncatedLogError,
    layout_of,
    log_info,
    read_messages,
    recover,
    run_topics,
)
from hopper_rt.mcaplog import ring as ring_module
from hopper_rt.mcaplog.loopstats import LoopStats, percentile
from hopper_rt.mcaplog.ring import Ring, slot_size_for
from hopper_rt.mcaplog.topics import (
    STR_BYTES,
    decode_str,
    encode_str,
    event_log_message,
    unit_of,
)
from hopper_rt.records import (
    CommandRecord,
    EventRecord,
    HopRecord,
    ModelRecord,
    StateRecord,
    TimingRecord,
)

TICKS = 2000
T0_NS = 5_000_000_000
TICK_NS = 1_000_000
META = {
    "hopper-rt": {"version": "0.1.0-test", "driver": "sim", "seed": "7"},
    "config": {"toml": "[loop]\nrate_hz = 1000\n"},
}


def _values(rec) -> tuple:
    return tuple(getattr(rec, f.name) for f in dataclasses.fields(rec))


def _expected_json(rec) -> dict:
    """What a record must read back as through plain JSON (non-finite floats left out,
    str cut)."""
    out = {}
    for f in dataclasses.fields(rec):
        v = getattr(rec, f.name)
        if isinstance(v, float) and not math.isfinite(v):
            continue
        if isinstance(v, str):
            v = decode_str(encode_str(v))
        out[f.name] = v
    return out


def _check_against_schema(message: dict, schema: dict) -> None:
    """Required keys present, no others, JSON types as the schema says (by hand)."""
    props = schema["properties"]
    assert set(schema["required"]) <= set(message) <= set(props)
    for key, value in message.items():
        ok = {
            "integer": isinstance(value, int) and not isinstance(value, bool),
            "number": isinstance(value, int | float) and not isinstance(value, bool),
            "boolean": isinstance(value, bool),
            "string": isinstance(value, str),
            "object": isinstance(value, dict),
        }
        assert ok[props[key]["type"]], (key, value, props[key]["type"])


def _one_line(err: BaseException) -> str:
    text = str(err)
    assert "\n" not in text and text.strip() == text and text
    return text


# --- topics and schemas -------------------------------------------------------------


def test_every_topic_has_a_layout_and_a_valid_json_schema():
    from drivers.sim.backend import SimTruth  # the sim topic's record type (imports MuJoCo)

    assert SimTruth in {t.record_class for t in TOPICS}
    for topic in TOPICS:
        cls = topic.record_class
        layout = topic.layout
        fields = [f.name for f in dataclasses.fields(cls)]
        assert layout.fields == tuple(fields)
        assert layout.fmt.startswith("<")
        schema = topic.json_schema()
        check_schema(schema, topic.name)  # the viewers' rules (tests/viewer_rules.py)
        jsonschema.Draft7Validator.check_schema(schema)
        if topic.shape is not None:  # /events: foxglove.Log, tested below
            assert schema["title"] == topic.shape
            continue
        assert schema["type"] == "object" and schema["title"] == cls.__name__
        assert list(schema["properties"]) == fields
        assert schema["required"] == [n for n, k in zip(fields, layout.kinds, strict=True)
                                      if k != "float"]
        assert schema["additionalProperties"] is False
        for name, kind in zip(fields, layout.kinds, strict=True):
            prop = schema["properties"][name]
            assert prop["type"] == {"int": "integer", "bool": "boolean", "str": "string",
                                    "float": "number"}[kind]
            unit = unit_of(name)
            if unit:
                assert f"Unit: {unit}." in prop["description"]
        jsonschema.Draft7Validator.check_schema(schema)


def test_events_are_foxglove_log_messages():
    """Issue 13 (2): /events as foxglove.Log (timestamp, level, message, name), t_s kept;
    before, the Log panel could not show them."""
    from hopper_rt.mcaplog.topics import EVENTS, event_log_message

    schema = EVENTS.json_schema()
    assert schema["title"] == "foxglove.Log"
    message = event_log_message(3_250_000_001, 3.25, "fault", "serial link: lost")
    assert message == {"timestamp": {"sec": 3, "nsec": 250_000_001}, "level": 4,
                       "message": "serial link: lost", "name": "fault", "file": "",
                       "line": 0, "t_s": 3.25}
    jsonschema.validate(message, schema)
    assert event_log_message(0, math.nan, "phase", "x")["level"] == 1  # DEBUG
    assert "t_s" not in event_log_message(0, math.nan, "phase", "x")
    levels = {o["title"]: o["const"] for o in schema["properties"]["level"]["oneOf"]}
    assert levels == {"UNKNOWN": 0, "DEBUG": 1, "INFO": 2, "WARNING": 3, "ERROR": 4,
                      "FATAL": 5}


def test_units_come_from_the_field_names():
    state = {k: v["description"] for k, v in
             layout_schema(StateRecord)["properties"].items()}
    assert "Unit: m/s." in state["hip_speed_m_s"]
    assert "Unit: rad/s." in state["theta1_rate_rad_s"]
    assert "Unit: m/s²." in state["accel_m_s2"]
    assert "Unit" not in state["phase"]
    assert unit_of("board_time_us") == "µs"
    assert unit_of("ground_damping_n_s_m") == "N·s/m"
    assert unit_of("kp_v_per_s") == "V/s"
    assert unit_of("v_c") == "V"
    assert unit_of("seq") is None and unit_of("status") is None


def layout_schema(cls) -> dict:
    return json.loads(layout_of(cls).schema)


def test_layout_packs_ints_floats_bools_and_fixed_strings():
    assert layout_of(TimingRecord).fmt == "<ddq"
    assert layout_of(CommandRecord).fmt == "<dd?ddd?"
    assert layout_of(EventRecord).fmt == f"<d{STR_BYTES}s{STR_BYTES}s"

    @dataclasses.dataclass(frozen=True)
    class Bad:
        values: list

    with pytest.raises(LogError, match="int, float, bool or str"):
        layout_of(Bad)


@given(st.text())
def test_strings_are_cut_at_a_character_boundary(text):
    data = encode_str(text)
    assert len(data) <= STR_BYTES
    assert text.encode("utf-8", "replace").startswith(data)
    data.decode("utf-8")  # never a broken character at the end


# --- the ring buffer ------------------------------------------------------------------


def _ring_packer():
    import struct

    return struct.Struct("<HHQq" + layout_of(TimingRecord).fmt[1:])


def test_ring_drops_and_counts_when_full_and_never_blocks():
    ring = Ring.create(64, slot_size_for([layout_of(TimingRecord).size]))
    consumer = Ring.attach(ring.name)
    try:
        packer, size = _ring_packer(), layout_of(TimingRecord).size
        t0 = time.perf_counter()
        accepted = [ring.push(3, i, packer, size, (i * 1e-6, 2e-4, i)) for i in range(100)]
        burst_s = time.perf_counter() - t0  # nothing waits: the consumer never ran
        assert accepted == [True] * 64 + [False] * 36
        assert ring.dropped == 36 == consumer.dropped_total()
        assert consumer.dropped_by_topic(4) == [0, 0, 0, 36]
        got = []
        assert consumer.consume(lambda tid, stamp, t, slot: got.append((tid, stamp, t))) == 64
        assert got == [(3, i + 1, i) for i in range(64)]
        assert ring.push(3, 100, packer, size, (0.0, 0.0, 0))  # room again
        assert consumer.pending() == 1
        print(f"burst of 100 pushes into a full ring: {burst_s * 1e6:.0f} µs")
    finally:
        consumer.close()
        ring.close(unlink=True)


def test_ring_consumer_never_accepts_a_damaged_slot(monkeypatch):
    ring = Ring.create(8, slot_size_for([layout_of(TimingRecord).size]))
    consumer = Ring.attach(ring.name)
    try:
        packer, size = _ring_packer(), layout_of(TimingRecord).size
        for i in range(3):
            ring.push(0, i, packer, size, (0.0, 0.0, i))
        # Flip a payload byte of the second slot: it no longer matches its CRC.
        off = ring_module.HEADER_BYTES + ring.slot_size + ring_module.SLOT_HEADER_BYTES
        ring.buf[off] ^= 0xFF
        got = []
        assert consumer.consume(lambda *rec: got.append(rec[2])) == 1  # stops before it
        assert consumer.consume(lambda *rec: got.append(rec[2])) == 0  # still waits
        monkeypatch.setattr(ring_module, "_STUCK_S", 0.0)
        assert consumer.consume(lambda *rec: got.append(rec[2])) == 2  # skipped, counted
        assert got == [0, 2] and consumer.corrupt == 1
    finally:
        consumer.close()
        ring.close(unlink=True)


def test_log_writer_drops_when_the_writer_is_stopped(tmp_path):
    path = tmp_path / "drops.mcap"
    log = LogWriter(path, {}, ring_slots=64).start()
    os.kill(log.writer_pid, signal.SIGSTOP)  # the consumer is not running
    try:
        while _state(log.writer_pid) != "T":
            time.sleep(0.001)
        accepted = [log.log("/loop/tick", T0_NS + i, TimingRecord(0.0, 1e-4, 0))
                    for i in range(40)]
        accepted += [log.log("/command", T0_NS + i, (0.0, 0.0, False, 0.0, 0.0, 0.0, False))
                     for i in range(60)]
    finally:
        os.kill(log.writer_pid, signal.SIGCONT)
    stats = log.close()
    assert accepted.count(False) == 36 == stats.dropped == log.dropped
    assert stats.dropped_by_topic == {"/command": 36}
    assert stats.ticks == 40 and stats.messages["/command"] == 24
    assert log_info(path).metadata["hopper-rt.log"]["dropped"] == "36"


# --- loop statistics -----------------------------------------------------------------


def test_loop_stats_windows_percentiles_and_overrun_counts():
    assert percentile([1.0, 2.0, 3.0, 4.0], 0.5) == 2.0
    assert percentile(list(map(float, range(1, 101))), 0.99) == 99.0
    dropped = [0]
    stats = LoopStats(lambda: dropped[0])
    rows = []
    for i in range(2500):
        row = stats.add(i * TICK_NS, i * 1e-7, 1e-4, i // 700)
        dropped[0] = i // 1000  # the ring's total as the next tick is handed over
        if row:
            rows.append(row)
    rows.append(stats.flush())
    assert stats.flush() is None
    fields = [f.name for f in dataclasses.fields(LoopStatsRecord)]
    rows = [(t, dict(zip(fields, r, strict=True))) for t, r in rows]
    assert [t for t, _ in rows] == [999 * TICK_NS, 1999 * TICK_NS, 2499 * TICK_NS]
    assert [r["ticks"] for _, r in rows] == [1000, 1000, 500]
    first = rows[0][1]
    assert first["lateness_max_us"] == pytest.approx(999 * 0.1)
    assert first["lateness_p50_us"] == pytest.approx(499 * 0.1)
    assert first["window_s"] == pytest.approx(0.999)
    assert [r["overruns"] for _, r in rows] == [1, 1, 1] and rows[-1][1]["overruns_total"] == 3
    assert [r["dropped"] for _, r in rows] == [0, 1, 1]


# --- round trip through the writer process -------------------------------------------


def _make_records(rng: random.Random):
    """One tick's worth of records per topic, and the occasional hop and event."""
    from drivers.sim.backend import SimTruth

    def f():
        return rng.uniform(-1e3, 1e3) * 10 ** rng.randint(-9, 3)

    ticks = []
    for i in range(TICKS):
        t = T0_NS + i * TICK_NS
        recs = [
            ("/sensors/raw", RawSample(i * 1000, i & 0xFFFFFFFF, rng.randint(-2**31, 2**31),
                                       rng.randint(0, 4095), rng.randint(0, 65535),
                                       rng.randint(-32768, 32767), i % 3)),
            ("/state", StateRecord(i * 1e-3, i % 2, *(f() for _ in range(12)))),
            ("/command", CommandRecord(f(), f(), bool(i % 2), f(), f(), f(), i % 5 == 0)),
            ("/loop/tick", TimingRecord(rng.uniform(0, 5e-5), rng.uniform(1e-4, 3e-4),
                                        i // 500)),
            ("/sim/truth", SimTruth(*(f() for _ in range(20)), rng.choice(["hard", "soft"]),
                                    f())),
        ]
        if i % 100 == 0:
            hop = i // 100
            recs.append(("/hop", HopRecord(hop, i * 1e-3, 0.5, 0.5,
                                           math.nan if hop == 0 else f(), 0.5, f(), f(), f(),
                                           f(), f(), 12.0, 3.0, hop % 4 == 1, False,
                                           f(), f(), rng.choice(["paper", "model"]),
                                           hop % 3 == 0, hop % 5 == 0)))
            recs.append(("/controller/model", ModelRecord(hop, i * 1e-3, f(), f(),
                                                          hop % 7 == 0,
                                                          *(f() for _ in range(14)))))
        if i % 250 == 0:
            kind = "fault" if i % 500 == 0 else "info"
            text = f"event {i}: " + "Zürich ∆ 日本 " * (i // 250 * 4)  # up to ~300 bytes
            recs.append(("/events", EventRecord(i * 1e-3, kind, text)))
        ticks.append((t, recs))
    return ticks


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    """A log of every topic written through a real writer process."""
    path = tmp_path_factory.mktemp("logs") / "run.mcap"
    ticks = _make_records(random.Random(1))
    log = LogWriter(path, META, run_topics(sim=True), chunk_size=32 * 1024)
    log.start()
    for i, (t, recs) in enumerate(ticks):
        for topic, rec in recs:
            # Records as dataclasses, or as plain tuples on odd ticks (the fast path).
            assert log.log(topic, t, _values(rec) if i % 2 else rec)
    stats = log.close()
    return path, ticks, stats


def test_round_trip_counts_values_times_and_metadata(written):
    path, ticks, stats = written
    expected: dict[str, list] = {}
    for t, recs in ticks:
        for topic, rec in recs:
            want = _expected_json(rec)
            if topic == "/events":  # written as foxglove.Log
                want = event_log_message(t, rec.t_s, rec.kind, want["text"])
            expected.setdefault(topic, []).append((t, want))
    assert stats.dropped == 0 and stats.ended == "closed" and stats.ticks == TICKS
    want_counts = {k: len(v) for k, v in expected.items() if k != "/loop/tick"}
    want_counts["/loop"] = 2
    assert stats.messages == want_counts

    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == ""
        summary = reader.get_summary()
        assert summary is not None and len(summary.chunk_indexes) > 5
        channels = {c.topic: c for c in summary.channels.values()}
        assert set(channels) == set(want_counts)
        for topic, channel in channels.items():
            assert channel.message_encoding == "json"
            schema = summary.schemas[channel.schema_id]
            assert schema.encoding == "jsonschema"
            assert summary.statistics.channel_message_counts[channel.id] == want_counts[topic]
        got: dict[str, list] = {}
        for _, channel, message in reader.iter_messages():
            assert message.publish_time == message.log_time
            got.setdefault(channel.topic, []).append((message.log_time,
                                                      json.loads(message.data)))
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    for topic, items in expected.items():
        if topic != "/loop/tick":
            assert got[topic] == items, topic  # floats exactly, NaN left out, text cut
    hop0 = got["/hop"][0][1]
    assert "error_s" not in hop0
    assert max(len(m["message"].encode()) for _, m in got["/events"]) <= STR_BYTES
    loop = [m for _, m in got["/loop"]]
    assert [m["ticks"] for m in loop] == [1000, 1000]
    lateness = [rec.lateness_s for _, recs in ticks[:1000] for topic, rec in recs
                if topic == "/loop/tick"]
    assert loop[0]["lateness_max_us"] == max(lateness) * 1e6
    assert [m["overruns_total"] for m in loop] == [1, 3]
    assert metadata["hopper-rt"] == META["hopper-rt"]
    assert metadata["config"] == META["config"]
    assert metadata["hopper-rt.log"]["ended"] == "closed"


@pytest.mark.slow
def test_every_message_validates_against_its_channel_schema(written):
    path, _, _ = written
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, _, message in reader.iter_messages():
            schema_doc = json.loads(schema.data)
            data = json.loads(message.data)
            _check_against_schema(data, schema_doc)
            jsonschema.validate(data, schema_doc)


def test_read_messages_gives_dicts_with_nan_back(written):
    path, _, _ = written
    messages = read_messages(path, topics=["/hop", "/events"])
    assert messages.complete
    got = list(messages)
    assert {topic for topic, _, _ in got} == {"/hop", "/events"}
    hops = [m for topic, _, m in got if topic == "/hop"]
    assert math.isnan(hops[0]["error_s"]) and len(hops) == TICKS // 100
    times = [t for _, t, _ in got]
    assert times == sorted(times) and messages.problem is None


def test_log_info_of_a_complete_log(written):
    path, _, stats = written
    info = log_info(path)
    assert info.complete and info.problem is None
    assert info.topics == stats.messages
    assert info.start_ns == T0_NS and info.end_ns == T0_NS + (TICKS - 1) * TICK_NS
    assert info.duration_s == pytest.approx((TICKS - 1) * 1e-3)
    assert info.hops == TICKS // 100
    assert [t for t, _ in info.faults] == [T0_NS + i * TICK_NS for i in range(0, TICKS, 500)]
    assert info.faults[0][1] == "event 0: "
    assert (info.version, info.driver, info.seed) == ("0.1.0-test", "sim", "7")
    assert info.ended == "closed"


def test_forkserver_writer_keeps_running_between_bursts(tmp_path):
    path = tmp_path / "fs.mcap"
    log = LogWriter(path, META, start_method="forkserver").start()
    for burst in range(3):
        for i in range(100):
            log.log("/loop/tick", T0_NS + (burst * 100 + i) * TICK_NS, TimingRecord(0, 0, 0))
            log.log("/state", T0_NS + (burst * 100 + i) * TICK_NS, (0.0, 0) + (0.5,) * 12)
        time.sleep(0.1)  # the writer polls, flushes and must not think its parent died
    stats = log.close()
    assert stats.ended == "closed" and stats.messages["/state"] == 300 and stats.ticks == 300
    assert log_info(path).topics["/state"] == 300


def test_print_hops_prints_a_table_row_per_hop(tmp_path, capfd):
    log = LogWriter(tmp_path / "hops.mcap", {}, print_hops=True).start()
    for hop in range(4):
        log.log("/hop", T0_NS + hop, HopRecord(hop, 0.0, 0.52 + hop / 100, 0.5, -0.02 - hop / 100,
                                               0.5, 2.25 + hop, 2.0, 0.1, 0.1, 0.05, 12.0,
                                               3.0, hop == 1, False))
    log.close()
    lines = capfd.readouterr().out.splitlines()
    assert lines[0].split() == ["hop", "demand", "s", "period", "s", "error", "ms", "V_c", "V",
                                "saturated"]
    assert lines[1].strip().startswith("(a row per hop")
    # Row k: hop k's V_c and saturation (its own /hop), its period and error (the next).
    assert lines[2].split() == ["0", "0.5000", "0.5300", "-30.00", "2.250", "no"]
    assert lines[3].split() == ["1", "0.5000", "0.5400", "-40.00", "3.250", "yes"]
    assert len(lines) == 5  # hop 3 has not ended


# --- cut files, recovery, bad input -------------------------------------------------


def _cut_in_a_chunk(path, tmp_path):
    """A copy of ``path`` cut in the middle of a chunk about half-way through."""
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
        f.seek(0)
        data = f.read()
    chunk = sorted(chunks, key=lambda c: c.chunk_start_offset)[len(chunks) // 2]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:chunk.chunk_start_offset + chunk.chunk_length // 2])
    return cut, chunk


def _file_order(path):
    with open(path, "rb") as f:
        return [(c.topic, m.log_time, m.data)
                for _, c, m in make_reader(f).iter_messages(log_time_order=False)]


def test_truncated_log_info_read_and_recover(written, tmp_path):
    path, _, stats = written
    cut, chunk = _cut_in_a_chunk(path, tmp_path)
    with open(cut, "rb") as f, pytest.raises(Exception):  # noqa: B017 - plain reader
        list(make_reader(f).iter_messages())

    info = log_info(cut)
    assert not info.complete and info.ended is None
    assert f"byte {chunk.chunk_start_offset}" in _one_line_text(info.problem)
    assert 0 < info.messages < stats.total
    assert info.end_ns < chunk.message_start_time + 1
    assert info.version == "0.1.0-test"

    messages = read_messages(cut)
    assert not messages.complete
    kept = list(messages)
    assert len(kept) == info.messages and messages.problem == info.problem
    with pytest.raises(TruncatedLogError) as err:
        list(read_messages(cut, strict=True))
    assert "recover" in _one_line(err.value)

    out = tmp_path / "recovered.mcap"
    report = recover(cut, out)
    assert not report.input_complete and report.problem == info.problem
    assert report.messages == info.topics and report.end_ns == info.end_ns
    assert report.span_s == pytest.approx(info.duration_s)
    assert set(report.metadata) == {"hopper-rt", "config"}
    with open(out, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert metadata["hopper-rt"] == META["hopper-rt"]
    assert metadata["hopper-rt.recovered"]["input_complete"] == "false"
    original = _file_order(path)
    recovered = _file_order(out)
    # Every complete chunk's messages up to the end all the chunk groups reached (the
    # truth group may have a chunk more on disk), in file order, nothing else.
    assert recovered == [m for m in original if m[1] <= report.end_ns]
    assert len(recovered) < len(original)
    assert log_info(out).complete


def _one_line_text(text: str | None) -> str:
    assert text and "\n" not in text
    return text


def test_recover_of_a_complete_log_keeps_everything(written, tmp_path):
    path, _, stats = written
    report = recover(path, tmp_path / "copy.mcap")
    assert report.input_complete and report.problem is None
    assert report.messages == stats.messages
    assert _file_order(tmp_path / "copy.mcap") == _file_order(path)
    with pytest.raises(LogError, match="other than its input"):
        recover(path, path)


@pytest.mark.parametrize("content, what", [
    (b"hello, this is a text file\n", "not an MCAP file"),
    (b"", "empty file"),
    (b"\x89MCA", "cut short before the MCAP header"),
])
def test_bad_input_gives_one_clear_line(tmp_path, content, what):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(content)
    for call in (log_info, read_messages, lambda p: recover(p, tmp_path / "out.mcap")):
        with pytest.raises(LogError) as err:
            call(bad)
        text = _one_line(err.value)
        assert what in text and str(bad) in text
        assert isinstance(err.value, HopperError)
    assert not (tmp_path / "out.mcap").exists()
    assert not (tmp_path / "out.mcap.part").exists()


def test_missing_file_and_directory(tmp_path):
    with pytest.raises(LogError, match="cannot read"):
        log_info(tmp_path / "nope.mcap")
    with pytest.raises(LogError, match="directory"):
        log_info(tmp_path)


def test_writer_errors_are_one_line(tmp_path):
    with pytest.raises(LogError, match="str"):
        LogWriter(tmp_path / "x.mcap", {"hopper-rt": {"seed": 7}})
    with pytest.raises(LogError) as err:
        LogWriter(tmp_path / "missing" / "x.mcap", {}).start()
    assert "cannot write the log" in _one_line(err.value)
    log = LogWriter(tmp_path / "x.mcap", {})
    with pytest.raises(LogError, match="before start"):
        log.log("/state", 0, (0.0,) * 14)
    log.start()
    try:
        with pytest.raises(LogError, match="unknown log topic '/nope'; known: /sensors/raw"):
            log.log("/nope", 0, ())
        with pytest.raises(LogError, match="/loop/tick"):
            log.log("/loop", 0, ())
        with pytest.raises(LogError, match="expected a StateRecord or a tuple"):
            log.log("/state", 0, TimingRecord(0.0, 0.0, 0))
        with pytest.raises(LogError, match="does not fit StateRecord"):
            log.log("/state", 0, (1.0, 2.0))
        with pytest.raises(LogError, match="does not fit EventRecord"):
            log.log("/events", 0, (1.0, "fault", 3))
    finally:
        stats = log.close()
    assert stats.total == 0 and log.close() is stats


# --- killed runs ----------------------------------------------------------------------

CHILD = textwrap.dedent('''
    import os, sys, time
    from drivers.base import RawSample
    from hopper_rt.mcaplog import LogWriter
    from hopper_rt.records import CommandRecord, StateRecord, TimingRecord

    def main(path, side, mode):
        log = LogWriter(path, {"hopper-rt": {"version": "t", "driver": "mock", "seed": "0"}})
        log.start()
        fd = os.open(side, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
        os.write(fd, f"{log.shm_name} {log.writer_pid}".ljust(63).encode() + b"\\n")
        state = StateRecord(0.0, 0, *([0.25] * 12))
        command = CommandRecord(1.0, -1.0, True, 2.0, 0.1, 0.2, False)
        first = None
        deadline = time.monotonic()
        for i in range(10**6):
            t = time.monotonic_ns()
            first = t if first is None else first
            log.log("/sensors/raw", t, RawSample(i, i, 1, 2, 3, 4))
            log.log("/state", t, state)
            log.log("/command", t, command)
            log.log("/loop/tick", t, TimingRecord(1e-5, 1e-4, 0))
            # the last time logged, flushed every tick (pwrite: no user-space buffer)
            os.pwrite(fd, b"%020d %020d\\n" % (first, t), 64)
            if mode == "die" and i == 499:
                os.kill(os.getpid(), 9)  # the parent dies; the writer must finish
            deadline += 1e-3
            time.sleep(max(0.0, deadline - time.monotonic()))

    if __name__ == "__main__":
        main(*sys.argv[1:])
''')


def _run_child(tmp_path, mode):
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    path, side = tmp_path / f"{mode}.mcap", tmp_path / f"{mode}.side"
    proc = subprocess.Popen([sys.executable, str(script), str(path), str(side), mode],
                            start_new_session=True, stderr=subprocess.PIPE)
    return proc, path, side


def _side(side):
    text = side.read_bytes().decode()
    shm_name, pid = text[:64].split()
    first, last = (int(x) for x in text[64:].split()) if len(text) > 64 else (0, 0)
    return shm_name, int(pid), first, last


def _alive(pid):
    """Whether process ``pid`` runs (a zombie nobody reaped yet counts as dead)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
    except FileNotFoundError:
        return False


def _state(pid):
    with open(f"/proc/{pid}/stat") as f:
        return f.read().rsplit(")", 1)[1].split()[0]


def _unlink(shm_name):
    try:
        shm = shared_memory.SharedMemory(name=shm_name)
    except FileNotFoundError:
        return False
    shm.close()
    shm.unlink()
    return True


def _kill_both(tmp_path, ready) -> tuple:
    """Run the child until ``ready(first, last, path)`` (log times it reached, ns), then
    SIGKILL it and its writer process together; ``(path, first, last)``."""
    proc, path, side = _run_child(tmp_path, "kill")
    shm_name = None
    try:
        deadline = time.monotonic() + 60  # a guard: the child never got going
        while time.monotonic() < deadline:
            if side.exists() and side.stat().st_size > 64:
                shm_name, _, first, last = _side(side)
                if ready(first, last, path):
                    break
            assert proc.poll() is None, proc.stderr.read().decode()
            time.sleep(0.02)
        else:
            pytest.fail("the child never got ready")
        os.killpg(proc.pid, signal.SIGKILL)  # the loop and its writer process together
        proc.wait(timeout=10)
        _, writer_pid, first, last = _side(side)
        deadline = time.monotonic() + 5
        while _alive(writer_pid) and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        if shm_name:
            _unlink(shm_name)  # nobody was left to remove the ring
    return path, first, last


def _recovered(path, tmp_path):
    """``(report, log times kept)`` of ``log recover`` on a killed run's file."""
    info = log_info(path)
    assert not info.complete and info.version == "t"
    report = recover(path, tmp_path / "recovered.mcap")
    with open(tmp_path / "recovered.mcap", "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None
        kept = [m.log_time for _, _, m in reader.iter_messages()]
    assert kept and max(kept) == report.end_ns
    raw, state = report.messages["/sensors/raw"], report.messages["/state"]
    assert raw - state in (0, 1)  # a chunk may end inside a tick
    return report, kept


def _flushed(path) -> bool:
    """Whether the file being written holds a complete chunk of ticks yet."""
    with contextlib.suppress(HopperError):
        return log_info(path).topics.get("/sensors/raw", 0) > 0
    return False


def test_sigkill_of_both_processes_leaves_a_log_that_recovers(tmp_path):
    """Killed once the file holds ticks (not after a wall-clock spell): what the writer
    flushed is recovered, to the end of its last complete chunk."""
    path, _, _ = _kill_both(tmp_path, lambda first, last, path: _flushed(path))
    report, _ = _recovered(path, tmp_path)
    assert report.messages["/sensors/raw"] > 0


@pytest.mark.realtime
def test_sigkill_of_both_processes_loses_under_half_a_second(tmp_path):
    """How much a SIGKILL of both loses is the writer's flush interval on the wall clock:
    a real-time property, on a machine that keeps up."""
    path, first, last = _kill_both(tmp_path, lambda first, last, _: last - first >= 2e9)
    report, _ = _recovered(path, tmp_path)
    lost_ms = (last - report.end_ns) / 1e6
    print(f"SIGKILL after {(last - first) / 1e9:.2f} s: lost the last {lost_ms:.0f} ms")
    assert lost_ms < 500
    assert report.messages["/sensors/raw"] > 1000


def test_writer_finishes_the_file_when_the_loop_process_dies(tmp_path):
    proc, path, side = _run_child(tmp_path, "die")
    try:
        proc.wait(timeout=30)
        assert proc.returncode == -signal.SIGKILL, proc.stderr.read().decode()
        shm_name, writer_pid, _, _ = _side(side)
        deadline = time.monotonic() + 20
        while _alive(writer_pid) and time.monotonic() < deadline:
            time.sleep(0.02)
        assert not _alive(writer_pid)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    info = log_info(path)
    assert info.complete and info.ended == "parent-died"
    assert info.topics["/sensors/raw"] == info.topics["/state"] == 500
    assert not _unlink(shm_name)  # the writer removed the ring itself


def test_a_ring_left_by_a_killed_run_is_removed_at_the_next_start(tmp_path):
    """A group SIGKILL leaves the run's 16 MiB ring in /dev/shm; the next ring made sweeps
    away the rings of processes that no longer exist, and only those."""
    import subprocess

    from hopper_rt.mcaplog.ring import RING_PREFIX, remove_stale_rings

    gone = subprocess.Popen(["true"])
    gone.wait()
    stale = tmp_path / f"{RING_PREFIX}{gone.pid}-0"
    live = tmp_path / f"{RING_PREFIX}{os.getpid()}-7"
    other = tmp_path / "not-ours"
    for f in (stale, live, other):
        f.write_bytes(b"x")
    assert remove_stale_rings(str(tmp_path)) == [stale.name]
    assert not stale.exists() and live.exists() and other.exists()
    ring = Ring.create(4, 64)
    try:
        assert ring.name.startswith(f"{RING_PREFIX}{os.getpid()}-")
    finally:
        ring.close(unlink=True)


def test_outputs_never_follow_a_planted_symlink(tmp_path, written):
    """Before, `log recover -o OUT` (and `replay -o`, the emulator's report) opened
    OUT + ".part" for writing, following a symlink planted there."""
    from hopper_rt.atomic import atomic_output

    path, _, _ = written
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    out = tmp_path / "out.mcap"
    os.symlink(victim, str(out) + ".part")
    recover(path, out)
    assert victim.read_text() == "keep me" and log_info(out).complete
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".out.mcap.")]
    with pytest.raises(RuntimeError), atomic_output(tmp_path / "x.bin") as fh:
        fh.write(b"half")
        raise RuntimeError("failed half way")
    assert not (tmp_path / "x.bin").exists()  # nothing left behind, whole or part
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".x.bin")] == []
