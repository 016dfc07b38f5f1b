"""The log is part of the safety chain (issue 12, case 1): a log writer that dies, stops
taking records, or cannot write (a file-size limit, as a full disk) stops the run in the
safe state, with the run's summary and a readable log; a ring that overflows in real time
is a fault unless ``[log] on_overflow = "drop"``; a lockstep run waits instead of dropping.

The loop runs the sim in lockstep against a real writer process; the faults are made in
the loop's ``after_tick`` hook at a known tick, and the hook waits for the process to have
died or for the stall limit to have passed, so no assertion depends on how fast this
machine runs.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import resource
import signal
import time

import pytest

from drivers import open_backend
from drivers.base import ValveCommand
from hopper_rt.config import load_config
from hopper_rt.control.controller import HopperController
from hopper_rt.demand import DemandSchedule
from hopper_rt.loop import HEALTH_PERIOD_S, ControlLoop
from hopper_rt.mcaplog import LogError, LogWriter, log_info, run_topics

CFG = load_config()
KILL_AT = 400  # tick at which the writer is hurt
HEALTH_TICKS = round(CFG.loop.rate_hz * HEALTH_PERIOD_S)


class Recording:
    """Wraps the sim backend: every command written, in order."""

    def __init__(self, backend) -> None:
        self.backend, self.commands = backend, []

    def __getattr__(self, name):
        return getattr(self.backend, name)

    def write(self, command: ValveCommand) -> None:
        self.commands.append(command)
        self.backend.write(command)


def run_loop(tmp_path, hurt, *, ticks=3000, stall_s=0.5, name="run.mcap", **writer_options):
    """Lockstep sim run of ``ticks`` with ``hurt(writer)`` called after tick KILL_AT;
    ``(result, commands, the tick hurt at, writer)`` (the writer closed)."""
    writer = LogWriter(tmp_path / name, {}, run_topics(sim=True), stall_s=stall_s,
                       **writer_options)
    seen = []

    def after(out, t_ns):
        seen.append(t_ns)
        if len(seen) == KILL_AT:
            hurt(writer)

    writer.start()
    with open_backend("sim", CFG, seed=1) as sim:
        rec = Recording(sim)
        controller = HopperController(CFG, DemandSchedule((0.47,), 1, 0, "0.47"))
        loop = ControlLoop(rec, controller, CFG.loop, writer, realtime=False,
                           after_tick=after)
        result = loop.run(max_ticks=ticks)
    with contextlib.suppress(LogError):  # a dead writer's close says so: tested apart
        writer.close(timeout_s=5.0)
    return result, rec.commands, KILL_AT, writer


def _wait_dead(writer) -> None:
    deadline = time.monotonic() + 10.0
    while writer.running and time.monotonic() < deadline:
        time.sleep(0.001)


def test_a_killed_writer_stops_the_run_safe(tmp_path):
    def kill(writer):
        os.kill(writer.writer_pid, signal.SIGKILL)
        _wait_dead(writer)

    result, commands, hurt, _ = run_loop(tmp_path, kill)
    assert result.fault.startswith("the log writer died (exit code -9)")
    assert result.fault_tick - hurt <= HEALTH_TICKS  # within one health period
    assert commands[-1] == ValveCommand.safe()
    assert len(commands) < 3000  # it did not run on unlogged


def test_a_stopped_writer_stops_the_run_safe_and_the_log_is_still_finished(tmp_path):
    def stop(writer):
        os.kill(writer.writer_pid, signal.SIGSTOP)

    result, commands, hurt, writer = run_loop(tmp_path, stop, ticks=200_000, stall_s=0.1)
    # Found once the writer's last progress is stall_s old in wall time: the tick that is
    # depends on this machine's speed, so only "well before the end" is asserted.
    assert "the log writer has taken no record for" in result.fault
    assert hurt < result.fault_tick < 200_000
    assert commands[-1] == ValveCommand.safe()
    # close() woke the writer (SIGCONT) and it finished the file: complete and readable.
    info = log_info(writer.path)
    assert info.complete and info.topics["/command"] > KILL_AT


def test_a_writer_that_cannot_write_stops_the_run_safe(tmp_path):
    """A file-size limit in the writer's process (as a full disk): its write fails, it
    finishes what it can and exits; the run stops within a health period of that."""
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    # 3 MB: above the 2 MiB ring (shared memory counts too), about 7 s of this run's log.
    resource.setrlimit(resource.RLIMIT_FSIZE, (3_000_000, hard))
    try:
        writer = LogWriter(tmp_path / "full.mcap", {}, run_topics(sim=True), chunk_size=4096,
                           flush_interval_s=0.02, wait_when_full=True, ring_slots=2048)
        writer.start()  # the spawned writer inherits the limit
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
    with open_backend("sim", CFG, seed=1) as sim:
        rec = Recording(sim)
        controller = HopperController(CFG, DemandSchedule((0.47,), 1, 0, "0.47"))
        loop = ControlLoop(rec, controller, CFG.loop, writer, realtime=False)
        result = loop.run(max_ticks=60_000)
    with pytest.raises(Exception, match="log writer"):
        writer.close(timeout_s=5.0)
    # Its own error, not "died (exit code 0)": it exited on purpose, having said why.
    assert result.fault.startswith("the log writer stopped on an error (")
    assert "File too large" in result.fault
    assert result.ticks < 60_000 and rec.commands[-1] == ValveCommand.safe()


def test_a_real_time_overflow_is_a_fault_unless_drops_are_allowed(tmp_path):
    """Stop the writer in a real-time-like loop (no waiting): the ring fills and the first
    record it drops ends the run, unless the config allows drops."""
    realtime_like = {"wait_when_full": False, "ring_slots": 1024}

    def stop(writer):
        os.kill(writer.writer_pid, signal.SIGSTOP)

    result, commands, _, _ = run_loop(tmp_path, stop, fault_on_drop=True, stall_s=10.0,
                                      **realtime_like)
    assert result.fault.startswith("log ring overflowed:")
    assert commands[-1] == ValveCommand.safe()
    result, _, _, _ = run_loop(tmp_path, stop, ticks=1500, fault_on_drop=False, stall_s=10.0,
                               name="drops.mcap", **realtime_like)
    assert result.fault is None and result.ticks == 1500  # drops allowed: it goes on


def test_a_lockstep_run_waits_for_a_slow_writer_and_drops_nothing(tmp_path):
    """A writer stopped for a while (shorter than the stall limit) holds a lockstep run
    back instead of losing records."""
    def pause(writer):
        pid = writer.writer_pid
        os.kill(pid, signal.SIGSTOP)
        # Resume it from a timer while the loop waits for room in the ring.
        signal.signal(signal.SIGALRM, lambda *_: os.kill(pid, signal.SIGCONT))
        signal.setitimer(signal.ITIMER_REAL, 0.2)

    try:
        result, _, _, writer = run_loop(tmp_path, pause, ticks=20_000, stall_s=5.0,
                                        wait_when_full=True, ring_slots=1024)
    finally:
        signal.signal(signal.SIGALRM, signal.SIG_DFL)
    assert result.fault is None and result.ticks == 20_000
    assert writer.stats.dropped == 0


def test_a_lockstep_run_waits_for_a_writer_the_machine_does_not_schedule(tmp_path,
                                                                        monkeypatch):
    """A lockstep run has no deadline: a writer overdue by the wall clock is waited for
    while it is merely not scheduled (before, a busy machine's pause ended --fast runs
    with "the log writer has taken no record for 0.53 s"); stopped, or burning CPU
    without taking a record, it has stalled. In real time the wall clock decides."""
    import hopper_rt.mcaplog.writer as writer_module
    from hopper_rt.records import EventRecord

    def overdue(stats: tuple, *, wait: bool) -> list[str | None]:
        """health() twice, 10 and 11 s after the writer's last progress, with the writer
        stopped for real, the /proc readings ``stats`` standing in for it if given."""
        readings = list(stats)
        writer = LogWriter(tmp_path / f"w{next(names)}.mcap", {}, run_topics(),
                           stall_s=0.5, wait_when_full=wait)
        writer.start()
        pid = writer.writer_pid
        try:
            os.kill(pid, signal.SIGSTOP)  # records wait, untaken
            _wait_for_state(pid, "T")
            writer.log("/events", 0, EventRecord(0.0, "info", "waits"))
            t0 = time.monotonic()
            assert writer.health(t0) is None
            with monkeypatch.context() as m:
                if readings:
                    m.setattr(writer_module, "_process_stat", lambda _: readings.pop(0))
                return [writer.health(t0 + 10.0 + k) for k in range(2)]
        finally:
            os.kill(pid, signal.SIGCONT)
            writer.close(timeout_s=10.0)

    names = itertools.count()
    unscheduled = (("R", 1.0), ("S", 1.0))  # runnable or asleep, given no CPU
    assert overdue(unscheduled, wait=True) == [None, None]
    hung = (("R", 1.0), ("R", 2.0))  # then 1 s of CPU, no record taken
    first, second = overdue(hung, wait=True)
    assert first is None and "has taken no record for 11.00 s" in second
    stopped = overdue((), wait=True)  # the writer's real state: SIGSTOP
    assert all("has taken no record for" in text for text in stopped)
    realtime = overdue(unscheduled, wait=False)
    assert all("has taken no record for" in text for text in realtime)


def _wait_for_state(pid: int, state: str) -> None:
    from hopper_rt.mcaplog.writer import _process_stat

    deadline = time.monotonic() + 10.0
    while (_process_stat(pid) or ("",))[0] != state and time.monotonic() < deadline:
        time.sleep(0.001)


def test_the_run_summary_survives_a_dead_writer(tmp_path, monkeypatch):
    """`hopper-rt run` ends with its summary and exit status 1 when the writer dies (the
    error closing the log no longer replaces the summary)."""
    from hopper_rt.run import RunOptions, execute

    started: list[LogWriter] = []
    real_start, real_step = LogWriter.start, HopperController.step

    def start(self, *a, **k):
        started.append(self)
        return real_start(self, *a, **k)

    def step(self, raw):
        if raw.board_time_us == 300_000 and started[0].running:  # 0.3 s into the run
            os.kill(started[0].writer_pid, signal.SIGKILL)
            _wait_dead(started[0])
        return real_step(self, raw)

    monkeypatch.setattr(LogWriter, "start", start)
    monkeypatch.setattr(HopperController, "step", step)
    summary = execute(CFG, RunOptions(driver="sim", fast=True, hops=20, demand="0.47",
                                      log_path=tmp_path / "s.mcap", print_hops=False))
    assert summary.exit_code == 1 and summary.fault.startswith("the log writer died")
    assert summary.ticks < 300 + 2 * HEALTH_TICKS


def test_a_lockstep_run_with_every_core_busy_drops_nothing(tmp_path):
    """Before (issue 16), a --fast run on a loaded machine dropped 17,862 records: the
    lockstep loop outran the writer. A lockstep run has no deadline: it waits."""
    import subprocess

    from hopper_rt.mcaplog import log_info
    from hopper_rt.run import RunOptions, execute

    hogs = [subprocess.Popen(["sh", "-c", "while :; do :; done"])
            for _ in range(os.cpu_count() or 1)]
    try:
        s = execute(CFG, RunOptions(driver="sim", fast=True, duration_s=8.0, seed=1,
                                    log_path=tmp_path / "busy.mcap", print_hops=False))
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()
    assert s.exit_code == 0 and s.dropped_records == 0
    info = log_info(tmp_path / "busy.mcap")
    assert info.complete
    for topic in ("/sensors/raw", "/state", "/command", "/sim/truth"):
        assert info.topics[topic] == s.ticks, topic


def test_a_writer_lost_while_waiting_for_room_is_the_health_checks_fault():
    """A lockstep run that finds the writer gone while it waits for room in the ring gives
    the same one-line fault as the health check, not "exception: LogError: ..." (which of
    the two finds it first is a race: CI saw both)."""
    from drivers.mock import MockBackend
    from hopper_rt.loop import ControlLoop, Sink
    from hopper_rt.mcaplog.errors import WriterLost

    lost = "the log writer stopped on an error (File too large): the run's record is lost"

    class FullRing(Sink):
        def __init__(self):
            self.n = 0

        def log(self, topic, log_time_ns, record):
            self.n += 1
            if self.n > 5:  # in the first ticks
                raise WriterLost(lost)

    with MockBackend(CFG) as mock:
        loop = ControlLoop(mock, HopperController(CFG, DemandSchedule((0.47,), 1, 0, "0.47")),
                           CFG.loop, FullRing(), realtime=False)
        result = loop.run(max_ticks=1000)
        commands = list(mock.commands)
    assert result.fault == lost
    assert commands[-1] == ValveCommand.safe()
