"""HopperController on scripted sample streams: phases, hop decisions, clips, faults, and
bit-for-bit determinism on a sample stream recorded from the sim."""

from __future__ import annotations

import dataclasses
import itertools
import math

import pytest
from scripted import SCRIPTED_CONFIG, with_law

from drivers.base import RawSample, ValveCommand
from drivers.scaling import Scaling
from hopper_rt.config import with_overrides
from hopper_rt.control.controller import HopperController
from hopper_rt.control.leg import JointCommand
from hopper_rt.demand import DemandSchedule, parse_demand
from hopper_rt.records import FLIGHT, STANCE

# Scripted, noise-free samples: no frozen-sensor checks. The paper law, whose terms these
# tests check (the model law has tests of its own, test_model_law.py); touchdowns dated at
# their onset.
CFG = with_overrides(with_law(SCRIPTED_CONFIG, "paper"), {"controller.phase.detector": "onset"})
SCALING = Scaling(CFG.rig.scaling)
HOME = (CFG.rig.home.hip_rad, CFG.rig.home.knee_rad)
G = CFG.rig.scaling.accel.g_m_s2
TIMEOUT = CFG.controller.phase.stance_timeout_s  # 0.14 s
SAFE = ValveCommand(0.0, 0.0, False)


def raw(tick: int, accel: float, theta1: float = HOME[0], theta2: float = HOME[1],
        beam: float = 0.0) -> RawSample:
    """A sample as a device would give it: through the scaling's inverse functions."""
    hip, knee = SCALING.encoder_counts(theta1, theta2)
    pot = SCALING.stringpot_counts(SCALING.stringpot_volts(beam))
    return RawSample(tick * 1000, tick, hip, knee, pot, SCALING.accel_counts(accel))


def t_of(tick: int) -> float:
    return tick * 1000 * 1e-6  # how the scaling turns board time (us) into seconds


def accel_trace(touchdowns: list[int], ticks: int) -> list[float]:
    """Free fall (0 m/s^2) in flight, a 3 g spike at each touchdown tick, 1 g after it
    until the next touchdown's flight (the stance timeout ends stance, not the trace)."""
    acc = [0.0] * ticks
    for td in touchdowns:
        acc[td] = 3.0 * G
        for k in range(td + 1, min(td + 120, ticks)):
            acc[k] = G
    return acc


def constant(period_s: float) -> DemandSchedule:
    return DemandSchedule((period_s,), 1, 0, str(period_s))


def feed(controller: HopperController, samples):
    return [controller.step(s) for s in samples]


def bits(obj) -> tuple:
    """A record's fields with floats as their exact hex form (NaN-safe equality)."""
    return tuple(v.hex() if isinstance(v, float) else v
                 for v in (getattr(obj, f.name) for f in dataclasses.fields(obj)))


def expected_liftoff(td: int) -> int:
    """The first tick whose time since the touchdown exceeds the stance timeout: dated at
    its onset, the last flight sample before the spike at ``td`` (a jump in one sample)."""
    k = td + 1
    while not t_of(k) - t_of(td - 1) > TIMEOUT:
        k += 1
    return k


# --- phases and hops on a synthetic accelerometer trace -----------------------------------

TOUCHDOWNS = [100, 500, 900]
TICKS = 1200


@pytest.fixture(scope="module")
def scripted():
    controller = HopperController(CFG, constant(0.45))
    samples = [raw(k, a) for k, a in enumerate(accel_trace(TOUCHDOWNS, TICKS))]
    return controller, feed(controller, samples)


def test_phase_changes_at_the_right_ticks(scripted):
    _, outs = scripted
    liftoffs = [expected_liftoff(td) for td in TOUCHDOWNS]
    assert liftoffs[0] - TOUCHDOWNS[0] in (139, 140)
    phase = [o.state.phase for o in outs]
    expected = [FLIGHT] * TICKS
    for td, lo in zip(TOUCHDOWNS, liftoffs, strict=True):
        expected[td:lo] = [STANCE] * (lo - td)
    assert phase == expected
    texts = {k: [e.text for e in o.events if e.kind == "phase"] for k, o in enumerate(outs)}
    for n, (td, lo) in enumerate(zip(TOUCHDOWNS, liftoffs, strict=True)):
        assert texts[td] == [f"touchdown, hop {n}"]
        assert texts[lo] == [f"lift-off, hop {n}"]
    assert sum(len(v) for v in texts.values()) == 2 * len(TOUCHDOWNS)


