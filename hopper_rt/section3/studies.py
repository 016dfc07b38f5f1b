"""The Section 3 studies behind Figs. 3-7, as data.

Each ``figN`` function takes the resolved :class:`~hopper_rt.config.schema.PaperConfig`
(and a progress callback) and returns a JSON-ready dict; :mod:`.figures` draws them and
:mod:`hopper_rt.cli.paper` writes and summarises them. JSON contract for Figs. 4-7::

    {"figure": 4, "model": "massless" | "compliant", "params": {...},
     "hops": [{"n": 0, "height": h0, "demand": null, "q": q0, "k1": ..., "k2": ...,
               "ground": "hard"}, ...]}

``height`` is the apex height reached at hop n, ``demand`` the height asked for hop n,
``q`` the actuator speed of the stance after apex n, ``k1``/``k2`` the gains behind it and
``ground`` the ground of that stance.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict

import numpy as np

from hopper_rt.config.schema import GroundChangeConfig, PaperConfig
from hopper_rt.section3 import compliant, massless
from hopper_rt.section3.analytic import analytic_gains, height_from_speed, liftoff_speed
from hopper_rt.section3.controller import HeightController

Progress = Callable[[int], None]  # called with the number of hops just done


def _no_progress(_: int) -> None:
    pass


def massless_params(cfg: PaperConfig) -> massless.MasslessParams:
    m = cfg.massless
    return massless.MasslessParams(g=cfg.g_m_s2, zeta=m.zeta, omega_n=m.omega_n_rad_s)


def compliant_params(cfg: PaperConfig) -> compliant.CompliantParams:
    c = cfg.compliant
    return compliant.CompliantParams(
        g=cfg.g_m_s2, body_mass=c.body_mass_kg, foot_mass=c.foot_mass_kg,
        k=c.k_n_m, c=c.c_n_s_m, retract_speed=c.retract_speed_m_s,
    )


def ground(cfg: PaperConfig, name: str) -> compliant.Ground:
    g = getattr(cfg.ground, name)
    return compliant.Ground(f0=g.f0_n, delta0=g.delta0_m, c_gr=g.c_gr_n_s_m)


def random_demands(cfg: PaperConfig, seed: int, hops: int) -> list[float]:
    """Demanded heights for hops 1..``hops``, uniform in the configured range (m)."""
    rng = np.random.default_rng(seed)
    return rng.uniform(cfg.demand_min_m, cfg.demand_max_m, hops).tolist()


def ground_schedule(change: GroundChangeConfig | None, hops: int) -> list[str]:
    """Ground of the stance after each apex 0..hops-1."""
    if change is None:
        return ["hard"] * hops
    return [
        "soft" if change.soft_after_hop <= n < change.hard_after_hop else "hard"
        for n in range(hops)
    ]


def _record(n, height, demand, q, ctrl: HeightController, ground_name: str) -> dict:
    # The last apex has no stance after it, so no identification ran there.
    update = ctrl.last_update if q is not None else None
    return {
        "n": n, "height": height, "demand": demand, "q": q,
        "k1": ctrl.k1, "k2": ctrl.k2, "ground": ground_name,
        "rho": None if update is None else update.rho,
        "update": None if update is None else update.reason,
    }


def _controller(cfg: PaperConfig, k1: float, k2: float, k2_ref: float, adaptive: bool):
    return HeightController(
        k1=k1, k2=k2, adaptive=adaptive, rho_min=cfg.rho_min,
        k2_min=cfg.k2_min_fraction * k2_ref,
    )


def run_massless(cfg: PaperConfig, demands: list[float], ctrl: HeightController,
                 progress: Progress = _no_progress) -> list[dict]:
    """Hop model (a) through ``demands`` (heights for hops 1..N) under ``ctrl``."""
    p = massless_params(cfg)
    height, hops = cfg.massless.h0_m, []
    for n, demand in enumerate([None, *demands]):
        if n == len(demands):
            hops.append(_record(n, height, demand, None, ctrl, "hard"))
            break
        q = ctrl.command(height, demands[n])
        hops.append(_record(n, height, demand, q, ctrl, "hard"))
        height = massless.hop(height, q, p).apex_height_m
        progress(1)
    return hops


def run_compliant(cfg: PaperConfig, demands: list[float], ctrl: HeightController,
                  grounds: list[str], progress: Progress = _no_progress) -> list[dict]:
    """Hop model (b) through ``demands`` with the ground of each stance from ``grounds``."""
    p = compliant_params(cfg)
    tol = compliant.Tolerances(rtol=cfg.compliant.rtol, atol=cfg.compliant.atol)
    state = compliant.initial_state(cfg.compliant.h0_m)
    state, height = compliant.fall_to_touchdown(state, p, ground(cfg, grounds[0]), tol)
    hops = []
    for n, demand in enumerate([None, *demands]):
        if n == len(demands):
            hops.append(_record(n, height, demand, None, ctrl, grounds[n - 1]))
            break
        q = ctrl.command(height, demands[n])
        hops.append(_record(n, height, demand, q, ctrl, grounds[n]))
        state, hop = compliant.hop_from_touchdown(state, q, p, ground(cfg, grounds[n]), tol)
        height = hop.apex_height_m
        progress(1)
    return hops


def _massless_json(cfg: PaperConfig, figure: int, hops: list[dict], extra: dict) -> dict:
    m = cfg.massless
    params = {"g": cfg.g_m_s2, "zeta": m.zeta, "omega_n": m.omega_n_rad_s, "h0": m.h0_m,
              **asdict(m), **extra}
    return {"figure": figure, "model": "massless", "params": params, "hops": hops}


def fig3(cfg: PaperConfig, progress: Progress = _no_progress) -> dict:
    """Return map: next apex height against the previous one, Eq. 6 against model (a)."""
    p = massless_params(cfg)
    c_r = analytic_gains(p.zeta, p.g).c_r
    heights = np.linspace(cfg.fig3.height_min_m, cfg.fig3.height_max_m, cfg.fig3.points)
    curves = []
    for q in cfg.fig3.q_m_s:
        analytic = [
            height_from_speed(liftoff_speed(math.sqrt(2 * p.g * h), q, c_r), p.g)
            for h in heights
        ]
        simulated = [massless.hop(float(h), q, p).apex_height_m for h in heights]
        curves.append({"q": q, "analytic": analytic, "simulated": simulated})
        progress(1)
    params = {"g": p.g, "zeta": p.zeta, "omega_n": p.omega_n, "c_r": c_r}
    return {"figure": 3, "model": "massless", "params": params,
            "previous_height": heights.tolist(), "curves": curves}


def fig4(cfg: PaperConfig, seed: int, hops: int, progress: Progress = _no_progress) -> dict:
    """Random demands, fixed analytic gains K_a, K_b (the paper rounds to 0.70, 2.56)."""
    gains = analytic_gains(cfg.massless.zeta, cfg.g_m_s2)
    ctrl = _controller(cfg, gains.k_a, gains.k_b, gains.k_b, adaptive=False)
    records = run_massless(cfg, random_demands(cfg, seed, hops), ctrl, progress)
    return _massless_json(cfg, 4, records, {"seed": seed, "adaptive": False})


def fig5(cfg: PaperConfig, seed: int, hops: int, progress: Progress = _no_progress) -> dict:
    """Random demands, adaptive gains from the poor start of Fig. 5."""
    gains = analytic_gains(cfg.massless.zeta, cfg.g_m_s2)
    ctrl = _controller(cfg, cfg.fig5.k1_initial, cfg.fig5.k2_initial, gains.k_b, adaptive=True)
    records = run_massless(cfg, random_demands(cfg, seed, hops), ctrl, progress)
    extra = {"seed": seed, "adaptive": True, "rho_min": cfg.rho_min,
             "k2_min": ctrl.k2_min, **asdict(cfg.fig5)}
    return _massless_json(cfg, 5, records, extra)


def _compliant_json(cfg: PaperConfig, figure: int, change: GroundChangeConfig, hops: list,
                    extra: dict) -> dict:
    p = compliant_params(cfg)
    params = {
        "g": cfg.g_m_s2, "zeta": p.zeta, "omega_n": math.sqrt(p.k / p.body_mass),
        "h0": cfg.compliant.h0_m, **asdict(cfg.compliant),
        "ground": {"hard": asdict(cfg.ground.hard), "soft": asdict(cfg.ground.soft)},
        "soft_after_hop": change.soft_after_hop, "hard_after_hop": change.hard_after_hop,
        "rho_min": cfg.rho_min, **extra,
    }
    return {"figure": figure, "model": "compliant", "params": params, "hops": hops}


def _compliant_controller(cfg: PaperConfig) -> HeightController:
    """Adaptive, starting from the analytic gains of model (b)'s own damping ratio."""
    gains = analytic_gains(compliant_params(cfg).zeta, cfg.g_m_s2)
    return _controller(cfg, gains.k_a, gains.k_b, gains.k_b, adaptive=True)


