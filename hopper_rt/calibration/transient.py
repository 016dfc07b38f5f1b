"""The calibration's transient stage: the model law's prior, fitted to dithered hops.

The steady-state lookup says which command holds a period once the leg has settled; the
model law (:mod:`hopper_rt.control.model_law`) needs more: the period of *one* hop from
its command and the speed it touched down at, and the touchdown speed that hop leads to.
So the leg hops ``hops`` times with each stance command drawn afresh,

.. math:: V_c = f_{ss}(T) + U(-A, A), \\qquad T \\sim U(T_{min}, T_{max}),

(``A = dither_v``, clamped to the ``V_c`` limits; seeded, so the sim repeats), which
spreads the hops over the command × touchdown-speed box; after ``skip`` hops that start
the leg hopping, each hop gives one sample ``(V_c, s, T, s_next)``. Both quadratics of the
model law are fitted to them by least squares (in the law's scaled coordinates,
:mod:`hopper_rt.control.quadratic`) and written in physical units.

What the fit says of itself: its RMS residual, and a held-out residual from a two-fold
split (fitted on the even samples, scored on the odd, and the other way round), which is
the figure to trust: a fit always looks better on the hops it was fitted to.
"""

from __future__ import annotations

import math
import random
import time
from collections.abc import Callable
from dataclasses import dataclass

from hopper_rt.config.schema import Config
from hopper_rt.control import quadratic as q
from hopper_rt.control.lookup import SteadyStateLookup
from hopper_rt.control.model_law import scaling
from hopper_rt.errors import HopperError
from hopper_rt.records import HopRecord


class TransientFitError(HopperError):
    """The transient hops do not determine the model."""


@dataclass(frozen=True)
class TransientSample:
    """One dithered hop: its command, touchdown speed, period and the next touchdown
    speed (V, m/s, s, m/s)."""

    v_c_v: float
    speed_m_s: float
    period_s: float
    next_speed_m_s: float


@dataclass(frozen=True)
class TransientFit:
    """The model law's prior fitted to the transient hops.

    Attributes
    ----------
    period_coefficients, speed_coefficients : tuple of float
        Physical units, terms ``1, V, s, V², V s, s²`` and ``max(0, -V)``
        (``[controller.model]``'s ``prior_period_coefficients`` and
        ``prior_speed_coefficients``).
    samples : int
        Hops fitted.
    rms_period_residual_s, holdout_period_residual_s : float
        RMS of measured minus fitted period on the fitted hops, and on held-out hops.
    rms_speed_residual_m_s, holdout_speed_residual_m_s : float
        The same for the next touchdown speed.
    rising : bool
        The fitted period rises with ``V_c`` and with touchdown speed over the working
        box (the model law refuses a prior that does not).
    """

    period_coefficients: tuple[float, ...]
    speed_coefficients: tuple[float, ...]
    samples: int
    rms_period_residual_s: float
    holdout_period_residual_s: float
    rms_speed_residual_m_s: float
    holdout_speed_residual_m_s: float
    rising: bool


class DitherLaw:
    """A hop law for the transient stage: ``V_c = f_ss(T) + U(-A, A)`` with ``T`` drawn
    from the period range each hop, clamped to the limits (the demand passed is
    ignored). Records the touchdown speeds like the real laws."""

    name = "dither"
    model_record = None
    events = ()

    def __init__(self, lookup: SteadyStateLookup, period_range_s: tuple[float, float],
                 dither_v: float, v_c_limits_v: tuple[float, float], seed: int) -> None:
        self.lookup, self._range, self._dither = lookup, period_range_s, dither_v
        self._limits, self._rng = v_c_limits_v, random.Random(seed)
        self.hops, self._t_prev, self._demand = 0, math.nan, math.nan

    def derived(self) -> dict[str, float]:
        """Its start-up constants (the log's ``derived`` record)."""
        return {"dither.amplitude_v": self._dither, "dither.period_min_s": self._range[0],
                "dither.period_max_s": self._range[1]}

    def on_touchdown(self, t_s: float, next_demand_s: float, belt_speed_m_s: float = 0.0,
                     touchdown_speed_m_s: float = math.nan,
                     following_demand_s: float = math.nan,
                     peak_accel_m_s2: float = math.nan) -> HopRecord:
        target = self._rng.uniform(*self._range)
        v = self.lookup(target) + self._rng.uniform(-self._dither, self._dither)
        v_c = min(max(v, self._limits[0]), self._limits[1])
        period = t_s - self._t_prev
        record = HopRecord(
            hop=self.hops, touchdown_s=t_s, period_s=period, demand_s=self._demand,
            error_s=self._demand - period, next_demand_s=target, v_c=v_c, ff_v=v_c,
            p_v=0.0, i_v=0.0, offset_v=0.0, kp_v_per_s=0.0, ki_v_per_s=0.0,
            saturated=v_c != v, demand_clipped=False,
            touchdown_speed_m_s=touchdown_speed_m_s, law=self.name)
        self.hops, self._t_prev, self._demand = self.hops + 1, t_s, target
        return record


