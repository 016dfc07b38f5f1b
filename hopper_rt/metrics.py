"""How well a run tracked its demands, from its hop records.

Hop ``n``'s record (made at touchdown ``n``) carries the period of the hop that just ended
and what was demanded of it, so every record after the first scores one hop.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

from hopper_rt.records import HopRecord


@dataclass(frozen=True)
class TrackingStats:
    """Period tracking over the scored hops (seconds unless named otherwise).

    Attributes
    ----------
    hops : int
        Hops scored (those with a measured period, from ``skip`` on).
    rms_error_s, max_error_s : float
        Over every scored hop.
    rms_error_unsaturated_s, max_error_unsaturated_s : float
        Over the scored hops whose stance command did not saturate.
    saturated_hops : int
        Scored hops launched by a saturated stance command.
    steps, steps_within_one_hop : int
        Demand changes among the scored hops, and those the first hop at the new demand
        already met within ``step_tolerance_s``.
    """

    hops: int
    rms_error_s: float
    max_error_s: float
    rms_error_unsaturated_s: float
    max_error_unsaturated_s: float
    saturated_hops: int
    steps: int
    steps_within_one_hop: int

    @property
    def step_fraction(self) -> float:
        """Fraction of demand steps reached within one hop (NaN without steps)."""
        return self.steps_within_one_hop / self.steps if self.steps else math.nan


def _rms(values: list[float]) -> float:
    return math.sqrt(sum(v * v for v in values) / len(values)) if values else math.nan


def tracking(hops: Sequence[HopRecord], skip: int = 5,
             step_tolerance_s: float = 0.010) -> TrackingStats:
    """Score hops ``skip`` onwards (hop ``k`` is scored by record ``k + 1``).

    A hop counts as saturated when the command that launched it (the previous record's
    ``v_c``) saturated.
    """
    scored, unsat, sat, steps, quick = [], [], 0, 0, 0
    for prev, rec in itertools.pairwise(hops):
        if prev.hop < skip or not math.isfinite(rec.period_s):
            continue
        error = abs(rec.error_s)
        scored.append(error)
        if prev.saturated:
            sat += 1
        else:
            unsat.append(error)
        if prev.hop > 0 and hops[prev.hop - 1].next_demand_s != prev.next_demand_s:
            steps += 1
            quick += error < step_tolerance_s
    return TrackingStats(
        hops=len(scored), rms_error_s=_rms(scored), max_error_s=max(scored, default=math.nan),
        rms_error_unsaturated_s=_rms(unsat), max_error_unsaturated_s=max(unsat, default=math.nan),
        saturated_hops=sat, steps=steps, steps_within_one_hop=quick,
    )


def hops_to_recover(hops: Sequence[HopRecord], change_hop: int, end_hop: int | None = None,
                    tolerance_s: float = 0.010, for_good: bool = True) -> int:
    """After a change that first acts on hop ``change_hop``: how many hops, counted from
    it, until the period error is back under ``tolerance_s``: for good (until ``end_hop``,
    the next change, or the end), or, with ``for_good=False``, the first time after it has
    left. 0: no hop of the window missed by that much."""
    misses = []
    for rec in hops:
        hop = rec.hop - 1  # the hop this record scores
        if hop < change_hop or (end_hop is not None and hop >= end_hop):
            continue
        if not (math.isfinite(rec.error_s) and abs(rec.error_s) < tolerance_s):
            misses.append(hop)
        elif misses and not for_good:
            break
    return misses[-1] - change_hop + 1 if misses else 0
