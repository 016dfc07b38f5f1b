"""``hopper-rt emulate``: the I/O board's emulator on a pseudo-terminal, backed by the sim,
with fault injection (``docs/emulator.md``)."""

from __future__ import annotations

import math
from pathlib import Path

import click

from drivers.serial.protocol import (
    DAC_BITS_RANGE,
    DAC_FULL_SCALE_V_RANGE,
    REFERENCE_DAC_BITS,
    REFERENCE_DAC_FULL_SCALE_V,
)
from hopper_rt.cli.config_cmd import config_option
from hopper_rt.cli.driver_options import check_backend, driver_option
from hopper_rt.config import load_config
from hopper_rt.config.schema import DacScaling


class _Window(click.ParamType):
    """``LO:HI``, seconds of board time, 0 <= LO <= HI."""

    name = "LO:HI"

    def convert(self, value, param, ctx):
        if isinstance(value, tuple):
            return value
        lo, sep, hi = str(value).partition(":")
        try:
            window = (float(lo), float(hi))
        except ValueError:
            window = None
        if (not sep or window is None or not all(map(math.isfinite, window))
                or not 0 <= window[0] <= window[1]):
            self.fail(f"{value!r} is not LO:HI with 0 <= LO <= HI, finite (seconds of board "
                      "time)", param, ctx)
        return window


@click.command(short_help="Emulate the serial I/O board on a pseudo-terminal (sim behind).")
@click.option("--port-link", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Also make this symlink to the pseudo-terminal's device.")
@click.option("--fault", "fault_texts", multiple=True, metavar="SPEC",
              help="Inject a fault, KIND[:TARGET]@WHEN[+DURATION][/EVERY][xCOUNT] in board "
                   "seconds, e.g. drop@2.0x3, drop:rx@2.0+0.05, corrupt@3.1, delay@2.5+0.03, "
                   "corrupt@0.1+5/0.05, freeze:accel@2.0, range:stringpot@2.2+0.1, "
                   "disconnect@3.0, wrap@1.5, drop@rand. Repeatable.")
@click.option("--seed", type=click.IntRange(min=0), default=None,
              help="Seed of the WHEN=rand draws (default: fresh entropy).")
@click.option("--fault-window", type=_Window(), default=None,
              help="Board-time window of WHEN=rand, seconds.")
@click.option("--lockstep/--free-run", default=False,
              help="Lockstep: one tick per COMMAND (deterministic). Free-run (default): "
                   "ticks by the wall clock at the configured rate, like the real board.")
@click.option("--duration", "duration_s", type=click.FloatRange(min=0.1), default=None,
              help="Stop after this many seconds (default: until Ctrl-C or SIGTERM).")
@click.option("--dac-range-v", type=click.FloatRange(*DAC_FULL_SCALE_V_RANGE),
              default=REFERENCE_DAC_FULL_SCALE_V,
              show_default=True,
              help="The board's valve DAC output at full scale, ±V (its hardware: a host "
                   "whose rig.scaling.dac differs refuses to start).")
@click.option("--dac-bits", type=click.IntRange(*DAC_BITS_RANGE), default=REFERENCE_DAC_BITS,
              show_default=True, help="The board's valve DAC resolution, bits.")
@click.option("--report", "report_path", type=click.Path(dir_okay=False, path_type=Path),
              default=None, help="Write the board's record of the run here (JSON).")
@driver_option(help_text="An option of the simulated rig behind the board, repeatable "
               "(seed, ground, belt_speed_m_s, drop_height_m), e.g. ground='soft'. VALUE "
               "as TOML when it is a number, true/false or a quoted string.")
@config_option
def emulate(port_link: Path | None, fault_texts: tuple[str, ...], seed: int | None,
            fault_window: tuple[float, float] | None, lockstep: bool,
            duration_s: float | None, dac_range_v: float, dac_bits: int,
            report_path: Path | None, driver_options: dict,
            config_path: Path | None) -> None:
    """Speak the board protocol (docs/protocol.md) on a pseudo-terminal, with the simulated
    rig behind it. Free running by default: the board streams one SAMPLE per sample period
    by the wall clock, as the real one does, and applies the host's latest COMMAND;
    --lockstep ticks once per COMMAND instead. Prints the device to give
    `hopper-rt run --driver serial --port`.

    Faults (--fault) act in board time (the sim's clock; see docs/emulator.md). On exit
    (--duration, Ctrl-C, SIGTERM) --report gets the board's record: fault onsets, disarms
    and their causes, commands received, true joint-angle range, link counters.
    """
    import numpy as np

    from drivers.serial.faults import FaultSpecError, parse_faults
    from drivers.serial.serve import serve

    try:
        specs = parse_faults(fault_texts, rng=np.random.default_rng(seed),
                             window_s=fault_window)
    except FaultSpecError as err:
        raise click.BadParameter(str(err), param_hint="'--fault'") from None
    if port_link is not None and port_link.exists() and not port_link.is_symlink():
        raise click.BadParameter(f"{port_link} exists and is not a symlink",
                                 param_hint="'--port-link'")
    if port_link is not None and not port_link.parent.is_dir():
        raise click.BadParameter(f"{port_link}: no folder {port_link.parent} to make the "
                                 "link in", param_hint="'--port-link'")
    check_backend("sim", driver_options)  # the rig behind the board is the sim
    cfg = load_config(config_path)
    for spec in specs:
        click.echo(f"fault {spec.text}: {spec.describe()}")
    mode = "lockstep" if lockstep else f"free running at {cfg.loop.rate_hz:g} Hz"
    mode += f", valve DACs ±{dac_range_v:g} V in {dac_bits} bits"

    def ready(name: str) -> None:
        link = f" ({port_link})" if port_link else ""
        click.echo(f"board emulator on {name}{link}, {mode}")

    dac = DacScaling(range_v=dac_range_v, bits=dac_bits)
    report = serve(cfg, port_link=port_link, faults=specs, lockstep=lockstep,
                   duration_s=duration_s, report_path=report_path, on_ready=ready, dac=dac,
                   sim_options=driver_options)
    click.echo(f"stopped at board time {report['board_time_s']:.3f} s: "
               f"{report['samples_sent']} samples sent, "
               f"{report['commands']['received']} commands received, "
               f"watchdog {'tripped' if report['watchdog_tripped'] else 'not tripped'}"
               + (f"; report {report_path}" if report_path else ""))
    if report.get("stopped_by_signal"):  # the one convention: 128 + the signal
        raise SystemExit(128 + report["stopped_by_signal"])
