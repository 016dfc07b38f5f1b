"""State estimation from the scaled sensors: beam and leg kinematics, filtered speeds.

Kinematics (x forward, z up; the hip body is kept level, see ``docs/sim.md``):

.. math::

    z_{hip} = h_{pivot} + L \\sin\\beta, \\qquad x_{hip} = L (\\cos\\beta - 1)

    x_f = l_1 \\sin\\theta_1 + l_2 \\sin(\\theta_1 + \\theta_2), \\qquad
    z_f = -l_1 \\cos\\theta_1 - l_2 \\cos(\\theta_1 + \\theta_2) - r

with ``β`` the beam angle, ``θ1``, ``θ2`` the relative joint angles and ``r`` the foot
radius; the foot's height above the ground is ``z_hip + z_f`` (negative: the pad is
compressed).

Speeds. The hip's vertical speed comes from a steady-state Kalman filter on
``[z, ż]`` driven by the accelerometer (specific force minus g is the vertical
acceleration of the level hip) and corrected by the string-pot height: differentiating
the string pot alone at 1 kHz turns its 0.1 mrad noise into tenths of a metre per second,
while the accelerometer alone drifts; the filter takes the accelerometer at high and the
string pot at low frequency, with a crossover set by the two noise levels. The joint
rates are encoder differences through a first-order low-pass (one count is 0.38 mrad, a
0.38 rad/s step at 1 kHz); the cutoff keeps the flight P loops' band (a few hertz) and
drops the quantisation steps.
"""

from __future__ import annotations

import math

from drivers.scaling import ScaledSample
from hopper_rt.config.schema import EstimatorConfig, RigConfig
from hopper_rt.records import StateRecord


def steady_kalman_gain(dt_s: float, accel_noise: float, height_noise: float) -> tuple:
    """Steady-state Kalman gain ``(k_z, k_v)`` for ``[z, ż]`` with an acceleration input
    of white noise ``accel_noise`` (m/s²) and height measurements of noise
    ``height_noise`` (m), sampled every ``dt_s`` (s); ``k_z`` is dimensionless, ``k_v`` in
    1/s.

    Notes
    -----
    For this filter (predict with a piecewise-constant acceleration, correct with the
    height) the steady gains are the alpha-beta filter's (Kalata 1984): with the tracking
    index ``λ = σ_a dt² / σ_z`` and ``r = (4 + λ - sqrt(λ² + 8 λ)) / 4``,

    .. math:: α = 1 - r^2, \\qquad β = 2 (1 - r)^2, \\qquad k_z = α, \\quad k_v = β / dt .

    ``λ`` is small (1.7e-3 by default), so ``1 - r`` is written without the cancellation:
    ``d = 1 - r = 2 λ / (sqrt(λ² + 8 λ) + λ)``, ``α = d (2 - d)``, ``β = 2 d²``. Only
    ``+ - × ÷ √`` remain, which IEEE 754 rounds the same on every machine (no LAPACK, whose
    bits change with the BLAS kernels: replay relies on it), and the result is within an
    ulp of the exact gains at the defaults and a few ulps over the config's ranges (tests
    check both against an 80-digit Riccati iteration; SciPy's solver was thousands off).
    """
    lam = accel_noise * dt_s * dt_s / height_noise
    d = 2.0 * lam / (math.sqrt(lam * (lam + 8.0)) + lam)
    return d * (2.0 - d), 2.0 * d * d / dt_s


