"""``hopper-rt bench sim``.

``sim``: how much faster than real time the ``sim`` backend runs in lockstep (a hopping
leg under the fidelity harness's controller: read, control, write every tick), against a
baseline measured in the same run: bare ``mj_step`` of the same compiled model, as many
steps per tick, no hydraulics, sensors or Python of ours. The ratio is our overhead.

A second baseline, when the project is a git checkout: the same hopping run with truth on
the code before issue 16 (``PRIOR_REV``, :mod:`hopper_rt.bench.prior`), so the speed-up
of the lean per-tick records is measured on this machine in this run.

``sim-fidelity`` is :mod:`hopper_rt.bench.sim_fidelity`.
"""

from __future__ import annotations

import contextlib
import time

from hopper_rt.bench import BenchResult
from hopper_rt.bench.prior import PriorProcess, prior_code

TICKS = 5000  # 5 s of sim time at 1 kHz
PRIOR_REV = "d8e0817"  # main before issue 16's lean per-tick records

# On the prior code, a line "TICKS" a run: answers one hopping run's seconds, with truth.
_PRIOR = """
import sys
from hopper_rt.bench.sim import _hopping_run
from hopper_rt.config import load_config
cfg = load_config()
for line in sys.stdin:
    print(_hopping_run(cfg, int(line), True), flush=True)
"""


def _hopping_run(cfg, ticks: int, with_truth: bool) -> float:
    from drivers.sim.backend import SimBackend
    from drivers.sim.fidelity import FixedCommandHopper

    sim = SimBackend(cfg, drop_height_m=0.05)
    ctrl = FixedCommandHopper(cfg, 4.0)
    with sim:
        start = time.perf_counter()
        for _ in range(ticks):
            sim.write(ctrl.command(sim.read()))
            if with_truth:
                sim.truth()
        return time.perf_counter() - start


def _bare_run(cfg, ticks: int) -> float:
    import mujoco

    from drivers.sim.model import build_model

    m = build_model(cfg)
    d = mujoco.MjData(m)
    steps = round(1.0 / cfg.loop.rate_hz / m.opt.timestep)
    start = time.perf_counter()
    for _ in range(ticks):
        for _ in range(steps):
            mujoco.mj_step(m, d)
    return time.perf_counter() - start


def bench_sim(repeat: int) -> BenchResult:
    from hopper_rt.config import load_config

    cfg = load_config()
    sim_s = ticks_s = TICKS / cfg.loop.rate_hz
    ours = min(_hopping_run(cfg, TICKS, False) for _ in range(repeat))
    bare = min(_bare_run(cfg, TICKS) for _ in range(repeat))
    with prior_code(PRIOR_REV) as (tree, why), contextlib.ExitStack() as stack:
        prior = None if tree is None else stack.enter_context(PriorProcess(tree, _PRIOR))
        ours_truth = prior_truth = float("inf")
        for _ in range(repeat):  # interleaved: the machine's speed drifts
            ours_truth = min(ours_truth, _hopping_run(cfg, TICKS, True))
            if prior is not None:
                prior_truth = min(prior_truth, float(prior.ask(str(TICKS))))
    figures = {
        "realtime_factor": sim_s / ours,
        "realtime_factor_with_truth": sim_s / ours_truth,
        "bare_mujoco_realtime_factor": ticks_s / bare,
        "overhead_ratio": ours / bare,
        "us_per_tick": ours / TICKS * 1e6,
        "bare_us_per_tick": bare / TICKS * 1e6,
    }
    if prior is not None:
        figures["prior_code_realtime_factor_with_truth"] = sim_s / prior_truth
        figures["speedup_with_truth_over_prior"] = prior_truth / ours_truth
    return BenchResult(
        name="sim",
        figures=figures,
        notes=([why] if tree is None else []) + [
            f"{TICKS} ticks ({sim_s:g} s of sim time) of hopping at V_c = 4 V in lockstep: "
            "read, the fidelity harness's controller, write (2 physics steps a tick)",
            "with_truth: also reading the full ground truth every tick, as logging does",
            "bare: mj_step of the same model, same steps per tick, nothing else",
            f"prior code: commit {PRIOR_REV} (before issue 16), the same run with truth",
            f"best of {repeat} runs each",
        ],
    )
