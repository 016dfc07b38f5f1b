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
    rms_error_unconstrained_s : float
        Over the scored hops whose command neither saturated nor was chosen by the model
        law's preview to prepare the next hop (a prepared hop misses its own demand on
        purpose, as a saturated one cannot help missing it).
    saturated_hops, prepared_hops : int
        Scored hops launched by a saturated, and by a prepared, stance command.
    steps, steps_within_one_hop : int
        Demand changes among the scored hops, and those the first hop at the new demand
        already met within ``step_tolerance_s``.
    steps_within_two_hops : int
        Steps met by the first or the second hop at the new demand.
    steps_infeasible : int
        Steps the law judged it could not meet in one hop from the touchdown speed they
        would start at: the hop before was prepared for them, or the first hop's command
        was judged out of reach (``HopRecord.reachable``; the paper law: it saturated).
    steps_feasible_within_one_hop : int
        Of the other steps, those met within one hop.
    steps_prepared, steps_prepared_met : int
        Steps the preview prepared the hop before for, and of them those met in one hop.
    """

    hops: int
    rms_error_s: float
    max_error_s: float
    rms_error_unsaturated_s: float
    max_error_unsaturated_s: float
    saturated_hops: int
    steps: int
    steps_within_one_hop: int
    rms_error_unconstrained_s: float = math.nan
    prepared_hops: int = 0
    steps_within_two_hops: int = 0
    steps_infeasible: int = 0
    steps_feasible_within_one_hop: int = 0
    steps_prepared: int = 0
    steps_prepared_met: int = 0

    @property
    def step_fraction(self) -> float:
        """Fraction of demand steps reached within one hop (NaN without steps)."""
        return self.steps_within_one_hop / self.steps if self.steps else math.nan

    @property
    def feasible_step_fraction(self) -> float:
        """Fraction of the steps judged feasible that were met within one hop."""
        feasible = self.steps - self.steps_infeasible
        return self.steps_feasible_within_one_hop / feasible if feasible else math.nan

    @property
    def two_hop_fraction(self) -> float:
        """Fraction of demand steps met within two hops (NaN without steps)."""
        return self.steps_within_two_hops / self.steps if self.steps else math.nan


def _rms(values: list[float]) -> float:
    return math.sqrt(sum(v * v for v in values) / len(values)) if values else math.nan


def tracking(hops: Sequence[HopRecord], skip: int = 5,
             step_tolerance_s: float = 0.010) -> TrackingStats:
    """Score hops ``skip`` onwards (hop ``k`` is scored by record ``k + 1``).

    A hop counts as saturated (prepared) when the command that launched it (the previous
    record's ``v_c``) saturated (was prepared). A step is a hop whose demand differs from
    the hop before's.
    """
    scored, unsat, free = [], [], []
    sat = prep = 0
    steps = {"all": 0, "one": 0, "two": 0, "infeasible": 0, "feasible_one": 0,
             "prepared": 0, "prepared_met": 0}
    for k, (prev, rec) in enumerate(itertools.pairwise(hops)):
        if prev.hop < skip or not math.isfinite(rec.period_s):
            continue
        error = abs(rec.error_s)
        scored.append(error)
        sat += prev.saturated
        prep += prev.prepared
        if not prev.saturated:
            unsat.append(error)
            if not prev.prepared:
                free.append(error)
        if k > 0 and hops[k - 1].next_demand_s != prev.next_demand_s:
            _score_step(steps, hops, k, error < step_tolerance_s, step_tolerance_s)
    return TrackingStats(
        hops=len(scored), rms_error_s=_rms(scored), max_error_s=max(scored, default=math.nan),
        rms_error_unsaturated_s=_rms(unsat), max_error_unsaturated_s=max(unsat, default=math.nan),
        saturated_hops=sat, steps=steps["all"], steps_within_one_hop=steps["one"],
        rms_error_unconstrained_s=_rms(free), prepared_hops=prep,
        steps_within_two_hops=steps["two"], steps_infeasible=steps["infeasible"],
        steps_feasible_within_one_hop=steps["feasible_one"], steps_prepared=steps["prepared"],
        steps_prepared_met=steps["prepared_met"],
    )


def _score_step(counts: dict, hops: Sequence[HopRecord], k: int, met: bool,
                tolerance_s: float) -> None:
    """Count the step that hop ``k`` (decided by ``hops[k]``) starts."""
    before, first = hops[k - 1], hops[k]
    second = hops[k + 2] if k + 2 < len(hops) else None  # closes hop k + 1
    met_second = (second is not None and first.next_demand_s == hops[k + 1].next_demand_s
                  and abs(second.error_s) < tolerance_s)
    infeasible = before.prepared or not first.reachable
    counts["all"] += 1
    counts["one"] += met
    counts["two"] += met or met_second
    counts["infeasible"] += infeasible
    counts["feasible_one"] += met and not infeasible
    counts["prepared"] += before.prepared
    counts["prepared_met"] += met and before.prepared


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
