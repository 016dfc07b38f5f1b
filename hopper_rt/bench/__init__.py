"""Benchmarks: ``hopper-rt bench NAME``.

Each benchmark measures its subject and, in the same run, a baseline workload, and
reports the ratio: machines here are shared and noisy, so ratios travel better than
seconds. A benchmark is a function returning a :class:`BenchResult`, registered by name
and imported lazily.
"""

from __future__ import annotations

import importlib
import math
import os
import platform
from dataclasses import dataclass, field

from hopper_rt.errors import HopperError

# name -> "module:function"
REGISTRY: dict[str, str] = {
    "calibration": "hopper_rt.bench.calibration:bench_calibration",
    "faults": "hopper_rt.bench.faults:bench_faults",
    "identify": "hopper_rt.bench.identify:bench_identify",
    "kill": "hopper_rt.bench.kill:bench_kill",
    "loop": "hopper_rt.bench.loop:bench_loop",
    "paper": "hopper_rt.bench.paper:bench_paper",
    "replay": "hopper_rt.bench.replay:bench_replay",
    "robustness": "hopper_rt.bench.robustness:bench_robustness",
    "serial": "hopper_rt.bench.serial:bench_serial",
    "sim": "hopper_rt.bench.sim:bench_sim",
    "sim-fidelity": "hopper_rt.bench.sim_fidelity:bench_sim_fidelity",
    "sweep": "hopper_rt.bench.sweep:bench_sweep",
    "tick": "hopper_rt.bench.tick:bench_tick",
    "touchdown": "hopper_rt.bench.touchdown:bench_touchdown",
    "tracking": "hopper_rt.bench.tracking:bench_tracking",
}

#: name -> what it measures, one line (``hopper-rt bench list``, ``bench --help``).
SUMMARIES: dict[str, str] = {
    "calibration": "calibrate --driver sim: its time, the fit's residual, what it buys",
    "faults": "the fault campaign against the board emulator: every fault ends safe",
    "identify": "the sim made a twin of four hidden rigs, checked on held-out logs",
    "kill": "how much a SIGKILLed run loses, and that its log recovers",
    "loop": "the real-time loop's timing against a bare loop",
    "paper": "how long the Section 3 studies of `hopper-rt paper` take",
    "replay": "replay speed of a 60 s log; memory of replay, log info and plot",
    "robustness": "every hop law on rigs that differ from the one it was tuned on",
    "serial": "60 hops over the serial link against --driver sim",
    "sim": "how much faster than real time the sim runs in lockstep",
    "sim-fidelity": "the sim against the paper's rig, fitted or validated",
    "sweep": "a 30-run sweep on one worker, two processes and a Dask cluster",
    "tick": "the controller's compute and the log writer's CPU per tick",
    "touchdown": "the declared touchdown against the sim's true contact, every rig variant",
    "tracking": "both hop laws against their demands on the sim, side by side",
}


@dataclass
class BenchResult:
    """What one benchmark measured.

    Attributes
    ----------
    name : str
        The benchmark's registry name.
    figures : dict
        Named measurements, each a number with its unit in the key (``*_s``, ``ratio``).
    notes : list of str
        What was measured, in words, for the report.
    table : list of dict, optional
        Rows of a report table (column name -> text), printed before the figures.
    """

    name: str
    figures: dict[str, float]
    notes: list[str] = field(default_factory=list)
    table: list[dict[str, str]] = field(default_factory=list)
    machine: dict[str, str] = field(default_factory=lambda: machine_info())


def machine_info() -> dict[str, str]:
    """The machine a result came from: CPU model, core count, Python and platform."""
    cpu = platform.processor() or "unknown"
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cores": str(os.cpu_count()),
        "python": platform.python_version(),
        "platform": platform.platform(),
    }


#: Where the benchmarks that fan out (tracking, robustness) run their runs: None for local
#: processes, or a Dask scheduler's address (``hopper-rt bench --scheduler``).
_scheduler: str | None = None


def fan_out(tasks: int):
    """The executor a fanning-out benchmark hands its ``tasks`` runs to (local processes,
    one per CPU, or the cluster ``bench --scheduler`` named)."""
    from hopper_rt.executor import open_executor

    return open_executor(scheduler=_scheduler, max_useful=tasks)


def instrument_row(i) -> dict[str, float]:
    """A run's :class:`~hopper_rt.instrument.InstrumentStats` as a row's fields."""
    return {"true_rms_error_s": i.rms_true_error_s, "lag_min_s": i.lag_min_s,
            "lag_max_s": i.lag_max_s, "on_time": i.on_time, "touchdowns": i.touchdowns,
            "missed": i.missed, "made_up": i.made_up}


def instrument_figures(rows: list[dict]) -> dict[str, float]:
    """The touchdown detector judged over runs (:func:`instrument_row` rows): the RMS on
    true contacts, the lag's extremes, the share on time, missed and made-up ones."""
    n = sum(r["touchdowns"] for r in rows)
    finite = [r["true_rms_error_s"] for r in rows if r["true_rms_error_s"] == r["true_rms_error_s"]]
    return {
        "true_rms_all_mean_ms": 1e3 * math.fsum(finite) / len(finite) if finite else math.nan,
        "lag_min_ms": 1e3 * min(r["lag_min_s"] for r in rows),
        "lag_max_ms": 1e3 * max(r["lag_max_s"] for r in rows),
        "touchdowns_on_time": math.fsum(r["on_time"] * r["touchdowns"] for r in rows) / n
        if n else math.nan,
        "touchdowns_missed": float(sum(r["missed"] for r in rows)),
        "touchdowns_made_up": float(sum(r["made_up"] for r in rows)),
    }


def model_losses(rows: list[dict], key: str) -> list[str]:
    """``NAME/SEED (model ms vs paper ms)`` of every run the model law lost to the paper
    law on the same ``rows[key]`` and seed: a higher RMS over all hops, or a fault."""
    paper = {(r[key], r["seed"]): r for r in rows if r["law"] == "paper"}
    out = []
    for r in rows:
        p = paper.get((r[key], r["seed"])) if r["law"] == "model" else None
        if p is not None and (r["fault"] or not r["rms_error_s"] <= p["rms_error_s"]):
            out.append(f"{r[key]}/{r['seed']} ({1e3 * r['rms_error_s']:.1f} vs "
                       f"{1e3 * p['rms_error_s']:.1f} ms{', faulted' if r['fault'] else ''})")
    return out


def run_benchmark(name: str, repeat: int, scheduler: str | None = None) -> BenchResult:
    """Run the benchmark called ``name`` (``repeat`` times; the best time counts); the
    ones that fan out send their runs to ``scheduler`` when given (a Dask cluster)."""
    global _scheduler
    if name not in REGISTRY:
        known = ", ".join(sorted(REGISTRY))
        raise HopperError(f"unknown benchmark {name!r}; known: {known}")
    module, func = REGISTRY[name].split(":")
    _scheduler = scheduler
    try:
        return getattr(importlib.import_module(module), func)(repeat)
    finally:
        _scheduler = None
