"""The fixed yardstick every hop law is judged by: could a demand step be met in one hop?

A law's own verdict on reachability (the model law's ``reachable``, the paper law's
saturation) cannot grade it: a law that calls its misses unreachable would score well.
:class:`Yardstick` answers the question the same way for every law and every run, from
the nominal rig's identified map: the period model that ``hopper-rt calibrate``'s
transient stage fitted on the nominal sim (the embedded default
``[controller.model] prior_period_coefficients``), ``T(V_c, s)`` with ``s`` the downward
touchdown speed the hop starts from, and the embedded default ``V_c`` limits. A step to a
demand ``T_d`` is reachable when some ``V_c`` within the limits gives ``T(V_c, s) = T_d``.
The run's own config does not move the yardstick (a user's prior or limits would).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

from hopper_rt.control import quadratic as q


@dataclass(frozen=True)
class Yardstick:
    """A period map ``T(V, s)`` in the model law's scaled coordinates, and its scaling.

    Attributes
    ----------
    theta : tuple of 7 float
        Scaled coefficients (:mod:`hopper_rt.control.quadratic`).
    s0_m_s, ss_m_s : float
        Middle and half-width of the touchdown speeds, m/s (``z = (s - s0) / ss``).
    knot : float
        The hinge's knot, scaled (``V_c = 0``).
    """

    theta: tuple[float, ...]
    s0_m_s: float
    ss_m_s: float
    knot: float = q.NO_HINGE

    @classmethod
    @functools.cache
    def nominal(cls) -> Yardstick:
        """The nominal rig's map, from the embedded default config (module docstring)."""
        from hopper_rt.config import load_config
        from hopper_rt.control.model_law import scaling

        cfg = load_config()
        m, h = cfg.controller.model, cfg.controller.hop
        v0, vs, s0, ss = scaling(h.v_c_min_v, h.v_c_max_v, m)
        return cls(q.to_scaled(m.prior_period_coefficients, v0, vs, s0, ss), s0, ss,
                   q.knot_of(v0, vs))

    def reachable(self, demand_s: float, touchdown_speed_m_s: float) -> bool:
        """Whether one hop from a touchdown at this downward speed (m/s) can last
        ``demand_s`` (s) within the command limits. Unknown speed: judged from the
        middle of the speed range."""
        s = touchdown_speed_m_s if math.isfinite(touchdown_speed_m_s) else self.s0_m_s
        z = min(max((s - self.s0_m_s) / self.ss_m_s, -1.0), 1.0)
        return q.solve_u(self.theta, z, demand_s, self.knot)[1]
