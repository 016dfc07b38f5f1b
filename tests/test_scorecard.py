"""The law-independent scorecard (issue 24): every hop scored against the demand asked,
and demand steps judged reachable by a fixed yardstick, not by the law being graded."""

from __future__ import annotations

import math

import pytest

from hopper_rt.metrics import tracking
from hopper_rt.records import HopRecord
from hopper_rt.yardstick import Yardstick

G = 9.81
CONTACT_S = 0.13  # the sim's feet are down 0.12-0.13 s a hop


def _steady_speed(period_s: float) -> float:
    """Downward touchdown speed of a steady ballistic hop of this period, m/s."""
    return 0.5 * G * (period_s - CONTACT_S)


def _records(demands, periods, speeds, *, clip=(0.38, 0.57), reachable=True):
    """Hop records as a law would write them: record k launches hop k at its (clipped)
    demand and scores hop k - 1's period."""
    out = []
    for k, (asked, speed) in enumerate(zip(demands, speeds, strict=True)):
        launched = min(max(asked, clip[0]), clip[1])
        before = out[-1].next_demand_s if out else math.nan
        period = periods[k - 1] if k else math.nan
        out.append(HopRecord(
            hop=k, touchdown_s=float(k), period_s=period, demand_s=before,
            error_s=before - period, next_demand_s=launched, v_c=5.0, ff_v=5.0, p_v=0.0,
            i_v=0.0, offset_v=0.0, kp_v_per_s=0.0, ki_v_per_s=0.0, saturated=False,
            demand_clipped=launched != asked, touchdown_speed_m_s=speed,
            reachable=reachable))
    return out


def test_the_yardstick_judges_by_the_nominal_map_and_the_command_limits():
    y = Yardstick.nominal()
    # From the steady touchdown speed of a 0.47 s hop, 0.45-0.50 s are one command away;
    # 0.30 s and 0.75 s are outside anything -1.5..10 V gives (Fig. 12's map: 0.38-0.57 s).
    s = _steady_speed(0.47)
    assert y.reachable(0.45, s) and y.reachable(0.50, s)
    assert not y.reachable(0.30, s) and not y.reachable(0.75, s)
    # A fast touchdown lengthens the hop at any command: a short demand gets out of reach.
    assert y.reachable(0.42, _steady_speed(0.42))
    assert not y.reachable(0.40, _steady_speed(0.57) + 0.6)


def test_hops_are_scored_against_the_demand_asked_not_the_clipped_one():
    n = 12
    demands = [0.47] * 6 + [0.62] * 6  # 0.62 s is past the envelope: launched at 0.57 s
    periods = [0.47] * 6 + [0.57] * 6  # the law meets what it launched, exactly
    records = _records(demands, periods, [_steady_speed(0.47)] * n)
    own = tracking(records, skip=1)
    asked = tracking(records, skip=1, asked=lambda k: demands[k])
    assert own.rms_error_s == 0.0 and own.clipped_hops == 0
    # Hops 6-10 are scored (record 11 scores hop 10): 5 hops 50 ms short of what was asked.
    assert asked.clipped_hops == 5
    assert asked.max_error_s == pytest.approx(0.05, abs=1e-12)
    assert asked.rms_error_s == pytest.approx(math.sqrt(5 * 0.05**2 / 10), abs=1e-12)


def test_the_yardstick_not_the_law_says_which_steps_were_reachable():
    demands = [0.47] * 6 + [0.50] * 3 + [0.30] * 3  # one step in reach, one out of it
    periods = [0.47] * 6 + [0.50] * 3 + [0.38] * 3
    speeds = [_steady_speed(0.47)] * 12
    modest = _records(demands, periods, speeds, reachable=True)
    boastful = _records(demands, periods, speeds, reachable=False)  # "nothing was reachable"
    y = Yardstick.nominal()
    a = tracking(modest, skip=1, asked=lambda k: demands[k], yardstick=y)
    b = tracking(boastful, skip=1, asked=lambda k: demands[k], yardstick=y)
    assert a.steps == b.steps == 2
    assert (a.steps_reachable, a.steps_reachable_within_one_hop) == (1, 1)
    assert (b.steps_reachable, b.steps_reachable_within_one_hop) == (1, 1)
    assert a.reachable_step_fraction == b.reachable_step_fraction == 1.0
    # The law's own verdict differs, and is still reported beside it.
    assert a.steps_infeasible == 0 and b.steps_infeasible == 2


def test_the_benches_count_a_run_the_model_law_lost_or_faulted_in():
    from hopper_rt.bench import model_losses

    def row(law, name, seed, rms, fault=None):
        return {"law": law, "scenario": name, "seed": seed, "rms_error_s": rms,
                "fault": fault}

    rows = [row("paper", "a", 1, 0.010), row("model", "a", 1, 0.010),  # a tie: not lost
            row("paper", "a", 2, 0.010), row("model", "a", 2, 0.011),
            row("paper", "b", 1, 0.020), row("model", "b", 1, 0.005, "sensor out of range"),
            row("paper", "c", 1, 0.020), row("model", "c", 1, math.nan)]  # nothing scored
    assert model_losses(rows, "scenario") == [
        "a/2 (11.0 vs 10.0 ms)", "b/1 (5.0 vs 20.0 ms, faulted)", "c/1 (nan vs 20.0 ms)"]