def test_a_hop_record_exactly_at_each_touchdown(scripted):
    _, outs = scripted
    at = [k for k, o in enumerate(outs) if o.hop is not None]
    assert at == TOUCHDOWNS
    hops = [outs[k].hop for k in at]
    assert [h.hop for h in hops] == [0, 1, 2]
    # Dated at each spike's onset: the flight sample before it.
    dated = [t_of(k - 1) for k in TOUCHDOWNS]
    assert [h.touchdown_s for h in hops] == dated
    assert math.isnan(hops[0].period_s) and math.isnan(hops[0].error_s)
    assert hops[0].p_v == 0.0 and hops[0].i_v == 0.0  # pure feed-forward at the first
    for h, (a, b) in zip(hops[1:], itertools.pairwise(dated), strict=True):
        assert h.period_s == b - a  # 0.4 s
        assert h.demand_s == 0.45 and h.next_demand_s == 0.45
        assert h.error_s == h.demand_s - h.period_s


def test_unsaturated_v_c_is_exactly_the_sum_of_its_terms(scripted):
    controller, outs = scripted
    for k in TOUCHDOWNS:
        h = outs[k].hop
        assert not h.saturated and not h.demand_clipped
        assert h.v_c == h.ff_v + h.p_v + h.i_v + h.offset_v
        assert h.ff_v == controller.lookup(0.45)
        assert h.kp_v_per_s == CFG.controller.hop.kp_v_per_s  # constant demand: no adaptation
    # Hop 1: 50 ms too short -> P = K_P * 0.05 s, I = K_I * 0.05 s.
    h1 = outs[TOUCHDOWNS[1]].hop
    gains = CFG.controller.hop
    assert h1.p_v == pytest.approx(gains.kp_v_per_s * 0.05, abs=1e-9)
    assert h1.i_v == pytest.approx(gains.ki_v_per_s * 0.05, abs=1e-9)


def test_the_stance_knee_command_is_the_hops_v_c(scripted):
    _, outs = scripted
    for td in TOUCHDOWNS:
        v_c = outs[td].hop.v_c
        for o in outs[td:expected_liftoff(td)]:
            assert o.command.knee_v == v_c and o.command_record.v_c == v_c
            assert o.command.armed and o.fault is None


def test_flight_commands_drive_to_home_and_are_armed(scripted):
    _, outs = scripted
    # P control to home from the (quantised) home reading: a fraction of a millivolt.
    s = SCALING.scale(raw(0, 0.0))
    f = CFG.controller.flight
    first = outs[0]
    assert first.command.armed and first.fault is None
    assert first.command.knee_v == f.knee_kp_v_per_rad * (HOME[1] - s.theta2_rad)
    assert first.command.hip_v == pytest.approx(f.hip_kp_v_per_rad * (HOME[0] - s.theta1_rad),
                                                abs=1e-12)
    assert abs(first.command.hip_v) < 0.01 and abs(first.command.knee_v) < 0.01
    assert first.command_record.knee_ref_rad == HOME[1]


def test_saturated_command_is_flagged_and_clamped():
    controller = HopperController(CFG, constant(0.57))
    # Touchdowns 0.3 s apart against a 0.57 s demand: P = 60 * 0.27 = 16 V > 10 V.
    trace = accel_trace([100, 400], 420)
    outs = feed(controller, [raw(k, a) for k, a in enumerate(trace)])
    h = outs[400].hop
    assert h.saturated and h.v_c == CFG.controller.hop.v_c_max_v
    assert h.ff_v + h.p_v + h.i_v + h.offset_v > h.v_c
    assert outs[401].command.knee_v == 10.0  # the DAC's end, held in stance


@pytest.mark.parametrize(("asked", "clipped_to"), [(0.7, 0.57), (0.3, 0.38)])
def test_a_demand_outside_the_envelope_is_clipped_and_warned(asked, clipped_to):
    controller = HopperController(CFG, constant(asked))
    lo, hi = controller.envelope
    assert (lo, hi) == pytest.approx((0.38, 0.57), abs=1e-9)
    trace = accel_trace([50], 60)
    outs = feed(controller, [raw(k, a) for k, a in enumerate(trace)])
    h = outs[50].hop
    assert h.demand_clipped and h.next_demand_s == pytest.approx(clipped_to, abs=1e-9)
    warnings = [e for e in outs[50].events if e.kind == "warning"]
    assert len(warnings) == 1
    text = warnings[0].text
    assert "\n" not in text and f"demand {asked:.3f} s clipped to {clipped_to:.3f} s" in text
    assert warnings[0].t_s == t_of(50)
    # Not clipped: no warning.
    ok = HopperController(CFG, constant(0.45))
    out = feed(ok, [raw(k, a) for k, a in enumerate(trace)])[50]
    assert not out.hop.demand_clipped and [e.kind for e in out.events] == ["phase"]


