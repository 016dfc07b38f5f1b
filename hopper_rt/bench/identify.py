"""``hopper-rt bench identify``: the sim made a twin of rigs whose parameters the fit is not
told, and checked on logs it was not fitted to.

Each rig of :data:`RIGS` is the nominal sim with some plant parameters changed. On it:

1. Five logs, each ``run --fast --duration 60``: the one identified (the model law,
   ``random:0.38:0.57``, seed 11), and four held out (seed 12, ``random:0.40:0.55``): the
   paper law's lookup alone (P and I gains 0), whose periods are the plant's answer to the
   lookup's ``V_c`` and so show a plant's difference undimmed, and the model law, as a user
   runs it; each recorded twice, with the shipped touchdown detector (dated at the onset)
   and with the paper's (:data:`THRESHOLD_TOUCHDOWN`, the crossing of 15 m/s², whose
   touchdowns flip by about 5 ms between any two plants: a floor near the 3 ms aim).
2. ``identify`` on the first log (two local workers), timed, against the time the sim took
   to record that log (the baseline of the same run).
3. ``replay --sim`` of each held-out log on the twin, on the nominal sim (every
   candidate at its prior) and on the rig itself 0.1 % away (the floor, :data:`NEAR_RIG`):
   the re-run's periods against the recording's, hop by hop.
4. ``calibrate --driver sim --speeds none`` on the twin and on the rig itself; the model
   law with each calibration (its lookup and its prior) on the rig, ``random:0.38:0.57``,
   60 hops, seeds 21-23: RMS period error over all hops against the demand asked.
"""

from __future__ import annotations

import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from hopper_rt.bench import BenchResult

#: The hidden rigs: name, what changed, and the config overrides that make it.
RIGS: tuple[tuple[str, str, dict[str, float]], ...] = (
    ("foot-soft", "foot stiffness x0.75", {"rig.foot.stiffness_n_m": 9750.0}),
    ("supply-135", "supply 135 bar", {"sim.hydraulics.supply_pa": 13.5e6}),
    ("oil-valve", "bulk modulus x0.6, valve gain x0.9",
     {"sim.hydraulics.bulk_modulus_pa": 0.6e9,
      "sim.hydraulics.valve.rated_flow_m3_s": 4.1667e-5 * 0.9}),
    ("combo", "foot stiffness x0.85, foot damping x1.2, supply 145 bar",
     {"rig.foot.stiffness_n_m": 11050.0, "rig.foot.damping_n_s_m": 92.4,
      "sim.hydraulics.supply_pa": 14.5e6}),
)
ID_DEMAND, ID_SEED = "random:0.38:0.57", 11
HELD_DEMAND, HELD_SEED = "random:0.40:0.55", 12
TRACK_SEEDS = (21, 22, 23)
#: The floor of the closed-loop comparison: the rig itself with its foot this much
#: stiffer, re-run on the held-out log: what the comparison cannot resolve (on a default
#: log any difference at all flips some touchdowns, see :data:`THRESHOLD_TOUCHDOWN`).
NEAR_RIG = 1.0e-3
#: The paper law's lookup alone: the held-out log whose periods are the plant's.
FEED_FORWARD = {"controller.hop.law": "paper", "controller.hop.kp_v_per_s": 0.0,
                "controller.hop.kp_min_v_per_s": 0.0,
                "controller.hop.ki_v_per_s": 0.0}
#: The paper's touchdown detector, for comparison: the crossing of 15 m/s² sits at the
#: height of the impact's first peak, so a touchdown is declared on that peak or about 5 ms
#: later on the second rise as the peak tops it or not; any plant difference at all flips
#: some hops' periods by ±5 ms, and a twin cannot be checked to 3 ms on such a log. The
#: shipped detector dates each touchdown at its onset (docs/controller.md, "Phases").
THRESHOLD_TOUCHDOWN = {"controller.phase.detector": "threshold",
                       "controller.phase.touchdown_accel_m_s2": 15.0}
#: The held-out logs: name, the overrides they are recorded with.
HELD_OUT = (("ff", FEED_FORWARD), ("model", {}),
            ("ff15", {**FEED_FORWARD, **THRESHOLD_TOUCHDOWN}), ("model15", THRESHOLD_TOUCHDOWN))


def _toml(overrides: dict, path: Path) -> Path:
    import tomli_w

    doc: dict = {}
    for key, value in overrides.items():
        *tables, name = key.split(".")
        table = doc
        for t in tables:
            table = table.setdefault(t, {})
        table[name] = value
    path.write_text(tomli_w.dumps(doc), encoding="utf-8")
    return path


