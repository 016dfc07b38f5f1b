"""Closed-loop what-if: re-run a log's demands and scenario on the sim with a new config.

Replay proper (:mod:`replay.engine`) is open loop: the recorded sensor data decide what
the controller sees. Here the log's run is done again instead: the same demand schedule,
seed, scenario events, start ground and belt speed, for as many hops (or as long) as the
recorded run, on the sim in lockstep, with the recorded config plus the override. The
report sets the recorded run's period errors beside the new run's.
"""

from __future__ import annotations

import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

from hopper_rt.mcaplog import read_messages
from hopper_rt.mcaplog.decode import record_from_json
from hopper_rt.metrics import TrackingStats, tracking
from hopper_rt.records import HopRecord
from replay.log import open_run_log, run_value


@dataclass(frozen=True)
class WhatIfReport:
    """The recorded run against its re-run on the sim (period errors, s)."""

    log: str
    recorded: TrackingStats
    rerun: TrackingStats
    rerun_log: str | None
    fault: str | None

    def lines(self) -> list[str]:
        def ms(x: float) -> str:
            return f"{x * 1e3:.1f} ms" if math.isfinite(x) else "n/a"

        r, n = self.recorded, self.rerun
        out = [
            f"{self.log}: closed-loop what-if on the sim (same demands, seed and scenario)",
            f"  {'':<22}{'recorded':>12}{'on the sim':>12}",
            f"  {'hops scored':<22}{r.hops:>12}{n.hops:>12}",
            f"  {'RMS period error':<22}{ms(r.rms_error_s):>12}{ms(n.rms_error_s):>12}",
            f"  {'  non-saturated':<22}{ms(r.rms_error_unsaturated_s):>12}"
            f"{ms(n.rms_error_unsaturated_s):>12}",
            f"  {'max period error':<22}{ms(r.max_error_s):>12}{ms(n.max_error_s):>12}",
            f"  {'saturated hops':<22}{r.saturated_hops:>12}{n.saturated_hops:>12}",
        ]
        if self.fault:
            out.append(f"  the re-run ended in a fault: {self.fault}")
        return out

    def as_dict(self) -> dict:
        def d(t: TrackingStats) -> dict:
            return {"hops": t.hops, "rms_error_s": _num(t.rms_error_s),
                    "rms_error_unsaturated_s": _num(t.rms_error_unsaturated_s),
                    "max_error_s": _num(t.max_error_s), "saturated_hops": t.saturated_hops}

        return {"log": self.log, "recorded": d(self.recorded), "sim": d(self.rerun),
                "sim_log": self.rerun_log, "fault": self.fault}


def _num(x: float) -> float | None:
    return x if math.isfinite(x) else None


def _recorded_hops(path: str) -> list[HopRecord]:
    return [record_from_json(HopRecord, msg, f"{path}: /hop message {i}")
            for i, (_, _, msg) in enumerate(read_messages(path, ["/hop"]))]


def whatif_on_sim(path: str | os.PathLike, config_override=None, calibration=None,
                  out_log: str | os.PathLike | None = None) -> WhatIfReport:
    """Re-run the log's run on the sim with the override (see the module docstring)."""
    from hopper_rt.run import RunOptions, execute

    log = open_run_log(path, config_override, calibration)
    meta = log.run
    recorded = tracking(_recorded_hops(log.path))
    with tempfile.TemporaryDirectory() as tmp:
        target = Path(out_log) if out_log is not None else Path(tmp) / "whatif.mcap"
        # Every value as open_run_log checked it; the demand is the schedule the log
        # carries, never a path its metadata names.
        opts = RunOptions(
            driver="sim", fast=True, print_hops=False, log_path=target,
            hops=run_value(meta, "hops"), duration_s=run_value(meta, "duration_s"),
            demand=meta.get("demand") or None, schedule=log.demand,
            ground=meta.get("ground") or None, treadmill_speed_m_s=log.belt_speed_m_s,
            seed=run_value(meta, "seed", log.config.run.seed), events=log.events,
        )
        summary = execute(log.config, opts)
    return WhatIfReport(log.path, recorded, summary.tracking,
                        str(out_log) if out_log is not None else None, summary.fault)
