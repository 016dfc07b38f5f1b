"""The ``sim`` backend (drivers.sim): lockstep, lifecycle, sensors, ground truth, fidelity.

Everything runs on the shipped configuration (``configs/``). Every tolerance states the
value measured when it was set. The fidelity experiments (drivers.sim.fidelity) are the
expensive part, so each runs once per module in a module-scoped fixture.
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import mujoco
import numpy as np
import pytest

from drivers import DriverError, LifecycleError, RawSample, ValveCommand, open_backend
from drivers.base import State
from drivers.scaling import Scaling
from drivers.sim import fidelity
from drivers.sim.backend import STATUS_DISARMED, SimBackend, SimTruth
from hopper_rt.config import load_config, with_overrides

CONFIG = load_config()
SCALING = Scaling(CONFIG.rig.scaling)
RATE_HZ = CONFIG.loop.rate_hz
SAFE = ValveCommand(0.0, 0.0, False)
NULL_ARMED = ValveCommand(0.0, 0.0, True)


def with_loop_rate(rate_hz: float):
    return dataclasses.replace(CONFIG, loop=dataclasses.replace(CONFIG.loop, rate_hz=rate_hz))


def make(config=CONFIG, **options) -> SimBackend:
    return SimBackend(config, **options)


def run(sim: SimBackend, command: ValveCommand, ticks: int) -> list[RawSample]:
    """``ticks`` control periods: read, then write ``command``; the samples read."""
    samples = []
    for _ in range(ticks):
        samples.append(sim.read())
        sim.write(command)
    return samples


def varying(k: int) -> ValveCommand:
    """A command that changes every tick (both valves, armed)."""
    return ValveCommand(3.0 * math.sin(0.05 * k), 2.0 * math.cos(0.031 * k), True)


def foot_contact_force(sim: SimBackend) -> np.ndarray:
    """World-frame contact force on the foot body (sum over its contacts), N."""
    m, d = sim.model, sim.data
    foot = m.body("foot").id
    total, f6 = np.zeros(3), np.zeros(6)
    for i in range(d.ncon):
        c = d.contact[i]
        b1, b2 = m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]
        if foot not in (b1, b2):
            continue
        mujoco.mj_contactForce(m, d, i, f6)
        # Rows of the contact frame are its axes (normal first); the force as returned
        # acts on geom2 (the normal points from geom1 to geom2).
        world = c.frame.reshape(3, 3).T @ f6[:3]
        total += world if b2 == foot else -world
    return total


# --- 1. Registry and construction -------------------------------------------------------


def test_open_backend_gives_a_created_sim_backend():
    sim = open_backend("sim", load_config())
    assert isinstance(sim, SimBackend)
    assert sim.state is State.CREATED
    assert sim.steps_per_tick == 2  # 1 ms tick / 0.5 ms physics step


def test_steps_per_tick_follows_the_physics_step():
    cfg = dataclasses.replace(
        CONFIG, sim=dataclasses.replace(CONFIG.sim, physics_dt_s=0.00025))
    assert make(cfg).steps_per_tick == 4


@pytest.mark.parametrize("rate_hz", [1500.0, 3000.0])
def test_a_loop_rate_off_the_physics_grid_is_refused(rate_hz):
    with pytest.raises(DriverError, match=r"sim\.physics_dt_s"):
        make(with_loop_rate(rate_hz))


# --- 2. Lockstep ----------------------------------------------------------------------


def test_each_write_advances_the_sim_by_one_control_period():
    n = 250
    with make() as sim:
        assert sim.data.time == 0.0
        seqs = []
        for k in range(n):
            raw = sim.read()
            seqs.append(raw.seq)
            assert raw.board_time_us == round(sim.data.time * 1e6)
            assert raw.board_time_us == 1000 * k
            sim.write(varying(k))
        assert sim.data.time == pytest.approx(n / RATE_HZ, abs=1e-9)
        raw = sim.read()
        assert raw.board_time_us == round(sim.data.time * 1e6) == 1000 * n
        assert seqs == list(range(n))
        assert raw.seq == n


def test_read_does_not_advance_time():
    with make() as sim:
        sim.write(NULL_ARMED)
        first, second = sim.read(), sim.read()
        assert first.board_time_us == second.board_time_us == 1000
        assert second.seq == first.seq + 1


# --- 3. Lifecycle and safety ----------------------------------------------------------


def test_read_before_activate_is_a_lifecycle_error():
    sim = make()
    with pytest.raises(LifecycleError):
        sim.read()
    sim.configure()
    with pytest.raises(LifecycleError):
        sim.read()
    with pytest.raises(LifecycleError):
        sim.write(NULL_ARMED)
    sim.close()


def test_leaving_the_block_nulls_and_disarms():
    with make() as sim:
        run(sim, ValveCommand(5.0, 5.0, True), 10)
        assert sim.last_command == ValveCommand(5.0, 5.0, True)
    assert sim.state is State.CLOSED
    assert sim.last_command == ValveCommand(0.0, 0.0, False)


def test_an_error_in_the_block_still_nulls_and_disarms():
    class Boom(Exception):
        pass

    with pytest.raises(Boom), make() as sim:
        run(sim, ValveCommand(5.0, 5.0, True), 10)
        raise Boom
    assert sim.state is State.CLOSED
    assert sim.last_command == ValveCommand(0.0, 0.0, False)


def test_a_disarmed_command_moves_the_valves_like_null():
    with make() as disarmed, make() as null:
        run(disarmed, ValveCommand(5.0, -5.0, False), 30)
        run(null, NULL_ARMED, 30)
        for i in (0, 1):
            # Measured: exactly 0.0 in both (the spool starts at 0 and u = 0 keeps it there).
            assert disarmed.hydraulics[i].spool == null.hydraulics[i].spool
            assert abs(disarmed.hydraulics[i].spool) < 1e-12


def test_the_status_reports_the_arm_output():
    with make() as sim:
        # Nothing commanded yet: the backend starts from the safe (disarmed) command.
        assert sim.read().status & STATUS_DISARMED
        sim.write(ValveCommand(1.0, 1.0, True))
        assert sim.read().status == 0
        sim.write(ValveCommand(5.0, 5.0, False))
        assert sim.read().status & STATUS_DISARMED
        sim.write(NULL_ARMED)
        assert sim.read().status == 0


# --- 4. DAC ---------------------------------------------------------------------------


def test_the_dac_clamps_an_out_of_range_command():
    ticks = 50
    with make() as over, make() as full:
        run(over, ValveCommand(0.0, 15.0, True), ticks)
        run(full, ValveCommand(0.0, 10.0, True), ticks)
        spool_over, spool_full = over.hydraulics[1].spool, full.hydraulics[1].spool
        # 10 V is one code past the top: the top code is 32767/32768 of full opening.
        assert spool_over == spool_full
        assert spool_over <= 1.0
        # Measured: settled to 0.99997 (32767/32768 to 2e-16) after 50 ms; it never passes 1.
        assert spool_over == pytest.approx(32767 / 32768, abs=1e-6)
        # The same physics follows, not just the same spool.
        assert over.truth() == full.truth()


@pytest.mark.parametrize("base_v", [0.0, 1.0])
def test_the_dac_quantises_below_one_code(base_v):
    # One code is 20 V / 2**16 = 0.305 mV; 10 µV rounds to the same code.
    assert SCALING.dac_lsb_v > 10 * 1e-5
    with make() as a, make() as b:
        run(a, ValveCommand(base_v, base_v, True), 20)
        run(b, ValveCommand(base_v + 1e-5, base_v + 1e-5, True), 20)
        for i in (0, 1):
            assert a.hydraulics[i].spool == b.hydraulics[i].spool


# --- 5. Determinism -------------------------------------------------------------------


def _stream(seed: int, ticks: int = 300, noise: float = 1.0) -> list[RawSample]:
    with make(seed=seed) as sim:
        sim.set_noise(noise)
        out = []
        for k in range(ticks):
            out.append(sim.read())
            sim.write(varying(k))
        return out


@pytest.fixture(scope="module")
def streams() -> dict[str, list[RawSample]]:
    return {"a": _stream(0), "a_again": _stream(0), "b": _stream(1),
            "a_quiet": _stream(0, noise=0.0), "b_quiet": _stream(1, noise=0.0)}


def test_same_seed_same_commands_same_stream(streams):
    assert streams["a"] == streams["a_again"]


def test_the_seed_changes_the_noise_but_not_the_physics(streams):
    a, b = streams["a"], streams["b"]
    assert [(s.hip_counts, s.knee_counts) for s in a] == [(s.hip_counts, s.knee_counts)
                                                          for s in b]
    # The leg moves: the encoders are not trivially equal.
    assert len({s.knee_counts for s in a}) > 50  # measured 187 distinct values
    pot_diff = sum(x.stringpot_counts != y.stringpot_counts for x, y in zip(a, b, strict=True))
    acc_diff = sum(x.accel_counts != y.accel_counts for x, y in zip(a, b, strict=True))
    # 2 mV of noise over a 0.15 mV LSB, 0.2 m/s² over a 4.8 mm/s² LSB: measured 297 of
    # the 300 samples differ in each; at least half is a wide margin.
    assert pot_diff > 150
    assert acc_diff > 150


def test_without_noise_the_seed_does_not_matter(streams):
    assert streams["a_quiet"] == streams["b_quiet"]
    assert streams["a_quiet"] != streams["a"]


# --- 6. Scaling consistency -----------------------------------------------------------


@pytest.fixture(scope="module")
def scaled_vs_truth():
    """500 ticks of a moving leg: (scaled sample, truth) pairs at the same instant."""
    pairs = []
    with make() as sim:
        for k in range(500):
            raw = sim.read()
            pairs.append((SCALING.scale(raw), sim.truth()))
            sim.write(varying(k))
    return pairs


def test_encoders_read_the_joint_angles_to_half_a_count(scaled_vs_truth):
    half_count = math.pi / CONFIG.rig.scaling.encoder.counts_per_rev
    err = max(max(abs(s.theta1_rad - t.hip_rad), abs(s.theta2_rad - t.knee_rad))
              for s, t in scaled_vs_truth)
    # Rounding to a count: measured max 1.9147e-4 rad against half a count of 1.9175e-4.
    assert err <= half_count + 1e-12


def test_string_pot_reads_the_beam_angle_within_its_noise(scaled_vs_truth):
    pot = CONFIG.rig.scaling.stringpot
    sigma = CONFIG.sim.noise.stringpot_v * pot.rad_per_volt  # 1.2e-4 rad
    lsb = SCALING.stringpot_lsb_v * pot.rad_per_volt  # 9.2e-6 rad
    err = np.array([s.beam_rad - t.beam_rad for s, t in scaled_vs_truth])
    # Measured over these 500 samples (seed 0, so the same every run): max 4.65e-4 rad
    # (3.87 sigma; the bound is 4.89e-4), std 1.18e-4 rad.
    assert np.abs(err).max() <= 4 * sigma + lsb
    assert err.std() == pytest.approx(sigma, rel=0.2)


def test_string_pot_without_noise_is_only_quantised():
    pot = CONFIG.rig.scaling.stringpot
    half_lsb = SCALING.stringpot_lsb_v * abs(pot.rad_per_volt) / 2
    with make() as sim:
        sim.set_noise(0.0)
        worst = 0.0
        for k in range(200):
            raw = sim.read()
            worst = max(worst, abs(SCALING.scale(raw).beam_rad - sim.truth().beam_rad))
            sim.write(varying(k))
    # Rounding to an ADC count: measured max 4.6e-6 rad against half an LSB of 4.6e-6.
    assert worst <= half_lsb + 1e-12


def test_accelerometer_reads_one_g_standing_still():
    with make(drop_height_m=0.0) as sim:
        # The leg rings on its foot pad (damping ratio 0.06, decay time about 0.6 s):
        # measured noiseless std 0.21 m/s² over 2.0-2.5 s, 0.04 over 3.0-3.5 s. From the
        # default 0.15 m drop it still bounces at 2 s, hence the start on the ground, 3 s.
        run(sim, NULL_ARMED, 3000)
        accel = np.array([SCALING.scale(r).accel_m_s2 for r in run(sim, NULL_ARMED, 500)])
    g = CONFIG.rig.scaling.accel.g_m_s2
    # 3 sigma of the mean of 500 samples is 3 * 0.2 / sqrt(500) = 0.027 m/s²; on top: the
    # ringing left (bias 0.002), one LSB (0.005) and the sim's 9.81 against 9.80665.
    # Measured mean 9.808 m/s²; 0.05 m/s² covers these with a margin.
    assert accel.mean() == pytest.approx(g, abs=0.05)
    # The noise is the configured 0.2 m/s² rms: measured std 0.209 (ringing included).
    assert accel.std() == pytest.approx(CONFIG.sim.noise.accel_m_s2, rel=0.2)


# --- 7. Ground truth ------------------------------------------------------------------


def test_truth_is_finite_and_consistent_with_the_model():
    with make() as sim:
        run(sim, ValveCommand(2.0, 3.0, True), 300)
        tr = sim.truth()
        assert isinstance(tr, SimTruth)
        values = [getattr(tr, f.name) for f in dataclasses.fields(tr) if f.name != "ground"]
        assert all(isinstance(v, float) and math.isfinite(v) for v in values)
        assert tr.ground == "hard"
        m, d = sim.model, sim.data
        hip_site = d.site_xpos[m.site("hip").id]
        assert tr.hip_height_m == pytest.approx(float(hip_site[2]), abs=1e-12)
        assert tr.hip_x_m == pytest.approx(float(hip_site[0]), abs=1e-12)
        assert tr.t_s == d.time == pytest.approx(0.3, abs=1e-9)
        assert tr.hip_rad == float(d.qpos[m.joint("hip").qposadr[0]])
        assert tr.knee_rad == float(d.qpos[m.joint("knee").qposadr[0]])
        stroke = CONFIG.sim.hydraulics.cylinder.stroke_m
        for x in (tr.hip_cyl_m, tr.knee_cyl_m):
            assert -5e-4 <= x <= stroke + 5e-4
        p_max = CONFIG.sim.hydraulics.relief_pa
        pressures = (tr.hip_a_pa, tr.hip_b_pa, tr.knee_a_pa, tr.knee_b_pa)
        assert all(0.0 <= p <= p_max for p in pressures)


def test_truth_foot_height_is_the_drop_height_at_the_start():
    for drop in (0.05, 0.15):
        sim = make(drop_height_m=drop)
        sim.configure()
        m, d = sim.model, sim.data
        foot_z = float(d.xpos[m.body("foot").id][2]) - CONFIG.rig.geometry.foot_radius_m
        assert foot_z == pytest.approx(drop, abs=1e-6)  # the set-up itself is right
        assert sim.truth().foot_height_m == pytest.approx(foot_z, abs=1e-6)
        sim.close()


def test_the_leg_starts_at_rest():
    with make() as sim:
        m, d = sim.model, sim.data
        beam, level = m.joint("beam").qposadr[0], m.joint("hip_level").qposadr[0]
        assert abs(d.qpos[level] + d.qpos[beam]) < 1e-6
        hip0 = sim.truth().hip_rad
        run(sim, NULL_ARMED, 5)
        tr = sim.truth()
        # In free fall with the valves at null nothing should act on the hip joint: with
        # the parallelogram satisfied at the start it moves 2e-5 rad in 5 ms.
        assert abs(tr.hip_rad - hip0) < 1e-3
        pressures = (tr.hip_a_pa, tr.hip_b_pa, tr.knee_a_pa, tr.knee_b_pa)
        assert all(1e5 < p < CONFIG.sim.hydraulics.supply_pa for p in pressures)


def test_set_ground_switches_the_preset():
    with make() as sim:
        hard, soft = CONFIG.sim.ground.hard, CONFIG.sim.ground.soft
        assert sim.truth().ground_stiffness_n_m == hard.stiffness_n_m
        sim.set_ground("soft")
        tr = sim.truth()
        assert tr.ground_stiffness_n_m == soft.stiffness_n_m
        assert tr.ground_damping_n_s_m == soft.damping_n_s_m
        assert sim.model.jnt_stiffness[sim.model.joint("ground").id] == soft.stiffness_n_m
        sim.set_ground("hard")
        assert sim.truth().ground_stiffness_n_m == hard.stiffness_n_m


def test_set_belt_speed_shows_in_truth_and_model():
    with make() as sim:
        assert sim.truth().belt_speed_m_s == 0.0
        sim.set_belt_speed(0.4)
        assert sim.truth().belt_speed_m_s == 0.4
        belt = sim.model.geom("belt").id
        assert list(sim.model.geom_surfacevel[belt][:3]) == [0.4, 0.0, 0.0]


@pytest.fixture(scope="module")
def belt_forces() -> dict[float, np.ndarray]:
    """Contact force on the foot standing on the belt, ticks 1000-3000, per belt speed."""
    out = {}
    for speed in (0.0, 0.4, -0.4):
        with make(drop_height_m=0.0, belt_speed_m_s=speed) as sim:
            run(sim, NULL_ARMED, 1000)
            forces = []
            for _ in range(2000):
                sim.read()
                sim.write(NULL_ARMED)
                forces.append(foot_contact_force(sim))
            out[speed] = np.array(forces)
    return out


def test_the_ground_carries_the_leg(belt_forces):
    weight = CONFIG.rig.mass.total_kg * 9.81
    # Measured mean normal force 180.2 N (18 kg: 176.6 N, plus the pad's and plate's
    # share and the beam's end load); within 5 %.
    assert belt_forces[0.0][:, 2].mean() == pytest.approx(weight, rel=0.05)


@pytest.mark.parametrize("speed", [0.4, -0.4])
def test_a_moving_belt_drags_the_foot_along(belt_forces, speed):
    f = belt_forces[speed]
    along = np.sign(speed) * f[:, 0]
    # Sliding friction, mu = 1: measured mean 177 N (+0.4) and 166 N (-0.4) against a
    # normal force of 182 and 177 N; never against the belt (min 0.0, at chatter).
    assert along.min() >= 0.0
    assert along.mean() > 0.5 * f[:, 2].mean()


def test_a_stopped_belt_has_no_drag(belt_forces):
    f = belt_forces[0.0]
    # Measured: at most 11.9 N of horizontal force under 180 N of normal force: static
    # friction holding the standing leg's slight lean (the friction is stiff: elliptic
    # cones, impratio 10); under 10 % of the normal force, against 90 % with the belt on.
    assert np.abs(f[:, 0]).max() < 0.10 * f[:, 2].mean()


# --- 8. Fidelity ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def drop_hard() -> fidelity.DropResult:
    return fidelity.passive_drop(CONFIG)


@pytest.fixture(scope="module")
def drop_soft() -> fidelity.DropResult:
    return fidelity.passive_drop(CONFIG, "soft")


def test_passive_drop_stances_last_as_on_the_rig(drop_hard):
    # Measured: 0.132 s and 0.138 s (the paper's stance timeout: about 0.14 s).
    assert len(drop_hard.stance_s) >= 3
    for stance in drop_hard.stance_s[:2]:
        assert 0.12 <= stance <= 0.15


def test_passive_bounces_decay(drop_hard):
    apex = drop_hard.apex_m
    # Measured apexes 0.765, 0.726, 0.701, 0.686, 0.678 m after a 0.825 m drop.
    assert len(apex) >= 3
    assert apex[0] < drop_hard.drop_hip_m
    assert all(b < a for a, b in itertools.pairwise(apex))


def test_soft_ground_lengthens_the_stance(drop_hard, drop_soft):
    # Measured: 0.161 s on soft against 0.132 s on hard ground (22 % longer).
    assert drop_soft.stance_s[0] >= 1.15 * drop_hard.stance_s[0]
    assert drop_soft.stance_s[1] > drop_hard.stance_s[1]


RATED_SPEED = 0.207  # NOTES.md: 2.5 L/min over a 16 mm bore at the rated 70 bar drop
# At 160 bar with no load each metering edge drops 80 bar instead of the rated 35 bar.
FULL_SPEED = RATED_SPEED * math.sqrt(80.0 / 35.0)  # 0.313 m/s


@pytest.fixture(scope="module")
def cylinder_runs() -> dict[tuple[str, float, float | None], fidelity.CylinderRun]:
    cases = [("knee", 10.0, 7e6), ("knee", -10.0, 7e6), ("knee", 10.0, None),
             ("knee", -10.0, None), ("hip", -10.0, None), ("hip", 10.0, None)]
    return {c: fidelity.cylinder_speed(CONFIG, c[0], c[1], supply_pa=c[2]) for c in cases}


@pytest.mark.parametrize(("case", "expected"), [
    # Measured: 0.2045 m/s (-1.2 %) and -0.2027 m/s (-2.1 %) at 70 bar.
    (("knee", 10.0, 7e6), RATED_SPEED),
    (("knee", -10.0, 7e6), -RATED_SPEED),
    # Measured: 0.3045 m/s (-2.7 %) and -0.3096 m/s (-1.1 %) at 160 bar.
    (("knee", 10.0, None), FULL_SPEED),
    (("knee", -10.0, None), -FULL_SPEED),
    # Measured: -0.3101 m/s (-0.9 %).
    (("hip", -10.0, None), -FULL_SPEED),
])
def test_no_load_cylinder_speed(cylinder_runs, case, expected):
    assert cylinder_runs[case].speed_m_s == pytest.approx(expected, rel=0.05)


def test_the_end_stops_hold(cylinder_runs):
    # Measured: max 80.10 mm (knee) and 80.05 mm (hip) against the 80 mm stroke; min
    # -0.07 mm (hip) and -0.02 mm (knee). The stops are stiff: no tunnelling.
    stroke = CONFIG.sim.hydraulics.cylinder.stroke_m
    for (name, u, _), run_ in cylinder_runs.items():
        assert run_.stroke_m == stroke
        assert run_.max_extension_m <= stroke + 5e-4
        assert run_.min_extension_m >= -5e-4
        if u > 0 and name == "knee":  # driven into the extended stop: it reaches it
            # (the hip cylinder meets its toggle point, where its moment arm vanishes,
            # just short of its extended stop: the leg cannot swing further forward)
            assert run_.max_extension_m >= stroke - 5e-4
        elif u < 0:
            assert run_.min_extension_m <= 5e-4


STEADY_V = (3.0, 4.0, 5.0, 6.0)


def f_ss(period_s: float) -> float:
    """Eq. 20: the hard-ground steady-state map, V."""
    t = period_s
    return 437.12 * t**3 - 517.4 * t**2 + 210.08 * t - 26.36


@pytest.fixture(scope="module")
def steady_hard() -> dict[float, fidelity.SimSteadyPoint]:
    return {v: fidelity.hop_at(CONFIG, v) for v in STEADY_V}


@pytest.fixture(scope="module")
def steady_soft_4v() -> fidelity.SimSteadyPoint:
    return fidelity.hop_at(CONFIG, 4.0, "soft")


def test_every_command_hops_steadily(steady_hard):
    for point in steady_hard.values():
        assert point.hops == 31  # 30 periods: the run went to its end
        # Measured std 0.6-1.1 ms over the 15 periods after settling.
        assert point.period_std_s < 0.005  # measured: 0.6-3.2 ms


def test_the_period_rises_with_the_command(steady_hard):
    # Measured: 0.396, 0.459, 0.507, 0.543 s at 3, 4, 5, 6 V.
    periods = [steady_hard[v].period_s for v in STEADY_V]
    assert all(b > a for a, b in itertools.pairwise(periods))


def test_the_fitted_point_holds():
    # rig.foot.damping_n_s_m is fitted so that 3.5 V settles to Eq. 20's period for it,
    # 0.472 s (docs/sim.md): measured 0.4710 s.
    p = fidelity.hop_at(CONFIG, 3.5)
    assert abs(3.5 - f_ss(p.period_s)) < 0.1
    assert p.period_s == pytest.approx(0.472, abs=0.003)


def test_the_steady_map_follows_eq_20(steady_hard):
    # A validation (the fit used 3.5 V only). Measured V_c - f_ss(T): -0.09 (3 V,
    # T = 0.436 s), -0.07 (4 V, 0.504 s), -1.0 (5 V, 0.564 s: Eq. 20 steepens towards
    # its 0.57 s end faster than the sim); 6 V gives 0.605 s, beyond Eq. 20's range.
    near = [p for p in steady_hard.values() if 0.42 <= p.period_s <= 0.545]
    assert len(near) >= 2
    for p in near:
        assert abs(p.v_c - f_ss(p.period_s)) < 0.5
    for p in steady_hard.values():
        if 0.38 <= p.period_s <= 0.57:
            assert abs(p.v_c - f_ss(p.period_s)) < 1.2


def test_contact_time_counts_whole_stances_only(steady_hard):
    # Before: the contact cut off by the end of the run (2-3 ms) counted as a stance and
    # biased the mean 7-10 ms low. Measured spread 0-0.5 ms over the steady hops.
    for p in steady_hard.values():
        assert p.contact_std_s < 0.003
        assert 0.11 < p.contact_s < 0.15  # measured 0.122-0.134 s


def test_hop_heights_are_ballistic(steady_hard):
    for p in steady_hard.values():
        # The hip lifts off 16-26 mm above where it lands (the leg still extends as the
        # foot leaves): with that asymmetry, free flight predicts the apex within 1-2 %
        # (the hip is not the centre of mass: the retracting leg moves it a little).
        assert 0.010 < p.liftoff_rise_m < 0.035
        assert p.height_m == pytest.approx(p.ballistic_height_m(), rel=0.03)
        # The paper's h = g (T - t_s)^2 / 8 assumes a symmetric hop: measured 5-10 % low.
        paper = 9.81 * (p.period_s - p.contact_s) ** 2 / 8.0
        assert 1.03 < p.height_m / paper < 1.12


@pytest.mark.parametrize(("softness_s", "steps_s"), [(0.001, (0.0005, 0.00025)),
                                                     (0.002, (0.001, 0.0005))])
def test_the_physics_does_not_change_with_the_time_step(softness_s, steps_s):
    # The constraints' softness is a time constant in seconds (sim.softness_timeconst_s),
    # not a number of steps. Measured at 1 ms: 0.4357 / 0.4357 s at 3 V and 0.5644 /
    # 0.5647 s at 5 V (0.5 / 0.25 ms steps); at 2 ms: 0.4395 / 0.4401 s and 0.5714 /
    # 0.5709 s (0.5 / 1 ms steps). Before, the softness was two steps, and a 1 ms step
    # lengthened the hops by 4.4 and 6.5 ms.
    a_cfg, b_cfg = (with_overrides(CONFIG, {"sim.softness_timeconst_s": softness_s,
                                            "sim.physics_dt_s": dt}) for dt in steps_s)
    for v_c in (3.0, 5.0):
        a, b = fidelity.hop_at(a_cfg, v_c), fidelity.hop_at(b_cfg, v_c)
        assert b.period_s == pytest.approx(a.period_s, abs=0.0015)
        assert b.height_m == pytest.approx(a.height_m, rel=0.02)


def test_soft_ground_absorbs_energy(steady_hard, steady_soft_4v):
    hard, soft = steady_hard[4.0], steady_soft_4v
    # Measured at 4 V: contact 0.156 s soft against 0.124 s hard; period 0.437 s soft
    # against 0.459 s hard, so the same period needs a higher V_c on soft ground.
    assert soft.period_std_s < 0.003
    assert soft.contact_s > hard.contact_s
    assert soft.period_s < hard.period_s
    assert soft.height_m < hard.height_m


# --- 9. The fidelity table (hopper-rt bench sim-fidelity) --------------------------------


@pytest.fixture(scope="module")
def fidelity_rows():
    from hopper_rt.bench.sim_fidelity import fidelity_table

    return fidelity_table(CONFIG)[0]


@pytest.mark.slow
def test_the_fidelity_table_marks_each_fitted_quantity(fidelity_rows):
    status = [r["status"] for r in fidelity_rows]
    fitted = [s for s in status if s.startswith("fitted")]
    # Two quantities are fitted, each to one target, and each row names its config key.
    assert fitted == ["fitted: rig.foot.stiffness_n_m = 13000",
                      "fitted: rig.foot.damping_n_s_m = 77"]
    assert status.count("derived") == 1
    rest = [s for s in status if not s.startswith(("fitted", "derived"))]
    assert len(rest) >= 9 and all(s.startswith("validated: ") for s in rest)


def test_the_stance_feedforward_sits_on_the_kinematics(fidelity_rows):
    ratio = fidelity.stance_rod_ratio(CONFIG, 3.5)
    # Measured -0.49 at touchdown, -0.61 at lift-off, -0.54 over the stance.
    assert ratio.touchdown > ratio.mean > ratio.liftoff
    assert CONFIG.controller.stance.hip_feedforward == pytest.approx(
        ratio.mean, abs=fidelity.STANCE_RATIO_SPREAD)


def test_the_treadmill_offset_has_fig_16s_sign(fidelity_rows):
    belt = next(r for r in fidelity_rows if r["quantity"].startswith("treadmill"))
    # Measured +0.94 V at 0.37 m/s and +1.80 V at 0.71 m/s.
    assert belt["status"] == "validated: holds"


def test_the_noise_stream_is_numpys_for_the_seed_drawn_a_block_at_a_time():
    # Block draws (SimBackend._normal) must give the values one standard_normal() call
    # each gives, in order, across a block's end: a seed's trajectory stays what it was.
    from drivers.sim.backend import NORMAL_BLOCK, SimBackend

    with SimBackend(load_config(), seed=11) as sim:
        drawn = [sim._normal() for _ in range(NORMAL_BLOCK + 5)]
    rng = np.random.default_rng(11)
    assert drawn == [rng.standard_normal() for _ in range(NORMAL_BLOCK + 5)]


@pytest.mark.parametrize("key", ["sim.ground.hard.stiffness_n_m", "rig.foot.stiffness_n_m"])
def test_a_sim_that_goes_unstable_is_a_fault_and_writes_no_mujoco_log(tmp_path, monkeypatch,
                                                                       key):
    """Issue 25: at 1e300 N/m MuJoCo reset its state every step, the board time stayed at
    500 us, and the run said "0 hops in 0.0 s" with exit status 0."""
    from hopper_rt.run import RunOptions, execute

    monkeypatch.chdir(tmp_path)  # MuJoCo's own handler appends to ./MUJOCO_LOG.TXT
    cfg = with_overrides(load_config(), {key: 1e300})
    s = execute(cfg, RunOptions(driver="sim", fast=True, hops=5, log=False,
                                print_hops=False))
    assert s.exit_code == 1 and s.fault is not None
    assert "the physics went unstable" in s.fault and "QACC" in s.fault
    # Said once: the safe command that follows has no plant to step, and is taken (before:
    # "(and the safe command failed: sim: the physics went unstable ...)" repeated it).
    assert s.fault.count("went unstable") == 1 and "safe command failed" not in s.fault
    assert s.safe_state == "valves nulled and disarmed"
    assert s.loop.ticks < 10
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
