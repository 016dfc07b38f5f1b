"""The model law's second lever: a flight that ends with the leg retracted (issue 24)."""

from __future__ import annotations

import math

import pytest
from test_model_law import PERIOD, SPEED, law, phys

from hopper_rt.config import load_config, with_overrides
from hopper_rt.control import retraction as r
from hopper_rt.control.leg import LegController
from hopper_rt.run import RunOptions, execute

CFG = load_config()
G = 9.81


def test_a_retracted_flight_falls_further_by_ballistics():
    # From an apex 0.10 m above the home-depth touchdown, 2 cm more to fall.
    h, extra = 0.10, 0.02
    home = math.sqrt(2.0 * G * h)
    speed, delay = r.retracted(home, extra, G)
    assert speed == pytest.approx(math.sqrt(2.0 * G * (h + extra)), rel=1e-12)
    assert delay == pytest.approx(math.sqrt(2.0 * (h + extra) / G) - math.sqrt(2.0 * h / G),
                                  rel=1e-12)
    back, back_delay = r.home_equivalent(speed, extra, G)
    assert back == pytest.approx(home, rel=1e-12) and back_delay == pytest.approx(delay)
    assert r.retracted(home, 0.0, G) == (home, 0.0)  # no retraction: the same bits


def test_the_stance_gain_is_the_fitted_one_at_full_command_and_nil_below_its_start():
    # Fitted to 18, 30, 38, 41 ms at 10 V for 1-4 cm (the module's docstring).
    for cm, ms in ((1, 18.0), (2, 30.0), (3, 38.0), (4, 41.0)):
        assert r.stance_gain(cm / 100, 10.0, 10.0)[0] * 1e3 == pytest.approx(ms, abs=1.0)
    assert r.stance_gain(0.02, r.STANCE_FROM_V, 10.0) == (0.0, 0.0)
    assert r.stance_gain(0.0, 10.0, 10.0) == (0.0, 0.0)
    low, high = r.stance_gain(0.02, 7.0, 10.0), r.stance_gain(0.02, 9.0, 10.0)
    assert 0.0 < low[0] < high[0] and 0.0 < low[1] < high[1]


@pytest.mark.parametrize("retract_m", [0.0, 0.01, 0.04])
def test_the_flight_reference_holds_the_foot_under_the_hip_that_much_higher(retract_m):
    g = CFG.rig.geometry
    leg = LegController(CFG.controller.flight, CFG.controller.stance, CFG.rig, 0.001, 0.2)
    leg.shaper = None  # the reference itself, not its shaped approach
    home = leg.flight(0.0, 0.0)
    cmd = leg.flight(0.0, 0.0, retract_m=retract_m)
    x = (g.thigh_length_m * math.sin(cmd.hip_ref_rad)
         + g.shank_length_m * math.sin(cmd.hip_ref_rad + cmd.knee_ref_rad))
    z = -(g.thigh_length_m * math.cos(cmd.hip_ref_rad)
          + g.shank_length_m * math.cos(cmd.hip_ref_rad + cmd.knee_ref_rad))
    assert x == pytest.approx(0.0, abs=2e-5)  # the config's home pose: 0.01 mm off
    assert z == pytest.approx(leg.derived()["leg.home_z_m"] + retract_m, abs=1e-12)
    assert (cmd.knee_ref_rad < home.knee_ref_rad) == (retract_m > 0.0)  # bent further


def fly_retracting(model_law, demands, s0=1.8, stance_gain=1.0):
    """Hop on a noise-free plant that obeys the retraction's model (ballistics and the
    stance gain, times ``stance_gain``); the records."""
    t, s, retract, out = 0.0, s0, 0.0, []
    for k, d in enumerate(demands):
        nxt = demands[k + 1] if k + 1 < len(demands) else math.nan
        rec = model_law.on_touchdown(t, d, 0.0, s, nxt)
        out.append(rec)
        gain_s, gain_m_s = (stance_gain * g for g in r.stance_gain(retract, rec.v_c, 10.0))
        s_next, delay = r.retracted(phys(SPEED, rec.v_c, s) + gain_m_s, rec.retract_m, G)
        t += phys(PERIOD, rec.v_c, s) + gain_s + delay
        s, retract = s_next, rec.retract_m
    return out


