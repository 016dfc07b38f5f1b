"""Settling detection on a sequence of per-hop values (hop periods, or stance commands).

A sequence is *settled* at index ``i`` when the ``window`` values ending at ``i``

- are all finite,
- have a spread below ``tolerance`` (``max - min`` or the sample standard deviation, as
  ``measure`` says), and
- show no trend: the least-squares line through them drifts by at most ``trend`` across
  the window (``|slope| * (window - 1)``).

The first ``skip`` values are never part of a window (the start-up transient: the drop
onto the ground, the first hop's undefined period). Units are the sequence's own: seconds
for hop periods, volts for commands.

The defaults (:class:`SettleParams`) suit hop periods in seconds: 12 hops whose standard
deviation is below 4 ms and whose trend line moves by less than 2 ms. The spread bound is
loose on purpose: some commands hop steadily but irregularly (on the sim, 3.3-3.6 V
holds a steady mean with a 3-4 ms spread), and it is the trend test that tells a
converging sequence from a settled one.

The steady value is the mean of the settled window and its spread the window's standard
deviation. A sequence that never settles gets the same statistics of its last window,
flagged unsettled, so a caller can still report what it measured.

>>> p = SettleParams(window=4, tolerance=0.002, trend=0.002, skip=0, measure="range")
>>> s = detect_settling([0.40, 0.43, 0.45, 0.456, 0.456, 0.457, 0.456], p)
>>> s.settled, s.index, round(s.mean, 4)
(True, 6, 0.4563)
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from hopper_rt.errors import HopperError


class SettleError(HopperError):
    """Settling parameters that cannot work."""


@dataclass(frozen=True)
class SettleParams:
    """When a sequence counts as settled (see the module docstring).

    Attributes
    ----------
    window : int
        Consecutive values that must agree, ``>= 3``.
    tolerance : float
        Largest spread within the window (the sequence's unit), ``> 0``.
    trend : float
        Largest drift of the window's least-squares line across the window, ``>= 0``.
    skip : int
        Leading values never used, ``>= 0``.
    measure : {"range", "std"}
        Spread measure compared with ``tolerance``: ``max - min`` or the sample standard
        deviation.
    """

    window: int = 12
    tolerance: float = 0.004
    trend: float = 0.002
    skip: int = 2
    measure: str = "std"

    def __post_init__(self) -> None:
        problems = []
        if not (isinstance(self.window, int) and self.window >= 3):
            problems.append(f"window = {self.window!r}: must be an integer >= 3")
        if not (math.isfinite(self.tolerance) and self.tolerance > 0):
            problems.append(f"tolerance = {self.tolerance!r}: must be > 0")
        if not (math.isfinite(self.trend) and self.trend >= 0):
            problems.append(f"trend = {self.trend!r}: must be >= 0")
        if not (isinstance(self.skip, int) and self.skip >= 0):
            problems.append(f"skip = {self.skip!r}: must be an integer >= 0")
        if self.measure not in ("range", "std"):
            problems.append(f"measure = {self.measure!r}: must be 'range' or 'std'")
        if problems:
            raise SettleError("settling parameters: " + "; ".join(problems))


@dataclass(frozen=True)
class Settling:
    """What :func:`detect_settling` found.

    Attributes
    ----------
    settled : bool
        A window met the criteria.
    index : int or None
        Index of the last value of the first settled window (``None`` when unsettled):
        the value at which a running detector would have said "settled".
    start : int or None
        Index of the first value of the window the statistics are taken over (the
        settled one, else the last full window; ``None`` when there is none).
    mean : float
        Mean of that window (NaN without one): the steady value.
    spread : float
        Its sample standard deviation.
    range : float
        Its ``max - min``.
    drift : float
        Its least-squares drift across the window (signed).
    count : int
        Values seen.
    """

    settled: bool
    index: int | None
    start: int | None
    mean: float
    spread: float
    range: float
    drift: float
    count: int


def window_stats(values: Sequence[float]) -> tuple[float, float, float, float]:
    """``(mean, std, range, drift)`` of a window of at least two finite values.

    ``std`` is the sample standard deviation; ``drift`` the least-squares slope per
    index times ``len(values) - 1``.
    """
    n = len(values)
    mean = math.fsum(values) / n
    var = math.fsum((v - mean) ** 2 for v in values) / (n - 1)
    xm = 0.5 * (n - 1)
    sxx = math.fsum((i - xm) ** 2 for i in range(n))
    slope = math.fsum((i - xm) * (v - mean) for i, v in enumerate(values)) / sxx
    return mean, math.sqrt(var), max(values) - min(values), slope * (n - 1)


def _meets(stats: tuple[float, float, float, float], p: SettleParams) -> bool:
    _, std, rng, drift = stats
    spread = rng if p.measure == "range" else std
    return spread <= p.tolerance and abs(drift) <= p.trend


class SettleDetector:
    """A running settling detector: :meth:`push` each value as it comes.

    Parameters
    ----------
    params : SettleParams
        The criteria.
    """

    def __init__(self, params: SettleParams | None = None) -> None:
        self.params = params or SettleParams()
        self.values: list[float] = []
        self._settled_at: int | None = None

    def push(self, value: float) -> bool:
        """Add one value; whether the sequence is settled now (it stays settled)."""
        self.values.append(float(value))
        if self._settled_at is None:
            window = self._window(len(self.values) - 1)
            if window is not None and _meets(window_stats(window), self.params):
                self._settled_at = len(self.values) - 1
        return self._settled_at is not None

    def extend(self, values: Iterable[float]) -> bool:
        """:meth:`push` each of ``values``; whether settled afterwards."""
        for v in values:
            self.push(v)
        return self.settled

    @property
    def settled(self) -> bool:
        return self._settled_at is not None

    def _window(self, end: int) -> list[float] | None:
        p = self.params
        start = end - p.window + 1
        if start < p.skip:
            return None
        window = self.values[start : end + 1]
        if not all(math.isfinite(v) for v in window):
            return None
        return window

    def result(self) -> Settling:
        """The statistics of the settled window, else of the last full finite window."""
        n = len(self.values)
        end = self._settled_at
        if end is None:
            end = next((e for e in range(n - 1, -1, -1) if self._window(e) is not None), None)
        if end is None:
            nan = math.nan
            return Settling(False, None, None, nan, nan, nan, nan, n)
        window = self._window(end)
        assert window is not None
        mean, std, rng, drift = window_stats(window)
        return Settling(self._settled_at is not None, self._settled_at,
                        end - self.params.window + 1, mean, std, rng, drift, n)


def detect_settling(values: Iterable[float], params: SettleParams | None = None) -> Settling:
    """Where ``values`` first settles, and its steady mean and spread (module docstring)."""
    detector = SettleDetector(params)
    for v in values:
        if detector.push(v):
            break
    return detector.result()
