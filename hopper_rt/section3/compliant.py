"""Model (b) of the paper: a foot mass on compliant ground (Eq. 19, Fig. 2b, Table 1).

A body ``m_b`` and a foot ``m_f`` are joined by a spring ``k`` and damper ``c`` in series
with a linear actuator of extension ``d`` (free length zero, as in model (a)). The ground
pushes on the foot only while it is below the surface ``h_f < 0``:

.. math:: F_{gr} = \\max\\left(0,\\; F_0 (-h_f/\\delta_0)^{3/2} - c_{gr} \\dot h_f\\right)

The force never pulls, so on unloading the damper term can drop it to zero before the
foot is back at the surface. Touchdown is ``h_f`` falling through zero, lift-off ``h_f``
rising through zero; both are found as integration events. The actuator extends at ``q``
from touchdown to lift-off and is then retracted to zero at ``retract_speed`` (the paper
says only "retracted during flight"; we state the speed we use).

Heights are the body's apex heights ``h_b`` above the ground surface. The foot keeps
ringing in flight after each stance, so the body's speed can cross zero more than once
near the top: the apex is the highest point of the flight.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from hopper_rt.errors import ModelError


@dataclass(frozen=True)
class Ground:
    """The non-linear ground of Eq. 19.

    Attributes
    ----------
    f0 : float
        Force at a penetration of ``delta0``, N.
    delta0 : float
        Reference penetration, m.
    c_gr : float
        Ground damping, N s/m.
    """

    f0: float
    delta0: float
    c_gr: float


@dataclass(frozen=True)
class CompliantParams:
    """Parameters of model (b) (Table 1), SI units."""

    g: float
    body_mass: float
    foot_mass: float
    k: float
    c: float
    retract_speed: float

    @property
    def zeta(self) -> float:
        """Damping ratio of the body on the foot spring, ``c / (2 √(k m_b))``."""
        return self.c / (2.0 * math.sqrt(self.k * self.body_mass))


@dataclass(frozen=True)
class Actuator:
    """Piecewise-linear actuator extension ``d(t) = d0 + rate (t - t0)``."""

    t0: float
    d0: float
    rate: float

    def at(self, t: float) -> tuple[float, float]:
        """Extension (m) and rate (m/s) at time ``t``."""
        return self.d0 + self.rate * (t - self.t0), self.rate


@dataclass(frozen=True)
class Tolerances:
    """Integrator tolerances (relative, absolute in m and m/s)."""

    rtol: float = 1e-10
    atol: float = 1e-12


# State vector: [h_b, v_b, h_f, v_f].


def ground_force(h_f: float, v_f: float, ground: Ground) -> float:
    """Eq. 19, clipped so the ground only pushes (N)."""
    if h_f >= 0.0:
        return 0.0
    f = ground.f0 * (-h_f / ground.delta0) ** 1.5 - ground.c_gr * v_f
    return f if f > 0.0 else 0.0


def _rhs(p: CompliantParams, ground: Ground, act: Actuator):
    m_b, m_f, k, c, g = p.body_mass, p.foot_mass, p.k, p.c, p.g

    def f(t, y):
        h_b, v_b, h_f, v_f = y
        d, d_dot = act.at(t)
        spring = -k * (h_b - h_f - d) - c * (v_b - v_f - d_dot)  # on the body, up
        f_gr = ground_force(h_f, v_f, ground)
        return (v_b, spring / m_b - g, v_f, (f_gr - spring) / m_f - g)

    return f


def _foot_crossing(direction: float):
    def ev(t, y):
        return y[2]

    ev.terminal = True
    ev.direction = direction
    return ev


def _body_top(t, y):
    return y[1]


_body_top.terminal = False
_body_top.direction = -1.0


@dataclass
class CompliantState:
    """Full state of model (b) at time ``t`` with the actuator's current plan."""

    t: float
    y: np.ndarray
    actuator: Actuator


@dataclass(frozen=True)
class CompliantHop:
    """One hop of model (b): touchdown, stance and flight to the next touchdown."""

    stance_time_s: float
    flight_time_s: float
    apex_height_m: float
    touchdown_speed_m_s: float


Plan = list[tuple[Actuator, float]]  # actuator pieces, each valid until its end time


