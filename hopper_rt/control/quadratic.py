"""A quadratic in two variables, and its estimation hop by hop: the model law's arithmetic.

The model law (:mod:`hopper_rt.control.model_law`) predicts a hop's period, and the
touchdown speed that follows it, from the hop's stance command ``V_c`` and the vertical
speed at which it touched down. Both predictions are quadratics in the *scaled* pair

.. math::

    u = (V_c - V_0) / V_s, \\qquad z = (s - s_0) / s_s,

with ``V_0, V_s`` the middle and half-width of the ``V_c`` limits and ``s_0, s_s`` those of
the touchdown-speed range, so that the working box is ``[-1, 1]²`` and every coefficient
is of the size of the quantity predicted:

.. math::

    y = θ_0 + θ_1 u + θ_2 z + θ_3 u^2 + θ_4 u z + θ_5 z^2 .

Coefficients are stored and logged *in physical units* (the same six powers of ``V_c``
in volts and ``s`` in m/s, :func:`to_physical`), so a calibration file does not depend on
the scaling; :func:`to_scaled` converts back.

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

N_TERMS = 6  #: terms of the quadratic: 1, u, z, u², uz, z²


def features(u: float, z: float) -> tuple[float, ...]:
    """The regressors ``(1, u, z, u², uz, z²)`` of a scaled point."""
    return (1.0, u, z, u * u, u * z, z * z)


def evaluate(theta: Sequence[float], u: float, z: float) -> float:
    """The quadratic at the scaled point ``(u, z)``."""
    return (theta[0] + u * (theta[1] + theta[3] * u + theta[4] * z)
            + z * (theta[2] + theta[5] * z))


def slope_u(theta: Sequence[float], u: float, z: float) -> float:
    """``∂y/∂u`` at ``(u, z)``."""
    return theta[1] + 2.0 * theta[3] * u + theta[4] * z


def slope_z(theta: Sequence[float], u: float, z: float) -> float:
    """``∂y/∂z`` at ``(u, z)``."""
    return theta[2] + theta[4] * u + 2.0 * theta[5] * z


def rising_over_box(theta: Sequence[float], z_lo: float = -1.0, z_hi: float = 1.0,
                    u_lo: float = -1.0, u_hi: float = 1.0) -> bool:
    """Whether ``y`` rises with ``u`` and with ``z`` everywhere on
    ``[u_lo, u_hi] × [z_lo, z_hi]`` (by default the whole scaled box).

    Both slopes are linear in ``(u, z)``, so their smallest value on the box is at a corner.
    """
    corners = ((u_lo, z_lo), (u_lo, z_hi), (u_hi, z_lo), (u_hi, z_hi))
    return all(slope_u(theta, u, z) > 0.0 and slope_z(theta, u, z) > 0.0 for u, z in corners)


def _extremes(a: float, b: float) -> tuple[float, float]:
    """``(u_low, u_high)``: where ``a u² + b u`` is smallest and largest on ``[-1, 1]``."""
    low, high = (-1.0, 1.0) if b >= 0.0 else (1.0, -1.0)  # y(1) - y(-1) = 2 b
    if a != 0.0 and -1.0 < -b / (2.0 * a) < 1.0:
        if a < 0.0:
            high = -b / (2.0 * a)  # a peak inside
        else:
            low = -b / (2.0 * a)  # a trough inside
    return low, high


def solve_u(theta: Sequence[float], z: float, target: float) -> tuple[float, bool]:
    """The ``u`` in ``[-1, 1]`` at which ``y(u, z) = target`` on the rising branch.

    Returns ``(u, reachable)``: a target above (below) everything ``[-1, 1]`` gives returns
    the ``u`` of the highest (lowest) value there, with ``reachable`` False.

    Notes
    -----
    With ``y = A u² + B u + C`` at this ``z``, the rising-branch root is
    ``u = 2 (target - C) / (B + sqrt(B² + 4 A (target - C)))``, which is well conditioned
    for ``A`` near 0 and is the root where ``dy/du = sqrt(...) > 0`` for either sign of
    ``A``.
    """
    a = theta[3]
    b = theta[1] + theta[4] * z
    c = theta[0] + z * (theta[2] + theta[5] * z)
    low, high = _extremes(a, b)
    y_high, y_low = evaluate(theta, high, z), evaluate(theta, low, z)
    if target >= y_high:
        return high, target == y_high
    if target <= y_low:
        return low, target == y_low
    root = b + math.sqrt(max(b * b + 4.0 * a * (target - c), 0.0))
    if root <= 0.0:  # falling everywhere here: the model law refuses such models
        return high, False
    return min(max(2.0 * (target - c) / root, -1.0), 1.0), True


def _binomial_terms(center: float, scale: float) -> tuple[tuple[float, float, float], ...]:
    """``x = center + scale * w``: rows give ``x^0, x^1, x^2`` as coefficients of
    ``w^0, w^1, w^2``."""
    return ((1.0, 0.0, 0.0), (center, scale, 0.0),
            (center * center, 2.0 * center * scale, scale * scale))


#: (power of V, power of s) of each term, in the order of :func:`features`.
POWERS = ((0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2))
_INDEX = {p: i for i, p in enumerate(POWERS)}


def to_scaled(coeffs: Sequence[float], v0: float, vs: float, s0: float,
              ss: float) -> tuple[float, ...]:
    """Physical-unit coefficients (terms ``1, V, s, V², V s, s²``) as scaled ones."""
    bv, bs = _binomial_terms(v0, vs), _binomial_terms(s0, ss)
    out = [0.0] * N_TERMS
    for (pv, ps), c in zip(POWERS, coeffs, strict=True):
        for i in range(3):
            for j in range(3 - i):
                w = bv[pv][i] * bs[ps][j]
                if w != 0.0:
                    out[_INDEX[(i, j)]] += c * w
    return tuple(out)


def to_physical(theta: Sequence[float], v0: float, vs: float, s0: float,
                ss: float) -> tuple[float, ...]:
    """Scaled coefficients as physical-unit ones (the inverse of :func:`to_scaled`)."""
    return to_scaled(theta, -v0 / vs, 1.0 / vs, -s0 / ss, 1.0 / ss)


def fit(points: Sequence[tuple[float, float]], values: Sequence[float]) -> tuple[float, ...]:
    """Least-squares coefficients of the quadratic through scaled ``points`` ``(u, z)``."""
    info = [[0.0] * N_TERMS for _ in range(N_TERMS)]
    rhs = [0.0] * N_TERMS
    for (u, z), y in zip(points, values, strict=True):
        phi = features(u, z)
        for i in range(N_TERMS):
            rhs[i] += phi[i] * y
            row = info[i]
            for j in range(N_TERMS):
                row[j] += phi[i] * phi[j]
    return tuple(solve_spd(info, rhs))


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
    prior : sequence of 6 float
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

    Notes
    -----
    See the module docstring for the equations.
    """

    __slots__ = ("_b", "_b_prior", "_info", "_info_prior", "_k", "_lam", "_noise_var",
                 "_prior", "theta")

    def __init__(self, prior: Sequence[float], prior_sd: float, noise_sd: float,
                 forgetting: float, huber_k: float) -> None:
        self._prior = tuple(float(c) for c in prior)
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
        return evaluate(self.theta, u, z)

    def update(self, u: float, z: float, y: float) -> float:
        """Forget towards the prior, then take the observation ``y`` at ``(u, z)``.

        Returns the observation's weight (1 unless Huber down-weighted it).
        """
        lam, keep = self._lam, 1.0 - self._lam
        info = [[lam * v + keep * p for v, p in zip(row, prow, strict=True)]
                for row, prow in zip(self._info, self._info_prior, strict=True)]
        b = [lam * v + keep * p for v, p in zip(self._b, self._b_prior, strict=True)]
        phi = features(u, z)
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
