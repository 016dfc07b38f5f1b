"""The analytic controller of Section 3: gains, conversions, control law, identification."""

from __future__ import annotations

import math

import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from hopper_rt.errors import ModelError
from hopper_rt.section3 import analytic
from hopper_rt.section3.analytic import (
    analytic_gains,
    conditioning_rho,
    control_flight_time_form,
    control_speed_form,
    control_sqrt_height_form,
    identify_gains,
    liftoff_speed,
    restitution,
)

G = 9.81


# --- Eqs. 7-10: the gains for zeta = 0.1 (NOTES.md) ------------------------------------


@pytest.mark.parametrize(
    ("name", "expected"),
    [("c_r", 0.7292), ("k_l", 0.1566), ("k_delta", 0.5783), ("k_a", 0.694), ("k_b", 2.561)],
)
def test_gains_for_zeta_0_1_match_the_paper(name, expected):
    assert getattr(analytic_gains(0.1, G), name) == pytest.approx(expected, abs=1e-3)


def test_flight_time_gains_follow_eq_12():
    gains = analytic_gains(0.1, G)
    assert gains.k_alpha == pytest.approx(0.5 * G * gains.k_l, rel=1e-12)
    assert gains.k_beta == pytest.approx(0.5 * G * gains.k_delta, rel=1e-12)


def test_undamped_stance_is_elastic():
    gains = analytic_gains(0.0, G)
    assert gains.c_r == 1.0
    assert gains.k_l == 0.0
    assert gains.k_delta == pytest.approx(0.5, abs=1e-15)


@pytest.mark.parametrize("zeta", [-0.1, -1e-12, 1.0, 1.5, math.nan])
def test_restitution_rejects_zeta_outside_0_1(zeta):
    with pytest.raises(ModelError, match="zeta"):
        restitution(zeta)


# --- Eqs. 12-13: conversions ------------------------------------------------------------


@given(h=st.floats(1e-4, 10.0))
def test_height_speed_round_trip(h):
    v = analytic.speed_from_height(h, G)
    assert analytic.height_from_speed(v, G) == pytest.approx(h, rel=1e-12)


@given(tf=st.floats(1e-3, 5.0))
def test_flight_time_speed_round_trip(tf):
    v = analytic.speed_from_flight_time(tf, G)
    assert analytic.flight_time_from_speed(v, G) == pytest.approx(tf, rel=1e-12)


def test_ballistic_flight_time_and_height_agree():
    # A flight from apex h takes 2 sqrt(2h/g) up and down: both conversions agree on v.
    h = 0.1
    tf = 2.0 * math.sqrt(2.0 * h / G)
    assert analytic.speed_from_flight_time(tf, G) == pytest.approx(
        analytic.speed_from_height(h, G), rel=1e-12
    )


# --- Eqs. 11, 14, 15: three forms of one control law ------------------------------------


@given(h_now=st.floats(0.01, 0.5), h_next=st.floats(0.01, 0.5), zeta=st.floats(0.0, 0.9))
def test_the_three_control_law_forms_agree(h_now, h_next, zeta):
    gains = analytic_gains(zeta, G)
    v_now, v_next = analytic.speed_from_height(h_now, G), analytic.speed_from_height(h_next, G)
    tf_now = analytic.flight_time_from_speed(v_now, G)
    tf_next = analytic.flight_time_from_speed(v_next, G)
    q_speed = control_speed_form(v_now, v_next, gains.k_l, gains.k_delta)
    q_sqrt = control_sqrt_height_form(h_now, h_next, gains.k_a, gains.k_b)
    q_time = control_flight_time_form(tf_now, tf_next, gains.k_alpha, gains.k_beta)
    assert q_sqrt == pytest.approx(q_speed, rel=1e-9, abs=1e-12)
    assert q_time == pytest.approx(q_speed, rel=1e-9, abs=1e-12)
    # And the analytic gains invert Eq. 6: that q gives exactly the demanded speed.
    assert liftoff_speed(v_now, q_speed, gains.c_r) == pytest.approx(v_next, rel=1e-9)


