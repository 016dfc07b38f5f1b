"""Logs that can be trusted (issue 13, (4)): created exclusively, the closing metadata
after the last chunk, damaged chunks found, reported and skipped, and the sim's truth
stamped with its own time."""

from __future__ import annotations

import pytest

from hopper_rt.config import load_config
from hopper_rt.mcaplog import LogError, LogWriter, log_info, run_topics
from hopper_rt.mcaplog.scan import Scan
from hopper_rt.mcaplog.sink import END_METADATA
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
