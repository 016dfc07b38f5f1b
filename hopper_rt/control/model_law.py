"""The ``model`` hop law: a per-hop model of the rig, identified online, solved for ``V_c``.

Beyond the paper. The paper's law (:mod:`hopper_rt.control.hop`) corrects the lookup by the
last period's error; but the state that decides the coming period is the speed at which
the hip touched down, not the last period (which the leg's extension at lift-off and the
touchdown detector's latency pollute). This law, once per touchdown ``n``:

1. closes hop ``n - 1``: its measured period ``T`` and the touchdown speed ``s_n`` it ended
   with update two models of the rig, quadratics with a hinge at ``V_c = 0``
   (:mod:`hopper_rt.control.quadratic`),

   .. math::

       T_{n-1} ≈ \\mathcal{T}(V_{n-1}, s_{n-1}), \\qquad s_n ≈ \\mathcal{S}(V_{n-1}, s_{n-1}),

   by recursive least squares whose forgetting is anchored to the prior, down-weighting
   wild hops (Huber); a period model that does not rise with ``V_c`` and with ``s`` where
   the rig has been (the remembered hops' box, :data:`REGION_MARGIN` wider) is refused:
   both models go back to the prior, with an event (with ``fallback_to_paper``, the paper
   law's PI decides until the model predicts again);
2. blends the touchdown speed with the speed model's prediction of it
   (``speed_smoothing``) unless they disagree, and solves ``\\mathcal{T}(V, s_n) = T_d``
   for ``V`` on the rising branch, within the ``V_c`` limits and the safety envelope (no
   command past where the speed model stops rising or predicts a touchdown faster than
   the ceiling, ``max_touchdown_speed_m_s`` until a hop reads more than
   ``envelope_peak_accel_m_s2`` on the accelerometer): a demand it cannot reach commands
   the limit and is flagged;
3. with ``preview = 1``, when the model says the *next* demand cannot be met from the
   touchdown speed this hop will end with (:math:`\\mathcal{S}`), chooses this hop's and
   the next hop's commands together to minimise the two hops' summed squared error under
   the limits, spending this hop on preparing the speed; with ``retract_max_m > 0`` it
   first chooses how much shorter than the home pose the leg ends this hop's flight, the
   stronger lever (:mod:`~hopper_rt.control.retraction`: a faster touchdown and a longer
   stance stroke for the next hop, a later touchdown for this one);
4. adds the treadmill offset ``offset(v)`` and clamps.

The models are those of flights that end at the home pose: a hop after a retracted
flight is converted back (ballistics) before they learn from it, and the retraction's
effects are added when the law plans.

``V`` in the models is the command without the treadmill offset. Speeds ``s`` are the
estimated *downward* hip speed at the touchdown tick, m/s (positive).

The prior
    Read from a calibration (``prior_period_coefficients``, ``prior_speed_coefficients``,
    fitted by ``hopper-rt calibrate``'s transient stage) or, without one, built from the
    steady-state lookup with two stated physical assumptions (:func:`prior_from_lookup`):
    the flight is ballistic and symmetric, so a hop of period ``T`` touches down and lifts
    off at ``g (T - t_c) / 2`` with ``t_c`` the ground contact time (``contact_time_s``);
    and of a touchdown speed above the steady one for a ``V_c``, the share
    ``speed_carryover`` comes back at lift-off.

Every operation is plain Python floats in a fixed order, so decisions replay bit for bit.

This module holds :class:`ModelLaw` and its constants; the knobs, the scaling and the
lookup prior are in :mod:`~hopper_rt.control.model_law_params`, the predictions and the
preview's plans (:class:`~hopper_rt.control.model_law_plan.ModelLawPlanning`, a mixin of
:class:`ModelLaw`) in :mod:`~hopper_rt.control.model_law_plan`; both are importable
from here.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable

from hopper_rt.control import quadratic as q
from hopper_rt.control import retraction as r
from hopper_rt.control.hop import HopController
from hopper_rt.control.lookup import SteadyStateLookup
from hopper_rt.control.model_law_params import ModelLawParams, prior_from_lookup, scaling
from hopper_rt.control.model_law_plan import _PREVIEW_GRID as _PREVIEW_GRID
from hopper_rt.control.model_law_plan import _RETRACT_GRID as _RETRACT_GRID
from hopper_rt.control.model_law_plan import ModelLawPlanning
from hopper_rt.errors import ModelError
from hopper_rt.records import EventRecord, HopRecord, ModelRecord

LAW = "model"
#: The consistency check's region: the (u, z) of the hops the models remember, widened by
#: this much (scaled units: a tenth of the half-range, 0.5 V and 0.12 m/s by default).
REGION_MARGIN = 0.1
#: Back from the paper law's PI after this many hops in a row whose period the model
#: predicted within this many period-noise standard deviations.
TRUST_HOPS, TRUST_SD = 3, 2.0
#: A touchdown speed this many speed-noise standard deviations from the speed model's
#: prediction is taken as measured, not smoothed (:meth:`ModelLaw._smoothed_z`).
SPEED_GATE_SD = 2.0
#: The learned envelope's ceiling sits this far below a touchdown speed that read too
#: much on the accelerometer, m/s (two standard deviations of the speed model's error).
ENVELOPE_BACKOFF_M_S = 0.05
#: ... and climbs back by this much a hop that reads within the envelope, m/s, to
#: ``max_touchdown_speed_m_s``: one spike (a stumble, a knock on the sensor) does not cap
#: the long hops for the rest of the run; a rig that does bottom out is probed again
#: about every 25 hops, at two thirds of the sensor's range (0.01 a hop probed every 5
#: and lost to the paper law on two more seeds of the -30 % foot).
ENVELOPE_RELAX_M_S = 0.002
#: The retraction's stance gain (fitted on the nominal sim) is scaled by what the hops that
#: started retracted showed: each moves the scale this share of the way to its own ratio
#: (its period less the model's prediction, over the fitted gain; clipped to [0,
#: STANCE_GAIN_SCALE_MAX]) if the fitted gain was over STANCE_GAIN_MIN_S (smaller ones
#: are lost in the model's 2-3 ms of error). The scale takes up the model's error there
#: too, which is what the plans need. On the -30 % foot the fitted gain was too large: 8.1
#: -> 7.6 ms RMS over non-saturated hops (seeds 1, 2, 3, 34; shares 0.15-0.5 with a 1 ms
#: floor: 7.4-7.8), nominal seeds 1-5 and 31-35 2.45 -> 2.38 ms.
STANCE_GAIN_RATE = 0.2
STANCE_GAIN_SCALE_MAX = 1.5
STANCE_GAIN_MIN_S = 0.005


class ModelLaw(ModelLawPlanning):
    """The ``model`` hop law (module docstring).

    Parameters
    ----------
    lookup : SteadyStateLookup
        The steady-state lookup (for the prior when none is calibrated, and the envelope).
    params : ModelLawParams
        The knobs.
    v_c_min_v, v_c_max_v : float
        Limits of the stance command, V.
    g_m_s2 : float
        Gravity, m/s² (the lookup prior's ballistic flight).
    speed_offset : callable, optional
        ``offset(belt_speed_m_s) -> volts`` added to ``V_c`` (Fig. 16); ``None`` means 0.
    """

    name = LAW

    def __init__(self, lookup: SteadyStateLookup, params: ModelLawParams, v_c_min_v: float,
                 v_c_max_v: float, g_m_s2: float,
                 speed_offset: Callable[[float], float] | None = None,
                 fallback: HopController | None = None) -> None:
        self.fallback = fallback
        if not v_c_min_v < v_c_max_v:
            raise ModelError(f"model law: v_c_min_v = {v_c_min_v!r} must be below "
                             f"v_c_max_v = {v_c_max_v!r}")
        self.lookup, self.params = lookup, params
        self._v_min, self._v_max, self._offset = v_c_min_v, v_c_max_v, speed_offset
        self._g = g_m_s2
        self._scale = scaling(v_c_min_v, v_c_max_v, params)
        self._knot = knot = q.knot_of(self._scale[0], self._scale[1])
        if params.prior_period_coefficients:
            phys = (params.prior_period_coefficients, params.prior_speed_coefficients)
            self.prior_source = "calibration"
        else:
            phys = prior_from_lookup(lookup, v_c_min_v, v_c_max_v, params, g_m_s2)
            self.prior_source = "lookup"
        period_prior, speed_prior = (q.to_scaled(c, *self._scale) for c in phys)
        if not q.rising_over_box(period_prior, knot=knot):
            what = ("controller.model.prior_period_coefficients" if params.prior_period_coefficients
                    else "the model law's prior, built from controller.lookup")
            raise ModelError(
                f"{what}: the period does not rise with V_c and touchdown speed over "
                f"V_c {v_c_min_v:g}..{v_c_max_v:g} V, speed {params.speed_min_m_s:g}.."
                f"{params.speed_max_m_s:g} m/s; the model law needs a prior that does")
        lam = 1.0 - 1.0 / params.memory_hops
        self.period_model = q.AnchoredEstimator(
            period_prior, params.prior_period_sd_s, params.period_noise_s, lam,
            params.huber_k, knot)
        self.speed_model = q.AnchoredEstimator(
            speed_prior, params.prior_speed_sd_m_s, params.speed_noise_m_s, lam,
            params.huber_k, knot)
        self.reset()

    def derived(self) -> dict[str, float]:
        """The constants derived at start-up: the scaling, the forgetting and both
        models' (scaled) priors and weights."""
        out = dict(zip(("model.v0_v", "model.vs_v", "model.s0_m_s", "model.ss_m_s"),
                       self._scale, strict=True))
        out["model.forgetting"] = 1.0 - 1.0 / self.params.memory_hops
        out["model.knot"] = self._knot
        for name, model in (("period", self.period_model), ("speed", self.speed_model)):
            out |= {f"model.{name}.{k}": v for k, v in model.derived().items()}
        return out

    def reset(self) -> None:
        """Forget every hop; the models go back to the prior."""
        self.hops = 0
        self._t_prev = math.nan
        self._demand = math.nan
        self._last = None  # (u, z) of the hop in progress
        self._retract_start_m = 0.0  # the leg's retraction at that touchdown
        self._retract_m = 0.0  # the retraction its flight ends with
        self.stance_gain_scale = 1.0  # the fitted stance gain, as this rig showed it
        self._visited: deque[tuple[float, float]] = deque(
            maxlen=max(2, math.ceil(2.0 * self.params.memory_hops)))
        self.period_model.reset()
        self.speed_model.reset()
        self.handed_over = False
        self._trusted_hops = 0
        self.speed_ceiling_m_s = self.params.max_touchdown_speed_m_s
        if self.fallback is not None:
            self.fallback.reset()
        self.model_record: ModelRecord | None = None
        self.events: tuple[EventRecord, ...] = ()

    def on_touchdown(self, t_s: float, next_demand_s: float, belt_speed_m_s: float = 0.0,
                     touchdown_speed_m_s: float = math.nan,
                     following_demand_s: float = math.nan,
                     peak_accel_m_s2: float = math.nan) -> HopRecord:
        """Close the hop that just ended, update the models, decide the coming stance.

        Parameters
        ----------
        t_s : float
            Touchdown time, s.
        next_demand_s : float
            Demanded period of the hop starting now, s.
        belt_speed_m_s : float
            Treadmill speed, m/s.
        touchdown_speed_m_s : float
            Estimated downward hip speed at this touchdown, m/s; finite.
        following_demand_s : float
            Demand of the hop after this one (NaN: unknown; no preview).
        peak_accel_m_s2 : float
            Largest accelerometer reading (absolute) over the hop that just ended, m/s²
            (NaN: unknown; the envelope does not learn).
        """
        if not (math.isfinite(next_demand_s) and next_demand_s > 0.0):
            raise ModelError(f"next_demand_s = {next_demand_s!r}: must be finite and > 0")
        if not math.isfinite(t_s) or t_s <= self._t_prev:
            raise ModelError(f"touchdown t_s = {t_s!r}: must be finite and after the "
                             f"previous touchdown {self._t_prev!r}")
        if not math.isfinite(touchdown_speed_m_s):
            raise ModelError(f"touchdown_speed_m_s = {touchdown_speed_m_s!r}: must be finite")
        period = t_s - self._t_prev
        retract = self._retract_m  # the flight that just ended: it starts this stance
        home_speed, delay = r.home_equivalent(touchdown_speed_m_s, retract, self._g)
        z = self._z(home_speed)
        self.events, self.model_record = (), None
        if self._last is not None:
            self._learn(t_s, period - delay, home_speed)
            self._learn_envelope(t_s, peak_accel_m_s2)
            z = self._smoothed_z(z)
        if retract != 0.0:  # the models' state: the touchdown as it came
            z = self._z(r.retracted(self._scale[2] + self._scale[3] * z, retract, self._g)[0])
        u, reachable = self._solve(z, retract, next_demand_s)
        u_plain, prepared, retract_next = u, False, 0.0
        if self.params.preview and math.isfinite(following_demand_s):
            if self.params.retract_max_m > 0.0:
                retract_next = self._plan_retraction(u, z, retract, next_demand_s,
                                                     following_demand_s)
            u, prepared = self._prepare(u, z, retract, retract_next, next_demand_s,
                                        following_demand_s)
        u_safe = self._safe_u(z, retract, retract_next)
        if u > u_safe:
            u, prepared, reachable, retract_next = u_safe, False, False, 0.0
            u_plain = min(u_plain, u_safe)
        prepared = prepared or retract_next > 0.0
        v0, vs = self._scale[0], self._scale[1]
        offset = 0.0 if self._offset is None else float(self._offset(belt_speed_m_s))
        ff, p = v0 + vs * u_plain, vs * (u - u_plain)
        v = ff + p + offset
        v_c = min(max(v, self._v_min), self._v_max)
        saturated = (not reachable and not prepared) or v_c != v
        demand = self._demand
        u_final = (v_c - offset - v0) / vs
        record = HopRecord(
            hop=self.hops, touchdown_s=t_s, period_s=period, demand_s=demand,
            error_s=demand - period, next_demand_s=next_demand_s, v_c=v_c, ff_v=ff, p_v=p,
            i_v=0.0, offset_v=offset, kp_v_per_s=0.0, ki_v_per_s=0.0, saturated=saturated,
            demand_clipped=False, touchdown_speed_m_s=touchdown_speed_m_s,
            predicted_period_s=self._predict(u_final, z, retract, retract_next)[0], law=LAW,
            reachable=reachable, prepared=prepared, retract_m=retract_next)
        if self.fallback is not None:
            shadow = self.fallback.on_touchdown(t_s, next_demand_s, belt_speed_m_s,
                                                touchdown_speed_m_s, following_demand_s)
            if self._supervise(t_s):
                record = shadow
        self._last = ((record.v_c - offset - v0) / vs, z)
        self._retract_start_m, self._retract_m = retract, record.retract_m
        self._visited.append(self._last)
        self.hops += 1
        self._t_prev = t_s
        self._demand = next_demand_s
        return record

    def _supervise(self, t_s: float) -> bool:
        """Whether the paper law's PI (:attr:`fallback`) decides this hop: handed over
        when the model was refused, back once its one-hop predictions held
        (:data:`TRUST_HOPS` hops within :data:`TRUST_SD` period noise in a row)."""
        rec = self.model_record
        if rec is not None and rec.refused:
            self._trusted_hops = 0
            if not self.handed_over:
                self.handed_over = True
                self.events += (EventRecord(t_s, "warning", (
                    f"hop {self.hops}: model law: handing over to the paper law's PI until "
                    "the model predicts again")),)
        elif self.handed_over and rec is not None:
            ok = abs(rec.residual_s) <= TRUST_SD * self.params.period_noise_s
            self._trusted_hops = self._trusted_hops + 1 if ok else 0
            if self._trusted_hops >= TRUST_HOPS:
                self.handed_over = False
                self.events += (EventRecord(t_s, "info", (
                    f"hop {self.hops}: model law: the model predicted {TRUST_HOPS} hops in "
                    "a row; deciding again")),)
        return self.handed_over

    def _learn(self, t_s: float, period: float, speed_m_s: float) -> None:
        """Update both models with the hop that just ended; refuse a model that no longer
        rises with ``V_c`` and speed."""
        u_prev, z_prev = self._last
        region = self._region(self._z(speed_m_s))
        self._learn_stance_gain(period, u_prev, z_prev)
        gain_s, gain_m_s = self._stance_gain(self._retract_start_m, u_prev)
        period, speed_m_s = period - gain_s, speed_m_s - gain_m_s
        residual = period - self.period_model.predict(u_prev, z_prev)
        try:
            weight = self.period_model.update(u_prev, z_prev, period)
            self.speed_model.update(u_prev, z_prev, speed_m_s)
            why = None if q.rising_over_box(self.period_model.theta, *region,
                                                   knot=self._knot) else (
                "the identified period model no longer rises with V_c and touchdown speed "
                "where the rig has been")
        except ValueError:  # a hop so far off the box that the information is singular
            weight, why = 0.0, "the hop left the models' information singular"
        refused = why is not None
        if refused:
            self.period_model.reset()
            self.speed_model.reset()
            self.events = (EventRecord(t_s, "warning", (
                f"hop {self.hops}: model law: {why}; back to the prior")),)
        self.model_record = ModelRecord(
            self.hops, t_s, residual, weight, refused,
            *q.to_physical(self.period_model.theta, *self._scale),
            *q.to_physical(self.speed_model.theta, *self._scale))

    def _safe_u(self, z: float, retract_m: float = 0.0, retract_next_m: float = 0.0) -> float:
        """The safety envelope: the largest ``u`` on the speed model's rising branch
        whose predicted next touchdown is no faster than ``max_touchdown_speed_m_s``
        (the stance starting ``retract_m`` short, its flight ending ``retract_next_m``
        short: the stance's gain taken at the command limit).

        Past the speed model's peak a harder push buys no faster hop, only a harder
        stance (and the quadratic is extrapolating there); on a softer foot than the
        prior's, 10 V hops in a row drove the accelerometer out of its range."""
        ceiling = self.speed_ceiling_m_s
        if retract_m != 0.0 or retract_next_m != 0.0:
            ceiling = math.sqrt(max(ceiling * ceiling - 2.0 * self._g * retract_next_m, 0.0))
            ceiling -= self._stance_gain(retract_m, 1.0)[1]
        return q.solve_u(self.speed_model.theta, z, ceiling, self._knot)[0]

    def _learn_stance_gain(self, period_s: float, u_prev: float, z_prev: float) -> None:
        """Move :attr:`stance_gain_scale` towards what the hop that just ended showed, if
        it started retracted (:data:`STANCE_GAIN_RATE`): its period less the period
        model's prediction, over the fitted gain."""
        if self._retract_start_m == 0.0:
            return
        fitted = r.stance_gain(self._retract_start_m, self._scale[0] + self._scale[1] * u_prev,
                               self._v_max)[0]
        if fitted <= STANCE_GAIN_MIN_S:
            return
        ratio = (period_s - self.period_model.predict(u_prev, z_prev)) / fitted
        ratio = min(max(ratio, 0.0), STANCE_GAIN_SCALE_MAX)
        self.stance_gain_scale += STANCE_GAIN_RATE * (ratio - self.stance_gain_scale)

    def _learn_envelope(self, t_s: float, peak_accel_m_s2: float) -> None:
        """Lower the touchdown-speed ceiling when the hop that just ended read more than
        ``envelope_peak_accel_m_s2`` on the accelerometer: to its touchdown speed less
        :data:`ENVELOPE_BACKOFF_M_S` (never below ``speed_min_m_s``), with an event; a
        hop within the envelope raises it by :data:`ENVELOPE_RELAX_M_S`.

        The ceiling the config gives holds for the rig the prior was fitted on; on a
        softer foot the pad bottoms out at a lower speed (the -30 % foot: peaks of about
        50 m/s² up to 1.85 m/s, then 95 at 1.92 and 145 at 2.14 m/s, against 150 allowed),
        which only the accelerometer says."""
        if not peak_accel_m_s2 > self.params.envelope_peak_accel_m_s2:
            if math.isfinite(peak_accel_m_s2):
                self.speed_ceiling_m_s = min(self.speed_ceiling_m_s + ENVELOPE_RELAX_M_S,
                                             self.params.max_touchdown_speed_m_s)
            return
        speed = self._scale[2] + self._scale[3] * self._last[1]
        ceiling = max(speed - ENVELOPE_BACKOFF_M_S, self.params.speed_min_m_s)
        if ceiling < self.speed_ceiling_m_s:
            self.speed_ceiling_m_s = ceiling
            self.events += (EventRecord(t_s, "warning", (
                f"hop {self.hops}: model law: hop {self.hops - 1} read {peak_accel_m_s2:.0f} "
                f"m/s^2 on the accelerometer (envelope {self.params.envelope_peak_accel_m_s2:g})"
                f" after touching down at {speed:.2f} m/s: no touchdown faster than "
                f"{ceiling:.2f} m/s from now")),)

    def _smoothed_z(self, z: float) -> float:
        """This touchdown's scaled speed, the measurement blended with the speed model's
        value for the hop that ended here (the model as just updated with it;
        ``speed_smoothing``: the measurement's share) when the two agree within
        :data:`SPEED_GATE_SD` standard deviations of the speed noise; a measurement that
        far off (a changed ground, a stumble) is taken as it is.

        Each hop's command follows its touchdown speed, so the estimate's noise would
        otherwise make a constant demand dither by a tick or two."""
        gain = self._stance_gain(self._retract_start_m, self._last[0])[1]
        predicted = self._z(self.speed_model.predict(*self._last) + gain)
        if abs(z - predicted) * self._scale[3] >= SPEED_GATE_SD * self.params.speed_noise_m_s:
            return z
        return predicted + self.params.speed_smoothing * (z - predicted)

    def _region(self, z_now: float) -> tuple[float, float, float, float]:
        """``(z_lo, z_hi, u_lo, u_hi)``: the box of the remembered hops' ``(u, z)`` and
        this touchdown's ``z``, widened by :data:`REGION_MARGIN`, within ``[-1, 1]²``.
        The models must rise there; outside it, at corners the rig never visits, only
        the prior speaks and a small tilt of the data would otherwise refuse them."""
        us = [u for u, _ in self._visited]
        zs = [z for _, z in self._visited] + [z_now]
        m = REGION_MARGIN
        return (max(min(zs) - m, -1.0), min(max(zs) + m, 1.0),
                max(min(us) - m, -1.0), min(max(us) + m, 1.0))
