"""``hopper-rt sweep``: a parameter study, many lockstep sim runs from one spec file."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from hopper_rt.cli.executor_options import executor_options
from hopper_rt.executor import open_executor


@click.command(short_help="Run a parameter study: lockstep sim runs over a grid, seeds and "
                          "scenarios.")
@click.argument("spec_path", metavar="SPEC.toml", type=click.Path(path_type=Path))
@click.option("-o", "--output", type=click.Path(file_okay=False, path_type=Path),
              default=None, help="Results folder (default: ./sweep-NAME for NAME.toml).")
@click.option("--resume", is_flag=True,
              help="Go on with the results folder's rows: points with a row are skipped, "
                   "points whose row is an error run again.")
@executor_options
def sweep(spec_path: Path, output: Path | None, resume: bool, jobs: int | None,
          scheduler: str | None) -> None:
    """Run every point of SPEC.toml: a lockstep sim run per config-override set, seed
    and scenario (see docs/sweeps.md for the spec). Writes RESULTS/results.csv and
    results.jsonl (a row a run: the overrides, seed, each summary figure, wall time, the
    error if it failed), a plot of the chosen figure against the swept keys, and a log
    per point when the spec says log = true.

    Runs on local processes (--jobs, default one per CPU) or a Dask cluster (--scheduler
    tcp://HOST:8786, `pip install 'hopper-rt[cluster]'`). A failed point is a row with
    its error, never the end of the sweep. Exit status: 0 every point ran, 1 some point
    failed (its row says why), 2 bad input (one line).
    """
    from hopper_rt.sweep import load_spec, run_sweep

    say = lambda line: click.echo(line, err=True)  # noqa: E731
    spec = load_spec(spec_path, progress=lambda done, total: say(
        f"sweep {spec_path}: checked {done} of {total} override sets"))
    folder = output or Path(f"sweep-{spec_path.stem}")
    with open_executor(jobs, scheduler, max_useful=len(spec.points)) as executor:
        outcome = run_sweep(spec, folder, executor, resume=resume, say=say, started=lambda: say(
            f"sweep {spec_path}: {len(spec.points)} points on {executor.description}; "
            f"results in {folder}"))
    for warning in outcome.warnings:
        click.echo(f"hopper-rt: warning: {warning}", err=True)
    if outcome.resumed:
        say(f"resumed: {outcome.resumed} point(s) already done, {outcome.ran} run now")
    for row in outcome.rows:
        if row.get("error"):
            say(f"point {row['index']} (seed {row['seed']}, {row['scenario']}): "
                f"{row['error']}")
    plot = f", plot {outcome.plot}" if outcome.plot else ""
    click.echo(f"wrote {folder / 'results.csv'} and results.jsonl: {len(outcome.rows)} "
               f"rows, {outcome.failed} failed{plot}")
    sys.exit(1 if any(r.get("error") for r in outcome.rows) else 0)