def _record(cfg, log: Path, demand: str, seed: int) -> float:
    from hopper_rt.run import RunOptions, execute

    began = time.perf_counter()
    summary = execute(cfg, RunOptions(driver="sim", fast=True, print_hops=False,
                                      duration_s=60.0, demand=demand, seed=seed,
                                      log_path=log))
    if summary.fault:
        raise RuntimeError(f"recording {log.name}: {summary.fault}")
    return time.perf_counter() - began


def _open_loop_periods(log: Path, nominal, result, pool) -> dict[str, float]:
    """The held-out log's hops each restarted from the recording and driven by its
    commands (identify's segments), on the twin and on the nominal sim: RMS period error,
    s. No closed loop, so no drift: the plant alone."""
    import numpy as np

    from hopper_rt.identify import fit, procedure
    from hopper_rt.identify.parameters import CANDIDATES

    problem = procedure.build_problem([log], nominal, CANDIDATES, CANDIDATES,
                                      procedure.SEGMENTS_PER_LOG, 2)
    twin = np.array([p.parameter.z_of(p.value, p.prior) for p in result.params
                     if p.parameter in CANDIDATES])
    return {name: fit.errors_at(problem, pool, z)[0].rms["period_s"]
            for name, z in (("twin", twin), ("nominal", np.zeros(len(CANDIDATES))))}


def _calibrate(config: Path, out: Path) -> Path:
    subprocess.run([sys.executable, "-m", "hopper_rt", "calibrate", "--driver", "sim",
                    "--config", str(config), "--speeds", "none", "--jobs", "2",
                    "-o", str(out)], check=True, capture_output=True)
    return out


def _tracking_ms(cfg, calibration: Path, tmp: Path, name: str) -> float:
    from hopper_rt.calibration.file import apply_calibration
    from hopper_rt.run import RunOptions, execute

    cal = apply_calibration(cfg, calibration)
    errors = []
    for seed in TRACK_SEEDS:
        s = execute(cal, RunOptions(driver="sim", fast=True, print_hops=False, hops=60,
                                    demand=ID_DEMAND, seed=seed,
                                    log_path=tmp / f"{name}-{seed}.mcap"))
        errors.append(s.tracking.rms_error_s)
    return 1e3 * math.sqrt(math.fsum(e * e for e in errors) / len(errors))


def _one_rig(name: str, changes: dict, tmp: Path, figures: dict, table: list) -> None:
    from hopper_rt.config import load_config, with_overrides
    from hopper_rt.executor import open_executor
    from hopper_rt.identify import procedure, report
    from hopper_rt.identify.parameters import CANDIDATES
    from replay.whatif import whatif_on_sim

    nominal = load_config()
    rig = with_overrides(nominal, changes, source=f"bench rig {name}")
    logs = {k: tmp / f"{name}-{k}.mcap" for k in ("id", *(h for h, _ in HELD_OUT))}
    record_s = _record(rig, logs["id"], ID_DEMAND, ID_SEED)
    for held, overrides in HELD_OUT:
        _record(with_overrides(rig, overrides), logs[held], HELD_DEMAND, HELD_SEED)
    began = time.perf_counter()
    with open_executor(jobs=2) as pool:
        result = procedure.identify([logs["id"]], nominal, CANDIDATES, CANDIDATES, pool,
                                    jobs=2)
        identify_s = time.perf_counter() - began
        open_loop = _open_loop_periods(logs["ff"], nominal, result, pool)
    twin = tmp / f"{name}-twin.toml"
    report.write_twin(result, twin)
    prior = _toml({p.key: p.prior for p in result.params}, tmp / f"{name}-nominal.toml")
    key = name.replace("-", "_")
    figures[f"{key}_identify_s"] = identify_s
    figures[f"{key}_identify_over_recording"] = identify_s / record_s
    worst = 0.0
    for p in result.params:
        truth = changes.get(p.key, p.prior)
        err = p.value / truth - 1.0 if p.parameter.log_scale else p.value - truth
        figures[f"{key}_{p.parameter.name}_error"] = err
        if p.fixed is None:
            worst = max(worst, abs(err))
    figures[f"{key}_worst_identified_error"] = worst
    figures[f"{key}_ff_open_loop_twin_period_rms_ms"] = 1e3 * open_loop["twin"]
    figures[f"{key}_ff_open_loop_nominal_period_rms_ms"] = 1e3 * open_loop["nominal"]
    near = _toml({**changes, "rig.foot.stiffness_n_m":
                  rig.rig.foot.stiffness_n_m * (1.0 + NEAR_RIG)}, tmp / f"{name}-near.toml")
    for held, _ in HELD_OUT:
        for sim, overlay in (("twin", twin), ("nominal", prior), ("floor", near)):
            w = whatif_on_sim(logs[held], overlay)
            figures[f"{key}_{held}_{sim}_period_rms_ms"] = 1e3 * w.periods.rms_s
    cal_twin = _calibrate(twin, tmp / f"{name}-cal-twin.toml")
    cal_rig = _calibrate(_toml(changes, tmp / f"{name}-rig.toml"), tmp / f"{name}-cal-rig.toml")
    figures[f"{key}_track_twin_prior_ms"] = _tracking_ms(rig, cal_twin, tmp, f"{name}-tt")
    figures[f"{key}_track_rig_prior_ms"] = _tracking_ms(rig, cal_rig, tmp, f"{name}-tr")
    table.append(_row(name, changes, result, figures, key))


