"""The model hop law: its quadratic arithmetic, the anchored estimator, the law on a
synthetic plant (identification, solving, refusal, the preview), and on the sim."""

from __future__ import annotations

import dataclasses
import itertools
import math
import random

import pytest
from hypothesis import given
from hypothesis import strategies as st
from scripted import with_law

from hopper_rt.config import load_config
from hopper_rt.control import quadratic as q
from hopper_rt.control.controller import make_hop_controller, make_lookup
from hopper_rt.control.model_law import ModelLaw, ModelLawParams, prior_from_lookup
from hopper_rt.errors import ModelError

CFG = load_config()
G = 9.81
# A plant in physical units (terms 1, V, s, V², V s, s²): near what the sim's transient
# stage fits, concave in V as the sim is.
PERIOD = (0.175, 0.0275, 0.100, -0.00117, 0.00015, 0.0091)
SPEED = (-0.046, 0.241, 0.582, -0.0102, -0.0243, 0.051)
finite = st.floats(-5.0, 5.0, allow_nan=False)


def phys(c, v, s):
    hinge = c[6] * max(-v, 0.0) if len(c) > 6 else 0.0
    return c[0] + c[1] * v + c[2] * s + c[3] * v * v + c[4] * v * s + c[5] * s * s + hinge


def params(**kw) -> ModelLawParams:
    m = CFG.controller.model
    base = {f.name: getattr(m, f.name) for f in dataclasses.fields(ModelLawParams)}
    return ModelLawParams(**(base | kw))


def law(**kw) -> ModelLaw:
    return ModelLaw(make_lookup(CFG), params(**kw), -1.5, 10.0, G)


# --- the quadratic ----------------------------------------------------------------------


@given(st.lists(finite, min_size=6, max_size=7), finite, finite)
def test_scaled_and_physical_coefficients_give_the_same_values(coeffs, u, z):
    scale = (4.25, 5.75, 1.5, 1.2)
    knot = q.knot_of(4.25, 5.75)  # V_c = 0
    theta = q.to_scaled(coeffs, *scale)
    v, s = scale[0] + scale[1] * u, scale[2] + scale[3] * z
    assert q.evaluate(theta, u, z, knot) == pytest.approx(phys(coeffs, v, s), rel=1e-9,
                                                          abs=1e-9)
    back = q.to_physical(theta, *scale)
    full = list(coeffs) + [0.0] * (7 - len(coeffs))  # six terms: a prior with no hinge
    assert back == pytest.approx(full, rel=1e-9, abs=1e-9)


def test_the_hinge_acts_below_the_valve_null_only_and_the_fit_finds_it():
    knot = q.knot_of(4.25, 5.75)
    truth = (0.45, 0.06, 0.05, -0.01, 0.002, 0.003, -0.004)
    assert q.evaluate(truth, knot + 0.1, 0.0, knot) == q.evaluate((*truth[:6], 0.0),
                                                                  knot + 0.1, 0.0, knot)
    assert q.evaluate(truth, knot - 0.1, 0.0, knot) == pytest.approx(
        q.evaluate((*truth[:6], 0.0), knot - 0.1, 0.0, knot) - 0.0004, abs=1e-15)
    rng = random.Random(3)
    points = [(rng.uniform(-1, 1), rng.uniform(-1, 1)) for _ in range(40)]
    fitted = q.fit(points, [q.evaluate(truth, u, z, knot) for u, z in points], knot)
    assert fitted == pytest.approx(truth, abs=1e-9)
    # No point below the knot: the hinge is not measured, and left at 0.
    above = [(u, z) for u, z in points if u > knot]
    plain = q.fit(above, [q.evaluate(truth, u, z, knot) for u, z in above], knot)
    assert plain[6] == 0.0 and plain[:6] == pytest.approx(truth[:6], abs=1e-9)
    # Solved across the knot, on the rising branch, where the model has the target.
    lo, hi = q.evaluate(truth, -1.0, 0.2, knot), q.evaluate(truth, 1.0, 0.2, knot)
    for target in (lo + 1e-6, q.evaluate(truth, knot, 0.2, knot), 0.5 * (lo + hi)):
        u, ok = q.solve_u(truth, 0.2, target, knot)
        assert ok and q.evaluate(truth, u, 0.2, knot) == pytest.approx(target, abs=1e-12)
    steep = (*truth[:6], 0.2)  # the hinge makes it fall below the knot: not rising
    assert q.rising_over_box(truth, knot=knot) and not q.rising_over_box(steep, knot=knot)
    assert q.rising_over_box(steep, u_lo=knot, knot=knot)  # where the rig has been


