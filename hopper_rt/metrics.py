"""How well a run tracked its demands, from its hop records.

Hop ``n``'s record (made at touchdown ``n``) carries the period of the hop that just ended
and what was demanded of it, so every record after the first scores one hop.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from hopper_rt.records import HopRecord
from hopper_rt.yardstick import Yardstick


@dataclass(frozen=True)
class TrackingStats:
    """Period tracking over the scored hops (seconds unless named otherwise).

    Attributes
    ----------
    hops : int
        Hops scored (those with a measured period, from ``skip`` on).
    rms_error_s, max_error_s : float
        The headline: over every scored hop, against the demand asked (before the
        envelope clipped it, when the demand schedule is known).
    rms_error_unsaturated_s, max_error_unsaturated_s : float
        Secondary: over the scored hops whose stance command did not saturate (the law
        decides which those are).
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
    clipped_hops : int
        Scored hops whose demand the envelope clipped (scored against the demand asked).
    steps_reachable, steps_reachable_within_one_hop : int
        Steps the fixed yardstick (:class:`~hopper_rt.yardstick.Yardstick`, the same for
        every law) judges one hop can meet from the touchdown speed the step started
        at, and of them those met within one hop (0 when no yardstick was given).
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
    clipped_hops: int = 0
    steps_reachable: int = 0
    steps_reachable_within_one_hop: int = 0

    @property
    def reachable_step_fraction(self) -> float:
        """Fraction of the steps the yardstick judged reachable that were met within one
        hop (NaN without such steps)."""
        if not self.steps_reachable:
            return math.nan
        return self.steps_reachable_within_one_hop / self.steps_reachable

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


def tracking(hops: Sequence[HopRecord], skip: int = 5, step_tolerance_s: float = 0.010,
             asked: Callable[[int], float] | None = None,
             yardstick: Yardstick | None = None) -> TrackingStats:
    """Score hops ``skip`` onwards (hop ``k`` is scored by record ``k + 1``).

    ``asked(k)`` is the demand asked of hop ``k`` (the run's demand schedule); without it
    each hop is scored against the demand its record carries (clipped to the envelope).
    A hop counts as saturated (prepared) when the command that launched it (the previous
    record's ``v_c``) saturated (was prepared). A step is a hop whose demand differs from
    the hop before's; ``yardstick`` judges, for every law alike, whether it was reachable.
    """
    scored, unsat, free = [], [], []
    sat = prep = clipped = 0
    steps = {"all": 0, "one": 0, "two": 0, "infeasible": 0, "feasible_one": 0,
             "prepared": 0, "prepared_met": 0, "reachable": 0, "reachable_one": 0}
    demand_of = _demands(hops, asked)
    for k, (prev, rec) in enumerate(itertools.pairwise(hops)):
        if prev.hop < skip or not math.isfinite(rec.period_s):
            continue
        error = abs(_error(rec, demand_of[k], asked))
        scored.append(error)
        sat += prev.saturated
        prep += prev.prepared
        clipped += demand_of[k] != rec.demand_s
        if not prev.saturated:
            unsat.append(error)
            if not prev.prepared:
                free.append(error)
        if k > 0 and demand_of[k - 1] != demand_of[k]:
            _score_step(steps, hops, k, error < step_tolerance_s, step_tolerance_s,
                        demand_of, asked)
            if yardstick is not None and yardstick.reachable(demand_of[k],
                                                             prev.touchdown_speed_m_s):
                steps["reachable"] += 1
                steps["reachable_one"] += error < step_tolerance_s
    return TrackingStats(
        hops=len(scored), rms_error_s=_rms(scored), max_error_s=max(scored, default=math.nan),
        rms_error_unsaturated_s=_rms(unsat), max_error_unsaturated_s=max(unsat, default=math.nan),
        saturated_hops=sat, steps=steps["all"], steps_within_one_hop=steps["one"],
        rms_error_unconstrained_s=_rms(free), prepared_hops=prep,
        steps_within_two_hops=steps["two"], steps_infeasible=steps["infeasible"],
        steps_feasible_within_one_hop=steps["feasible_one"], steps_prepared=steps["prepared"],
        steps_prepared_met=steps["prepared_met"], clipped_hops=clipped,
        steps_reachable=steps["reachable"],
        steps_reachable_within_one_hop=steps["reachable_one"],
    )


def _demands(hops: Sequence[HopRecord], asked: Callable[[int], float] | None) -> list[float]:
    """The demand each record's hop was asked for (``hops[k]`` starts hop ``hops[k].hop``):
    the schedule's, or without it the (clipped) one the record launched."""
    if asked is None:
        return [r.next_demand_s for r in hops]
    return [float(asked(r.hop)) for r in hops]


def _error(rec: HopRecord, demand_s: float, asked) -> float:
    """The error of the hop ``rec`` closes: its own, or against the demand asked."""
    return rec.error_s if asked is None else demand_s - rec.period_s


def _score_step(counts: dict, hops: Sequence[HopRecord], k: int, met: bool,
                tolerance_s: float, demand_of: list[float], asked) -> None:
    """Count the step that hop ``k`` (decided by ``hops[k]``) starts."""
    before, first = hops[k - 1], hops[k]
    second = hops[k + 2] if k + 2 < len(hops) else None  # closes hop k + 1
    met_second = (second is not None and demand_of[k] == demand_of[k + 1]
                  and abs(_error(second, demand_of[k + 1], asked)) < tolerance_s)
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
