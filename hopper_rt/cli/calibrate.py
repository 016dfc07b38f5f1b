"""``hopper-rt calibrate``: measure and fit the steady-state lookup, the speed offset and
the model law's prior."""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import click

from drivers import RIG_BACKENDS
from hopper_rt.cli.config_cmd import config_option
from hopper_rt.cli.driver_options import driver_option
from hopper_rt.cli.executor_options import scheduler_option
from hopper_rt.cli.paths import check_writable, png_path
from hopper_rt.errors import HopperError


class _Error(click.ClickException):
    """A :class:`HopperError` as one line, exit status 2 (as the group does)."""

    exit_code = 2


def _floats(text: str, what: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise click.BadParameter(f"{text!r}: {what} must be numbers separated by commas") \
            from None


def _points(ctx, param, value):
    if value is None:
        return None
    if value.count(":") == 2:  # LO:HI:STEP
        lo, hi, step = _floats(value.replace(":", ","), "LO:HI:STEP")
        if not (step > 0 and hi >= lo):
            raise click.BadParameter(f"{value!r}: need LO <= HI and STEP > 0")
        n = math.floor((hi - lo) / step + 1e-9) + 1
        return tuple(round(lo + i * step, 9) for i in range(n))
    points = _floats(value, "the V_c points")
    if not points:
        raise click.BadParameter("give at least one V_c")
    return points


def _speeds(ctx, param, value):
    if value is None:
        return None
    if value.strip().lower() in ("", "none"):
        return ()
    return _floats(value, "the speeds")


def _range(ctx, param, value):
    if value is None:
        return None
    parts = value.split(":")
    try:
        lo, hi = (float(p) for p in parts)
    except ValueError:
        raise click.BadParameter(f"{value!r}: give MIN:MAX in seconds, e.g. 0.38:0.57") \
            from None
    if not 0 < lo < hi:
        raise click.BadParameter(f"{value!r}: need 0 < MIN < MAX")
    return (lo, hi)


def _fmt(x: float, scale: float = 1.0, digits: int = 4) -> str:
    return f"{x * scale:.{digits}f}" if math.isfinite(x) else "n/a"


def _state(p) -> str:
    if p.settled:
        return f"settled at hop {p.settle_hop}"
    return f"FAULT: {p.fault}" if p.fault else "NOT settled"


def _transient_line(t) -> str:
    fit = t.fit
    if fit is None:
        return f"{len(t.samples)} hops, no fit: {t.problem}"
    return (f"{fit.samples} hops, period residual {fit.rms_period_residual_s * 1e3:.2f} ms "
            f"rms (held out: {fit.holdout_period_residual_s * 1e3:.2f} ms), next touchdown "
            f"speed {fit.rms_speed_residual_m_s:.3f} m/s (held out: "
            f"{fit.holdout_speed_residual_m_s:.3f} m/s), rising: "
            f"{'yes' if fit.rising else 'NO'}")


def _progress(kind: str, done: int, total: int, p) -> None:
    if kind == "transient":
        line = f"transient: {_transient_line(p)} ({p.wall_s:.1f} s)"
    elif kind == "steady":
        line = (f"steady {done}/{total}: V_c {p.v_c_v:5.2f} V -> T {_fmt(p.period_s)} s "
                f"± {_fmt(p.spread_s, 1e3, 1)} ms, {_state(p)} ({p.hops} hops, "
                f"{p.wall_s:.1f} s)")
    else:
        line = (f"speed {done}/{total}: belt {p.speed_m_s:.2f} m/s -> V_c "
                f"{_fmt(p.v_c_v, 1, 3)} V ± {_fmt(p.v_c_spread_v, 1, 3)} V holds T "
                f"{_fmt(p.period_s)} s, {_state(p)} ({p.hops} hops, {p.wall_s:.1f} s)")
    click.echo(f"calibrate: {line}", err=True)


def _summary(result, out: Path, plot: Path | None) -> str:
    lines = []
    fit = result.fit
    residual = {}
    if fit is not None:
        residual = {v: r for v, r in zip(fit.v_c_v, fit.period_residuals_s, strict=True)}
    lines.append("steady-state points:")
    lines.append("    V_c (V)  period (s)  spread (ms)  hops  settled  fitted  residual (ms)")
    for p in result.steady:
        fitted = p.settled and p.v_c_v in residual
        r = residual[p.v_c_v] if fitted else math.nan
        lines.append(f"    {p.v_c_v:7.2f}  {_fmt(p.period_s):>10}  {_fmt(p.spread_s, 1e3, 2):>11}"
                     f"  {p.hops:4d}  {'yes' if p.settled else 'NO':>7}  "
                     f"{'yes' if fitted else 'no':>6}  {_fmt(r, 1e3, 2):>13}")
    if fit is not None:
        c = ", ".join(f"{x:.6g}" for x in fit.coefficients)
        lines.append(f"fit: V_c = f_ss(T), coefficients (highest power first) [{c}]")
        lines.append(f"     valid range {fit.period_min_s:.4f}-{fit.period_max_s:.4f} s; "
                     f"max |period residual| {fit.max_abs_period_residual_s * 1e3:.2f} ms "
                     f"(rms {fit.rms_period_residual_s * 1e3:.2f} ms); max |V_c residual| "
                     f"{fit.max_abs_residual_v:.3f} V; monotonic: "
                     f"{'yes' if fit.monotonic else 'NO'}")
    if result.speed:
        lines.append(f"speed offset (holding {result.settings.reference_period_s:.3f} s):")
        lines.append("    speed (m/s)  V_c (V)  offset (V)  period (s)  hops  settled  "
                     "residual (V)")
        line = result.offset_fit
        for p, off in zip(result.speed, result.offsets_v, strict=True):
            r = off - line(p.speed_m_s) if line is not None and math.isfinite(off) else math.nan
            lines.append(f"    {p.speed_m_s:11.2f}  {_fmt(p.v_c_v, 1, 3):>7}  "
                         f"{_fmt(off, 1, 3):>10}  {_fmt(p.period_s):>10}  {p.hops:4d}  "
                         f"{'yes' if p.settled else 'NO':>7}  {_fmt(r, 1, 3):>12}")
        if line is not None:
            lines.append(f"line: offset(v) = {line.intercept:+.3f} V {line.slope:+.3f} V s/m "
                         f"x |v| (max residual {line.max_abs_residual:.3f} V, rms "
                         f"{line.rms_residual:.3f} V)")
    if result.transient is not None:
        lines.append(f"transient stage (the model law's prior): "
                     f"{_transient_line(result.transient)}")
        if result.transient.fit is not None:
            f = result.transient.fit
            for name, c in (("period (s)", f.period_coefficients),
                            ("next touchdown speed (m/s)", f.speed_coefficients)):
                lines.append(f"    {name}, terms 1, V, s, V², V s, s², max(0, -V): ["
                             + ", ".join(f"{x:.6g}" for x in c) + "]")
    if result.warnings:
        lines.append("warnings:")
        lines.extend(f"  - {w}" for w in result.warnings)
    tail = f"wrote {out}"
    if plot is not None:
        tail += f" and {plot}"
    lines.append(f"{tail} in {result.wall_s:.1f} s")
    return "\n".join(lines)


@click.command(short_help="Measure and fit the steady-state lookup and the speed offset.")
@click.option("--driver", type=click.Choice(RIG_BACKENDS), default="sim", show_default=True,
              help="Backend: the simulated rig (lockstep, parallel points) or a rig (real "
                   "time, one point at a time).")
@click.option("--points", callback=_points, default=None, metavar="V1,V2,...|LO:HI:STEP",
              help="Stance commands V_c (V) of the steady-state map. Default: 2.0:7:0.5.")
@click.option("--periods", "demanded", callback=_range, default=None, metavar="MIN:MAX",
              help="Period range (s) the lookup must cover; a warning when the points do "
                   "not. Default: 0.38:0.57.")
@click.option("--speeds", callback=_speeds, default=None, metavar="V1,V2,...",
              help="Treadmill speeds (m/s) of the offset; 0 is always measured; 'none' "
                   "skips the offset. Default: 0,0.37,0.71.")
@click.option("--reference", "reference_s", type=click.FloatRange(0.05, 5.0), default=None,
              metavar="S",
              help="Period (s) the speed offset holds. Default: 0.472.")
@click.option("--ground", type=click.Choice(["hard", "soft"]), default=None,
              help="Ground (sim: set; rig: recorded). Default: sim.ground.initial.")
@click.option("-o", "--output", "output", type=click.Path(dir_okay=False, path_type=Path),
              default=None,
              help="Calibration TOML to write. Default: calibration.toml (with --ground, "
                   "calibration-GROUND.toml) in the user's config folder "
                   "(~/.config/hopper-rt on Linux), where `hopper-rt run` finds it.")
@click.option("--plot", "plot_path", type=click.Path(dir_okay=False, path_type=Path),
              default=None, metavar="PNG", callback=lambda ctx, p, v: png_path(v, "--plot"),
              help="Also draw Figs. 12 and 16 of the calibration to this PNG.")
@click.option("--jobs", type=click.IntRange(1, 64), default=None,
              help="Worker processes for the points (sim only). Default: the CPUs on the "
                   "sim, 1 on a rig.")
@scheduler_option
@click.option("--max-hops", type=click.IntRange(14, 10000), default=None,
              help="Hops after which a steady point gives up settling. Default: 60.")
@click.option("--fit-all", is_flag=True,
              help="Fit every settled point; default: those inside --periods and the "
                   "nearest beyond each end (the map flattens where the valve saturates).")
@click.option("--seed", type=click.IntRange(min=0), default=None,
              help="Sim noise seed. Default: run.seed.")
@click.option("--log-dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Also log every point to an MCAP file in this folder.")
@click.option("--no-transient", "no_transient", is_flag=True,
              help="Skip the transient stage (dithered hops that fit the model law's "
                   "prior, [controller.model]).")
@click.option("--transient-hops", type=click.IntRange(12, 10000), default=None,
              help="Hops of the transient stage. Default: 60.")
@driver_option
@config_option
def calibrate(driver, points, demanded, speeds, reference_s, ground, output, plot_path,
              jobs, scheduler, max_hops, fit_all, seed, log_dir, no_transient, transient_hops,
              driver_options, config_path) -> None:
    """Calibrate the feed-forward of the hop controller (Figs. 12 and 16).

    Steady-state lookup: holds each stance command V_c open loop until the hop period
    settles, then fits the cubic V_c = f_ss(T) over the measured periods. Speed offset:
    at each treadmill speed, finds the V_c that holds the reference period (integral
    action only) and fits the line offset(v). Writes a TOML whose [controller.lookup]
    table `hopper-rt run --calibration FILE` uses. Transient stage: about 60 hops with
    V_c dithered about the fitted lookup; the model law's prior (period and next
    touchdown speed from V_c and touchdown speed) is fitted to them and written as
    [controller.model]. Progress goes to stderr, the summary to stdout. Without the
    running foot sweep (controller.stance.sweep_s) the foot is dragged at belt speed, and
    the offsets say so.
    """
    if jobs is not None and scheduler is not None:
        raise click.UsageError("--jobs and --scheduler: choose one (the cluster decides how "
                               "many points run at once)")
    try:
        _calibrate(driver, points, demanded, speeds, reference_s, ground, output, plot_path,
                   jobs, max_hops, fit_all, seed, log_dir, config_path,
                   transient=not no_transient, transient_hops=transient_hops,
                   scheduler=scheduler, driver_options=driver_options)
    except KeyboardInterrupt as err:  # Ctrl-C, or SIGTERM/SIGHUP (Stopped)
        from hopper_rt.held_signals import interrupted_status

        status, words = interrupted_status(err)
        click.echo(f"hopper-rt: calibration {words}; valves nulled and disarmed", err=True)
        sys.exit(status)
    except HopperError as err:
        from hopper_rt.calibration.procedure import CalibrationInterrupted

        if isinstance(err, CalibrationInterrupted):
            click.echo(f"hopper-rt: {err}; valves nulled and disarmed", err=True)
            sys.exit(128 + (err.signal or 2))
        raise _Error(str(err)) from err


def _calibrate(driver, points, demanded, speeds, reference_s, ground, output, plot_path,
               jobs, max_hops, fit_all, seed, log_dir, config_path, *, transient=True,
               transient_hops=None, scheduler=None, driver_options=None) -> None:
    from hopper_rt.calibration import procedure as proc
    from hopper_rt.calibration.file import (
        calibration_document,
        calibration_name,
        user_calibration_dir,
        write_calibration,
    )
    from hopper_rt.config import load_config

    cfg = load_config(config_path)
    if output is None:
        output = user_calibration_dir() / calibration_name(ground)
    check_writable(output, "-o")
    if plot_path is not None:
        check_writable(plot_path, "--plot")
    defaults = proc.CalibrationSettings()
    points = points if points is not None else defaults.points_v
    settings = proc.CalibrationSettings(
        driver=driver, points_v=points,
        speeds_m_s=speeds if speeds is not None else defaults.speeds_m_s,
        demanded_s=demanded or defaults.demanded_s,
        reference_period_s=reference_s or defaults.reference_period_s,
        ground=ground, seed=seed, max_hops=max_hops or defaults.max_hops, fit_all=fit_all,
        jobs=jobs or proc.default_jobs(driver, len(points)),
        log_dir=None if log_dir is None else log_dir.absolute(),  # as a worker sees it
        transient=transient, transient_hops=transient_hops or defaults.transient_hops,
        scheduler=scheduler, driver_options=dict(driver_options or {}),
    )
    problems = settings.problems()
    if problems:
        raise click.UsageError("; ".join(problems))
    clock = "lockstep" if settings.lockstep else "real time"
    click.echo(f"calibrate: driver {driver} ({clock}), ground "
               f"{ground or cfg.sim.ground.initial}, {len(points)} steady points, "
               f"{len(settings.speeds())} speeds, "
               f"{'a' if transient else 'no'} transient stage, "
               + (f"points on the Dask cluster at {scheduler}" if scheduler else
                  f"{settings.jobs} worker(s)"),
               err=True)

    def prompt(message: str) -> None:
        click.confirm(f"calibrate: {message}; ready?", default=True, abort=True, err=True)

    t0 = time.perf_counter()
    result = proc.run_calibration(
        cfg, settings, progress=_progress,
        warn=lambda w: click.echo(f"hopper-rt: warning: {w}", err=True), prompt=prompt)
    result.wall_s = time.perf_counter() - t0
    if result.fit is None:
        for w in result.warnings:
            click.echo(f"calibrate: warning: {w}", err=True)
        raise proc.CalibrationError("no lookup could be fitted: no file written")
    lookup, meta = calibration_document(result, cfg)
    write_calibration(output, lookup, meta, model=result.model_values())
    if plot_path is not None:
        from hopper_rt.calibration.plot import plot_calibration

        plot_calibration(lookup, meta, plot_path)
    click.echo(_summary(result, output, plot_path))