def test_solve_u_takes_the_rising_branch_and_flags_what_it_cannot_reach():
    theta = q.to_scaled(PERIOD, 4.25, 5.75, 1.5, 1.2)
    z = 0.2
    lo, hi = q.evaluate(theta, -1.0, z), q.evaluate(theta, 1.0, z)
    for target in (lo + 1e-6, 0.5 * (lo + hi), hi - 1e-6):
        u, ok = q.solve_u(theta, z, target)
        assert ok and -1.0 <= u <= 1.0 and q.slope_u(theta, u, z) > 0.0
        assert q.evaluate(theta, u, z) == pytest.approx(target, abs=1e-12)
    assert q.solve_u(theta, z, hi + 0.01) == (1.0, False)
    assert q.solve_u(theta, z, lo - 0.01) == (-1.0, False)
    # A curve that peaks at u = 0.5: beyond the peak, the peak, flagged unreachable.
    peaked = (0.4, 0.1, 0.0, -0.1, 0.0, 0.0, 0.0)
    assert q.solve_u(peaked, 0.0, 0.6) == (0.5, False)


def test_a_model_that_falls_anywhere_on_the_box_is_not_rising():
    theta = q.to_scaled(PERIOD, 4.25, 5.75, 1.5, 1.2)
    assert q.rising_over_box(theta)
    bent = list(theta)
    bent[3] = -0.6 * theta[1]  # dT/du = θ1 + 2 θ3 u < 0 near u = 1
    assert not q.rising_over_box(bent)


def test_the_estimator_learns_a_plant_and_forgets_only_towards_its_prior():
    knot = q.knot_of(4.25, 5.75)
    truth = (0.45, 0.06, 0.05, -0.01, 0.002, 0.003, -0.004)
    prior = (0.47, 0.04, 0.07, 0.0, 0.0, 0.0, 0.0)
    est = q.AnchoredEstimator(prior, 0.02, 0.001, 0.9, 3.0, knot)
    rng = random.Random(2)
    for _ in range(200):
        u, z = rng.uniform(-1, 1), rng.uniform(-1, 1)
        est.update(u, z, q.evaluate(truth, u, z, knot))
    assert est.theta[:6] == pytest.approx(truth[:6], abs=1e-4)  # noise-free: the truth
    # The hinge is measured by the hops below the knot only (one in seven here): within
    # the memory of ten hops the prior still pulls it a little.
    assert est.theta[6] == pytest.approx(truth[6], rel=0.2)
    # Then hops at one point only: the prediction there stays right, and the directions
    # no longer excited relax back to the prior instead of winding up.
    for _ in range(300):
        est.update(0.0, 0.0, q.evaluate(truth, 0.0, 0.0, knot))
    assert est.predict(0.0, 0.0) == pytest.approx(q.evaluate(truth, 0.0, 0.0, knot),
                                                  abs=1e-5)
    assert est.theta[1:] == pytest.approx(prior[1:], abs=1e-4)


def test_one_wild_hop_is_down_weighted():
    est = q.AnchoredEstimator((0.45, 0.05, 0.05, 0.0, 0.0, 0.0, 0.0), 0.02, 0.0025, 0.9, 3.0)
    for _ in range(50):
        est.update(0.1, 0.1, 0.46)
    before = est.predict(0.1, 0.1)
    weight = est.update(0.1, 0.1, 0.46 + 0.3)  # a 300 ms miss: a mis-detected touchdown
    assert weight < 0.05
    assert abs(est.predict(0.1, 0.1) - before) < 0.01  # moved by less than 10 ms


