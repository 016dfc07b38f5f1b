"""The sim's model options (``[sim.beam]``, ``[sim.foot]``, the cylinder's rod, the
accelerometer's mount): each does what it models, and its effect on the hop is the one
docs/sim.md reports ("Options", measured with ``drivers.sim.fidelity.hop_at``).

The nominal figures the effects are measured against: 3.5 V settles to 0.471 s.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.base import ValveCommand
from drivers.sim import fidelity
from drivers.sim.backend import SimBackend
from drivers.sim.model import beam_bending
from hopper_rt.config import load_config, with_overrides

BASE = load_config()
V_C = 3.5


@pytest.fixture(scope="module")
def nominal() -> fidelity.SimSteadyPoint:
    return fidelity.hop_at(BASE, V_C)


def _variant(**overrides) -> fidelity.SimSteadyPoint:
    return fidelity.hop_at(with_overrides(BASE, {k.replace("__", "."): v
                                                 for k, v in overrides.items()}), V_C)


def _hip_pitch(sim: SimBackend) -> float:
    """The hip body's pitch in the world, rad."""
    r = sim.data.xmat[sim.model.body("hip").id].reshape(3, 3)
    return math.atan2(r[0, 2], r[0, 0])


def _passive(cfg, ticks: int, drop_m: float = 0.3, each=None) -> SimBackend:
    sim = SimBackend(cfg, drop_height_m=drop_m)
    with sim:
        for _ in range(ticks):
            sim.read()
            sim.write(ValveCommand(0.0, 0.0, True))
            if each is not None:
                each(sim)
    return sim


# --- beam flex ---------------------------------------------------------------------------


@pytest.mark.parametrize("segments", [2, 3])
def test_a_flexible_beam_rings_at_its_first_bending_mode(segments):
    cfg = with_overrides(BASE, {"sim.beam.segments": segments})
    _, _, f1 = beam_bending(cfg)
    assert f1 == pytest.approx(28.4, abs=0.1)  # the 38.1 x 3.2 mm aluminium box, 2 m
    angles = []
    _passive(cfg, 240, each=lambda s: angles.append(
        float(s.data.qpos[s.model.joint("beam_flex1").qposadr[0]])))
    # In free fall (the first 0.24 s of a 0.3 m drop) the beam rings about its sag.
    q = np.array(angles[20:]) - np.mean(angles[20:])
    crossings = np.nonzero(np.diff(np.sign(q)))[0]
    freq = (len(crossings) - 1) / 2.0 / ((crossings[-1] - crossings[0]) * 1e-3)
    # Measured 28.6 Hz (2 segments) and 28.7 Hz (3).
    assert freq == pytest.approx(f1, rel=0.05)


def test_the_rigid_beam_has_no_bending_joints():
    sim = _passive(BASE, 1)
    names = {sim.model.joint(i).name for i in range(sim.model.njnt)}
    assert not any(n.startswith("beam_flex") for n in names)


def test_with_the_hip_held_level_beam_flex_barely_changes_the_hop(nominal):
    # The parallelogram holds the heavy hip level, so the first mode has its node there:
    # measured 0.4714 s against 0.4711 s at 3.5 V, 0.5648 against 0.5644 s at 5 V.
    flex = with_overrides(BASE, {"sim.beam.segments": 3})
    assert fidelity.hop_at(flex, V_C).period_s == pytest.approx(nominal.period_s,
                                                                 abs=0.003)
    assert fidelity.hop_at(flex, 5.0).period_s == pytest.approx(
        fidelity.hop_at(BASE, 5.0).period_s, abs=0.003)


# --- the parallelogram --------------------------------------------------------------------


def test_the_parallelogram_holds_the_hip_level_and_without_it_the_hip_tilts():
    level, tilted = [], []
    _passive(BASE, 600, each=lambda s: level.append(_hip_pitch(s)))
    off = with_overrides(BASE, {"sim.beam.parallelogram": False})
    beam = []
    _passive(off, 600, each=lambda s: (tilted.append(_hip_pitch(s)),
                                       beam.append(s.truth().beam_rad)))
    assert max(abs(p) for p in level) < 1e-3
    # Without it the hip's pitch is the beam's angle (same sign convention: about -y).
    assert np.allclose(np.abs(tilted), np.abs(beam), atol=1e-3)
    assert np.ptp(tilted) > 0.02  # it swings with the beam through the drop and bounce


def test_a_tilting_hip_shortens_the_hop(nominal):
    # Measured 0.392 s against 0.471 s: the leg sweeps the foot sideways as the beam
    # swings, and friction takes the energy.
    assert _variant(sim__beam__parallelogram=False).period_s < nominal.period_s - 0.040


# --- single-rod cylinders -----------------------------------------------------------------


def test_a_single_rod_cylinder_lengthens_the_hop(nominal):
    # A 10 mm rod leaves the rod side 61 % of the bore's area: retraction against the
    # landing is stiffer and the flight retraction faster. Measured 0.504 s against 0.471.
    rod = _variant(sim__hydraulics__cylinder__rod_m=0.010)
    assert rod.period_s > nominal.period_s + 0.015


