"""``hopper-rt replay``: determinism on fresh sim logs (plain, random demands, a belt event),
an override changing V_c in the known direction, a log cut short, bad inputs (one line,
exit 2), a process pool over two logs and ``-o`` writing the replayed topics."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from click.testing import CliRunner
from logcraft import copy_log, on_topic
from mcap.reader import make_reader
from scripted import with_law

from hopper_rt.cli.replay import replay as replay_cmd
from hopper_rt.config import load_config
from hopper_rt.demand import parse_event
from hopper_rt.run import RunOptions, execute
from replay import open_run_log, replay

KP_OVERRIDE = "[controller.hop]\nkp_v_per_s = 300.0\nkp_max_v_per_s = 400.0\nadapt_kp = false\n"


def _record(path: Path, cfg=None, *, ended=True, **kw) -> Path:
    """A lockstep sim run's log; ``ended``: the run must have run to its end (a run cut
    short replays identically up to its cut, which would hide a wrong count)."""
    summary = execute(cfg or load_config(), RunOptions(
        driver="sim", fast=True, hops=kw.pop("hops", 20), log_path=path, print_hops=False,
        **kw))
    assert summary.exit_code == 0 or not ended, summary.fault
    return path


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("replay")
    return {
        "plain": _record(d / "plain.mcap", demand="0.472"),
        "random": _record(d / "random.mcap", demand="random:0.38:0.57", seed=3,
                          events=(parse_event("8:belt=0.3"),)),
        # 0.52 s: off the period the sim was fitted at, so the P term has errors to act on
        "paper": _record(d / "paper.mcap", with_law(load_config(), "paper"), demand="0.52"),
    }


def _cli(*args):
    return CliRunner().invoke(replay_cmd, [str(a) for a in args])


@pytest.mark.parametrize("name", ["plain", "random", "paper"])
def test_replay_is_identical_tick_for_tick(logs, name):
    r = replay(logs[name])
    log = open_run_log(logs[name])
    assert r.identical and r.fault is None and r.complete
    assert r.ticks == log.topics["/command"] > 5000
    assert r.differing_ticks == 0 and not r.moved_events
    assert all(not h.changed for h in r.hops) and len(r.hops) == log.topics["/hop"]


def test_belt_event_is_applied_as_in_the_run(logs):
    log = open_run_log(logs["random"])
    assert [(e.hop, e.key, e.value) for e in log.events] == [(8, "belt", 0.3)]
    assert log.demand.spec == "random:0.38:0.57"
    # without the event the replay must differ: the event is what keeps it identical
    import replay.engine as engine
    opened = engine.open_run_log

    def without_events(*a, **k):
        rl = opened(*a, **k)
        rl.events = ()
        return rl

    engine.open_run_log = without_events
    try:
        r = replay(logs["random"])
    finally:
        engine.open_run_log = opened
    assert not r.identical and r.first_diff.t_s > 1.0


def test_kp_override_moves_v_c_in_the_sign_of_the_period_error(logs, tmp_path):
    override = tmp_path / "kp.toml"
    override.write_text(KP_OVERRIDE)
    r = replay(logs["paper"], override)
    assert r.changed and r.valve_ticks > 0
    checked = 0
    for h in r.hops:
        rec, rep = h.recorded, h.replayed
        err = rec["next_demand_s"] - rec["period_s"]  # what the P term acts on
        if not math.isfinite(err) or abs(err) < 1e-4 or rec["saturated"]:
            continue
        assert rep["period_s"] == rec["period_s"]  # open loop: same touchdowns, periods
        assert rep["p_v"] == pytest.approx(300.0 * err)
        assert math.copysign(1, rep["p_v"] - rec["p_v"]) == math.copysign(1, err)
        if -1.5 < rep["v_c"] < 10.0:
            # V_c rises on hops whose demand exceeds the last period, falls otherwise, apart
            # from the integral (which a clamped early hop leaves different in the replay)
            moved = (rep["v_c"] - rep["i_v"]) - (rec["v_c"] - rec["i_v"])
            assert math.copysign(1, moved) == math.copysign(1, err)
            checked += 1
    assert checked >= 5
    assert not r.moved_events  # touchdowns come from the recorded sensors
    res = _cli(logs["random"], "--config", override)
    assert res.exit_code == 0, res.output
    assert "would have commanded on the recorded sensor data" in res.output


def test_cut_log_replays_what_is_there_with_a_warning(logs, tmp_path):
    data = logs["plain"].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2 + 777])
    r = replay(cut)
    assert not r.complete and r.identical and 0 < r.ticks < replay(logs["plain"]).ticks
    assert any("cut short" in w for w in r.warnings)
    res = _cli(cut)
    # Issue 14: "identical" with exit 2 was a contradiction; identical over what the file
    # holds is exit 0, and the line says the file was cut short.
    assert res.exit_code == 0
    assert "identical" in res.output and "cut short" in res.output


def test_a_faulted_log_replays_identically_with_its_fault_reproduced(tmp_path):
    """Before: the replayed controller's fault at the recording's fault tick was reported
    as "faulted" (exit 1)."""
    short = tmp_path / "short.toml"
    short.write_text("[safety]\nflight_timeout_s = 0.05\n")
    log = _record(tmp_path / "fault.mcap", cfg=load_config(short), hops=3, ended=False)
    r = replay(log)
    assert r.identical and r.recorded_end[2] and "no touchdown" in r.recorded_end[1]
    res = _cli(log)
    assert res.exit_code == 0 and "the run's fault at tick" in res.output, res.output


def test_a_run_stopped_from_outside_replays_identically_up_to_its_end(tmp_path):
    """A stop the controller cannot reproduce (a signal here; a link or log fault alike):
    before, the safe command of its last tick read as DIFFERS (exit 1)."""
    import signal

    from hopper_rt.control.controller import HopperController

    real = HopperController.step
    seen = []

    def step(self, raw):
        seen.append(raw)
        if len(seen) == 700:
            signal.raise_signal(signal.SIGTERM)
        return real(self, raw)

    log = tmp_path / "stopped.mcap"
    HopperController.step = step
    try:
        summary = execute(load_config(), RunOptions(driver="sim", fast=True, hops=20,
                                                    demand="0.47", log_path=log,
                                                    print_hops=False))
    finally:
        HopperController.step = real
    assert summary.exit_code == 143
    r = replay(log)
    assert r.identical and not r.recorded_end[2]
    assert r.recorded_end[1] == "stopped by SIGTERM"
    assert _cli(log).exit_code == 0


def test_a_log_with_no_tick_is_one_line_not_identical(tmp_path):
    """A run whose backend never started (a bad --port) leaves a log saying why; before,
    replay called it "identical, 0 ticks"."""
    from hopper_rt.errors import HopperError

    log = tmp_path / "empty.mcap"
    with pytest.raises(HopperError):
        execute(load_config(), RunOptions(driver="serial", hops=1, log_path=log,
                                          print_hops=False,
                                          driver_options={"port": str(tmp_path / "none")}))
    res = _cli(log)
    assert res.exit_code == 2
    (line,) = [x for x in res.output.splitlines() if x.startswith("Error:")]
    assert "no tick to replay (the serial backend did not start:" in line


def _other_mcap(path: Path) -> Path:
    from mcap.writer import Writer

    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        ch = w.register_channel("/x", "json", w.register_schema("x", "jsonschema", b"{}"))
        w.add_message(ch, 1, b"{}", 1)
        w.finish()
    return path


def _without_command(src: Path, path: Path) -> Path:
    from mcap.writer import Writer

    reader = make_reader(open(src, "rb"))  # noqa: SIM115
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        for m in reader.iter_metadata():
            w.add_metadata(m.name, m.metadata)
        w.finish()
    return path


def test_bad_inputs_are_one_line_exit_2(logs, tmp_path):
    text = tmp_path / "text.mcap"
    text.write_text("hello\n")
    cases = {
        text: "not an MCAP file",
        _other_mcap(tmp_path / "other.mcap"): "not a hopper-rt log (no hopper-rt metadata)",
        _without_command(logs["plain"], tmp_path / "empty.mcap"):
            "missing topics /sensors/raw, /command",
        tmp_path / "missing.mcap": "No such file",
    }
    for path, words in cases.items():
        res = _cli(path)
        assert res.exit_code == 2, (path, res.output)
        lines = res.output.strip().splitlines()
        assert len(lines) == 1 and words in lines[0] and "Traceback" not in res.output
    res = _cli(logs["plain"], "--config", tmp_path / "nope.toml")
    assert res.exit_code == 2 and res.output.count("\n") == 1


def test_jobs_two_logs_and_output_file(logs, tmp_path):
    res = _cli("--jobs", "2", logs["plain"], logs["random"])
    assert res.exit_code == 0, res.output
    rows = res.output.strip().splitlines()
    assert len(rows) == 2 and all("identical" in row for row in rows)
    out = tmp_path / "out.mcap"
    res = _cli(logs["plain"], "-o", out, "--json")
    assert res.exit_code == 0, res.output
    with open(out, "rb") as f:
        stats = make_reader(f).get_summary()
        counts = {c.topic: stats.statistics.channel_message_counts.get(cid, 0)
                  for cid, c in stats.channels.items()}
    assert counts["/replay/command"] == counts["/command"] > 0
    assert counts["/replay/hop"] == counts["/hop"]


def test_sim_what_if_reruns_the_same_demands_and_compares(logs, tmp_path):
    """--sim re-runs the log's run on the sim: with no override it reproduces the recorded
    run exactly (same seed, demands, lockstep), and an override changes the outcome."""
    import json

    log = logs["paper"]
    same = _cli(str(log), "--sim", "--json")
    assert same.exit_code == 0, same.output
    report = json.loads(same.output)
    assert report["sim"] == report["recorded"]  # deterministic: the same run again
    override = tmp_path / "kp.toml"
    override.write_text("[controller.hop]\nkp_v_per_s = 120.0\nadapt_kp = false\n")
    changed = json.loads(_cli(str(log), "--sim", "--json", "--config", str(override)).output)
    assert changed["sim"]["hops"] == report["recorded"]["hops"]
    assert changed["sim"]["rms_error_s"] != report["recorded"]["rms_error_s"]


def test_the_sample_log_replays_identically():
    """logs/sample.mcap (README) must stay replayable: regenerate it with the command in
    the README when the config or the controller changes."""
    sample = Path(__file__).resolve().parents[1] / "logs" / "sample.mcap"
    r = replay(sample)
    assert r.identical and r.ticks == 6000


def test_a_log_carries_its_demand_schedule_and_replay_opens_no_path(tmp_path):
    """Before: replay re-read the demand CSV at the path the log named (any file; a FIFO
    hung it). Now the log holds the schedule: the CSV can be gone."""
    from hopper_rt.demand import DemandError
    from replay.log import build_demand

    csv = tmp_path / "demand.csv"
    csv.write_text("period_s\n0.45\n0.5\n0.47\n")
    log = _record(tmp_path / "csv.mcap", demand=str(csv), hops=10)
    csv.unlink()
    r = replay(log)
    assert r.identical and r.ticks > 3000
    assert open_run_log(log).demand.values == (0.45, 0.5, 0.47)
    cfg = load_config()
    with pytest.raises(DemandError, match="replay does not open paths a log names"):
        build_demand(cfg, {"demand": str(tmp_path / "fifo.csv"), "seed": "1"})
    with pytest.raises(DemandError, match=r"periods must be 0\.05-5 s"):
        build_demand(cfg, {"demand": "x", "demand_schedule":
                           '{"values": [1e9], "hold": 1, "start_hops": 0}'})


def test_a_tick_parted_between_chunks_is_paired_and_a_lone_message_counted():
    """The samples and commands of a batch pair by log time; what a chunk boundary parts
    waits for the next batch; a message whose pair never comes is counted, not paired
    with a neighbour."""
    from replay.log import _Pairing

    pairs = _Pairing()

    def batch(raw_t, command_t):
        got = pairs.add((raw_t, [f"r{t}" for t in raw_t]),
                        (command_t, [f"c{t}" for t in command_t]))
        return [(t, r, c) for t, r, c in got]

    assert batch([1, 2, 3], [1, 2]) == [(1, "r1", "c1"), (2, "r2", "c2")]
    assert batch([4, 5], [3, 4, 5]) == [(3, "r3", "c3"), (4, "r4", "c4"), (5, "r5", "c5")]
    assert batch([6, 8, 9], [6, 7, 8]) == [(6, "r6", "c6"), (8, "r8", "c8")]  # c7 alone
    assert batch([], [10]) == []  # r9 never met c9: dropped; c10 waits
    assert pairs.finish() == 3  # c7, r9, and c10 still waiting at the end


def test_a_hop_logged_before_retraction_existed_replays_as_unchanged():
    """Logs from before `HopRecord.retract_m` have no such field: their recorder never
    retracted, so a replayed 0.0 is the same decision and anything else is a change."""
    from replay.engine import HOP_TERMS, HopDiff

    replayed = {k: 0.0 for k in HOP_TERMS} | {"saturated": False}
    old = {k: v for k, v in replayed.items() if k != "retract_m"}
    assert not HopDiff(3, old, replayed).changed
    assert HopDiff(3, old, replayed | {"retract_m": 0.01}).changed


def _with_run_metadata(src: Path, path: Path, **changes: str) -> Path:
    """A copy of the log ``src`` whose run metadata has ``changes``."""
    from replay.log import RUN_METADATA

    return copy_log(src, path, metadata=lambda name, data: data | (
        changes if name == RUN_METADATA else {}))


@pytest.mark.parametrize("key, value", [("hops", "1e11"), ("hops", "100000000000"),
                                        ("duration_s", "1e300"), ("seed", "-5"),
                                        ("seed", "abc"), ("treadmill_speed_m_s", "nan")])
def test_run_metadata_out_of_what_run_accepts_is_one_line(logs, tmp_path, key, value):
    """Issue 25: `replay --sim` on metadata hops = 1e11 tried to allocate 248 GiB, seed
    `abc` or -5 raised a traceback, duration_s = 1e300 ran until a writer stall."""
    from hopper_rt.mcaplog import LogError
    from replay.whatif import whatif_on_sim

    bad = _with_run_metadata(logs["plain"], tmp_path / "bad.mcap", **{key: value})
    for open_it in (open_run_log, whatif_on_sim):
        with pytest.raises(LogError, match=f"run metadata {key} = '{value}': must be a"):
            open_it(bad)


def test_replay_on_the_sim_runs_the_logged_schedule_and_opens_no_path_it_names(tmp_path):
    """Issue 25: `replay --sim` opened the CSV the log's metadata named (any file: its
    periods were used; a missing one was named in the error)."""
    from replay.whatif import whatif_on_sim

    csv = tmp_path / "demand.csv"
    csv.write_text("period_s\n0.45\n0.5\n0.47\n")
    log = _record(tmp_path / "csv.mcap", demand=str(csv), hops=12)
    csv.write_text("period_s\n0.38\n")  # what replay must not read ...
    report = whatif_on_sim(log)
    assert report.fault is None and report.rerun.hops > 0
    csv.unlink()  # ... nor need
    assert whatif_on_sim(log).rerun.rms_error_s == report.rerun.rms_error_s


def _hop_json(change):
    """A ``copy_log`` payload that rewrites each ``/hop`` message through ``change``."""
    import json

    return on_topic("/hop", lambda data: json.dumps(change(json.loads(data))).encode())


BAD_HOPS = [
    (_hop_json(lambda m: m | {"period_s": "abc"}),
     "/hop message 0: period_s = 'abc': must be a number (or null)"),
    (_hop_json(lambda m: m | {"saturated": 1}),
     "/hop message 0: saturated = 1: must be true or false"),
    (_hop_json(lambda m: m | {"hop": 2.5}), "/hop message 0: hop = 2.5: must be an integer"),
    (_hop_json(lambda m: {k: v for k, v in m.items() if k != "hop"}),
     "/hop message 0: has no field 'hop' (a HopRecord needs it)"),
    (_hop_json(lambda m: None), "message 0 of its channel is null, not a JSON object"),
    (_hop_json(lambda m: [1, 2]), "message 0 of its channel is an array, not a JSON object"),
    (on_topic("/hop", lambda data: b"\x00garbage"), "message 0 of its channel is not JSON"),
]


@pytest.mark.parametrize("payload, message", BAD_HOPS)
def test_a_hop_message_that_is_not_a_hop_record_is_one_line(logs, tmp_path, payload, message):
    """Issue 25, case 10: `replay --sim` and `plot` gave tracebacks (TypeError,
    AttributeError, KeyError) for `/hop` messages with a field missing, of the wrong type,
    or no object at all; plain `replay` gave "cannot replay: TypeError: ..."."""
    from hopper_rt.cli import cli

    bad = copy_log(logs["plain"], tmp_path / "bad.mcap", payload=payload)
    for args in (["replay", bad], ["replay", "--sim", bad], ["plot", bad, "-o",
                                                             tmp_path / "p.png"]):
        result = CliRunner().invoke(cli, [str(a) for a in args])
        assert result.exit_code == 2, (args, result.output)
        (line,) = result.stderr.strip().splitlines()
        assert line.startswith(f"Error: {bad}: ") and message in line, (args, line)
    assert not (tmp_path / "p.png").exists()


def test_a_hop_with_a_field_this_version_does_not_know_still_replays(logs, tmp_path):
    """A log of a newer hopper-rt (a field added to /hop) reads: the field is left out."""
    from replay.whatif import whatif_on_sim

    newer = copy_log(logs["plain"], tmp_path / "newer.mcap",
                     payload=_hop_json(lambda m: m | {"bogus_m": 1.0}))
    assert replay(newer).identical
    assert whatif_on_sim(newer).recorded.hops == whatif_on_sim(logs["plain"]).recorded.hops


def test_a_bad_config_in_a_log_is_named_by_the_log_not_a_temporary_file(logs, tmp_path):
    """Issue 25, case 18: the error named a deleted temporary file
    (/tmp/hopper-rt-replay-XXXX.toml)."""
    from hopper_rt.errors import ConfigError

    def bad_rate(name, data):
        if name == "config":
            data = data | {"toml": data["toml"].replace("rate_hz = 1000.0", "rate_hz = -5.0")}
        return data

    bad = copy_log(logs["plain"], tmp_path / "bad.mcap", metadata=bad_rate)
    with pytest.raises(ConfigError) as err:
        open_run_log(bad)
    assert str(err.value) == (f"{bad}: its config metadata: loop.rate_hz = -5.0: must be a "
                              "number >= 100 and <= 20000 (Hz)")
    assert "hopper-rt-replay-" not in str(err.value)
