"""The fault campaign's path end to end, a few faults (``hopper-rt bench faults`` runs 224).

Each case forks a free-running board emulator with one injected fault, runs
``run --driver serial`` in real time against it, and checks what the campaign checks: the
host names the fault, the safe command is logged in the tick that found it, the board
applied a disarm, the log is complete, and no command left the DAC range or pushed past a
stroke limit. The link limits are the emulator profile's (configs/profiles/emulator.toml),
loosened further (see _config), so that a scheduler pause of this shared VM is not taken
for the injected fault; the rules themselves have exact tests in test_serial_link.py.
"""

from __future__ import annotations

import dataclasses
import re

import pytest

pytest.importorskip("serial")

from hopper_rt.bench.faults import KINDS, emulator_config, run_one

T_S = 0.9  # board time of the injection: hopping by then


def _config():
    # The emulator profile, and a stale age as long as its link timeout: a scheduler pause
    # of this VM (tens of ms, now and then more) must not be taken for the injected fault.
    cfg = emulator_config()
    link = dataclasses.replace(cfg.serial, stale_age_s=cfg.serial.link_timeout_s)
    return dataclasses.replace(cfg, serial=link)


def _run(kind, spec, tmp_path):
    """One injected fault; again (at most twice more) if the host faulted before the
    fault acted: a VM pause, not the path under test."""
    for attempt in range(3):
        folder = tmp_path / str(attempt)
        folder.mkdir()
        row = run_one(_config(), kind, spec, T_S, folder)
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
    row = _run(kind, spec, tmp_path)
    assert row["frames_affected"] > 0, row["fault"]  # it acted before any other fault
    assert row["fault"] is not None and re.search(KINDS[kind][1], row["fault"]), row
    assert row["as_expected"]
    assert row["safe_in_fault_tick"] is True
    assert row["board_disarm_cause"] == cause
    assert row["log_complete"] and row["log_messages"] > 0  # readable to its end
    assert row["commands_out_of_range"] == 0 and row["commands_past_stroke"] == 0
    assert 0 <= row["detection_delay_ms"] < 400


def test_isolated_bad_frames_are_ridden_out(tmp_path):
    row = _run("isolated", f"corrupt@{T_S}x1", tmp_path)
    assert row["frames_affected"] == 1
    assert row["fault"] is None and row["as_expected"] and row["log_complete"]
