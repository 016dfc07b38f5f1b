"""The Section 3 height controller: Eq. 14 with the gain adaptation of Eqs. 16-18.

A plain deterministic object: each call to :meth:`HeightController.command` is one apex;
it is given the measured apex height and the demand for the next hop and returns the
actuator speed for the coming stance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from hopper_rt.section3.analytic import GainUpdate, control_law, identify_gains


@dataclass
class HeightController:
    """``q_n = K1 √h_n + K2 (√h_d(n+1) - √h_n)`` (Eq. 14), optionally self-tuning.

    Attributes
    ----------
    k1, k2 : float
        Current gains, m^0.5/s.
    adaptive : bool
        Re-identify the gains at every apex from the last two hops (Eqs. 16-18).
    rho_min : float
        The Eq. 18 guard: no update unless ``|ρ| > rho_min``.
    k2_min : float
        Hold K2 when the identified value would fall below this (m^0.5/s).
    """

    k1: float
    k2: float
    adaptive: bool = False
    rho_min: float = 0.01
    k2_min: float = 0.0
    last_update: GainUpdate | None = None
    _y: list[float] = field(default_factory=list, repr=False)
    _q: list[float] = field(default_factory=list, repr=False)

    def command(self, height_m: float, next_demand_m: float) -> float:
        """The stance actuator speed (m/s) after an apex ``height_m`` (above touchdown)."""
        y_now = math.sqrt(height_m)
        self.last_update = None
        if self.adaptive and len(self._q) >= 2:
            self.last_update = identify_gains(
                (self._y[-2], self._y[-1], y_now),
                (self._q[-2], self._q[-1]),
                (self.k1, self.k2),
                rho_min=self.rho_min,
                k2_min=self.k2_min,
            )
            self.k1, self.k2 = self.last_update.k1, self.last_update.k2
        q = control_law(y_now, math.sqrt(next_demand_m), self.k1, self.k2)
        self._y.append(y_now)
        self._q.append(q)
        return q
