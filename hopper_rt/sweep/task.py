"""One sweep point, run where an executor puts it: this process, a local worker, a Dask
worker on another machine.

:func:`run_point` takes a plain dict (the whole config as TOML text, the seed, the run
keys, where to log) and returns a plain dict of figures: nothing in it refers to the
machine that made it, so any worker with hopper-rt installed runs it, and the figures are
the same bit for bit wherever it ran. It never raises for the point's own failure: the
error is a field of the row, and the sweep goes on.
"""

from __future__ import annotations

import multiprocessing
import time
from pathlib import Path
from typing import Any

#: The run summary's figures a sweep can collect (``hopper-rt run --json``'s numbers).
FIGURES = (
    "rms_period_error_s", "max_period_error_s", "rms_period_error_unsaturated_s",
    "max_period_error_unsaturated_s", "rms_period_error_unconstrained_s", "scored_hops",
    "saturated_hops", "prepared_hops", "demand_steps", "steps_within_one_hop",
    "steps_within_two_hops", "steps_infeasible_in_one_hop", "steps_feasible_within_one_hop",
    "steps_prepared", "steps_prepared_met", "steps_reachable",
    "steps_reachable_within_one_hop", "clipped_hops", "model_refusals", "longest_refusal_hops",
    "hops", "ticks",
    "sim_time_s", "overruns", "dropped_records", "exit_code",
    # The touchdown detector against the sim's truth (hopper_rt.instrument).
    "rms_period_error_true_contacts_s", "touchdown_lag_median_s", "touchdown_lag_min_s",
    "touchdown_lag_max_s", "touchdowns_on_time", "touchdowns_missed", "touchdowns_made_up",
)


def point_task(point, figures: list[str], log_path: Path | None) -> dict[str, Any]:
    """The self-contained task of a :class:`~hopper_rt.sweep.spec.SweepPoint`."""
    return {"index": point.index, "config_toml": point.config_toml, "seed": point.seed,
            "run": dict(point.run), "figures": list(figures),
            "log_path": None if log_path is None else str(log_path)}


def _options(task: dict[str, Any]):
    from hopper_rt.demand import parse_event
    from hopper_rt.run import RunOptions

    run, log_path = task["run"], task["log_path"]
    return RunOptions(
        driver="sim", fast=True, hops=run.get("hops"), duration_s=run.get("duration_s"),
        demand=run.get("demand"), ground=run.get("ground"),
        treadmill_speed_m_s=run.get("treadmill_speed_m_s"), seed=task["seed"],
        events=tuple(parse_event(e) for e in run.get("at", ())), print_hops=False,
        log=log_path is not None, log_path=None if log_path is None else Path(log_path))


def run_point(task: dict[str, Any]) -> dict[str, Any]:
    """Run one point in lockstep on the sim; its row (figures, fault, error, wall time)."""
    from hopper_rt.config import config_from_text
    from hopper_rt.mcaplog.errors import one_line
    from hopper_rt.run import NO_HOP_EXIT, execute

    start = time.perf_counter()
    row: dict[str, Any] = dict.fromkeys(task["figures"])
    row.update(fault=None, error=None, log=None)
    try:
        if task["log_path"] is not None and multiprocessing.current_process().daemon:
            raise RuntimeError(
                "this worker may not start the log writer's process (a daemonic Dask "
                "worker): start workers with DASK_DISTRIBUTED__WORKER__DAEMON=False, or "
                "sweep with log = false")
        cfg = config_from_text(task["config_toml"], where=f"sweep point {task['index']}")
        summary = execute(cfg, _options(task)).as_dict()
        row.update({k: summary[k] for k in task["figures"]})
        row.update(fault=summary["fault"], log=summary["log"] or None)
        if summary["exit_code"] == NO_HOP_EXIT:  # no fault, but no result either: say so
            row["fault"] = summary["warnings"][-1]
        if summary["exit_code"] > 128:  # Ctrl-C reached the worker: not the point's result
            row["error"] = (f"stopped by a signal before its end (exit status "
                            f"{summary['exit_code']}); --resume runs it again")
            row["stopped_by_signal"] = True  # for the runner, not the row
    except Exception as err:  # the point's failure is its row, not the sweep's end
        row["error"] = f"{type(err).__name__}: {one_line(err)}"
    if row["error"] is not None:  # a cut-short run's figures are no result
        row.update(dict.fromkeys(task["figures"]), fault=None)
    row["wall_s"] = time.perf_counter() - start
    return row
