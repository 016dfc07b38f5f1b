"""The fault campaign's path end to end, a few faults (``hopper-rt bench faults`` runs 240).

Each case forks a board emulator with one injected fault, runs ``run --driver serial``
against it, and checks what the campaign checks: the host names the fault, the safe
command is logged in the tick that found it, the board applied a disarm, the log is
complete, and no command left the DAC range or pushed past a stroke limit.

In lockstep (the board ticks once per COMMAND, the host runs ``--fast``), so that what
happens does not depend on how busy this machine is: no stale rule, no overruns, the
bad-frame window on board time; the one wall-clock limit left is the link timeout, a
guard here (LINK_TIMEOUT_S) that only the disconnect meets. The campaign's own mode, a
real-time host against a free-running board, has the ``realtime`` tests at the end,
skipped when this machine cannot hold a 1 kHz loop's timing; the link rules themselves
have exact tests in test_serial_link.py.
"""

from __future__ import annotations

import dataclasses
import re

import pytest

pytest.importorskip("serial")

from hopper_rt.bench.fault_kinds import Plan
from hopper_rt.bench.faults import KINDS, emulator_config, run_one

T_S = 0.9  # board time of the injection: hopping by then
#: A lockstep board that answers nothing for this long is gone: no busy machine stalls
#: a process anywhere near as long. The time a disconnect takes to be seen, here.
LINK_TIMEOUT_S = 3.0


def _config(*, realtime: bool = False):
    """The emulator profile; lockstep: with the link timeout as a guard. Real time: a
    stale age as long as its link timeout (a scheduler pause of a VM, tens of ms and now
    and then more, must not be taken for the injected fault), nor a burst of loop
    overruns or a stall (a busy machine's, not the fault's: those rules have their own
    tests)."""
    cfg = emulator_config()
    if not realtime:  # these limits, not the profile's
        link = dataclasses.replace(cfg.serial, link_timeout_s=LINK_TIMEOUT_S,
                                   emulator_timing=False)
        return dataclasses.replace(cfg, serial=link)
    link = dataclasses.replace(cfg.serial, stale_age_s=cfg.serial.link_timeout_s,
                               emulator_timing=False)
    loop = dataclasses.replace(cfg.loop, overrun_burst=1000, max_lateness_s=1.0)
    return dataclasses.replace(cfg, serial=link, loop=loop)


def _run(kind, spec, tmp_path):
    """One injected fault (an emulator spec, or a Plan), in lockstep."""
    plan = spec if isinstance(spec, Plan) else Plan((spec,))
    return run_one(_config(), kind, plan, T_S, tmp_path, lockstep=True)


def _run_realtime(kind, spec, tmp_path):
    """One injected fault in real time; again (at most twice more) if the host faulted
    before the fault acted: a pause of the machine, not the path under test."""
    plan = spec if isinstance(spec, Plan) else Plan((spec,))
    for attempt in range(3):
        folder = tmp_path / str(attempt)
        folder.mkdir()
        row = run_one(_config(realtime=True), kind, plan, T_S, folder)
        if row["frames_affected"] or row["fault"] is None:
            return row
    return row


@pytest.mark.parametrize(("kind", "spec", "cause"), [
    ("range", f"range:stringpot@{T_S}", "host"),
    ("corrupt", f"corrupt@{T_S}x6", "host"),
    ("freeze", f"freeze:accel@{T_S}", "host"),
    ("disconnect", f"disconnect@{T_S}", "watchdog"),  # the host's null never arrives
])
def test_an_injected_fault_ends_safe_with_a_readable_log(tmp_path, kind, spec, cause):
    _check_ended_safe(_run(kind, spec, tmp_path), kind, cause)


def _check_ended_safe(row, kind, cause) -> None:
    assert row["frames_affected"] > 0, row["fault"]  # it acted before any other fault
    assert row["fault"] is not None and re.search(KINDS[kind][1], row["fault"]), row
    assert row["as_expected"]  # detected after it acted, and named
    assert row["safe_in_fault_tick"] is True
    assert row["board_disarm_cause"] == cause
    assert row["log_complete"] and row["log_messages"] > 0  # readable to its end
    assert row["commands_out_of_range"] == 0 and row["commands_past_stroke"] == 0


def test_isolated_bad_frames_are_ridden_out(tmp_path):
    row = _run("isolated", f"corrupt@{T_S}x1", tmp_path)
    assert row["frames_affected"] == 1
    assert row["fault"] is None and row["as_expected"] and row["log_complete"]


def test_a_killed_log_writer_ends_safe_on_the_board_and_the_log_recovers(tmp_path):
    """The writer dies mid-run: the log cannot hold the safe command, so the board's
    record shows it: its first disarm after detection came from the host, at once."""
    row = _run("writer-kill", Plan(host="writer-kill"), tmp_path)
    assert row["frames_affected"] == 1, row["fault"]
    assert row["fault"].startswith("the log writer died (exit code -9)")
    # The board's first disarm after the fault was the host's null COMMAND (how soon is
    # the campaign's figure, not a test's: a busy machine delays the board's process).
    assert row["board_disarm_cause"] == "host"
    assert row["board_arms_after_fault"] == 0
    assert not row["log_complete"] and row["log_recovered"]


def test_a_board_with_another_dac_scale_is_never_commanded(tmp_path):
    row = _run("dac-mismatch", Plan(dac=(1.0, 16)), tmp_path)
    assert row["refused_at_start"] and row["as_expected"]
    assert "±1 V in 16 bits" in row["fault"] and "0.1x as large" in row["fault"]
    assert row["board_commands"] == 0 and row["safe_in_fault_tick"] is True


def test_a_board_clock_wrap_mid_run_is_ridden_out(tmp_path):
    row = _run("clock-wrap", f"wrap@{T_S}", tmp_path)
    assert row["frames_affected"] > 0 and row["fault"] is None, row["fault"]
    assert row["hops_after_injection"] >= 1 and row["as_expected"]


# --- the campaign's own mode: a real-time host, a free-running board --------------------


@pytest.mark.realtime
@pytest.mark.parametrize(("kind", "spec", "cause"), [
    ("range", f"range:stringpot@{T_S}", "host"),
    ("disconnect", f"disconnect@{T_S}", "watchdog"),
])
def test_in_real_time_an_injected_fault_is_found_within_its_limit(tmp_path, kind, spec,
                                                                   cause):
    """The wall-clock behaviour lockstep cannot show: found this soon after it acted (a
    sensor check at once, a lost link within the link timeout), on a machine that keeps
    a 1 kHz loop's deadlines."""
    row = _run_realtime(kind, spec, tmp_path)
    _check_ended_safe(row, kind, cause)
    assert 0 <= row["detection_delay_ms"] < 400
