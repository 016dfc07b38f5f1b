"""``hopper-rt bench tick``: the controller's compute per tick without a sim, and the log
writer's CPU per tick.

1. Controller: a 60 s lockstep sim log is recorded, its 60 000 raw samples are loaded,
   and a fresh :class:`~hopper_rt.control.controller.HopperController` steps through them (the
   serial path's work: no sim in the loop), each step timed with ``perf_counter_ns``:
   p50, p99 and max. Baseline in the same run: the estimator alone (scaling and
   :class:`~hopper_rt.control.estimator.StateEstimator`), the floor of any tick. The touchdown
   ticks alone (``touchdown_*``: the hop law's once-a-hop work, the model law's update,
   solve and preview) are the law's cost per hop, against the plain tick's p50. Both hop
   laws step the same samples (``model_*``, ``paper_*``): p50, p99, p99.9 and max.
2. Writer: the CPU time (user + system) of the log writer's process from the file's
   start to its end, per tick (the process measures itself: ``time.process_time``, its
   start-up imports left out; ``RunSummary.writer_cpu_s``). Baseline: ``orjson.dumps``
   of the tick's ``/sensors/raw``, ``/state`` and ``/command`` records (dicts built
   beforehand) in this process, the encoding it cannot avoid.
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np

from hopper_rt.bench import BenchResult

DURATION_S = 60.0
LAWS = ("model", "paper")


def _percentiles(ns: list[int]) -> dict[str, float]:
    a = np.asarray(ns, dtype=float) / 1e3
    return {"p50_us": float(np.percentile(a, 50)), "p99_us": float(np.percentile(a, 99)),
            "p99_9_us": float(np.percentile(a, 99.9)), "max_us": float(a.max()),
            "mean_us": float(a.mean())}


def _controller(log, law: str | None = None):
    """A fresh controller for the log's run; ``law`` replaces its hop law."""
    from hopper_rt.config import with_overrides
    from hopper_rt.control.controller import HopperController

    cfg = log.config if law is None else with_overrides(log.config,
                                                        {"controller.hop.law": law})
    return HopperController(cfg, log.demand, belt_speed_m_s=log.belt_speed_m_s)


def _step_times(log, raws, law: str | None = None) -> list[int]:
    step = _controller(log, law).step
    clock = time.perf_counter_ns
    out = []
    for raw in raws:
        t0 = clock()
        step(raw)
        out.append(clock() - t0)
    return out


def _estimator_times(log, raws) -> list[int]:
    from drivers.scaling import Scaling
    from hopper_rt.control.estimator import StateEstimator

    cfg = log.config
    scale = Scaling(cfg.rig.scaling).scale
    est = StateEstimator(cfg.rig, cfg.estimator, 1.0 / cfg.loop.rate_hz,
                         cfg.rig.scaling.accel.g_m_s2)
    update = est.update
    clock = time.perf_counter_ns
    out = []
    for raw in raws:
        t0 = clock()
        update(scale(raw), 0)
        out.append(clock() - t0)
    return out


def _touchdown_ticks(log, raws, law: str | None = None) -> list[int]:
    """The indices of the ticks at which the controller decided a hop."""
    step = _controller(log, law).step
    return [i for i, raw in enumerate(raws) if step(raw).hop is not None]


def _encode_floor_s(log, raws) -> float:
    """orjson.dumps of one tick's /sensors/raw, /state and /command records, per tick."""
    import orjson

    c = _controller(log)
    records = [(dataclasses.asdict(raw), dataclasses.asdict(out.state),
                dataclasses.asdict(out.command_record))
               for raw, out in ((r, c.step(r)) for r in raws[:5000])]
    dumps = orjson.dumps
    start = time.perf_counter()
    for raw, state, command in records:
        dumps(raw)
        dumps(state)
        dumps(command)
    return (time.perf_counter() - start) / len(records)


def bench_tick(repeat: int) -> BenchResult:
    """See the module docstring (the best of ``repeat`` passes over the samples)."""
    from hopper_rt.config import load_config
    from hopper_rt.run import RunOptions, execute
    from replay.log import open_run_log

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "run.mcap"
        summary = execute(load_config(), RunOptions(
            driver="sim", fast=True, duration_s=DURATION_S, log_path=path,
            print_hops=False))
        writer_cpu_s = summary.writer_cpu_s
        log = open_run_log(path)
        raws = [tick.raw for tick in log.ticks()]
    floor = min((_estimator_times(log, raws) for _ in range(repeat)),
                key=lambda ns: np.percentile(ns, 99))
    figures = {f"estimator_{k}": v for k, v in _percentiles(floor).items()}
    for law in LAWS:
        # The same samples for both laws: the model law's run decided the touchdowns.
        steps = min((_step_times(log, raws, law) for _ in range(repeat)),
                    key=lambda ns: np.percentile(ns, 99.9))
        figures |= {f"{law}_controller_{k}": v for k, v in _percentiles(steps).items()}
        figures[f"{law}_controller_over_estimator_p50"] = (
            figures[f"{law}_controller_p50_us"] / figures["estimator_p50_us"])
        touchdowns = _touchdown_ticks(log, raws, law)
        figures |= {f"{law}_touchdown_{k}": v
                    for k, v in _percentiles([steps[i] for i in touchdowns]).items()}
        figures[f"{law}_touchdown_over_tick_p50"] = (figures[f"{law}_touchdown_p50_us"]
                                                     / figures[f"{law}_controller_p50_us"])
        figures[f"{law}_hops"] = float(len(touchdowns))
    ticks = summary.ticks
    figures["writer_cpu_us_per_tick"] = writer_cpu_s / ticks * 1e6
    figures["encode_floor_us_per_tick"] = _encode_floor_s(log, raws) * 1e6
    figures["writer_over_encode_floor"] = (figures["writer_cpu_us_per_tick"]
                                           / figures["encode_floor_us_per_tick"])
    figures["ticks"] = float(ticks)
    return BenchResult(
        name="tick",
        figures=figures,
        notes=[
            f"controller: HopperController.step over the {len(raws)} raw samples of a "
            f"{DURATION_S:g} s lockstep sim log (the model law's run), each step timed "
            "(no sim, no log), with each hop law; estimator: scaling + "
            "StateEstimator.update alone (baseline); touchdown: the ticks at which the hop "
            "law decided",
            "writer: CPU (user + system) of the log writer process from the file's start "
            "to its end, per tick; encode floor: orjson.dumps of the tick's /sensors/raw, "
            "/state and /command records in this process",
            f"best of {repeat} passes (by p99)",
        ],
    )
