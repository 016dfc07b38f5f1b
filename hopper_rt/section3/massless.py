"""Model (a) of the paper: a body on a massless spring-damper foot (Eq. 1, Fig. 2a).

Heights are measured from the touchdown position ``h = 0``. The spring's free length is
zero, so the foot point is at ``h - d`` with ``d`` the actuator extension. In stance
(``h - d < 0``)

.. math:: \\ddot h = -g - 2\\zeta\\omega_n(\\dot h - \\dot d) - \\omega_n^2 (h - d)

and in flight ``\\ddot h = -g``. The actuator extends at a constant speed ``q`` from
touchdown (``d = q t``) and is retracted during flight, so every touchdown is at ``h = 0``.

Stance ends exactly when ``h - d`` returns to zero, as Eq. 1 writes it. Near the end of
stance the damper term then pulls the body down briefly (the spring-damper force changes
sign before ``h - d`` reaches zero); a model with a unilateral contact would lift off
slightly earlier. We keep the paper's equation.

Both phases are solved in closed form: with ``e = h - q t`` the stance equation is the
linear oscillator ``ë + 2ζω_n ė + ω_n² e = -g`` with ``e(0) = 0``, ``ė(0) = -(v_1 + q)``,
and the lift-off time is its first return to ``e = 0``, found by bracketing and Brent's
method to machine precision. ``hopper_rt.section3.reference`` integrates Eq. 1
numerically for comparison.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from hopper_rt.errors import ModelError


@dataclass(frozen=True)
class MasslessParams:
    """Parameters of model (a).

    Attributes
    ----------
    g : float
        Gravity, m/s².
    zeta : float
        Damping ratio ``c / (2 √(k m))``, ``0 <= zeta < 1``.
    omega_n : float
        Natural frequency ``√(k/m)``, rad/s.
    """

    g: float
    zeta: float
    omega_n: float

    @property
    def omega_d(self) -> float:
        """Damped natural frequency ``ω_n √(1 - ζ²)``, rad/s."""
        return self.omega_n * math.sqrt(1.0 - self.zeta * self.zeta)


@dataclass(frozen=True)
class Stance:
    """One stance of model (a), from touchdown at ``t = 0``.

    Attributes
    ----------
    duration_s : float
        Time from touchdown to lift-off.
    liftoff_height_m : float
        Body height at lift-off, ``q * duration_s``.
    liftoff_speed_m_s : float
        Body speed at lift-off (positive up).
    """

    duration_s: float
    liftoff_height_m: float
    liftoff_speed_m_s: float


@dataclass(frozen=True)
class Hop:
    """One hop of model (a): from one apex, through stance, to the next apex."""

    touchdown_speed_m_s: float
    stance: Stance
    apex_height_m: float
    flight_time_s: float


class _StanceSolution:
    """Closed-form ``e(t) = h(t) - q t`` and its rate for one stance."""

    def __init__(self, v_touchdown: float, q: float, p: MasslessParams) -> None:
        self.sigma = p.zeta * p.omega_n
        self.omega_d = p.omega_d
        self.offset = -p.g / p.omega_n**2
        self.a = -self.offset
        self.b = (self.sigma * self.a - v_touchdown - q) / self.omega_d

    def e(self, t: float) -> float:
        wt = self.omega_d * t
        return self.offset + math.exp(-self.sigma * t) * (
            self.a * math.cos(wt) + self.b * math.sin(wt)
        )

    def e_dot(self, t: float) -> float:
        wt = self.omega_d * t
        c1 = self.omega_d * self.b - self.sigma * self.a
        c2 = -self.omega_d * self.a - self.sigma * self.b
        return math.exp(-self.sigma * t) * (c1 * math.cos(wt) + c2 * math.sin(wt))


def stance(v_touchdown: float, q: float, p: MasslessParams) -> Stance:
    """Solve one stance of Eq. 1 in closed form.

    Parameters
    ----------
    v_touchdown : float
        Touchdown speed ``v_1 > 0`` (m/s, downwards).
    q : float
        Actuator speed during stance (m/s, positive extends).
    p : MasslessParams
        Model parameters.

    Raises
    ------
    ModelError
        If ``v_1 + q <= 0`` (the actuator retracts faster than the body lands, so the
        spring never loads) or the leg does not leave the ground within one period.
    """
    if v_touchdown + q <= 0.0:
        raise ModelError(
            f"stance with touchdown speed {v_touchdown:.4g} m/s and actuator speed "
            f"{q:.4g} m/s: the foot never loads (need v + q > 0)"
        )
    sol = _StanceSolution(v_touchdown, q, p)
    period = 2.0 * math.pi / sol.omega_d
    # e(t) < 0 right after touchdown; bracket its first return to zero on a fine grid.
    grid = np.linspace(0.0, period, 257)[1:]
    values = np.array([sol.e(t) for t in grid])
    above = np.nonzero(values >= 0.0)[0]
    if above.size == 0:
        raise ModelError(
            f"stance with touchdown speed {v_touchdown:.4g} m/s and actuator speed "
            f"{q:.4g} m/s: the leg never leaves the ground"
        )
    i = above[0]
    lo = grid[i - 1] if i > 0 else grid[0] * 1e-6
    t_lo = brentq(sol.e, lo, grid[i], xtol=1e-15, rtol=4 * np.finfo(float).eps)
    return Stance(t_lo, q * t_lo, sol.e_dot(t_lo) + q)


def hop(apex_height_m: float, q: float, p: MasslessParams) -> Hop:
    """Run one hop from an apex ``apex_height_m`` above the touchdown point.

    The fall and the flight are ballistic. After lift-off at ``(h_lo, v_lo)`` the next
    apex is ``h_lo + v_lo² / (2g)`` (or ``h_lo`` if the body is already falling).

    Raises
    ------
    ModelError
        If the apex is not above the touchdown point, before or after the stance.
    """
    if not apex_height_m > 0.0:
        raise ModelError(f"apex height {apex_height_m!r} m: must be above the touchdown point")
    v_td = math.sqrt(2.0 * p.g * apex_height_m)
    st = stance(v_td, q, p)
    rise = max(st.liftoff_speed_m_s, 0.0)
    apex = st.liftoff_height_m + rise * rise / (2.0 * p.g)
    if not apex > 0.0:
        raise ModelError(
            f"actuator speed {q:.4g} m/s from apex {apex_height_m:.4g} m: the body does not "
            "rise above the touchdown point"
        )
    flight = rise / p.g + math.sqrt(2.0 * apex / p.g)
    return Hop(v_td, st, apex, flight)
