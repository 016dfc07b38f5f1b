"""Serial sessions that work every time (issue 14): two `run --driver serial` in a row
against one emulator (its own process, as `hopper-rt emulate` is) both hop and report
their own durations; a leg that never touches down is a fault with a reason."""

from __future__ import annotations

import dataclasses

import pytest

pytest.importorskip("serial")

from hopper_rt.bench.faults import emulator_config, emulator_process
from hopper_rt.config import load_config
from hopper_rt.mcaplog import log_info
from hopper_rt.run import RunOptions, execute


def test_two_sessions_in_a_row_against_one_emulator_both_hop(tmp_path):
    """Before: the second session hopped 0 times in 30 s (the emulated leg lay where the
    first left it, and nothing said so), and its summary counted board time from the
    first session ("10 hops in 13.2 s" for a 4.7 s log). In lockstep (the board ticks
    once per COMMAND, the host runs --fast): against a free-running board on a busy
    machine, a pause of either process was a stale sample or a lost link."""
    cfg = emulator_config()
    # A lockstep board silent for 3 s is gone; no busy machine stalls a process as long.
    link = dataclasses.replace(cfg.serial, link_timeout_s=3.0, emulator_timing=False)
    cfg = dataclasses.replace(cfg, serial=link)
    with emulator_process(cfg, tmp_path, lockstep=True) as port:
        summaries = [execute(cfg, RunOptions(
            driver="serial", fast=True, duration_s=3.0, demand="0.472", print_hops=False,
            log_path=tmp_path / f"session{i}.mcap", driver_options={"port": str(port)}))
            for i in (1, 2)]
    for i, summary in enumerate(summaries, 1):
        assert summary.exit_code == 0, (i, summary.fault)
        assert summary.hops >= 4, (i, summary.hops)
        info = log_info(tmp_path / f"session{i}.mcap")
        assert summary.sim_time_s == pytest.approx(info.duration_s, abs=0.002), i
        # 3000 ticks of its own, one board tick each: 3 s of board time from its own
        # first sample, never the first session's time on top.
        assert summary.ticks == 3000 and summary.sim_time_s == pytest.approx(3.0, abs=0.002)
    assert summaries[1].hops == summaries[0].hops  # the rig afresh: the same run again


def test_no_touchdown_for_too_long_is_a_fault_with_its_reason(tmp_path):
    """The same rule catches a leg that is not hopping (here: a limit shorter than the
    start-up drop's flight)."""
    path = tmp_path / "short.toml"
    path.write_text("[safety]\nflight_timeout_s = 0.05\n")
    summary = execute(load_config(path), RunOptions(
        driver="sim", fast=True, hops=3, demand="0.47", print_hops=False,
        log_path=tmp_path / "r.mcap"))
    assert summary.exit_code == 1
    assert summary.fault.startswith("no touchdown for 0.1 s (limit 0.05 s, "
                                    "safety.flight_timeout_s): the leg is not hopping")


def test_against_the_emulator_the_host_takes_its_link_timing_and_says_so(tmp_path):
    """HELLO_ACK says what answers: against the emulator the host uses the emulator
    profile's link timing (before: the rig's 4 ms stale age faulted the README's recipe on
    a busy machine), unless serial.emulator_timing = false; the caller's own settings win."""
    from drivers.serial.backend import SerialBackend
    from drivers.serial.emulator import BoardEmulator, open_pty
    from hopper_rt.config.loader import default_config_dir, read_toml

    profile = read_toml(default_config_dir() / "profiles" / "emulator.toml")["serial"]
    # The board shares this process: on a busy machine its answers can take longer than
    # the rig's 100 ms handshake timeout, which is not what this test is about.
    patient = {"handshake_timeout_s": 10.0}
    master, name, slave_fd = open_pty()
    try:
        board = BoardEmulator(load_config(), master)
        with board.run_in_thread():
            backend = SerialBackend(load_config(), port=name, link_timeout_s=0.4, **patient)
            backend.configure()
            backend.close()
            kept = SerialBackend(dataclasses.replace(load_config(), serial=dataclasses.replace(
                load_config().serial, emulator_timing=False)), port=name, **patient)
            kept.configure()
            kept.close()
    finally:
        master.close()
        import os

        os.close(slave_fd)
    assert backend.link.stale_age_s == profile["stale_age_s"]
    assert backend.link.watchdog_timeout_s == profile["watchdog_timeout_s"]
    assert backend.link.link_timeout_s == 0.4  # the caller's
    assert board.watchdog_timeout_us == round(0.02 * 1e6)  # the last session's (the rig's)
    assert "is the emulator: link timing of the emulator profile" in backend.timing_note
    assert kept.link.stale_age_s == load_config().serial.stale_age_s
    assert kept.timing_note is None
