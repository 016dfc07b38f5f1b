"""The adaptive height controller (Eqs. 14, 16-18) on models (a) and (b): Figs. 4-7."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hopper_rt.config import load_config
from hopper_rt.section3 import studies
from hopper_rt.section3.analytic import analytic_gains
from hopper_rt.section3.controller import HeightController

CFG = load_config().paper
HOPS = CFG.hops
SEEDS = range(5)


@pytest.fixture(scope="module")
def fig6():
    return studies.fig6(CFG, HOPS)


@pytest.fixture(scope="module")
def fig7():
    return studies.fig7(CFG, CFG.seed, HOPS)


# --- The controller object ----------------------------------------------------------------


def test_controller_applies_eq_14():
    ctrl = HeightController(k1=0.7, k2=2.5)
    q = ctrl.command(0.09, 0.16)
    assert q == pytest.approx(0.7 * 0.3 + 2.5 * (0.4 - 0.3), rel=1e-12)


def test_adaptive_controller_needs_two_hops_before_it_adapts():
    ctrl = HeightController(k1=1.5, k2=3.0, adaptive=True)
    for h in (0.15, 0.10):
        ctrl.command(h, 0.12)
        assert ctrl.last_update is None
        assert (ctrl.k1, ctrl.k2) == (1.5, 3.0)
    ctrl.command(0.13, 0.12)
    assert ctrl.last_update is not None
    assert ctrl.last_update.reason == "updated"
    assert (ctrl.k1, ctrl.k2) != (1.5, 3.0)


# --- Figs. 4-5: random demands on model (a) ------------------------------------------------


def test_fig5_converges_from_poor_gains_seed_1():
    data = studies.fig5(CFG, 1, HOPS)
    assert (data["hops"][0]["k1"], data["hops"][0]["k2"]) == (1.5, 3.0)
    errors = studies.relative_errors(data["hops"], from_hop=4)
    assert len(errors) == HOPS - 3
    assert max(errors) < 0.05  # measured: 3.3 % (hop 5)
    # The poor start shows: hop 1 misses by far more.
    assert studies.relative_errors(data["hops"], from_hop=1)[0] > 0.5


@pytest.mark.parametrize("seed", SEEDS)
def test_fig5_mean_error_is_small_for_every_seed(seed):
    errors = studies.relative_errors(studies.fig5(CFG, seed, HOPS)["hops"], CFG.error_from_hop)
    assert np.mean(errors) < 0.025  # measured: 1.0 % to 1.7 % over seeds 0-4


@pytest.mark.parametrize("seed", SEEDS)
def test_adaptive_gains_beat_fixed_analytic_gains(seed):
    adaptive = studies.relative_errors(studies.fig5(CFG, seed, HOPS)["hops"], CFG.error_from_hop)
    fixed = studies.relative_errors(studies.fig4(CFG, seed, HOPS)["hops"], CFG.error_from_hop)
    # measured: adaptive 1.0-1.7 %, fixed 3.8-4.7 %; ratio at most 0.43
    assert np.mean(adaptive) < 0.5 * np.mean(fixed)


def test_fig4_uses_the_analytic_gains_throughout():
    gains = analytic_gains(CFG.massless.zeta, CFG.g_m_s2)
    hops = studies.fig4(CFG, CFG.seed, HOPS)["hops"]
    assert {(h["k1"], h["k2"]) for h in hops} == {(gains.k_a, gains.k_b)}


def test_constant_demand_stops_adapting_massless():
    gains = analytic_gains(CFG.massless.zeta, CFG.g_m_s2)
    ctrl = HeightController(k1=1.5, k2=3.0, adaptive=True, rho_min=CFG.rho_min,
                            k2_min=CFG.k2_min_fraction * gains.k_b)
    hops = studies.run_massless(CFG, [0.1] * 15, ctrl)
    tail = hops[8:-1]  # measured: |rho| <= 0.01 from hop 6
    assert all(h["update"] == "rho" and abs(h["rho"]) <= CFG.rho_min for h in tail)
    assert len({(h["k1"], h["k2"]) for h in tail}) == 1
    assert hops[-1]["height"] == pytest.approx(0.1, rel=1e-3)


# --- Figs. 6-7: model (b) with a soft-ground interval -------------------------------------


def test_fig6_constant_demand_gains_freeze_on_hard_ground(fig6):
    tail = fig6["hops"][-8:-1]  # hops 23-29, hard ground long after the change back
    assert all(h["update"] == "rho" and abs(h["rho"]) <= CFG.rho_min for h in tail)
    assert len({(h["k1"], h["k2"]) for h in tail}) == 1
    assert fig6["hops"][-1]["height"] == pytest.approx(CFG.fig6.demand_m, rel=0.01)


@pytest.mark.parametrize("which", ["soft_after_hop", "hard_after_hop"])
def test_fig6_reconverges_after_each_ground_change(fig6, which):
    change = getattr(CFG.fig6, which)
    # The stance after apex `change` is the first on the new ground.
    assert fig6["hops"][change]["ground"] != fig6["hops"][change - 1]["ground"]
    k = studies.reconvergence(fig6["hops"], change, CFG.reconverge_tolerance)
    assert k is not None
    assert 1 <= k <= 3  # measured: 2 and 2; k >= 1: the change does disturb the height


@pytest.mark.parametrize("which", ["soft_after_hop", "hard_after_hop"])
def test_fig7_reconverges_after_each_ground_change(fig7, which):
    change = getattr(CFG.fig7, which)
    # The stance after apex `change` is the first on the new ground.
    assert fig7["hops"][change]["ground"] != fig7["hops"][change - 1]["ground"]
    k = studies.reconvergence(fig7["hops"], change, CFG.reconverge_tolerance)
    assert k is not None
    assert 1 <= k <= 3  # measured: 1 and 3


def test_fig7_tracks_random_demands_before_the_ground_change(fig7):
    errors = [
        abs(h["height"] - h["demand"]) / h["demand"]
        for h in fig7["hops"]
        if h["demand"] is not None and CFG.error_from_hop <= h["n"] <= CFG.fig7.soft_after_hop
    ]
    assert np.mean(errors) < 0.06  # measured: 5.1 % over hops 3-12 (27 % at hop 8)
    assert all(math.isfinite(h["k1"]) and h["k2"] > 0 for h in fig7["hops"])


def test_last_hop_reports_no_gain_update():
    hops = studies.fig5(load_config().paper, 1, 8)["hops"]
    assert hops[-1]["q"] is None
    assert hops[-1]["rho"] is None and hops[-1]["update"] is None
    assert hops[-2]["update"] is not None