def fig6(cfg: PaperConfig, hops: int, progress: Progress = _no_progress) -> dict:
    """Constant demand on model (b); soft ground for a while."""
    ctrl = _compliant_controller(cfg)
    k_a, k_b = ctrl.k1, ctrl.k2
    grounds = ground_schedule(cfg.fig6, hops)
    records = run_compliant(cfg, [cfg.fig6.demand_m] * hops, ctrl, grounds, progress)
    extra = {"demand_m": cfg.fig6.demand_m, "k1_initial": k_a, "k2_initial": k_b}
    return _compliant_json(cfg, 6, cfg.fig6, records, extra)


def fig7(cfg: PaperConfig, seed: int, hops: int, progress: Progress = _no_progress) -> dict:
    """Random demands on model (b); soft ground for a while."""
    ctrl = _compliant_controller(cfg)
    k_a, k_b = ctrl.k1, ctrl.k2
    grounds = ground_schedule(cfg.fig7, hops)
    records = run_compliant(cfg, random_demands(cfg, seed, hops), ctrl, grounds, progress)
    extra = {"seed": seed, "k1_initial": k_a, "k2_initial": k_b}
    return _compliant_json(cfg, 7, cfg.fig7, records, extra)


# --- Summary metrics -----------------------------------------------------------------


