"""``hopper-rt run``: hop the leg to the demanded periods and log everything."""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from pathlib import Path

import click

from drivers import RIG_BACKENDS
from hopper_rt.cli.config_cmd import config_option
from hopper_rt.cli.driver_options import check_backend, driver_option
from hopper_rt.config import load_config
from hopper_rt.demand import parse_event
from hopper_rt.errors import HopperError
from hopper_rt.stdout import print_or_discard


def _events(ctx, param, values):
    try:
        return tuple(parse_event(v) for v in values)
    except Exception as err:
        raise click.BadParameter(str(err)) from None


#: Belt speeds the rig's treadmill and the hip's feed-forward are made for (as --at belt=).
MAX_BELT_M_S = 3.0


def _belt(ctx, param, value):
    if value is not None and not (math.isfinite(value) and abs(value) <= MAX_BELT_M_S):
        raise click.BadParameter(f"{value!r} m/s: the belt speed must be a finite number "
                                 f"within +/-{MAX_BELT_M_S:g} m/s")
    return value


def _summary_line(s) -> str:
    """The run's last line; each figure says what it counts (scored hops, the step
    tolerance), and a run too short to score says so instead of printing n/a."""
    from hopper_rt.run import SCORED_FROM_HOP, STEP_TOLERANCE_S

    t = s.tracking

    def ms(x: float) -> str:
        return f"{x * 1e3:.1f} ms" if x == x else "n/a"

    head = f"{s.hops} hops in {s.sim_time_s:.1f} s ({s.clock}, {s.law} law)"
    tail = f"{s.overruns} overruns; log: {s.log_path}"
    if t.hops == 0:
        return (f"{head}: no hop scored (hops are scored from hop {SCORED_FROM_HOP}, after "
                f"the start-up hops), {tail}")
    steps = (f"{t.steps_within_one_hop}/{t.steps} demand steps met within one hop "
             f"(|error| <= {STEP_TOLERANCE_S * 1e3:g} ms; "
             f"{t.steps_reachable_within_one_hop}/{t.steps_reachable} of the steps the "
             "yardstick judges reachable)")
    if t.steps_prepared:
        steps += (f" ({t.steps_infeasible} judged out of one hop's reach by the law, "
                  f"{t.steps_prepared_met}/{t.steps_prepared} of them met by the preview)")
    asked = " against the demand asked" if t.clipped_hops else ""
    return (f"{head}: over all {t.hops} scored hops (from hop {SCORED_FROM_HOP}) RMS period "
            f"error{asked} {ms(t.rms_error_s)} (max {ms(t.max_error_s)}; secondary, over the "
            f"hops not saturated: {ms(t.rms_error_unsaturated_s)}), {t.saturated_hops} "
            f"saturated, {steps}, {tail}")


def _instrument_line(i) -> str:
    """The touchdown detector judged against the sim's true contacts (one line)."""
    from hopper_rt.instrument import ON_TIME_S

    def ms(x: float) -> str:
        return f"{x * 1e3:+.1f}" if x == x else "n/a"

    if not i.touchdowns:
        return "touchdowns against the sim's true contacts: none paired"
    true = (f"{i.rms_true_error_s * 1e3:.1f} ms over {i.hops} scored hops"
            if i.hops else "n/a")
    return (f"touchdowns against the sim's true contacts: lag median {ms(i.lag_median_s)} ms "
            f"({ms(i.lag_min_s)} to {ms(i.lag_max_s)}), {i.on_time:.0%} within "
            f"{ON_TIME_S * 1e3:g} ms, {i.missed} missed, {i.made_up} made up; RMS period "
            f"error on true contacts {true}")


def _link_line(link: dict) -> str:
    def us(key: str) -> str:
        return "n/a" if link.get(key) is None else f"{link[key]:.0f} us"

    return (f"serial link: {link['samples']} samples, {link['dropped']} bad frames "
            f"({link['bad_crc']} CRC), {link['lost']} lost in {link['seq_gaps']} gaps, "
            f"{link['stale']} stale, {link['cmd_stale']} command-stale, "
            f"{link['link_resets']} resets; round trip p50 {us('rtt_p50_us')}, p99 "
            f"{us('rtt_p99_us')}, max {us('rtt_max_us')}; low latency: {link['low_latency']}")


