"""The model law's predictions and plans: a hop's predicted period and touchdown with a
retracted leg, the solve for ``V_c``, and the preview's two levers (how short a flight
ends, :meth:`~ModelLawPlanning._plan_retraction`; this hop's command chosen for the next,
:meth:`~ModelLawPlanning._prepare`).

:class:`ModelLawPlanning` is a mixin of :class:`~hopper_rt.control.model_law.ModelLaw`
only: its methods read the law's state (the attributes annotated below), which
:class:`~hopper_rt.control.model_law.ModelLaw` sets. The operations are those of the law,
in the same order, so decisions replay bit for bit.
"""

from __future__ import annotations

import math

from hopper_rt.control import quadratic as q
from hopper_rt.control import retraction as r
from hopper_rt.control.model_law_params import ModelLawParams

_PREVIEW_GRID = 40  #: coarse grid of this hop's command when preparing the next
_RETRACT_GRID = 8  #: steps of the retraction's grid, up to ``retract_max_m``


class ModelLawPlanning:
    """What :class:`~hopper_rt.control.model_law.ModelLaw` predicts and plans with (module
    docstring)."""

    # Set by ModelLaw (its __init__ and reset).
    params: ModelLawParams
    period_model: q.AnchoredEstimator
    speed_model: q.AnchoredEstimator
    stance_gain_scale: float
    speed_ceiling_m_s: float
    _scale: tuple[float, ...]
    _knot: float
    _v_max: float
    _g: float

    def _z(self, speed_m_s: float) -> float:
        """The scaled coordinate ``z`` of a downward touchdown speed."""
        return (speed_m_s - self._scale[2]) / self._scale[3]

    def _stance_gain(self, retract_m: float, u: float) -> tuple[float, float]:
        """:func:`~hopper_rt.control.retraction.stance_gain` at the scaled command ``u``,
        times :attr:`stance_gain_scale`."""
        if retract_m == 0.0:
            return 0.0, 0.0
        k = self.stance_gain_scale
        gain_s, gain_m_s = r.stance_gain(retract_m, self._scale[0] + self._scale[1] * u,
                                         self._v_max)
        return k * gain_s, k * gain_m_s

    def _predict(self, u: float, z: float, retract_m: float,
                 retract_next_m: float) -> tuple[float, float, float]:
        """``(period_s, z_next, speed_next_m_s)`` of a hop at ``u`` from ``z``, its stance
        starting ``retract_m`` short and its flight ending ``retract_next_m`` short."""
        gain_s, gain_m_s = self._stance_gain(retract_m, u)
        k = self._knot
        home = q.evaluate(self.speed_model.theta, u, z, k) + gain_m_s
        speed, delay = r.retracted(home, retract_next_m, self._g)
        period = q.evaluate(self.period_model.theta, u, z, k) + gain_s + delay
        return period, self._z(speed), speed

    def _solve(self, z: float, retract_m: float, target_s: float) -> tuple[float, bool]:
        """:func:`~hopper_rt.control.quadratic.solve_u` for a stance starting
        ``retract_m`` short. Its gain is nil up to ``V_from`` and linear in ``u`` above
        (:func:`~hopper_rt.control.retraction.stance_gain_line`), so the period is still
        a quadratic in ``u`` there: the plain solution stands if it is at or below
        ``V_from`` (the gain only adds), else the solution with the line added."""
        theta, k = self.period_model.theta, self._knot
        u, ok = q.solve_u(theta, z, target_s, k)
        if retract_m == 0.0:
            return u, ok
        v0, vs = self._scale[0], self._scale[1]
        at_max, v_from = r.stance_gain_line(retract_m, self._v_max)
        at_max *= self.stance_gain_scale
        if at_max == 0.0 or v0 + vs * u <= v_from:
            return u, ok
        per_volt = at_max / (self._v_max - v_from)
        shifted = list(theta)
        shifted[0] += per_volt * (v0 - v_from)
        shifted[1] += per_volt * vs
        return q.solve_u(shifted, z, target_s, k)

    def _plan_retraction(self, u: float, z: float, retract_m: float, demand: float,
                         following: float) -> float:
        """How short this hop's flight should end: 0 unless this hop or the next (its
        command solved from the touchdown this one leads to) is predicted too short;
        then the retraction on a grid up to ``retract_max_m`` that minimises the two
        hops' summed squared error, this hop missing by at most ``preview_max_miss_s``
        long and touching down no faster than the envelope's ceiling."""
        max_miss, ceiling = self.params.preview_max_miss_s, self.speed_ceiling_m_s

        def errors(retract_next: float) -> tuple[float, float]:
            period, z2, speed = self._predict(u, z, retract_m, retract_next)
            if speed > ceiling:
                return math.inf, math.inf
            u2 = self._solve(z2, retract_next, following)[0]
            return period - demand, self._predict(u2, z2, retract_next, 0.0)[0] - following

        e1, e2 = errors(0.0)
        floor = -self.params.period_noise_s
        if not (e1 < floor or e2 < floor):
            return 0.0
        best, best_cost = 0.0, e1 * e1 + e2 * e2
        for k in range(1, _RETRACT_GRID + 1):
            retract_next = self.params.retract_max_m * k / _RETRACT_GRID
            e1, e2 = errors(retract_next)
            cost = e1 * e1 + e2 * e2
            if e1 <= max_miss and cost < best_cost:
                best, best_cost = retract_next, cost
        return best

    def _prepare(self, u: float, z: float, retract_m: float, retract_next_m: float,
                 demand: float, following: float) -> tuple[float, bool]:
        """This hop's ``u`` and whether it was chosen for the next hop (the stance
        starting ``retract_m`` short, its flight ending ``retract_next_m`` short).

        The plain solve ``u`` stands when the model says the next demand can be met from
        the touchdown speed it leads to. Otherwise this hop's ``u₁`` is chosen, with the
        next hop's ``u₂`` solved from the speed ``u₁`` leads to, to minimise
        ``e₁² + e₂²`` (both hops' predicted errors) under the limits, among the ``u₁``
        whose own hop misses by at most ``preview_max_miss_s``: a coarse grid over
        ``[-1, 1]``, then a finer one around its best point.
        """
        if self._solve(self._predict(u, z, retract_m, retract_next_m)[1], retract_next_m,
                       following)[1]:
            return u, False
        max_miss = self.params.preview_max_miss_s

        def cost(u1: float) -> float:
            period, z2, _ = self._predict(u1, z, retract_m, retract_next_m)
            e1 = period - demand
            if abs(e1) > max_miss:
                return math.inf
            u2 = self._solve(z2, retract_next_m, following)[0]
            e2 = self._predict(u2, z2, retract_next_m, 0.0)[0] - following
            return e1 * e1 + e2 * e2

        best_u, best = u, cost(u)
        step = 2.0 / _PREVIEW_GRID
        grid = [-1.0 + step * k for k in range(_PREVIEW_GRID + 1)]
        costs = [cost(u1) for u1 in grid]  # once each: the touchdown tick has a deadline
        centre = grid[min(range(len(grid)), key=costs.__getitem__)]  # as min(grid, key=cost)
        fine = [min(max(centre + 0.05 * step * k, -1.0), 1.0) for k in range(-20, 21)]
        for u1, c in (*zip(grid, costs, strict=True), *((u1, cost(u1)) for u1 in fine)):
            if c < best:
                best_u, best = u1, c
        return best_u, best_u != u
