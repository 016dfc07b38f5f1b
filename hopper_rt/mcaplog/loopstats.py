"""The 1 Hz ``/loop`` statistics, computed by the writer process from per-tick timings.

The loop logs one :class:`~hopper_rt.records.TimingRecord` per tick on the internal topic
``/loop/tick``; only the per-window summary, a
:class:`~hopper_rt.mcaplog.topics.LoopStatsRecord`, goes into the file.
"""

from __future__ import annotations

import math
from collections.abc import Callable

WINDOW_NS = 1_000_000_000


def percentile(sorted_values: list[float], p: float) -> float:
    """Nearest-rank percentile (``0 < p <= 1``) of an ascending, non-empty list."""
    rank = max(1, math.ceil(p * len(sorted_values)))
    return sorted_values[min(rank, len(sorted_values)) - 1]


class LoopStats:
    """Collects tick timings; one stats row per window of :data:`WINDOW_NS` of log time.

    Parameters
    ----------
    dropped_total : callable
        Returns the ring's total of dropped records now (for the ``dropped`` columns).
    window_ns : int
        Window length in log time.
    """

    def __init__(self, dropped_total: Callable[[], int], window_ns: int = WINDOW_NS):
        self._dropped_total = dropped_total
        self._window_ns = window_ns
        self._start: int | None = None
        self._first = self._last = 0
        self._lateness: list[float] = []
        self._compute: list[float] = []
        self._overruns_before = 0  # cumulative count at the end of the last window
        self._overruns = 0
        self._dropped_before = 0

    def add(self, log_time_ns: int, lateness_s: float, compute_s: float,
            overruns: int) -> tuple[int, tuple] | None:
        """Take one tick; returns ``(log_time_ns, LoopStatsRecord fields)`` when this tick
        closes a window (the row describes the window before it), else None."""
        out = None
        if self._start is None:
            self._start = log_time_ns
        elif log_time_ns - self._start >= self._window_ns:
            out = self.flush()
            elapsed = log_time_ns - self._start
            self._start += elapsed - elapsed % self._window_ns
        if not self._lateness:
            self._first = log_time_ns
        self._last = log_time_ns
        self._lateness.append(lateness_s)
        self._compute.append(compute_s)
        self._overruns = overruns
        return out

    def flush(self) -> tuple[int, tuple] | None:
        """The row of the window collected so far (None if empty), and start a new one."""
        if not self._lateness:
            return None
        lat = sorted(self._lateness)
        comp = sorted(self._compute)
        dropped_total = self._dropped_total()
        row = (
            len(lat),
            (self._last - self._first) / 1e9,
            self._overruns - self._overruns_before,
            self._overruns,
            percentile(lat, 0.5) * 1e6, percentile(lat, 0.99) * 1e6, lat[-1] * 1e6,
            percentile(comp, 0.5) * 1e6, percentile(comp, 0.99) * 1e6, comp[-1] * 1e6,
            dropped_total - self._dropped_before,
            dropped_total,
        )
        self._overruns_before = self._overruns
        self._dropped_before = dropped_total
        self._lateness.clear()
        self._compute.clear()
        return self._last, row
