"""Fits of the calibration: the steady-state lookup ``V_c = f_ss(T)`` and the speed offset.

Steady-state lookup (Sec. 4.3.1, Fig. 12, Eq. 20)
    A least-squares polynomial (a cubic, as Eq. 20) of the command in the period, fitted
    to measured ``(T_i, V_i)`` points: the command ``V_i`` was held and the steady period
    ``T_i`` measured. Its *valid range* is the range of the points fitted,
    ``[min T_i, max T_i]``.
    Two kinds of residual are reported:

    - in volts, ``V_i - f_ss(T_i)``: how far the lookup's command is from the one that
      was measured to hold ``T_i``;
    - in period terms, ``T_i - f_ss^{-1}(V_i)``: the period the lookup *predicts* for the
      command ``V_i`` (the root of ``f_ss(T) = V_i`` nearest ``T_i``) against the one
      measured. This is what "the fitted lookup reproduces the measured steady periods"
      means, and it is the figure the calibration is judged by (ms).

    :func:`fit_selection` picks the points to fit for a demanded period range: the ones
    inside it and the nearest beyond each end; the valid range is then that of the points
    fitted. The coefficients are computed in a centred and scaled variable and converted back, so
    the fit is well conditioned; with noise-free points of a cubic it returns that cubic
    to rounding. With fewer points than a cubic needs the degree drops (``n - 1``); the
    coefficients are then zero-padded to a cubic's four, highest power first.

Speed offset (Sec. 5.3, Fig. 16)
    A least-squares line ``offset(v) = a + b v`` through the offsets measured at each
    treadmill speed, with its residuals. (:func:`hopper_rt.control.controller.make_hop_controller`
    applies ``speed_offset_v + speed_offset_v_per_m_s * |v|`` for ``v != 0`` and 0 at
    rest.)
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from hopper_rt.control.lookup import SteadyStateLookup
from hopper_rt.errors import HopperError

#: Degree of the steady-state lookup (Eq. 20 is a cubic).
LOOKUP_DEGREE = 3


class FitError(HopperError):
    """The points cannot be fitted (too few, not finite, all at one period)."""


@dataclass(frozen=True)
class LookupFit:
    """A fitted steady-state lookup and how well it fits its points.

    Attributes
    ----------
    coefficients : tuple of float
        ``f_ss`` coefficients, highest power first (four: a cubic, zero-padded when
        fewer points forced a lower degree), volts per ``s**k``.
    degree : int
        Degree actually fitted.
    period_min_s, period_max_s : float
        Valid range: the measured range of periods.
    periods_s, v_c_v : tuple of float
        The points fitted.
    residuals_v : tuple of float
        ``V_i - f_ss(T_i)``.
    predicted_periods_s : tuple of float
        ``f_ss^{-1}(V_i)``: the root of ``f_ss(T) = V_i`` nearest ``T_i``.
    period_residuals_s : tuple of float
        ``T_i - f_ss^{-1}(V_i)``.
    monotonic : bool
        ``f_ss`` is monotonic over the valid range.
    increasing : bool
        ``f_ss`` rises across the valid range (a longer period needs a larger command).
    """

    coefficients: tuple[float, ...]
    degree: int
    period_min_s: float
    period_max_s: float
    periods_s: tuple[float, ...]
    v_c_v: tuple[float, ...]
    residuals_v: tuple[float, ...]
    predicted_periods_s: tuple[float, ...]
    period_residuals_s: tuple[float, ...]
    monotonic: bool
    increasing: bool

    @property
    def valid_range_s(self) -> tuple[float, float]:
        return (self.period_min_s, self.period_max_s)

    @property
    def max_abs_residual_v(self) -> float:
        return max(abs(r) for r in self.residuals_v)

    @property
    def rms_residual_v(self) -> float:
        return _rms(self.residuals_v)

    @property
    def max_abs_period_residual_s(self) -> float:
        return max(abs(r) for r in self.period_residuals_s)

    @property
    def rms_period_residual_s(self) -> float:
        return _rms(self.period_residuals_s)

    def lookup(self) -> SteadyStateLookup:
        """The fit as the controller's :class:`SteadyStateLookup`."""
        return SteadyStateLookup(self.coefficients, self.period_min_s, self.period_max_s)

    def __call__(self, period_s: float) -> float:
        return float(np.polyval(self.coefficients, period_s))


def _rms(values: Sequence[float]) -> float:
    return math.sqrt(math.fsum(v * v for v in values) / len(values)) if values else math.nan


