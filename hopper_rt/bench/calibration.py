"""``hopper-rt bench calibration``: the sim's calibration, and what it buys.

1. ``hopper-rt calibrate --driver sim``: its wall time and the fit's worst period residual.
2. ``run --fast --hops 60 --demand random:0.38:0.57 --seed 1`` with Eq. 20's lookup (the
   baseline, in the same run) and with the sim's own calibration: RMS period errors.
3. On the treadmill at 0, 0.37 and 0.71 m/s, with the calibrated lookup and the same PI
   gains: RMS period error with the fitted speed offset and without it (as Figs. 15 and
   17), whether the leg kept hopping, and the foot's slip on the belt in stance (the 95th
   percentile of |foot contact speed - belt speed| while the foot carries over 50 N).
"""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from hopper_rt.bench import BenchResult

SPEEDS = (0.0, 0.37, 0.71)
TREADMILL_DEMAND = "random:0.42:0.52"


def _calibrate(tmp: str) -> tuple[Path, float]:
    out = Path(tmp) / "calibration.toml"
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "hopper_rt", "calibrate", "--driver", "sim",
                    "-o", str(out)], check=True, capture_output=True)
    return out, time.perf_counter() - start


def _run(cfg, tmp: str, name: str, **options):
    from hopper_rt.run import RunOptions, execute

    return execute(cfg, RunOptions(driver="sim", fast=True, print_hops=False, seed=1,
                                   log_path=Path(tmp) / f"{name}.mcap", **options))


def _without_offset(cfg):
    lk = dataclasses.replace(cfg.controller.lookup, speed_offset_v=0.0,
                             speed_offset_v_per_m_s=0.0)
    return dataclasses.replace(cfg, controller=dataclasses.replace(cfg.controller, lookup=lk))


def _slip_p95(log: Path, belt: float) -> float:
    from hopper_rt.mcaplog import read_messages

    slip = [abs(m["foot_speed_x_m_s"] - belt) for _, _, m in read_messages(log, ["/sim/truth"])
            if m["foot_force_n"] > 50.0]
    return float(np.percentile(slip, 95)) if slip else math.nan


def bench_calibration(repeat: int) -> BenchResult:
    """See the module docstring (deterministic: ``repeat`` is not used)."""
    from hopper_rt.calibration.file import apply_calibration, read_calibration
    from hopper_rt.config import load_config

    base = load_config()
    figures: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        path, wall = _calibrate(tmp)
        meta = read_calibration(path)[1]
        cal = apply_calibration(base, path)
        figures["calibrate_wall_s"] = wall
        figures["fit_max_period_residual_ms"] = float(meta.get("max_period_residual_ms",
                                                               math.nan))
        for name, cfg in (("eq20", base), ("calibrated", cal)):
            t = _run(cfg, tmp, name, hops=60, demand="random:0.38:0.57").tracking
            figures[f"random_{name}_rms_error_ms"] = 1e3 * t.rms_error_s
            figures[f"random_{name}_rms_error_unsaturated_ms"] = 1e3 * t.rms_error_unsaturated_s
        for v in SPEEDS:
            for name, cfg in (("offset", cal), ("no_offset", _without_offset(cal))):
                run = _run(cfg, tmp, f"belt{v}{name}", hops=40, demand=TREADMILL_DEMAND,
                           treadmill_speed_m_s=v)
                key = f"belt_{v:g}_{name}"
                figures[f"{key}_rms_error_ms"] = 1e3 * run.tracking.rms_error_s
                figures[f"{key}_hops"] = float(run.hops)
                if name == "offset":
                    figures[f"belt_{v:g}_slip_p95_m_s"] = _slip_p95(Path(run.log_path), v)
    return BenchResult(
        name="calibration",
        figures=figures,
        notes=[
            "calibrate: hopper-rt calibrate --driver sim (2 worker processes)",
            "random_*: run --fast --hops 60 --demand random:0.38:0.57 --seed 1, RMS over "
            "hops 5..; eq20 = Eq. 20's lookup (the baseline), calibrated = the sim's own",
            f"belt_*: calibrated lookup, --demand {TREADMILL_DEMAND} --hops 40 at each belt "
            "speed, with the fitted speed offset and without it; *_hops = hops completed "
            "(40: the leg kept hopping); slip_p95 = 95th percentile of |foot contact speed "
            "- belt| in stance",
        ],
    )