# --- the law on a synthetic plant ---------------------------------------------------------


def fly(model_law: ModelLaw, demands, plant_period=PERIOD, plant_speed=SPEED, s0=1.8,
        following=True):
    """Hop ``model_law`` on a noise-free plant; the records."""
    t, s, out = 0.0, s0, []
    for k, d in enumerate(demands):
        nxt = demands[k + 1] if following and k + 1 < len(demands) else math.nan
        rec = model_law.on_touchdown(t, d, 0.0, s, nxt)
        out.append(rec)
        t += phys(plant_period, rec.v_c, s)
        s = phys(plant_speed, rec.v_c, s)
    return out


def demands(seed: int, n: int = 60) -> list[float]:
    rng = random.Random(seed)
    return [rng.uniform(0.40, 0.55) for _ in range(n // 3) for _ in range(3)]


def test_the_law_identifies_the_plant_and_meets_reachable_demands_in_one_hop():
    # A prior from the lookup (Eq. 20): tens of ms off this plant.
    m = law(prior_period_coefficients=(), prior_speed_coefficients=(), preview=0)
    assert m.prior_source == "lookup"
    recs = fly(m, demands(1))
    errors = [abs(b.error_s) for a, b in itertools.pairwise(recs)
              if b.hop >= 30 and a.reachable]
    assert len(errors) > 20 and max(errors) < 0.002  # identified: within 2 ms
    for r in recs:
        assert r.law == "model" and r.i_v == 0.0
        assert r.v_c == r.ff_v + r.p_v + r.offset_v or r.saturated


def test_the_same_touchdowns_give_the_same_decisions_bit_for_bit():
    a, b = fly(law(), demands(3)), fly(law(), demands(3))
    assert [dataclasses.astuple(r)[2:] for r in a[1:]] == [
        dataclasses.astuple(r)[2:] for r in b[1:]]  # every float the same (hop 0 has NaN)


def test_a_model_that_stops_rising_is_refused_back_to_the_prior_with_an_event():
    m = law(huber_k=100.0, memory_hops=1000.0, prior_period_sd_s=0.5)
    prior = m.period_model.theta
    t, refused = 0.0, None
    for k in range(200):
        rec = m.on_touchdown(t, 0.45, 0.0, 1.8)
        if m.model_record is not None and m.model_record.refused:
            refused = (k, m.events)
            break
        t += 0.8 - 0.05 * rec.v_c  # a plant whose period falls as V_c rises
    assert refused is not None, "the falling model was never refused"
    k, events = refused
    assert m.period_model.theta == prior
    assert events and events[0].kind == "warning" and "back to the prior" in events[0].text


def test_a_refused_model_hands_the_hop_to_the_paper_law_and_takes_it_back():
    from hopper_rt.control.hop import HopController

    cfg = with_law(CFG, "paper")
    paper = make_hop_controller(cfg)
    assert isinstance(paper, HopController)
    m = ModelLaw(make_lookup(CFG), params(huber_k=100.0, memory_hops=1000.0,
                                          prior_period_sd_s=0.5), -1.5, 10.0, G,
                 fallback=paper)
    t, laws, texts = 0.0, [], []
    for k in range(200):
        falling = k < 100  # a plant whose period falls as V_c rises, then a sane one
        rec = m.on_touchdown(t, 0.45, 0.0, 1.8)
        laws.append(rec.law)
        texts += [e.text for e in m.events]
        t += (0.8 - 0.05 * rec.v_c) if falling else phys(PERIOD, rec.v_c, 1.8)
    first = laws.index("paper")
    assert "model" not in laws[first:first + 2]  # the PI decides from the refusal on
    assert any("handing over to the paper law's PI" in x for x in texts)
    assert laws[-1] == "model" and any("deciding again" in x for x in texts)


def test_no_command_past_the_safety_envelope_of_the_touchdown_speed():
    """The law never commands a stance whose predicted next touchdown is faster than
    ``max_touchdown_speed_m_s``, nor one past the speed model's peak (issue 24: 10 V hops
    in a row on a softer foot faulted the accelerometer)."""
    for fastest in (1.9, 2.2, 10.0):
        m = law(max_touchdown_speed_m_s=fastest, preview=0)
        m.on_touchdown(0.0, 0.45, 0.0, 1.6)
        rec = m.on_touchdown(0.45, 0.62, 0.0, 1.6)  # beyond any command's reach
        u = (rec.v_c - m._scale[0]) / m._scale[1]
        z = m._z(1.6)
        speed = m.speed_model.theta
        assert q.evaluate(speed, u, z) <= fastest + 1e-12
        assert q.slope_u(speed, u, z) >= -1e-12  # on the rising branch
        assert rec.saturated and not rec.reachable
    # When no cap binds: the speed model's peak, or the command's limit before it.
    peak_u = q._extremes(speed, z, m._knot)[1]
    assert rec.v_c == pytest.approx(min(m._scale[0] + m._scale[1] * peak_u, 10.0))


def test_a_hop_that_reads_too_much_on_the_accelerometer_lowers_the_speed_ceiling():
    """The learned envelope (issue 24: on a 30 % softer foot the pad bottoms out past
    1.9 m/s, and the accelerometer reached 150 m/s^2)."""
    m = law(envelope_peak_accel_m_s2=100.0, preview=0)
    m.on_touchdown(0.0, 0.45, 0.0, 2.0)
    rec = m.on_touchdown(0.45, 0.60, 0.0, 1.8, math.nan, 99.0)  # within: nothing learned
    assert m.speed_ceiling_m_s == 2.4 and not m.events
    rec = m.on_touchdown(0.9, 0.60, 0.0, 1.8, math.nan, 120.0)
    touched = m._scale[2] + m._scale[3] * m._z(1.8)  # the hop that read 120 started at 1.8
    assert m.speed_ceiling_m_s == pytest.approx(touched - 0.05, abs=0.02)
    assert "read 120 m/s^2" in m.events[-1].text and "no touchdown faster" in m.events[-1].text
    u = (rec.v_c - m._scale[0]) / m._scale[1]
    assert q.evaluate(m.speed_model.theta, u, m._last[1], m._knot) <= m.speed_ceiling_m_s + 1e-12
    assert rec.saturated  # 0.60 s wants a faster touchdown than the rig now allows
    lowered = m.speed_ceiling_m_s
    m.on_touchdown(1.4, 0.60, 0.0, 1.7, math.nan, float("nan"))  # unknown: nothing learned
    assert m.speed_ceiling_m_s == lowered
    # One spike does not cap the long hops for good: hops within the envelope climb back.
    for k in range(10):
        m.on_touchdown(1.9 + 0.5 * k, 0.60, 0.0, 1.7, math.nan, 50.0)
    assert m.speed_ceiling_m_s == pytest.approx(lowered + 10 * 0.002, abs=1e-12)


def test_a_constant_touchdown_speed_is_smoothed_and_a_jump_is_taken_as_measured():
    m = law(speed_smoothing=0.5, preview=0)
    m.on_touchdown(0.0, 0.45, 0.0, 1.6)
    rec = m.on_touchdown(0.45, 0.45, 0.0, 1.6)
    predicted = m.speed_model.predict(*m._last)  # what the model expected of this hop
    near, far = predicted + 0.01, predicted + 0.3  # 0.4 and 12 noise sd off
    for measured, expected in ((near, 0.5 * (predicted + near)), (far, far)):
        m2 = law(speed_smoothing=0.5, preview=0)
        m2.on_touchdown(0.0, 0.45, 0.0, 1.6)
        m2.on_touchdown(0.45, 0.45, 0.0, 1.6)
        m2.on_touchdown(0.9, 0.45, 0.0, measured)
        assert m2._last[1] == pytest.approx(m2._z(expected), abs=0.02)
    assert rec.law == "model"


def test_the_preview_prepares_a_step_one_hop_cannot_reach():
    seq = [0.40] * 8 + [0.56] * 4  # a step up from short hops: out of one hop's reach
    plain = fly(law(preview=0), seq)
    # V_c alone: this plant knows nothing of retraction (tests/test_retraction.py does).
    ahead = fly(law(preview=1, preview_max_miss_s=0.05, retract_max_m=0.0), seq)
    assert not plain[8].reachable and plain[8].saturated  # at the limit, and missing
    assert ahead[7].prepared and ahead[7].p_v > 0.0  # the hop before spends on speed
    assert ahead[8].touchdown_speed_m_s > plain[8].touchdown_speed_m_s
    step_plain, step_ahead = abs(plain[9].error_s), abs(ahead[9].error_s)
    both_plain = plain[8].error_s ** 2 + plain[9].error_s ** 2
    both_ahead = ahead[8].error_s ** 2 + ahead[9].error_s ** 2
    assert step_ahead < step_plain and both_ahead < both_plain
    assert abs(ahead[8].error_s) <= 0.05 + 1e-9  # the prepared hop's miss, as allowed


def test_bad_inputs_are_one_line_errors():
    m = law()
    with pytest.raises(ModelError, match="touchdown_speed_m_s"):
        m.on_touchdown(0.0, 0.45, 0.0, math.nan)
    m.on_touchdown(0.0, 0.45, 0.0, 1.8)
    with pytest.raises(ModelError, match="after the previous touchdown"):
        m.on_touchdown(0.0, 0.45, 0.0, 1.8)
    falling = (0.8, -0.05, 0.1, 0.0, 0.0, 0.0)
    with pytest.raises(ModelError, match="does not rise"):
        law(prior_period_coefficients=falling, prior_speed_coefficients=SPEED)


def test_the_lookup_prior_states_its_assumptions():
    """The lookup prior: at a steady state of the lookup it gives about the lookup's period
    (within the quadratic's 12 ms of fit error), and dT/ds there is 2 c / g."""
    p = params()
    period, _ = prior_from_lookup(make_lookup(CFG), -1.5, 10.0, p, G)
    lk = make_lookup(CFG)
    t = 0.47
    v, s = lk(t), 0.5 * G * (t - p.contact_time_s)
    assert phys(period, v, s) == pytest.approx(t, abs=0.013)  # measured: 11.5 ms
    ds = 1e-3
    slope = (phys(period, v, s + ds) - phys(period, v, s - ds)) / (2 * ds)
    assert slope == pytest.approx(2 * p.speed_carryover / G, rel=0.1)


# --- the config --------------------------------------------------------------------------


@pytest.mark.parametrize(("body", "message"), [
    ("speed_min_m_s = 3.0", "speed_max_m_s = 2.7: must be at least 0.1 m/s above "
                            "speed_min_m_s = 3"),
    ("prior_period_coefficients = [0.8, 'a', 0, 0, 0, 0]", "must be a list of numbers"),
    ("prior_period_coefficients = [1.0, 2.0]", "must hold 7 numbers"),
    ("preview = 2", "preview = 2"),
    ("memory_hops = 0.5", "memory_hops = 0.5"),
])
def test_model_knobs_are_validated_on_load(tmp_path, body, message):
    from hopper_rt.errors import ConfigError

    f = tmp_path / "bad.toml"
    f.write_text(f"[controller.model]\n{body}\n")
    with pytest.raises(ConfigError, match=message):
        load_config(f)


def test_the_law_is_chosen_by_config():
    assert make_hop_controller(with_law(CFG, "paper")).name == "paper"
    assert make_hop_controller(with_law(CFG, "model")).name == "model"
    assert CFG.controller.hop.law == "model"  # the default (README, run --help)


# --- scoring ------------------------------------------------------------------------------


def hop(n, demand, error, *, reachable=True, prepared=False, saturated=False):
    """A hop record: decided at touchdown ``n`` for ``demand``; closes hop ``n - 1`` with
    ``error``."""
    from hopper_rt.records import HopRecord

    return HopRecord(n, 0.5 * n, 0.5, 0.5, error, demand, 4.0, 4.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                     saturated, False, reachable=reachable, prepared=prepared)


def test_steps_are_scored_by_what_the_law_judged_and_prepared():
    from hopper_rt.metrics import tracking

    d = [0.45] * 3 + [0.55] * 3 + [0.40] * 3 + [0.50] * 3
    recs = [hop(0, d[0], math.nan)]
    # Hop 2 prepares the step at hop 3 (met: 4 ms); the step at hop 6 is out of reach
    # (missed by 30 ms, then met); the step at hop 9 is feasible and missed twice.
    hop_errors = [0.0, 0.001, 0.012, 0.004, 0.001, 0.0, 0.030, 0.002, 0.001, 0.015, 0.011]
    for n in range(1, 12):  # record n closes hop n - 1
        recs.append(hop(n, d[n], hop_errors[n - 1], prepared=n == 2, reachable=n != 6,
                        saturated=n == 6))
    t = tracking(recs, skip=1, step_tolerance_s=0.010)
    assert (t.steps, t.steps_within_one_hop, t.steps_within_two_hops) == (3, 1, 2)
    assert (t.steps_infeasible, t.steps_feasible_within_one_hop) == (2, 0)
    assert (t.steps_prepared, t.steps_prepared_met) == (1, 1)
    assert (t.saturated_hops, t.prepared_hops) == (1, 1)
    free = [e for k, e in enumerate(hop_errors) if k >= 1 and k not in (2, 6)]
    assert t.rms_error_unconstrained_s == pytest.approx(
        math.sqrt(sum(e * e for e in free) / len(free)))


# --- on the sim ---------------------------------------------------------------------------


def test_on_the_sim_the_model_law_tracks_random_demands_and_logs_its_model(tmp_path):
    from hopper_rt.mcaplog import read_messages
    from hopper_rt.run import RunOptions, execute

    log = tmp_path / "model.mcap"
    s = execute(CFG, RunOptions(driver="sim", fast=True, hops=60, seed=1,
                                demand="random:0.38:0.57", log_path=log, print_hops=False))
    t = s.tracking
    assert s.exit_code == 0 and s.law == "model"
    # Measured 2.2 ms (hops neither saturated nor prepared) and 4.0 ms (non-saturated);
    # the paper law on the same run: 10.0 ms.
    assert t.rms_error_unconstrained_s < 0.004 and t.rms_error_unsaturated_s < 0.006
    # Judged by the fixed yardstick, not by the law: measured 11 of 12 reachable steps met
    # in one hop (the law's own verdict: 12 of the 13 it judged feasible).
    assert t.steps_prepared > 0 and t.steps_reachable >= 10
    assert t.steps_reachable_within_one_hop >= t.steps_reachable - 1
    hops = [m for _, _, m in read_messages(log, ["/hop"])]
    models = [m for _, _, m in read_messages(log, ["/controller/model"])]
    assert {h["law"] for h in hops} == {"model"}
    assert [m["hop"] for m in models] == [h["hop"] for h in hops[1:]]  # one per closed hop
    assert not any(m["refused"] for m in models)
    # The prediction logged at each touchdown against the period that hop then had.
    misses = [abs(b["period_s"] - a["predicted_period_s"])
              for a, b in itertools.pairwise(hops) if a["hop"] >= 5]
    assert sorted(misses)[len(misses) // 2] < 0.003  # median


def test_replay_with_the_other_law_says_what_it_would_have_commanded(tmp_path):
    from hopper_rt.run import RunOptions, execute
    from replay import replay

    log = tmp_path / "m.mcap"
    execute(CFG, RunOptions(driver="sim", fast=True, hops=15, seed=2, demand="steps:0.45,0.5",
                            log_path=log, print_hops=False))
    same = replay(log)
    assert same.identical  # the model law replays bit for bit
    paper = tmp_path / "paper.toml"
    paper.write_text('[controller.hop]\nlaw = "paper"\n')
    other = replay(log, paper)
    assert other.changed and other.valve_ticks > 0
    changed = [h for h in other.hops if h.changed]
    assert changed and all(h.replayed["kp_v_per_s"] == CFG.controller.hop.kp_v_per_s
                           for h in changed[:1])


@pytest.mark.parametrize("demand, ground, limit_s", [
    ("0.472", "hard", 0.0005),  # measured 0.13 ms (0.62 ms on the measured speed alone)
    ("0.55", "soft", 0.001),    # measured 0.43 ms (16.0 ms with the old whole-box check)
])
def test_a_constant_demand_is_held_on_hard_and_on_soft_ground(demand, ground, limit_s):
    from hopper_rt.run import RunOptions, execute

    s = execute(CFG, RunOptions(driver="sim", fast=True, hops=60, seed=1, demand=demand,
                                ground=ground, log=False, print_hops=False))
    assert s.exit_code == 0 and s.law == "model"
    assert s.tracking.rms_error_s < limit_s
    assert s.loop.model_refusals <= 3


def test_a_softer_foot_is_not_driven_into_a_sensor_fault():
    """Issue 24: on a 9100 N/m foot, random demands (seed 34) faulted at hop 50,
    "accelerometer 153.1 m/s^2, limit 150", after two 10 V hops in a row."""
    from hopper_rt.config import with_overrides
    from hopper_rt.run import RunOptions, execute

    cfg = with_overrides(CFG, {"rig.foot.stiffness_n_m": 9100.0})
    s = execute(cfg, RunOptions(driver="sim", fast=True, hops=60, seed=34,
                                demand="random:0.38:0.57", log=False, print_hops=False))
    assert s.fault is None and s.exit_code == 0
    # Measured: the fastest touchdown 2.03 m/s once the envelope learned from the
    # accelerometer (without it: 2.14 m/s, and "accelerometer 150.2 m/s^2" at hop 27).
    assert max(h.touchdown_speed_m_s for h in s.loop.hop_records) < 2.1
    assert s.loop.longest_refusal_hops <= 2  # issue 24: no refusal lasting more than 2 hops


def test_the_model_law_takes_demands_past_the_lookups_range():
    """Issue 38 (3): the lookup's envelope (Eq. 20's fit range, 0.38-0.57 s) clipped
    demands the rig reaches; the model law is given [controller.model] demand_min_s ..
    demand_max_s and judges each hop's reach itself. Logs from before replay with the
    lookup's envelope."""
    from hopper_rt.config import load_config, with_overrides
    from hopper_rt.control.controller import HopperController
    from hopper_rt.demand import DemandSchedule
    from replay.log import config_from_toml

    cfg = with_overrides(load_config(), {"controller.hop.law": "model"})
    demand = DemandSchedule((0.60,), 1, 0, "0.60")
    assert HopperController(cfg, demand).envelope == (0.33, 0.63)
    assert HopperController(cfg, demand)._clip(0.60) == (0.60, False)
    lookup = with_overrides(cfg, {"controller.model.envelope": "lookup"})
    lo, hi = HopperController(lookup, demand).envelope
    assert (lo, hi) == pytest.approx((0.38, 0.57), abs=1e-9)
    paper = with_overrides(cfg, {"controller.hop.law": "paper"})
    assert HopperController(paper, demand).envelope == pytest.approx((0.38, 0.57), abs=1e-9)
    old = config_from_toml('[controller.hop]\nlaw = "model"\n[controller.model]\npreview = 1\n')
    assert old.controller.model.envelope == "lookup"
