"""One hydraulic actuator of the simulated rig: a servo valve feeding a cylinder.

Model
-----
A four-way, critical-centre servo valve (zero lap) meters oil from the supply to one
cylinder chamber and from the other chamber to tank. The cylinder is double acting; chamber
A is the cap (extend) side, B the rod side. Table 2 of the paper gives a 16 mm bore, 80 mm
stroke, 160 bar supply and a valve rated at 2.5 L/min; the rest (rated drop, spool
bandwidth, leakage, dead volume, friction) are parameters, see ``configs/sim.toml``.

* Spool: normalised position ``x_v`` in [-1, 1] follows the normalised command ``u`` as a
  second-order system, ``ẍ_v = ω² (u + b - x_v) - 2 ζ ω ẋ_v``, ω = 2π f_spool, with
  ``b`` the valve's null bias (the spool's offset at a zero command; 0 by default).
* Metering edges: a sharp-edged orifice, ``Q = K_v |x_v| sqrtsgn(Δp)``. The rated flow is
  at the rated *total* valve drop, which a symmetric valve splits over its two edges, so
  ``K_v = Q_rated / sqrt(Δp_rated / 2)``. ``x_v > 0``: supply→A and B→tank; ``x_v < 0``:
  A→tank and supply→B. ``sqrtsgn`` is regularised below ``p_l`` (about 0.1 bar) as
  ``Δp / (Δp² + p_l²)^(1/4)``: laminar (linear, finite slope) near Δp = 0, within 0.3 % of
  the square root above 10 p_l, smooth everywhere.
* Null (centre) leakage, constant in the spool position, into each chamber:
  ``Q_null = L (p_s - p) - L (p - p_t)``; cross-piston leakage ``Q_x = C (p_a - p_b)`` A→B.
* Chambers: ``V_a = V_0 + A_a x``, ``V_b = V_0 + A_b (s - x)`` and
  ``ṗ_a = β / V_a (Q_A - A_a v - Q_x)``, ``ṗ_b = β / V_b (Q_B + A_b v + Q_x)``,
  with β the effective bulk modulus (oil, hoses and entrained air together), constant.
* Force on the rod, + extending: ``F = p_a A_a - p_b A_b - F_c tanh(v / v_s) - c v``.

Assumptions: gauge pressures; supply and tank pressures are constant (an ideal supply with
an accumulator, no line dynamics); no cavitation or air-release model, so chamber pressures
are simply floored at 0 gauge; they are capped at ``SupplyParams.relief_pa``: a load that
drives the rod against its oil (a hard landing) pushes a chamber above the supply (oil then
flows back through the valve into the supply line), up to the relief valve, where the rod
gives way (by default the supply itself, about p_s A = 3.2 kN); isothermal, constant β;
the end stops are the multibody sim's business (the extension is only clamped to the
stroke here, for the chamber volumes); flow forces on the spool, and valve saturation
other than the spool's ±1 travel, are ignored.

Integration (per call of :meth:`HydraulicActuator.step`, fixed ``dt``): the spool by its exact
zero-order-hold discretisation, then both chamber pressures by one linearly implicit Euler
step (see the comment in :meth:`HydraulicActuator.step`). Plain floats and :mod:`math` only,
as the sim calls this twice a millisecond from Python.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from hopper_rt.errors import ModelError

#: Transition pressure of the regularised orifice law, Pa: laminar below, turbulent above.
LAMINAR_PA = 1.0e4
#: Velocity scale of the smoothed Coulomb friction, m/s.
FRICTION_V_M_S = 1.0e-3


@dataclass(frozen=True, slots=True)
class ValveParams:
    """Servo valve. Flows m^3/s, pressures Pa, frequency Hz.

    ``rated_flow_m3_s`` at full opening and ``rated_drop_pa`` total drop (both edges);
    ``spool_freq_hz`` and ``spool_damping`` the spool's natural frequency and damping
    ratio; ``null_leak_m3_s_pa`` the centre leakage conductance of each edge pair;
    ``null_bias`` the spool's offset at a zero command, a fraction of full travel (a
    valve's null shift: the spool follows ``u + null_bias``).
    """

    rated_flow_m3_s: float
    rated_drop_pa: float
    spool_freq_hz: float
    spool_damping: float
    null_leak_m3_s_pa: float
    null_bias: float = 0.0


@dataclass(frozen=True, slots=True)
class CylinderParams:
    """Double-acting cylinder. Lengths m, volumes m^3, forces N.

    ``rod_m = 0`` is a through-rod (equal-area) cylinder as far as the areas go.
    ``dead_volume_m3`` is the oil between valve and piston at each end of the stroke.
    """

    bore_m: float
    rod_m: float
    stroke_m: float
    dead_volume_m3: float
    coulomb_n: float
    viscous_n_s_m: float
    cross_leak_m3_s_pa: float

    @property
    def area_a_m2(self) -> float:
        """Cap-side piston area π d²/4, m^2."""
        return math.pi * self.bore_m**2 / 4.0

    @property
    def area_b_m2(self) -> float:
        """Rod-side annulus area π (d² - d_rod²)/4, m^2."""
        return math.pi * (self.bore_m**2 - self.rod_m**2) / 4.0


@dataclass(frozen=True, slots=True)
class SupplyParams:
    """Supply and tank pressures (gauge, Pa) and the oil's effective bulk modulus (Pa).

    ``relief_pa`` is the highest chamber pressure (Pa): an external load can drive a
    chamber above the supply (the valve then passes oil back into the supply line), up to
    the relief valve or line rating. ``None`` caps the chambers at the supply.
    """

    supply_pa: float
    tank_pa: float
    bulk_modulus_pa: float
    relief_pa: float | None = None


def _check(params: ValveParams, cyl: CylinderParams, sup: SupplyParams, dt_s: float) -> None:
    bad = []
    if not params.rated_flow_m3_s > 0 or not params.rated_drop_pa > 0:
        bad.append("valve rated flow and drop must be > 0")
    if not params.spool_freq_hz > 0 or not params.spool_damping > 0:
        bad.append("spool frequency and damping must be > 0")
    if not -1.0 < params.null_bias < 1.0:
        bad.append("null bias must be within (-1, 1)")
    if params.null_leak_m3_s_pa < 0 or cyl.cross_leak_m3_s_pa < 0:
        bad.append("leakage coefficients must be >= 0")
    if not cyl.bore_m > cyl.rod_m >= 0 or not cyl.stroke_m > 0 or not cyl.dead_volume_m3 > 0:
        bad.append("need bore > rod >= 0, stroke > 0, dead volume > 0")
    if cyl.coulomb_n < 0 or cyl.viscous_n_s_m < 0:
        bad.append("friction coefficients must be >= 0")
    if not sup.supply_pa > sup.tank_pa >= 0 or not sup.bulk_modulus_pa > 0:
        bad.append("need supply > tank >= 0 (gauge) and bulk modulus > 0")
    if sup.relief_pa is not None and not sup.relief_pa >= sup.supply_pa:
        bad.append("relief pressure must be at least the supply")
    if not dt_s > 0:
        bad.append("dt must be > 0")
    if bad:
        raise ModelError("hydraulic actuator: " + "; ".join(bad))


class HydraulicActuator:
    """Servo valve and cylinder, stepped at a fixed ``dt_s`` by the multibody sim.

    Parameters
    ----------
    valve, cylinder, supply : ValveParams, CylinderParams, SupplyParams
        Parameters, SI units, gauge pressures.
    dt_s : float
        Time step of every :meth:`step`, s (the sim's physics step, 0.5 ms).
    x0_m : float
        Initial rod extension from fully retracted, m (0..stroke).

    Notes
    -----
    Initial state: spool centred and at rest; pressures with zero net force,
    ``p_a A_a = p_b A_b``, their mean at ``(p_s + p_t)/2`` (both at that mid pressure for
    equal areas), scaled down if that would put one above the supply.
    """

    __slots__ = (
        "_a2", "_aa", "_ab", "_bias", "_dead", "_dtb", "_fc", "_fv", "_g0", "_g1", "_inv_vs", "_kv",
        "_leak", "_p00", "_p01", "_p10", "_p11", "_p_max", "_pa", "_pb", "_ps", "_pt", "_qa", "_qb",
        "_stroke", "_vb_full", "_vs", "_x", "_xc", "_xs", "cylinder", "dt_s", "supply", "valve",
    )

    def __init__(
        self,
        valve: ValveParams,
        cylinder: CylinderParams,
        supply: SupplyParams,
        dt_s: float,
        x0_m: float,
        *,
        laminar_pa: float = LAMINAR_PA,
    ) -> None:
        _check(valve, cylinder, supply, dt_s)
        if not 0.0 <= x0_m <= cylinder.stroke_m:
            raise ModelError(f"hydraulic actuator: x0 = {x0_m} m outside the stroke")
        self.valve, self.cylinder, self.supply, self.dt_s = valve, cylinder, supply, dt_s
        # Spool: exact ZOH discretisation of d/dt [x, xd] = A [x, xd] + B u, from the
        # exponential of the augmented matrix [[A, B], [0, 0]] dt.
        w = 2.0 * math.pi * valve.spool_freq_hz
        z = valve.spool_damping
        m = np.array([[0.0, 1.0, 0.0], [-w * w, -2.0 * z * w, w * w], [0.0, 0.0, 0.0]])
        e = expm(m * dt_s)
        self._p00, self._p01, self._g0 = (float(e[0, 0]), float(e[0, 1]), float(e[0, 2]))
        self._p10, self._p11, self._g1 = (float(e[1, 0]), float(e[1, 1]), float(e[1, 2]))
        # Orifice: the rated flow at half the rated total drop across each edge.
        self._kv = valve.rated_flow_m3_s / math.sqrt(valve.rated_drop_pa / 2.0)
        self._a2 = laminar_pa * laminar_pa
        self._leak = valve.null_leak_m3_s_pa
        self._bias = valve.null_bias
        self._xc = cylinder.cross_leak_m3_s_pa
        self._aa = cylinder.area_a_m2
        self._ab = ab = cylinder.area_b_m2
        self._dead = cylinder.dead_volume_m3
        self._stroke = cylinder.stroke_m
        self._vb_full = cylinder.dead_volume_m3 + ab * cylinder.stroke_m
        self._dtb = dt_s * supply.bulk_modulus_pa
        self._ps, self._pt = supply.supply_pa, supply.tank_pa
        self._p_max = supply.supply_pa if supply.relief_pa is None else supply.relief_pa
        self._fc, self._fv = cylinder.coulomb_n, cylinder.viscous_n_s_m
        self._inv_vs = 1.0 / FRICTION_V_M_S
        self.reset(x0_m)

    def reset(self, x0_m: float) -> None:
        """Back to the initial state (see the class's Notes) at rod extension ``x0_m``,
        m: spool centred at rest, pressures at zero net force about mid-supply. Cheaper
        than a new actuator (no matrix exponential): identify restarts the sim this way
        at every segment."""
        if not 0.0 <= x0_m <= self._stroke:
            raise ModelError(f"hydraulic actuator: x0 = {x0_m} m outside the stroke")
        supply, aa, ab = self.supply, self._aa, self._ab
        self._xs = self._vs = 0.0
        self._qa = self._qb = 0.0
        self._x = x0_m
        # Zero net force, mean pressure at mid: p_a = 2 p_m A_b/(A_a+A_b), p_b = ... A_a.
        s = (supply.supply_pa + supply.tank_pa) / (aa + ab)
        s = min(s, supply.supply_pa / max(aa, ab))
        self._pa, self._pb = s * ab, s * aa

    # --- readouts -----------------------------------------------------------------------

    @property
    def spool(self) -> float:
        """Normalised spool position, -1..1 (+: supply→A, extends)."""
        return self._xs

    @property
    def spool_rate(self) -> float:
        """Spool velocity, normalised travel per second."""
        return self._vs

    @property
    def pa_pa(self) -> float:
        """Chamber A (cap side) pressure, Pa gauge."""
        return self._pa

    @property
    def pb_pa(self) -> float:
        """Chamber B (rod side) pressure, Pa gauge."""
        return self._pb

    @property
    def flow_a_m3_s(self) -> float:
        """Valve flow into chamber A over the last step (metering and null leak), m^3/s."""
        return self._qa

    @property
    def flow_b_m3_s(self) -> float:
        """Valve flow into chamber B over the last step (metering and null leak), m^3/s."""
        return self._qb

    def stiffness_n_m(self, x_m: float | None = None) -> float:
        """Hydraulic stiffness of the oil columns, ``β (A_a²/V_a + A_b²/V_b)``, N/m.

        At the last extension passed to :meth:`step` (or ``x0_m``) unless ``x_m`` is given.
        """
        x = self._x if x_m is None else x_m
        beta = self.supply.bulk_modulus_pa
        va = self._dead + self._aa * x
        vb = self._vb_full - self._ab * x
        return beta * (self._aa**2 / va + self._ab**2 / vb)

    def settle_spool(self, commands: list[float]) -> None:
        """Set the spool's state to where it would be after these normalised commands,
        oldest first, each held for one ``dt_s``, from rest at the bias (the spool is a
        linear filter of the command alone, so its state follows from the command history
        exactly: ``hopper-rt identify`` restarts the sim mid-run this way)."""
        xs, vs = self._bias, 0.0
        for u in commands:
            u = min(1.0, max(-1.0, u + self._bias))
            xs, vs = (self._p00 * xs + self._p01 * vs + self._g0 * u,
                      self._p10 * xs + self._p11 * vs + self._g1 * u)
            xs = min(1.0, max(-1.0, xs))
        self._xs, self._vs = xs, vs

    # --- the hot path -------------------------------------------------------------------

    def force(self, v_m_s: float) -> float:
        """Force on the rod along its axis, N, + extending.

        ``F = p_a A_a - p_b A_b - F_c tanh(v / v_s) - c v`` with ``v_s`` = 1 mm/s.
        The Coulomb term is smoothed because a discontinuous ``sign(v)`` makes an explicit
        multibody step chatter by ±F_c about v = 0; tanh makes it a steep but finite
        viscous band (slope F_c / v_s) instead. There is no stiction: under a load below F_c
        the rod creeps at under about v_s rather than sticking.

        Parameters
        ----------
        v_m_s : float
            Rod velocity, m/s, + extending.
        """
        return (
            self._pa * self._aa
            - self._pb * self._ab
            - self._fc * math.tanh(v_m_s * self._inv_vs)
            - self._fv * v_m_s
        )

    # Long on purpose: it runs for both cylinders every physics step (every 0.5 ms of sim
    # time), so it is written out on plain floats and locals, with no helper calls.
    def step(self, u: float, x_m: float, v_m_s: float) -> float:
        """Advance the spool and both chamber pressures by ``dt_s``; returns the rod force
        at the new pressures, :meth:`force` of ``v_m_s`` (the multibody step needs it at
        once: one call, not two).

        Parameters
        ----------
        u : float
            Normalised valve command; held over the step. The spool follows it plus the
            valve's null bias, clamped to [-1, 1].
        x_m : float
            Rod extension from fully retracted, m (clamped to 0..stroke for the volumes).
        v_m_s : float
            Rod velocity, m/s, + extending; taken as constant over the step.
        """
        if self._bias:  # skipped at zero: u + 0.0 is u, but a -0.0 would become +0.0
            u += self._bias
        if u > 1.0:
            u = 1.0
        elif u < -1.0:
            u = -1.0
        xs, vs = self._xs, self._vs
        xs, vs = (
            self._p00 * xs + self._p01 * vs + self._g0 * u,
            self._p10 * xs + self._p11 * vs + self._g1 * u,
        )
        if xs > 1.0:
            xs = 1.0
            if vs > 0.0:
                vs = 0.0
        elif xs < -1.0:
            xs = -1.0
            if vs < 0.0:
                vs = 0.0
        self._xs, self._vs = xs, vs

        if x_m < 0.0:
            x_m = 0.0
        elif x_m > self._stroke:
            x_m = self._stroke
        self._x = x_m
        # dt β / V of each chamber, Pa per m^3 of net inflow.
        ga = self._dtb / (self._dead + self._aa * x_m)
        gb = self._dtb / (self._vb_full - self._ab * x_m)
        pa, pb, ps, pt = self._pa, self._pb, self._ps, self._pt

        # Pressures: write each flow path as a conductance G to a fixed pressure (supply or
        # tank); a metering edge has G = K_v |x_v| / (Δp² + p_l²)^(1/4), which times Δp is
        # exactly the regularised orifice law. Freeze the G's at the start of the step and
        # take one implicit Euler step of the then linear 2x2 system (a linearly implicit,
        # Picard-linearised Euler step, using the secant instead of the tangent slope of
        # the flow-pressure curve). Why: a chamber's orifice time constant V / (β G) is
        # about 50 µs near Δp = 0 at full opening (down to ~10 µs at the end of the stroke),
        # far below dt, so an explicit step explodes. Implicit Euler is L-stable, so that
        # mode is damped without ringing; with the secant slope the step is also monotone
        # and, with v = 0, keeps the pressures between tank and supply (the system matrix
        # is an M-matrix), whereas the tangent (Rosenbrock) step overshoots a square-root
        # orifice by up to 2x and rings at period 2 dt in small volumes. Steady states are
        # exact (the step vanishes iff the flows balance), so no-load speed and stall
        # pressures are not biased by the integrator; away from them it is first-order
        # accurate, with errors set by the slow (mechanical) motion, not the fast mode.
        # Exponential relaxation would be exact per chamber but cannot couple the chambers
        # through the cross-piston leak without a 2x2 matrix exponential per step.
        leak = self._leak
        gas = gat = gbs = gbt = leak
        if xs > 0.0:
            k = self._kv * xs
            d = ps - pa
            gas += k / math.sqrt(math.sqrt(d * d + self._a2))
            d = pb - pt
            gbt += k / math.sqrt(math.sqrt(d * d + self._a2))
        elif xs < 0.0:
            k = -self._kv * xs
            d = pa - pt
            gat += k / math.sqrt(math.sqrt(d * d + self._a2))
            d = ps - pb
            gbs += k / math.sqrt(math.sqrt(d * d + self._a2))
        c = self._xc
        # (1 + ga ΣG_a) pa' - ga C pb' = pa + ga (G_as ps + G_at pt - A_a v), and for B.
        m11 = 1.0 + ga * (gas + gat + c)
        m22 = 1.0 + gb * (gbs + gbt + c)
        ra = pa + ga * (gas * ps + gat * pt - self._aa * v_m_s)
        rb = pb + gb * (gbs * ps + gbt * pt + self._ab * v_m_s)
        if c == 0.0:
            pa = ra / m11
            pb = rb / m22
        else:
            m12 = ga * c
            m21 = gb * c
            det = m11 * m22 - m12 * m21
            pa = (ra * m22 + m12 * rb) / det
            pb = (m11 * rb + m21 * ra) / det
        # No cavitation model: floor at 0 gauge; the relief caps the top.
        p_max = self._p_max
        if pa < 0.0:
            pa = 0.0
        elif pa > p_max:
            pa = p_max
        if pb < 0.0:
            pb = 0.0
        elif pb > p_max:
            pb = p_max
        self._pa, self._pb = pa, pb
        # The valve flows the step used (frozen conductances, end-of-step pressures).
        self._qa = gas * (ps - pa) + gat * (pt - pa)
        self._qb = gbs * (ps - pb) + gbt * (pt - pb)
        return (pa * self._aa - pb * self._ab
                - self._fc * math.tanh(v_m_s * self._inv_vs) - self._fv * v_m_s)
