"""The touchdown dated at the onset of its rise (hopper_rt.control.phase.Onset), and the
instrument judged against the sim's true contacts (hopper_rt.instrument)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hopper_rt.control import FLIGHT, TOUCHDOWN, PhaseDetector
from hopper_rt.control.phase import Onset
from hopper_rt.instrument import ContactWatch, instrument
from hopper_rt.records import HopRecord

DT = 0.001
ONSET = Onset(window_samples=12, band_samples=16, band_sd=3.0, floor_m_s2=1.5)
CONTACT = 300  # the first sample that feels the ground


def impact(first_peak: float, n: int = 400, noise: float = 0.0, seed: int = 0) -> list[float]:
    """Flight at 0 m/s², then from CONTACT a jump, a first peak of ``first_peak``, a dip
    and the stance's second rise to 28 m/s² (the sim's shape, docs/controller.md)."""
    a = np.zeros(n)
    shape = [8.0, first_peak, first_peak - 2, first_peak - 5, first_peak - 6, 12, 16, 20,
             24, 28]
    a[CONTACT:CONTACT + len(shape)] = shape
    a[CONTACT + len(shape):] = 28.0
    a += noise * np.random.default_rng(seed).standard_normal(n)
    return a.tolist()


def dated(trace: list[float], threshold: float = 10.0, onset: Onset | None = ONSET):
    """(deciding tick, touchdown instant / DT) of the first touchdown in ``trace``."""
    det = PhaseDetector(threshold, 0.14, 0.05, onset)
    for k, a in enumerate(trace):
        if det.update(k * DT, a) == TOUCHDOWN:
            return k, det.touchdown_s / DT
    raise AssertionError("no touchdown")


def test_a_first_peak_under_or_over_the_threshold_dates_the_same_instant():
    # The paper's detector at 15 m/s²: the touchdown moves by 5 ms as the first peak tops
    # the threshold (16) or not (14: declared on the second rise).
    over = dated(impact(16.0), 15.0, None)[1]
    under = dated(impact(14.0), 15.0, None)[1]
    assert under - over == pytest.approx(5.0)
    # Dated at the onset: both within a sample of the contact, 0.0 ms apart.
    for peak in (9.5, 11.0, 14.0, 16.0, 26.0):
        tick, instant = dated(impact(peak), 10.0)
        assert CONTACT - 1.0 <= instant <= CONTACT, (peak, instant)
        assert tick > CONTACT - 1 or peak >= 10.0
    assert dated(impact(14.0), 15.0)[1] == dated(impact(16.0), 15.0)[1]


def test_a_slow_rise_through_a_ringing_mount_is_dated_at_its_start():
    # A second-order mount turns the jump into a rise ~ t²: 10 m/s² only 6 ms after contact.
    a = [0.0] * CONTACT + [0.25 * k * k for k in range(1, 40)] + [30.0] * 60
    tick, instant = dated(a)
    assert tick == CONTACT + 6
    assert abs(instant - CONTACT) <= 1.5


@pytest.mark.parametrize("noise", [0.2, 0.4, 0.6])
def test_sensor_noise_moves_the_instant_by_under_a_sample(noise):
    for seed in range(40):
        _, instant = dated(impact(14.0, noise=noise, seed=seed))
        assert CONTACT - 1.5 <= instant <= CONTACT + 0.5, (noise, seed, instant)


def test_a_foot_that_skips_is_dated_at_its_first_touch():
    # Belt: one sample of 8.7 m/s², two back under the band, then the landing's rise.
    a = [0.0] * CONTACT + [8.7, -4.3, -2.4, 9.7, 7.4, 7.8, 9.5, 11.8, 13.4] + [20.0] * 50
    _, instant = dated(a)
    assert CONTACT - 1.0 <= instant <= CONTACT


def test_the_flights_own_shake_before_contact_is_flight_not_onset():
    # The sim on the belt at 0.71 m/s (seed 1): the foot's sweep shakes the reading by
    # +-3 m/s² before the landing; the contact is the jump to 24.8.
    shake = [-1.9, -2.2, -2.9, -2.6, -1.9, -1.6, -1.7, -1.2, -0.7, 0.8, 1.1, 1.3, 1.3, 1.9,
             2.2, 2.2, 1.4, 0.7, 1.0, 0.8, -0.0, -1.6, -1.9, -1.8, -2.0, -3.0, -2.3, -2.4,
             -1.8, -1.5, -1.3, -0.9, 0.0, 1.2, 1.6, 1.7]
    a = [0.0] * (CONTACT - len(shake)) + shake + [24.8, 12.7, 19.4] + [20.0] * 50
    _, instant = dated(a)
    assert CONTACT - 1.5 <= instant <= CONTACT


def test_without_the_history_the_crossing_tick_dates_it():
    # The run's first ticks: no flight band yet, so the crossing itself (no NaN).
    det = PhaseDetector(10.0, 0.14, 0.05, ONSET)
    det.update(0.0, 0.0)
    assert det.update(0.001, 12.0) == TOUCHDOWN
    assert det.touchdown_s == 0.001 and det.onset_back == 0.0


def test_the_stance_timeout_runs_from_the_onset():
    det = PhaseDetector(10.0, 0.1405, 0.05, ONSET)
    trace = impact(14.0, n=600)
    for k, a in enumerate(trace):
        det.update(k * DT, a)
        if det.phase == FLIGHT and k > CONTACT:
            break
    # The touchdown was dated 1 ms before the contact sample (the jump's first sample is
    # CONTACT); lift-off 0.1405 s after that instant, on the first tick past it.
    assert det.liftoff_s == pytest.approx(det.touchdown_s + 0.141, abs=1e-9)


def _hop(n: int, touchdown_s: float, period_s: float, demand_s: float) -> HopRecord:
    return HopRecord(hop=n, touchdown_s=touchdown_s, period_s=period_s, demand_s=demand_s,
                     error_s=demand_s - period_s, next_demand_s=demand_s, v_c=3.0,
                     ff_v=3.0, p_v=0.0, i_v=0.0, offset_v=0.0, kp_v_per_s=0.0,
                     ki_v_per_s=0.0, saturated=False, demand_clipped=False)


def test_contacts_and_lags_against_the_truth():
    watch = ContactWatch()
    force = {0.100: 5.0, 0.101: 6.0, 0.110: 0.0, 0.112: 3.0,  # a skip: still one contact
             0.600: 4.0, 1.100: 4.0, 1.600: 4.0}
    for k in range(1700):
        watch.update(k * DT, force.get(round(k * DT, 3), 1.0 if 100 <= k < 240 else 0.0))
    assert watch.onsets == pytest.approx([0.100, 0.600, 1.100, 1.600])
    # 1.2 ms late, 3 ms late, made up (1.1 s is missed), 0.5 ms early
    declared = [0.1012, 0.6030, 1.3000, 1.5995]
    hops = [_hop(n, t, math.nan if n == 0 else t - declared[n - 1], 0.5)
            for n, t in enumerate(declared)]
    i = instrument(hops, watch.onsets, skip=0)
    assert (i.touchdowns, i.missed, i.made_up) == (3, 1, 1)
    assert i.lag_min_s == pytest.approx(-0.0005) and i.lag_max_s == pytest.approx(0.003)
    assert i.lag_median_s == pytest.approx(0.0012)
    assert i.on_time == pytest.approx(2 / 3)
    # Only hop 0 has both touchdowns paired: its true period is 0.5 s (error 0), its
    # declared one 0.5018 s.
    assert i.hops == 1 and i.rms_true_error_s == pytest.approx(0.0, abs=1e-12)
    assert i.rms_declared_error_s == pytest.approx(0.0018)


# --- on the sim, against its truth -------------------------------------------------------

ONSET_CFG = {"controller.phase.detector": "onset", "controller.phase.touchdown_accel_m_s2": 10.0}
THRESHOLD_CFG = {"controller.phase.detector": "threshold",
                 "controller.phase.touchdown_accel_m_s2": 15.0}


def _run(overrides: dict, log_path=None, **kw):
    from hopper_rt.config import load_config, with_overrides
    from hopper_rt.run import RunOptions, execute

    cfg = with_overrides(load_config(), overrides)
    return execute(cfg, RunOptions(driver="sim", fast=True, hops=kw.pop("hops", 30),
                                   demand=kw.pop("demand", "random:0.38:0.57"), seed=1,
                                   print_hops=False, log=log_path is not None,
                                   log_path=log_path, **kw))


@pytest.mark.parametrize("ground", ["hard", "soft"])
def test_on_the_sim_every_touchdown_is_declared_within_1_5_ms_of_contact(ground):
    s = _run(ONSET_CFG, ground=ground)
    i = s.instrument
    assert s.exit_code == 0 and i.touchdowns == 31 and i.missed == 0 and i.made_up == 0
    assert i.on_time == 1.0, i  # measured: -1.1 to -0.9 ms (hard), -1.2 to -0.8 (soft)
    # The periods as declared are the periods contact to contact (within 0.3 ms RMS).
    assert abs(i.rms_declared_error_s - i.rms_true_error_s) < 3e-4, i
    # The paper's detector at 15 m/s² on the same demands: 2-20 ms late, none on time.
    old = _run(THRESHOLD_CFG, ground=ground).instrument
    assert old.on_time == 0.0 and old.lag_max_s > 0.007, old


def test_the_touchdown_speed_is_read_at_the_onset():
    # The hop record's speed is the estimator's at the dated instant, between the two
    # ticks around it, not the deciding tick's (2-7 ms into the impact).
    from hopper_rt.mcaplog import read_messages

    def check(path):
        states = [(m["t_s"], -m["hip_speed_m_s"]) for _, _, m in read_messages(path, ["/state"])]
        times = [t for t, _ in states]
        hops = [m for _, _, m in read_messages(path, ["/hop"])][1:]  # the first: no history
        for h in hops:
            k = np.searchsorted(times, h["touchdown_s"])
            (t0, s0), (t1, s1) = states[k - 1], states[k]
            expected = s0 + (h["touchdown_s"] - t0) / (t1 - t0) * (s1 - s0)
            yield h["touchdown_speed_m_s"], expected

    import tempfile
    from pathlib import Path
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "run.mcap"
        _run(ONSET_CFG, log_path=path, hops=12)
        pairs = list(check(path))
    assert len(pairs) == 12
    for got, expected in pairs:
        assert got == pytest.approx(expected, abs=1e-9)


def test_a_log_recorded_with_the_onset_detector_replays_identically(tmp_path):
    from replay import replay

    path = tmp_path / "onset.mcap"
    _run(ONSET_CFG, log_path=path, hops=15)
    r = replay(path)
    assert r.identical and r.differing_ticks == 0 and all(not h.changed for h in r.hops)


def test_a_log_without_the_detector_key_replays_with_the_crossing_tick():
    from replay.log import config_from_toml

    text = "[controller.phase]\ntouchdown_accel_m_s2 = 15.0\n"
    assert config_from_toml(text).controller.phase.detector == "threshold"
    assert config_from_toml(text.replace("]\n", ']\ndetector = "onset"\n', 1)
                            ).controller.phase.detector == "onset"


# --- dated by the foot's descent -----------------------------------------------------------

LEVELLED = Onset(window_samples=12, band_samples=16, band_sd=3.0, floor_m_s2=1.5,
                 level_hops=20.0, contact_height_m=0.0)
SPEED = 1.75  # m/s down


def descend(det: PhaseDetector, accel: list[float], contact_s: float,
            level_m: float = 0.0) -> float | None:
    """Feed ``accel`` with a foot that descends at SPEED through ``level_m`` at
    ``contact_s`` (and stops there); the touchdown's date, s, or None."""
    dated = None
    for k, a in enumerate(accel):
        t = k * DT
        event = det.update(t, a)
        det.record(level_m + max(SPEED * (contact_s - t), -0.002), -SPEED)
        if event == TOUCHDOWN and dated is None:
            dated = det.touchdown_s
    return dated


