"""Raw readings <-> SI units, shared by every backend.

The forward direction (:meth:`Scaling.scale`) runs in the control loop once per tick, so
every factor is folded into a plain float when the :class:`Scaling` is built. The inverse
direction (``encoder_counts``, ``stringpot_counts``, ``accel_counts``, ``dac_code``) is what
a simulated device uses to turn the true state into the raw reading a real device would
give: rounding to whole counts *is* the quantisation, clamping *is* the range limit.

Conventions (``configs/rig.toml``, ``[rig.scaling]``):

- encoders: ``θ = sign (counts - zero) 2π / counts_per_rev``;
- string pot: ``volts = counts vref / 2**bits``, ``beam = (volts - volts_at_zero) rad_per_volt``;
- accelerometer: ``a = (counts - zero) / counts_per_g · g``, saturating at ±range_counts;
- DAC: ``2**bits`` codes over the full ±range, ``code`` in ``[-2**(bits-1), 2**(bits-1) - 1]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from drivers.base import RawSample
from hopper_rt.config.schema import ScalingConfig


# Slotted, not frozen: built every tick, and a frozen dataclass sets each field through
# object.__setattr__ (1.2 us against 0.26 us for seven fields). Treat as immutable.
@dataclass(slots=True)
class ScaledSample:
    """One tick of readings in SI units.

    Attributes
    ----------
    t_s : float
        Board time stamp, seconds.
    seq : int
        Sample sequence number, as in the :class:`~drivers.base.RawSample`.
    theta1_rad, theta2_rad : float
        Hip and knee joint angles, radians.
    beam_rad : float
        Beam angle from level, radians.
    accel_m_s2 : float
        Specific force along the hip body's vertical axis, m/s² (+g at rest).
    status : int
        Backend status flags, passed through.
    """

    t_s: float
    seq: int
    theta1_rad: float
    theta2_rad: float
    beam_rad: float
    accel_m_s2: float
    status: int


def _clamp(value: int, low: int, high: int) -> int:
    return low if value < low else high if value > high else value


class Scaling:
    """Converts raw readings to SI units and back, for one rig's scaling config.

    Parameters
    ----------
    cfg : ScalingConfig
        ``config.rig.scaling``.

    Attributes
    ----------
    encoder_lsb_rad : float
        One encoder count, radians.
    stringpot_lsb_v : float
        One string-pot ADC count, volts.
    accel_lsb_m_s2 : float
        One accelerometer count, m/s².
    dac_lsb_v : float
        One DAC code step, volts.
    """

    __slots__ = (
        "_accel_max",
        "_accel_zero",
        "_adc_max",
        "_beam_offset",
        "_beam_per_count",
        "_dac_max",
        "_dac_min",
        "_dac_range_v",
        "_hip_k",
        "_hip_zero",
        "_knee_k",
        "_knee_zero",
        "_rad_per_volt",
        "_volts_at_zero",
        "accel_lsb_m_s2",
        "dac_lsb_v",
        "encoder_lsb_rad",
        "stringpot_lsb_v",
    )

    def __init__(self, cfg: ScalingConfig) -> None:
        enc, pot, acc, dac = cfg.encoder, cfg.stringpot, cfg.accel, cfg.dac
        self.encoder_lsb_rad = 2.0 * math.pi / enc.counts_per_rev
        self._hip_k = enc.hip_sign * self.encoder_lsb_rad
        self._knee_k = enc.knee_sign * self.encoder_lsb_rad
        self._hip_zero = enc.hip_zero_counts
        self._knee_zero = enc.knee_zero_counts

        self.stringpot_lsb_v = pot.adc_vref_v / 2**pot.adc_bits
        self._adc_max = 2**pot.adc_bits - 1
        self._volts_at_zero = pot.volts_at_zero_rad
        self._rad_per_volt = pot.rad_per_volt
        # beam = counts * lsb * rpv - v0 * rpv: one multiply-add per tick.
        self._beam_per_count = self.stringpot_lsb_v * pot.rad_per_volt
        self._beam_offset = -pot.volts_at_zero_rad * pot.rad_per_volt

        self.accel_lsb_m_s2 = acc.g_m_s2 / acc.counts_per_g
        self._accel_zero = acc.zero_counts
        self._accel_max = acc.range_counts

        self.dac_lsb_v = 2.0 * dac.range_v / 2**dac.bits
        self._dac_range_v = dac.range_v
        self._dac_min = -(2 ** (dac.bits - 1))
        self._dac_max = 2 ** (dac.bits - 1) - 1

    # forward: raw -> SI, every tick ----------------------------------------------------
    def scale(self, raw: RawSample) -> ScaledSample:
        """Convert one raw sample to SI units.

        Parameters
        ----------
        raw : RawSample
            The readings of one tick.

        Returns
        -------
        ScaledSample
            Time in s, angles in rad, acceleration in m/s².
        """
        return ScaledSample(
            raw.board_time_us * 1e-6,
            raw.seq,
            (raw.hip_counts - self._hip_zero) * self._hip_k,
            (raw.knee_counts - self._knee_zero) * self._knee_k,
            raw.stringpot_counts * self._beam_per_count + self._beam_offset,
            (raw.accel_counts - self._accel_zero) * self.accel_lsb_m_s2,
            raw.status,
        )

    # inverse: SI -> raw, for simulated devices -----------------------------------------
    def encoder_counts(self, theta1_rad: float, theta2_rad: float) -> tuple[int, int]:
        """Hip and knee encoder counts of two joint angles (rad), rounded to a count."""
        return (
            round(theta1_rad / self._hip_k) + self._hip_zero,
            round(theta2_rad / self._knee_k) + self._knee_zero,
        )

    def stringpot_volts(self, beam_rad: float) -> float:
        """String-pot voltage (V) at a beam angle (rad); not clamped to the ADC range."""
        return self._volts_at_zero + beam_rad / self._rad_per_volt

    def stringpot_counts(self, volts: float) -> int:
        """ADC counts of a string-pot voltage (V), rounded and clamped to [0, 2**bits - 1]."""
        return _clamp(round(volts / self.stringpot_lsb_v), 0, self._adc_max)

    def accel_counts(self, a_m_s2: float) -> int:
        """Accelerometer reading of a specific force (m/s²), rounded and saturated."""
        counts = round(a_m_s2 / self.accel_lsb_m_s2 + self._accel_zero)
        return _clamp(counts, -self._accel_max, self._accel_max)

    def dac_code(self, volts: float) -> int:
        """DAC code of a command voltage (V), clamped to ±range_v and quantised."""
        volts = min(max(volts, -self._dac_range_v), self._dac_range_v)
        # +range_v itself is one code past the top: the last code is range_v - 1 LSB.
        return _clamp(round(volts / self.dac_lsb_v), self._dac_min, self._dac_max)

    def dac_volts(self, code: int) -> float:
        """Output voltage (V) of a DAC code."""
        return code * self.dac_lsb_v
