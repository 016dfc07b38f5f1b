"""``hopper-rt bench sim``.

``sim``: how much faster than real time the ``sim`` backend runs in lockstep (a hopping
leg under the fidelity harness's controller: read, control, write every tick), against a
baseline measured in the same run: bare ``mj_step`` of the same compiled model, as many
steps per tick, no hydraulics, sensors or Python of ours. The ratio is our overhead.

``sim-fidelity`` is :mod:`hopper_rt.bench.sim_fidelity`.
"""

from __future__ import annotations

import time

from hopper_rt.bench import BenchResult

TICKS = 5000  # 5 s of sim time at 1 kHz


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
    ours_truth = min(_hopping_run(cfg, TICKS, True) for _ in range(repeat))
    bare = min(_bare_run(cfg, TICKS) for _ in range(repeat))
    return BenchResult(
        name="sim",
        figures={
            "realtime_factor": sim_s / ours,
            "realtime_factor_with_truth": sim_s / ours_truth,
            "bare_mujoco_realtime_factor": ticks_s / bare,
            "overhead_ratio": ours / bare,
            "us_per_tick": ours / TICKS * 1e6,
            "bare_us_per_tick": bare / TICKS * 1e6,
        },
        notes=[
            f"{TICKS} ticks ({sim_s:g} s of sim time) of hopping at V_c = 4 V in lockstep: "
            "read, the fidelity harness's controller, write (2 physics steps a tick)",
            "with_truth: also reading the full ground truth every tick, as logging does",
            "bare: mj_step of the same model, same steps per tick, nothing else",
            f"best of {repeat} runs each",
        ],
    )
