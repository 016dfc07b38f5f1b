"""Tight-tolerance reference integrations of models (a) and (b), for the tests.

Nothing here calls :mod:`.massless` or :mod:`.compliant`: both models are integrated
numerically from their equations with ``scipy.integrate.solve_ivp`` (DOP853) and
terminal events, one phase at a time, so the production solvers (closed form for model
(a), a looser event loop for model (b)) can be checked against them. Units are SI:
metres, seconds, m/s.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

from hopper_rt.errors import ModelError


def _event(fun, direction: float):
    fun.terminal, fun.direction = True, direction
    return fun


def massless_reference_apexes(h0, qs, params, rtol=1e-12, atol=1e-14) -> list[float]:
    """Apex heights of model (a) from integrating Eq. 1 as one hybrid ODE.

    The state is ``[h, ḣ]`` with ``h`` measured from the touchdown point. Flight is
    ``ḧ = -g`` until ``h`` falls through 0 (touchdown, actuator at ``d = 0``); stance is
    ``ḧ = -g - 2ζω_n(ḣ - q) - ω_n²(h - q t')``, ``t'`` from touchdown, until ``h - q t'``
    rises through 0 (lift-off); flight again until ``ḣ`` falls through 0 (apex).

    Parameters
    ----------
    h0 : float
        Starting apex height (m), body at rest.
    qs : sequence of float
        Actuator speed (m/s) of each stance, one per hop.
    params : MasslessParams
        ``g`` (m/s²), ``zeta`` and ``omega_n`` (rad/s).
    rtol, atol : float
        Integrator tolerances (relative; absolute in m and m/s).

    Returns
    -------
    list of float
        The apex height (m) after each hop, ``len(qs)`` values.

    Raises
    ------
    ModelError
        If an apex is not above the touchdown point, the foot never loads
        (``v + q <= 0``) or a phase does not end.
    """
    g, zeta, wn = params.g, params.zeta, params.omega_n
    horizon = 10.0 * (2.0 * math.pi / wn) + 10.0  # ample for any one phase (s)

    def phase(rhs, y0, event):
        sol = solve_ivp(rhs, (0.0, horizon), y0, method="DOP853", events=[event],
                        rtol=rtol, atol=atol)
        if not sol.t_events[0].size:
            raise ModelError("massless reference: phase did not end within the horizon")
        return float(sol.t_events[0][0]), sol.y_events[0][0]

    def flight(t, y):
        return (y[1], -g)

    apexes, h = [], float(h0)
    for q in qs:
        if not h > 0.0:
            raise ModelError(f"massless reference: apex {h!r} m is not above touchdown")

        def stance(t, y, q=q):
            return (y[1], -g - 2.0 * zeta * wn * (y[1] - q) - wn * wn * (y[0] - q * t))

        _, y_td = phase(flight, [h, 0.0], _event(lambda t, y: y[0], -1.0))
        if q - y_td[1] <= 0.0:  # touchdown speed -y_td[1] plus q
            raise ModelError("massless reference: the foot never loads (need v + q > 0)")
        _, y_lo = phase(stance, [0.0, y_td[1]], _event(lambda t, y, q=q: y[0] - q * t, 1.0))
        if y_lo[1] <= 0.0:  # already falling at lift-off: the lift-off point is the apex
            h = float(y_lo[0])
        else:
            _, y_top = phase(flight, y_lo, _event(lambda t, y: y[1], -1.0))
            h = float(y_top[0])
        apexes.append(h)
    return apexes


def _ground_force(h_f: float, v_f: float, f0: float, delta0: float, c_gr: float) -> float:
    """Eq. 19, ``F0 (-h_f/δ0)^1.5 - c_gr ḣ_f`` below the surface, never pulling (N)."""
    if h_f >= 0.0:
        return 0.0
    return max(0.0, f0 * (-h_f / delta0) ** 1.5 - c_gr * v_f)


def compliant_reference_apexes(cfg_paper, qs, grounds, rtol=1e-13, atol=1e-14) -> list[float]:
    """Apex heights of model (b) from an event loop of its own at tight tolerances.

    State ``[h_b, v_b, h_f, v_f]`` (m, m/s), body and foot at rest at ``h0`` to start,
    actuator at zero. Spring ``k`` and damper ``c`` act on ``h_b - h_f - d`` with the
    actuator extension ``d`` in series; the ground pushes the foot by Eq. 19. Stance
    (``d`` grows at ``q`` from its touchdown value) ends when the foot rises through the
    surface while the body moves up; flight (``d`` back to zero at ``retract_speed``,
    then held) ends when the foot falls through it while the body moves down. Other
    crossings are stepped over and the phase goes on. The apex is the body's highest
    point in the flight.

    Parameters
    ----------
    cfg_paper : PaperConfig
        ``load_config().paper``: gravity, ``compliant`` and ``ground`` tables.
    qs : sequence of float
        Actuator speed (m/s) of each stance, one per hop.
    grounds : sequence of str
        ``"hard"`` or ``"soft"`` for each stance and the flight after it (the first
        one also for the initial fall).
    rtol, atol : float
        Integrator tolerances (relative; absolute in m and m/s).

    Returns
    -------
    list of float
        The body's apex height (m) above the surface after each hop, ``len(qs)`` values.

    Raises
    ------
    ModelError
        If a stance or a flight does not end within 5 s.
    """
    c, g = cfg_paper.compliant, cfg_paper.g_m_s2
    m_b, m_f, k, damp = c.body_mass_kg, c.foot_mass_kg, c.k_n_m, c.c_n_s_m

    def run(t, y, d0, rate, t_end, gr, want, top):
        """Integrate with ``d = d0 + rate (t' - t)`` from ``t`` to ``t_end`` or to the
        accepted crossing: the one in direction ``want`` (+1 lift-off, -1 touchdown) with
        the body moving the same way. Returns ``(t, y, d, ended, top)``.
        """
        t_start = t

        def rhs(tt, s):
            spring = -k * (s[0] - s[2] - d0 - rate * (tt - t_start)) - damp * (s[1] - s[3] - rate)
            f_gr = _ground_force(s[2], s[3], gr.f0_n, gr.delta0_m, gr.c_gr_n_s_m)
            return (s[1], spring / m_b - g, s[3], (f_gr - spring) / m_f - g)

        def body_top(tt, s):
            return s[1]

        body_top.direction = -1.0
        direction = 1.0 if y[2] < 0.0 or (y[2] == 0.0 and y[3] < 0.0) else -1.0
        ended = False
        while t < t_end and not ended:
            foot = _event(lambda tt, s: s[2], direction)
            sol = solve_ivp(rhs, (t, t_end), y, method="DOP853", events=[foot, body_top],
                            rtol=rtol, atol=atol)
            if sol.y_events[1].size:
                top = max(top, float(np.max(sol.y_events[1][:, 0])))
            if not sol.t_events[0].size:
                t, y = float(sol.t[-1]), sol.y[:, -1]
                break
            t, y = float(sol.t_events[0][0]), sol.y_events[0][0].copy()
            y[2] = 0.0
            ended = direction == want and y[1] * want > 0.0
            direction = -direction
        return t, y, d0 + rate * (t - t_start), ended, top

    def fly(t, y, d, gr):
        """Flight from ``t``: retract ``d`` to zero, then hold. Returns the touchdown
        ``(t, y, d)`` and the apex height."""
        top, pieces = float(y[0]), [(0.0, t + 5.0)]
        if d != 0.0:
            pieces = [(-math.copysign(c.retract_speed_m_s, d), t + abs(d) / c.retract_speed_m_s),
                      (0.0, t + 5.0)]
        for rate, t_end in pieces:
            t, y, d, ended, top = run(t, y, d, rate, t_end, gr, -1.0, top)
            if ended:
                return t, y, d, top
            d = d if rate == 0.0 else 0.0  # the retraction ends exactly at zero
        raise ModelError("compliant reference: no touchdown within 5 s")

    h0 = c.h0_m
    start = np.array([h0, 0.0, h0, 0.0])
    t, y, d, _ = fly(0.0, start, 0.0, getattr(cfg_paper.ground, grounds[0]))
    apexes = []
    for q, name in zip(qs, grounds, strict=True):
        gr = getattr(cfg_paper.ground, name)
        t, y, d, ended, _ = run(t, y, d, q, t + 5.0, gr, 1.0, 0.0)
        if not ended:
            raise ModelError("compliant reference: no lift-off within 5 s")
        t, y, d, top = fly(t, y, d, gr)
        apexes.append(top)
    return apexes
