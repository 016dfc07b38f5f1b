"""The ``--jobs`` / ``--scheduler`` options of the commands that fan out (sweep,
calibrate, replay), and the executor they choose (:mod:`hopper_rt.executor`)."""

from __future__ import annotations

import click

from hopper_rt.executor import Executor, open_executor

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


def open_chosen_executor(jobs: int | None, scheduler: str | None,
                         max_useful: int | None = None, initializer=None) -> Executor:
    """The executor for ``--jobs``/``--scheduler`` (ExecutorError: one line)."""
    return open_executor(jobs, scheduler, initializer=initializer, max_useful=max_useful)
