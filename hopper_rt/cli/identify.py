"""``hopper-rt identify``: fit the sim's plant parameters to recorded logs (a twin)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click

from hopper_rt.cli.executor_options import executor_options
from hopper_rt.cli.paths import check_writable, png_path


def _progress(line: str) -> None:
    click.echo(line, err=True)


@click.command(short_help="Fit the sim's plant parameters to recorded logs: a twin of the rig.")
@click.argument("logs", nargs=-1, required=True, metavar="LOG...",
                type=click.Path(path_type=Path))
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path),
              default=Path("twin.toml"), show_default=True,
              help="The twin: a TOML overlay for --config.")
@click.option("--params", "names", metavar="NAME,...", default=None,
              help="The parameters to fit (default: all): foot_stiffness, foot_damping, "
                   "ground_stiffness, supply_pressure, valve_gain, null_bias, "
                   "cylinder_friction, bulk_modulus. The others stay at your config's.")
@click.option("--config", "config_path", type=click.Path(path_type=Path), default=None,
              help="Your sim config: the priors (the fit starts from its values).")
@click.option("--segments", type=click.IntRange(2, 500), default=None,
              help="Hop segments per log (default 24, spread over the run).")
@click.option("--starts", type=click.IntRange(1, 10), default=None,
              help="Starts of the first round (default 2).")
@click.option("--plot", "plot_path", type=click.Path(dir_okay=False, path_type=Path),
              default=None, help="Figure (PNG): recorded and twin traces of a few hops, and "
                                 "the steady map of the prior sim and the twin. Default: "
                                 "the twin's name with .png.")
@click.option("--no-plot", is_flag=True, help="No figure.")
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON.")
@executor_options
def identify(logs, output, names, config_path, segments, starts, plot_path, no_plot, as_json,
             jobs, scheduler) -> None:
    """Make the sim a twin of the rig that recorded LOG...: fit its foot, ground,
    supply, valve, friction and oil parameters so that the sim, restarted at each recorded
    hop and driven by the recorded valve commands, reads what the rig read (encoders,
    string pot, accelerometer, stance timing and periods).

    Writes the twin (-o) and prints a report: each parameter against its prior with a 95 %
    interval, the parameters the logs cannot tell apart (fixed at your config's value),
    and the residuals per signal before and after. Progress goes to stderr. Check the
    twin on a log it was not fitted to: `hopper-rt replay --sim --config TWIN LOG`.
    Exit status: 0 done, 2 bad input (one line).
    """
    from hopper_rt.atomic import OutputBusy, output_lock
    from hopper_rt.config import load_config
    from hopper_rt.errors import HopperError
    from hopper_rt.executor import open_executor
    from hopper_rt.identify import procedure, report
    from hopper_rt.identify.parameters import CANDIDATES, parse_names

    try:
        params = parse_names(names)
    except ValueError as err:
        raise click.BadParameter(str(err).removeprefix("--params: "),
                                 param_hint="'--params'") from None
    plot = None if no_plot else (png_path(plot_path, "--plot")
                                 or output.with_suffix(".png"))
    check_writable(output, "-o")
    if plot is not None:
        check_writable(plot, "--plot")
    prior = load_config(config_path)
    count = procedure.SEGMENTS_PER_LOG if segments is None else segments
    try:
        with output_lock(output), open_executor(jobs, scheduler) as pool:
            result = procedure.identify(
                [str(p) for p in logs], prior, CANDIDATES, params, pool,
                jobs=getattr(pool, "workers", 2), segments_per_log=count,
                start_count=procedure.STARTS if starts is None else starts,
                progress=_progress)
            report.write_twin(result, output)
            if plot is not None:
                from hopper_rt.identify.plot import plot_identification

                _progress(f"identify: plotting {plot} (the steady maps: "
                          "a few lockstep runs)")
                plot_identification(result, prior, pool, plot)
    except OutputBusy:
        raise click.UsageError(f"{output}: another command is writing it now: wait for "
                               "it, or -o another file") from None
    except HopperError:
        raise
    if as_json:
        click.echo(json.dumps(report.as_dict(result, str(output)), indent=1))
    else:
        for line in report.lines(result, str(output)):
            click.echo(line)
        if plot is not None:
            click.echo(f"  figure: {plot}")
    sys.exit(0)
