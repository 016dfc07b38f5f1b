"""The executor seam (hopper_rt.executor): local processes, the Dask path's one-line
errors, and what a task needs of the run (no log, not the main thread)."""

from __future__ import annotations

import contextlib
import os
import sys
import threading

import pytest
from click.testing import CliRunner

from hopper_rt.cli import cli
from hopper_rt.config import load_config
from hopper_rt.executor import (
    DaskExecutor,
    ExecutorError,
    LocalExecutor,
    open_executor,
    worker_died,
)
from hopper_rt.mcaplog import LogError
from hopper_rt.run import RunOptions, execute


def _square(x):
    return x * x


def _die(_):
    os._exit(3)


def test_local_processes_run_tasks_and_report_a_dead_worker():
    with LocalExecutor(2) as pool:
        assert pool.map(_square, [1, 2, 3]) == [1, 4, 9]
        assert pool.description == "2 local processes"
    with LocalExecutor(2) as pool:
        future = pool.submit(_die, 0)
        with pytest.raises(Exception) as err:
            future.result()
        assert worker_died(err.value)


def test_one_job_runs_in_this_process_and_keeps_the_tasks_error():
    with LocalExecutor(1) as inline:
        assert inline.submit(os.getpid).result() == os.getpid()
        future = inline.submit(int, "x")
        with pytest.raises(ValueError):
            future.result()
        assert not worker_died(ValueError())


def test_open_executor_sizes_the_pool_to_the_work():
    with open_executor(max_useful=1) as one:
        assert one.workers == 1
    with pytest.raises(ExecutorError, match="--jobs and --scheduler: choose one"):
        open_executor(jobs=2, scheduler="tcp://127.0.0.1:8786")


def test_a_malformed_scheduler_address_is_one_line():
    with pytest.raises(ExecutorError) as err:
        DaskExecutor("127.0.0.1 8786")
    assert str(err.value) == ("--scheduler 127.0.0.1 8786: not a Dask scheduler address "
                              "(expected tcp://HOST:PORT, e.g. tcp://10.0.0.5:8786)")


def test_a_scheduler_that_does_not_answer_is_one_line():
    pytest.importorskip("distributed")
    with pytest.raises(ExecutorError) as err:
        DaskExecutor("tcp://127.0.0.1:9", timeout_s=0.5)  # the discard port: nothing there
    text = str(err.value)
    assert text.startswith("--scheduler tcp://127.0.0.1:9: no Dask scheduler answered "
                           "within 0.5 s")
    assert text.endswith("start one with `dask scheduler` and workers with `dask worker "
                         "ADDRESS`")
    assert "\n" not in text


def test_without_the_cluster_extra_the_command_says_how_to_install_it(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed fails
    spec = tmp_path / "s.toml"
    spec.write_text("[run]\nhops = 3\n")
    for args in (["sweep", str(spec), "-o", str(tmp_path / "o")],
                 ["replay", "logs/sample.mcap"]):
        res = CliRunner().invoke(cli, [*args, "--scheduler", "tcp://127.0.0.1:8786"])
        assert res.exit_code == 2
        assert res.stderr.strip().splitlines()[-1] == (
            "Error: --scheduler needs Dask's distributed client, which is not installed: "
            "pip install 'hopper-rt[cluster]'")


def test_a_sim_run_without_a_log_is_the_same_run_and_writes_nothing(tmp_path):
    cfg = load_config()
    logged = execute(cfg, RunOptions(driver="sim", fast=True, hops=6, seed=4,
                                     log_path=tmp_path / "a.mcap", print_hops=False))
    before = set(tmp_path.iterdir())
    bare = execute(cfg, RunOptions(driver="sim", fast=True, hops=6, seed=4,
                                   print_hops=False, log=False))
    assert set(tmp_path.iterdir()) == before and bare.log_path == ""
    assert bare.ticks == logged.ticks
    assert bare.tracking == logged.tracking  # the same hops, bit for bit
    assert [h.v_c for h in bare.loop.hop_records] == [h.v_c for h in logged.loop.hop_records]


def test_only_the_sim_may_run_without_a_log():
    with pytest.raises(LogError, match="a run without a log is for the sim only"):
        execute(load_config(), RunOptions(driver="serial", fast=False, hops=1, log=False,
                                          driver_options={"port": "loop://"}))


def test_a_lockstep_run_works_in_a_worker_thread_and_a_real_time_run_refuses():
    results = {}

    def work(name, fast):
        try:
            results[name] = execute(load_config(), RunOptions(
                driver="sim", fast=fast, hops=4, seed=1, print_hops=False, log=False))
        except Exception as err:
            results[name] = err

    for name, fast in (("lockstep", True), ("realtime", False)):
        thread = threading.Thread(target=work, args=(name, fast))
        thread.start()
        thread.join()
    assert results["lockstep"].fault is None and results["lockstep"].hops >= 4
    realtime = results["realtime"]  # refused before the first tick
    assert isinstance(realtime, RuntimeError)
    assert str(realtime) == ("a real-time run must be in the main thread: its stop signals "
                             "and tick watchdog are signal handlers")


def test_a_local_pool_whose_worker_died_is_rebuilt_for_the_tasks_still_to_come():
    """Issue 25: `kill -9` of a sweep worker gave one "its worker died" row, then an
    uncaught BrokenProcessPool from the next submit, and no row for the points not sent."""
    import math

    ex = LocalExecutor(2)
    try:
        dead = ex.submit(os._exit, 9)  # the worker process ends at once
        with pytest.raises(Exception) as err:
            dead.result(timeout=120)
        assert worker_died(err.value)
        assert ex.submit(math.sqrt, 4.0).result(timeout=120) == 2.0
    finally:
        ex.close()


def _listener(answer: bytes | None):
    """A local TCP server that accepts and sends ``answer`` (None: says nothing); its
    address and a stop function."""
    import socket

    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(8)
    held, stop = [], threading.Event()

    def serve() -> None:
        server.settimeout(0.2)
        while not stop.is_set():
            try:
                conn, _ = server.accept()
            except OSError:
                continue
            held.append(conn)
            if answer is not None:
                with contextlib.suppress(OSError):
                    conn.sendall(answer)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()

    def close() -> None:
        stop.set()
        thread.join()
        for conn in held:
            conn.close()
        server.close()

    return f"tcp://127.0.0.1:{server.getsockname()[1]}", close


@pytest.mark.parametrize("answer, match", [
    (None, "no Dask scheduler answered within 1 s"),
    (bytes(range(256)) * 64, "not a Dask scheduler|no Dask scheduler answered"),
])
def test_a_scheduler_address_that_never_speaks_or_speaks_garbage_is_one_line(answer, match):
    """Issue 25: a listener that never speaks hung `--scheduler` for more than 200 s; one
    that answered random bytes gave a ValueError traceback after 22 s."""
    address, close = _listener(answer)
    try:
        with pytest.raises(ExecutorError, match=match) as err:
            DaskExecutor(address, timeout_s=1.0)
        assert "\n" not in str(err.value) and address in str(err.value)
    finally:
        close()