def samples_of(records: list[HopRecord], skip: int) -> list[TransientSample]:
    """One sample per hop from ``skip`` on: record ``k`` launched hop ``k``, record
    ``k + 1`` closed it."""
    out = []
    for launch, close in zip(records[skip:], records[skip + 1:], strict=False):
        if math.isfinite(close.period_s) and math.isfinite(launch.touchdown_speed_m_s):
            out.append(TransientSample(launch.v_c, launch.touchdown_speed_m_s,
                                       close.period_s, close.touchdown_speed_m_s))
    return out


def fit_transient(samples: list[TransientSample], cfg: Config) -> TransientFit:
    """Fit both quadratics of the model law to ``samples`` (module docstring).

    Raises
    ------
    TransientFitError
        Too few samples, or samples that do not determine a quadratic.
    """
    if len(samples) < 12:
        raise TransientFitError(f"transient stage: {len(samples)} hops measured; the model "
                                "needs at least 12")
    h, m = cfg.controller.hop, cfg.controller.model
    scale = scaling(h.v_c_min_v, h.v_c_max_v, m)
    v0, vs, s0, ss = scale
    k = q.knot_of(v0, vs)
    points = [((p.v_c_v - v0) / vs, (p.speed_m_s - s0) / ss) for p in samples]
    periods = [p.period_s for p in samples]
    speeds = [p.next_speed_m_s for p in samples]
    try:
        tp, sp = q.fit(points, periods, k), q.fit(points, speeds, k)
        holdout_t, holdout_s = [], []
        for part in (0, 1):
            train = [i for i in range(len(samples)) if i % 2 == part]
            test = [i for i in range(len(samples)) if i % 2 != part]
            ft = q.fit([points[i] for i in train], [periods[i] for i in train], k)
            fs = q.fit([points[i] for i in train], [speeds[i] for i in train], k)
            holdout_t += [periods[i] - q.evaluate(ft, *points[i], k) for i in test]
            holdout_s += [speeds[i] - q.evaluate(fs, *points[i], k) for i in test]
    except ValueError as err:
        raise TransientFitError(f"transient stage: {err} (the hops did not spread over "
                                "commands and touchdown speeds)") from err

    def rms(values: list[float]) -> float:
        return math.sqrt(math.fsum(v * v for v in values) / len(values))

    return TransientFit(
        period_coefficients=q.to_physical(tp, *scale),
        speed_coefficients=q.to_physical(sp, *scale),
        samples=len(samples),
        rms_period_residual_s=rms([y - q.evaluate(tp, *x, k) for x, y in zip(points, periods,
                                                                           strict=True)]),
        holdout_period_residual_s=rms(holdout_t),
        rms_speed_residual_m_s=rms([y - q.evaluate(sp, *x, k) for x, y in zip(points, speeds,
                                                                           strict=True)]),
        holdout_speed_residual_m_s=rms(holdout_s),
        rising=q.rising_over_box(tp, knot=k))


@dataclass(frozen=True)
class TransientResult:
    """What the transient stage measured: its samples, the fit (None when it could not
    be made) and why not, a fault that cut the run short, and its wall time."""

    samples: tuple[TransientSample, ...]
    fit: TransientFit | None
    problem: str | None
    fault: str | None
    wall_s: float


def measure_transient(cfg: Config, settings, lookup: SteadyStateLookup,
                      warn: Callable[[str], None] | None = None) -> TransientResult:
    """Run the dithered hops (module docstring) and fit the model law's prior.

    ``settings`` is the :class:`~hopper_rt.calibration.settings.CalibrationSettings`
    (driver, clock, seed, ground, ``transient_hops``, ``transient_dither_v``,
    ``demanded_s``); ``lookup`` the feed-forward the dither centres on (the steady
    stage's fit, or the config's).
    """
    from hopper_rt.calibration.session import HopSession, PointFault, open_loop_config

    t0 = time.perf_counter()
    h = cfg.controller.hop
    seed = cfg.run.seed if settings.seed is None else settings.seed
    skip = settings.transient_skip
    law = DitherLaw(lookup, settings.demanded_s, settings.transient_dither_v,
                    (h.v_c_min_v, h.v_c_max_v), seed)
    session = HopSession(open_loop_config(cfg, 0.0), settings, settings.reference_period_s,
                         log_name="calibrate-transient.mcap", warn=warn, law=law)
    fault = None
    try:
        with session:
            session.hops(skip + settings.transient_hops + 1)
    except PointFault as err:
        fault = str(err)
    samples = samples_of(session.records, skip)
    fit, problem = None, None
    try:
        fit = fit_transient(samples, cfg)
    except TransientFitError as err:
        problem = str(err)
    return TransientResult(tuple(samples), fit, problem, fault, time.perf_counter() - t0)
