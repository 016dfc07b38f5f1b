"""The calibration procedure of ``hopper-rt calibrate``: the same on every driver.

Two measurements, each made of independent *points*; every point is one fresh session of
the ordinary run machinery: a backend from :func:`drivers.open_backend`, a
:class:`~hopper_rt.control.controller.HopperController` and a :class:`~hopper_rt.loop.ControlLoop`
(lockstep on the sim, real time on anything else), closed (valves nulled and disarmed)
when the point ends. No second control loop: the controller is the normal stack, only
configured differently per point (:func:`open_loop_config`, :func:`offset_search_config`).

1. **Steady-state lookup** (Sec. 4.3.1, Fig. 12). For each command ``V`` of
   ``points_v``, the controller is configured for an open-loop stance command: the
   lookup is the constant polynomial ``[0, V]``, ``K_P = K_I = 0``, no adaptation, no
   speed offset and ``V_c`` limits of the full DAC range, so ``V_c = V`` at every hop,
   whatever the demand. The leg hops until the hop periods settle
   (:mod:`hopper_rt.calibration.settle`: the last ``window`` periods agree within
   ``tolerance`` and do not drift) or ``max_hops`` have gone by (the point is then
   flagged unsettled and left out of the fit). Then ``measure_hops`` more hops are
   measured: the steady period is their mean, its spread their standard deviation. Then
   ``V_c = f_ss(T)`` is fitted (:func:`hopper_rt.calibration.fit.fit_lookup`) to the
   settled points inside the demanded range and the nearest one beyond each end (all of
   them with ``fit_all``): beyond those the map flattens where the valve saturates, and
   a cubic bent to follow the plateau misses the points that matter.
2. **Speed offset** (Sec. 5.3, Fig. 16). For each treadmill speed ``v`` (0 is always
   measured: it is the baseline), the command that holds the reference period is found
   by a closed loop of integral action only: a constant feed-forward ``V_0 = f_ss(T_ref)``
   from step 1, ``K_P = 0`` (by default), ``K_I = offset_ki_v_per_s``, the demand
   constant at ``T_ref``. The point ends when the launching commands of the last
   ``window`` hops agree and do not drift (``offset_settle``) and the same hops' mean
   period is within ``offset_period_tolerance_s`` of ``T_ref``; the command found is
   that window's mean ``V_c(v)``, and the offset is ``V_c(v) - V_c(0)``. A line is
   fitted through the offsets against ``|v|`` (the controller applies
   ``speed_offset_v + speed_offset_v_per_m_s |v|`` for ``v != 0``).

   The speed points run the controller as configured but for the hop controller, so the
   running controller's foot sweep (Sec. 5.2, ``controller.stance.sweep_s``) is used
   when the build has it. Without it (:func:`foot_sweep_s` is None or 0) the foot lands
   with no horizontal speed and is dragged by the belt through the stance, and the
   offsets are those of a dragged foot, not of running: the result then carries
   :data:`FOOT_SWEEP_CAVEAT` as a warning.

3. **Transient stage** (beyond the paper; :mod:`hopper_rt.calibration.transient`): about
   60 hops with the stance command dithered about the fitted lookup, each hop's period
   and next touchdown speed recorded against its command and touchdown speed, and the
   model law's two quadratics fitted to them: its prior (``[controller.model]``). One
   session, after the steady points; ``transient = False`` (``--no-transient``) skips it.

On the sim each point is an independent, seeded run, so points of one measurement may
run in parallel worker processes (``jobs``); on a rig there is one leg and ``jobs`` must
be 1 (the operator is asked, through ``prompt``, to set the treadmill before each speed).

Stopping a point on settling: :meth:`ControlLoop.run` stops on a tick or hop count only,
so a session runs the loop in short calls (``max_hops=0``: up to and including the next
touchdown), resuming the same backend and controller each time; the first call covers
the hops before a window can be full. In lockstep this costs nothing; in real time each
resumption costs the loop's start-up (``gc.collect``, signal handlers) once per hop,
right after a touchdown tick.
"""

from __future__ import annotations

import itertools
import math
import multiprocessing
import os
import signal
import time
from collections.abc import Callable, Sequence

import numpy as np

