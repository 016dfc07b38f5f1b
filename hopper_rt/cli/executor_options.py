"""The ``--jobs`` / ``--scheduler`` options of the commands that fan out (sweep,
calibrate, replay); :func:`hopper_rt.executor.open_executor` turns them into an executor."""

from __future__ import annotations

import click

SCHEDULER_HELP = ("Run on a Dask cluster instead: its scheduler's address "
                  "(tcp://HOST:8786; needs `pip install 'hopper-rt[cluster]'`).")


def scheduler_option(fn):
    """``--scheduler ADDRESS``."""
    return click.option("--scheduler", metavar="ADDRESS", default=None,
                        help=SCHEDULER_HELP)(fn)


def executor_options(fn):
    """``--jobs N`` and ``--scheduler ADDRESS`` (one or the other)."""
    fn = scheduler_option(fn)
    return click.option("--jobs", type=click.IntRange(1, 1024), default=None,
                        help="Local worker processes (default: one per CPU, at most one "
                             "per task).")(fn)
