"""Safety: command clamps (DAC range, soft stroke limits) and implausible-sensor faults."""

from __future__ import annotations

import math

import pytest

from drivers.base import RawSample
from drivers.scaling import ScaledSample, Scaling
from hopper_rt.config import load_config
from hopper_rt.control.safety import FreezeWatch, Safety

CFG = load_config()
S = CFG.safety  # hip -0.25..1.30, knee -1.65..-0.08, margin 0.25, beam +/-0.45, accel 150
RANGE_V = CFG.rig.scaling.dac.range_v  # 10 V
HIP_MID, KNEE_MID = CFG.rig.home.hip_rad, CFG.rig.home.knee_rad  # inside both limits


@pytest.fixture
def safety():
    return Safety(S, RANGE_V)


def sample(theta1=HIP_MID, theta2=KNEE_MID, beam=0.0, accel=9.80665) -> ScaledSample:
    return ScaledSample(t_s=1.0, seq=1000, theta1_rad=theta1, theta2_rad=theta2,
                        beam_rad=beam, accel_m_s2=accel, status=0)


# --- clamps ----------------------------------------------------------------------------------


@pytest.mark.parametrize(("asked", "got"), [
    (12.0, 10.0), (-12.0, -10.0), (10.0, 10.0), (-10.0, -10.0), (1e9, 10.0), (-1e9, -10.0),
    (math.nextafter(10.0, 11.0), 10.0), (3.25, 3.25), (-0.5, -0.5), (0.0, 0.0),
])
def test_dac_range_both_signs_both_valves(safety, asked, got):
    hip, knee, clamped = safety.clamp(asked, asked, HIP_MID, KNEE_MID)
    assert (hip, knee) == (got, got)
    assert clamped is (got != asked)


def test_only_the_offending_valve_is_clamped(safety):
    assert safety.clamp(11.0, 2.0, HIP_MID, KNEE_MID) == (10.0, 2.0, True)
    assert safety.clamp(2.0, -11.0, HIP_MID, KNEE_MID) == (2.0, -10.0, True)
    assert safety.clamp(2.0, -3.0, HIP_MID, KNEE_MID) == (2.0, -3.0, False)


@pytest.mark.parametrize("joint", ["hip", "knee"])
@pytest.mark.parametrize("past", [0.0, 0.05, 0.3])  # at the limit, a little and far past it
def test_soft_limit_zeroes_only_the_direction_driving_further(safety, joint, past):
    low, high = ((S.hip_soft_min_rad, S.hip_soft_max_rad) if joint == "hip"
                 else (S.knee_soft_min_rad, S.knee_soft_max_rad))

    def clamp(volts, angle):
        if joint == "hip":
            out = safety.clamp(volts, 0.0, angle, KNEE_MID)
            return out[0], out[2]
        out = safety.clamp(0.0, volts, HIP_MID, angle)
        return out[1], out[2]

    # At or past the high limit: extending (positive) is zeroed, retracting is allowed.
    assert clamp(4.0, high + past) == (0.0, True)
    assert clamp(-4.0, high + past) == (-4.0, False)
    assert clamp(15.0, high + past) == (0.0, True)
    assert clamp(-15.0, high + past) == (-10.0, True)  # still the DAC range
    # At or past the low limit: retracting (negative) is zeroed, extending is allowed.
    assert clamp(-4.0, low - past) == (0.0, True)
    assert clamp(4.0, low - past) == (4.0, False)
    # Just inside either limit nothing is zeroed.
    assert clamp(4.0, math.nextafter(high, -math.inf)) == (4.0, False)
    assert clamp(-4.0, math.nextafter(low, math.inf)) == (-4.0, False)


def test_a_zero_command_at_a_limit_is_not_a_clamp(safety):
    assert safety.clamp(0.0, 0.0, S.hip_soft_max_rad, S.knee_soft_min_rad) == (0.0, 0.0, False)


@pytest.mark.parametrize(("hip", "knee"), [
    (math.nan, 0.0), (0.0, math.nan), (math.inf, 0.0), (0.0, -math.inf), (math.nan, math.inf),
])
def test_non_finite_command_raises_value_error(safety, hip, knee):
    with pytest.raises(ValueError, match="non-finite valve command") as info:
        safety.clamp(hip, knee, HIP_MID, KNEE_MID)
    assert "\n" not in str(info.value)


def test_the_dac_range_follows_its_config():
    five = Safety(S, 5.0)
    assert five.clamp(7.0, -7.0, HIP_MID, KNEE_MID) == (5.0, -5.0, True)


# --- sensor checks ---------------------------------------------------------------------------


def test_a_plausible_sample_passes(safety):
    assert safety.check_sample(sample()) is None
    # The sensor margin: a joint a little past its soft limit is not yet a fault.
    m = S.sensor_margin_rad
    assert safety.check_sample(sample(theta1=S.hip_soft_max_rad + 0.9 * m,
                                      theta2=S.knee_soft_min_rad - 0.9 * m,
                                      beam=S.beam_max_rad, accel=-S.accel_limit_m_s2)) is None


