"""``hopper-rt replay``: re-run the controller on recorded logs and compare."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click

from hopper_rt.cli.executor_options import scheduler_option

#: Exit statuses: all identical (or replayed with a change), a plain replay differs, bad input.
OK, DIFFERS, BAD_INPUT = 0, 1, 2


def _replay_one(path: str, config: str | None, calibration: str | None,
                keep: bool) -> tuple[str, object, str | None, list[str]]:
    """``(path, report or None, error line or None, warnings)``; never raises."""
    from hopper_rt.errors import HopperError
    from hopper_rt.mcaplog.errors import one_line
    from replay import replay

    warnings: list[str] = []
    try:
        report = replay(path, config, calibration, keep_records=keep, warn=warnings.append)
    except HopperError as err:
        return path, None, one_line(err), warnings
    except OSError as err:
        return path, None, f"{path}: {err.strerror or one_line(err)}", warnings
    except Exception as err:  # one line, never a traceback
        return path, None, f"{path}: cannot replay: {type(err).__name__}: {one_line(err)}", \
            warnings
    return path, report, None, warnings + report.warnings


def _whatif(logs, config, calibration, output, as_json) -> int:
    """``--sim``: each log's run done again on the sim (replay.whatif)."""
    from hopper_rt.errors import HopperError
    from hopper_rt.mcaplog.errors import one_line
    from replay.whatif import whatif_on_sim

    status, rows = OK, []
    for path in logs:
        try:
            report = whatif_on_sim(path, config, calibration, output)
        except HopperError as err:
            click.echo(f"Error: {one_line(err)}", err=True)
            status = BAD_INPUT
            continue
        rows.append(report.as_dict())
        if not as_json:
            for line in report.lines():
                click.echo(line)
    if as_json:
        click.echo(json.dumps(rows[0] if len(rows) == 1 else rows, indent=1))
    return status


def _status(report, error: str | None) -> int:
    """0 identical (a cut log: over what it holds, which its line says) or replayed with a
    change; 1 a plain replay differs; 2 the log could not be replayed."""
    if error is not None:
        return BAD_INPUT
    if not report.changed and not report.identical:
        return DIFFERS
    return OK


@click.command(short_help="Re-run the controller on recorded logs and compare, bit for bit.")
@click.argument("logs", nargs=-1, required=True, metavar="LOG...",
                type=click.Path(path_type=Path))
@click.option("--config", "config_path", type=click.Path(path_type=Path), default=None,
              help="TOML override merged on top of each log's recorded config.")
@click.option("--calibration", "calibration_path", type=click.Path(path_type=Path),
              default=None, help="Calibration file whose lookup replaces the recorded one.")
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Write OUT.mcap: the log's messages plus /replay/command and /replay/hop "
                   "(one LOG only).")
@click.option("--json", "as_json", is_flag=True, help="Print the report(s) as JSON.")
@click.option("--sim", "on_sim", is_flag=True,
              help="Closed-loop what-if instead: re-run each log's demands and scenario on "
                   "the sim with the new config; compare period errors (-o: that run's log).")
@click.option("--jobs", type=click.IntRange(1, 256), default=None,
              help="Replay in a pool of N processes (default: one per log, at most the CPUs).")
@scheduler_option
def replay(logs, config_path, calibration_path, output, as_json, on_sim, jobs,
           scheduler) -> None:
    """Feed each LOG's recorded sensor samples to a fresh controller rebuilt from the
    log's metadata and compare its commands with the recorded ones, bit for bit.

    Without --config/--calibration the replay must be identical (the controller is
    deterministic). With one: per hop the recorded and replayed V_c and its terms (V),
    touchdowns and lift-offs that moved (s), and valve command differences (V). Replay is
    open loop: what the controller would have commanded on the recorded sensor data, not
    how the leg would have moved. Exit status: 0 identical (or replayed with a change),
    1 a plain replay differs, 2 bad input (one line each; a log cut short is replayed up
    to its last complete chunk and still reported).
    """
    if output is not None and len(logs) > 1:
        raise click.UsageError("-o/--output takes one LOG")
    config = None if config_path is None else str(config_path)
    calibration = None if calibration_path is None else str(calibration_path)
    if on_sim and scheduler is not None:
        raise click.UsageError("--scheduler replays recorded logs; --sim runs locally")
    if on_sim:
        sys.exit(_whatif(logs, config, calibration, output, as_json))
    keep = output is not None
    args = [(str(Path(p).absolute()) if scheduler else str(p), config, calibration, keep)
            for p in logs]
    if len(logs) > 1 or jobs is not None or scheduler is not None:
        # Local processes are spawned, not forked: a fork inherits a BLAS thread pool
        # without its threads, and the child's first scipy solve then spins for ever
        # (seen after a serial run). On a cluster the logs must be where its workers see
        # them (a shared folder): each task is the path.
        from hopper_rt.executor import open_executor

        with open_executor(jobs, scheduler, max_useful=len(logs)) as pool:
            results = pool.map(_replay_one, *zip(*args, strict=True))
    else:
        results = [_replay_one(*args[0])]
    status = OK
    rows = []
    for path, report, error, warnings in results:
        for w in warnings:
            click.echo(f"hopper-rt: warning: {w}", err=True)
        if error is not None:
            click.echo(f"Error: {error}", err=True)
        status = max(status, _status(report, error))
        rows.append({"log": path, "error": error} if report is None else report.as_dict())
        if report is None or as_json:
            continue
        if len(results) == 1:
            for line in report.lines():
                click.echo(line)
        else:
            click.echo(report.summary_line())
    if output is not None and results[0][1] is not None:
        from hopper_rt.errors import HopperError
        from replay.output import write_replay_log

        try:
            n = write_replay_log(results[0][1], output)
            if not as_json:
                click.echo(f"wrote {output}: {n} messages (replayed under /replay/command, "
                           "/replay/hop)")
        except HopperError as err:
            click.echo(f"Error: {err}", err=True)
            status = BAD_INPUT
    if as_json:
        click.echo(json.dumps(rows[0] if len(rows) == 1 and jobs is None and scheduler is None
                               else rows, indent=1))
    sys.exit(status)
