"""Run a sweep's points on an executor, keep each row as it comes, report progress.

The client side of a sweep: it owns the results folder and the order of things; the
points run wherever the :class:`~hopper_rt.executor.Executor` puts them. A point whose
worker died or whose task raised is a row with its error; the sweep goes on. Ctrl-C
cancels what has not started and leaves the rows so far in ``results.jsonl`` for
``--resume``.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from hopper_rt.executor import Executor, worker_died
from hopper_rt.mcaplog.errors import one_line
from hopper_rt.sweep.results import ResultsFolder
from hopper_rt.sweep.spec import SweepPoint, SweepSpec
from hopper_rt.sweep.task import point_task, run_point

#: At most one progress line this often, s (and one at the end).
PROGRESS_EVERY_S = 1.0
#: Tasks handed to the executor ahead of the ones running, per worker.
IN_FLIGHT_PER_WORKER = 2


@dataclass
class SweepOutcome:
    """What a sweep did: its rows in the spec's order and how many points it ran."""

    rows: list[dict]
    ran: int
    failed: int
    resumed: int
    wall_s: float
    folder: Path
    plot: Path | None = None
    warnings: list[str] = field(default_factory=list)


def columns(spec: SweepSpec) -> list[str]:
    """The CSV's columns: the point, the figures, then how it went."""
    return ["index", "scenario", "seed", *spec.swept_keys, *spec.figures, "fault", "error",
            "wall_s", "log", "key"]


def _row(point: SweepPoint, result: dict) -> dict:
    return {"index": point.index, "key": point.key, "scenario": point.scenario,
            "seed": point.seed, **point.overrides, **result}


def _progress_line(done: int, total: int, failed: int, start: float) -> str:
    elapsed = time.monotonic() - start
    eta = elapsed / done * (total - done) if done else float("nan")
    fails = f", {failed} failed" if failed else ""
    return (f"sweep: {done}/{total} points done{fails}, {elapsed:.0f} s elapsed, "
            f"ETA {eta:.0f} s" if done < total else
            f"sweep: {done}/{total} points done{fails} in {elapsed:.1f} s")


def _result(future) -> dict:
    """A finished task's row, or the row of a task that could not be run."""
    try:
        return future.result()
    except Exception as err:  # the worker died, or the transport failed
        what = "its worker died" if worker_died(err) else "it could not be run"
        return {"error": f"{what}: {type(err).__name__}: {one_line(err)}"}


def run_sweep(spec: SweepSpec, folder: Path, executor: Executor, *, resume: bool = False,
              say: Callable[[str], None] | None = None,
              started: Callable[[], None] | None = None) -> SweepOutcome:
    """Run every point of ``spec`` not already done in ``folder`` (see the module docs);
    ``started`` is called once the folder is taken, before the first point.

    Raises
    ------
    ResultsError
        ``folder`` holds results and ``resume`` is False, or cannot be written.
    """
    start = time.monotonic()
    results = ResultsFolder(folder, resume)
    if started is not None:  # said only for a sweep that will run
        started()
    warnings = []
    if results.skipped_lines:
        warnings.append(f"{results.path}: {results.skipped_lines} unreadable line(s) "
                        "(cut by a kill?): their points run again")
    todo = [p for p in spec.points if not results.done(p.key)]
    resumed = len(spec.points) - len(todo)
    logs = folder.absolute() / "logs" if spec.log else None  # as a worker elsewhere sees it
    tasks = ((p, point_task(p, spec.figures, None if logs is None else
                            logs / f"point-{p.index:05d}.mcap")) for p in todo)
    failed = 0
    said = -PROGRESS_EVERY_S
    pending: dict = {}
    try:
        # A few tasks in flight a worker, more as each finishes: every row is kept the
        # moment its point ends (also in this process, jobs = 1), and Ctrl-C cancels little.
        window = IN_FLIGHT_PER_WORKER * executor.workers if executor.workers > 1 else 1
        for point, task in itertools.islice(tasks, window):
            pending[executor.submit(run_point, task)] = point
        n = 0
        while pending:
            for future in executor.wait_first(pending):
                point = pending.pop(future)
                result = _result(future)
                stopped = result.pop("stopped_by_signal", False)
                n += 1
                failed += result.get("error") is not None
                results.add(_row(point, result))
                now = time.monotonic()
                if say is not None and (n == len(todo) or now - said >= PROGRESS_EVERY_S):
                    said = now
                    say(_progress_line(n, len(todo), failed, start))
                if stopped:  # Ctrl-C reached a run in this process: the sweep stops too
                    raise KeyboardInterrupt
                for point, task in itertools.islice(tasks, 1):
                    pending[executor.submit(run_point, task)] = point
    finally:
        for future in pending:
            future.cancel()
        rows = results.finish([p.key for p in spec.points], columns(spec))
    if results.stale:
        warnings.append(f"{results.path}: {len(results.stale)} row(s) of points this spec no "
                        "longer has (or whose config or run keys changed): kept there, left "
                        "out of results.csv and the plot")
    outcome = SweepOutcome(rows, len(todo), failed, resumed, time.monotonic() - start,
                           Path(folder), warnings=warnings)
    from hopper_rt.sweep.plot import plot_sweep

    outcome.plot = plot_sweep(spec, rows, Path(folder))
    return outcome
