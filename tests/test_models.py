"""Models (a) and (b) against tight-tolerance references, energy, and Eq. 6 (Fig. 3)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hopper_rt.config import load_config
from hopper_rt.errors import ModelError
from hopper_rt.section3 import compliant, massless, studies
from hopper_rt.section3.analytic import restitution
from hopper_rt.section3.reference import compliant_reference_apexes, massless_reference_apexes

CFG = load_config().paper
P = studies.massless_params(CFG)


def _with_omega_n(cfg, omega_n):
    m = dataclasses.replace(cfg.massless, omega_n_rad_s=omega_n)
    return dataclasses.replace(cfg, massless=m)


def _massless_apexes(h0, qs, p):
    h, out = h0, []
    for q in qs:
        h = massless.hop(h, q, p).apex_height_m
        out.append(h)
    return out


# --- Model (a) --------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("p", "qs"),
    [
        (P, [0.1, 0.0, -0.1, 0.3, 0.05, 0.15]),
        # Table 1's sqrt(k/m) = 28.3 rad/s: gravity matters in stance.
        (massless.MasslessParams(g=9.81, zeta=0.1, omega_n=28.3), [0.3, 0.2, -0.05, 0.4, 0.3]),
    ],
    ids=["default", "omega_n_28.3"],
)
def test_massless_closed_form_matches_reference(p, qs):
    closed = _massless_apexes(0.15, qs, p)
    ref = massless_reference_apexes(0.15, qs, p)
    assert len(ref) == len(qs)
    np.testing.assert_allclose(closed, ref, rtol=0, atol=1e-6)  # measured: < 1e-12 m
    assert len(set(np.round(closed, 6))) == len(qs)  # the hops really differ


def test_massless_undamped_passive_hop_keeps_its_height():
    p0 = dataclasses.replace(P, zeta=0.0)
    h = 0.15
    for _ in range(5):
        h = massless.hop(h, 0.0, p0).apex_height_m
    assert h == pytest.approx(0.15, rel=1e-9)


def test_massless_damping_alone_loses_height():
    h1 = massless.hop(0.15, 0.0, P).apex_height_m
    h2 = massless.hop(h1, 0.0, P).apex_height_m
    assert h2 < h1 < 0.15


def test_massless_stiff_limit_ratio_is_c_r_squared():
    # Gravity is negligible in a stance of 2000 rad/s: each hop scales v by C_R.
    p = dataclasses.replace(P, omega_n=2000.0)
    h1 = massless.hop(0.15, 0.0, p).apex_height_m
    h2 = massless.hop(h1, 0.0, p).apex_height_m
    assert h2 / h1 == pytest.approx(restitution(P.zeta) ** 2, rel=0.01)  # measured: 0.37 %


def test_massless_stiffer_spring_gets_closer_to_c_r_squared():
    c_r2 = restitution(P.zeta) ** 2
    gaps = []
    for omega_n in (100.0, 300.0, 1000.0):
        p = dataclasses.replace(P, omega_n=omega_n)
        h1 = massless.hop(0.15, 0.0, p).apex_height_m
        gaps.append(abs(massless.hop(h1, 0.0, p).apex_height_m / h1 - c_r2))
    assert gaps[0] > gaps[1] > gaps[2]


def test_fig3_eq6_error_is_small_at_default_omega_n():
    errors = studies.fig3_errors(studies.fig3(CFG))
    assert len(errors) == len(CFG.fig3.q_m_s) * CFG.fig3.points
    assert np.mean(errors) < 0.04  # measured: 3.47 % at omega_n = 100 rad/s


def test_fig3_eq6_error_shrinks_as_omega_n_grows():
    means = [
        np.mean(studies.fig3_errors(studies.fig3(_with_omega_n(CFG, w))))
        for w in (100.0, 300.0, 1000.0)
    ]
    # measured: 3.47 %, 1.08 %, 0.32 %
    assert means[0] > means[1] > means[2]
    assert means[2] < 0.005


@pytest.mark.parametrize("q", [-1.0, -1.7155])
def test_massless_foot_never_loads(q):
    v = 1.0
    with pytest.raises(ModelError, match="never loads"):
        massless.stance(v, q * v, P)


def test_massless_hop_that_retracts_as_fast_as_it_lands_is_rejected():
    v = massless.hop(0.15, 0.0, P).touchdown_speed_m_s
    with pytest.raises(ModelError, match="never loads"):
        massless.hop(0.15, -v, P)


def test_massless_hop_that_stays_below_touchdown_is_rejected():
    # 0.02 m apex, 0.63 m/s touchdown, retracting at 0.1 m/s: lift-off well below h = 0.
    with pytest.raises(ModelError, match="does not rise"):
        massless.hop(0.02, -0.1, P)


def test_massless_hop_that_never_leaves_the_ground_is_rejected():
    # A 0.1 mm drop: the spring settles under gravity before it can unload.
    with pytest.raises(ModelError, match="never leaves"):
        massless.hop(1e-4, 0.0, P)


@pytest.mark.parametrize("h0", [0.0, -0.01])
def test_massless_hop_from_below_touchdown_is_rejected(h0):
    with pytest.raises(ModelError, match="above the touchdown point"):
        massless.hop(h0, 0.1, P)


# --- Model (b) --------------------------------------------------------------------------


def _compliant_apexes(cfg, qs, grounds):
    p = studies.compliant_params(cfg)
    tol = compliant.Tolerances(rtol=cfg.compliant.rtol, atol=cfg.compliant.atol)
    s = compliant.initial_state(cfg.compliant.h0_m)
    s, _ = compliant.fall_to_touchdown(s, p, studies.ground(cfg, grounds[0]), tol)
    out = []
    for q, name in zip(qs, grounds, strict=True):
        s, hop = compliant.hop_from_touchdown(s, q, p, studies.ground(cfg, name), tol)
        out.append(hop.apex_height_m)
    return out


def test_compliant_model_matches_reference_on_hard_and_soft_ground():
    qs = [0.1, 0.15, -0.05, 0.2, 0.1, 0.12]
    grounds = ["hard", "hard", "soft", "soft", "hard", "soft"]
    prod = _compliant_apexes(CFG, qs, grounds)
    ref = compliant_reference_apexes(CFG, qs, grounds)
    np.testing.assert_allclose(prod, ref, rtol=0, atol=1e-6)  # measured: < 1e-10 m
    assert min(prod) > 0.03


def test_compliant_soft_ground_lengthens_stance():
    p = studies.compliant_params(CFG)
    s = compliant.initial_state(CFG.compliant.h0_m)
    s, h0 = compliant.fall_to_touchdown(s, p, studies.ground(CFG, "hard"))
    assert h0 == pytest.approx(CFG.compliant.h0_m, abs=1e-12)
    _, hard = compliant.hop_from_touchdown(s, 0.1, p, studies.ground(CFG, "hard"))
    _, soft = compliant.hop_from_touchdown(s, 0.1, p, studies.ground(CFG, "soft"))
    # measured: 0.117 s on hard ground, 0.159 s on soft
    assert soft.stance_time_s > 1.2 * hard.stance_time_s
