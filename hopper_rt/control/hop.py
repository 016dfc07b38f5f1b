"""The once-per-hop stance command of the rig: feed-forward + PI with adaptive ``K_P``.

This is the controller of Fig. 11 (Sec. 4.3). It runs once per touchdown and decides the
valve command ``V_c`` held through the stance that starts then. The paper gives the block
diagram, not its timing; what follows is the project's reading of it.

Hops and indices
    Hop ``n`` starts at touchdown ``n`` (counted from 0). At touchdown ``n`` the hop that
    just ended (touchdown ``n-1`` to ``n``) has a measured period ``T = t_n - t_{n-1}``
    (NaN at the first touchdown, which has no predecessor). Its demand ``demand_s`` is the
    ``next_demand_s`` passed at touchdown ``n-1`` (NaN at the first touchdown), and its
    tracking error is ``e = demand_s - T`` (positive: the hop was too short). The
    ``next_demand_s`` passed now, written ``T_d`` below, is the period that the stance
    starting now is meant to launch.

Command
    .. math::

        V_c = f_{ss}(T_d) + K_P (T_d - T) + K_I \\sum_k e_k + \\mathrm{offset}(v)

    The feed-forward is the steady-state lookup of Eq. 20 at the new demand. The P term
    acts on the change demanded from the period just achieved (term (ii) of Eq. 8; ``K_P``
    is ``K_β`` of Eq. 15 in volts), so demanding a longer period than the last raises
    ``V_c``. The integral sums the tracking errors of the completed hops (Sec. 4.3.3: it
    absorbs the lookup's bias on other ground). ``offset(v)`` is the optional treadmill
    correction of Fig. 16, a function of the belt speed ``v`` (m/s); zero without one. At
    the first touchdown ``T`` is unknown: there is no P term, no integration and no
    adaptation, only ``f_ss(T_d)`` and the offset.

Integral and anti-windup
    The integral is kept as its contribution in volts, ``i_v = K_I Σ e``, updated by
    ``K_I e`` each completed hop and held within ``±i_limit_v``. Conditional integration:
    if the update would move ``i_v`` in the direction in which ``V_c`` (computed with the
    updated ``i_v``) is beyond its limit, the update is dropped and ``i_v`` keeps its old
    value; updates that lead out of saturation are always taken. Unless
    ``integrate_on_steps``, a hop whose demand differed from the one before is not
    integrated either: its error is the P term's transient, not the lookup's bias that the
    integral is there for, and summing those transients winds the integral up.

Saturation
    ``V_c`` is clamped to ``[v_c_min_v, v_c_max_v]``; the decision's ``saturated`` says the
    sum ``ff_v + p_v + i_v + offset_v`` was beyond a limit (``v_c`` is the clamped value,
    the terms are the unclamped ones).

Adaptation of ``K_P`` (Eq. 21, sign corrected)
    Printed, Eq. 21 reads ``K_P += δ (T_d - T) sign(T_d - T)``: the error times its own
    sign is ``|e|``, so ``K_P`` could only grow. As ``NOTES.md`` explains, the evident
    intent is to raise ``K_P`` when the achieved change fell short of the demanded change
    and lower it when it went beyond. **This module departs from the printed equation**
    and uses the sign of the demanded change instead:

    .. math:: K_P \\leftarrow \\mathrm{clip}\\left(K_P + δ\\, e\\, \\mathrm{sign}(ΔT_d),
              K_{P,min}, K_{P,max}\\right)

    with ``e`` the error of the hop that just ended and ``ΔT_d`` the change of demand into
    that hop (its demand minus the demand of the hop before it). The update is made only
    on hops where the demand had changed (``ΔT_d != 0``, compared exactly), and it is used
    for the command decided at the same touchdown. Examples: a demanded increase that fell
    short (``ΔT_d > 0``, ``e > 0``) raises ``K_P``; one that overshot (``e < 0``) lowers
    it; a demanded decrease whose period stayed above the demand (``ΔT_d < 0``, ``e < 0``)
    raises it; one that went below the demand lowers it.

Everything is plain Python floats, in a fixed order of operations and with no randomness:
the same calls give bit-identical decisions.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from hopper_rt.control.lookup import SteadyStateLookup
from hopper_rt.errors import ModelError
from hopper_rt.records import HopRecord


@dataclass(frozen=True, slots=True)
class HopGains:
    """Gains and limits of :class:`HopController`.

    Attributes
    ----------
    kp_v_per_s : float
        Initial proportional gain ``K_P``, V/s (volts per second of demanded change).
    ki_v_per_s : float
        Integral gain ``K_I``, V/s (volts per second of summed error), ``>= 0``.
    i_limit_v : float
        Bound on the integral contribution ``|K_I Σ e|``, V, ``>= 0``.
    v_c_min_v, v_c_max_v : float
        Saturation limits of the valve command, V, ``min < max``.
    kp_step : float
        Adaptation step ``δ`` of Eq. 21, V/s per second of error, ``>= 0``.
    kp_min_v_per_s, kp_max_v_per_s : float
        Range ``K_P`` is clamped to when adapted, V/s; must contain ``kp_v_per_s``.
    adapt_kp : bool
        Whether to adapt ``K_P`` at all.
    integrate_on_steps : bool
        Also integrate hops whose demand changed (default: only steady hops).
    """

    kp_v_per_s: float
    ki_v_per_s: float
    i_limit_v: float
    v_c_min_v: float
    v_c_max_v: float
    kp_step: float
    kp_min_v_per_s: float
    kp_max_v_per_s: float
    adapt_kp: bool
    integrate_on_steps: bool = False

    def problems(self) -> list[str]:
        """What is wrong with these gains, one line each (empty when valid)."""
        out = []
        for name in (
            "kp_v_per_s",
            "ki_v_per_s",
            "i_limit_v",
            "v_c_min_v",
            "v_c_max_v",
            "kp_step",
            "kp_min_v_per_s",
            "kp_max_v_per_s",
        ):
            if not math.isfinite(getattr(self, name)):
                out.append(f"{name} = {getattr(self, name)!r}: must be finite")
        if out:
            return out
        if self.ki_v_per_s < 0.0:
            out.append(f"ki_v_per_s = {self.ki_v_per_s!r}: must be >= 0")
        if self.i_limit_v < 0.0:
            out.append(f"i_limit_v = {self.i_limit_v!r}: must be >= 0")
        if self.kp_step < 0.0:
            out.append(f"kp_step = {self.kp_step!r}: must be >= 0")
        if not self.v_c_min_v < self.v_c_max_v:
            out.append(
                f"v_c_min_v = {self.v_c_min_v!r}, v_c_max_v = {self.v_c_max_v!r}: "
                "need v_c_min_v < v_c_max_v"
            )
        if not self.kp_min_v_per_s <= self.kp_v_per_s <= self.kp_max_v_per_s:
            out.append(
                f"kp_v_per_s = {self.kp_v_per_s!r}: must be within [kp_min_v_per_s, "
                f"kp_max_v_per_s] = [{self.kp_min_v_per_s!r}, {self.kp_max_v_per_s!r}]"
            )
        return out


#: The decision of one touchdown is the ``/hop`` log record itself (``demand_clipped`` is
#: set by the caller, who clips demands to the envelope).
HopDecision = HopRecord


class HopController:
    """Feed-forward + PI stance command with adaptive ``K_P``, decided per touchdown.

    Parameters
    ----------
    lookup : SteadyStateLookup
        The steady-state feed-forward ``f_ss`` (Eq. 20). Demands are not clipped here:
        limit them to :meth:`SteadyStateLookup.envelope` before passing them in.
    gains : HopGains
        Gains and limits; validated here.
    speed_offset : callable, optional
        ``offset(belt_speed_m_s) -> volts`` added to ``V_c`` (Fig. 16); ``None`` means 0.

    Notes
    -----
    See the module docstring for the exact semantics of each term, the anti-windup rule
    and the sign-corrected Eq. 21.
    """

    name = "paper"
    #: The paper law has no model to log and no events of its own.
    model_record = None
    events = ()

    __slots__ = (
        "_demand",
        "_demand_before",
        "_gains",
        "_hop",
        "_i_v",
        "_kp",
        "_lookup",
        "_offset",
        "_t_prev",
    )

    def __init__(
        self,
        lookup: SteadyStateLookup,
        gains: HopGains,
        speed_offset: Callable[[float], float] | None = None,
    ) -> None:
        problems = gains.problems()
        if problems:
            raise ModelError("hop controller gains: " + "; ".join(problems))
        self._lookup = lookup
        self._gains = gains
        self._offset = speed_offset
        self.reset()

    def derived(self) -> dict[str, float]:
        """The constants derived at start-up: none (the gains and lookup are the
        config's own)."""
        return {}

    def reset(self) -> None:
        """Forget every hop: the next touchdown is hop 0, ``K_P`` and the integral restart."""
        self._hop = 0
        self._t_prev = math.nan
        self._demand = math.nan  # demand of the hop in progress (last next_demand_s)
        self._demand_before = math.nan  # demand of the hop before it
        self._i_v = 0.0
        self._kp = float(self._gains.kp_v_per_s)

    @property
    def lookup(self) -> SteadyStateLookup:
        """The steady-state feed-forward ``f_ss``."""
        return self._lookup

    @property
    def gains(self) -> HopGains:
        """The gains and limits (``kp_v_per_s`` is the initial ``K_P``)."""
        return self._gains

    @property
    def kp_v_per_s(self) -> float:
        """Current ``K_P``, V/s."""
        return self._kp

    @property
    def integral_v(self) -> float:
        """Current integral contribution ``K_I Σ e``, V."""
        return self._i_v

    @property
    def hops(self) -> int:
        """Touchdowns seen so far."""
        return self._hop

    def on_touchdown(
        self, t_s: float, next_demand_s: float, belt_speed_m_s: float = 0.0,
        touchdown_speed_m_s: float = math.nan, following_demand_s: float = math.nan,
        peak_accel_m_s2: float = math.nan,
    ) -> HopDecision:
        """Close the hop that just ended and decide the command for the coming stance.

        Parameters
        ----------
        t_s : float
            Touchdown time, s; later than the previous touchdown.
        next_demand_s : float
            Demanded period ``T_d`` of the hop this stance launches, s; finite, ``> 0``.
        belt_speed_m_s : float, optional
            Treadmill speed for the speed offset, m/s.
        touchdown_speed_m_s : float, optional
            Downward hip speed at this touchdown, m/s: recorded, not used.
        following_demand_s : float, optional
            The demand of the hop after this one: not used (the paper law has no preview).
        peak_accel_m_s2 : float, optional
            The hop's largest accelerometer reading, m/s²: not used.

        Returns
        -------
        HopDecision
        """
        if not (math.isfinite(next_demand_s) and next_demand_s > 0.0):
            raise ModelError(f"next_demand_s = {next_demand_s!r}: must be finite and > 0")
        if not math.isfinite(t_s) or t_s <= self._t_prev:
            raise ModelError(
                f"touchdown t_s = {t_s!r}: must be finite and after the previous "
                f"touchdown {self._t_prev!r}"
            )
        g = self._gains
        period = t_s - self._t_prev  # NaN at hop 0
        demand = self._demand
        error = demand - period
        measured = math.isfinite(error)

        change = demand - self._demand_before  # NaN when there was no hop before
        stepped = change > 0.0 or change < 0.0
        # Eq. 21, sign corrected: only on hops whose demand differed from the one before.
        if measured and g.adapt_kp and stepped:
            kp = self._kp + (g.kp_step * error if change > 0.0 else -g.kp_step * error)
            if kp < g.kp_min_v_per_s:
                kp = g.kp_min_v_per_s
            elif kp > g.kp_max_v_per_s:
                kp = g.kp_max_v_per_s
            self._kp = kp

        ff = self._lookup(next_demand_s)
        p = self._kp * (next_demand_s - period) if measured else 0.0
        offset = 0.0 if self._offset is None else float(self._offset(belt_speed_m_s))

        i_old = self._i_v
        i = i_old
        if measured and (g.integrate_on_steps or not stepped):
            i = i_old + g.ki_v_per_s * error
            if i > g.i_limit_v:
                i = g.i_limit_v
            elif i < -g.i_limit_v:
                i = -g.i_limit_v
            v_try = ff + p + i + offset
            if (i > i_old and v_try > g.v_c_max_v) or (i < i_old and v_try < g.v_c_min_v):
                i = i_old  # conditional integration: do not deepen the saturation
            self._i_v = i

        v = ff + p + i + offset
        saturated = True
        if v > g.v_c_max_v:
            v_c = g.v_c_max_v
        elif v < g.v_c_min_v:
            v_c = g.v_c_min_v
        else:
            v_c = v
            saturated = False

        decision = HopRecord(
            hop=self._hop,
            touchdown_s=t_s,
            period_s=period,
            demand_s=demand,
            error_s=error,
            next_demand_s=next_demand_s,
            v_c=v_c,
            ff_v=ff,
            p_v=p,
            i_v=i,
            offset_v=offset,
            kp_v_per_s=self._kp,
            ki_v_per_s=g.ki_v_per_s,
            saturated=saturated,
            demand_clipped=False,
            touchdown_speed_m_s=touchdown_speed_m_s,
            reachable=not saturated,
        )
        self._hop += 1
        self._t_prev = t_s
        self._demand_before = demand
        self._demand = next_demand_s
        return decision