@click.command(short_help="Hop the leg to demanded periods (sim or rig), logging to MCAP.")
@click.option("--driver", type=click.Choice(RIG_BACKENDS), default="sim", show_default=True,
              help="Backend by name: sim, the simulated rig; serial, the I/O board (--port).")
@click.option("--port", default=None, metavar="DEVICE_OR_URL",
              help="Serial driver: the board's device (/dev/ttyUSB0, an emulator's pty) or a "
                   "pyserial URL (socket://host:port, spy://DEVICE). Default: serial.port. "
                   "(Shorthand for --driver-option port=...)")
@driver_option
@click.option("--fast", is_flag=True,
              help="Lockstep on sim time, as fast as the sim runs (sim only); default: "
                   "real time, as on hardware.")
@click.option("--hops", type=click.IntRange(1, 100000), default=None,
              help="Stop after this many hops (the start-up hops at the first demand "
                   "included).")
@click.option("--duration", "duration_s", type=click.FloatRange(0.001, 86400), default=None,
              help="Stop after this many seconds. Default: run.duration_s (20 s).")
@click.option("--demand", default=None, metavar="SPEC",
              help="Demanded hop period: 0.472 (s), steps:0.40,0.50,0.45, random:0.38:0.57 "
                   "or FILE.csv (column period_s). Default: run.demand.")
@click.option("--ground", type=click.Choice(["hard", "soft"]), default=None,
              help="Ground at the start (sim).")
@click.option("--treadmill-speed", "treadmill", type=float, default=None, metavar="M_S",
              callback=_belt,
              help="Belt speed, m/s (sim: the belt moves; rig: the speed offset's input).")
@click.option("--at", "events", multiple=True, callback=_events, metavar="HOP:KEY=VALUE",
              help="Scenario event for hop HOP (sim), applied in the flight before it: "
                   "ground=soft, belt=0.37. Repeat for several.")
@click.option("--seed", type=click.IntRange(min=0), default=None,
              help="Seed of random demands and sim noise. Default: run.seed.")
@click.option("--log", "log_path", type=click.Path(dir_okay=False, path_type=Path),
              default=None, help="MCAP file to write. Default: logs/run-TIME-DRIVER.mcap.")
@click.option("--json", "as_json", is_flag=True,
              help="Print the summary as JSON on stdout (no per-hop table).")
@click.option("--calibration", "calibration_path",
              type=click.Path(exists=True, dir_okay=False, path_type=Path), default=None,
              help="Calibration file (hopper-rt calibrate) for the lookup and speed offset. "
                   "Default: configs/calibration-GROUND.toml or configs/calibration.toml "
                   "if present, else the config's (Eq. 20).")
@click.option("--law", type=click.Choice(["model", "paper"]), default=None,
              help="Hop law: model (the default, controller.hop.law) identifies the rig "
                   "online and meets demands within a hop; paper is Fig. 11's feed-forward "
                   "+ PI.")
@click.option("--live", "live", default=None, metavar="[HOST:]PORT",
              help="Also serve the run live over the Foxglove WebSocket protocol (the log's "
                   "channels; HOST defaults to 127.0.0.1, PORT 0 picks a free one). Open it "
                   "in Foxglove: Open connection, Foxglove WebSocket, ws://HOST:PORT.")
