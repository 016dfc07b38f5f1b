"""``hopper-rt bench robustness``: every hop law on rigs that differ from the one it was
tuned on.

The controllers' defaults (Eq. 20's lookup, the model law's prior fitted by ``calibrate``
on the nominal sim, the gains) stay as shipped; the rig changes
(:mod:`drivers.sim.variants`: foot damping and stiffness ±30 %, bulk modulus ±50 %,
supply 120 and 180 bar, beam flex, single-rod cylinders, a tilting hip, 3x sensor
noise, a ringing accelerometer). Each (variant, law) is ``run --fast --hops 60 --demand
random:0.38:0.57`` on seeds 1-3 and 34 (the seed whose demands faulted the model
law on the -30 % foot before issue 24), scored as ``run --json`` scores (hops from hop 5).

Per variant: how far the rig is from nominal (the steady period a constant 3.5 V gives,
against the nominal's), and per law the mean RMS period error over the non-saturated
hops and over all hops, the largest error, the saturated hops and the runs that faulted.
Baseline, in the same run: the nominal rig; ``*_over_nominal`` are ratios.
Runs go to worker processes (spawned; one per CPU).
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
from pathlib import Path

from hopper_rt.bench import BenchResult, fan_out, instrument_figures, instrument_row, model_losses

LAWS = ("model", "paper")
SEEDS = (1, 2, 3, 34)  # 34: random demands that faulted the softer foot (issue 24)
HOPS = 60
DEMAND = "random:0.38:0.57"
PROBE_V = 3.5


def _config(variant_name: str, law: str | None = None):
    from drivers.sim.variants import variant
    from hopper_rt.config import load_config, with_overrides

    cfg = variant(variant_name).config(load_config())
    return cfg if law is None else with_overrides(cfg, {"controller.hop.law": law})


def _run(job: tuple[str, str, int]) -> dict:
    """One lockstep run (worker entry point): its tracking figures."""
    from hopper_rt.run import RunOptions, execute

    name, law, seed = job
    with tempfile.TemporaryDirectory() as tmp:
        s = execute(_config(name, law), RunOptions(
            driver="sim", fast=True, print_hops=False, hops=HOPS, demand=DEMAND, seed=seed,
            log_path=Path(tmp) / "run.mcap"))
    return {"variant": name, "law": law, "seed": seed, "fault": s.fault, "hops": s.hops,
            "model_refusals": s.loop.model_refusals,
            "longest_refusal_hops": s.loop.longest_refusal_hops,
            **dataclasses.asdict(s.tracking), **instrument_row(s.instrument)}


def _probe(name: str) -> dict:
    """The steady period at a constant 3.5 V on this variant (worker entry point)."""
    from drivers.sim.fidelity import hop_at

    return {"variant": name, "period_s": hop_at(_config(name), PROBE_V).period_s}


def _mean(xs) -> float:
    xs = [x for x in xs if math.isfinite(x)]
    return math.fsum(xs) / len(xs) if xs else math.nan


def _law_figures(rows: list[dict]) -> dict[str, float]:
    return {
        "rms_unsat_ms": 1e3 * _mean(r["rms_error_unsaturated_s"] for r in rows),
        "rms_all_ms": 1e3 * _mean(r["rms_error_s"] for r in rows),
        "max_error_ms": 1e3 * max(r["max_error_s"] for r in rows),
        "saturated_hops": float(sum(r["saturated_hops"] for r in rows)),
        "faults": float(sum(r["fault"] is not None for r in rows)),
        "model_refusals": float(sum(r["model_refusals"] for r in rows)),
        "longest_refusal_hops": float(max(r["longest_refusal_hops"] for r in rows)),
        **instrument_figures(rows),
    }


def _table_row(v, probe_s: float, nominal_s: float, per_law: dict[str, dict]) -> dict:
    row = {"variant": v.name, "what": v.description,
           "T at 3.5 V": f"{probe_s:.3f} s ({1e3 * (probe_s - nominal_s):+.0f} ms)"}
    for law in LAWS:
        f = per_law[law]
        faults = f" ({f['faults']:.0f} faulted)" if f["faults"] else ""
        row[f"{law}: RMS unsat / all, ms"] = (f"{f['rms_unsat_ms']:.1f} / "
                                               f"{f['rms_all_ms']:.1f}{faults}")
        row[f"{law}: max ms, sat."] = f"{f['max_error_ms']:.0f}, {f['saturated_hops']:.0f}"
        row[f"{law}: on true contacts ms, lag ms"] = (
            f"{f['true_rms_all_mean_ms']:.1f}, {f['lag_min_ms']:+.1f}..{f['lag_max_ms']:+.1f}")
    f = per_law["model"]
    row["model: refusals, longest run"] = (f"{f['model_refusals']:.0f}, "
                                           f"{f['longest_refusal_hops']:.0f}")
    return row


def bench_robustness(repeat: int) -> BenchResult:
    """See the module docstring (``repeat`` is ignored: the runs are deterministic)."""
    from drivers.sim.variants import VARIANTS

    names = [v.name for v in VARIANTS]
    jobs = [(n, law, seed) for n in names for law in LAWS for seed in SEEDS]
    with fan_out(len(jobs)) as pool:
        probes = {p["variant"]: p["period_s"] for p in pool.map(_probe, names)}
        rows = pool.map(_run, jobs)
    figures: dict[str, float] = {}
    table = []
    per = {n: {law: _law_figures([r for r in rows if r["variant"] == n and r["law"] == law])
               for law in LAWS} for n in names}
    for v in VARIANTS:
        figures[f"{v.name}_period_at_{PROBE_V:g}V_s"] = probes[v.name]
        for law in LAWS:
            for key, value in per[v.name][law].items():
                figures[f"{v.name}_{law}_{key}"] = value
            figures[f"{v.name}_{law}_rms_unsat_over_nominal"] = (
                per[v.name][law]["rms_unsat_ms"] / per["nominal"][law]["rms_unsat_ms"])
        table.append(_table_row(v, probes[v.name], probes["nominal"], per[v.name]))
    worse = model_losses(rows, "variant")
    figures["runs_model_worse_than_paper"] = float(len(worse))
    figures["runs_compared"] = float(len(names) * len(SEEDS))
    return BenchResult(
        name="robustness", figures=figures, table=table,
        notes=[f"each (variant, law): run --fast --hops {HOPS} --demand {DEMAND}, seeds "
               f"{', '.join(map(str, SEEDS))}; the shipped controller config, tuned on the nominal "
               "sim; RMS over hops 5.. (unsat: hops whose stance command did not saturate)",
               f"T at {PROBE_V:g} V: the steady period a constant {PROBE_V:g} V gives on the "
               "variant (drivers.sim.fidelity.hop_at), against the nominal's",
               f"sat.: saturated hops over the {len(SEEDS)} runs",
               "runs where the model law's RMS over all hops is above the paper law's: "
               + (", ".join(worse) or "none")],
    )
