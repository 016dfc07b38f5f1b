"""``hopper-rt bench touchdown``: the touchdown instant against the sim's truth, on every
rig variant, both hop laws.

Every figure of a run rests on the touchdown the controller declares (the period runs
touchdown to touchdown; the model law reads the touchdown speed there). On the sim the
contact instant is known (:mod:`hopper_rt.instrument`: where the true foot height crossed
the surface before the foot force's first sample). Each case is ``run --fast --hops 60
--demand random:0.38:0.57`` on seeds 1-3, per hop law: the rig variants of ``bench
robustness`` (:mod:`drivers.sim.variants`), soft ground, the foot ±20 %, the sensor noise
×2, the belt at 0.71 m/s (``random:0.42:0.52``, the belt's demands in ``bench
tracking``) and the belt started at hop 40 (0 -> 0.6 m/s).

Per case: the lag (declared - contact; median, min, max), the share within 1.5 ms, the
touchdowns missed and made up, and the RMS period error over all hops from hop 5 as
declared and on the true contacts. Baseline, in the same run: the paper's detector
(``controller.phase.detector = "threshold"`` at 15 m/s², every log's before 2026-12-24) on
the nominal rig; ``on_time_gain_over_threshold`` is the difference of the shares within
1.5 ms (a ratio has no meaning against the baseline's 0).
Runs go to worker processes (spawned; one per CPU).
"""

from __future__ import annotations

import math

from hopper_rt.bench import BenchResult, fan_out

LAWS = ("model", "paper")
SEEDS = (1, 2, 3)
HOPS = 60
DEMAND = "random:0.38:0.57"
BELT_DEMAND = "random:0.42:0.52"
THRESHOLD = {"controller.phase.detector": "threshold",
             "controller.phase.touchdown_accel_m_s2": 15.0}


def _cases() -> list[tuple[str, str, dict, dict]]:
    """``(case, variant, overrides, run options)`` for every case of one law and seed."""
    from drivers.sim.variants import VARIANTS
    from hopper_rt.config import load_config

    foot = load_config().rig.foot.stiffness_n_m
    noise = load_config().sim.noise
    out = [(v.name, v.name, {}, {}) for v in VARIANTS]
    out += [("threshold-15 (baseline)", "nominal", THRESHOLD, {}),
            ("soft ground", "nominal", {}, {"ground": "soft"}),
            ("foot stiffness -20 %", "nominal", {"rig.foot.stiffness_n_m": 0.8 * foot}, {}),
            ("foot stiffness +20 %", "nominal", {"rig.foot.stiffness_n_m": 1.2 * foot}, {}),
            ("sensor noise x2", "nominal", {"sim.noise.accel_m_s2": 2 * noise.accel_m_s2,
                                            "sim.noise.stringpot_v": 2 * noise.stringpot_v}, {}),
            ("belt 0.71 m/s", "nominal", {}, {"treadmill_speed_m_s": 0.71,
                                              "demand": BELT_DEMAND}),
            ("belt 0 -> 0.6 m/s at hop 40", "nominal", {}, {"events": ("40:belt=0.6",)})]
    return out


def _run(job: tuple[str, str, dict, dict, str, int]) -> dict:
    """One lockstep run (worker entry point): its instrument and tracking figures."""
    from drivers.sim.variants import variant
    from hopper_rt.config import load_config, with_overrides
    from hopper_rt.demand import parse_event
    from hopper_rt.run import RunOptions, execute

    case, name, overrides, options, law, seed = job
    cfg = with_overrides(variant(name).config(load_config()),
                         {**overrides, "controller.hop.law": law})
    opts = dict(options)
    events = tuple(parse_event(e) for e in opts.pop("events", ()))
    s = execute(cfg, RunOptions(driver="sim", fast=True, print_hops=False, hops=HOPS,
                                demand=opts.pop("demand", DEMAND), seed=seed, events=events,
                                log=False, **opts))
    i = s.instrument
    return {"case": case, "law": law, "seed": seed, "fault": s.fault,
            "touchdowns": i.touchdowns, "missed": i.missed, "made_up": i.made_up,
            "on_time": i.on_time * i.touchdowns, "lag_median_s": i.lag_median_s,
            "lag_min_s": i.lag_min_s, "lag_max_s": i.lag_max_s,
            "rms_s": s.tracking.rms_error_s, "rms_true_s": i.rms_true_error_s}


