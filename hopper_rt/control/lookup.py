"""The steady-state feed-forward ``f_ss(T)`` of the stance command (Eq. 20, Fig. 12).

The paper fits a cubic to the valve command ``V_c`` that holds each steady hop period
``T`` on hard ground:

.. math:: f_{ss}(T) = 437.12 T^3 - 517.4 T^2 + 210.08 T - 26.36 \\quad \\text{(volts, T in s)}

which gives about 2.74 V at 0.38 s, 3.49 V at 0.472 s and 6.23 V at 0.57 s, the range of
periods of Fig. 14. :class:`SteadyStateLookup` holds any such polynomial together with the
period range it was fitted over (its *valid range*), and derives the *performance
envelope* the paper recommends limiting demands to (Sec. 5.1): the periods whose
steady-state command stays inside the valve's usable range.

Everything here is plain Python floats in a fixed order (Horner's rule, bisection; no
numpy or LAPACK): the envelope the controller derives at start-up has the same bits on
every machine, which replay relies on.

Evaluating the polynomial (``__call__``) never clips: outside the valid range it
extrapolates, and limiting demands is the caller's job (:meth:`SteadyStateLookup.clip`).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

from hopper_rt.errors import ModelError

#: Points of the grid :meth:`SteadyStateLookup.envelope` scans before bisecting.
ENVELOPE_GRID_POINTS = 4001
#: Bisection steps per envelope edge (the bracket shrinks by 2**-60: far below 1e-12 s).
_BISECTION_STEPS = 60


class SteadyStateLookup:
    """A polynomial ``V = f_ss(T)`` with the period range it is valid over.

    Parameters
    ----------
    coeffs_high_first : sequence of float
        Polynomial coefficients, highest power first (numpy ``polyval`` order), volts per
        ``s**k``. Eq. 20 is ``(437.12, -517.4, 210.08, -26.36)``.
    period_min_s, period_max_s : float
        Valid range of hop periods, s (the range the fit was made over), ``min < max``.

    Examples
    --------
    >>> f_ss = SteadyStateLookup((437.12, -517.4, 210.08, -26.36), 0.38, 0.57)
    >>> round(f_ss(0.472), 3)
    3.495
    """

    __slots__ = ("_coeffs", "_t_max", "_t_min")

    def __init__(
        self, coeffs_high_first: Sequence[float], period_min_s: float, period_max_s: float
    ) -> None:
        coeffs = tuple(float(c) for c in coeffs_high_first)
        if not coeffs or not all(math.isfinite(c) for c in coeffs):
            raise ModelError(f"lookup coefficients {coeffs_high_first!r}: need finite numbers")
        if not (
            math.isfinite(period_min_s)
            and math.isfinite(period_max_s)
            and period_min_s < period_max_s
        ):
            raise ModelError(
                f"lookup valid range [{period_min_s!r}, {period_max_s!r}] s: "
                "need finite period_min_s < period_max_s"
            )
        self._coeffs = coeffs
        self._t_min = float(period_min_s)
        self._t_max = float(period_max_s)

    # --- evaluation -------------------------------------------------------------------

    def __call__(self, period_s: float) -> float:
        """Steady-state command for a hop period, by Horner's rule.

        Parameters
        ----------
        period_s : float
            Hop period ``T``, s. Not clipped to the valid range.

        Returns
        -------
        float
            ``f_ss(T)``, volts.
        """
        return horner(self._coeffs, period_s)

    @property
    def coeffs(self) -> tuple[float, ...]:
        """Coefficients, highest power first."""
        return self._coeffs

    @property
    def valid_range_s(self) -> tuple[float, float]:
        """``(period_min_s, period_max_s)``."""
        return (self._t_min, self._t_max)

    # --- shape ------------------------------------------------------------------------

    def is_monotonic(self) -> bool:
        """Whether ``f_ss`` is monotonic (non-strictly) over the valid range.

        The derivative's real roots inside the range (:func:`real_roots`) split it into
        pieces; the function is monotonic when the derivative has one sign (or is zero) on
        all of them.
        """
        deriv = derivative(self._coeffs)
        cuts = [self._t_min, *real_roots(deriv, self._t_min, self._t_max), self._t_max]
        slopes = [horner(deriv, 0.5 * (a + b)) for a, b in itertools.pairwise(cuts)]
        return all(v >= 0.0 for v in slopes) or all(v <= 0.0 for v in slopes)

    # --- performance envelope ---------------------------------------------------------

    def envelope(self, v_min: float, v_max: float) -> tuple[float, float]:
        """The range of periods whose steady-state command lies in ``[v_min, v_max]``.

        Parameters
        ----------
        v_min, v_max : float
            Usable command range, volts (e.g. the saturation limits less a margin for the
            P and I terms), ``v_min <= v_max``.

        Returns
        -------
        (t_lo, t_hi) : tuple of float
            A contiguous interval inside the valid range on which
            ``v_min <= f_ss(T) <= v_max``; its ends are either ends of the valid range or
            solutions of ``f_ss(T) = v_min`` or ``= v_max``.

        Raises
        ------
        ModelError
            No period in the valid range meets the bounds.

        Notes
        -----
        The valid range is scanned on a grid of :data:`ENVELOPE_GRID_POINTS` points and
        each edge of a feasible run is refined by bisection to below 1e-12 s. When the
        feasible set has several pieces (a non-monotonic fit), the piece containing the
        middle of the valid range is returned; if the middle is infeasible, the longest
        piece (ties: the one nearer the middle). Features narrower than the grid spacing
        (``(max - min) / 4000``) can be missed.
        """
        if not (math.isfinite(v_min) and math.isfinite(v_max) and v_min <= v_max):
            raise ModelError(f"envelope bounds [{v_min!r}, {v_max!r}] V: need v_min <= v_max")
        grid = _linspace(self._t_min, self._t_max, ENVELOPE_GRID_POINTS)
        ok = [v_min <= self(t) <= v_max for t in grid]
        if not any(ok):
            raise ModelError(
                f"no period in [{self._t_min}, {self._t_max}] s has f_ss within "
                f"[{v_min}, {v_max}] V"
            )
        # Feasible runs of grid indices [start, stop].
        edges = [i for i in range(len(ok) - 1) if ok[i] != ok[i + 1]]
        starts = [0] if ok[0] else []
        stops: list[int] = []
        for e in edges:
            if ok[e]:  # e feasible, e + 1 not: a run ends at e
                stops.append(e)
            else:  # a run starts at e + 1
                starts.append(e + 1)
        if ok[-1]:
            stops.append(len(grid) - 1)
        runs = []
        for s, e in zip(starts, stops, strict=True):
            lo = self._t_min if s == 0 else self._edge(grid[s - 1], grid[s], v_min, v_max)
            hi = (
                self._t_max
                if e == len(grid) - 1
                else self._edge(grid[e + 1], grid[e], v_min, v_max)
            )
            runs.append((lo, hi))
        mid = 0.5 * (self._t_min + self._t_max)
        for lo, hi in runs:
            if lo <= mid <= hi:
                return (lo, hi)
        return max(runs, key=lambda r: (r[1] - r[0], -min(abs(r[0] - mid), abs(r[1] - mid))))

    def _edge(self, t_out: float, t_in: float, v_min: float, v_max: float) -> float:
        """Bisect between an infeasible and a feasible period for the bound crossed."""
        bound = v_max if self(t_out) > v_max else v_min
        above_in = self(t_in) > bound  # the feasible side; f(t_out) is on the other
        if self(t_in) == bound:
            return t_in
        for _ in range(_BISECTION_STEPS):
            t_mid = 0.5 * (t_out + t_in)
            g = self(t_mid) - bound
            if g == 0.0:
                return t_mid
            if (g > 0.0) == above_in:
                t_in = t_mid
            else:
                t_out = t_mid
        return t_in

    @staticmethod
    def clip(period_s: float, envelope: tuple[float, float]) -> tuple[float, bool]:
        """Limit a demanded period to an envelope.

        Parameters
        ----------
        period_s : float
            Demanded hop period, s.
        envelope : (t_lo, t_hi)
            From :meth:`envelope`, s.

        Returns
        -------
        (clipped, was_clipped) : tuple of (float, bool)
            ``min(max(period_s, t_lo), t_hi)`` and whether it differs from ``period_s``.
        """
        lo, hi = envelope
        if period_s < lo:
            return (lo, True)
        if period_s > hi:
            return (hi, True)
        return (period_s, False)


def horner(coeffs_high_first: Sequence[float], x: float) -> float:
    """The polynomial at ``x`` by Horner's rule (the bits of numpy's ``polyval``)."""
    v = 0.0
    for c in coeffs_high_first:
        v = v * x + c
    return v


def derivative(coeffs_high_first: Sequence[float]) -> tuple[float, ...]:
    """The derivative's coefficients, highest power first (``(0.0,)`` for a constant)."""
    n = len(coeffs_high_first) - 1
    return tuple(c * (n - i) for i, c in enumerate(coeffs_high_first[:-1])) or (0.0,)


