"""Stop signals sent to a command's whole process group (issue 25, case 12).

Ctrl-C and a closed terminal's SIGHUP reach every process of the group: the command, its
log writer, its local workers and multiprocessing's resource tracker. Each must end in
one line and the right status, whenever it comes, and leave no process behind.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from hopper_rt.executor import LocalExecutor
from hopper_rt.mcaplog import log_info


def _group(*args: str, cwd: Path) -> subprocess.Popen:
    """``hopper-rt ARGS`` in a process group of its own (the group a terminal has)."""
    return subprocess.Popen([sys.executable, "-m", "hopper_rt", *args], cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def test_sighup_to_a_runs_process_group_is_one_line_and_129(tmp_path):
    """Before: the resource tracker (in the group) died of the SIGHUP; unlinking the ring
    relaunched it ("UserWarning: resource_tracker: process died unexpectedly") and the
    new one raised "KeyError: '/hopper-rt-ring-...'" with a traceback."""
    log = tmp_path / "r.mcap"
    proc = _group("run", "--fast", "--duration", "3600", "--log", str(log), cwd=tmp_path)
    proc.stdout.readline()  # the header
    proc.stdout.readline()  # the table's header: the loop runs
    os.killpg(proc.pid, signal.SIGHUP)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 129, err
    (line,) = err.strip().splitlines()
    assert line.startswith("hopper-rt: stopped by SIGHUP") and "valves nulled" in line
    assert log_info(log).complete


def test_sigterm_outside_a_run_is_one_line_and_143(tmp_path):
    """Before: SIGTERM (or SIGHUP) outside a run's loop ended the process at once, with
    no word, its local workers left to the pool's fate."""
    spec = tmp_path / "s.toml"
    spec.write_text('[sweep]\nseeds = [1, 2, 3]\nlog = false\n[run]\nhops = 200\n'
                    '[grid]\n"controller.hop.kp_v_per_s" = [20.0, 30.0]\n')
    proc = _group("sweep", str(spec), "--jobs", "2", "-o", str(tmp_path / "out"),
                  cwd=tmp_path)
    first = proc.stderr.readline()  # "sweep s.toml: 6 points on 2 local processes; ..."
    assert first.startswith(f"sweep {spec}: 6 points"), first
    os.killpg(proc.pid, signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert err.strip().splitlines() == ["hopper-rt sweep: stopped by SIGTERM"], err


def _slow_start(pid_file: str) -> None:
    """A worker initializer as slow as a first import of the sim (and which says when
    it has begun)."""
    Path(pid_file).write_text(str(os.getpid()))
    time.sleep(1.5)


def test_a_signal_to_a_worker_while_it_starts_is_held_and_ends_its_tasks(tmp_path, capfd):
    """Before: a group SIGINT while a calibration's worker imported was "Process
    SpawnProcess-1: Traceback ... KeyboardInterrupt" (here: "Exception in initializer"
    and a broken pool). Now the signal waits for the worker's handlers, and the tasks it
    is handed end at once, each with the signal's name."""
    import functools

    pid_file = tmp_path / "worker.pid"
    pool = LocalExecutor(2, functools.partial(_slow_start, str(pid_file)))
    try:
        future = pool.submit(time.sleep, 10.0)  # (long enough for a late signal to end)
        deadline = time.monotonic() + 60  # a guard: the worker never started
        while not (pid_file.exists() and pid_file.read_text()):
            assert time.monotonic() < deadline
            time.sleep(0.01)
        worker = int(pid_file.read_text())
        os.kill(worker, signal.SIGINT)  # inside its initializer
        # (Held to the end of its start, the signal ends the task before it begins; one a
        # paused machine delivered later ends it as it runs.)
        with pytest.raises(KeyboardInterrupt, match="stopped by SIGINT"):
            future.result(timeout=60)  # (its pool's only worker so far)
    finally:
        pool.close()
    assert "Traceback" not in capfd.readouterr().err


def test_a_pools_idle_workers_end_when_their_parent_is_killed(tmp_path):
    """Before: a local pool's idle workers waited on their queue for ever once their
    parent was gone (SIGKILL): a SIGHUP that ended the parent at once left them running."""
    pids = tmp_path / "pids"
    script = textwrap.dedent(f"""
        import os, signal
        from hopper_rt.executor import LocalExecutor
        if __name__ == "__main__":
            pool = LocalExecutor(2)
            workers = {{pool.submit(os.getpid).result() for _ in range(8)}}
            open({str(pids)!r}, "w").write(" ".join(map(str, pool._pool._processes)))
            os.kill(os.getpid(), signal.SIGKILL)
    """)
    (tmp_path / "parent.py").write_text(script)
    subprocess.run([sys.executable, str(tmp_path / "parent.py")], timeout=120, check=False)
    workers = [int(p) for p in pids.read_text().split()]
    assert workers  # (a pool starts a worker when none is idle)
    deadline = time.monotonic() + 30  # ORPHAN_CHECK_S is 1 s
    while any(_alive(p) for p in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not [p for p in workers if _alive(p)]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as f:  # a zombie (not yet reaped by init) is gone too
        return f.read().split(")")[-1].split()[0] != "Z"


@pytest.mark.parametrize("sig, status, words", [
    (signal.SIGINT, 130, r"(interrupted|stopped by SIGINT)"),
    (signal.SIGHUP, 129, r"stopped by SIGHUP")])
def test_a_calibration_stopped_as_its_workers_start_is_one_line(tmp_path, sig, status,
                                                                 words):
    """Before: "Process SpawnProcess-1: Traceback ... KeyboardInterrupt" (SIGINT) or the
    resource tracker's warning and KeyError tracebacks (SIGHUP) before the last line."""
    proc = _group("calibrate", "--driver", "sim", "--jobs", "2", "-o",
                  str(tmp_path / "cal.toml"), cwd=tmp_path)
    first = proc.stderr.readline()  # "calibrate: driver sim ...": the workers start now
    assert first.startswith("calibrate: driver sim"), first
    os.killpg(proc.pid, sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == status, err
    (line,) = err.strip().splitlines()  # (the point's loop, or the main process, says it)
    assert re.fullmatch(rf"hopper-rt: calibration (stopped: )?{words}( inside a backend "
                        r"call)?; valves nulled and disarmed", line), line
    assert not (tmp_path / "cal.toml").exists()


def _stop_myself(signum: int) -> None:
    """A task a stop signal reaches while it runs (sent by itself: no timing)."""
    os.kill(os.getpid(), signum)
    time.sleep(10.0)  # the handler ends the task long before


def test_a_worker_s_stop_reaches_its_parent_with_its_signal():
    """Before: a worker's task stopped by SIGTERM came back as a bare KeyboardInterrupt
    (exit status 130, "interrupted"), and calibration kept handlers of its own to carry
    the signal; now every command's workers hand back Stopped with its signal."""
    import pickle

    from hopper_rt.held_signals import Stopped, interrupted_status

    assert pickle.loads(pickle.dumps(Stopped(signal.SIGTERM))).exit_status == 143
    pool = LocalExecutor(2)  # spawned workers (one job would run in this process)
    try:
        with pytest.raises(Stopped) as caught:
            pool.submit(_stop_myself, signal.SIGTERM).result(timeout=60)
    finally:
        pool.close()
    assert interrupted_status(caught.value) == (143, "stopped by SIGTERM")