# --- Eqs. 16-18: identification --------------------------------------------------------

ys = st.floats(0.2, 0.6)
gains_k1 = st.floats(-2.0, 2.0)
gains_k2 = st.floats(0.5, 4.0)


def _synthetic(k1, k2, y):
    """Inputs the linear law ``q_k = K1 y_k + K2 (y_{k+1} - y_k)`` maps onto ``y``."""
    y_a, y_b, y_c = y
    return (k1 * y_a + k2 * (y_b - y_a), k1 * y_b + k2 * (y_c - y_b))


@given(k1=gains_k1, k2=gains_k2, y_a=ys, y_b=ys, y_c=ys)
def test_identify_gains_recovers_the_linear_law(k1, k2, y_a, y_b, y_c):
    assume(abs(conditioning_rho(y_a, y_b, y_c)) > 0.05)  # well conditioned only
    y = (y_a, y_b, y_c)
    up = identify_gains(y, _synthetic(k1, k2, y), (9.0, 9.0), rho_min=0.01)
    assert up.reason == "updated"
    assert up.k1_updated and up.k2_updated
    assert up.k1 == pytest.approx(k1, rel=1e-9, abs=1e-9)
    assert up.k2 == pytest.approx(k2, rel=1e-9, abs=1e-9)


def test_rho_of_eq_18():
    # rho = Δy_{n-2}/y_{n-2} - Δy_{n-1}/y_{n-1} = 0.1/1 - (-0.22)/1.1 = 0.3
    assert conditioning_rho(1.0, 1.1, 0.88) == pytest.approx(0.3, abs=1e-12)


def test_rho_is_scale_free():
    y = (0.3, 0.35, 0.32)
    s = math.sqrt(2 * G)  # √h -> touchdown speed
    assert conditioning_rho(*(s * v for v in y)) == pytest.approx(conditioning_rho(*y), rel=1e-12)


@pytest.mark.parametrize("y", [(0.3, 0.3, 0.3), (0.30, 0.3015, 0.3015 * 1.005 - 0.0008)])
def test_small_rho_leaves_the_gains_alone(y):
    assert abs(conditioning_rho(*y)) <= 0.01
    up = identify_gains(y, _synthetic(0.7, 2.5, y), (1.5, 3.0), rho_min=0.01)
    assert (up.reason, up.k1, up.k2) == ("rho", 1.5, 3.0)
    assert not up.k1_updated and not up.k2_updated


def test_rho_just_above_the_threshold_updates():
    y = (0.3, 0.3, 0.3 * 0.988)  # rho = 0.012
    assert conditioning_rho(*y) == pytest.approx(0.012, abs=1e-12)
    up = identify_gains(y, _synthetic(0.7, 2.5, y), (1.5, 3.0), rho_min=0.01)
    assert up.reason == "updated"
    assert (up.k1, up.k2) == (pytest.approx(0.7, rel=1e-9), pytest.approx(2.5, rel=1e-9))


@given(k1=gains_k1, k2=st.floats(0.0, 0.2), y_a=ys, y_b=ys, y_c=ys)
def test_k2_below_k2_min_is_held(k1, k2, y_a, y_b, y_c):
    assume(abs(conditioning_rho(y_a, y_b, y_c)) > 0.05)
    y = (y_a, y_b, y_c)
    up = identify_gains(y, _synthetic(k1, k2, y), (1.5, 3.0), rho_min=0.01, k2_min=0.25)
    assert up.reason == "k2_near_zero"
    assert up.k1_updated and not up.k2_updated
    assert up.k2 == 3.0
    assert up.k1 == pytest.approx(k1, rel=1e-9, abs=1e-9)


def test_negative_k2_is_held_with_the_default_k2_min():
    y = (0.3, 0.4, 0.3)
    up = identify_gains(y, _synthetic(0.5, -1.0, y), (0.7, 2.5))
    assert (up.reason, up.k2) == ("k2_near_zero", 2.5)
    assert up.k1 == pytest.approx(0.5, rel=1e-9)