def real_roots(coeffs_high_first: Sequence[float], lo: float, hi: float) -> list[float]:
    """The real roots of a polynomial strictly inside ``(lo, hi)`` where it changes sign,
    ascending, each bisected to the last bit.

    Between two neighbouring roots of the derivative a polynomial is monotonic, so it
    has at most one root there, found by bisection: the roots of the derivative, found
    the same way, split the range (a root where the sign does not change, a double root,
    is not listed: it is no cut for :meth:`SteadyStateLookup.is_monotonic`).
    """
    coeffs = list(coeffs_high_first)
    while len(coeffs) > 1 and coeffs[0] == 0.0:
        coeffs.pop(0)
    if len(coeffs) < 2:
        return []
    cuts = [lo, *real_roots(derivative(coeffs), lo, hi), hi]
    roots = []
    for a, b in itertools.pairwise(cuts):
        fa, fb = horner(coeffs, a), horner(coeffs, b)
        if (fa < 0.0 < fb) or (fb < 0.0 < fa):
            roots.append(_bisect_root(coeffs, a, b, fa < 0.0))
    return [r for r in roots if lo < r < hi]


def _bisect_root(coeffs: Sequence[float], a: float, b: float, rising: bool) -> float:
    for _ in range(_BISECTION_STEPS + 20):
        mid = 0.5 * (a + b)
        if mid in (a, b):
            break
        if (horner(coeffs, mid) < 0.0) == rising:
            a = mid
        else:
            b = mid
    return 0.5 * (a + b)


def _linspace(start: float, stop: float, num: int) -> list[float]:
    """``num`` evenly spaced points from ``start`` to ``stop``, as numpy's ``linspace``
    computes them (``start + i * step``, the last point ``stop``)."""
    step = (stop - start) / (num - 1)
    return [*(i * step + start for i in range(num - 1)), stop]