@config_option
def run(driver, port, driver_options, fast, hops, duration_s, demand, ground, treadmill, events,
        seed, log_path, as_json, calibration_path, law, live, config_path) -> None:
    """Run the two-state hopping controller at 1 kHz against a backend.

    With no option: about 20 s of random demands (0.38-0.57 s) on the simulated rig in
    real time. Prints a table row per hop, then a summary; the log opens in Foxglove and
    replays with `hopper-rt replay`. Exit status: 0 done, 1 fault (valves nulled and
    disarmed), 3 a run of 3 s or more that made no hop, 130 Ctrl-C, 143 SIGTERM, 129
    SIGHUP (each a controlled stop).

    The default hop law is `model`: it predicts each hop's period from V_c and the
    touchdown speed, learns that model as it hops, and solves it for the demand (looking
    one hop ahead to prepare steps one hop cannot reach, with V_c and by ending a flight
    with the leg retracted). On the sim, over all hops against the demand asked (the
    summary's headline), it misses random demands by about 2.5 ms RMS where the paper's
    law (`--law paper`) misses by about 12 ms; over the hops not saturated (secondary)
    about 2.5 against 11 ms (BENCHMARKS.md, `hopper-rt bench tracking`).
    """
    from hopper_rt.calibration.file import apply_calibration, find_calibration, read_calibration
    from hopper_rt.run import NO_HOP_EXIT, RunOptions, execute

    def warn(text: str) -> None:
        click.echo(f"hopper-rt: warning: {text}", err=True)

    cfg = load_config(config_path)
    if law is not None:
        hop = dataclasses.replace(cfg.controller.hop, law=law)
        cfg = dataclasses.replace(cfg, controller=dataclasses.replace(cfg.controller, hop=hop))
    calibration = calibration_path or find_calibration(ground or cfg.sim.ground.initial)
    calibration_meta = {}
    if calibration is not None:
        cfg = apply_calibration(cfg, calibration, warn=warn)
        calibration_meta = {"file": str(calibration),
                            **{k: str(v) for k, v in read_calibration(calibration)[1].items()
                               if not isinstance(v, list | dict)}}
    if hops is not None and duration_s is not None:
        raise click.UsageError("--hops and --duration both given: the run stops at one of "
                               "them; choose one")
    late = [e for e in events if hops is not None and e.hop > hops]
    if late:
        raise click.UsageError(f"--at {late[0].hop}:{late[0].key}={late[0].value}: hop "
                               f"{late[0].hop} is past the run's last (--hops {hops})")
    if port is not None and "port" in driver_options:
        raise click.UsageError("--port and --driver-option port=...: give the port once")
    check_backend(driver, driver_options | ({"port": port} if port else {}), fast=fast)
    if log_path is not None and not log_path.parent.is_dir():
        # A mistyped folder is the user's to fix, not ours to make (run.log_dir is made).
        raise click.BadParameter(f"{log_path}: its folder {log_path.parent} does not exist",
                                 param_hint="'--log'")
    if live is not None:
        from hopper_rt.mcaplog.live import parse_live_address

        try:
            live = parse_live_address(live)
        except HopperError as err:
            raise click.BadParameter(str(err).removeprefix(f"--live {live!r}: "),
                                     param_hint="'--live'") from None
    opts = RunOptions(
        driver=driver, fast=fast, hops=hops, duration_s=duration_s, demand=demand,
        ground=ground, treadmill_speed_m_s=treadmill, seed=seed, log_path=log_path,
        events=events, print_hops=not as_json, warn=warn, calibration=calibration_meta,
        driver_options=driver_options | ({"port": port} if port else {}), live=live,
        say=lambda text: click.echo(text, err=as_json),
    )
    if not as_json:
        if calibration:
            lookup = f"calibration {calibration}"
        else:
            from hopper_rt.calibration.file import calibration_folders

            looked = ", ".join(_home(f) for f in calibration_folders())
            lookup = f"lookup: Eq. 20 (no calibration in {looked})"
        law_text = f"{cfg.controller.hop.law} law"
        if cfg.controller.hop.law == "model" and not calibration:
            fitted = bool(cfg.controller.model.prior_period_coefficients)
            law_text += f" (prior: {'the config' if fitted else 'from the lookup'})"
        print_or_discard(click.echo, f"hopper-rt run: driver {driver}, "
                         f"{'lockstep' if fast else 'real time'}, demand "
                         f"{demand or cfg.run.demand}, {law_text}, {lookup}")
    summary = execute(cfg, opts)
    # The run is done whoever reads stdout: a reader gone (`| head`) only loses the text.
    if as_json:
        print_or_discard(click.echo, json.dumps(summary.as_dict(), indent=1))
    else:
        print_or_discard(click.echo, _summary_line(summary))
        if summary.instrument is not None:
            print_or_discard(click.echo, _instrument_line(summary.instrument))
        if summary.link:
            print_or_discard(click.echo, _link_line(summary.link))
    if summary.exit_code:
        reason = summary.fault or ("no hop" if summary.exit_code == NO_HOP_EXIT else "stopped")
        click.echo(f"hopper-rt: {reason}; {summary.safe_state}; log: {summary.log_path}",
                   err=True)
        sys.exit(summary.exit_code)


def _home(path: Path) -> str:
    """``path`` with the home folder as ``~`` (shorter in the header line)."""
    try:
        return "~/" + str(path.relative_to(Path.home()))
    except ValueError:
        return str(path)
