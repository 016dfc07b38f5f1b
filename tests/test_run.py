"""``hopper-rt run`` end to end: the CLI (as a subprocess and through CliRunner) and
:func:`hopper_rt.run.execute` on the sim, the log read back with the plain ``mcap`` reader,
closed-loop tracking, scenarios, faults, a SIGKILLed real-time run and its recovery, and
``plot``, ``log info`` and ``log recover`` on good and bad files.

Measured (sim, lockstep, seed 1 unless said otherwise):

- ``--demand 0.472 --hops 40``: RMS period error over hops 5.. 2.2 ms (max 6 ms, no
  saturated hop; seed 2: 2.2 ms); the same with the hop controller's gains at zero (the
  Eq. 20 feed-forward alone): 46 ms RMS.
- the default random demands (0.38-0.57 s) over 30 hops: RMS of the unsaturated hops
  17.6 ms (all hops 23.2 ms, max 64 ms, 5 of 25 saturated); seeds 2-4: 10.5-21.2 ms.
- SIGKILL of a real-time run about 4 s in (5 runs): the recovered log ends at most 17-159
  ms before the log time the run had reached (the writer flushes every 0.2 s); the
  looser bound from the wall clock since the first tick gives 0.27-0.38 s, because
  start-up and container stalls (overruns, up to 83 ms late) make the loop fall behind
  the wall clock.
"""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from mcap.reader import make_reader
from scripted import SCRIPTED_CONFIG
from viewer_rules import check_log

from drivers.mock import MockBackend
from hopper_rt import __version__
from hopper_rt.cli import cli
from hopper_rt.config import load_config
from hopper_rt.metrics import tracking
from hopper_rt.records import HopRecord
from hopper_rt.run import RunOptions, execute

CFG = SCRIPTED_CONFIG  # scripted, noise-free samples: no frozen-sensor checks
CFG_SIM = load_config()
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
TOPICS = {"/sensors/raw", "/state", "/command", "/hop", "/loop", "/events", "/sim/truth",
          "/controller/model"}
SUMMARY_KEYS = {
    "driver", "clock", "log", "ticks", "hops", "sim_time_s", "rms_period_error_s",
    "max_period_error_s", "rms_period_error_unsaturated_s", "max_period_error_unsaturated_s",
    "scored_hops", "saturated_hops", "demand_steps", "steps_within_one_hop", "overruns",
    "fault", "exit_code", "dropped_records", "warnings", "timing_us", "law",
    "rms_period_error_unconstrained_s", "prepared_hops", "steps_within_two_hops",
    "steps_infeasible_in_one_hop", "steps_feasible_within_one_hop", "steps_prepared",
    "steps_prepared_met", "step_tolerance_s", "scored_from_hop", "steps_reachable",
    "steps_reachable_within_one_hop", "clipped_hops", "model_refusals",
    "longest_refusal_hops",
    # On the sim: the touchdowns against its true contacts (issue 38).
    "touchdown_lag_median_s", "touchdown_lag_min_s", "touchdown_lag_max_s",
    "touchdowns_on_time", "touchdowns_on_time_within_s", "touchdowns_true",
    "touchdowns_missed", "touchdowns_made_up", "rms_period_error_true_contacts_s",
    "true_contact_scored_hops",
}


def hopper_rt_exe() -> str:
    exe = Path(sys.executable).with_name("hopper-rt")
    return str(exe) if exe.exists() else (shutil.which("hopper-rt") or "hopper-rt")