def _retract_plan(act: Actuator, t: float, horizon: float) -> Plan:
    """Actuator pieces for a flight from ``t``: retract to zero, then hold.

    The retraction ends at a known time, so the flight is integrated in pieces and the
    step in the actuator rate falls exactly on a piece boundary.
    """
    if act.rate != 0.0:
        t_stop = act.t0 - act.d0 / act.rate
        if t_stop > t:
            return [(act, t_stop), (Actuator(t_stop, 0.0, 0.0), horizon)]
    d, _ = act.at(t)
    return [(Actuator(t, d, 0.0), horizon)]


def _next_crossing(y: np.ndarray) -> float:
    """Direction of the foot's next crossing of the ground surface (+1 up, -1 down)."""
    h_f, v_f = y[2], y[3]
    return 1.0 if h_f < 0.0 or (h_f == 0.0 and v_f < 0.0) else -1.0


def _advance(s, plan: Plan, accept, p, ground, tol):
    """Integrate from ``s`` under ``plan`` until the foot crosses the surface in a way
    ``accept(direction, y)`` takes as a phase change.

    Crossings it does not take (the light foot chattering on hard ground while the body
    still falls, or touching again just after lift-off) are stepped over: the search
    then looks for the crossing the other way. Each search starts at the root of the
    previous one, so an event is never found twice.

    Returns the state at the accepted crossing, the actuator piece then in force and the
    highest body height passed on the way.
    """
    t, y = s.t, s.y
    top = float(y[0])
    direction = _next_crossing(y)
    for act, t_end in plan:
        while t < t_end:
            events = [_foot_crossing(direction), _body_top]
            sol = solve_ivp(
                _rhs(p, ground, act), (t, t_end), y, method="DOP853", events=events,
                rtol=tol.rtol, atol=tol.atol,
            )
            if sol.y_events[1].size:
                top = max(top, float(np.max(sol.y_events[1][:, 0])))
            if not sol.t_events[0].size:
                t, y = float(sol.t[-1]), sol.y[:, -1]
                break
            t, y = float(sol.t_events[0][0]), sol.y_events[0][0].copy()
            y[2] = 0.0
            if accept(direction, y):
                return CompliantState(t, y, act), top
            direction = -direction
    raise ModelError(f"model (b): no phase change within {plan[-1][1] - s.t:.3g} s")


def _is_liftoff(direction: float, y: np.ndarray) -> bool:
    return direction > 0.0 and y[1] > 0.0


def _is_touchdown(direction: float, y: np.ndarray) -> bool:
    return direction < 0.0 and y[1] < 0.0


def initial_state(height_m: float) -> CompliantState:
    """Body and foot at rest at ``height_m`` (Table 1: both 0.15 m), actuator at zero."""
    return CompliantState(0.0, np.array([height_m, 0.0, height_m, 0.0]), Actuator(0.0, 0.0, 0.0))


def fall_to_touchdown(
    s: CompliantState, p: CompliantParams, ground: Ground, tol: Tolerances = Tolerances(),
    horizon_s: float = 5.0,
) -> tuple[CompliantState, float]:
    """Fly from ``s`` to the next touchdown: ``(touchdown state, apex height m)``."""
    plan = _retract_plan(s.actuator, s.t, s.t + horizon_s)
    return _advance(s, plan, _is_touchdown, p, ground, tol)


def hop_from_touchdown(
    s: CompliantState, q: float, p: CompliantParams, ground: Ground,
    tol: Tolerances = Tolerances(), horizon_s: float = 5.0,
) -> tuple[CompliantState, CompliantHop]:
    """Run the stance at actuator speed ``q`` on ``ground`` and the flight after it.

    Returns the next touchdown state and the hop (stance time, flight time, the apex
    height of that flight and the foot's speed at the next touchdown). The ground stays
    the same through the flight, so a change of ground takes effect at a touchdown.
    """
    d0, _ = s.actuator.at(s.t)
    extend = [(Actuator(s.t, d0, q), s.t + horizon_s)]
    lo, _ = _advance(s, extend, _is_liftoff, p, ground, tol)
    d_lo, _ = lo.actuator.at(lo.t)
    rate = -math.copysign(p.retract_speed, d_lo) if d_lo != 0.0 else 0.0
    lo = CompliantState(lo.t, lo.y, Actuator(lo.t, d_lo, rate))
    td, apex = fall_to_touchdown(lo, p, ground, tol, horizon_s)
    hop = CompliantHop(lo.t - s.t, td.t - lo.t, apex, -float(td.y[3]))
    return td, hop
