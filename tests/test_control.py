"""The rig's controller building blocks: ZVD shaper, Eq. 20 lookup, hop controller, phases."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal

from hopper_rt.control import (
    FLIGHT,
    LIFTOFF,
    NONE,
    STANCE,
    TOUCHDOWN,
    HopController,
    HopGains,
    PhaseDetector,
    SteadyStateLookup,
    ZVDShaper,
)
from hopper_rt.errors import ModelError

EQ20 = (437.12, -517.4, 210.08, -26.36)
DT = 0.001  # the 1 kHz loop


# --- ZVD shaper --------------------------------------------------------------------------


def zvd_amplitudes(freq_hz, zeta):
    k = math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta**2))
    n = (1.0 + k) ** 2
    return (1.0 / n, 2.0 * k / n, k * k / n)


@pytest.mark.parametrize(("freq_hz", "zeta"), [(8.0, 0.05), (3.0, 0.3), (12.0, 0.0)])
def test_zvd_amplitudes_match_the_formula_and_sum_to_one(freq_hz, zeta):
    shaper = ZVDShaper(freq_hz, zeta, DT)
    amps = [a for _, a in shaper.impulses]
    assert amps == pytest.approx(zvd_amplitudes(freq_hz, zeta), abs=1e-15)
    assert sum(amps) == pytest.approx(1.0, abs=1e-15)


def test_zvd_undamped_amplitudes_are_quarter_half_quarter():
    assert [a for _, a in ZVDShaper(5.0, 0.0, DT).impulses] == [0.25, 0.5, 0.25]


def test_zvd_delays_are_rounded_to_samples():
    shaper = ZVDShaper(8.0, 0.05, DT)
    td = 1.0 / (8.0 * math.sqrt(1.0 - 0.05**2))  # 0.12516 s
    assert shaper.damped_period_s == pytest.approx(td, rel=1e-15)
    n1 = round(td / 2 / DT)  # 62.58 -> 63
    assert n1 == 63
    assert shaper.delays_samples == (0, 63, 126)
    assert [t for t, _ in shaper.impulses] == pytest.approx([0.0, 0.063, 0.126], abs=1e-15)
    assert shaper.delay_s == pytest.approx(0.126, abs=1e-15)
    # The rounding moves the last impulse by at most one sample.
    assert abs(shaper.delay_s - td) <= DT


def test_zvd_impulse_response_is_the_three_impulses():
    shaper = ZVDShaper(8.0, 0.05, DT)
    amps = [a for _, a in shaper.impulses]
    out = [shaper(1.0)] + [shaper(0.0) for _ in range(299)]
    expected = [0.0] * 300
    for (_, a), n in zip(shaper.impulses, shaper.delays_samples, strict=True):
        expected[n] = a
    assert out == expected  # exact: each output is one amplitude times 1.0, plus zeros
    assert out[0] == amps[0]


def test_zvd_reset_gives_a_constant_output():
    shaper = ZVDShaper(8.0, 0.05, DT)
    shaper(5.0)  # some history to overwrite
    shaper.reset(0.3)
    out = [shaper(0.3) for _ in range(400)]
    assert max(abs(y - 0.3) for y in out) <= 1e-15


def plant_step_residual(plant_hz, zeta, reference, start):
    """Peak |y - 1| from sample ``start`` on, of ω²/(s² + 2ζωs + ω²) under ZOH input."""
    w = 2.0 * math.pi * plant_hz
    a = np.array([[0.0, 1.0], [-w * w, -2.0 * zeta * w]])
    b = np.array([[0.0], [w * w]])
    c = np.array([[1.0, 0.0]])
    d = np.array([[0.0]])
    ad, bd, cd, dd, _ = signal.cont2discrete((a, b, c, d), DT, method="zoh")  # exact
    _, y, _ = signal.dlsim((ad, bd, cd, dd, DT), np.asarray(reference))
    return float(np.max(np.abs(y[start:, 0] - 1.0)))


@pytest.mark.parametrize(("plant_hz", "limit"), [(8.0, 0.05), (8.8, 0.15), (7.2, 0.15)])
def test_zvd_removes_residual_vibration(plant_hz, limit):
    """Designed for 8 Hz, ζ = 0.05: < 5% of the unshaped residual on the design plant,
    < 15% with the plant frequency 10% off (the ZVD's robustness)."""
    shaper = ZVDShaper(8.0, 0.05, DT)
    n = 3000
    step = [1.0] * n
    shaped = [shaper(1.0) for _ in range(n)]
    start = shaper.delays_samples[2]
    unshaped = plant_step_residual(plant_hz, 0.05, step, start)
    residual = plant_step_residual(plant_hz, 0.05, shaped, start)
    assert unshaped > 0.5  # the bare plant rings hard (overshoot ~85%, decaying slowly)
    assert residual < limit * unshaped


@settings(max_examples=50, deadline=None)
@given(
    freq_hz=st.floats(0.5, 50.0),
    zeta=st.floats(0.0, 0.9),
    dt_s=st.sampled_from([0.0005, 0.001, 0.002]),
)
def test_zvd_step_settles_on_the_target_after_the_delay(freq_hz, zeta, dt_s):
    shaper = ZVDShaper(freq_hz, zeta, dt_s)
    n2 = shaper.delays_samples[2]
    out = [shaper(1.0) for _ in range(n2 + 5)]
    assert all(a <= b + 1e-15 for a, b in itertools.pairwise(out))  # monotone
    assert out[-1] == pytest.approx(1.0, abs=1e-15)
    assert out[n2 - 1] < 1.0 - 1e-6  # not there before the last impulse


@pytest.mark.parametrize(
    ("freq_hz", "zeta", "dt_s"),
    [(0.0, 0.1, DT), (8.0, 1.0, DT), (8.0, -0.1, DT), (8.0, 0.1, 0.0), (2000.0, 0.0, DT)],
)
def test_zvd_rejects_bad_parameters(freq_hz, zeta, dt_s):
    with pytest.raises(ModelError):
        ZVDShaper(freq_hz, zeta, dt_s)


# --- Eq. 20 lookup -----------------------------------------------------------------------


@pytest.fixture
def f_ss():
    return SteadyStateLookup(EQ20, 0.38, 0.57)


@pytest.mark.parametrize(
    ("period_s", "volts"),
    # By hand: 437.12 T³ - 517.4 T² + 210.08 T - 26.36
    #   0.38:  23.9856 - 74.7126 +  79.8304 - 26.36 = 2.7434
    #   0.472: 45.9648 - 115.2684 + 99.1578 - 26.36 = 3.4943
    #   0.57:  80.9508 - 168.1033 + 119.7456 - 26.36 = 6.2339
    [(0.38, 2.7434), (0.472, 3.4943), (0.57, 6.2339)],
)
def test_eq20_values(f_ss, period_s, volts):
    assert f_ss(period_s) == pytest.approx(volts, abs=0.05)
    assert f_ss(period_s) == pytest.approx(np.polyval(EQ20, period_s), abs=1e-12)


def test_eq20_is_monotonic_over_its_range(f_ss):
    assert f_ss.is_monotonic()


def test_a_humped_cubic_is_not_monotonic():
    hump = SteadyStateLookup(np.poly([0.4, 0.5, 0.6]), 0.35, 0.65)
    assert not hump.is_monotonic()
    # Monotonic on a range that avoids both turning points (0.442 and 0.558).
    assert SteadyStateLookup(np.poly([0.4, 0.5, 0.6]), 0.56, 0.7).is_monotonic()


def test_wide_bounds_give_the_whole_valid_range(f_ss):
    assert f_ss.envelope(-10.0, 10.0) == (0.38, 0.57)


def test_narrow_bounds_give_the_periods_where_f_ss_meets_them(f_ss):
    lo, hi = f_ss.envelope(2.8, 5.0)
    assert 0.38 < lo < hi < 0.57
    assert f_ss(lo) == pytest.approx(2.8, abs=1e-6)
    assert f_ss(hi) == pytest.approx(5.0, abs=1e-6)
    # Inside stays inside.
    assert all(2.8 - 1e-9 <= f_ss(t) <= 5.0 + 1e-9 for t in np.linspace(lo, hi, 201))


def test_one_sided_bound(f_ss):
    lo, hi = f_ss.envelope(-10.0, 5.0)
    assert lo == 0.38
    assert f_ss(hi) == pytest.approx(5.0, abs=1e-6)


def test_envelope_of_a_non_monotonic_fit_takes_the_piece_around_the_middle():
    # (T - 0.4)(T - 0.6): negative on (0.4, 0.6), minimum -0.01 at the middle 0.5.
    bowl = SteadyStateLookup(np.poly([0.4, 0.6]), 0.3, 0.7)
    assert bowl.envelope(-1.0, 0.0) == pytest.approx((0.4, 0.6), abs=1e-9)
    # Middle infeasible: the longer piece, [0.6, 0.75], not [0.3, 0.4].
    wide = SteadyStateLookup(np.poly([0.4, 0.6]), 0.3, 0.75)
    assert wide.envelope(0.0, 1.0) == pytest.approx((0.6, 0.75), abs=1e-9)


def test_an_unreachable_envelope_is_an_error(f_ss):
    with pytest.raises(ModelError):
        f_ss.envelope(7.0, 8.0)


def test_clip(f_ss):
    env = f_ss.envelope(2.8, 5.0)
    assert f_ss.clip(0.47, env) == (0.47, False)
    assert f_ss.clip(0.38, env) == (env[0], True)
    assert f_ss.clip(0.57, env) == (env[1], True)
    assert f_ss.clip(env[1], env) == (env[1], False)


def test_lookup_rejects_bad_parameters():
    with pytest.raises(ModelError):
        SteadyStateLookup((), 0.38, 0.57)
    with pytest.raises(ModelError):
        SteadyStateLookup(EQ20, 0.57, 0.38)
    with pytest.raises(ModelError):
        SteadyStateLookup((1.0, math.nan), 0.38, 0.57)


# --- hop controller ----------------------------------------------------------------------


def gains(**changes):
    base = {
        "kp_v_per_s": 10.0,
        "ki_v_per_s": 2.0,
        "i_limit_v": 1.0,
        "v_c_min_v": -10.0,
        "v_c_max_v": 10.0,
        "kp_step": 100.0,
        "kp_min_v_per_s": 1.0,
        "kp_max_v_per_s": 50.0,
        "adapt_kp": False,
    }
    base.update(changes)
    return HopGains(**base)


def run(ctrl, demands, periods, belt=0.0):
    """Touchdown k at the sum of periods[:k], with next demand demands[k]."""
    t = 10.0
    out = []
    for k, demand in enumerate(demands):
        out.append(ctrl.on_touchdown(t, demand, belt))
        if k < len(periods):
            t += periods[k]
    return out


@pytest.fixture
def lookup():
    return SteadyStateLookup(EQ20, 0.38, 0.57)


def test_first_touchdown_is_pure_feed_forward(lookup):
    d = HopController(lookup, gains()).on_touchdown(1.0, 0.472)
    assert d.hop == 0
    assert d.touchdown_s == 1.0
    assert math.isnan(d.period_s) and math.isnan(d.demand_s) and math.isnan(d.error_s)
    assert d.v_c == lookup(0.472) == d.ff_v
    assert (d.p_v, d.i_v, d.offset_v, d.saturated) == (0.0, 0.0, 0.0, False)


def test_hop_bookkeeping(lookup):
    ds = run(HopController(lookup, gains()), [0.45, 0.50, 0.47], [0.44, 0.52])
    assert [d.hop for d in ds] == [0, 1, 2]
    assert ds[1].period_s == pytest.approx(0.44, abs=1e-12)
    assert ds[1].demand_s == 0.45
    assert ds[1].error_s == pytest.approx(0.01, abs=1e-12)
    assert ds[2].demand_s == 0.50
    assert ds[2].error_s == pytest.approx(-0.02, abs=1e-12)
    assert ds[2].next_demand_s == 0.47


def test_terms_add_up(lookup):
    ctrl = HopController(lookup, gains(), speed_offset=lambda v: 0.5 * v)
    ds = run(ctrl, [0.45, 0.50, 0.40, 0.55, 0.47], [0.44, 0.52, 0.41, 0.50], belt=0.37)
    for d in ds:
        assert not d.saturated
        assert d.v_c == d.ff_v + d.p_v + d.i_v + d.offset_v  # same sum, same order: exact
        assert d.ff_v == lookup(d.next_demand_s)


@pytest.mark.parametrize(("next_demand", "sign"), [(0.50, 1.0), (0.40, -1.0)])
def test_p_term_acts_on_the_demanded_change(lookup, next_demand, sign):
    # Hop 0 met its demand exactly (error 0, so no integral): V_c - f_ss = K_P (T_d - T).
    ds = run(HopController(lookup, gains()), [0.5, next_demand], [0.5])
    d = ds[1]
    assert d.error_s == 0.0 and d.i_v == 0.0
    assert d.p_v == pytest.approx(10.0 * (next_demand - 0.5), abs=1e-12)
    assert math.copysign(1.0, d.v_c - d.ff_v) == sign  # longer demand -> more V_c


def test_integral_accumulates_error_up_to_its_limit(lookup):
    # Every hop 0.01 s short of 0.472: +K_I * 0.01 = +0.02 V per hop, held at 0.05 V.
    ctrl = HopController(lookup, gains(i_limit_v=0.05))
    ds = run(ctrl, [0.472] * 6, [0.462] * 6)
    assert [d.i_v for d in ds] == pytest.approx([0.0, 0.02, 0.04, 0.05, 0.05, 0.05], abs=1e-12)
    assert ctrl.integral_v == pytest.approx(0.05, abs=1e-12)
    # Then too-long hops (+0.01 s) integrate back down, past zero, to -0.05 at most.
    t = ds[-1].touchdown_s
    ds = []
    for _ in range(8):
        t += 0.482
        ds.append(ctrl.on_touchdown(t, 0.472))
    assert [d.i_v for d in ds] == pytest.approx(
        [0.03, 0.01, -0.01, -0.03, -0.05, -0.05, -0.05, -0.05], abs=1e-12
    )


def test_integration_stops_while_it_would_deepen_saturation(lookup):
    # f_ss(0.57) = 6.23 > 5.5: saturated high whatever the integral does.
    ctrl = HopController(lookup, gains(v_c_max_v=5.5))
    ds = run(ctrl, [0.57] * 5, [0.55] * 4)  # hops fall 0.02 s short: e > 0
    assert all(d.saturated and d.v_c == 5.5 for d in ds)
    assert [d.i_v for d in ds] == [0.0] * 5  # no wind-up
    # A hop that came out too long integrates (out of saturation), even while saturated.
    d = ctrl.on_touchdown(ds[-1].touchdown_s + 0.59, 0.57)
    assert d.saturated
    assert d.i_v == pytest.approx(-0.04, abs=1e-12)


def test_integration_is_held_when_it_alone_would_saturate(lookup):
    # f_ss(0.472) = 3.494; P = 10 * 0.01 = 0.1; integrating +0.2 would cross 3.7.
    ctrl = HopController(lookup, gains(ki_v_per_s=20.0, v_c_max_v=3.7))
    d = run(ctrl, [0.472, 0.472], [0.462])[1]
    assert d.i_v == 0.0
    assert not d.saturated
    assert d.v_c == pytest.approx(lookup(0.472) + 0.1, abs=1e-12)


@pytest.mark.parametrize(
    ("demand", "limit", "bound"), [(0.38, "v_c_min_v", 3.0), (0.57, "v_c_max_v", 6.0)]
)
def test_saturation_flag(lookup, demand, limit, bound):
    d = HopController(lookup, gains(**{limit: bound})).on_touchdown(0.0, demand)
    assert d.saturated
    assert d.v_c == bound
    assert d.ff_v == lookup(demand)


# Demands 0.45, 0.45, then a change to `new` for hop 2, which lasts `achieved`; K_P is
# adapted at touchdown 3 by δ e sign(ΔT_d) = 100 * (new - achieved) * sign(new - 0.45).
@pytest.mark.parametrize(
    ("new", "achieved", "kp_after"),
    [
        (0.50, 0.48, 12.0),  # increase fell short: raise
        (0.50, 0.52, 8.0),  # increase overshot: lower
        (0.40, 0.42, 12.0),  # decrease fell short (period stayed above): raise
        (0.40, 0.38, 8.0),  # decrease overshot (period went below): lower
    ],
)
def test_kp_adaptation_direction(lookup, new, achieved, kp_after):
    ctrl = HopController(lookup, gains(adapt_kp=True))
    ds = run(ctrl, [0.45, 0.45, new, new, new], [0.45, 0.45, achieved, new + 0.01])
    assert [d.kp_v_per_s for d in ds[:3]] == [10.0, 10.0, 10.0]  # no demand change yet
    assert ds[3].kp_v_per_s == pytest.approx(kp_after, abs=1e-9)
    # The adapted gain is the one used for that touchdown's P term.
    assert ds[3].p_v == pytest.approx(kp_after * (new - achieved), abs=1e-9)
    # Hop 3 kept its demand: its 0.01 s error changes nothing.
    assert ds[4].kp_v_per_s == ds[3].kp_v_per_s


def test_kp_is_not_adapted_when_disabled(lookup):
    ctrl = HopController(lookup, gains(adapt_kp=False))
    ds = run(ctrl, [0.45, 0.45, 0.50, 0.40, 0.55], [0.45, 0.45, 0.48, 0.43])
    assert {d.kp_v_per_s for d in ds} == {10.0}


@pytest.mark.parametrize(("achieved", "kp_after"), [(0.48, 50.0), (0.52, 1.0)])
def test_kp_is_clamped(lookup, achieved, kp_after):
    ctrl = HopController(lookup, gains(adapt_kp=True, kp_step=1e4))  # steps of ±200 V/s
    ds = run(ctrl, [0.45, 0.45, 0.50, 0.50], [0.45, 0.45, achieved])
    assert ds[3].kp_v_per_s == kp_after
    assert ctrl.kp_v_per_s == kp_after


def test_speed_offset_is_added(lookup):
    ctrl = HopController(lookup, gains(), speed_offset=lambda v: 0.8 * v)
    d = ctrl.on_touchdown(0.0, 0.472, belt_speed_m_s=0.37)
    assert d.offset_v == pytest.approx(0.296, abs=1e-15)
    assert d.v_c == pytest.approx(lookup(0.472) + 0.296, abs=1e-12)
    assert HopController(lookup, gains()).on_touchdown(0.0, 0.472, 0.37).offset_v == 0.0


def test_decisions_are_deterministic(lookup):
    demands = [0.45, 0.50, 0.40, 0.57, 0.38, 0.47, 0.47, 0.52]
    periods = [0.44, 0.49, 0.42, 0.55, 0.40, 0.46, 0.475]
    g = gains(adapt_kp=True, v_c_max_v=6.0, v_c_min_v=2.9, i_limit_v=0.03)
    a = run(HopController(lookup, g), demands, periods)
    b = run(HopController(lookup, g), demands, periods)
    assert [repr(d) for d in a] == [repr(d) for d in b]  # repr: bit-exact, NaN-safe
    ctrl = HopController(lookup, g)
    run(ctrl, demands[:4], periods[:3])
    ctrl.reset()
    assert [repr(d) for d in run(ctrl, demands, periods)] == [repr(d) for d in a]


@settings(max_examples=50, deadline=None)
@given(
    steps=st.lists(st.tuples(st.floats(0.38, 0.57), st.floats(0.3, 0.7)), min_size=1, max_size=30)
)
def test_command_and_integral_stay_within_their_limits(steps):
    g = gains(adapt_kp=True, v_c_min_v=2.0, v_c_max_v=6.0, i_limit_v=0.3, ki_v_per_s=5.0)
    ctrl = HopController(SteadyStateLookup(EQ20, 0.38, 0.57), g)
    demands = [d for d, _ in steps]
    periods = [p for _, p in steps]
    for d in run(ctrl, demands, periods):
        assert 2.0 <= d.v_c <= 6.0
        assert abs(d.i_v) <= 0.3
        assert 1.0 <= d.kp_v_per_s <= 50.0
        assert d.saturated == (not 2.0 <= d.ff_v + d.p_v + d.i_v + d.offset_v <= 6.0)


def test_hop_controller_rejects_bad_input(lookup):
    with pytest.raises(ModelError, match="v_c_min_v"):
        HopController(lookup, gains(v_c_min_v=5.0, v_c_max_v=5.0))
    with pytest.raises(ModelError, match="kp_v_per_s"):
        HopController(lookup, gains(kp_v_per_s=60.0))
    with pytest.raises(ModelError, match="ki_v_per_s"):
        HopController(lookup, gains(ki_v_per_s=-1.0))
    ctrl = HopController(lookup, gains())
    ctrl.on_touchdown(1.0, 0.47)
    with pytest.raises(ModelError, match="after the previous"):
        ctrl.on_touchdown(1.0, 0.47)
    with pytest.raises(ModelError, match="next_demand_s"):
        ctrl.on_touchdown(2.0, math.nan)


# --- phase detector ----------------------------------------------------------------------


def accel_trace(n=700, shake_at=250):
    """Flight 0; impact spike 40 at ticks 100-102; stance ~15 to tick 239; flight 0 again
    with a 30 m/s² retraction shake at `shake_at`; next impact spike at 500."""
    a = [0.0] * n
    for k in range(100, 103):
        a[k] = 40.0
    for k in range(103, 240):
        a[k] = 15.0
    a[shake_at] = 30.0
    for k in range(500, 503):
        a[k] = 40.0
    for k in range(503, n):
        a[k] = 15.0
    return a


def run_detector(det, trace):
    events, phases = [], []
    for k, a in enumerate(trace):
        events.append(det.update(k * DT, a))
        phases.append(det.phase)
    return events, phases


def test_phase_transitions_on_a_synthetic_trace():
    # Timeout 0.1405 s falls between ticks: lift-off on tick 241 (0.141 s after touchdown).
    det = PhaseDetector(25.0, 0.1405, 0.05)
    assert det.phase == FLIGHT
    assert math.isnan(det.touchdown_s) and math.isnan(det.liftoff_s)
    events, phases = run_detector(det, accel_trace())
    fired = {k: e for k, e in enumerate(events) if e != NONE}
    assert fired == {100: TOUCHDOWN, 241: LIFTOFF, 500: TOUCHDOWN, 641: LIFTOFF}
    assert phases[99] == FLIGHT and phases[100] == STANCE
    assert phases[240] == STANCE and phases[241] == FLIGHT
    assert det.touchdown_s == pytest.approx(0.5, abs=1e-12)
    assert det.liftoff_s == pytest.approx(0.641, abs=1e-12)


def test_lockout_suppresses_the_retraction_shake():
    trace = accel_trace(shake_at=250)  # 9 ms after the lift-off at tick 241
    events, _ = run_detector(PhaseDetector(25.0, 0.1405, 0.05), trace)
    assert events[250] == NONE
    # Without the lockout the same shake is taken for a touchdown.
    events, _ = run_detector(PhaseDetector(25.0, 0.1405, 0.0), trace)
    assert events[250] == TOUCHDOWN
    # After the lockout (tick 300 is 59 ms after lift-off) a spike is a touchdown again.
    events, _ = run_detector(PhaseDetector(25.0, 0.1405, 0.05), accel_trace(shake_at=300))
    assert events[300] == TOUCHDOWN


def test_a_reading_already_above_the_threshold_is_not_a_crossing():
    det = PhaseDetector(25.0, 0.14, 0.05)
    assert det.update(0.0, 40.0) == NONE  # first sample: nothing to cross from
    assert det.update(0.001, 40.0) == NONE  # still above: no new crossing
    assert det.update(0.002, 0.0) == NONE
    assert det.update(0.003, 40.0) == TOUCHDOWN


def test_stance_ends_on_the_timeout_whatever_the_accelerometer_says():
    det = PhaseDetector(25.0, 0.1405, 0.05)
    det.update(0.0, 0.0)
    assert det.update(0.001, 40.0) == TOUCHDOWN
    # The foot "leaves" early (reading 0) and impacts again: ignored in stance.
    events = [det.update(k * DT, 0.0 if k % 50 else 40.0) for k in range(2, 190)]
    fired = [(k + 2, e) for k, e in enumerate(events) if e != NONE]
    assert fired == [(142, LIFTOFF)]  # 0.142 - 0.001 = 0.141 > 0.1405; 150 is locked out
    assert det.phase == FLIGHT
    assert det.touchdown_s == pytest.approx(0.001, abs=1e-12)
    assert det.liftoff_s == pytest.approx(0.142, abs=1e-12)


@pytest.mark.parametrize("args", [(math.nan, 0.14, 0.05), (25.0, 0.0, 0.05), (25.0, 0.14, -0.01)])
def test_phase_detector_rejects_bad_parameters(args):
    with pytest.raises(ModelError):
        PhaseDetector(*args)
