"""What the fit minimises: the recorded against the simulated sensor signals and hop
events, each in units of its own scale, plus the priors.

Per segment of ``n`` ticks (after its first ``SETTLE_TICKS``) and per signal (hip and knee
encoders, string pot, accelerometer) the differences divided by the signal's scale and by
``sqrt(n)``, so a signal's share of a
segment is its RMS error in scales; then its two stances' centres and its period, each in
``EVENT_SCALE_S``. A segment the sim could not finish (unstable physics, no landing) costs
``MISSING`` scales at every entry it could not fill, so a candidate that loses a hop is
worse than any that keeps it, smoothly enough for the fit to step away.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hopper_rt.identify.recording import SIGNALS, Segment
from hopper_rt.identify.simulate import Simulated

#: Scale of each trace signal, in :data:`SIGNALS`'s order (rad, rad, rad, m/s^2): about
#: what one segment's start-state estimate leaves at the true parameters, x 5.
TRACE_SCALES = np.array([1.0e-3, 1.0e-3, 0.5e-3, 2.0])
#: Ticks at a segment's start left out of the trace residuals: where the chamber
#: pressures, started at zero net force, settle to what the valves make of them.
SETTLE_TICKS = 30
#: Scale of the hop events (touchdowns, period), s.
EVENT_SCALE_S = 1.0e-3
#: What an entry the sim could not fill costs, in scales.
MISSING = 50.0
#: The rows of a segment's block after its traces, and all the residual names.
EVENTS = ("stance_s", "next_stance_s", "period_s")
NAMES = (*SIGNALS, *EVENTS)


@dataclass(frozen=True)
class SignalErrors:
    """RMS error per signal over all segments, in the signal's unit (rad, m/s^2, s)."""

    rms: dict[str, float]


def segment_block(segment: Segment, sim: Simulated) -> np.ndarray:
    """One segment's residuals: its four traces, then its three events (scaled)."""
    kept = slice(SETTLE_TICKS, None)
    n = len(segment.measured) - SETTLE_TICKS
    diff = (sim.traces[kept] - segment.measured[kept]) / TRACE_SCALES / math.sqrt(n)
    diff[~np.isfinite(diff)] = MISSING / math.sqrt(n)
    rec0, rec1 = segment.stances_s
    sim0, sim1 = sim.stances_s
    events = np.array([sim0 - rec0, sim1 - rec1, (sim1 - sim0) - (rec1 - rec0)])
    events = events / EVENT_SCALE_S
    events[~np.isfinite(events)] = MISSING
    return np.concatenate((diff.T.ravel(), events))


def data_residuals(segments: list[Segment], sims: list[Simulated]) -> np.ndarray:
    return np.concatenate([segment_block(s, r) for s, r in zip(segments, sims, strict=True)])


def signal_errors(segments: list[Segment], sims: list[Simulated]) -> SignalErrors:
    """RMS error of each signal and event over the segments, in its own unit (a sim that
    lost a segment's landing leaves that event out)."""
    sq = {name: [] for name in NAMES}
    for seg, sim in zip(segments, sims, strict=True):
        d = sim.traces[SETTLE_TICKS:] - seg.measured[SETTLE_TICKS:]
        for j, name in enumerate(SIGNALS):
            col = d[:, j]
            sq[name].extend(col[np.isfinite(col)].tolist())
        (r0, r1), (s0, s1) = seg.stances_s, sim.stances_s
        for name, e in zip(EVENTS, (s0 - r0, s1 - r1, (s1 - s0) - (r1 - r0)), strict=True):
            if math.isfinite(e):
                sq[name].append(e)
    return SignalErrors({name: math.sqrt(float(np.mean(np.square(v)))) if v else math.nan
                         for name, v in sq.items()})
