"""``hopper-rt bench tracking``: how well ``hopper-rt run`` tracks demands on the sim.

Two lockstep runs (deterministic, so ``--repeat`` does not matter):

- ``run --fast --hops 60 --demand random:0.38:0.57 --seed 1``: RMS and max period error
  over the non-saturated hops from hop 5, and the fraction of demand steps met within one
  hop (error under 10 ms);
- a constant 0.472 s demand with the ground turning soft at hop 20 and hard again at
  hop 40: hops until the period error is back under 10 ms after each change.

Baseline, measured in the same run: the same random demands with the feed-forward alone
(K_P = K_I = 0, no adaptation), so the feedback's share of the tracking is visible.
"""

from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path

from hopper_rt.bench import BenchResult
from hopper_rt.demand import parse_event
from hopper_rt.metrics import hops_to_recover

SOFT_AT, HARD_AT = 20, 40


def _execute(cfg, tmp: str, name: str, **options):
    from hopper_rt.run import RunOptions, execute

    return execute(cfg, RunOptions(driver="sim", fast=True, print_hops=False,
                                   log_path=Path(tmp) / f"{name}.mcap", **options))


def _feedforward_only(cfg):
    hop = dataclasses.replace(cfg.controller.hop, kp_v_per_s=0.0, ki_v_per_s=0.0,
                              adapt_kp=False, kp_min_v_per_s=0.0)
    return dataclasses.replace(cfg, controller=dataclasses.replace(cfg.controller, hop=hop))


def bench_tracking(repeat: int) -> BenchResult:
    """See the module docstring."""
    from hopper_rt.config import load_config

    cfg = load_config()
    with tempfile.TemporaryDirectory() as tmp:
        rnd = _execute(cfg, tmp, "random", hops=60, demand="random:0.38:0.57", seed=1)
        ff = _execute(_feedforward_only(cfg), tmp, "ff", hops=60, demand="random:0.38:0.57",
                      seed=1)
        events = (parse_event(f"{SOFT_AT}:ground=soft"), parse_event(f"{HARD_AT}:ground=hard"))
        ground = _execute(cfg, tmp, "ground", hops=60, demand="0.472", seed=1, events=events)
    t, f = rnd.tracking, ff.tracking
    hops = ground.loop.hop_records
    figures = {
        "random_rms_error_unsaturated_ms": 1e3 * t.rms_error_unsaturated_s,
        "random_max_error_unsaturated_ms": 1e3 * t.max_error_unsaturated_s,
        "random_rms_error_all_ms": 1e3 * t.rms_error_s,
        "random_saturated_hops": float(t.saturated_hops),
        "random_scored_hops": float(t.hops),
        "random_steps": float(t.steps),
        "random_step_fraction_within_one_hop": t.step_fraction,
        "feedforward_only_rms_error_unsaturated_ms": 1e3 * f.rms_error_unsaturated_s,
        "feedback_over_feedforward_rms_ratio": t.rms_error_unsaturated_s
        / f.rms_error_unsaturated_s,
        "ground_hops_back_under_10ms_to_soft": float(
            hops_to_recover(hops, SOFT_AT, HARD_AT, for_good=False)),
        "ground_hops_back_under_10ms_to_hard": float(
            hops_to_recover(hops, HARD_AT, for_good=False)),
        "ground_hops_under_10ms_for_good_to_soft": float(hops_to_recover(hops, SOFT_AT,
                                                                         HARD_AT)),
        "ground_hops_under_10ms_for_good_to_hard": float(hops_to_recover(hops, HARD_AT)),
        "ground_rms_error_ms": 1e3 * ground.tracking.rms_error_s,
    }
    return BenchResult(
        name="tracking",
        figures=figures,
        notes=[
            "random: run --fast --hops 60 --demand random:0.38:0.57 --seed 1; errors over "
            "non-saturated hops from hop 5; a step is met within one hop when the first hop "
            "at the new demand is within 10 ms",
            "feedforward_only: the same demands with K_P = K_I = 0 and no adaptation",
            f"ground: demand 0.472 s, soft from hop {SOFT_AT}, hard from hop {HARD_AT}; "
            "hops from the change until the error is first back under 10 ms, and until it "
            "stays under 10 ms (to the next change or the end)",
        ],
    )

