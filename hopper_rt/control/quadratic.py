"""A quadratic in two variables with a hinge at the valve's null, and its estimation hop
by hop: the model law's arithmetic.

The model law (:mod:`hopper_rt.control.model_law`) predicts a hop's period, and the
touchdown speed that follows it, from the hop's stance command ``V_c`` and the vertical
speed at which it touched down. Both predictions are functions of the *scaled* pair

.. math::

    u = (V_c - V_0) / V_s, \\qquad z = (s - s_0) / s_s,

with ``V_0, V_s`` the middle and half-width of the ``V_c`` limits and ``s_0, s_s`` those of
the touchdown-speed range, so that the working box is ``[-1, 1]²`` and every coefficient
is of the size of the quantity predicted:

.. math::

    y = θ_0 + θ_1 u + θ_2 z + θ_3 u^2 + θ_4 u z + θ_5 z^2 + θ_6 h,
    \\qquad h = \\max(0, k - u),

a quadratic, plus a hinge at ``u = k``, the command ``V_c = 0`` (``k = -V_0 / V_s``, the
*knot*). Why the hinge: below the valve's null the stance flexes the leg instead of
pushing it, and the period falls off with ``V_c`` at another slope. On the sim, of 2,240
hops of random demands, a plain quadratic fitted to them all misses the hops below 1 V by
5.8 ms RMS (2.2 ms over all), the hinged one by 2.2 ms (1.7 ms over all). Without a
negative command (``V_0 >= V_s``) the hinge never acts: ``h = 0`` on the whole box.

Coefficients are stored and logged *in physical units* (the same powers of ``V_c`` in
volts and ``s`` in m/s, and ``max(0, -V_c)`` in volts: :func:`to_physical`), so a
calibration file does not depend on the scaling; :func:`to_scaled` converts back. A
six-term prior (from before the hinge) has no hinge: ``θ_6 = 0``.

:class:`AnchoredEstimator` estimates ``θ`` from one observation ``(φ, y)`` per hop by
recursive least squares with forgetting anchored to a prior ``θ_p`` (stabilised
forgetting): in information form,

.. math::

    R_n = λ R_{n-1} + (1 - λ) R_p + \\frac{w}{σ^2} φ φ^T, \\qquad
    b_n = λ b_{n-1} + (1 - λ) R_p θ_p + \\frac{w}{σ^2} φ y, \\qquad θ_n = R_n^{-1} b_n,

so the hops of the last ``1 / (1 - λ)`` or so decide the directions they excited, and a
direction they did not excite relaxes back to the prior (its information returns to
``R_p``) instead of winding up, as plain forgetting would. An observation whose
innovation is beyond ``huber_k`` standard deviations of its prediction is down-weighted
(Huber: ``w = k σ_ν / |ν|``), so one wild hop cannot throw the model.

Everything is plain Python floats in a fixed order of operations, so the same
observations give the same coefficients bit for bit on any machine (replay relies on it).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

N_TERMS = 7  #: terms: 1, u, z, u², uz, z², and the hinge h = max(0, k - u)
NO_HINGE = -math.inf  #: a knot below every u: the hinge never acts
_ROOT_SLACK = 1e-9  #: a root this far past its stretch's end (scaled u) is rounding


def knot_of(v0: float, vs: float) -> float:
    """The knot ``k``: the scaled ``u`` of the command ``V_c = 0``."""
    return -v0 / vs


def features(u: float, z: float, knot: float = NO_HINGE) -> tuple[float, ...]:
    """The regressors ``(1, u, z, u², uz, z², h)`` of a scaled point."""
    return (1.0, u, z, u * u, u * z, z * z, max(knot - u, 0.0))


def evaluate(theta: Sequence[float], u: float, z: float, knot: float = NO_HINGE) -> float:
    """The model at the scaled point ``(u, z)``."""
    return (theta[0] + u * (theta[1] + theta[3] * u + theta[4] * z)
            + z * (theta[2] + theta[5] * z) + theta[6] * max(knot - u, 0.0))


def slope_u(theta: Sequence[float], u: float, z: float, knot: float = NO_HINGE) -> float:
    """``∂y/∂u`` at ``(u, z)`` (at the knot, the slope above it)."""
    return theta[1] + 2.0 * theta[3] * u + theta[4] * z - (theta[6] if u < knot else 0.0)


def slope_z(theta: Sequence[float], u: float, z: float) -> float:
    """``∂y/∂z`` at ``(u, z)``."""
    return theta[2] + theta[4] * u + 2.0 * theta[5] * z


def _stretches(knot: float, u_lo: float, u_hi: float) -> tuple[tuple[float, float, bool], ...]:
    """``(lo, hi, below)``: the stretches of ``[u_lo, u_hi]`` above and below the knot (that
    order; empty ones left out); ``below``: the hinge acts there."""
    out = []
    if knot < u_hi:
        out.append((max(knot, u_lo), u_hi, False))
    if knot > u_lo:
        out.append((u_lo, min(knot, u_hi), True))
    return tuple(out)


def _pieces(theta: Sequence[float], z: float,
            knot: float) -> tuple[tuple[float, float, float, float, float], ...]:
    """``(lo, hi, a, b, c)``: :func:`_stretches` of ``[-1, 1]``, on each of which
    ``y = a u² + b u + c``."""
    a = theta[3]
    b = theta[1] + theta[4] * z
    c = theta[0] + z * (theta[2] + theta[5] * z)
    return tuple((lo, hi, a, b - theta[6], c + theta[6] * knot) if below else (lo, hi, a, b, c)
                 for lo, hi, below in _stretches(knot, -1.0, 1.0))


def rising_over_box(theta: Sequence[float], z_lo: float = -1.0, z_hi: float = 1.0,
                    u_lo: float = -1.0, u_hi: float = 1.0, knot: float = NO_HINGE) -> bool:
    """Whether ``y`` rises with ``u`` and with ``z`` everywhere on
    ``[u_lo, u_hi] × [z_lo, z_hi]`` (by default the whole scaled box).

    On each side of the knot both slopes are linear in ``(u, z)``, so their smallest value
    there is at a corner of that side's box.
    """
    for lo, hi, below in _stretches(knot, u_lo, u_hi):
        hinge = theta[6] if below else 0.0
        for u in (lo, hi):
            for z in (z_lo, z_hi):
                if not (theta[1] + 2.0 * theta[3] * u + theta[4] * z - hinge > 0.0
                        and slope_z(theta, u, z) > 0.0):
                    return False
    return True


def _extremes(theta: Sequence[float], z: float, knot: float) -> tuple[float, float]:
    """``(u_low, u_high)``: where ``y(·, z)`` is smallest and largest on ``[-1, 1]`` (the
    first found of equal values: ends, then a vertex inside a stretch)."""
    best_lo = best_hi = None
    for lo, hi, a, b, c in _pieces(theta, z, knot):
        candidates = [lo, hi]
        if a != 0.0 and lo < -b / (2.0 * a) < hi:
            candidates.append(-b / (2.0 * a))
        for u in candidates:
            y = (a * u + b) * u + c
            if best_lo is None or y < best_lo[1]:
                best_lo = (u, y)
            if best_hi is None or y > best_hi[1]:
                best_hi = (u, y)
    return best_lo[0], best_hi[0]


def solve_u(theta: Sequence[float], z: float, target: float,
            knot: float = NO_HINGE) -> tuple[float, bool]:
    """The ``u`` in ``[-1, 1]`` at which ``y(u, z) = target`` on the rising branch.

    Returns ``(u, reachable)``: a target above (below) everything ``[-1, 1]`` gives returns
    the ``u`` of the highest (lowest) value there, with ``reachable`` False.

    Notes
    -----
    On a stretch where ``y = A u² + B u + C``, the rising-branch root is
    ``u = 2 (target - C) / (B + sqrt(B² + 4 A (target - C)))``, which is well conditioned
    for ``A`` near 0 and is the root where ``dy/du = sqrt(...) > 0`` for either sign of
    ``A``; the stretch above the knot is tried first (the rig's usual commands).
    """
    low, high = _extremes(theta, z, knot)
    y_high, y_low = evaluate(theta, high, z, knot), evaluate(theta, low, z, knot)
    if target >= y_high:
        return high, target == y_high
    if target <= y_low:
        return low, target == y_low
    for lo, hi, a, b, c in _pieces(theta, z, knot):
        root = b + math.sqrt(max(b * b + 4.0 * a * (target - c), 0.0))
        if root > 0.0:
            u = 2.0 * (target - c) / root
            if lo - _ROOT_SLACK <= u <= hi + _ROOT_SLACK:  # rounding at a stretch's end
                return min(max(u, lo), hi), True
    return high, False  # falling here: the model law refuses such models


def _binomial_terms(center: float, scale: float) -> tuple[tuple[float, float, float], ...]:
    """``x = center + scale * w``: rows give ``x^0, x^1, x^2`` as coefficients of
    ``w^0, w^1, w^2``."""
    return ((1.0, 0.0, 0.0), (center, scale, 0.0),
            (center * center, 2.0 * center * scale, scale * scale))


#: (power of V, power of s) of each polynomial term, in the order of :func:`features`
#: (the hinge, last, is not a power).
POWERS = ((0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2))
_INDEX = {p: i for i, p in enumerate(POWERS)}


def to_scaled(coeffs: Sequence[float], v0: float, vs: float, s0: float,
              ss: float) -> tuple[float, ...]:
    """Physical-unit coefficients (terms ``1, V, s, V², V s, s², max(0, -V)``; six: no
    hinge) as scaled ones. The hinge scales alone: ``max(0, -V) = V_s max(0, k - u)``."""
    if len(coeffs) == len(POWERS):
        coeffs = (*coeffs, 0.0)
    if len(coeffs) != N_TERMS:
        raise ValueError(f"{len(coeffs)} coefficients; the model has {N_TERMS} (or 6)")
    bv, bs = _binomial_terms(v0, vs), _binomial_terms(s0, ss)
    out = [0.0] * N_TERMS
    for (pv, ps), c in zip(POWERS, coeffs[:len(POWERS)], strict=True):
        for i in range(3):
            for j in range(3 - i):
                w = bv[pv][i] * bs[ps][j]
                if w != 0.0:
                    out[_INDEX[(i, j)]] += c * w
    out[6] = coeffs[6] * vs
    return tuple(out)


def to_physical(theta: Sequence[float], v0: float, vs: float, s0: float,
                ss: float) -> tuple[float, ...]:
    """Scaled coefficients as physical-unit ones (the inverse of :func:`to_scaled`)."""
    return to_scaled(theta, -v0 / vs, 1.0 / vs, -s0 / ss, 1.0 / ss)


def fit(points: Sequence[tuple[float, float]], values: Sequence[float],
        knot: float = NO_HINGE) -> tuple[float, ...]:
    """Least-squares coefficients of the model through scaled ``points`` ``(u, z)``; no
    point below the knot: the hinge is not measured, and left at 0."""
    phis = [features(u, z, knot) for u, z in points]
    n = N_TERMS if any(phi[6] > 0.0 for phi in phis) else N_TERMS - 1
    info = [[0.0] * n for _ in range(n)]
    rhs = [0.0] * n
    for phi, y in zip(phis, values, strict=True):
        for i in range(n):
            rhs[i] += phi[i] * y
            row = info[i]
            for j in range(n):
                row[j] += phi[i] * phi[j]
    theta = solve_spd(info, rhs)
    return tuple(theta) + (0.0,) * (N_TERMS - n)


def dot(xs: Sequence[float], ys: Sequence[float]) -> float:
    """``Σ x_k y_k``, added left to right from ``0.0``: one rounding a step, in a fixed order.

    Not the builtin ``sum()``: since Python 3.12 it adds floats with compensation
    (Neumaier), so the same terms gave other bits under 3.11 than under 3.12 and 3.13.
    This is 3.11's ``sum()`` exactly (old logs replay bit for bit).
    """
    acc = 0.0
    for x, y in zip(xs, ys, strict=True):
        acc += x * y
    return acc


def cholesky(matrix: list[list[float]]) -> list[list[float]]:
    """The lower-triangular ``L`` with ``L L^T = matrix``, for a symmetric positive
    definite ``matrix``.

    Every inner product is added left to right from ``0.0`` (:func:`dot`'s order, written
    out: this runs a few times a hop), so the bits are the same on any Python.

    Raises
    ------
    ValueError
        The matrix is not positive definite (the points do not determine the quadratic).
    """
    n = len(matrix)
    low = [[0.0] * n for _ in range(n)]
    for i in range(n):
        row, given = low[i], matrix[i]
        for j in range(i + 1):
            other = low[j]
            acc = 0.0
            for k in range(j):
                acc += row[k] * other[k]
            acc = given[j] - acc
            if i == j:
                if not acc > 1e-300:
                    raise ValueError("the points do not determine a quadratic")
                row[i] = math.sqrt(acc)
            else:
                row[j] = acc / other[j]
    return low


def solve_cholesky(low: list[list[float]], rhs: Sequence[float]) -> list[float]:
    """Solve ``L L^T x = rhs`` by forward and back substitution (:func:`cholesky`'s ``L``),
    in the same fixed order."""
    n = len(rhs)
    y = [0.0] * n
    for i in range(n):
        row = low[i]
        acc = 0.0
        for k in range(i):
            acc += row[k] * y[k]
        y[i] = (rhs[i] - acc) / row[i]
    x = [0.0] * n
    for i in range(n - 1, -1, -1):
        acc = 0.0
        for k in range(i + 1, n):
            acc += low[k][i] * x[k]
        x[i] = (y[i] - acc) / low[i][i]
    return x


def solve_spd(matrix: list[list[float]], rhs: Sequence[float]) -> list[float]:
    """Solve ``matrix x = rhs`` for a symmetric positive definite ``matrix`` (Cholesky).

    Raises
    ------
    ValueError
        The matrix is not positive definite (the points do not determine the quadratic).
    """
    return solve_cholesky(cholesky(matrix), rhs)


class AnchoredEstimator:
    """Hop-by-hop least squares of a quadratic's coefficients, anchored to a prior.

    Parameters
    ----------
    prior : sequence of 7 float
        Prior coefficients ``θ_p`` (scaled).
    prior_sd : float
        Standard deviation of each prior coefficient, in the unit of ``y``: the prior's
        information is ``R_p = I / prior_sd²``.
    noise_sd : float
        Standard deviation of one observation of ``y`` (sensor noise and model error).
    forgetting : float
        ``λ`` in ``(0, 1)``: the share of the information kept from one hop to the next
        (``1 - 1/memory_hops``).
    huber_k : float
        Innovations beyond this many standard deviations are down-weighted.
    knot : float
        The hinge's knot ``k`` (scaled ``u``; :data:`NO_HINGE`: none).

    Notes
    -----
    See the module docstring for the equations.
    """

    __slots__ = ("_b", "_b_prior", "_info", "_info_prior", "_k", "_lam", "_noise_var",
                 "_prior", "knot", "theta")

    def __init__(self, prior: Sequence[float], prior_sd: float, noise_sd: float,
                 forgetting: float, huber_k: float, knot: float = NO_HINGE) -> None:
        self._prior = tuple(float(c) for c in prior)
        if len(self._prior) != N_TERMS:
            raise ValueError(f"{len(self._prior)} prior coefficients; the model has {N_TERMS}")
        self.knot = knot
        w = 1.0 / (prior_sd * prior_sd)
        self._info_prior = [[w if i == j else 0.0 for j in range(N_TERMS)]
                            for i in range(N_TERMS)]
        self._b_prior = [w * c for c in self._prior]
        self._noise_var = noise_sd * noise_sd
        self._lam = forgetting
        self._k = huber_k
        self.reset()

    def reset(self) -> None:
        """Back to the prior: ``θ = θ_p``, ``R = R_p``."""
        self.theta = self._prior
        self._info = [row[:] for row in self._info_prior]
        self._b = self._b_prior[:]

    def derived(self) -> dict[str, float]:
        """The constants derived at start-up: the prior, its information and the noise
        variance."""
        out = {f"prior.{i}": c for i, c in enumerate(self._prior)}
        return out | {"info_prior": self._info_prior[0][0], "noise_var": self._noise_var}

    @property
    def prior(self) -> tuple[float, ...]:
        return self._prior

    def predict(self, u: float, z: float) -> float:
        return evaluate(self.theta, u, z, self.knot)

    def update(self, u: float, z: float, y: float) -> float:
        """Forget towards the prior, then take the observation ``y`` at ``(u, z)``.

        Returns the observation's weight (1 unless Huber down-weighted it).
        """
        lam, keep = self._lam, 1.0 - self._lam
        info = [[lam * v + keep * p for v, p in zip(row, prow, strict=True)]
                for row, prow in zip(self._info, self._info_prior, strict=True)]
        b = [lam * v + keep * p for v, p in zip(self._b, self._b_prior, strict=True)]
        phi = features(u, z, self.knot)
        low = cholesky(info)  # one factorisation for both solves
        theta = solve_cholesky(low, b)
        spread = dot(phi, solve_cholesky(low, phi))
        innovation = y - dot(theta, phi)
        scale = math.sqrt(spread + self._noise_var)
        weight = 1.0
        if abs(innovation) > self._k * scale:
            weight = self._k * scale / abs(innovation)
        w = weight / self._noise_var
        for i in range(N_TERMS):
            row = info[i]
            for j in range(N_TERMS):
                row[j] += w * phi[i] * phi[j]
            b[i] += w * phi[i] * y
        self._info, self._b = info, b
        self.theta = tuple(solve_spd(info, b))
        return weight