# --- faults ----------------------------------------------------------------------------------


def _fault_case(controller, bad: dict):
    samples = [raw(k, 0.0) for k in range(20)]
    samples[12] = raw(12, **({"accel": 0.0} | bad))
    outs = feed(controller, samples)
    assert all(o.fault is None and o.command.armed for o in outs[:12])
    return outs[12]


def _assert_safe(out, name):
    assert out.command == SAFE
    assert out.fault is not None and name in out.fault and "\n" not in out.fault
    assert out.state is None and out.hop is None and out.events == ()
    assert out.command_record.armed is False
    assert (out.command_record.hip_v, out.command_record.knee_v) == (0.0, 0.0)


@pytest.mark.parametrize(("bad", "name"), [
    ({"theta1": 2.0}, "theta1 (hip encoder)"),
    ({"theta2": 0.5}, "theta2 (knee encoder)"),
    ({"accel": 155.0}, "accelerometer"),
])
def test_a_sensor_fault_gives_the_safe_command_in_the_same_tick(bad, name):
    _assert_safe(_fault_case(HopperController(CFG, constant(0.45)), bad), name)


def test_a_beam_fault_gives_the_safe_command_in_the_same_tick():
    # The string pot's ADC spans only +/-0.3 rad (0-10 V at 0.06 rad/V), inside the default
    # plausible +/-0.45 rad, so the beam check needs a narrower range to be reachable.
    cfg = dataclasses.replace(CFG, safety=dataclasses.replace(CFG.safety, beam_max_rad=0.2))
    _assert_safe(_fault_case(HopperController(cfg, constant(0.45)), {"beam": 0.25}),
                 "beam angle (string pot)")


def test_a_non_finite_joint_command_is_a_fault_in_the_same_tick(monkeypatch):
    controller = HopperController(CFG, constant(0.45))
    samples = [raw(k, 0.0) for k in range(10)]
    outs = feed(controller, samples[:5])
    monkeypatch.setattr(controller.leg, "flight",
                        lambda t1, t2: JointCommand(math.nan, 0.0, HOME[0], HOME[1]))
    out = controller.step(samples[5])
    assert out.command == SAFE and "non-finite valve command" in out.fault
    assert out.state is not None  # the sample itself was fine
    assert all(o.fault is None for o in outs)


# --- determinism on a recorded stream --------------------------------------------------------


@pytest.fixture(scope="module")
def recorded():
    """3 s of the sim under the product controller: the sample stream and what it did."""
    from drivers.sim.backend import SimBackend

    demand = parse_demand("random:0.40:0.55", seed=3, hops=20, step_hops=6, random_hold=2,
                          start_hops=2)
    controller = HopperController(CFG, demand)
    samples, outs = [], []
    with SimBackend(CFG, seed=5) as sim:
        for _ in range(3000):
            sample = sim.read()
            out = controller.step(sample)
            sim.write(out.command)
            samples.append(sample)
            outs.append(out)
    return demand, samples, outs


def _trace(outs) -> list:
    return [(bits(o.command), bits(o.command_record), o.state and bits(o.state),
             o.hop and bits(o.hop), tuple(bits(e) for e in o.events), o.fault) for o in outs]


def test_same_stream_gives_bit_identical_commands_and_records(recorded):
    demand, samples, outs = recorded
    hops = [o.hop for o in outs if o.hop is not None]
    assert len(hops) >= 5  # it hopped: the stream exercises touchdowns and stances
    a = feed(HopperController(CFG, demand), samples)
    b = feed(HopperController(CFG, demand), samples)
    assert _trace(a) == _trace(b) == _trace(outs)


def test_a_changed_stream_changes_the_commands(recorded):
    demand, samples, _ = recorded
    a = _trace(feed(HopperController(CFG, demand), samples))
    nudged = list(samples)
    nudged[1000] = dataclasses.replace(nudged[1000], hip_counts=nudged[1000].hip_counts + 1)
    b = _trace(feed(HopperController(CFG, demand), nudged))
    assert a[:1000] == b[:1000] and a != b


def test_a_sensor_clock_that_goes_backwards_is_a_fault():
    """Every time-based rule (flight lockout, stance timeout, frozen sensors, the hop
    periods) assumes time goes on: a sample from before the last one ends the run safe."""
    controller = HopperController(CFG, constant(0.45))
    outs = feed(controller, [raw(k, 0.0) for k in range(10)] + [raw(5, 0.0)])
    assert all(o.fault is None for o in outs[:10])
    assert outs[10].fault.startswith("sensor clock went backwards: 0.005000 s after 0.009000")
    assert outs[10].command == SAFE
