"""``hopper-rt bench sim`` and ``hopper-rt bench sim-fidelity``.

``sim``: how much faster than real time the ``sim`` backend runs in lockstep (a hopping
leg under the fidelity harness's controller: read, control, write every tick), against a
baseline measured in the same run: bare ``mj_step`` of the same compiled model, as many
steps per tick, no hydraulics, sensors or Python of ours. The ratio is our overhead.

``sim-fidelity``: the figures by which the sim is judged against the paper's rig.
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


def _eq20(period_s: float) -> float:
    t = period_s
    return 437.12 * t**3 - 517.4 * t**2 + 210.08 * t - 26.36


def bench_sim_fidelity(repeat: int) -> BenchResult:
    """The fidelity figures (deterministic, so ``repeat`` is not used)."""
    from drivers.sim import fidelity
    from hopper_rt.config import load_config

    cfg = load_config()
    figures: dict[str, float] = {}
    for ground in ("hard", "soft"):
        drop = fidelity.passive_drop(cfg, ground)
        for i, s in enumerate(drop.stance_s[:3]):
            figures[f"drop_{ground}_stance{i + 1}_s"] = s
    for supply in (7e6, None):
        run = fidelity.cylinder_speed(cfg, "knee", 10.0, supply_pa=supply)
        tag = "70bar" if supply else "160bar"
        figures[f"knee_no_load_speed_{tag}_m_s"] = run.speed_m_s
        figures[f"knee_overtravel_{tag}_mm"] = 1e3 * (run.max_extension_m - run.stroke_m)
    for ground in ("hard", "soft"):
        for v_c in (3.0, 4.0, 5.0, 6.0, 7.0):
            p = fidelity.hop_at(cfg, v_c, ground)
            key = f"map_{ground}_{v_c:g}V"
            figures[f"{key}_period_s"] = p.period_s
            figures[f"{key}_height_m"] = p.height_m
            figures[f"{key}_contact_s"] = p.contact_s
            figures[f"{key}_minus_eq20_V"] = v_c - _eq20(p.period_s)
    return BenchResult(
        name="sim-fidelity",
        figures=figures,
        notes=[
            "drop: valves armed at null, dropped from 0.15 m; stance = foot contact time",
            "knee no-load speed: full valve opening, gravity off, leg in the air",
            "map: a constant stance command V_c held; steady period, hop height and contact "
            "time after 15 hops; *_minus_eq20_V = V_c - f_ss(period) of Eq. 20",
        ],
    )