from drivers import is_simulated
from hopper_rt.calibration.errors import CalibrationError, CalibrationInterrupted
from hopper_rt.calibration.fit import (
    FitError,
    LookupFit,
    fit_line,
    fit_lookup,
    fit_selection,
    flat_segments,
    lookup_warnings,
)
from hopper_rt.calibration.results import CalibrationResult, SpeedPoint, SteadyPoint
from hopper_rt.calibration.session import (
    HopSession,
    PointFault,
    offset_search_config,
    open_loop_config,
)
from hopper_rt.calibration.settings import (
    FOOT_SWEEP_CAVEAT,
    PERIOD_RESIDUAL_LIMIT_S,
    CalibrationSettings,
    foot_sweep_s,
)
from hopper_rt.calibration.settle import SettleDetector, Settling, window_stats
from hopper_rt.calibration.transient import TransientResult, measure_transient
from hopper_rt.config.schema import Config
from hopper_rt.control.controller import make_lookup
from hopper_rt.control.lookup import SteadyStateLookup
from hopper_rt.executor import note_stopped, open_executor, worker_died
from hopper_rt.records import HopRecord

# --- the points ---------------------------------------------------------------------------


def _periods(records: Sequence[HopRecord]) -> list[float]:
    """Hop periods, hop 0 first (record ``k`` closes hop ``k - 1``)."""
    return [r.period_s for r in records[1:]]


def measure_steady_point(cfg: Config, settings: CalibrationSettings, v_c: float,
                         warn: Callable[[str], None] | None = None) -> SteadyPoint:
    """Hold ``V_c = v_c`` until the hop periods settle (or ``max_hops``), then measure."""
    t0 = time.perf_counter()
    p = settings.settle
    detector = SettleDetector(p)
    fault = None
    name = f"calibrate-steady-{v_c:+.2f}V.mcap"
    session = HopSession(open_loop_config(cfg, v_c), settings, settings.reference_period_s,
                         log_name=name, warn=warn)
    try:
        with session:
            # A window can first be full after skip + window periods, i.e. touchdowns.
            session.hops(p.skip + p.window + 1)
            detector.extend(_periods(session.records))
            while not detector.settled and len(detector.values) < settings.max_hops:
                session.hops(1)
                detector.push(session.records[-1].period_s)
            if detector.settled and settings.measure_hops > 1:
                session.hops(settings.measure_hops)
    except PointFault as err:
        fault = str(err)
    s: Settling = detector.result()
    periods = _periods(session.records)
    mean, std, rng, drift = s.mean, s.spread, s.range, s.drift
    measured_from = s.start
    after = periods[len(detector.values):]
    if s.settled and fault is None and len(after) == settings.measure_hops > 1:
        mean, std, rng, drift = window_stats(after)
        measured_from = len(detector.values)
    return SteadyPoint(
        v_c_v=float(v_c), period_s=mean, spread_s=std, range_s=rng, drift_s=drift,
        settled=s.settled and fault is None, settle_hop=s.index,
        measured_from=measured_from, hops=len(periods), periods_s=tuple(periods),
        fault=fault, wall_s=time.perf_counter() - t0)


