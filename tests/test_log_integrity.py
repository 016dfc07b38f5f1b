"""Logs that can be trusted (issue 13, (4)): created exclusively, the closing metadata
after the last chunk, damaged chunks found, reported and skipped, and the sim's truth
stamped with its own time."""

from __future__ import annotations

import pytest

from hopper_rt.config import load_config
from hopper_rt.mcaplog import LogError, LogWriter, log_info, run_topics
from hopper_rt.mcaplog.scan import Scan
from hopper_rt.mcaplog.topics import END_METADATA
from hopper_rt.records import EventRecord
from hopper_rt.run import RunOptions, execute

CFG = load_config()


def _short_log(path, n: int = 3000) -> None:
    writer = LogWriter(path, {}, run_topics(), chunk_size=4096, wait_when_full=True)
    writer.start()
    for i in range(n):
        writer.log("/events", i * 1_000_000, EventRecord(i * 1e-3, "info", f"event {i}"))
    writer.close()


def test_a_second_run_on_the_same_log_path_is_refused_before_anything_moves(tmp_path):
    """Before, both runs exited 0 and the file was corrupt (the first run's data lost)."""
    path = tmp_path / "same.mcap"
    first = execute(CFG, RunOptions(driver="sim", fast=True, hops=2, demand="0.47",
                                    log_path=path, print_hops=False))
    assert first.exit_code == 0
    before = path.read_bytes()
    with pytest.raises(LogError, match=r"same\.mcap: exists; a run never overwrites a log"):
        execute(CFG, RunOptions(driver="sim", fast=True, hops=2, demand="0.47",
                                log_path=path, print_hops=False))
    assert path.read_bytes() == before  # the first run's log is untouched
    assert log_info(path).complete


def test_a_cut_right_after_the_closing_metadata_keeps_every_message_it_counts(tmp_path):
    """The closing ``hopper-rt.log`` metadata comes after the last chunk: a file cut just
    after it holds as many messages as it says. Before, the last chunk came after it."""
    path = tmp_path / "full.mcap"
    _short_log(path)
    scan = Scan(path)
    offsets = []
    with open(path, "rb") as f:
        data = f.read()
    for record in scan.records():
        if getattr(record, "name", None) == END_METADATA:
            offsets.append(scan.good_bytes)
    (end,) = offsets
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:end])
    info = log_info(cut)
    assert not info.complete
    counted = int(info.metadata[END_METADATA]["messages"])
    assert sum(info.topics.values()) == counted == 3000


def _flip_inside_a_chunk(src, dst, which: int = 3, topic: str | None = None):
    """Copy ``src`` with one byte flipped near the end of its ``which``-th chunk's data
    (the record's framing intact), counting only chunks that hold ``topic`` if given;
    returns that chunk's index entry and the chunk count."""
    from hopper_rt.mcaplog.scan import open_log, read_summary

    with open_log(src) as f:
        _, summary = read_summary(f)
    indexes = sorted(summary.chunk_indexes, key=lambda i: i.chunk_start_offset)
    if topic is not None:
        (channel,) = [c.id for c in summary.channels.values() if c.topic == topic]
        indexes = [i for i in indexes if channel in i.message_index_offsets]
    hit = indexes[which - 1]
    data = bytearray(src.read_bytes())
    data[hit.chunk_start_offset + hit.chunk_length - 10] ^= 0x40
    dst.write_bytes(bytes(data))
    return hit, len(indexes)


@pytest.fixture
def damaged(tmp_path):
    """A complete 3000-event log with one byte flipped inside chunk 3 (of about 20)."""
    good = tmp_path / "good.mcap"
    _short_log(good)
    bad = tmp_path / "bad.mcap"
    hit, n = _flip_inside_a_chunk(good, bad)
    assert n >= 6
    return good, bad, hit, n


@pytest.mark.damaged_logs
def test_log_info_finds_a_damaged_chunk_by_number_and_time(damaged):
    """Before, `log info` said "complete" (it read the index only)."""
    _, bad, hit, _ = damaged
    info = log_info(bad)
    (chunk,) = info.damaged
    assert chunk.number == 3 and chunk.offset == hit.chunk_start_offset
    assert (chunk.start_ns, chunk.end_ns) == (hit.message_start_time, hit.message_end_time)
    assert "chunk 3 (log time" in info.problem and "\n" not in info.problem


