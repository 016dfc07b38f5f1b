"""The Zero Vibration and Derivative (ZVD) input shaper (Singer & Seering).

A ZVD shaper convolves the reference with three impulses so that a lightly damped
second-order mode of natural frequency ``f`` and damping ratio ``ζ`` is left with no
residual vibration, and with zero derivative of the residual with respect to frequency (so
it tolerates an error in ``f``). With the damped period and the per-half-cycle decay

.. math::

    T_d = \\frac{1}{f \\sqrt{1 - ζ^2}}, \\qquad
    K = \\exp\\left(\\frac{-ζ π}{\\sqrt{1 - ζ^2}}\\right)

the impulses are

=============  =====================
time           amplitude
=============  =====================
``0``          ``1 / (1 + K)²``
``T_d / 2``    ``2K / (1 + K)²``
``T_d``        ``K² / (1 + K)²``
=============  =====================

The amplitudes sum to one, so the shaper has unit DC gain and a shaped step settles on the
unshaped target after ``T_d``.

Discretisation: the shaper runs at the loop's sample time ``dt``. The middle impulse is
placed ``n1 = round(T_d / (2 dt))`` samples after the first (at least one) and the last
``n2 = 2 n1`` samples after it. Keeping the spacing equal (rather than rounding ``T_d / dt``
on its own) keeps the shaper an exact ZVD, the ZV shaper convolved with itself, for the
nearby damped period ``2 n1 dt``; the frequency error this makes is at most
``dt / T_d`` and the ZVD's flat notch absorbs it. The delays actually used are exposed as
:attr:`ZVDShaper.delays_samples`, :attr:`ZVDShaper.impulses` and :attr:`ZVDShaper.delay_s`.

In the rig's flight controller the shaper sits in the forward path of the hip actuator's
P position controller, ahead of the error junction ("closed loop signal shaping", Fig. 9):
``V = K_p (zvd(y_d) - y)``.
"""

from __future__ import annotations

import math

from hopper_rt.errors import ModelError


class ZVDShaper:
    """Per-tick ZVD input shaper with a ring-buffer history.

    Parameters
    ----------
    freq_hz : float
        Natural (undamped) frequency ``f`` of the mode to cancel, Hz; ``> 0``.
    zeta : float
        Damping ratio ``ζ`` of that mode, ``0 <= ζ < 1``.
    dt_s : float
        Sample time of the loop that calls the shaper, s; small enough that the middle
        impulse is at least one sample late (``round(T_d / (2 dt)) >= 1``).

    Notes
    -----
    The history starts filled with ``0.0``; call :meth:`reset` with the current position
    before the first use so that the shaper outputs that position until the reference
    moves. ``__call__`` does three multiplications and no allocation.

    Examples
    --------
    >>> shaper = ZVDShaper(8.0, 0.05, 0.001)
    >>> shaper.delays_samples
    (0, 63, 126)
    >>> shaper.reset(0.2)
    >>> round(shaper(0.2), 12)
    0.2
    """

    __slots__ = ("_a0", "_a1", "_a2", "_buf", "_dt", "_i", "_len", "_n1", "_n2", "_td")

    def __init__(self, freq_hz: float, zeta: float, dt_s: float) -> None:
        if not (math.isfinite(freq_hz) and freq_hz > 0.0):
            raise ModelError(f"ZVD frequency freq_hz = {freq_hz!r}: must be > 0")
        if not (math.isfinite(zeta) and 0.0 <= zeta < 1.0):
            raise ModelError(f"ZVD damping ratio zeta = {zeta!r}: must be in [0, 1)")
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ModelError(f"ZVD sample time dt_s = {dt_s!r}: must be > 0")
        root = math.sqrt(1.0 - zeta * zeta)
        self._td = 1.0 / (freq_hz * root)
        n1 = round(0.5 * self._td / dt_s)
        if n1 < 1:
            raise ModelError(
                f"ZVD half damped period {0.5 * self._td!r} s rounds to zero samples of "
                f"dt_s = {dt_s!r} s: the impulses cannot be separated"
            )
        k = math.exp(-zeta * math.pi / root)
        norm = (1.0 + k) * (1.0 + k)  # a product, not pow(): exact on every libm
        self._a0 = 1.0 / norm
        self._a1 = 2.0 * k / norm
        self._a2 = k * k / norm
        self._n1 = n1
        self._n2 = 2 * n1
        self._dt = dt_s
        self._len = self._n2 + 1
        self._buf = [0.0] * self._len
        self._i = 0  # slot the next input goes to

    def __call__(self, reference: float) -> float:
        """Push one reference sample and return the shaped one.

        Parameters
        ----------
        reference : float
            Unshaped reference ``y_d[k]`` (any unit).

        Returns
        -------
        float
            ``A0 y_d[k] + A1 y_d[k - n1] + A2 y_d[k - n2]``, same unit.
        """
        buf = self._buf
        n = self._len
        i = self._i
        buf[i] = reference
        j1 = i - self._n1
        if j1 < 0:
            j1 += n
        j2 = i + 1  # k - n2 is the oldest slot, the one written next
        if j2 == n:
            j2 = 0
        self._i = j2
        return self._a0 * reference + self._a1 * buf[j1] + self._a2 * buf[j2]

    def reset(self, value: float = 0.0) -> None:
        """Fill the whole history with ``value``.

        After ``reset(y)`` the shaper behaves as if the reference had been ``y`` forever: a
        shaper started at the current position outputs that position.
        """
        buf = self._buf
        for j in range(self._len):
            buf[j] = value
        self._i = 0

    def derived(self) -> dict[str, float]:
        """The constants derived at start-up: the amplitudes and the middle delay."""
        return {"a0": self._a0, "a1": self._a1, "a2": self._a2, "n1_samples": self._n1}

    @property
    def impulses(self) -> list[tuple[float, float]]:
        """The three impulses as ``(time_s, amplitude)``, at the rounded sample times."""
        return [
            (0.0, self._a0),
            (self._n1 * self._dt, self._a1),
            (self._n2 * self._dt, self._a2),
        ]

    @property
    def delays_samples(self) -> tuple[int, int, int]:
        """Impulse delays in samples of ``dt``: ``(0, n1, 2 n1)``."""
        return (0, self._n1, self._n2)

    @property
    def delay_s(self) -> float:
        """Total delay of the shaper, ``2 n1 dt``, s (the ideal is ``T_d``)."""
        return self._n2 * self._dt

    @property
    def damped_period_s(self) -> float:
        """Ideal damped period ``T_d = 1 / (f sqrt(1 - ζ²))`` before rounding, s."""
        return self._td