def measure_speed_point(cfg: Config, settings: CalibrationSettings, speed_m_s: float,
                        feedforward_v: float,
                        warn: Callable[[str], None] | None = None) -> SpeedPoint:
    """Find the command that holds the reference period at one belt speed."""
    t0 = time.perf_counter()
    p, ref = settings.offset_settle, settings.reference_period_s
    tol = settings.offset_period_tolerance_s
    ccfg = offset_search_config(cfg, feedforward_v, settings.offset_ki_v_per_s,
                                settings.offset_kp_v_per_s)

    def pairs() -> tuple[list[float], list[float]]:
        """Per hop k: its period and the command that launched it (record k's v_c)."""
        recs = session.records
        return [r.period_s for r in recs[1:]], [r.v_c for r in recs[:-1]]

    def settled() -> bool:
        periods, commands = pairs()
        if len(periods) < p.skip + p.window:
            return False
        _, v_std, v_rng, v_drift = window_stats(commands[-p.window:])
        spread = v_rng if p.measure == "range" else v_std
        t_mean = math.fsum(periods[-p.window:]) / p.window
        return spread <= p.tolerance and abs(v_drift) <= p.trend and abs(t_mean - ref) <= tol

    fault, settled_at = None, None
    name = f"calibrate-speed-{speed_m_s:.2f}m_s.mcap"
    session = HopSession(ccfg, settings, ref, belt_speed_m_s=speed_m_s, log_name=name,
                         warn=warn)
    try:
        with session:
            session.hops(p.skip + p.window + 1)
            while not settled() and len(session.records) - 1 < settings.offset_max_hops:
                session.hops(1)
            if settled():
                settled_at = len(session.records) - 2
                if settings.measure_hops > 1:
                    session.hops(settings.measure_hops)
    except PointFault as err:
        fault = str(err)
    periods, commands = pairs()
    n = len(periods) - settled_at - 1 if settled_at is not None else 0
    if n < 2 or n != settings.measure_hops:
        n = min(p.window, len(periods))
    if n >= 2:
        v_mean, v_std, _, _ = window_stats(commands[-n:])
        t_mean, t_std, _, _ = window_stats(periods[-n:])
    else:
        v_mean = v_std = t_mean = t_std = math.nan
    return SpeedPoint(
        speed_m_s=float(speed_m_s), v_c_v=v_mean, v_c_spread_v=v_std, period_s=t_mean,
        spread_s=t_std, feedforward_v=float(feedforward_v),
        settled=settled_at is not None and fault is None, settle_hop=settled_at,
        hops=len(periods), periods_s=tuple(periods), v_c_history_v=tuple(commands),
        fault=fault, wall_s=time.perf_counter() - t0)


# --- running points, here or in workers -------------------------------------------------


def _task(job: tuple) -> SteadyPoint | SpeedPoint:
    """Worker entry point (module level, so it pickles). A stop signal outside the
    point's loop ends the task by the executor's rule (:class:`~hopper_rt.held_signals.Stopped`,
    its signal kept); one the loop caught ends the point, and the worker's later tasks."""
    kind, cfg, settings, args = job
    if settings.log_dir is not None and multiprocessing.current_process().daemon:
        raise CalibrationError("--log-dir on a cluster needs workers that may start the "
                               "log writer's process: start them with "
                               "DASK_DISTRIBUTED__WORKER__DAEMON=False")
    fn = measure_steady_point if kind == "steady" else measure_speed_point
    try:
        return fn(cfg, settings, *args)
    except CalibrationInterrupted as err:
        note_stopped(err.signal or signal.SIGINT)
        raise


Progress = Callable[[str, int, int, "SteadyPoint | SpeedPoint | TransientResult"], None]
"""``progress(kind, done, total, point)`` after each finished point (kind: steady, speed,
transient)."""


def _run_jobs(kind: str, jobs: list[tuple], settings: CalibrationSettings,
              progress: Progress | None, warn: Callable[[str], None] | None,
              prompt: Callable[[str], None] | None, prompts: list[str | None]) -> list:
    total = len(jobs)
    results: list = [None] * total
    workers = min(settings.jobs, total)
    if workers <= 1 and settings.scheduler is None:
        for i, job in enumerate(jobs):
            if prompt is not None and prompts[i] is not None:
                prompt(prompts[i])
            k, cfg, s, args = job
            fn = measure_steady_point if k == "steady" else measure_speed_point
            results[i] = fn(cfg, s, *args, warn=warn if i == 0 else None)
            if progress is not None:
                progress(kind, i + 1, total, results[i])
        return results
    # Spawned workers (or a cluster's): no inherited MuJoCo or writer state, nothing forked
    # mid-thread.
    with open_executor(None if settings.scheduler else workers, settings.scheduler) as pool:
        futures = {pool.submit(_task, job): i for i, job in enumerate(jobs)}
        try:
            for fut in pool.as_completed(futures):
                i = futures.pop(fut)
                try:
                    results[i] = fut.result()
                except Exception as err:
                    if not worker_died(err):
                        raise
                    raise CalibrationError(
                        f"a calibration worker process died ({err}); run again with "
                        "--jobs 1 to see why") from err
                if progress is not None:
                    progress(kind, sum(r is not None for r in results), total, results[i])
        except BaseException:
            for fut in futures:
                fut.cancel()
            raise
    return results


