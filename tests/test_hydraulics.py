"""The servo-valve and cylinder model of the sim (drivers.sim.hydraulics): physics checks.

Parameters are those of ``configs/sim.toml`` (Table 2 of the paper plus the sim's guesses),
repeated here so these tests do not depend on the config schema.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import scipy.signal

from drivers.sim.hydraulics import CylinderParams, HydraulicActuator, SupplyParams, ValveParams
from hopper_rt.errors import ModelError

DT = 0.0005
VALVE = ValveParams(
    rated_flow_m3_s=2.5e-3 / 60.0,  # 2.5 L/min
    rated_drop_pa=7.0e6,  # 70 bar total, 35 bar an edge
    spool_freq_hz=150.0,
    spool_damping=0.7,
    null_leak_m3_s_pa=1.0e-13,
)
CYL = CylinderParams(
    bore_m=0.016,
    rod_m=0.0,
    stroke_m=0.08,
    dead_volume_m3=2.0e-6,
    coulomb_n=20.0,
    viscous_n_s_m=200.0,
    cross_leak_m3_s_pa=0.0,
)
SUPPLY = SupplyParams(supply_pa=16.0e6, tank_pa=0.0, bulk_modulus_pa=1.0e9)
AREA = math.pi * 0.008**2  # 2.01e-4 m^2
NO_FRICTION = dataclasses.replace(CYL, coulomb_n=0.0, viscous_n_s_m=0.0)


def actuator(cyl=CYL, supply=SUPPLY, valve=VALVE, x0=0.04):
    return HydraulicActuator(valve=valve, cylinder=cyl, supply=supply, dt_s=DT, x0_m=x0)


def drive_mass(act, u, mass, x0, steps, f_ext=0.0):
    """Rod of ``mass`` kg under ``act.force(v) + f_ext``, the sim's coupling order:
    symplectic Euler for the rod, then the hydraulics over the same step. Returns x(t)."""
    x, v, xs = x0, 0.0, []
    for _ in range(steps):
        v += (act.force(v) + f_ext) / mass * DT
        x += v * DT
        act.step(u, x, v)
        xs.append(x)
    return np.array(xs)


# --- 1. No-load speed ------------------------------------------------------------------
# The rod mass is 1 kg, not lighter: with the oil spring k = β A² (1/V_a + 1/V_b)
# (8e6 N/m at mid-stroke) an explicit rod step needs sqrt(k/m) dt < 2, i.e. m > k dt²/4
# (0.5 kg mid-stroke, 1.4 kg at the end of the stroke); 0.2 kg diverges.


@pytest.mark.parametrize(
    ("supply_pa", "u", "expected_m_s", "rel"),
    [
        (7.0e6, 1.0, 0.2072, 0.03),  # rated drop: rated flow / area
        (16.0e6, 1.0, 0.2072 * math.sqrt(80.0 / 35.0), 0.03),  # 80 bar an edge
        (7.0e6, -1.0, -0.2072, 0.03),
        (7.0e6, 0.5, 0.1036, 0.05),
    ],
)
def test_no_load_speed_is_rated_flow_over_area(supply_pa, u, expected_m_s, rel):
    assert VALVE.rated_flow_m3_s / AREA == pytest.approx(0.2072, rel=1e-3)
    act = actuator(NO_FRICTION, dataclasses.replace(SUPPLY, supply_pa=supply_pa))
    x0 = 0.005 if u > 0 else 0.075
    xs = drive_mass(act, u, mass=1.0, x0=x0, steps=300)  # 0.15 s, inside the stroke
    assert xs.min() > 0.0 and xs.max() < CYL.stroke_m
    speed = (xs[-1] - xs[-101]) / (100 * DT)  # mean over the last 50 ms
    assert speed == pytest.approx(expected_m_s, rel=rel)
    # Continuity: the valve supplies what the piston sweeps, and takes back the other side.
    assert act.flow_a_m3_s == pytest.approx(AREA * speed, rel=0.01)
    assert act.flow_b_m3_s == pytest.approx(-AREA * speed, rel=0.01)


# --- 2. Blocked cylinder ---------------------------------------------------------------


def test_blocked_cylinder_reaches_stall_pressures_without_overshoot():
    act = actuator()
    ps = SUPPLY.supply_pa
    pa, pb = [], []
    for _ in range(200):  # 0.1 s
        act.step(1.0, 0.04, 0.0)
        pa.append(act.pa_pa)
        pb.append(act.pb_pa)
        assert 0.0 <= act.pb_pa <= act.pa_pa <= ps
    pa, pb = np.array(pa), np.array(pb)
    # Monotone approach (no ringing; 1 mPa allows the rounding at the fixed point), to
    # within 1 % of the supply in 10 ms.
    assert np.all(np.diff(pa) >= -1e-3) and np.all(np.diff(pb) <= 1e-3)
    assert pa[19] > 0.99 * ps and pb[19] < 0.01 * ps
    # And it stays put.
    assert np.ptp(pa[-100:]) < 1e-6 * ps and np.ptp(pb[-100:]) < 1e-6 * ps
    stall = act.force(0.0)
    assert stall == pytest.approx(ps * AREA, rel=0.02)
    assert stall == pytest.approx(3217.0, rel=0.02)
    # Reversing the valve swaps the chambers: the same force the other way.
    for _ in range(200):
        act.step(-1.0, 0.04, 0.0)
    assert act.force(0.0) == pytest.approx(-ps * AREA, rel=0.02)


# --- 3. Spool dynamics -----------------------------------------------------------------


def test_spool_step_matches_the_continuous_second_order_system_exactly():
    w = 2.0 * math.pi * VALVE.spool_freq_hz
    z = VALVE.spool_damping
    system = scipy.signal.lti([w * w], [1.0, 2.0 * z * w, w * w])
    act = actuator()
    u = 0.5  # the overshoot (4.6 %) stays clear of the ±1 travel limit
    n = 40
    spool = []
    for _ in range(n):
        act.step(u, 0.04, 0.0)
        spool.append(act.spool)
    t = DT * np.arange(1, n + 1)
    _, ref = scipy.signal.step(system, T=np.concatenate(([0.0], t)))
    assert np.max(np.abs(np.array(spool) - u * ref[1:])) < 1e-9

    # Rise and settling of 150 Hz, ζ = 0.7: 10-90 % in 2.26 ms, 4.6 % overshoot,
    # inside 2 % from 6.3 ms on (dense reference: 2.256 ms, 6.34 ms).
    y = np.concatenate(([0.0], np.array(spool) / u))
    tt = np.concatenate(([0.0], t))
    rise = np.interp(0.9, y[:12], tt[:12]) - np.interp(0.1, y[:12], tt[:12])
    assert rise == pytest.approx(2.256e-3, abs=0.1e-3)
    overshoot = y.max() - 1.0
    assert overshoot == pytest.approx(math.exp(-math.pi * z / math.sqrt(1 - z * z)), abs=2e-3)
    last_out = tt[np.nonzero(np.abs(y - 1.0) > 0.02)[0][-1]]
    assert last_out < 6.34e-3 <= last_out + DT  # the last sample outside the band


def test_spool_stays_within_its_travel():
    act = actuator()
    seen = []
    for k in range(400):
        act.step(1.0 if (k // 40) % 2 == 0 else -1.0, 0.04, 0.0)
        seen.append(act.spool)
    assert max(seen) == 1.0 and min(seen) == -1.0


# --- 4. Null command: a stiff hydraulic spring -----------------------------------------


@pytest.mark.parametrize("x0", [0.01, 0.04, 0.07])
@pytest.mark.parametrize("dx", [2e-5, -2e-5])
def test_null_command_hydraulic_stiffness(x0, dx):
    act = actuator(x0=x0)
    for _ in range(10):
        act.step(0.0, x0, 0.0)
    f0 = act.force(0.0)
    act.step(0.0, x0 + dx, dx / DT)  # displace by dx in one step
    df = act.force(0.0) - f0
    beta, dead = SUPPLY.bulk_modulus_pa, CYL.dead_volume_m3
    va, vb = dead + AREA * x0, dead + AREA * (CYL.stroke_m - x0)
    k = beta * AREA**2 * (1.0 / va + 1.0 / vb)
    assert df == pytest.approx(-k * dx, rel=0.05)  # restoring
    assert act.stiffness_n_m(x0) == pytest.approx(k, rel=1e-12)


def test_null_command_holds_a_load_and_creeps_by_the_null_leakage():
    # 500 N pushing the rod in, on a 5 kg rod with a viscous seal (no Coulomb term, so
    # the creep speed has a closed form). u = 0 throughout.
    c, load, mass = 2000.0, -500.0, 5.0
    cyl = dataclasses.replace(CYL, coulomb_n=0.0, viscous_n_s_m=c)
    act = actuator(cyl)
    xs = drive_mass(act, 0.0, mass, x0=0.04, steps=600, f_ext=load)
    t = DT * np.arange(1, 601)
    late = slice(200, 600)
    slope, intercept = np.polyfit(t[late], xs[late], 1)
    # Steady creep: both chambers' leakage balances A v with Δp = (F + c v)/A, so
    # v = L F / (A² + L c).
    leak = VALVE.null_leak_m3_s_pa
    assert slope == pytest.approx(leak * load / (AREA**2 + leak * c), rel=0.05)
    # Held, not dropped: the deflection is the oil spring's F / k, plus the slow creep.
    assert 0.04 - intercept == pytest.approx(-load / act.stiffness_n_m(0.04), rel=0.1)
    assert act.pa_pa - act.pb_pa == pytest.approx((-load + c * slope) / AREA, rel=0.01)


# --- 5. Determinism --------------------------------------------------------------------


def test_same_inputs_give_identical_outputs():
    rng = np.random.default_rng(7)
    inputs = [
        (float(u), float(x), float(v))
        for u, x, v in zip(
            rng.uniform(-1, 1, 500), rng.uniform(0, 0.08, 500), rng.uniform(-0.5, 0.5, 500),
            strict=True,
        )
    ]

    def run():
        act, out = actuator(), []
        for u, x, v in inputs:
            act.step(u, x, v)
            out.append(
                (act.spool, act.pa_pa, act.pb_pa, act.flow_a_m3_s, act.flow_b_m3_s, act.force(v))
            )
        return out

    assert run() == run()


# --- 6. Stability ----------------------------------------------------------------------

VARIANTS = {
    "table2": (CYL, SUPPLY),
    "single_rod_cross_leak_tank": (
        dataclasses.replace(CYL, rod_m=0.01, cross_leak_m3_s_pa=1e-12),
        dataclasses.replace(SUPPLY, tank_pa=3.0e5),
    ),
}


@pytest.mark.parametrize("variant", sorted(VARIANTS))
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_commands_keep_pressures_bounded_and_finite(variant, seed):
    cyl, supply = VARIANTS[variant]
    rng = np.random.default_rng(seed)
    n = 2000
    # Commands held for a random few steps, so the spool also reaches full opening.
    u = np.repeat(rng.uniform(-1.2, 1.2, n // 10), 10)
    x = rng.uniform(0.0, cyl.stroke_m, n)
    v = rng.uniform(-0.5, 0.5, n)
    act = actuator(cyl, supply)
    for k in range(n):
        act.step(float(u[k]), float(x[k]), float(v[k]))
        vals = (act.pa_pa, act.pb_pa, act.flow_a_m3_s, act.flow_b_m3_s, act.force(float(v[k])))
        assert all(math.isfinite(q) for q in vals)
        assert 0.0 <= act.pa_pa <= supply.supply_pa and 0.0 <= act.pb_pa <= supply.supply_pa
        assert -1.0 <= act.spool <= 1.0


# --- Set-up ----------------------------------------------------------------------------


def test_areas_and_initial_state():
    assert CYL.area_a_m2 == pytest.approx(2.0106e-4, rel=1e-4)
    assert CYL.area_b_m2 == CYL.area_a_m2
    act = actuator()
    assert act.spool == 0.0
    assert act.pa_pa == act.pb_pa == pytest.approx(8.0e6)
    assert act.force(0.0) == 0.0
    # Single-rod: zero net force, pressures about mid.
    rod = dataclasses.replace(CYL, rod_m=0.01)
    assert rod.area_b_m2 == pytest.approx(math.pi * (0.016**2 - 0.01**2) / 4)
    act = actuator(rod)
    assert act.force(0.0) == pytest.approx(0.0, abs=1e-9)
    assert (act.pa_pa + act.pb_pa) / 2 == pytest.approx(8.0e6)
    assert act.pa_pa < 8.0e6 < act.pb_pa <= SUPPLY.supply_pa


def test_friction_is_smoothed_coulomb_plus_viscous():
    act = actuator()
    assert act.force(0.1) == pytest.approx(-(20.0 * math.tanh(100.0) + 200.0 * 0.1))
    assert act.force(-1e-3) == pytest.approx(20.0 * math.tanh(1.0) + 200.0 * 1e-3)


@pytest.mark.parametrize(
    "change",
    [
        ("valve", {"spool_freq_hz": 0.0}),
        ("cylinder", {"rod_m": 0.02}),
        ("supply", {"tank_pa": 2.0e7}),
    ],
)
def test_meaningless_parameters_are_refused(change):
    which, fields = change
    params = {"valve": VALVE, "cylinder": CYL, "supply": SUPPLY}
    params[which] = dataclasses.replace(params[which], **fields)
    with pytest.raises(ModelError):
        HydraulicActuator(**params, dt_s=DT, x0_m=0.04)


def test_the_force_step_returns_is_force_at_the_new_pressures_bit_for_bit():
    # The sim couples with step()'s return (one call a physics step); force() is the
    # formula's other home: the two must never drift apart.
    act = actuator()
    for k in range(200):
        u, v = math.sin(k / 7.0), 0.05 * math.cos(k / 5.0)
        assert act.step(u, 0.04 + 0.01 * math.sin(k / 11.0), v) == act.force(v)


# --- Null bias ---------------------------------------------------------------------------
def test_a_null_bias_offsets_the_spool_so_a_zero_command_moves_the_rod():
    """The spool follows ``u + null_bias``: at a zero command it settles at the bias, and
    an unloaded rod then creeps out at the bias's share of the no-load speed (+); without
    a bias the same zero command holds it (the valve's null shift that identify fits)."""
    biased = actuator(cyl=NO_FRICTION, valve=dataclasses.replace(VALVE, null_bias=0.02))
    still = actuator(cyl=NO_FRICTION)
    x_biased = drive_mass(biased, 0.0, 1.0, 0.04, 400)
    x_still = drive_mass(still, 0.0, 1.0, 0.04, 400)
    assert biased.spool == pytest.approx(0.02, rel=1e-3)
    assert still.spool == 0.0
    speed = (x_biased[-1] - x_biased[-101]) / (100 * DT)
    assert speed > 1e-3  # 2 % of a ~0.2 m/s no-load speed: a few mm/s, extending
    assert abs(x_still[-1] - 0.04) < 1e-6


def test_a_null_bias_outside_the_spool_travel_is_refused():
    with pytest.raises(ModelError, match="null bias"):
        actuator(valve=dataclasses.replace(VALVE, null_bias=1.0))
