"""``hopper-rt bench tracking``: both hop laws against their demands on the sim, side by side.

Every run is ``run --fast --hops 60`` (lockstep, deterministic), the same for each law:

- ``random``: ``--demand random:0.38:0.57``, seeds 1-10 (the seeds the model law's knobs
  were chosen on); ``validate``: seeds 11-20 and ``fresh``: seeds 31-40 (never tuned on);
- ``wide``: ``random:0.36:0.60`` (seeds 1-5), demands past the envelope, scored against
  what was asked;
- ``hard_constant``: 0.472 s; ``soft_constant``: 0.55 s on soft ground;
- ``ground``: soft ground from hop 20, hard again from hop 40, with a constant 0.472 s
  demand and with random demands (seed 1); recovery is counted from hops 19 and 39, the
  first whose touchdowns are on the new ground; ``soft_to_hard``: soft, hard from hop 30
  (seeds 31-35); ``soft_hard_alternating``: soft, hard, soft, hard from hops 15, 30, 45
  (seeds 31-35);
- ``belt``: the belt at 0.37 and at 0.71 m/s, ``random:0.42:0.52`` (seed 1);
  ``belt_stopping``: 0.71 m/s, stopped at hop 30; ``belt_rising``: 0, 0.37 from hop 20,
  0.71 from hop 40;
- ``alternating``: 0.42 and 0.52 s on alternate hops;
- ``noise``: the sim's sensor noise times 3 (``random:0.38:0.57``, seed 1);
- ``narrow``: ``random:0.42:0.52`` (seed 1).

Scored by one law-independent scorecard (:func:`hopper_rt.metrics.tracking`, as ``run
--json`` scores): the headline is the RMS over all hops from hop 5 against the demand
asked; a step is met within one (two) hops when the first (the first or second) hop at
the new demand is within 10 ms; whether it was reachable in one hop is judged by the fixed
yardstick (:class:`hopper_rt.yardstick.Yardstick`), the same for both laws, the law's own
verdict beside it. Per law: mean and worst RMS over all hops, over the non-saturated hops
(secondary) and over the hops neither saturated nor prepared; the largest error; steps
met within one hop (of all, of the yardstick's reachable ones, of those the law judged
feasible), within two hops; saturated and prepared hops; model refusals; hops until the
error is back under 10 ms after each ground change (first time / for good). Also the
paper law with Eq. 21's adaptation switched the other way from the config (seeds 1-10),
so its effect is measured.

Baseline, measured in the same run: the paper law; ``*_model_over_paper`` are ratios.
Runs go to worker processes (spawned; one per CPU).
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
from pathlib import Path

from hopper_rt.bench import BenchResult, fan_out, instrument_figures, instrument_row, model_losses

SOFT_AT, HARD_AT = 20, 40
HOPS = 60
TUNE_SEEDS = tuple(range(1, 11))
VALIDATE_SEEDS = tuple(range(11, 21))
FRESH_SEEDS = tuple(range(31, 41))
LAWS = ("model", "paper")
ALTERNATING = "alternating"  # a demand file written by the worker: 0.42 / 0.52 s by turns


def _scenarios() -> list[tuple[str, str, int, dict]]:
    """``(scenario, demand, seed, extra)`` for every run of one law."""
    ground = {"events": (f"{SOFT_AT}:ground=soft", f"{HARD_AT}:ground=hard")}
    wide = "random:0.38:0.57"
    out = [("random", wide, s, {}) for s in TUNE_SEEDS]
    out += [("validate", wide, s, {}) for s in VALIDATE_SEEDS]
    out += [("fresh", wide, s, {}) for s in FRESH_SEEDS]
    out += [("wide", "random:0.36:0.60", s, {}) for s in range(1, 6)]
    out += [("hard_constant", "0.472", 1, {}),
            ("soft_constant", "0.55", 1, {"ground": "soft"}),
            ("ground_constant", "0.472", 1, ground),
            ("ground_random", wide, 1, ground)]
    out += [("soft_to_hard", wide, s, {"ground": "soft", "events": ("30:ground=hard",)})
            for s in range(31, 36)]
    out += [("soft_hard_alternating", wide, s, {
        "ground": "soft", "events": ("15:ground=hard", "30:ground=soft", "45:ground=hard")})
        for s in range(31, 36)]
    out += [("belt_0.37", "random:0.42:0.52", 1, {"belt": 0.37}),
            ("belt_0.71", "random:0.42:0.52", 1, {"belt": 0.71}),
            ("belt_stopping", "random:0.42:0.52", 1, {"belt": 0.71, "events": ("30:belt=0",)}),
            ("belt_rising", "random:0.42:0.52", 1,
             {"events": ("20:belt=0.37", "40:belt=0.71")}),
            ("alternating", ALTERNATING, 1, {}),
            ("noise_x3", wide, 1, {"noise": 3.0}),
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
        if demand == ALTERNATING:
            demand = str(Path(tmp) / "alternating.csv")
            Path(demand).write_text("period_s\n" + "".join(
                ("0.42\n", "0.52\n")[i % 2] for i in range(HOPS + 10)))
        s = execute(cfg, RunOptions(
            driver="sim", fast=True, print_hops=False, hops=HOPS, demand=demand, seed=seed,
            events=events, treadmill_speed_m_s=extra.get("belt"), ground=extra.get("ground"),
            log_path=Path(tmp) / "run.mcap"))
    t = s.tracking
    out = {"law": law, "scenario": scenario, "seed": seed, "fault": s.fault,
           "model_refusals": s.loop.model_refusals,
           "longest_refusal_hops": s.loop.longest_refusal_hops, **dataclasses.asdict(t),
           **instrument_row(s.instrument)}
    if scenario.startswith("ground_"):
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
    reachable = sum(r["steps_reachable"] for r in rows)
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
        "steps_reachable": float(reachable),
        "reachable_steps_one_hop_fraction":
            sum(r["steps_reachable_within_one_hop"] for r in rows) / reachable
            if reachable else math.nan,
        "clipped_hops": float(sum(r["clipped_hops"] for r in rows)),
        "model_refusals": float(sum(r["model_refusals"] for r in rows)),
        "longest_refusal_hops": float(max(r["longest_refusal_hops"] for r in rows)),
        "steps_prepared": float(sum(r["steps_prepared"] for r in rows)),
        "steps_prepared_met": float(sum(r["steps_prepared_met"] for r in rows)),
        "saturated_hops": float(sum(r["saturated_hops"] for r in rows)),
        "prepared_hops": float(sum(r["prepared_hops"] for r in rows)),
        "faults": float(sum(r["fault"] is not None for r in rows)),
        **instrument_figures(rows),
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
    for name in ("random", "validate", "fresh"):
        for key in (f"{name}_rms_unsat_mean_ms", f"{name}_rms_all_mean_ms"):
            figures[f"{key}_model_over_paper"] = (figures[f"model_{key}"]
                                                   / figures[f"paper_{key}"])
    worse = model_losses(rows, "scenario")
    figures["runs_model_worse_than_paper"] = float(len(worse))
    figures["runs_compared"] = float(len(_scenarios()))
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
            "true_*: the sim's truth (hopper_rt.instrument): the RMS over all hops with "
            "periods contact to contact, the touchdown lag (declared - contact) and the "
            "share of touchdowns within 1.5 ms",
            "runs where the model law's RMS over all hops is above the paper law's: "
            + (", ".join(worse) or "none"),
        ],
    )