#: The table's closed-loop columns: held-out log, what it is.
CLOSED_LOOP_COLUMNS = (("ff", "feed-forward"), ("model", "model law"),
                       ("ff15", "feed-forward, the paper's detector"),
                       ("model15", "model law, the paper's detector"))


def _closed_loop(figures: dict, key: str, held: str) -> str:
    twin, nominal, floor = (figures[f"{key}_{held}_{sim}_period_rms_ms"]
                            for sim in ("twin", "nominal", "floor"))
    return f"{twin:.2f} / {nominal:.1f} ({floor:.2f})"


def _row(name: str, changes: dict, result, figures: dict, key: str) -> dict[str, str]:
    found = []
    for p in result.params:
        truth = changes.get(p.key, p.prior)
        mark = " (fixed)" if p.fixed else ""
        if p.key in changes or p.fixed is None:
            found.append(f"{p.parameter.name} {p.parameter.relative(p.value, p.prior)} "
                         f"(truth {p.parameter.relative(truth, p.prior)}){mark}")
    return {
        "rig": name,
        "identified (against the prior; fixed: left at it)": "; ".join(found),
        "worst identified error": f"{100 * figures[f'{key}_worst_identified_error']:.1f} %",
        **{f"held-out closed loop, {what}: twin / nominal (floor), ms RMS":
           _closed_loop(figures, key, held) for held, what in CLOSED_LOOP_COLUMNS},
        "held-out hops open loop: twin / nominal, ms RMS":
            f"{figures[f'{key}_ff_open_loop_twin_period_rms_ms']:.2f} / "
            f"{figures[f'{key}_ff_open_loop_nominal_period_rms_ms']:.1f}",
        "tracking with the prior from twin / rig, ms RMS":
            f"{figures[f'{key}_track_twin_prior_ms']:.2f} / "
            f"{figures[f'{key}_track_rig_prior_ms']:.2f}",
        "identify, s": f"{figures[f'{key}_identify_s']:.0f}",
    }


def bench_identify(repeat: int) -> BenchResult:
    """See the module docstring (deterministic: ``repeat`` is not used)."""
    from hopper_rt.identify import procedure

    figures: dict[str, float] = {}
    table: list[dict[str, str]] = []
    with tempfile.TemporaryDirectory(prefix="hopper-rt-bench-identify-") as tmp:
        for name, _what, changes in RIGS:
            _one_rig(name, changes, Path(tmp), figures, table)
    return BenchResult(
        name="identify", figures=figures, table=table,
        notes=[f"{name}: {what}" for name, what, _ in RIGS] + [
            f"identify: 60 s log, model law, {ID_DEMAND}, seed {ID_SEED}; all 8 candidates "
            "asked for, 2 local workers; *_identify_over_recording: its wall time over "
            "the time the sim took to record that log (the baseline)",
            f"held out: seed {HELD_SEED}, {HELD_DEMAND}, 60 s; ff = the paper law's lookup "
            "alone (P, I = 0), model = the model law, each with the shipped touchdown "
            "detector (dated at the onset) and with the paper's (ff15, model15: the "
            "crossing of 15 m/s², where some touchdowns flip to the impact's second rise "
            "between any two plants); period "
            "RMS = replay --sim on the twin or the nominal sim, hop by hop against the "
            "recording, hops 5..; floor: the same on the rig itself with its foot 0.1 % "
            "stiffer (what the comparison cannot resolve); "
            "open loop: the ff log's hops each restarted from the recording and driven by "
            f"its commands (identify's segments, {procedure.SEGMENTS_PER_LOG}), period RMS",
            f"tracking: calibrate --speeds none on the twin and on the rig; the model law "
            f"with each on the rig, {ID_DEMAND}, 60 hops, seeds "
            + ", ".join(map(str, TRACK_SEEDS)) + ", RMS over all hops",
        ])