@pytest.mark.parametrize(("fields", "names"), [
    ({"theta1": S.hip_soft_max_rad + S.sensor_margin_rad + 0.01}, "theta1 (hip encoder)"),
    ({"theta1": S.hip_soft_min_rad - S.sensor_margin_rad - 0.01}, "theta1 (hip encoder)"),
    ({"theta1": math.nan}, "theta1 (hip encoder) = nan"),
    ({"theta2": S.knee_soft_max_rad + S.sensor_margin_rad + 0.01}, "theta2 (knee encoder)"),
    ({"theta2": S.knee_soft_min_rad - S.sensor_margin_rad - 0.01}, "theta2 (knee encoder)"),
    ({"theta2": math.inf}, "theta2 (knee encoder) = inf"),
    ({"beam": 0.46}, "beam angle (string pot) = 0.46"),
    ({"beam": -0.5}, "beam angle (string pot) = -0.5"),
    ({"beam": math.nan}, "beam angle (string pot) = nan"),
    ({"accel": 150.5}, "accelerometer 150.5 m/s^2, limit 150"),
    ({"accel": -200.0}, "accelerometer -200 m/s^2, limit 150"),
    ({"accel": math.nan}, "accelerometer nan m/s^2"),
    ({"accel": -math.inf}, "accelerometer -inf m/s^2"),
])
def test_each_out_of_range_sensor_is_one_line_naming_it(safety, fields, names):
    text = safety.check_sample(sample(**fields))
    assert text is not None
    assert "\n" not in text and text.startswith("sensor out of range: ")
    assert names in text


def test_the_message_gives_the_plausible_range(safety):
    text = safety.check_sample(sample(theta1=2.0))
    assert text == "sensor out of range: theta1 (hip encoder) = 2 rad, plausible -0.5..1.55 rad"


def test_the_first_bad_sensor_is_reported(safety):
    text = safety.check_sample(sample(theta2=5.0, beam=1.0, accel=1e6))
    assert "theta2" in text and "beam" not in text and "accelerometer" not in text


@pytest.mark.parametrize("counts", [0, 2**16 - 1])
def test_a_string_pot_at_its_adc_rail_is_a_sensor_fault(safety, counts):
    scaling = Scaling(CFG.rig.scaling)
    hip, knee = scaling.encoder_counts(HIP_MID, KNEE_MID)
    raw = RawSample(0, 0, hip, knee, counts, scaling.accel_counts(9.80665))
    assert safety.check_sample(scaling.scale(raw)) is not None


@pytest.mark.parametrize(("foot_height", "word"), [(-0.2, "below"), (0.9, "above")])
def test_encoder_string_pot_disagreement_is_a_fault(safety, foot_height, word):
    text = safety.check_state(foot_height)
    assert text.startswith("encoder/string-pot disagreement: the foot would be")
    assert word in text and "\n" not in text


def test_encoder_string_pot_agreement_passes(safety):
    assert safety.check_state(-0.05) is None  # a compressed pad
    assert safety.check_state(0.3) is None  # a high hop


# --- frozen sensors ------------------------------------------------------------------------


def _stream(ticks, *, hold=None, volts=(0.0, 0.0), seed=3):
    """``ticks`` samples at 1 kHz with noisy analog channels and moving encoders; the
    channel named by ``hold`` repeats its first value. Returns the first fault and its
    tick, or (None, None)."""
    import numpy as np

    rng = np.random.default_rng(seed)
    watch = FreezeWatch(S)
    first = None
    for k in range(ticks):
        values = {"hip_counts": 1000 + k, "knee_counts": -2000 - k,
                  "stringpot_counts": 32768 + int(rng.integers(-20, 21)),
                  "accel_counts": 2048 + int(rng.integers(-40, 41))}
        if hold is not None:
            values[hold] = {"hip_counts": 1000, "knee_counts": -2000,
                            "stringpot_counts": 32768, "accel_counts": 2048}[hold]
        fault = watch.check(RawSample(k * 1000, k, **values), *volts)
        if fault is not None and first is None:
            first = (fault, k)
    return first or (None, None)


def test_noisy_moving_sensors_are_not_frozen():
    assert _stream(500, volts=(5.0, -5.0)) == (None, None)


@pytest.mark.parametrize(("hold", "name", "limit_s"), [
    ("stringpot_counts", "string pot ADC", S.analog_freeze_s),
    ("accel_counts", "accelerometer", S.analog_freeze_s),
])
def test_an_analog_channel_stuck_on_one_code_is_frozen(hold, name, limit_s):
    fault, tick = _stream(200, hold=hold)
    assert fault.startswith(f"sensor frozen: {name} reads") and "\n" not in fault
    assert tick == round(limit_s * 1000)  # the first tick at the limit


@pytest.mark.parametrize(("hold", "name"), [("hip_counts", "hip"), ("knee_counts", "knee")])
def test_a_driven_encoder_that_does_not_move_is_frozen(hold, name):
    driven = (S.encoder_freeze_min_v, -S.encoder_freeze_min_v)
    fault, tick = _stream(200, hold=hold, volts=driven)
    assert fault.startswith(f"sensor frozen: {name} encoder reads") and "driven" in fault
    assert tick == round(S.encoder_freeze_s * 1000)


def test_an_encoder_standing_still_under_a_small_command_is_fine():
    small = 0.9 * S.encoder_freeze_min_v
    assert _stream(200, hold="hip_counts", volts=(small, small)) == (None, None)
