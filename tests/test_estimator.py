"""The state estimator against the sim's ground truth while the leg hops.

The sim (default config) hops under the fidelity harness's FixedCommandHopper at 4 V; each
tick the estimator gets the scaled sample and is compared with ``truth()`` at the same
sim time. The first 0.5 s (the drop and the filter's start) are left out. Measured on
4 s (9 touchdowns), sim seed 0:

=====================  ===================  ===================
error                  noise 1 (config)     noise 0
=====================  ===================  ===================
hip height RMS / max   0.082 / 0.31 mm      0.055 / 0.14 mm
hip speed RMS / max    7.6 / 23 mm/s        7.1 / 19 mm/s
foot height RMS / max  0.084 / 0.32 mm      0.057 / 0.16 mm
=====================  ===================  ===================

Joint rates: against the same first-order low-pass applied to finite differences of the
true angles the error is encoder quantisation only (RMS 0.021 / 0.023 rad/s, max 0.067
rad/s, hip / knee); against the raw finite differences it is the filter's lag, RMS 26% /
35% of the rates' own RMS (1.0 / 2.1 rad/s).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.scaling import Scaling
from drivers.sim.backend import SimBackend
from drivers.sim.fidelity import FixedCommandHopper
from hopper_rt.config import load_config
from hopper_rt.control.estimator import StateEstimator

CFG = load_config()
DT = 1.0 / CFG.loop.rate_hz
TICKS = 4000
SKIP = 500


def _run(noise: float, seed: int = 0) -> dict[str, np.ndarray]:
    sim = SimBackend(CFG, seed=seed)
    hopper = FixedCommandHopper(CFG, 4.0)
    est = StateEstimator(CFG.rig, CFG.estimator, DT, CFG.rig.scaling.accel.g_m_s2)
    scaling = Scaling(CFG.rig.scaling)
    cols = ("z", "z_true", "v", "v_true", "foot", "foot_true", "r1", "r2", "t1_true",
            "t2_true", "t")
    rows = []
    with sim:
        sim.set_noise(noise)
        for _ in range(TICKS):
            sample = sim.read()
            truth = sim.truth()
            st = est.update(scaling.scale(sample), 0)
            rows.append((st.hip_height_m, truth.hip_height_m, st.hip_speed_m_s,
                         truth.hip_speed_m_s, st.foot_height_m, truth.foot_height_m,
                         st.theta1_rate_rad_s, st.theta2_rate_rad_s, truth.hip_rad,
                         truth.knee_rad, truth.t_s))
            sim.write(hopper.command(sample))
    data = np.array(rows)
    out = {name: data[:, i] for i, name in enumerate(cols)}
    out["touchdowns"] = np.array(hopper.touchdowns)
    return out


@pytest.fixture(scope="module")
def noisy():
    return _run(1.0)


@pytest.fixture(scope="module")
def quiet():
    return _run(0.0)


def rms(x) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def err(run, name):
    return (run[name] - run[f"{name}_true"])[SKIP:]


def test_the_leg_hops(noisy):
    assert len(noisy["touchdowns"]) >= 8  # measured 9 in 4 s
    assert np.ptp(noisy["z_true"][SKIP:]) > 0.05  # it really leaves the ground


def test_hip_height_within_a_third_of_a_millimetre_rms(noisy):
    e = err(noisy, "z")
    assert rms(e) < 0.25e-3  # measured 0.082 mm
    assert np.abs(e).max() < 1.0e-3  # measured 0.31 mm


def test_hip_speed_within_a_few_cm_per_s(noisy):
    e = err(noisy, "v")
    assert rms(e) < 0.020  # measured 7.6 mm/s, against a speed spread of 1.0 m/s
    assert np.abs(e).max() < 0.060  # measured 23 mm/s
    # Not a lagging copy: it follows the truth through the hops.
    assert np.corrcoef(noisy["v"][SKIP:], noisy["v_true"][SKIP:])[0, 1] > 0.999


def test_foot_height_within_a_millimetre(noisy):
    e = err(noisy, "foot")
    assert rms(e) < 0.25e-3  # measured 0.084 mm
    assert np.abs(e).max() < 1.0e-3  # measured 0.32 mm
    # The foot leaves the ground and comes back: both signs of the truth are tracked.
    assert noisy["foot_true"][SKIP:].max() > 0.03 and noisy["foot_true"][SKIP:].min() < 0.0


def _low_pass(x: np.ndarray) -> np.ndarray:
    tau = 1.0 / (2.0 * math.pi * CFG.estimator.joint_rate_cutoff_hz)
    alpha = DT / (tau + DT)
    out, r = np.empty_like(x), 0.0
    for i, v in enumerate(x):
        r += alpha * (v - r)
        out[i] = r
    return out


@pytest.mark.parametrize(("rate", "angle"), [("r1", "t1_true"), ("r2", "t2_true")])
def test_joint_rates_follow_finite_differences_of_the_true_angles(noisy, rate, angle):
    fd = np.diff(noisy[angle]) / DT  # rate over each tick, reported at its end
    est = noisy[rate][1:]
    # Same low-pass on the true differences: only the encoder quantisation is left.
    e = (est - _low_pass(fd))[SKIP:]
    assert rms(e) < 0.06  # measured 0.021 (hip), 0.023 (knee) rad/s
    assert np.abs(e).max() < 0.2  # measured 0.067 rad/s; one count per tick is 0.38 rad/s
    # Against the raw differences: the 40 Hz filter's lag, a fraction of the rate itself.
    raw = (est - fd)[SKIP:]
    assert rms(raw) < 0.5 * rms(fd[SKIP:])  # measured 26% (hip), 35% (knee)


def test_sensor_noise_raises_the_height_error(noisy, quiet):
    ez_noisy, ez_quiet = err(noisy, "z"), err(quiet, "z")
    # Measured: height RMS 0.082 vs 0.055 mm (x1.5); tick-to-tick jitter of the error
    # 13.9 vs 1.8 um (x7.7); speed-error jitter 0.64 vs 0.47 mm/s per tick (x1.35; over
    # seeds 0-3 at least x1.37).
    assert rms(ez_noisy) > 1.2 * rms(ez_quiet)
    assert rms(np.diff(ez_noisy)) > 4.0 * rms(np.diff(ez_quiet))
    ev_noisy, ev_quiet = err(noisy, "v"), err(quiet, "v")
    assert rms(np.diff(ev_noisy)) > 1.2 * rms(np.diff(ev_quiet))
    # Without noise what is left is quantisation and model error: still within bounds.
    assert rms(ez_quiet) < 0.15e-3 and rms(ev_quiet) < 0.020


def test_without_noise_the_runs_are_the_same_whatever_the_seed(quiet):
    other = _run(0.0, seed=9)
    assert np.array_equal(other["z"], quiet["z"]) and np.array_equal(other["v"], quiet["v"])