class StateEstimator:
    """Turns a :class:`ScaledSample` per tick into a :class:`StateRecord`.

    Parameters
    ----------
    rig : RigConfig
        Geometry (beam, links, foot, pivot).
    cfg : EstimatorConfig
        Filter noise levels and cutoff.
    dt_s : float
        Control period.
    g_m_s2 : float
        Gravity subtracted from the accelerometer.
    """

    def __init__(self, rig: RigConfig, cfg: EstimatorConfig, dt_s: float, g_m_s2: float):
        g = rig.geometry
        self._beam, self._pivot = g.beam_length_m, g.pivot_height_m
        self._l1, self._l2, self._r = g.thigh_length_m, g.shank_length_m, g.foot_radius_m
        self._dt, self._g = dt_s, g_m_s2
        self._kz, self._kv = steady_kalman_gain(dt_s, cfg.accel_noise_m_s2, cfg.height_noise_m)
        tau = 1.0 / (2.0 * math.pi * cfg.joint_rate_cutoff_hz)
        self._alpha = dt_s / (tau + dt_s)
        self._z = math.nan
        self._v = 0.0
        self._theta1 = self._theta2 = math.nan  # last joint angles, rad
        self._rate1 = self._rate2 = 0.0  # filtered joint rates, rad/s

    def derived(self) -> dict[str, float]:
        """The constants derived at start-up (the log's ``derived`` record)."""
        return {"estimator.k_z": self._kz, "estimator.k_v_per_s": self._kv,
                "estimator.joint_rate_alpha": self._alpha}

    def hip_height(self, beam_rad: float) -> float:
        """Hip joint height above the ground surface for a beam angle, m."""
        return self._pivot + self._beam * math.sin(beam_rad)

    def foot_relative(self, theta1: float, theta2: float) -> tuple[float, float]:
        """Foot contact point relative to the hip joint ``(x, z)``, m."""
        l1, l2, t12 = self._l1, self._l2, theta1 + theta2
        return (l1 * math.sin(theta1) + l2 * math.sin(t12),
                -l1 * math.cos(theta1) - l2 * math.cos(t12) - self._r)

    def update(self, s: ScaledSample, phase: int) -> StateRecord:
        """One tick: kinematics, the height-speed filter and the joint rates.

        :meth:`hip_height`, :meth:`foot_relative` and :meth:`_update_rates` written out
        (the same operations in the same order: old logs replay bit for bit), as this runs
        every tick and three calls cost a tenth of it.
        """
        beam, theta1, theta2 = s.beam_rad, s.theta1_rad, s.theta2_rad
        z_meas = self._pivot + self._beam * math.sin(beam)
        if self._z != self._z:  # first sample: start the filter at the measurement
            self._z = z_meas
        # Predict with the accelerometer, correct with the string-pot height.
        dt = self._dt
        acc = s.accel_m_s2 - self._g
        z = self._z + self._v * dt + 0.5 * acc * dt * dt
        v = self._v + acc * dt
        innovation = z_meas - z
        z = self._z = z + self._kz * innovation
        self._v = v + self._kv * innovation
        last1 = self._theta1
        if last1 == last1:  # the joint rates, low-passed differences
            a, inv = self._alpha, 1.0 / dt
            r1, r2 = self._rate1, self._rate2
            self._rate1 = r1 + a * ((theta1 - last1) * inv - r1)
            self._rate2 = r2 + a * ((theta2 - self._theta2) * inv - r2)
        self._theta1, self._theta2 = theta1, theta2
        l1, l2, t12 = self._l1, self._l2, theta1 + theta2
        fx = l1 * math.sin(theta1) + l2 * math.sin(t12)
        fz = -l1 * math.cos(theta1) - l2 * math.cos(t12) - self._r
        # Positional (field order: t_s, phase, beam, θ1, θ2, hip z, hip ż, foot x, z, height,
        # leg length, θ1 and θ2 rates, accel): keywords cost a tenth of the tick here.
        return StateRecord(s.t_s, phase, beam, theta1, theta2, z, self._v,
                           fx, fz, z + fz, math.hypot(fx, fz), self._rate1, self._rate2,
                           s.accel_m_s2)

    def _update_rates(self, theta1: float, theta2: float) -> None:
        last1 = self._theta1
        if last1 == last1:
            a, inv = self._alpha, 1.0 / self._dt
            r1, r2 = self._rate1, self._rate2
            self._rate1 = r1 + a * ((theta1 - last1) * inv - r1)
            self._rate2 = r2 + a * ((theta2 - self._theta2) * inv - r2)
        self._theta1, self._theta2 = theta1, theta2