def run_cli(*args, cwd, timeout=120) -> subprocess.CompletedProcess:
    return subprocess.run([hopper_rt_exe(), *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, check=False)


def hop_records(path) -> list[HopRecord]:
    from hopper_rt.mcaplog import read_messages

    return [HopRecord(**m) for _, _, m in read_messages(path, ["/hop"])]


def one_error_line(text: str) -> str:
    lines = [line for line in text.splitlines() if line.strip()]
    assert len(lines) == 1, text
    return lines[0]


# --- one 30-hop lockstep run through the real console script -----------------------------


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("run")
    log = tmp / "run.mcap"
    proc = run_cli("run", "--driver", "sim", "--fast", "--hops", "30", "--seed", "1",
                   "--log", str(log), cwd=tmp)
    return proc, log


def test_run_exits_0_with_a_hop_table_and_a_summary_line(cli_run):
    proc, log = cli_run
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    lines = proc.stdout.splitlines()
    assert lines[0].startswith("hopper-rt run: driver sim, lockstep, demand random:0.38:0.57, "
                               "model law (prior: the config), lookup: Eq. 20 (no "
                               "calibration in ")
    assert lines[1].split() == ["hop", "demand", "s", "period", "s", "error", "ms", "V_c", "V",
                                "saturated"]
    assert lines[2].strip().startswith("(a row per hop, touchdown to touchdown")
    rows = [line.split() for line in lines[3:-2]]
    # Issue 14: each row is one hop (as the log and plot number it): the demand it was
    # given and the period it hopped (from the next /hop record), the V_c of its own.
    assert [int(r[0]) for r in rows] == list(range(30))  # 30 whole hops
    hops = hop_records(log)
    for row, began, ended in zip(rows, hops, hops[1:], strict=False):
        assert int(row[0]) == began.hop
        assert float(row[1]) == pytest.approx(ended.demand_s, abs=5e-5)
        assert float(row[2]) == pytest.approx(ended.period_s, abs=5e-5)
        assert float(row[4]) == pytest.approx(began.v_c, abs=5e-4)
        assert row[5] == ("yes" if began.saturated else "no")
    summary, judged = lines[-2:]
    # Issue 38: on the sim, the touchdowns judged against the plant's true contacts.
    assert re.fullmatch(r"touchdowns against the sim's true contacts: lag median [-+]\d+\.\d ms "
                        r"\([-+]\d+\.\d to [-+]\d+\.\d\), \d+% within 1\.5 ms, 0 missed, 0 made "
                        r"up; RMS period error on true contacts \d+\.\d ms over \d+ scored hops",
                        judged), judged
    pattern = (r"30 hops in [\d.]+ s \(lockstep, model law\): over all \d+ scored hops \(from "
               r"hop 5\) RMS period error [\d.]+ ms \(max [\d.]+ ms; secondary, over the hops "
               r"not saturated: [\d.]+ ms\), \d+ saturated, \d+/\d+ demand steps met within "
               r"one hop \(\|error\| <= 10 ms; \d+/\d+ of the steps the yardstick judges "
               r"reachable\)( \(\d+ judged out of one hop's reach by the law, \d+/\d+ of them "
               r"met by the preview\))?, 0 overruns; log: (.+)")
    match = re.fullmatch(pattern, summary)
    assert match and match.group(2) == str(log)
    t = tracking(hops)
    assert f"RMS period error {t.rms_error_s * 1e3:.1f} ms" in summary


def test_the_log_has_every_topic_with_a_json_schema(cli_run):
    _, log = cli_run
    with open(log, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None  # complete and indexed
        channels = summary.channels
        assert {c.topic for c in channels.values()} == TOPICS
        schemas = {}
        for cid, channel in channels.items():
            assert channel.message_encoding == "json"
            schema = summary.schemas[channel.schema_id]
            assert schema.encoding == "jsonschema"
            doc = json.loads(schema.data)
            assert doc["$schema"] == "http://json-schema.org/draft-07/schema#"
            schemas[cid] = doc
        counts = summary.statistics.channel_message_counts
        by_topic = {channels[c].topic: n for c, n in counts.items()}
    ticks = by_topic["/sensors/raw"]
    assert by_topic["/state"] == by_topic["/command"] == by_topic["/sim/truth"] == ticks
    assert by_topic["/hop"] == 31
    assert by_topic["/loop"] == math.ceil(ticks / 1000)  # one row per second of log time
    assert schemas  # used below


@pytest.mark.slow
def test_every_channel_follows_the_viewer_rules_and_every_message_validates(cli_run):
    """Issue 13: one JSON type per property, numbers optional, titles and descriptions
    of their own, draft-07; every message checked by jsonschema (tests/viewer_rules.py).
    Before, every float was typed ["number", "null"], which Foxglove's parser rejects."""
    _, log = cli_run
    counts = check_log(log)
    assert set(counts) == TOPICS and counts["/hop"] == 31


def test_times_increase(cli_run):
    _, log = cli_run
    seen: dict[str, int] = {}
    times: dict[str, list[int]] = {}
    with open(log, "rb") as f:
        reader = make_reader(f)
        for _, channel, message in reader.iter_messages(log_time_order=False):
            topic = channel.topic
            seen[topic] = seen.get(topic, 0) + 1
            assert isinstance(message.log_time, int)  # nanoseconds
            assert message.publish_time == message.log_time
            times.setdefault(topic, []).append(message.log_time)
    assert set(seen) == TOPICS
    # Per topic, log times increase in file order (a /loop row is written once its window
    # has closed, so across topics the file is only nearly in time order); /events may
    # hold several events of one tick.
    for topic, ts in times.items():
        if topic == "/events":
            assert ts == sorted(ts)
        else:
            assert all(b > a for a, b in itertools.pairwise(ts)), topic
    # One sample per 1 ms tick, stamped with the board's clock in ns.
    raw = times["/sensors/raw"]
    assert raw == [k * 1_000_000 for k in range(len(raw))]
    assert times["/state"] == times["/command"] == raw
    # The sim's truth is sampled after the tick's step and stamped with its own time.
    assert times["/sim/truth"] == [t + 1_000_000 for t in raw]
    assert set(times["/hop"]) <= set(raw) and times["/loop"][-1] == raw[-1]


def test_the_metadata_says_how_the_log_was_made(cli_run):
    _, log = cli_run
    with open(log, "rb") as f:
        meta = {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}
    run = meta["hopper-rt"]
    assert run["version"] == __version__ and run["driver"] == "sim" and run["seed"] == "1"
    assert run["clock"] == "lockstep" and run["demand"] == "random:0.38:0.57"
    config = tomllib.loads(meta["config"]["toml"])
    assert config["loop"]["rate_hz"] == CFG.loop.rate_hz
    assert config["controller"]["hop"]["kp_v_per_s"] == CFG.controller.hop.kp_v_per_s
    assert meta["hopper-rt.log"]["ended"] == "closed"
    assert meta["hopper-rt.log"]["dropped"] == "0"


def test_random_demands_are_tracked(cli_run):
    _, log = cli_run
    t = tracking(hop_records(log))
    assert t.hops == 25 and t.saturated_hops < 10
    # Measured 17.6 ms (unsaturated; seeds 2-4: 10.5-21.2 ms); all hops 23.2 ms.
    assert t.rms_error_unsaturated_s < 0.025
    assert t.rms_error_s < 0.035


def test_json_summary_has_the_documented_keys(tmp_path):
    log = tmp_path / "j.mcap"
    result = CliRunner().invoke(cli, ["run", "--driver", "sim", "--fast", "--hops", "5",
                                      "--seed", "2", "--log", str(log), "--json"])
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)  # nothing but the JSON on stdout
    assert set(doc) == SUMMARY_KEYS
    assert doc["driver"] == "sim" and doc["clock"] == "lockstep" and doc["log"] == str(log)
    assert doc["hops"] == 5 and doc["exit_code"] == 0 and doc["fault"] is None
    assert doc["ticks"] == round(doc["sim_time_s"] * 1000) + 1
    assert doc["dropped_records"] == 0 and doc["warnings"] == [] and doc["timing_us"] == {}
    assert isinstance(doc["rms_period_error_s"], float | None)


# --- closed loop -------------------------------------------------------------------------


def _constant_run(tmp_path, name, cfg=CFG, demand="0.472"):
    opts = RunOptions(driver="sim", fast=True, hops=40, seed=1, demand=demand,
                      log_path=tmp_path / f"{name}.mcap", print_hops=False)
    return execute(cfg, opts)


def test_closed_loop_tracks_a_constant_period(tmp_path):
    s = _constant_run(tmp_path, "closed")
    assert s.exit_code == 0 and s.hops == 40
    t = s.tracking
    assert t.hops == 35 and t.saturated_hops == 0
    assert t.rms_error_s < 0.006  # measured 2.2 ms over hops 5..
    assert t.max_error_s < 0.015  # measured 6 ms
    # The same figures from the log's /hop records.
    assert tracking(hop_records(s.log_path)).rms_error_s == t.rms_error_s


@pytest.mark.slow
def test_without_feedback_the_constant_period_is_missed(tmp_path):
    hop = dataclasses.replace(CFG.controller.hop, law="paper", kp_v_per_s=0.0,
                              ki_v_per_s=0.0, adapt_kp=False, kp_min_v_per_s=0.0)
    cfg = dataclasses.replace(CFG, controller=dataclasses.replace(CFG.controller, hop=hop))
    closed = _constant_run(tmp_path, "closed", demand="0.54")
    s = _constant_run(tmp_path, "open", cfg, demand="0.54")
    # 0.54 s, away from the one period the sim's foot damping was fitted at (Eq. 20 at
    # 0.472 s, docs/sim.md): measured 26.7 ms open loop, where the feed-forward alone is
    # off, against 0.4 ms closed loop: the feedback's doing.
    assert s.tracking.rms_error_s > 0.010
    assert closed.tracking.rms_error_s < 0.5 * s.tracking.rms_error_s


# --- scenario ----------------------------------------------------------------------------


def test_scenario_events_switch_the_ground_before_their_hops(tmp_path):
    from hopper_rt.mcaplog import read_messages

    log = tmp_path / "scenario.mcap"
    result = CliRunner().invoke(cli, [
        "run", "--driver", "sim", "--fast", "--hops", "30", "--seed", "1", "--log", str(log),
        "--at", "12:ground=soft", "--at", "24:ground=hard", "--json"])
    assert result.exit_code == 0, result.output
    touchdown_ns, liftoff_ns, scenario, truth, phase = {}, {}, [], [], {}
    for topic, t_ns, m in read_messages(log, ["/hop", "/events", "/sim/truth", "/state"]):
        if topic == "/hop":
            touchdown_ns[m["hop"]] = t_ns
        elif topic == "/events" and m["kind"] == "scenario":
            scenario.append((t_ns, m["text"]))
        elif topic == "/events" and m["text"].startswith("lift-off, hop "):
            liftoff_ns[int(m["text"].rsplit(" ", 1)[1])] = t_ns
        elif topic == "/sim/truth":
            truth.append((t_ns, m["ground"], m["ground_stiffness_n_m"]))
        elif topic == "/state":
            phase[t_ns] = m["phase"]
    assert [text for _, text in scenario] == ["hop 12: ground = soft", "hop 24: ground = hard"]
    # run.py: an event for hop n applies in the flight before touchdown n (from the
    # lift-off of hop n - 1), so the ground never changes under a loaded foot.
    for (t_ns, _), n in zip(scenario, (12, 24), strict=True):
        assert touchdown_ns[n - 1] < t_ns < touchdown_ns[n]
        assert phase[t_ns] == 0 and t_ns == liftoff_ns[n - 1]
    # The truth of the event's tick (stamped a period later: it is sampled after the
    # step) was logged before the switch: the next is on the new ground, and it stays
    # there until the next event.
    period = 1_000_000
    soft_from, hard_from = scenario[0][0] + period, scenario[1][0] + period
    for t_ns, ground, stiffness in truth:
        expected = "soft" if soft_from < t_ns <= hard_from else "hard"
        assert ground == expected, t_ns
        assert stiffness == getattr(CFG.sim.ground, expected).stiffness_n_m
    # Hops 12..23 are the soft ones: each of their stances is on soft ground throughout,
    # every other stance on hard ground.
    for n in range(30):
        grounds = {g for t, g, _ in truth if touchdown_ns[n] <= t < liftoff_ns[n]}
        assert grounds == ({"soft"} if 12 <= n <= 23 else {"hard"}), n
    with open(log, "rb") as f:
        meta = {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}
    assert meta["hopper-rt"]["events"] == "12:ground=soft,24:ground=hard"


def test_bad_scenario_and_demand_are_one_line_usage_errors(tmp_path):
    runner = CliRunner()
    bad_at = runner.invoke(cli, ["run", "--fast", "--at", "12:ground=mud",
                                 "--log", str(tmp_path / "x.mcap")])
    assert bad_at.exit_code == 2
    assert "ground must be 'hard' or 'soft'" in bad_at.stderr
    bad_demand = runner.invoke(cli, ["run", "--fast", "--demand", "9",
                                     "--log", str(tmp_path / "y.mcap")])
    assert bad_demand.exit_code == 2
    assert one_error_line(bad_demand.stderr) == (
        "Error: --demand '9': period 9 s is outside 0.05-5 s")
    assert not (tmp_path / "y.mcap").exists()  # refused before any log or valve


# --- faults --------------------------------------------------------------------------------


def test_a_sensor_fault_through_the_cli_is_exit_1_and_one_line(tmp_path):
    # Soft limits far from the home pose (hip 0.38 rad): the first sample is implausible.
    override = tmp_path / "limits.toml"
    override.write_text("[safety]\nhip_soft_min_rad = 1.0\nhip_soft_max_rad = 1.2\n")
    log = tmp_path / "fault.mcap"
    proc = run_cli("run", "--driver", "sim", "--fast", "--hops", "5", "--log", str(log),
                   "--config", str(override), cwd=tmp_path)
    assert proc.returncode == 1, proc.stderr
    line = one_error_line(proc.stderr)
    assert line == ("hopper-rt: sensor out of range: theta1 (hip encoder) = 0.3804 rad, "
                    "plausible 0.75..1.45 rad; valves nulled and disarmed; log: " + str(log))
    from hopper_rt.mcaplog import log_info

    info = log_info(log)
    assert info.complete and info.ended == "closed"
    assert [text for _, text in info.faults] == [line.split(": ", 1)[1].split(";")[0]]
    assert info.topics["/sensors/raw"] == 1  # the rejected sample is kept
    listed = run_cli("log", "info", str(log), cwd=tmp_path)
    assert listed.returncode == 0 and "complete" in listed.stdout.splitlines()[0]
    assert "  fault: sensor out of range: theta1 (hip encoder)" in listed.stdout


def test_a_mock_sensor_fault_through_execute_leaves_a_complete_log(tmp_path):
    from hopper_rt.mcaplog import log_info

    mock = MockBackend(CFG)
    samples = [mock.home_sample(k) for k in range(100)]
    samples[20] = dataclasses.replace(samples[20], accel_counts=32767)  # 16 g: beyond 150
    log = tmp_path / "mock.mcap"
    s = execute(CFG, RunOptions(driver="mock", fast=True, duration_s=1.0, log_path=log,
                                print_hops=False, driver_options={"samples": samples}))
    assert s.exit_code == 1 and s.driver == "mock" and s.ticks == 20
    assert s.fault.startswith("sensor out of range: accelerometer 156.9 m/s^2")
    info = log_info(log)
    assert info.complete and info.driver == "mock"
    assert info.faults == [(20_000_000, s.fault)]
    # The rejected sample is kept, and the safe command written in its tick.
    assert info.topics["/sensors/raw"] == info.topics["/command"] == 21
    assert "/sim/truth" not in info.topics


def test_a_run_that_makes_no_hop_warns_and_exits_3(tmp_path):
    """Issue 25, case 13: a run that hopped not once in its time is not a result. The leg
    rests on the mock at its home pose, the flight timeout (the fault that would end it
    first) is off."""
    from hopper_rt.mcaplog import read_messages
    from hopper_rt.run import NO_HOP_EXIT

    cfg = dataclasses.replace(CFG, safety=dataclasses.replace(CFG.safety, flight_timeout_s=0.0))
    log = tmp_path / "rest.mcap"
    warned = []
    s = execute(cfg, RunOptions(driver="mock", fast=True, duration_s=3.5, log_path=log,
                                print_hops=False, warn=warned.append))
    assert s.fault is None and s.hops == 0 and s.sim_time_s == pytest.approx(3.5, abs=0.002)
    assert s.exit_code == NO_HOP_EXIT == s.as_dict()["exit_code"] == 3
    text = "the run made no hop in its 3.5 s"
    assert warned[-1].startswith(text) and s.warnings[-1] == warned[-1]
    events = [m for _, _, m in read_messages(log, ["/events"]) if m["kind"] == "warning"]
    assert events[-1]["text"] == warned[-1]


def test_a_short_run_without_a_hop_is_no_failure(tmp_path):
    cfg = dataclasses.replace(CFG, safety=dataclasses.replace(CFG.safety, flight_timeout_s=0.0))
    s = execute(cfg, RunOptions(driver="mock", fast=True, duration_s=1.0,
                                log_path=tmp_path / "short.mcap", print_hops=False))
    assert s.exit_code == 0 and s.hops == 0 and s.warnings == []


# --- SIGKILL of a real-time run, and recovery ------------------------------------------------


def _group_shm(pid: int) -> set[str]:
    """Shared-memory segments the process maps (its log ring)."""
    try:
        with open(f"/proc/{pid}/maps") as f:
            return {line.split("/dev/shm/", 1)[1].strip() for line in f if "/dev/shm/" in line}
    except OSError:
        return set()


def _kill_group(proc, shm: set[str]) -> None:
    """SIGKILL the run and its writer process together; remove the ring they left."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        for name in shm:  # nobody was left to remove the ring
            Path("/dev/shm", name).unlink(missing_ok=True)


def _recovers(cut: Path, fixed: Path, tmp_path) -> int:
    """`log info` says a killed run's log is cut short and `log recover` keeps every tick
    up to the cut; the log time of the last tick kept, ns."""
    info = run_cli("log", "info", str(cut), cwd=tmp_path)
    assert info.returncode == 0, info.stderr
    assert "CUT SHORT" in info.stdout.splitlines()[0]
    assert f"repair with: hopper-rt log recover {cut}" in info.stdout
    rec = run_cli("log", "recover", str(cut), "-o", str(fixed), cwd=tmp_path)
    assert rec.returncode == 0, rec.stderr
    assert rec.stdout.splitlines()[0].startswith(f"{cut} was cut short")
    with open(fixed, "rb") as f:
        reader_ = make_reader(f)
        assert reader_.get_summary() is not None
        kept = [m.log_time for _, _, m in reader_.iter_messages(topics=["/sensors/raw"])]
        meta = {m.name for m in reader_.iter_metadata()}
    assert {"hopper-rt", "config", "hopper-rt.recovered"} <= meta
    assert kept and kept == [k * 1_000_000 for k in range(len(kept))]  # every tick to the cut
    return kept[-1]


def test_a_sigkilled_lockstep_run_leaves_a_log_that_recovers(tmp_path):
    """Killed (with its writer) once its file holds ticks, not after a wall-clock spell:
    the log says it was cut short and recovers every tick up to the cut."""
    from hopper_rt.errors import HopperError
    from hopper_rt.mcaplog import log_info

    cut, fixed = tmp_path / "cut.mcap", tmp_path / "fixed.mcap"
    proc = subprocess.Popen([hopper_rt_exe(), "run", "--driver", "sim", "--fast",
                             "--duration", "3600", "--log", str(cut)], cwd=tmp_path,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    shm: set[str] = set()
    try:
        deadline = time.monotonic() + 60  # a guard: the run never got going
        flushed = False
        while not flushed and time.monotonic() < deadline:
            assert proc.poll() is None, proc.stderr.read()
            with contextlib.suppress(HopperError, OSError):
                flushed = log_info(cut).topics.get("/sensors/raw", 0) > 0
            time.sleep(0.02)
        assert flushed, "the run never wrote a chunk of ticks"
        shm = _group_shm(proc.pid)
    finally:
        _kill_group(proc, shm)
    _recovers(cut, fixed, tmp_path)


@pytest.mark.realtime
def test_sigkill_loses_under_half_a_second_and_the_log_recovers(tmp_path):
    """How much a SIGKILL loses is the writer's flush interval on the wall clock: a
    real-time property, on a machine that keeps up."""
    from hopper_rt.mcaplog import read_messages

    cut, fixed = tmp_path / "cut.mcap", tmp_path / "fixed.mcap"
    # Only the overrun-burst limit is raised: on a shared machine a stall of the container
    # can end a real-time run as a fault before the kill (measured: up to 12 overruns in
    # a second, 83 ms late at worst, against the default limit of 20).
    override = tmp_path / "burst.toml"
    override.write_text("[loop]\noverrun_burst = 1000\n")  # every tick of a second
    proc = subprocess.Popen([hopper_rt_exe(), "run", "--driver", "sim", "--duration", "20",
                             "--log", str(cut), "--config", str(override)], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    rows: list[tuple[float, int]] = []  # (arrival, hop) of each table row on stdout

    def read_rows():
        for line in proc.stdout:
            parts = line.split()
            if parts and parts[0].isdigit():
                rows.append((time.monotonic(), int(parts[0])))

    reader = threading.Thread(target=read_rows, daemon=True)
    reader.start()
    shm: set[str] = set()
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and (not rows or time.monotonic() - rows[0][0] < 4):
            assert proc.poll() is None, proc.stderr.read()
            time.sleep(0.02)
        assert rows, "the run never printed a hop"
        assert proc.poll() is None, proc.stderr.read()
        shm = _group_shm(proc.pid)
        killed_at, killed_unix = time.monotonic(), time.time()
    finally:
        _kill_group(proc, shm)  # the loop and its writer process together
    reader.join(timeout=5)
    kept_end = _recovers(cut, fixed, tmp_path)

    # How far had the run got? Two upper bounds on the log time reached at the kill:
    # (1) In real time tick k starts no earlier than 1 ms after tick k-1 (absolute
    #     deadlines), so the log time reached is at most the wall time since the first
    #     tick, which the loop logs on /events ("first tick at unix time T", taken just
    #     after that tick's work). Overruns re-align the deadlines and make the run fall
    #     behind the wall clock (start-up overruns: 0.2-0.35 s measured), so this bound is
    #     loose.
    # (2) The same argument from a later anchor: the touchdown td that ended the last hop
    #     printed in the table on stdout (row k is printed at touchdown k + 1, at monotonic
    #     time w, just after it happened) and is in the recovered file: at most
    #     td + (killed_at - w), plus the row's print latency (the writer polls its ring
    #     every 2 ms; we allow 10 ms).
    # The smaller is still an upper bound, so lost_s over-estimates what the kill lost.
    first = [m["text"] for _, _, m in read_messages(fixed, ["/events"])
             if m["kind"] == "info" and m["text"].startswith("first tick at unix time ")]
    assert len(first) == 1
    reached_by_clock_s = killed_unix - float(first[0].split()[5])
    touchdown = {m["hop"]: m["touchdown_s"] for _, _, m in read_messages(fixed, ["/hop"])}
    arrival, hop = max((r for r in rows if r[1] + 1 in touchdown), key=lambda r: r[0])
    reached_by_rows_s = touchdown[hop + 1] + (killed_at - arrival) + 0.010
    reached_s = min(reached_by_clock_s, reached_by_rows_s)
    lost_s = reached_s - kept_end * 1e-9
    print(f"SIGKILL: log time reached <= {reached_by_clock_s:.3f} s (wall clock since the "
          f"first tick), <= {reached_by_rows_s:.3f} s (hop {hop}'s row); recovered up to "
          f"{kept_end * 1e-9:.3f} s: lost <= {lost_s * 1e3:.0f} ms")
    assert reached_s > 2.5  # it had run for several seconds
    assert reached_by_rows_s <= reached_by_clock_s + 0.010  # the later anchor is tighter
    assert 0.0 < lost_s < 0.5


# --- log info, log recover, plot -------------------------------------------------------------


def test_plot_writes_a_png(cli_run, tmp_path):
    _, log = cli_run
    out = tmp_path / "x.png"
    result = CliRunner().invoke(cli, ["plot", str(log), "-o", str(out), "--window", "2:4"])
    assert result.exit_code == 0, result.output
    assert result.stdout == f"wrote {out} (30 hops)\n"
    assert out.read_bytes()[:8] == PNG_MAGIC


@pytest.mark.parametrize(("window", "message"), [
    ("5", "'5': write START:END in seconds, e.g. 5:7"),
    ("a:b", "'a:b': write START:END in seconds, e.g. 5:7"),
    ("1:2:3", "'1:2:3': write START:END in seconds, e.g. 5:7"),
    ("7:5", "'7:5': need 0 <= START < END"),
    ("3:3", "'3:3': need 0 <= START < END"),
    ("-1:2", "'-1:2': need 0 <= START < END"),
    ("nan:2", "'nan:2': need 0 <= START < END"),
])
def test_bad_plot_windows_are_one_line(cli_run, tmp_path, window, message):
    _, log = cli_run
    out = tmp_path / "bad.png"
    result = CliRunner().invoke(cli, ["plot", str(log), "-o", str(out), "--window", window])
    assert result.exit_code == 2
    errors = [line for line in result.stderr.splitlines() if line.startswith("Error:")]
    assert errors == [f"Error: Invalid value for '--window': {message}"]
    assert not out.exists()


def _bad_file(tmp_path, kind) -> Path:
    path = tmp_path / ("notes.txt" if kind == "text" else f"{kind}.mcap")
    if kind == "text":
        path.write_text("not a log\n")
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "fifo":  # issue 25: opening it waited for a writer for ever
        os.mkfifo(path)
    return path


BAD = {
    "text": "not an MCAP file (it does not start with the MCAP magic)",
    "empty": "empty file, not an MCAP log",
    "fifo": "not a regular file (a device or a FIFO); a log is a regular MCAP file",
}


@pytest.mark.parametrize("command", [["log", "info"], ["log", "recover"], ["plot"],
                                     ["replay"]])
@pytest.mark.parametrize("kind", ["text", "empty", "missing", "fifo"])
def test_bad_inputs_are_one_line_and_exit_2(tmp_path, command, kind):
    path = _bad_file(tmp_path, kind)
    out = tmp_path / ("out.png" if command == ["plot"] else "out.mcap")
    extra = ["-o", str(out)] if command not in (["log", "info"], ["replay"]) else []
    result = CliRunner().invoke(cli, [*command, str(path), *extra])
    assert result.exit_code == 2
    assert result.stdout == ""
    if kind == "missing" and command == ["replay"]:  # (LOG...: checked as it is opened)
        assert one_error_line(result.stderr) == (f"Error: {path}: cannot read: No such "
                                                 "file or directory")
    elif kind == "missing":  # click's usage error
        errors = [line for line in result.stderr.splitlines() if line.startswith("Error:")]
        assert errors == [f"Error: Invalid value for 'LOG': File '{path}' does not exist."]
    else:
        assert one_error_line(result.stderr) == f"Error: {path}: {BAD[kind]}"
    assert not out.exists()


def test_recover_refuses_to_overwrite_its_input(cli_run):
    _, log = cli_run
    result = CliRunner().invoke(cli, ["log", "recover", str(log), "-o", str(log)])
    assert result.exit_code == 2
    assert "must differ from LOG" in result.stderr


def test_log_info_and_recover_of_a_complete_log(cli_run, tmp_path):
    _, log = cli_run
    runner = CliRunner()
    info = runner.invoke(cli, ["log", "info", str(log), "--json"])
    assert info.exit_code == 0
    doc = json.loads(info.stdout)
    assert doc["complete"] is True and doc["problem"] is None and doc["hops"] == 31
    assert set(doc["topics"]) == TOPICS and doc["faults"] == []
    copy = tmp_path / "copy.mcap"
    rec = runner.invoke(cli, ["log", "recover", str(log), "-o", str(copy)])
    assert rec.exit_code == 0 and f"{log} was already complete" in rec.stdout
    with open(copy, "rb") as f:
        stats = make_reader(f).get_summary().statistics
    assert stats.message_count == sum(doc["topics"].values())


def test_run_with_a_calibration_file_uses_its_lookup_and_logs_it(tmp_path):
    """A calibration file replaces Eq. 20 (the paper law's first V_c is its f_ss of the
    first demand) and lands in the log's metadata."""
    import tomli_w
    from mcap.reader import make_reader

    cal = tmp_path / "cal.toml"
    lookup = {"coefficients": [0.0, 0.0, 10.0, 0.0], "period_min_s": 0.35,
              "period_max_s": 0.6, "speed_offset_v_per_m_s": 0.0, "speed_offset_v": 0.0}
    meta = {"format": 1, "date": "2026-12-12T00:00:00+00:00", "driver": "sim",
            "ground": "hard", "rig_config_hash": "sha256:none", "software_version": "0"}
    cal.write_text(tomli_w.dumps({"calibration": meta, "controller": {"lookup": lookup}}))
    log = tmp_path / "cal.mcap"
    paper = tmp_path / "paper.toml"
    paper.write_text('[controller.hop]\nlaw = "paper"\n')
    result = CliRunner().invoke(cli, ["run", "--fast", "--hops", "5", "--demand", "0.472",
                                      "--calibration", str(cal), "--log", str(log), "--json",
                                      "--config", str(paper)])
    assert result.exit_code == 0, result.output
    with open(log, "rb") as fh:
        reader = make_reader(fh)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        first_hop = next(json.loads(m.data) for _, ch, m in reader.iter_messages(["/hop"]))
    assert meta["calibration"]["file"] == str(cal)
    assert first_hop["ff_v"] == pytest.approx(10.0 * 0.472, abs=1e-12)  # f_ss(T) = 10 T


def test_running_on_the_belt_keeps_hopping_without_slipping(tmp_path):
    """At 0.37 m/s the foot sweep meets the belt at its speed: the leg keeps hopping and
    the contact point hardly slips in stance (measured: median 0.0011 m/s; the 95th
    percentile, the impact's first 10 ms and the stance's last 20 ms as the foot unloads,
    0.035 m/s with the touchdown dated at its onset, 0.0135 at the threshold crossing)."""
    from hopper_rt.mcaplog import read_messages

    log = tmp_path / "belt.mcap"
    summary = execute(load_config(), RunOptions(
        driver="sim", fast=True, hops=20, demand="0.472", treadmill_speed_m_s=0.37,
        log_path=log, print_hops=False))
    assert summary.exit_code == 0 and summary.hops == 20
    slip = [abs(m["foot_speed_x_m_s"] - 0.37) for _, _, m in read_messages(log, ["/sim/truth"])
            if m["foot_force_n"] > 50.0]
    assert len(slip) > 1000
    assert float(np.percentile(slip, 50)) < 0.003
    assert float(np.percentile(slip, 95)) < 0.05
    assert summary.tracking.rms_error_s < 0.010  # measured: 3.8 ms at 40 hops


def test_the_run_metadata_anchors_the_log_in_wall_time_and_names_its_code(tmp_path):
    """Issue 13 (3): the Unix start time, the host, the version and its git commit."""
    import socket

    from hopper_rt.mcaplog import log_info

    before = time.time_ns()
    execute(CFG_SIM, RunOptions(driver="sim", fast=True, hops=1, demand="0.47",
                                log_path=tmp_path / "m.mcap", print_hops=False))
    after = time.time_ns()
    run = log_info(tmp_path / "m.mcap").metadata["hopper-rt"]
    assert before <= int(run["start_unix_ns"]) <= after
    assert run["host"] == socket.gethostname() and run["version"] == __version__
    assert re.fullmatch(r"([0-9a-f]{40}(\+dirty)?)?", run["git_commit"])
    here = subprocess.run(["git", "-C", str(Path(__file__).parent), "rev-parse", "HEAD"],
                          capture_output=True, text=True, check=False)
    if here.returncode == 0:  # a checkout: the commit is known and is this one
        assert run["git_commit"].split("+")[0] == here.stdout.strip()


def test_the_sim_truth_is_stamped_with_its_own_time(cli_run):
    """Issue 13: /sim/truth.t_s was 1 ms ahead of its log time on every message."""
    _, log = cli_run
    from hopper_rt.mcaplog import read_messages

    stamps = [(t, msg["t_s"]) for _, t, msg in read_messages(log, ["/sim/truth"])]
    assert len(stamps) > 1000
    assert all(t == round(t_s * 1e9) for t, t_s in stamps)