def _finite_points(x: Sequence[float], y: Sequence[float], what: str) -> tuple[np.ndarray, ...]:
    xa, ya = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if xa.shape != ya.shape or xa.ndim != 1:
        raise FitError(f"{what}: need two sequences of equal length")
    if not (np.all(np.isfinite(xa)) and np.all(np.isfinite(ya))):
        raise FitError(f"{what}: points must be finite")
    return xa, ya


def polyfit(x: Sequence[float], y: Sequence[float], degree: int) -> np.ndarray:
    """Least-squares polynomial coefficients, highest power first, fitted in a centred and
    scaled variable and converted back (so a cubic over 0.36-0.6 s stays well
    conditioned)."""
    poly = np.polynomial.Polynomial.fit(np.asarray(x, float), np.asarray(y, float), degree)
    coef = poly.convert().coef  # lowest power first, in x itself
    out = np.zeros(degree + 1)
    out[degree + 1 - coef.size :] = coef[::-1]  # convert() drops zero top coefficients
    return out


def invert(coefficients: Sequence[float], value: float, near: float) -> float:
    """The real root of ``p(T) = value`` nearest ``near`` (NaN if ``p`` is constant)."""
    c = np.array(coefficients, dtype=float)
    nz = np.flatnonzero(c)
    if nz.size == 0:
        return math.nan
    c = c[nz[0]:]
    c[-1] -= value
    if c.size == 1:
        return math.nan
    roots = np.roots(c)
    real = roots[np.abs(roots.imag) <= 1e-9 * np.maximum(1.0, np.abs(roots.real))].real
    if real.size == 0:  # rounding pushed a double real root off the axis: take the nearest
        real = roots.real
    return float(real[np.argmin(np.abs(real - near))])


def fit_lookup(periods_s: Sequence[float], v_c_v: Sequence[float],
               degree: int = LOOKUP_DEGREE) -> LookupFit:
    """Fit ``V_c = f_ss(T)`` to measured steady points (see the module docstring).

    Parameters
    ----------
    periods_s, v_c_v : sequence of float
        Measured steady periods and the commands that held them.
    degree : int
        Polynomial degree wanted (3, as Eq. 20); lowered to ``n - 1`` for ``n`` points.

    Raises
    ------
    FitError
        Fewer than two points, non-finite values, or all periods equal.
    """
    t, v = _finite_points(periods_s, v_c_v, "steady-state lookup fit")
    if t.size < 2:
        raise FitError(f"steady-state lookup fit: need at least 2 settled points, got {t.size}")
    if np.ptp(t) <= 0.0:
        raise FitError("steady-state lookup fit: every point has the same period")
    deg = min(degree, t.size - 1)
    coeffs = polyfit(t, v, deg)
    coeffs = np.concatenate([np.zeros(max(LOOKUP_DEGREE - deg, 0)), coeffs])
    residuals = v - np.polyval(coeffs, t)
    predicted = np.array([invert(coeffs, vi, ti) for ti, vi in zip(t, v, strict=True)])
    lo, hi = float(t.min()), float(t.max())
    lookup = SteadyStateLookup(tuple(coeffs), lo, hi)
    return LookupFit(
        coefficients=tuple(float(c) for c in coeffs), degree=deg,
        period_min_s=lo, period_max_s=hi,
        periods_s=tuple(float(x) for x in t), v_c_v=tuple(float(x) for x in v),
        residuals_v=tuple(float(r) for r in residuals),
        predicted_periods_s=tuple(float(p) for p in predicted),
        period_residuals_s=tuple(float(r) for r in t - predicted),
        monotonic=lookup.is_monotonic(),
        increasing=bool(lookup(hi) > lookup(lo)),
    )


