"""``hopper-rt bench loop``: the real-time loop's timing against a bare loop.

Runs ``hopper-rt run --driver sim`` in real time at the configured rate (default 1 kHz)
for ``BENCH_LOOP_S`` seconds with everything on (sim, controller, logging), keeping every
tick's lateness (start after its deadline) and compute time; then, in the same process,
a bare loop with the same sleep-then-spin wait and no work, for the same time; then the
run again with ``--live`` and a slow viewer attached (another process that subscribes to
every channel and reads a frame every 10 ms). Reports p50/p99/max of each, the ratio of the
p99 latenesses (ours / bare) and of the live run's p99 over ours (the live view's cost to
the loop: the aim is at most 1.5).
"""

from __future__ import annotations

import os
import statistics
import tempfile
import time
from pathlib import Path

from hopper_rt.bench import BenchResult
from hopper_rt.loop import _wait_until
from hopper_rt.realtime import request_realtime

BENCH_LOOP_S = float(os.environ.get("HOPPER_BENCH_LOOP_S", "60"))


def _pct(values: list[int]) -> dict[str, float]:
    q = statistics.quantiles(values, n=100, method="inclusive")
    return {"p50_us": q[49] / 1e3, "p99_us": q[98] / 1e3, "max_us": max(values) / 1e3}


def bare_loop(period_ns: int, spin_ns: int, ticks: int) -> list[int]:
    """Latenesses (ns) of a loop that only waits for its deadlines, re-aligning them after
    a tick that started a whole period late, as the real loop does after an overrun."""
    clock = time.perf_counter_ns
    late = []
    deadline = clock() + period_ns
    for _ in range(ticks):
        _wait_until(deadline, spin_ns, clock)
        now = clock()
        late.append(now - deadline)
        deadline += period_ns
        if now > deadline:
            deadline = now + period_ns
    return late


def bench_loop(repeat: int) -> BenchResult:
    """See the module docstring (``repeat`` is not used: one long run of each)."""
    from hopper_rt.config import load_config
    from hopper_rt.run import RunOptions, execute

    cfg = load_config()
    # The same scheduling for the bare loop and ours: ask for it before either runs.
    request_realtime(cfg.loop)
    period = round(1e9 / cfg.loop.rate_hz)
    spin = round(cfg.loop.spin_s * 1e9)
    half = round(BENCH_LOOP_S * cfg.loop.rate_hz / 2)
    # The bare loop runs half before and half after ours, so both see the same machine.
    bare = bare_loop(period, spin, half)
    with tempfile.TemporaryDirectory() as tmp:
        summary = execute(cfg, RunOptions(
            driver="sim", duration_s=BENCH_LOOP_S, log_path=Path(tmp) / "bench.mcap",
            print_hops=False, keep_timings=True))
    loop = summary.loop
    bare += bare_loop(period, spin, half)
    live = _live_run(cfg)
    ours_late, ours_compute, bare_late = (_pct(list(loop.lateness_ns)),
                                          _pct(list(loop.compute_ns)), _pct(bare))
    figures = {f"lateness_{k}": v for k, v in ours_late.items()}
    figures |= {f"compute_{k}": v for k, v in ours_compute.items()}
    figures |= {f"bare_lateness_{k}": v for k, v in bare_late.items()}
    figures["p99_lateness_ratio"] = ours_late["p99_us"] / bare_late["p99_us"]
    figures["overruns"] = float(loop.overruns)
    figures["ticks"] = float(loop.ticks)
    figures["hops"] = float(summary.hops)
    live_notes = []
    if isinstance(live, str):
        live_notes.append(f"--live not measured: {live}")
    else:
        live_summary, frames = live
        live_late = _pct(list(live_summary.loop.lateness_ns))
        figures |= {f"live_lateness_{k}": v for k, v in live_late.items()}
        figures["live_p99_lateness_ratio"] = live_late["p99_us"] / ours_late["p99_us"]
        figures["live_overruns"] = float(live_summary.loop.overruns)
        figures["live_viewer_frames"] = float(frames)
        live_notes.append(
            "live: the same run with --live and a slow viewer in another process "
            "(hopper_rt/bench/slow_viewer.py: subscribed to every channel, reads a frame "
            "every 10 ms); live_p99_lateness_ratio = its p99 lateness over the run without"
            + (f"; fault: {live_summary.fault}" if live_summary.fault else ""))
    return BenchResult(
        name="loop",
        figures=figures,
        notes=[
            f"{BENCH_LOOP_S:g} s real time at {cfg.loop.rate_hz:g} Hz: sim, controller, MCAP "
            "logging; lateness = start of a tick's work after its deadline",
            "bare: the same sleep-then-spin wait, no work, as many ticks, same process, half "
            "before and half after ours",
            "real-time privileges: " + ("; ".join(loop.warnings) if loop.warnings
                                        else "SCHED_FIFO and mlockall granted"),
            f"fault: {summary.fault}" if summary.fault else "ran to the end",
            *live_notes,
        ],
    )


def _live_run(cfg):
    """The benchmark's run again with ``--live`` and a slow viewer attached; (summary,
    frames the viewer read), or why it could not be measured."""
    import importlib.util
    import subprocess
    import sys

    from hopper_rt.run import RunOptions, execute

    if importlib.util.find_spec("websockets") is None:
        return "the slow viewer needs `websockets` (pip install '.[test]')"
    viewers: list[subprocess.Popen] = []

    def attach(text: str) -> None:  # called with the URL once the server listens
        viewers.append(subprocess.Popen(
            [sys.executable, "-m", "hopper_rt.bench.slow_viewer", text.split()[2]],
            stdout=subprocess.PIPE, text=True))

    with tempfile.TemporaryDirectory() as tmp:
        summary = execute(cfg, RunOptions(
            driver="sim", duration_s=BENCH_LOOP_S, log_path=Path(tmp) / "live.mcap",
            print_hops=False, keep_timings=True, live=("127.0.0.1", 0), say=attach))
    frames = 0
    for viewer in viewers:
        out, _ = viewer.communicate(timeout=60)
        frames += int(out.split()[-1]) if out.split() else 0
    return summary, frames


__all__ = ["bare_loop", "bench_loop", "request_realtime"]
