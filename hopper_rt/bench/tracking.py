"""``hopper-rt bench tracking``: both hop laws against their demands on the sim, side by side.

Every run is ``run --fast --hops 60`` (lockstep, deterministic), the same for each law:

- ``random``: ``--demand random:0.38:0.57``, seeds 1-10 (the seeds the model law's knobs
  were chosen on);
- ``validate``: the same on seeds 11-20 (never tuned on);
- ``ground``: soft ground from hop 20, hard again from hop 40, with a constant 0.472 s
  demand and with random demands (seed 1); recovery is counted from hops 19 and 39, the
  first whose touchdowns are on the new ground;
- ``belt``: the belt at 0.37 and at 0.71 m/s, ``random:0.42:0.52`` (seed 1);
- ``noise``: the sim's sensor noise times 3 (``random:0.38:0.57``, seed 1);
- ``narrow``: ``random:0.42:0.52`` (seed 1).

Scored as ``run --json`` scores: hops from hop 5; a step is met within one (two) hops
when the first (the first or second) hop at the new demand is within 10 ms. Per law: mean
and worst RMS over the non-saturated hops, over the hops neither saturated nor prepared by
the preview, and over all hops; the largest error; steps met within one hop (of all, and
of those the law judged feasible in one hop), within two hops; saturated and prepared
hops; hops until the error is back under 10 ms after each ground change (first time / for
good). Also the paper law with Eq. 21's adaptation switched the other way from the config
(seeds 1-10), so its effect is measured.

Baseline, measured in the same run: the paper law; ``*_model_over_paper`` are ratios.
Runs go to worker processes (spawned; one per CPU).
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
from pathlib import Path

from hopper_rt.bench import BenchResult, fan_out

SOFT_AT, HARD_AT = 20, 40
HOPS = 60
TUNE_SEEDS = tuple(range(1, 11))
VALIDATE_SEEDS = tuple(range(11, 21))
LAWS = ("model", "paper")


def _scenarios() -> list[tuple[str, str, int, dict]]:
    """``(scenario, demand, seed, extra)`` for every run of one law."""
    ground = {"events": (f"{SOFT_AT}:ground=soft", f"{HARD_AT}:ground=hard")}
    out = [("random", "random:0.38:0.57", s, {}) for s in TUNE_SEEDS]
    out += [("validate", "random:0.38:0.57", s, {}) for s in VALIDATE_SEEDS]
    out += [("ground_constant", "0.472", 1, ground),
            ("ground_random", "random:0.38:0.57", 1, ground),
            ("belt_0.37", "random:0.42:0.52", 1, {"belt": 0.37}),
            ("belt_0.71", "random:0.42:0.52", 1, {"belt": 0.71}),
            ("noise_x3", "random:0.38:0.57", 1, {"noise": 3.0}),
            ("narrow", "random:0.42:0.52", 1, {})]
    return out


def _config(law: str, extra: dict):
    from hopper_rt.config import load_config

    cfg = load_config()
    c = cfg.controller
    hop = dataclasses.replace(c.hop, law=law)
    if extra.get("flip_adapt"):
        hop = dataclasses.replace(hop, adapt_kp=not hop.adapt_kp)
    cfg = dataclasses.replace(cfg, controller=dataclasses.replace(c, hop=hop))
    if "noise" in extra:
        n = cfg.sim.noise
        noise = dataclasses.replace(n, stringpot_v=n.stringpot_v * extra["noise"],
                                    accel_m_s2=n.accel_m_s2 * extra["noise"])
        cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, noise=noise))
    return cfg


def _one(job: tuple) -> dict:
    """One lockstep run (worker entry point): its tracking figures."""
    from hopper_rt.demand import parse_event
    from hopper_rt.metrics import hops_to_recover
    from hopper_rt.run import RunOptions, execute

    law, scenario, demand, seed, extra = job
    cfg = _config(law, extra)
    events = tuple(parse_event(e) for e in extra.get("events", ()))
    with tempfile.TemporaryDirectory() as tmp:
        s = execute(cfg, RunOptions(
            driver="sim", fast=True, print_hops=False, hops=HOPS, demand=demand, seed=seed,
            events=events, treadmill_speed_m_s=extra.get("belt"),
            log_path=Path(tmp) / "run.mcap"))
    t = s.tracking
    out = {"law": law, "scenario": scenario, "seed": seed, "fault": s.fault,
           **dataclasses.asdict(t)}
    if events:
        # An event for hop n changes the ground in the flight before touchdown n, so hop
        # n - 1 is the first whose period (it ends with that touchdown) the change touches.
        hops, soft, hard = s.loop.hop_records, SOFT_AT - 1, HARD_AT - 1
        out |= {"to_soft_first": hops_to_recover(hops, soft, hard, for_good=False),
                "to_soft_for_good": hops_to_recover(hops, soft, hard),
                "to_hard_first": hops_to_recover(hops, hard, for_good=False),
                "to_hard_for_good": hops_to_recover(hops, hard)}
    return out


def _mean(xs) -> float:
    xs = list(xs)
    return math.fsum(xs) / len(xs) if xs else math.nan


def _group(rows: list[dict], prefix: str) -> dict[str, float]:
    """The figures of one law over several runs of one scenario."""
    ms = 1e3
    steps = sum(r["steps"] for r in rows)
    infeasible = sum(r["steps_infeasible"] for r in rows)
    out = {
        "rms_unsat_mean_ms": ms * _mean(r["rms_error_unsaturated_s"] for r in rows),
        "rms_unsat_worst_ms": ms * max(r["rms_error_unsaturated_s"] for r in rows),
        "rms_unconstrained_mean_ms": ms * _mean(r["rms_error_unconstrained_s"] for r in rows),
        "rms_unconstrained_worst_ms": ms * max(r["rms_error_unconstrained_s"] for r in rows),
        "rms_all_mean_ms": ms * _mean(r["rms_error_s"] for r in rows),
        "rms_all_worst_ms": ms * max(r["rms_error_s"] for r in rows),
        "max_error_ms": ms * max(r["max_error_s"] for r in rows),
        "steps": float(steps),
        "steps_one_hop_fraction": sum(r["steps_within_one_hop"] for r in rows) / steps
        if steps else math.nan,
        "steps_infeasible": float(infeasible),
        "feasible_steps_one_hop_fraction":
            sum(r["steps_feasible_within_one_hop"] for r in rows) / (steps - infeasible)
            if steps > infeasible else math.nan,
        "steps_two_hops_fraction": sum(r["steps_within_two_hops"] for r in rows) / steps
        if steps else math.nan,
        "steps_prepared": float(sum(r["steps_prepared"] for r in rows)),
        "steps_prepared_met": float(sum(r["steps_prepared_met"] for r in rows)),
        "saturated_hops": float(sum(r["saturated_hops"] for r in rows)),
        "prepared_hops": float(sum(r["prepared_hops"] for r in rows)),
        "faults": float(sum(r["fault"] is not None for r in rows)),
    }
    for key in ("to_soft_first", "to_soft_for_good", "to_hard_first", "to_hard_for_good"):
        if key in rows[0]:
            out[f"hops_back_under_10ms_{key}"] = float(max(r[key] for r in rows))
    return {f"{prefix}_{k}": v for k, v in out.items()}


def bench_tracking(repeat: int) -> BenchResult:
    """See the module docstring (``repeat`` is ignored: the runs are deterministic)."""
    jobs = [(law, name, demand, seed, extra) for law in LAWS
            for name, demand, seed, extra in _scenarios()]
    jobs += [("paper", "random_eq21_flipped", "random:0.38:0.57", s, {"flip_adapt": True})
             for s in TUNE_SEEDS]
    with fan_out(len(jobs)) as pool:
        rows = pool.map(_one, jobs)
    figures: dict[str, float] = {}
    names = list(dict.fromkeys(s[0] for s in _scenarios()))
    for law in LAWS:
        for name in names:
            group = [r for r in rows if r["law"] == law and r["scenario"] == name]
            figures |= _group(group, f"{law}_{name}")
    figures |= _group([r for r in rows if r["scenario"] == "random_eq21_flipped"],
                      "paper_random_eq21_flipped")
    for key in ("random_rms_unsat_mean_ms", "random_rms_all_mean_ms",
                "validate_rms_unsat_mean_ms", "validate_rms_all_mean_ms"):
        figures[f"{key}_model_over_paper"] = figures[f"model_{key}"] / figures[f"paper_{key}"]
    from hopper_rt.config import load_config

    adapt = load_config().controller.hop.adapt_kp
    return BenchResult(
        name="tracking",
        figures=figures,
        notes=[
            "every run: run --fast --hops 60; random = random:0.38:0.57 seeds 1-10 (tuned "
            "on), validate = seeds 11-20 (not tuned on); ground_* soft from hop 20, hard "
            "from hop 40 (0.472 s, and random, seed 1); belt_* random:0.42:0.52 on the belt; "
            "noise_x3 sensor noise x3; narrow random:0.42:0.52",
            "unsat: non-saturated hops; unconstrained: neither saturated nor prepared by "
            "the preview; all: every hop from hop 5; a step is met when the first hop at "
            "the new demand (two hops: the first or second) is within 10 ms; feasible: the "
            "steps the law judged it could meet in one hop",
            f"paper_random_eq21_flipped: the paper law with Eq. 21 "
            f"{'off' if adapt else 'on'} (the config has it {'on' if adapt else 'off'})",
            "hops_back_under_10ms_*: hops until the error is back under 10 ms (first time / "
            "for good), counted from the first hop the ground change touches (the hop "
            "before the event's: its touchdown is on the new ground); 0: no hop missed",
        ],
    )
