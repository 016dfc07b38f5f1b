"""``hopper-rt bench sweep``: a 2 laws x 3 gains x 5 seeds sweep (30 lockstep sim runs of
20 hops) on one worker, on two local processes and on a Dask ``LocalCluster`` of two
single-threaded worker processes, in the same run.

Figures: the wall time of each (the speed-up of two workers over one is the figure that
travels), whether the three gave identical rows (every figure bit for bit, wall times
aside), and the per-task overhead of each path measured on a task that does nothing
(``NOOP_TASKS`` round trips: submit, run, result), so the Dask path's cost against local
processes is its own figure, not a difference of two noisy sweeps. Without
``dask.distributed`` installed the Dask figures are left out, with a note.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from hopper_rt.bench import BenchResult

NOOP_TASKS = 200
SPEC = """
[sweep]
seeds = [1, 2, 3, 4, 5]
figures = ["rms_period_error_s", "max_period_error_s", "scored_hops", "hops"]
[run]
hops = 20
demand = "random:0.38:0.57"
[grid]
controller.hop.law = ["paper", "model"]
controller.hop.kp_v_per_s = [20.0, 30.0, 40.0]
"""


def _noop(x: int) -> int:
    return x


def _per_task_s(executor) -> float:
    executor.map(_noop, range(8))  # workers up and imported
    start = time.perf_counter()
    executor.map(_noop, range(NOOP_TASKS))
    return (time.perf_counter() - start) / NOOP_TASKS


def _timed_sweep(spec, folder: Path, executor) -> tuple[float, list[dict]]:
    from hopper_rt.sweep import run_sweep

    start = time.perf_counter()
    out = run_sweep(spec, folder, executor)
    return time.perf_counter() - start, [
        {k: v for k, v in r.items() if k != "wall_s"} for r in out.rows]


def _dask(spec, tmp: Path, figures: dict[str, float], local_rows: list[dict]) -> None:
    import dask
    import distributed

    from hopper_rt.executor import DaskExecutor

    with dask.config.set({"distributed.worker.daemon": False}), distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
            silence_logs=50) as cluster, DaskExecutor(cluster.scheduler_address) as ex:
        figures["dask_per_task_s"] = _per_task_s(ex)
        ex.map(_noop, range(2))
        figures["dask_2_workers_s"], rows = _timed_sweep(spec, tmp / "dask", ex)
    figures["dask_rows_identical_to_local"] = float(rows == local_rows)


def bench_sweep(repeat: int) -> BenchResult:
    """See the module docstring (``repeat`` is ignored: one sweep each)."""
    from hopper_rt.executor import LocalExecutor
    from hopper_rt.sweep import load_spec

    figures: dict[str, float] = {}
    notes = []
    with tempfile.TemporaryDirectory() as tmp:
        spec_path = Path(tmp) / "bench.toml"
        spec_path.write_text(SPEC)
        spec = load_spec(spec_path)
        figures["points"] = float(len(spec.points))
        with LocalExecutor(1) as one:
            figures["local_1_worker_s"], rows_1 = _timed_sweep(spec, Path(tmp) / "one", one)
        with LocalExecutor(2) as two:
            figures["local_per_task_s"] = _per_task_s(two)
            figures["local_2_workers_s"], rows_2 = _timed_sweep(spec, Path(tmp) / "two", two)
        figures["speedup_2_over_1"] = figures["local_1_worker_s"] / figures["local_2_workers_s"]
        figures["local_rows_identical"] = float(rows_1 == rows_2)
        try:
            _dask(spec, Path(tmp), figures, rows_2)
            figures["dask_over_local_2_workers"] = (figures["dask_2_workers_s"]
                                                    / figures["local_2_workers_s"])
            figures["dask_extra_per_task_s"] = (figures["dask_per_task_s"]
                                                - figures["local_per_task_s"])
        except ImportError:
            notes.append("no Dask figures: dask.distributed is not installed "
                         "(pip install 'hopper-rt[cluster]')")
    return BenchResult(
        name="sweep",
        figures=figures,
        notes=[*notes,
               "2 laws x 3 K_P x 5 seeds, 20 hops of random demands each, lockstep, no logs",
               "local_1_worker: in this process; local_2_workers: two spawned processes; "
               "dask_2_workers: a LocalCluster of two 1-thread worker processes",
               f"per_task: a no-op task's round trip, mean of {NOOP_TASKS}, workers warm"],
    )