@pytest.mark.parametrize("within", [0.05, 0.3, 0.7, 0.95])
def test_a_jump_is_dated_within_its_sample_interval_by_the_descent(within):
    contact_s = (CONTACT - 1 + within) * DT
    dated = descend(PhaseDetector(10.0, 0.14, 0.05, LEVELLED), impact(14.0), contact_s)
    assert dated == pytest.approx(contact_s, abs=1e-9)


def test_a_rise_through_a_ringing_mount_is_dated_where_the_foot_met_the_ground():
    # The reading moves 1-2 ms after the contact and crosses 10 m/s² 6 ms later: the
    # accelerometer's own onset is late, the descent's crossing is not.
    contact_s = (CONTACT - 0.4) * DT
    a = [0.0] * (CONTACT + 1) + [0.25 * k * k for k in range(1, 40)] + [30.0] * 60
    levelled = descend(PhaseDetector(10.0, 0.14, 0.05, LEVELLED), a, contact_s)
    by_accel = descend(PhaseDetector(10.0, 0.14, 0.05, ONSET), a, contact_s)
    assert levelled == pytest.approx(contact_s, abs=1e-9)
    assert by_accel - contact_s > 1e-3


def _hops(fracs: list[float], level_m: float, slow: bool = False):
    """Hops of 500 samples, each contact ``frac`` into the sample interval before sample
    300 of its hop; samples ``(accel, foot height)``, and the contact instants, s."""
    accel, feet, contacts = [], [], []
    rise = ([0.0] + [0.25 * k * k for k in range(1, 30)] if slow
            else [8.0, 14.0, 12.0, 9.0, 8.0, 12.0, 16.0, 20.0, 24.0])
    for h, frac in enumerate(fracs):
        c = 500 * h + 300
        contact_s = (c - 1 + frac) * DT
        contacts.append(contact_s)
        for k in range(500 * h, 500 * (h + 1)):
            t = k * DT
            if k < c:
                a = 0.0
            elif k < c + 150:
                a = rise[k - c] if k - c < len(rise) else 28.0
            else:
                a = 0.0
            accel.append(a)
            if t < contact_s:
                feet.append(level_m + SPEED * (contact_s - t))
            elif t < contact_s + 0.15:
                feet.append(level_m - 0.002)
            else:
                feet.append(level_m + 0.05)
    return accel, feet, contacts