def default_jobs(driver: str, points: int) -> int:
    """Workers by default: the CPUs (at most one per point) on the sim, 1 elsewhere."""
    if not is_simulated(driver):
        return 1
    return max(1, min(os.cpu_count() or 1, points))


def _feedforward(fit: LookupFit | None, steady: list[SteadyPoint], ref: float) -> float:
    if fit is not None and fit.period_min_s <= ref <= fit.period_max_s:
        return fit(ref)
    pts = sorted((p.period_s, p.v_c_v) for p in steady if math.isfinite(p.period_s))
    if not pts:
        raise CalibrationError("no steady point measured a period: no feed-forward for the "
                               "speed offset")
    t, v = zip(*pts, strict=True)
    return float(np.interp(ref, t, v))


def _transient(cfg: Config, settings: CalibrationSettings, fit: LookupFit | None,
               warnings: list[str], progress: Progress | None) -> TransientResult:
    """The transient stage, centred on the fitted lookup (the config's without one)."""
    lookup = make_lookup(cfg)
    if fit is not None:
        lookup = SteadyStateLookup(fit.coefficients, fit.period_min_s, fit.period_max_s)
    out = measure_transient(cfg, settings, lookup)
    if out.fault is not None:
        warnings.append(f"transient stage: {out.fault} after {len(out.samples)} hops")
    if out.problem is not None:
        warnings.append(out.problem + "; the file keeps the model law's lookup prior")
    elif not out.fit.rising:
        warnings.append("transient stage: the fitted period does not rise with V_c and "
                        "touchdown speed over the working box; not written (the model law "
                        "keeps its lookup prior)")
    if progress is not None:
        progress("transient", 1, 1, out)
    return out


def run_calibration(cfg: Config, settings: CalibrationSettings,
                    progress: Progress | None = None,
                    warn: Callable[[str], None] | None = None,
                    prompt: Callable[[str], None] | None = None) -> CalibrationResult:
    """The whole procedure (module docstring); returns what it measured and fitted.

    Parameters
    ----------
    cfg : Config
        The resolved configuration (the rig's controller settings are kept but for the
        hop controller and lookup, which each point replaces).
    settings : CalibrationSettings
    progress : callable, optional
        ``progress(kind, done, total, point)`` after each point.
    warn : callable, optional
        Told each real-time privilege the loop did not get (once).
    prompt : callable, optional
        On drivers other than the sim, told what the operator must do before a point
        (set the treadmill speed) and expected to return when it is done.

    Raises
    ------
    CalibrationError
        Bad settings, or no steady point settled at all.
    CalibrationInterrupted
        A stop signal ended a point.
    """
    problems = settings.problems()
    if problems:
        raise CalibrationError("calibrate: " + "; ".join(problems))
    t0 = time.perf_counter()
    rig = not is_simulated(settings.driver)
    warnings: list[str] = []
    steady, good = _steady_stage(cfg, settings, progress, warn, prompt, rig, warnings)
    fit = _fit_stage(good, settings, warnings)
    result = CalibrationResult(settings, steady, fit, warnings=warnings)
    if settings.transient:
        result.transient = _transient(cfg, settings, fit, warnings, progress)
    if settings.speeds():
        _speed_stage(cfg, settings, result, good, progress, prompt, rig)
    result.wall_s = time.perf_counter() - t0
    return result


def _steady_stage(cfg: Config, settings: CalibrationSettings, progress: Progress | None,
                  warn: Callable[[str], None] | None, prompt: Callable[[str], None] | None,
                  rig: bool, warnings: list[str]) -> tuple[list[SteadyPoint], list[SteadyPoint]]:
    """The steady points, each open loop at its V_c; ``(all, the settled ones)``."""
    jobs = [("steady", cfg, settings, (float(v),)) for v in settings.points_v]
    prompts: list[str | None] = [None] * len(jobs)
    if rig and prompt is not None:
        prompts[0] = "stop the treadmill (0 m/s) for the steady-state points"
    steady = _run_jobs("steady", jobs, settings, progress, warn, prompt, prompts)
    for p in steady:
        if p.fault is not None:
            warnings.append(f"point {p.v_c_v:.2f} V: {p.fault}; left out of the fit")
        elif not p.settled:
            warnings.append(f"point {p.v_c_v:.2f} V did not settle within {p.hops} hops "
                            f"(last window {p.range_s * 1e3:.1f} ms wide, drift "
                            f"{p.drift_s * 1e3:+.1f} ms); left out of the fit")
    good = [p for p in steady if p.settled]
    if not good:
        raise CalibrationError("no steady-state point settled: nothing to fit (see the "
                               "points above; raise --max-hops or check the leg)")
    return steady, good


