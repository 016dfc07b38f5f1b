"""Every log the project writes follows the viewers' schema rules and every message
validates (issue 13, (1); the rules: tests/viewer_rules.py): the shipped sample log, a
recovered log and a replay output (a run's own log: tests/test_run.py)."""

from __future__ import annotations

from pathlib import Path

from viewer_rules import check_log

from hopper_rt.config import load_config
from hopper_rt.mcaplog import recover
from hopper_rt.run import RunOptions, execute
from replay import replay
from replay.output import write_replay_log

SAMPLE = Path(__file__).resolve().parents[1] / "logs" / "sample.mcap"


def test_the_sample_log_follows_the_rules():
    counts = check_log(SAMPLE)
    assert counts["/state"] == 6000 and counts["/hop"] >= 12


def test_a_recovered_log_follows_the_rules(tmp_path):
    log = tmp_path / "run.mcap"
    execute(load_config(), RunOptions(driver="sim", fast=True, hops=3, demand="0.47",
                                      log_path=log, print_hops=False))
    data = log.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])  # killed: no summary, a chunk cut short
    out = tmp_path / "recovered.mcap"
    report = recover(cut, out)
    assert report.total > 0 and not report.input_complete
    counts = check_log(out)
    assert sum(counts.values()) == report.total


def test_a_replay_output_follows_the_rules(tmp_path):
    out = tmp_path / "replayed.mcap"
    report = replay(SAMPLE, keep_records=True)
    write_replay_log(report, out)
    counts = check_log(out)
    assert counts["/replay/command"] == counts["/command"] == 6000


def test_the_shipped_foxglove_layout_is_current_and_plots_real_fields():
    """docs/foxglove-layout.json is what hopper_rt.mcaplog.layout builds, and every path
    it plots is a field of its topic's schema."""
    import json

    from hopper_rt.mcaplog.layout import PLOTTED, foxglove_layout
    from hopper_rt.mcaplog.topics import TOPICS

    shipped = json.loads((SAMPLE.parents[1] / "docs" / "foxglove-layout.json").read_text())
    assert shipped == foxglove_layout()
    text = json.dumps(shipped)
    schemas = {t.name: t.json_schema() for t in TOPICS}
    for topic, name in PLOTTED:
        assert name in schemas[topic]["properties"], (topic, name)
        assert f'"{topic}.{name}"' in text
    assert '"/events"' in text  # the log panel


def test_the_sample_log_scores_hops_when_replayed_on_the_sim():
    """Issue 14: the README's `replay logs/sample.mcap --sim` scored 0 hops (all n/a)."""
    from replay.whatif import whatif_on_sim

    report = whatif_on_sim(str(SAMPLE), None, None, None).as_dict()
    assert report["recorded"]["hops"] >= 5 and report["sim"]["hops"] >= 5
    assert report["sim"]["rms_error_s"] < 0.01
