"""``hopper-rt bench serial``: 60 hops over the serial link against ``--driver sim``.

The same seed and demands (``run.seed``, ``run.demand``), both in real time: first
``run --driver sim``, then ``run --driver serial`` against a free-running board emulator
(forked, on a pseudo-terminal) with the rig's default link limits
(``configs/serial.toml``). Reports both RMS period errors and their ratio, the link's
counters and the COMMAND round trip p50/p99 (sent -> first SAMPLE echoing it: the
board applies a COMMAND at its next tick, so up to one period of the round trip is the
board's sampling, not the link).

``HOPPER_BENCH_SERIAL_HOPS`` sets the hops (default 60).
"""

from __future__ import annotations

import multiprocessing
import os
import tempfile
import time
from pathlib import Path

from hopper_rt.bench import BenchResult
from hopper_rt.bench.faults import wait_for_link

HOPS = int(os.environ.get("HOPPER_BENCH_SERIAL_HOPS", "60"))


def _serve_child(cfg, link: Path, report: Path, stop) -> None:
    from drivers.serial.serve import serve

    serve(cfg, port_link=link, lockstep=False, report_path=report, stop=stop)


def _serial_run(cfg, folder: Path):
    from hopper_rt.run import RunOptions, execute

    ctx = multiprocessing.get_context("fork")
    link, report = folder / "board", folder / "report.json"
    stop = ctx.Event()
    board = ctx.Process(target=_serve_child, args=(cfg, link, report, stop))
    board.start()
    try:
        wait_for_link(link)
        return execute(cfg, RunOptions(driver="serial", hops=HOPS, log_path=folder / "s.mcap",
                                       print_hops=False, driver_options={"port": str(link)}))
    finally:
        time.sleep(0.05)
        stop.set()
        board.join(10.0)


def bench_serial(repeat: int) -> BenchResult:
    """One pair of runs (``repeat`` is ignored: each is a minute of real time)."""
    from hopper_rt.config import load_config
    from hopper_rt.run import RunOptions, execute

    cfg = load_config()
    with tempfile.TemporaryDirectory(prefix="hopper-serial-") as tmp:
        folder = Path(tmp)
        sim = execute(cfg, RunOptions(driver="sim", hops=HOPS, log_path=folder / "sim.mcap",
                                      print_hops=False))
        serial = _serial_run(cfg, folder)
    link = serial.link
    figures = {
        "hops": HOPS,
        "sim_rms_period_error_ms": sim.tracking.rms_error_s * 1e3,
        "serial_rms_period_error_ms": serial.tracking.rms_error_s * 1e3,
        "serial_over_sim_ratio": serial.tracking.rms_error_s / sim.tracking.rms_error_s,
        "sim_overruns": sim.overruns, "serial_overruns": serial.overruns,
        "samples": link["samples"], "bad_frames": link["dropped"], "crc_errors": link["bad_crc"],
        "lost_frames": link["lost"], "seq_gaps": link["seq_gaps"], "stale": link["stale"],
        "cmd_stale": link["cmd_stale"], "link_resets": link["link_resets"],
        "rtt_p50_us": link["rtt_p50_us"], "rtt_p99_us": link["rtt_p99_us"],
        "rtt_max_us": link["rtt_max_us"],
    }
    notes = [f"sim: {sim.hops} hops, fault {sim.fault!r}",
             f"serial: {serial.hops} hops, fault {serial.fault!r}",
             f"low latency: {link['low_latency']}"]
    return BenchResult("serial", figures, notes)