def _mean(xs) -> float:
    xs = [x for x in xs if math.isfinite(x)]
    return math.fsum(xs) / len(xs) if xs else math.nan


def _figures(rows: list[dict]) -> dict[str, float]:
    touchdowns = sum(r["touchdowns"] for r in rows)
    return {
        "touchdowns": float(touchdowns),
        "on_time": sum(r["on_time"] for r in rows) / touchdowns if touchdowns else math.nan,
        "missed": float(sum(r["missed"] for r in rows)),
        "made_up": float(sum(r["made_up"] for r in rows)),
        "lag_median_ms": 1e3 * sorted(r["lag_median_s"] for r in rows)[len(rows) // 2],
        "lag_min_ms": 1e3 * min(r["lag_min_s"] for r in rows),
        "lag_max_ms": 1e3 * max(r["lag_max_s"] for r in rows),
        "rms_ms": 1e3 * _mean(r["rms_s"] for r in rows),
        "rms_true_ms": 1e3 * _mean(r["rms_true_s"] for r in rows),
        "faults": float(sum(r["fault"] is not None for r in rows)),
    }


def _row(case: str, per_law: dict[str, dict]) -> dict[str, str]:
    row = {"case": case}
    for law in LAWS:
        f = per_law[law]
        faults = f", {f['faults']:.0f} faulted" if f["faults"] else ""
        row[f"{law}: lag median [min, max], ms"] = (
            f"{f['lag_median_ms']:+.1f} [{f['lag_min_ms']:+.1f}, {f['lag_max_ms']:+.1f}]")
        row[f"{law}: within 1.5 ms, missed, made up"] = (
            f"{100 * f['on_time']:.1f} % of {f['touchdowns']:.0f}, {f['missed']:.0f}, "
            f"{f['made_up']:.0f}{faults}")
        row[f"{law}: RMS declared / true, ms"] = f"{f['rms_ms']:.2f} / {f['rms_true_ms']:.2f}"
    return row


def bench_touchdown(repeat: int) -> BenchResult:
    """See the module docstring (``repeat`` is ignored: the runs are deterministic)."""
    cases = _cases()
    jobs = [(*c, law, seed) for c in cases for law in LAWS for seed in SEEDS]
    with fan_out(len(jobs)) as pool:
        rows = pool.map(_run, jobs)
    figures: dict[str, float] = {}
    table = []
    for case, *_ in cases:
        per = {law: _figures([r for r in rows if r["case"] == case and r["law"] == law])
               for law in LAWS}
        key = case.split(" (")[0].replace(" ", "_")
        for law in LAWS:
            for k, v in per[law].items():
                figures[f"{key}_{law}_{k}"] = v
        table.append(_row(case, per))
    onset = [r for r in rows if not r["case"].startswith("threshold")]
    base = [r for r in rows if r["case"].startswith("threshold")]
    all_onset, all_base = _figures(onset), _figures(base)
    figures["all_cases_on_time"] = all_onset["on_time"]
    figures["all_cases_missed"] = all_onset["missed"]
    figures["all_cases_made_up"] = all_onset["made_up"]
    figures["threshold_on_time"] = all_base["on_time"]
    # The baseline's share can be 0 (it was, on the sim): the gain is a difference.
    figures["on_time_gain_over_threshold"] = all_onset["on_time"] - all_base["on_time"]
    return BenchResult(
        name="touchdown", figures=figures, table=table,
        notes=[f"each (case, law): run --fast --hops {HOPS} --demand {DEMAND} (the belt at "
               f"0.71 m/s: {BELT_DEMAND}), seeds {', '.join(map(str, SEEDS))}; lag: the "
               "declared touchdown less the true contact (the sim's foot height crossing the "
               "surface); RMS over all hops from hop 5, periods as declared / contact to "
               "contact",
               "baseline: the paper's detector (the threshold crossing at 15 m/s^2) on the "
               "nominal rig; every other case runs the shipped detector",
               f"all cases: {100 * all_onset['on_time']:.2f} % of "
               f"{all_onset['touchdowns']:.0f} touchdowns within 1.5 ms, "
               f"{all_onset['missed']:.0f} missed, {all_onset['made_up']:.0f} made up"],
    )