def relative_errors(hops: list[dict], from_hop: int) -> list[float]:
    """``|h_n - h_d(n)| / h_d(n)`` for the hops ``n >= from_hop`` that had a demand."""
    return [
        abs(h["height"] - h["demand"]) / h["demand"]
        for h in hops
        if h["demand"] is not None and h["n"] >= from_hop
    ]


def reconvergence(hops: list[dict], change_after_hop: int, tolerance: float) -> int | None:
    """Hops outside ``tolerance`` after a ground change before the error is back inside.

    The change after hop ``c`` first shows in hop ``c + 1``. Returns 0 when hop ``c + 1``
    is already within tolerance, ``k`` when hops ``c+1 .. c+k`` are outside and hop
    ``c+k+1`` is inside, and ``None`` when the run ends before it is back.
    """
    for h in hops:
        if h["n"] <= change_after_hop or h["demand"] is None:
            continue
        if abs(h["height"] - h["demand"]) / h["demand"] < tolerance:
            return h["n"] - change_after_hop - 1
    return None


def fig3_errors(data: dict) -> list[float]:
    """Relative error of Eq. 6's prediction against model (a), over all curves."""
    return [
        abs(a - s) / s
        for c in data["curves"]
        for a, s in zip(c["analytic"], c["simulated"], strict=True)
    ]
