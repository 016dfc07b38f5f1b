"""The model law's second lever: ending a flight with the leg retracted.

The stance command ``V_c`` sets how hard the stance pushes; but a step up to a long hop
after a short one asks for more than 10 V can give from the slow touchdown the short hop
ends with. Retracting the leg by ``ρ`` (m: the foot that much higher under the hip than at
the home pose) late in a flight moves the touchdown in two ways the law models:

Ballistic (physics, not fitted)
    The hip falls ``ρ`` further: a touchdown at home depth with downward speed ``s_h``
    becomes one at ``s = √(s_h² + 2 g ρ)``, ``(s - s_h) / g`` later. Read backwards, a
    measured touchdown ``s`` after a retracted flight is the home-depth touchdown
    ``s_h = √(s² - 2 g ρ)`` plus that delay (:func:`home_equivalent`).
The stance it starts (fitted)
    A shorter leg at touchdown gives the stance more stroke to push through. At equal
    touchdown speed, on the nominal sim (open loop, seed 1: a 3 V hop whose flight ended
    0-4 cm short, then one hop at 2, 5 or 10 V; ``/tmp`` script in the issue-24 note): at
    10 V the hop was 18, 30, 38, 41 ms longer for 1-4 cm and its lift-off 0.07, 0.12,
    0.14 m/s faster; at 5 V about 3 ms; at 2 V 1-11 ms *shorter* (the bent leg gives way).
    :func:`stance_gain` is that effect, ``w(V) (a ρ + b ρ²)`` with ``w`` rising from 0 at
    :data:`STANCE_FROM_V` to 1 at the command limit: it is used only to plan steps up,
    which the law launches at high ``V_c``.

The period and speed models stay those of a home-depth flight: the law converts each
retracted hop back before it learns from it, and adds both effects when it plans.
"""

from __future__ import annotations

import math

#: The stance effect's coefficients at full weight: period (s per m, s per m²) and lift-off
#: speed (m/s per m, per m²), fitted to the 10 V hops above (residuals under 1 ms).
STANCE_PERIOD = (2.07, -26.7)
STANCE_SPEED = (7.98, -108.0)
#: Below this command the stance effect is taken as nil (at 5 V it was about 3 ms a cm).
STANCE_FROM_V = 5.0


def home_equivalent(speed_m_s: float, retract_m: float,
                    g_m_s2: float) -> tuple[float, float]:
    """``(s_h, delay_s)``: the downward speed a touchdown measured at ``speed_m_s`` after a
    flight retracted by ``retract_m`` would have had at the home depth, and how much later
    the retracted touchdown came, s."""
    if retract_m == 0.0:
        return speed_m_s, 0.0
    home = math.sqrt(max(speed_m_s * speed_m_s - 2.0 * g_m_s2 * retract_m, 0.0))
    return home, (speed_m_s - home) / g_m_s2


def retracted(home_speed_m_s: float, retract_m: float,
              g_m_s2: float) -> tuple[float, float]:
    """``(s, delay_s)``: the touchdown speed and delay of a flight that would have touched
    down at ``home_speed_m_s`` at the home depth, retracted by ``retract_m``."""
    if retract_m == 0.0:
        return home_speed_m_s, 0.0
    speed = math.sqrt(home_speed_m_s * home_speed_m_s + 2.0 * g_m_s2 * retract_m)
    return speed, (speed - home_speed_m_s) / g_m_s2


def stance_gain_line(retract_m: float, v_c_max_v: float) -> tuple[float, float]:
    """``(ΔT_max_s, V_from)``: the period gain at the command limit and the command it
    starts from; between them :func:`stance_gain`'s period gain is the straight line
    ``ΔT_max (V - V_from) / (V_max - V_from)`` (0 when the limit is not above
    ``V_from``)."""
    if v_c_max_v <= STANCE_FROM_V:
        return 0.0, STANCE_FROM_V
    return stance_gain(retract_m, v_c_max_v, v_c_max_v)[0], STANCE_FROM_V


def stance_gain(retract_m: float, v_c: float, v_c_max_v: float) -> tuple[float, float]:
    """``(ΔT_s, Δs_m_s)``: what a stance at ``v_c`` volts started with the leg
    ``retract_m`` short adds to its hop's period and to its lift-off (next touchdown)
    speed, beyond the faster touchdown (module docstring)."""
    if retract_m == 0.0 or v_c <= STANCE_FROM_V:
        return 0.0, 0.0
    w = min((v_c - STANCE_FROM_V) / (v_c_max_v - STANCE_FROM_V), 1.0)
    (pa, pb), (sa, sb) = STANCE_PERIOD, STANCE_SPEED
    return (w * retract_m * (pa + pb * retract_m), w * retract_m * (sa + sb * retract_m))