def _fit_stage(good: list[SteadyPoint], settings: CalibrationSettings,
               warnings: list[str]) -> LookupFit | None:
    """The lookup fitted to the settled points (those near the demanded range unless
    ``fit_all``), with what its fit says; None when it cannot be fitted."""
    order = np.argsort([p.v_c_v for p in good])
    periods = [good[i].period_s for i in order]
    if any(b <= a for a, b in itertools.pairwise(periods)):
        warnings.append("the steady periods do not rise with V_c at every point: the map "
                        "is not monotonic in the measured points")
    warnings.extend(flat_segments([p.v_c_v for p in good], [p.period_s for p in good]))
    fitted = good
    if not settings.fit_all:
        fitted = [good[i] for i in fit_selection([p.period_s for p in good],
                                                  settings.demanded_s)]
        left = sorted(p.v_c_v for p in good if p not in fitted)
        if left:
            warnings.append("not fitted, beyond the demanded range and its nearest points: "
                            + ", ".join(f"{v:.2f} V" for v in left) + " (--fit-all fits them)")
    fit = None
    try:
        fit = fit_lookup([p.period_s for p in fitted], [p.v_c_v for p in fitted])
    except FitError as err:
        warnings.append(str(err))
    if fit is not None:
        warnings.extend(lookup_warnings(fit, settings.demanded_s))
        worst = fit.max_abs_period_residual_s
        if worst > PERIOD_RESIDUAL_LIMIT_S:
            warnings.append(f"the fitted lookup misses a measured period by "
                            f"{worst * 1e3:.1f} ms (> {PERIOD_RESIDUAL_LIMIT_S * 1e3:.0f} ms)")
    return fit


def _speed_stage(cfg: Config, settings: CalibrationSettings, result: CalibrationResult,
                 good: list[SteadyPoint], progress: Progress | None,
                 prompt: Callable[[str], None] | None, rig: bool) -> None:
    """The speed points (the offset search at each belt speed) and the offset line, into
    ``result``."""
    warnings, speeds = result.warnings, settings.speeds()
    ff = _feedforward(result.fit, good, settings.reference_period_s)
    jobs = [("speed", cfg, settings, (v, ff)) for v in speeds]
    prompts = [f"set the treadmill to {v:.2f} m/s" if rig else None for v in speeds]
    result.speed = _run_jobs("speed", jobs, settings, progress, None, prompt, prompts)
    base = result.speed[0]
    for p in result.speed:
        if p.fault is not None:
            warnings.append(f"speed {p.speed_m_s:.2f} m/s: {p.fault}")
        elif not p.settled:
            warnings.append(
                f"speed {p.speed_m_s:.2f} m/s: the offset search did not settle within "
                f"{p.hops} hops (mean period {p.period_s:.4f} s); left out of the line")
    ok = base.settled
    result.offsets_v = [p.v_c_v - base.v_c_v if ok and p.settled else math.nan
                        for p in result.speed]
    xs = [p.speed_m_s for p, o in zip(result.speed, result.offsets_v, strict=True)
          if math.isfinite(o)]
    ys = [o for o in result.offsets_v if math.isfinite(o)]
    if len(xs) >= 2:
        result.offset_fit = fit_line(xs, ys)
    else:
        warnings.append("fewer than two settled speeds (0 included): no speed offset "
                        "line; the file keeps offset 0")
    result.foot_sweep_s = foot_sweep_s(cfg)
    if len(speeds) > 1 and not result.foot_sweep_s:
        warnings.append(FOOT_SWEEP_CAVEAT)