@pytest.mark.damaged_logs
def test_recover_skips_the_damaged_chunk_and_keeps_every_intact_one_after_it(damaged,
                                                                             tmp_path):
    """Before, recover stopped at the damaged chunk and dropped everything after it."""
    from hopper_rt.mcaplog import read_messages, recover

    good, bad, hit, _ = damaged
    report = recover(bad, tmp_path / "fixed.mcap")
    assert [d.number for d in report.skipped] == [3]
    assert "skipped 1 damaged chunk(s): chunk 3" in report.problem
    kept = [t for _, t, _ in read_messages(tmp_path / "fixed.mcap", ["/events"])]
    everything = [t for _, t, _ in read_messages(good, ["/events"])]
    lost = [t for t in everything if hit.message_start_time <= t <= hit.message_end_time]
    assert kept == [t for t in everything if t not in lost] and 0 < len(lost) < 1000
    assert kept[-1] == everything[-1]  # the chunks after the damage are all there


@pytest.mark.damaged_logs
def test_recover_of_a_complete_log_whose_first_chunk_length_is_broken_keeps_the_rest(
        tmp_path):
    """Issue 25, case 14: recover scanned in file order, stopped at chunk 1 (its length
    field broken) and wrote 0 messages with exit 0, while replay, which seeks through the
    index, read the rest in full."""
    from click.testing import CliRunner

    from hopper_rt.cli import cli
    from hopper_rt.mcaplog import read_messages
    from hopper_rt.mcaplog.scan import open_log, read_summary

    good = tmp_path / "good.mcap"
    _short_log(good)
    with open_log(good) as f:
        _, summary = read_summary(f)
    first = min(summary.chunk_indexes, key=lambda i: i.chunk_start_offset)
    data = bytearray(good.read_bytes())
    data[first.chunk_start_offset + 1:first.chunk_start_offset + 9] = (1 << 60).to_bytes(
        8, "little")
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    fixed = tmp_path / "fixed.mcap"
    result = CliRunner().invoke(cli, ["log", "recover", str(bad), "-o", str(fixed)])
    assert result.exit_code == 0, result.output
    assert "skipped 1 damaged chunk(s): chunk 1" in result.output
    kept = [t for _, t, _ in read_messages(fixed, ["/events"])]
    everything = [t for _, t, _ in read_messages(good, ["/events"])]
    assert kept == [t for t in everything if t > first.message_end_time]
    assert 2000 < len(kept) < 3000
    # The copy keeps the original's header (before: a plain "hopper-rt recover" one).
    from mcap.reader import make_reader

    with open(good, "rb") as f1, open(fixed, "rb") as f2:
        original, copy = make_reader(f1).get_header(), make_reader(f2).get_header()
    assert (copy.profile, copy.library) == (original.profile, original.library)
    assert original.library.startswith("hopper-rt")


def test_recover_of_a_file_it_can_take_nothing_from_exits_non_zero(tmp_path):
    """Issue 25, case 14: "wrote ...: 0 messages" and exit 0."""
    from click.testing import CliRunner

    from hopper_rt.cli import cli

    good = tmp_path / "good.mcap"
    _short_log(good)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(good.read_bytes()[:200])  # the header and the start of chunk 1
    fixed = tmp_path / "fixed.mcap"
    result = CliRunner().invoke(cli, ["log", "recover", str(cut), "-o", str(fixed)])
    assert result.exit_code == 2, result.output
    (line,) = result.output.strip().splitlines()
    assert line.startswith(f"Error: {cut}: no message could be recovered (")
    assert line.endswith(f"{fixed} not written") and not fixed.exists()


@pytest.mark.damaged_logs
def test_plot_and_replay_of_a_damaged_log_give_one_line(tmp_path):
    """Before, `plot` printed a traceback."""
    from click.testing import CliRunner

    from hopper_rt.cli import cli

    good = tmp_path / "run.mcap"
    execute(CFG, RunOptions(driver="sim", fast=True, hops=3, demand="0.47", log_path=good,
                            print_hops=False))
    bad = tmp_path / "bad-run.mcap"
    # A chunk that both read: the writer closes chunks by the wall clock too, so which
    # topics the file's third chunk holds depends on this machine's speed (replay reads
    # the control topics' chunks only, and passed a damaged /state chunk by).
    _flip_inside_a_chunk(good, bad, topic="/command")
    for args in (["plot", str(bad), "-o", str(tmp_path / "p.png")], ["replay", str(bad)]):
        result = CliRunner().invoke(cli, args)
        assert result.exit_code != 0 and "Traceback" not in result.output, result.output
        errors = [line for line in result.output.splitlines() if line.startswith("Error:")]
        assert len(errors) == 1 and "chunk" in errors[0], result.output