def test_the_preview_retracts_the_leg_for_a_step_v_c_cannot_prepare():
    seq = [0.40] * 10 + [0.56] * 4  # a step up from short hops: out of one hop's reach
    without = fly_retracting(law(retract_max_m=0.0), seq)
    withit = fly_retracting(law(retract_max_m=0.04), seq)
    assert all(h.retract_m == 0.0 for h in without)
    # The hop before the step (to touch down faster, with more stroke) and the step hop
    # itself (its flight ends later), nothing else.
    assert [h.hop for h in withit if h.retract_m > 0.0] == [9, 10]
    assert all(0.0 < withit[k].retract_m <= 0.04 and withit[k].prepared for k in (9, 10))
    # The step hop (hop 10, scored at touchdown 11) and both hops together.
    assert abs(withit[11].error_s) < 0.5 * abs(without[11].error_s)
    both = [sum(h[k].error_s ** 2 for k in (10, 11)) for h in (without, withit)]
    assert both[1] < 0.5 * both[0]
    assert abs(withit[10].error_s) <= CFG.controller.model.preview_max_miss_s + 1e-9
    ceiling = CFG.controller.model.max_touchdown_speed_m_s
    assert max(h.touchdown_speed_m_s for h in withit) <= ceiling


def test_a_demand_it_can_meet_is_met_at_the_home_pose():
    recs = fly_retracting(law(), [0.45] * 12 + [0.48] * 12)
    assert all(h.retract_m == 0.0 for h in recs)


def test_on_the_sim_the_retraction_meets_a_step_that_v_c_alone_misses():
    """Closed loop: 0.40 s then 0.57 s (from hop 10): the step hop's error."""
    def step_errors(retract_max_m):
        cfg = with_overrides(CFG, {"controller.model.retract_max_m": retract_max_m,
                                   "run.step_hops": 10})
        s = execute(cfg, RunOptions(driver="sim", fast=True, hops=20, seed=1,
                                    demand="steps:0.40,0.57", log=False, print_hops=False))
        assert s.fault is None
        return s.loop.hop_records
    without, withit = step_errors(0.0), step_errors(CFG.controller.model.retract_max_m)
    step = next(h.hop for h in withit if h.hop > 0 and h.demand_s > 0.5)  # scored there
    assert any(h.retract_m > 0.0 for h in withit[step - 2:step])
    # Measured: the first hop at 0.57 s 46 ms short at the home pose, 14 ms retracted
    # (the prepared hop before it 27 and 4 ms long).
    assert abs(withit[step].error_s) < 0.5 * abs(without[step].error_s)
    assert abs(withit[step - 1].error_s) < abs(without[step - 1].error_s)


@pytest.mark.parametrize("retract_m", [0.005, 0.02, 0.03])
@pytest.mark.parametrize("target_s", [0.40, 0.47, 0.52, 0.56, 0.60])
def test_a_retracted_stance_is_solved_for_the_period_its_prediction_gives(retract_m, target_s):
    m = law()
    m.on_touchdown(0.0, 0.45, 0.0, 1.6)
    for z in (-0.5, 0.0, 0.4):
        u, ok = m._solve(z, retract_m, target_s)
        if ok:  # the prediction of the solved command is the target
            assert m._predict(u, z, retract_m, 0.0)[0] == pytest.approx(target_s, abs=1e-9)
        else:  # out of reach: the limit, and even it falls short
            assert u == 1.0 and m._predict(u, z, retract_m, 0.0)[0] < target_s


def _late_step_errors(model_law, plant_gain):
    """The errors of the hops that started retracted over the last two of eight
    0.40 -> 0.56 s cycles, s (record ``k`` retracts the flight that starts hop ``k + 1``,
    whose error record ``k + 2`` holds)."""
    recs = fly_retracting(model_law, ([0.40] * 4 + [0.56] * 4) * 8, stance_gain=plant_gain)
    return [abs(recs[k + 2].error_s) for k in range(48, len(recs) - 2)
            if recs[k].retract_m > 0.0]


def test_the_stance_gain_scale_follows_what_the_rig_shows(monkeypatch):
    """Rigs whose retracted stances gain less or more than the nominal sim's: the scale
    orders them (it also takes up the model's own error at those hops, so it is not the
    plant's gain itself; its effect on tracking is measured by `bench robustness`, the
    -30 % foot); with its rate at 0 it stays at the fitted gain."""
    import hopper_rt.control.model_law as ml

    scales = []
    for plant_gain in (0.5, 1.0, 1.3):
        m = law()
        _late_step_errors(m, plant_gain)
        scales.append(m.stance_gain_scale)
    assert 0.0 < scales[0] < scales[1] < scales[2] <= ml.STANCE_GAIN_SCALE_MAX
    assert scales[0] < 0.85 and scales[2] > 0.95  # measured 0.76, 0.94, 1.00
    monkeypatch.setattr(ml, "STANCE_GAIN_RATE", 0.0)
    fixed = law()
    _late_step_errors(fixed, 0.5)
    assert fixed.stance_gain_scale == 1.0
