"""The analytic hopping-height controller of Section 3 of the paper.

Everything here is a plain function of explicit parameters (python-control style): no
state, no configuration lookups. Units are SI throughout: metres, seconds, m/s.

The stance model behind the gains is the massless-foot spring-damper hopper of Eq. 1 with
gravity neglected in stance (Eq. 2). Extending the actuator at a constant speed ``q``
through a stance that starts with touchdown speed ``v1`` gives the lift-off speed

.. math:: v_2 = C_R (v_1 + q) + q                                         (Eq. 6)

with the coefficient of restitution

.. math:: C_R = \\exp\\left(-\\pi\\zeta / \\sqrt{1 - \\zeta^2}\\right)         (Eq. 7)

Solving Eq. 6 for ``q`` gives the control law ``q = K_L v_1 + K_Δ (v_2 - v_1)`` (Eq. 8).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hopper_rt.errors import ModelError


def restitution(zeta: float) -> float:
    """Coefficient of restitution ``C_R`` of a damped stance (Eq. 7).

    Parameters
    ----------
    zeta : float
        Damping ratio of the foot spring-damper, ``0 <= zeta < 1``.

    Returns
    -------
    float
        ``exp(-pi zeta / sqrt(1 - zeta^2))``: the ratio of lift-off to touchdown speed of
        a passive stance with gravity neglected.
    """
    if not 0.0 <= zeta < 1.0:
        raise ModelError(f"damping ratio zeta = {zeta!r}: must be in [0, 1)")
    return math.exp(-math.pi * zeta / math.sqrt(1.0 - zeta * zeta))


@dataclass(frozen=True)
class AnalyticGains:
    """The analytic gains of Eqs. 9-10 in the three forms of the control law.

    Attributes
    ----------
    c_r : float
        Coefficient of restitution (Eq. 7), dimensionless.
    k_l, k_delta : float
        Speed form, Eq. 11: ``q = K_L v_n + K_Δ (v_{n+1} - v_n)``; dimensionless.
    k_a, k_b : float
        Square-root-height form, Eq. 14: ``q = K_a √h_n + K_b (√h_{n+1} - √h_n)``;
        in m^0.5/s.
    k_alpha, k_beta : float
        Flight-time form, Eq. 15: ``q = K_α T_fn + K_β (T_f(n+1) - T_fn)``; in m/s².
    """

    c_r: float
    k_l: float
    k_delta: float
    k_a: float
    k_b: float
    k_alpha: float
    k_beta: float


def analytic_gains(zeta: float, g: float) -> AnalyticGains:
    """Analytic gains for damping ratio ``zeta`` and gravity ``g`` (m/s²).

    ``K_L = (1 - C_R) / (1 + C_R)`` (Eq. 9) and ``K_Δ = 1 / (1 + C_R)`` (Eq. 10). The
    other forms follow from ``v = √(2 g h)`` (Eq. 13), giving ``K_a = √(2g) K_L``,
    ``K_b = √(2g) K_Δ``, and from ``v = g T_f / 2`` (Eq. 12), giving ``K_α = g K_L / 2``,
    ``K_β = g K_Δ / 2``.
    """
    c_r = restitution(zeta)
    k_l = (1.0 - c_r) / (1.0 + c_r)
    k_delta = 1.0 / (1.0 + c_r)
    root_2g = math.sqrt(2.0 * g)
    return AnalyticGains(
        c_r=c_r,
        k_l=k_l,
        k_delta=k_delta,
        k_a=root_2g * k_l,
        k_b=root_2g * k_delta,
        k_alpha=0.5 * g * k_l,
        k_beta=0.5 * g * k_delta,
    )


def liftoff_speed(v_touchdown: float, q: float, c_r: float) -> float:
    """Lift-off speed predicted by Eq. 6, ``v2 = C_R (v1 + q) + q`` (m/s)."""
    return c_r * (v_touchdown + q) + q


# --- Eqs. 12-13: touchdown speed, apex height and flight time -------------------------


def speed_from_height(height_m: float, g: float) -> float:
    """Touchdown speed (m/s) after an apex ``height_m`` above the touchdown point (Eq. 13)."""
    return math.sqrt(2.0 * g * height_m)


def height_from_speed(speed_m_s: float, g: float) -> float:
    """Apex height (m) reached from a lift-off speed ``speed_m_s`` (inverse of Eq. 13)."""
    return speed_m_s * speed_m_s / (2.0 * g)


def speed_from_flight_time(flight_time_s: float, g: float) -> float:
    """Touchdown speed (m/s) of a ballistic flight lasting ``flight_time_s`` (Eq. 12)."""
    return 0.5 * g * flight_time_s


def flight_time_from_speed(speed_m_s: float, g: float) -> float:
    """Flight time (s) of a ballistic flight launched at ``speed_m_s`` (inverse of Eq. 12)."""
    return 2.0 * speed_m_s / g


# --- The control law in its three forms -----------------------------------------------


def control_law(y_now: float, y_next: float, k1: float, k2: float) -> float:
    """The stance actuator speed ``q = K1 y_n + K2 (y_{n+1} - y_n)`` (m/s).

    This one expression is Eq. 11 when ``y`` is the touchdown speed, Eq. 14 when it is the
    square root of the apex height and Eq. 15 when it is the flight time: the forms differ
    only in the hop variable ``y`` and the units of the gains. ``y_now`` is the measured
    value of the hop just landed, ``y_next`` the demanded value for the next hop.
    """
    return k1 * y_now + k2 * (y_next - y_now)


def control_speed_form(v_now: float, v_next: float, k1: float, k2: float) -> float:
    """Eq. 11: ``q = K1 v_n + K2 (v_{n+1} - v_n)`` with touchdown speeds in m/s."""
    return control_law(v_now, v_next, k1, k2)


def control_sqrt_height_form(h_now: float, h_next: float, ka: float, kb: float) -> float:
    """Eq. 14: ``q = K_a √h_n + K_b (√h_{n+1} - √h_n)`` with apex heights in metres."""
    return control_law(math.sqrt(h_now), math.sqrt(h_next), ka, kb)


def control_flight_time_form(tf_now: float, tf_next: float, ka: float, kb: float) -> float:
    """Eq. 15: ``q = K_α T_fn + K_β (T_f(n+1) - T_fn)`` with flight times in seconds."""
    return control_law(tf_now, tf_next, ka, kb)


# --- Eqs. 16-18: gain identification from the last two hops ---------------------------


@dataclass(frozen=True)
class GainUpdate:
    """Result of one gain identification (Eqs. 16-18).

    Attributes
    ----------
    k1, k2 : float
        The gains to use for the next hop (unchanged where a guard held them).
    rho : float
        The conditioning factor of Eq. 18 (dimensionless).
    k1_updated, k2_updated : bool
        Whether each gain took the identified value.
    reason : str
        ``"updated"``, ``"rho"`` (``|ρ|`` at or below the threshold: nothing changed) or
        ``"k2_near_zero"`` (K1 updated, K2 held).
    """

    k1: float
    k2: float
    rho: float
    k1_updated: bool
    k2_updated: bool
    reason: str


def conditioning_rho(y_a: float, y_b: float, y_c: float) -> float:
    """The factor ``ρ`` of Eq. 18 for three consecutive measured hop values.

    With ``y_a = ȳ_{n-2}``, ``y_b = ȳ_{n-1}``, ``y_c = ȳ_n`` and ``Δȳ_k = ȳ_{k+1} - ȳ_k``,
    ``ρ = Δȳ_{n-2} / ȳ_{n-2} - Δȳ_{n-1} / ȳ_{n-1}``. It is scale-free, so it is the same
    whichever form (speed, √height, flight time) the hop variable takes.
    """
    return (y_b - y_a) / y_a - (y_c - y_b) / y_b


def identify_gains(
    y: tuple[float, float, float],
    q: tuple[float, float],
    k_current: tuple[float, float],
    rho_min: float = 0.01,
    k2_min: float = 0.0,
) -> GainUpdate:
    """Identify ``[K1, K2]`` from the last two hops (Eqs. 16-18).

    Each row of Eq. 16 pairs one past hop's measured value ``ȳ_k`` and measured change
    ``Δȳ_k = ȳ_{k+1} - ȳ_k`` with the input ``q_k`` applied in that hop's stance (the
    printed indices are shifted by one; see ``docs/section3.md``)::

        [ ȳ_{n-1}  Δȳ_{n-1} ] [K1]   [q_{n-1}]
        [ ȳ_{n-2}  Δȳ_{n-2} ] [K2] = [q_{n-2}]

    Parameters
    ----------
    y : (float, float, float)
        Measured ``ȳ_{n-2}, ȳ_{n-1}, ȳ_n`` (all positive).
    q : (float, float)
        The inputs ``q_{n-2}, q_{n-1}`` applied in the stances between them (m/s).
    k_current : (float, float)
        The gains in use, kept where a guard applies.
    rho_min : float
        Skip the update when ``|ρ| <= rho_min`` (the paper uses 0.01).
    k2_min : float
        Hold ``K2`` when the identified value is below this (near zero or of the wrong
        sign: the controller fails when ``K2 ≈ 0``).
    """
    y_a, y_b, y_c = y
    q_a, q_b = q
    rho = conditioning_rho(y_a, y_b, y_c)
    if not abs(rho) > rho_min:
        return GainUpdate(*k_current, rho=rho, k1_updated=False, k2_updated=False, reason="rho")
    # Cramer's rule on the 2x2 system; det = ȳ_{n-1} ȳ_{n-2} ρ (Eq. 18).
    d_a, d_b = y_b - y_a, y_c - y_b
    det = y_b * d_a - d_b * y_a
    k1 = (q_b * d_a - d_b * q_a) / det
    k2 = (y_b * q_a - y_a * q_b) / det
    if k2 < k2_min:
        # The paper's guard: keep the identified K1, hold K2.
        return GainUpdate(k1, k_current[1], rho, True, False, "k2_near_zero")
    return GainUpdate(k1, k2, rho, True, True, "updated")
