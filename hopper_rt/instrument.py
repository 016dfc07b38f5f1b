"""The instrument judged on the sim: declared touchdowns against the plant's true contacts.

Every figure of a run rests on the touchdown instant the controller declares (the period
is measured touchdown to touchdown, the model law reads the touchdown speed there). On a
simulated plant the truth is known: :class:`ContactWatch` takes the plant's foot force each
tick and keeps the true contact onsets (the first tick with force after a flight), and
:func:`instrument` pairs them with the declared touchdowns of the hop records, giving the
touchdown lag and the period error the same hops would score on their true contacts.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from hopper_rt.records import HopRecord

#: Force that stops for less than this is one contact (a foot that skips on landing), s.
CONTACT_GAP_S = 0.03
#: Samples back from the first one with force in which the foot's crossing of the surface
#: is looked for.
CROSSING_SAMPLES = 3
#: A declared touchdown and a true onset this close or closer may be paired, s.
PAIR_S = 0.04
#: A touchdown declared this close to its true onset counts as on time, s.
ON_TIME_S = 0.0015

__all__ = ["CONTACT_GAP_S", "ON_TIME_S", "PAIR_S", "ContactWatch", "InstrumentStats",
           "instrument"]


class ContactWatch:
    """True contact onsets, one tick at a time (see the module docstring).

    An onset is the first sample with foot force after a flight; with the foot's true
    height as well, the instant at which that height last crossed the ground surface
    before it (linear between the two samples around the crossing, within the last
    :data:`CROSSING_SAMPLES`): the simulated contact's force builds over a step or so of
    penetration, so the force's first sample can come a millisecond after the touch.
    """

    __slots__ = ("_heights", "_last_on_s", "_times", "onsets")

    def __init__(self) -> None:
        self.onsets: list[float] = []  #: the onsets so far, s (the truth's sim time)
        self._last_on_s = -math.inf
        self._times: list[float] = []  # the last samples' times and foot heights
        self._heights: list[float] = []

    def update(self, t_s: float, foot_force_n: float, foot_height_m: float = math.nan) -> None:
        """One truth sample: its sim time, s, the foot's normal force, N, and the height
        of the foot's bottom above the ground surface, m (negative: pressed in)."""
        self._times.append(t_s)
        self._heights.append(foot_height_m)
        if len(self._times) > CROSSING_SAMPLES:
            del self._times[0], self._heights[0]
        if foot_force_n > 0.0:
            if t_s - self._last_on_s > CONTACT_GAP_S:
                self.onsets.append(self._crossing(t_s))
            self._last_on_s = t_s

    def _crossing(self, t_s: float) -> float:
        """The last downward crossing of the surface among the kept samples, or ``t_s``."""
        t, h = self._times, self._heights
        for i in range(len(t) - 1, 0, -1):
            if h[i - 1] > 0.0 >= h[i]:  # NaN: no crossing
                return t[i - 1] + h[i - 1] / (h[i - 1] - h[i]) * (t[i] - t[i - 1])
        return t_s


@dataclass(frozen=True)
class InstrumentStats:
    """Declared touchdowns against true contacts (seconds; lags declared - true).

    Attributes
    ----------
    touchdowns : int
        Declared touchdowns paired with a true contact onset.
    missed, made_up : int
        True onsets (within the declared ones' span) that no touchdown was declared for,
        and declared touchdowns with no true onset within :data:`PAIR_S`.
    lag_median_s, lag_min_s, lag_max_s : float
        The paired touchdowns' lag (positive: declared after the contact).
    on_time : float
        Share of the paired touchdowns within :data:`ON_TIME_S` of their contact.
    hops : int
        Scored hops (from ``skip``) whose both touchdowns were paired.
    rms_true_error_s : float
        Their RMS error against the demand asked, periods measured contact to contact.
    rms_declared_error_s : float
        The same hops, periods as declared (the scorecard's way).
    """

    touchdowns: int
    missed: int
    made_up: int
    lag_median_s: float
    lag_min_s: float
    lag_max_s: float
    on_time: float
    hops: int
    rms_true_error_s: float
    rms_declared_error_s: float


def _pair(declared: list[float], onsets: Sequence[float]) -> list[float | None]:
    """Each declared instant's true onset (the nearest within :data:`PAIR_S`, each used
    once), or None."""
    used: set[int] = set()
    out: list[float | None] = []
    for t in declared:
        i = bisect.bisect_left(onsets, t)
        near = [j for j in (i - 1, i) if 0 <= j < len(onsets) and j not in used
                and abs(onsets[j] - t) <= PAIR_S]
        if not near:
            out.append(None)
            continue
        j = min(near, key=lambda j: abs(onsets[j] - t))
        used.add(j)
        out.append(onsets[j])
    return out


def _rms(values: list[float]) -> float:
    return math.sqrt(math.fsum(v * v for v in values) / len(values)) if values else math.nan


def instrument(hops: Sequence[HopRecord], onsets: Sequence[float], skip: int = 5,
               asked: Callable[[int], float] | None = None) -> InstrumentStats:
    """Score the touchdowns of ``hops`` against the true ``onsets`` (sorted, s); the
    periods of hops ``skip`` onwards against ``asked(k)`` (default: each record's own
    demand), as :func:`hopper_rt.metrics.tracking` scores them."""
    declared = [h.touchdown_s for h in hops]
    true = _pair(declared, onsets)
    lags = sorted(d - t for d, t in zip(declared, true, strict=True) if t is not None)
    paired = set(true)
    if declared:
        lo, hi = declared[0] - PAIR_S, declared[-1] + PAIR_S
        missed = sum(lo <= t <= hi and t not in paired for t in onsets)
    else:
        missed = 0
    true_err, declared_err = [], []
    for k in range(len(hops) - 1):
        prev, rec = hops[k], hops[k + 1]
        if prev.hop < skip or true[k] is None or true[k + 1] is None:
            continue
        demand = prev.next_demand_s if asked is None else float(asked(prev.hop))
        true_err.append(demand - (true[k + 1] - true[k]))
        declared_err.append(demand - rec.period_s)
    n = len(lags)
    return InstrumentStats(
        touchdowns=n, missed=missed, made_up=len(declared) - n,
        lag_median_s=(lags[n // 2] if n % 2 else 0.5 * (lags[n // 2 - 1] + lags[n // 2]))
        if n else math.nan,
        lag_min_s=lags[0] if n else math.nan, lag_max_s=lags[-1] if n else math.nan,
        on_time=sum(abs(x) <= ON_TIME_S for x in lags) / n if n else math.nan,
        hops=len(true_err), rms_true_error_s=_rms(true_err),
        rms_declared_error_s=_rms(declared_err))