def _dates(det: PhaseDetector, accel, feet) -> list[float]:
    out = []
    for k, (a, f) in enumerate(zip(accel, feet, strict=True)):
        event = det.update(k * DT, a)
        det.record(f, -SPEED)
        if event == TOUCHDOWN:
            out.append(det.touchdown_s)
    return out


def test_the_contact_level_is_learned_from_jumps_only():
    # A ground 4 mm above the kinematics' zero: the jumps teach it, hop by hop.
    det = PhaseDetector(10.0, 0.14, 0.05, LEVELLED)
    fracs = [(0.1 + 0.37 * h) % 1.0 for h in range(40)]
    accel, feet, contacts = _hops(fracs, 0.004)
    dated = _dates(det, accel, feet)
    assert len(dated) == 40
    assert det._level.level_m == pytest.approx(0.004, abs=3e-4)
    late = [d - c for d, c in zip(dated, contacts, strict=True)]
    assert max(abs(x) for x in late) < 1e-3  # measured: +0.90 ms at the first hop
    assert max(abs(x) for x in late[30:]) < 2e-4  # measured: 0.06-0.15 ms
    # Rises that build (a ringing mount) date by the level but do not teach it.
    before = det._level.level_m
    accel, feet, _ = _hops(fracs[:5], 0.010, slow=True)
    offset = len(dated) * 500
    for k, (a, f) in enumerate(zip(accel, feet, strict=True)):
        det.update((offset + k) * DT, a)
        det.record(f, -SPEED)
    assert det._level.level_m == before


def test_a_softer_legs_flight_shake_does_not_date_a_touchdown_early():
    # Oil bulk modulus -50 % (bench robustness's variant), the paper law, seed 1: the
    # accelerometer's walk back ran through 11 samples of the leg's own shake into the
    # flight (declared 12.9 ms early at hop 38); the foot's descent, extrapolated a little
    # past the deciding sample, dates it at the contact.
    s = _run({"sim.hydraulics.bulk_modulus_pa": 5.0e8, "controller.hop.law": "paper"},
             hops=60)
    i = s.instrument
    assert i.on_time == 1.0 and i.lag_min_s > -1.0e-3, i  # measured -0.06..+0.9 ms