def lookup_warnings(fit: LookupFit, demanded_s: tuple[float, float] | None = None,
                    max_gap_s: float = 0.06) -> list[str]:
    """What is wrong with a fit for the demanded period range, one line each.

    Warns when the measured points do not cover ``demanded_s``, when the fit is not
    monotonic (or falls with the period) over its valid range, when neighbouring points
    are more than ``max_gap_s`` apart, and when there are no spare points (an exact
    interpolation says nothing about the fit's error).
    """
    out = []
    lo, hi = fit.valid_range_s
    if demanded_s is not None:
        d_lo, d_hi = demanded_s
        if d_lo < lo:
            out.append(f"the points start at {lo:.3f} s: the demanded range starts at "
                       f"{d_lo:.3f} s (add a point with a smaller V_c)")
        if d_hi > hi:
            out.append(f"the points end at {hi:.3f} s: the demanded range ends at "
                       f"{d_hi:.3f} s (add a point with a larger V_c)")
    if not fit.monotonic:
        out.append(f"the fitted lookup is not monotonic over {lo:.3f}-{hi:.3f} s")
    elif not fit.increasing:
        out.append("the fitted lookup falls with the period: a longer period would get a "
                   "smaller command")
    gaps = np.diff(np.sort(fit.periods_s))
    if gaps.size and float(gaps.max()) > max_gap_s:
        out.append(f"largest gap between measured periods is {gaps.max() * 1e3:.0f} ms "
                   f"(> {max_gap_s * 1e3:.0f} ms): add points there")
    if fit.degree < LOOKUP_DEGREE:
        out.append(f"only {len(fit.periods_s)} settled points: fitted degree {fit.degree}, "
                   f"not a cubic")
    elif len(fit.periods_s) == fit.degree + 1:
        out.append(f"{len(fit.periods_s)} points for a degree-{fit.degree} fit: it "
                   "interpolates them, the residuals say nothing")
    return out


def fit_selection(periods_s: Sequence[float],
                  demanded_s: tuple[float, float] | None) -> list[int]:
    """Indices of the points to fit for a demanded range: those inside it and the nearest
    one beyond each end (so the fit covers the range and stops there). Points further out
    are left out: near the ends of the valve's range the map flattens (saturation) and a
    cubic bent to follow it misses the points inside. All points without a range."""
    order = sorted(range(len(periods_s)), key=lambda i: periods_s[i])
    if demanded_s is None:
        return order
    lo, hi = demanded_s
    below = [i for i in order if periods_s[i] < lo]
    above = [i for i in order if periods_s[i] > hi]
    inside = [i for i in order if lo <= periods_s[i] <= hi]
    return sorted(below[-1:] + inside + above[:1], key=lambda i: periods_s[i])


def flat_segments(v_c_v: Sequence[float], periods_s: Sequence[float],
                  fraction: float = 0.35) -> list[str]:
    """Warnings for neighbouring points (by command) between which the period rises by
    less than ``fraction`` of the median rise per volt: the map flattens there, as it does
    when the valve or a stroke saturates."""
    pts = sorted(zip(v_c_v, periods_s, strict=True))
    slopes = [(t2 - t1) / (v2 - v1) for (v1, t1), (v2, t2) in itertools.pairwise(pts)
              if v2 > v1]
    if len(slopes) < 3:
        return []
    median = float(np.median(slopes))
    out = []
    for ((v1, _), (v2, _)), k in zip(itertools.pairwise(pts), slopes, strict=False):
        if median > 0 and k < fraction * median:
            out.append(f"the steady period hardly changes from {v1:.2f} to {v2:.2f} V "
                       f"({k * 1e3:.0f} ms/V against a median {median * 1e3:.0f} ms/V): the "
                       "map flattens there (saturation?)")
    return out


@dataclass(frozen=True)
class LineFit:
    """A least-squares line ``y = intercept + slope x`` and its residuals.

    For the speed offset: ``x`` speeds (m/s), ``y`` offsets (V), ``slope`` in V s/m.
    """

    slope: float
    intercept: float
    x: tuple[float, ...]
    y: tuple[float, ...]
    residuals: tuple[float, ...]

    def __call__(self, x: float) -> float:
        return self.intercept + self.slope * x

    @property
    def max_abs_residual(self) -> float:
        return max((abs(r) for r in self.residuals), default=math.nan)

    @property
    def rms_residual(self) -> float:
        return _rms(self.residuals)


def fit_line(x: Sequence[float], y: Sequence[float]) -> LineFit:
    """Least-squares line through ``(x_i, y_i)``.

    One point, or all points at one ``x``, gives the constant line through their mean.

    Raises
    ------
    FitError
        No points, or non-finite values.
    """
    xa, ya = _finite_points(x, y, "speed offset fit")
    if xa.size == 0:
        raise FitError("speed offset fit: no points")
    if xa.size == 1 or np.ptp(xa) == 0.0:
        slope, intercept = 0.0, float(ya.mean())
    else:
        slope, intercept = (float(c) for c in polyfit(xa, ya, 1))
    residuals = ya - (intercept + slope * xa)
    return LineFit(slope, intercept, tuple(float(v) for v in xa), tuple(float(v) for v in ya),
                   tuple(float(r) for r in residuals))
