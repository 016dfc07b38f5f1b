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
    periods: HopByHop | None = None
    sim_name: str = "the sim"

    def lines(self) -> list[str]:
        def ms(x: float) -> str:
            return f"{x * 1e3:.1f} ms" if math.isfinite(x) else "n/a"

        r, n = self.recorded, self.rerun
        out = [
            f"{self.log}: closed-loop what-if on {self.sim_name} (same demands, seed and "
            "scenario)",
            f"  {'':<22}{'recorded':>12}{'on the sim':>12}",
            f"  {'hops scored':<22}{r.hops:>12}{n.hops:>12}",
            f"  {'RMS period error':<22}{ms(r.rms_error_s):>12}{ms(n.rms_error_s):>12}",
            f"  {'  non-saturated':<22}{ms(r.rms_error_unsaturated_s):>12}"
            f"{ms(n.rms_error_unsaturated_s):>12}",
            f"  {'max period error':<22}{ms(r.max_error_s):>12}{ms(n.max_error_s):>12}",
            f"  {'saturated hops':<22}{r.saturated_hops:>12}{n.saturated_hops:>12}",
        ]
        p = self.periods
        if p is not None and p.hops:
            out.append(f"  hop by hop, the re-run's periods against the recorded ones over "
                       f"{p.hops} hops: RMS {ms(p.rms_s)}, max {ms(p.max_s)}, mean "
                       f"{p.mean_s * 1e3:+.1f} ms, {p.large} off by more than "
                       f"{LARGE_DIFFERENCE_S * 1e3:.1f} ms")
        if self.fault:
            out.append(f"  the re-run ended in a fault: {self.fault}")
        return out

    def as_dict(self) -> dict:
        def d(t: TrackingStats) -> dict:
            return {"hops": t.hops, "rms_error_s": _num(t.rms_error_s),
                    "rms_error_unsaturated_s": _num(t.rms_error_unsaturated_s),
                    "max_error_s": _num(t.max_error_s), "saturated_hops": t.saturated_hops}

        p = self.periods
        return {"log": self.log, "recorded": d(self.recorded), "sim": d(self.rerun),
                "sim_name": self.sim_name, "sim_log": self.rerun_log, "fault": self.fault,
                "hop_by_hop": None if p is None else {
                    "hops": p.hops, "rms_period_difference_s": _num(p.rms_s),
                    "max_period_difference_s": _num(p.max_s),
                    "mean_period_difference_s": _num(p.mean_s),
                    "hops_off_by_more_than_3_5_ms": p.large}}


@dataclass(frozen=True)
class HopByHop:
    """The re-run's hop periods against the recorded ones, hop for hop (the same hop
    index), over the hops the scorecard scores (s)."""

    hops: int
    rms_s: float
    max_s: float
    mean_s: float
    #: Hops whose periods differ by more than :data:`LARGE_DIFFERENCE_S`. A touchdown the
    #: detector saw on the impact's second rise in one run and its first peak in the other
    #: is such a hop (4-6 ms, undone by the next: docs/identify.md, "How well it works").
    large: int = 0


#: A hop-by-hop difference counted apart in :attr:`HopByHop.large`, s: more than 3 ticks of
#: the 1 kHz loop (half a tick above, as the periods are whole ticks up to float noise).
LARGE_DIFFERENCE_S = 3.5e-3


def hop_by_hop(recorded: list[HopRecord], rerun: list[HopRecord],
               skip: int = 5) -> HopByHop:
    """Pair the records by hop index; the periods from hop ``skip`` on (the scorecard's
    start), wherever both runs closed that hop."""
    theirs = {h.hop: h.period_s for h in rerun if math.isfinite(h.period_s)}
    diffs = [theirs[h.hop] - h.period_s for h in recorded
             if h.hop >= skip and h.hop in theirs and math.isfinite(h.period_s)]
    if not diffs:
        return HopByHop(0, math.nan, math.nan, math.nan)
    rms = math.sqrt(math.fsum(d * d for d in diffs) / len(diffs))
    return HopByHop(len(diffs), rms, max(abs(d) for d in diffs),
                    math.fsum(diffs) / len(diffs),
                    sum(1 for d in diffs if abs(d) > LARGE_DIFFERENCE_S))


def sim_name(config_override) -> str:
    """How the report names the sim it re-ran on: a twin by what its header says."""
    if config_override is None:
        return "the sim"
    try:
        with open(config_override, encoding="utf-8") as fh:
            first = fh.readline(400).strip()
    except (OSError, UnicodeDecodeError):
        first = ""
    if first.startswith("# A sim twin of the rig that recorded"):
        return f"the twin {os.fspath(config_override)} ({first[2:]})"
    return f"the sim with {os.fspath(config_override)}"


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
    recorded_hops = _recorded_hops(log.path)
    recorded = tracking(recorded_hops)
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
        periods = hop_by_hop(recorded_hops, _recorded_hops(str(target)))
    return WhatIfReport(log.path, recorded, summary.tracking,
                        str(out_log) if out_log is not None else None, summary.fault,
                        periods, sim_name(config_override))