def test_a_single_rod_cylinder_moves_at_the_speeds_its_areas_give():
    cfg = with_overrides(BASE, {"sim.hydraulics.cylinder.rod_m": 0.010})
    out = fidelity.cylinder_speed(cfg, "knee", 10.0).speed_m_s
    back = -fidelity.cylinder_speed(cfg, "knee", -10.0).speed_m_s
    equal = fidelity.cylinder_speed(BASE, "knee", 10.0).speed_m_s
    # No load, matched metering edges, area ratio a = A_b / A_a = 0.61: the chamber
    # pressures balance (p_a A_a = p_b A_b) and the edges pass K sqrt(drop), which gives
    # v_out = K / A_a sqrt(p_s / (1 + a^3)) and v_back = sqrt(a) v_out; an equal-area
    # cylinder moves at K / A sqrt(p_s / 2). Measured 0.395 and 0.305 m/s against
    # 0.305 m/s equal-area: the valve's outflow edge, not the pump, sets the speed, so
    # the rod side does not retract faster.
    a = 1.0 - (0.010 / 0.016) ** 2
    assert out == pytest.approx(equal * math.sqrt(2.0 / (1.0 + a**3)), rel=0.03)
    assert back == pytest.approx(math.sqrt(a) * out, rel=0.03)


# --- the foot -----------------------------------------------------------------------------


def test_a_shank_foot_compresses_along_the_shank():
    cfg = with_overrides(BASE, {"sim.foot.axis": "shank"})
    seen = []

    def record(sim):
        knee = sim.data.xpos[sim.model.body("shank").id]
        foot = sim.data.xpos[sim.model.body("foot").id]
        seen.append((sim.truth().foot_spring_m, float(np.linalg.norm(foot - knee))))

    _passive(cfg, 600, drop_m=0.15, each=record)
    spring, reach = np.array(seen).T
    shank = BASE.rig.geometry.shank_length_m
    assert spring.max() > 0.01  # measured 0.030 m at the first landing
    # The knee-to-foot distance is the shank less the spring's compression.
    assert np.allclose(reach, shank - spring, atol=1e-4)


def test_a_shank_foot_drags_the_foot_and_loses_the_hop(nominal):
    # Measured 0.318 s against 0.471 s: the spring's axis leans 23 deg off the hip-foot
    # line, so its compression pushes the foot sideways against friction.
    assert _variant(sim__foot__axis="shank").period_s < nominal.period_s - 0.080


def test_sideways_give_relieves_an_uncoordinated_hip():
    rigid = fidelity.hop_at(BASE, V_C, hip_feedforward=0.0)
    give_cfg = with_overrides(BASE, {"sim.foot.shear_stiffness_n_m": 20000.0,
                                     "sim.foot.shear_damping_n_s_m": 50.0})
    give = fidelity.hop_at(give_cfg, V_C, hip_feedforward=0.0)
    # With the hip not following the knee (no feed-forward) the rigid chain pins a chamber
    # at 0 or 210 bar for half the stance (measured 0.53) and the hop collapses (0.299 s);
    # 20 kN/m of give at the contact lets the foot shift instead (0.00, 0.366 s).
    assert rigid.pinned_fraction > 0.3
    assert give.pinned_fraction < 0.05
    assert give.period_s > rigid.period_s + 0.040
    coordinated = fidelity.hop_at(give_cfg, V_C)
    # With the feed-forward the give changes little: measured 0.462 s against 0.471.
    assert coordinated.period_s == pytest.approx(fidelity.hop_at(BASE, V_C).period_s,
                                                 abs=0.015)


# --- the accelerometer's mount ------------------------------------------------------------


def test_a_resonant_mount_reads_true_until_touchdown_then_rings():
    cfg = with_overrides(BASE, {"sim.noise.accel_mount_hz": 29.0,
                                "sim.noise.accel_mount_damping": 0.05})
    readings = {}
    for name, c in (("rigid", BASE), ("mount", cfg)):
        sim = SimBackend(c, drop_height_m=0.05)  # touchdown after 0.1 s
        sim.set_noise(0.0)
        out = []
        with sim:
            for _ in range(600):
                sim.write(ValveCommand(0.0, 0.0, True))
                out.append(sim.scaling.scale(sim.read()).accel_m_s2)
        readings[name] = np.array(out)
    rigid, mount = readings["rigid"], readings["mount"]
    # Before the touchdown both read about the same (free fall, the beam's slow swing):
    # measured within 0.11 m/s^2, under the sensor's 0.2 m/s^2 of noise.
    assert np.abs(mount[:95] - rigid[:95]).max() < 0.2
    ring = (mount - rigid)[100:400]  # the 0.3 s after touchdown
    ring = ring - ring.mean()
    crossings = np.nonzero(np.diff(np.sign(ring)))[0]
    freq = (len(crossings) - 1) / 2.0 / ((crossings[-1] - crossings[0]) * 1e-3)
    assert np.abs(ring).max() > 2.0  # measured 5.3 m/s^2 at the landing
    assert freq == pytest.approx(29.0, rel=0.1)
