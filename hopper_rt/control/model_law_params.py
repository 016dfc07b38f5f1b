"""The model law's knobs and its prior: :class:`ModelLawParams`, the scaling of ``V_c`` and
touchdown speed to the models' ``(u, z)`` box, and :func:`prior_from_lookup`.

The law itself is :class:`~hopper_rt.control.model_law.ModelLaw` (its module docstring
states the prior's assumptions); these are re-exported from
:mod:`hopper_rt.control.model_law`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hopper_rt.control import quadratic as q
from hopper_rt.control.lookup import SteadyStateLookup
from hopper_rt.errors import ModelError


@dataclass(frozen=True, slots=True)
class ModelLawParams:
    """The knobs of :class:`ModelLaw` (``[controller.model]``; docs/controller.md).

    Attributes
    ----------
    preview : int
        0: solve each hop alone; 1: look one hop ahead (prepare infeasible steps).
    preview_max_miss_s : float
        The most a prepared hop may be planned to miss its own demand, s.
    memory_hops : float
        Hops over which an observation's information fades back to the prior, ``> 1``.
    period_noise_s : float
        Standard deviation of a hop's period about the model, s.
    speed_noise_m_s : float
        Standard deviation of a touchdown speed about the speed model, m/s.
    prior_period_sd_s, prior_speed_sd_m_s : float
        How far each (scaled) prior coefficient may be off, s and m/s.
    huber_k : float
        Innovations beyond this many standard deviations are down-weighted.
    speed_min_m_s, speed_max_m_s : float
        Touchdown speeds the model works over (its scaling and the monotonicity check).
    contact_time_s, speed_carryover : float
        The lookup prior's assumptions (:mod:`~hopper_rt.control.model_law`'s docstring).
    prior_period_coefficients, prior_speed_coefficients : tuple of float
        A calibrated prior in physical units, terms ``1, V, s, V², V s, s²``; empty:
        build the prior from the lookup.
    max_touchdown_speed_m_s : float
        The safety envelope: no command whose predicted next touchdown is faster, m/s,
        nor one past the speed model's peak.
    speed_smoothing : float
        Share of the measured touchdown speed against the speed model's prediction of
        it, in ``(0, 1]`` (1: the measurement alone).
    envelope_peak_accel_m_s2 : float
        The envelope learns: a hop whose largest accelerometer reading is beyond this,
        m/s², lowers the touchdown-speed ceiling below the speed it touched down at.
    fallback_to_paper : bool
        Hand the hop over to the paper law's PI while the model is refused.
    retract_max_m : float
        The most the preview may retract the leg at the end of a flight, m
        (:mod:`~hopper_rt.control.retraction`; 0: never).
    """

    preview: int
    preview_max_miss_s: float
    memory_hops: float
    period_noise_s: float
    speed_noise_m_s: float
    prior_period_sd_s: float
    prior_speed_sd_m_s: float
    huber_k: float
    speed_min_m_s: float
    speed_max_m_s: float
    contact_time_s: float
    speed_carryover: float
    prior_period_coefficients: tuple[float, ...] = ()
    prior_speed_coefficients: tuple[float, ...] = ()
    max_touchdown_speed_m_s: float = math.inf
    speed_smoothing: float = 1.0
    fallback_to_paper: bool = False
    envelope_peak_accel_m_s2: float = math.inf
    retract_max_m: float = 0.0


def prior_from_lookup(lookup: SteadyStateLookup, v_min: float, v_max: float,
                      params: ModelLawParams, g_m_s2: float) -> tuple[tuple[float, ...], ...]:
    """Physical-unit prior coefficients ``(period, speed)`` built from the lookup.

    The steady period of a command ``V`` is the lookup's inverse ``T_ss(V)``, extended
    beyond the lookup's commands by the straight line through its two ends (the lookup
    says nothing there); its steady touchdown speed is ``s_ss = g (T_ss - t_c) / 2``. Off
    the steady state, a touchdown speed ``s`` lifts off at ``s_lo = s_ss + c (s - s_ss)``
    (``c = speed_carryover``), so

    .. math:: T(V, s) = T_{ss}(V) + \\frac{2 c}{g} (s - s_{ss}), \\qquad S(V, s) = s_{lo},

    sampled on an 11 × 11 grid of the working box and fitted by the quadratic (which
    misses the lookup's own steady states by up to about 12 ms on Eq. 20: the inverse of
    a cubic with a straight extension is not a quadratic).
    """
    t_lo, t_hi = lookup.valid_range_s
    v_lo, v_hi = lookup(t_lo), lookup(t_hi)
    if not v_hi > v_lo:
        raise ModelError("model law prior: the lookup must rise over its range")
    secant = (t_hi - t_lo) / (v_hi - v_lo)

    def steady_period(v: float) -> float:  # the lookup's inverse, by bisection
        if v <= v_lo:
            return t_lo + (v - v_lo) * secant
        if v >= v_hi:
            return t_hi + (v - v_hi) * secant
        a, b = t_lo, t_hi
        for _ in range(60):
            mid = 0.5 * (a + b)
            a, b = (mid, b) if lookup(mid) < v else (a, mid)
        return 0.5 * (a + b)

    c, tc = params.speed_carryover, params.contact_time_s
    v0, vs, s0, ss = scaling(v_min, v_max, params)
    points, periods, speeds = [], [], []
    for i in range(11):
        for j in range(11):
            u, z = -1.0 + 0.2 * i, -1.0 + 0.2 * j
            v, s = v0 + vs * u, s0 + ss * z
            t_ss = steady_period(v)
            s_ss = 0.5 * g_m_s2 * (t_ss - tc)
            s_lo = s_ss + c * (s - s_ss)
            points.append((u, z))
            periods.append(tc + 2.0 * s_lo / g_m_s2)
            speeds.append(s_lo)
    knot = q.knot_of(v0, vs)
    return (q.to_physical(q.fit(points, periods, knot), v0, vs, s0, ss),
            q.to_physical(q.fit(points, speeds, knot), v0, vs, s0, ss))


def scaling(v_min: float, v_max: float, params: ModelLawParams) -> tuple[float, ...]:
    """``(V_0, V_s, s_0, s_s)``: the middle and half-width of the command and speed ranges."""
    return (0.5 * (v_min + v_max), 0.5 * (v_max - v_min),
            0.5 * (params.speed_min_m_s + params.speed_max_m_s),
            0.5 * (params.speed_max_m_s - params.speed_min_m_s))
