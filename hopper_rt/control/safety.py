"""Safety: clamp every command, and turn implausible data into faults.

Clamps (every tick, whatever the controller asked): each valve command is limited to the
DAC range, and a command that would drive a joint further past its soft stroke limit is
zeroed (a positive valve command extends the cylinder and raises the joint angle).

Faults (any one latches the safe state in the same tick, see :mod:`hopper_rt.loop`): a
non-finite reading or command, a joint angle beyond its soft limit by more than the sensor
margin (the leg cannot be there: the sensor or its wiring is wrong), a beam angle outside
its plausible range, an accelerometer reading beyond its limit, and the encoders and the
string pot disagreeing (together they put the foot deeper in the ground or higher above
it than the rig allows), and a frozen sensor (:class:`FreezeWatch`).
"""

from __future__ import annotations

import math

from drivers.base import RawSample
from drivers.scaling import ScaledSample
from hopper_rt.config.schema import SafetyConfig


class Safety:
    """The clamps and sensor checks of one rig (see the module docstring)."""

    def __init__(self, cfg: SafetyConfig, dac_range_v: float) -> None:
        self.cfg = cfg
        self._v = dac_range_v
        m = cfg.sensor_margin_rad
        self._hip = (cfg.hip_soft_min_rad, cfg.hip_soft_max_rad)
        self._knee = (cfg.knee_soft_min_rad, cfg.knee_soft_max_rad)
        self._hip_sensor = (cfg.hip_soft_min_rad - m, cfg.hip_soft_max_rad + m)
        self._knee_sensor = (cfg.knee_soft_min_rad - m, cfg.knee_soft_max_rad + m)
        # The no-fault path's bounds as plain floats: no tuples built per tick.
        self._h0, self._h1 = self._hip_sensor
        self._k0, self._k1 = self._knee_sensor
        self._b0, self._b1 = cfg.beam_min_rad, cfg.beam_max_rad
        self._accel_limit = cfg.accel_limit_m_s2

    def check_sample(self, s: ScaledSample) -> str | None:
        """A fault description if the sample cannot be right, else None."""
        if (self._h0 <= s.theta1_rad <= self._h1 and self._k0 <= s.theta2_rad <= self._k1
                and self._b0 <= s.beam_rad <= self._b1
                and abs(s.accel_m_s2) <= self._accel_limit):  # (NaN fails each test)
            return None
        return self._sample_fault(s)

    def _sample_fault(self, s: ScaledSample) -> str | None:
        """The first failing check of :meth:`check_sample`, named."""
        for name, value, (low, high) in (
            ("theta1 (hip encoder)", s.theta1_rad, self._hip_sensor),
            ("theta2 (knee encoder)", s.theta2_rad, self._knee_sensor),
            ("beam angle (string pot)", s.beam_rad, (self.cfg.beam_min_rad,
                                                     self.cfg.beam_max_rad)),
        ):
            if not low <= value <= high:  # also catches NaN
                return (f"sensor out of range: {name} = {value:.4g} rad, "
                        f"plausible {low:.3g}..{high:.3g} rad")
        limit = self.cfg.accel_limit_m_s2
        if not abs(s.accel_m_s2) <= limit:
            return f"sensor out of range: accelerometer {s.accel_m_s2:.4g} m/s^2, limit {limit:g}"
        return None

    def check_state(self, foot_height_m: float) -> str | None:
        """A fault description when the encoders (the leg) and the string pot (the hip's
        height) put the foot where it cannot be, else None."""
        depth, height = self.cfg.foot_depth_limit_m, self.cfg.foot_height_limit_m
        if not -depth <= foot_height_m <= height:
            where = "below" if foot_height_m < 0 else "above"
            return (f"encoder/string-pot disagreement: the foot would be "
                    f"{abs(foot_height_m):.3f} m {where} the ground (plausible "
                    f"-{depth:g}..{height:g} m)")
        return None

    def clamp(self, hip_v: float, knee_v: float, theta1: float,
              theta2: float) -> tuple[float, float, bool]:
        """``(hip_v, knee_v, clamped)``: DAC range and soft stroke limits applied.

        Raises
        ------
        ValueError
            On a non-finite command: the caller treats it as a fault.
        """
        if not (math.isfinite(hip_v) and math.isfinite(knee_v)):
            raise ValueError(f"non-finite valve command: hip {hip_v!r} V, knee {knee_v!r} V")
        h = self._limit(hip_v, theta1, self._hip)
        k = self._limit(knee_v, theta2, self._knee)
        return h, k, (h != hip_v or k != knee_v)

    def _limit(self, volts: float, angle: float, soft: tuple[float, float]) -> float:
        v = self._v
        volts = v if volts > v else (-v if volts < -v else volts)
        if (angle >= soft[1] and volts > 0.0) or (angle <= soft[0] and volts < 0.0):
            return 0.0
        return volts


class FreezeWatch:
    """Frozen sensors: a channel that stopped updating while the leg moves.

    A board that lost a sensor may keep sending its last good reading (``docs/protocol.md``),
    and a stuck ADC or encoder interface repeats one code. The string pot and the
    accelerometer carry tens of counts of noise, so one code for ``analog_freeze_s`` is a
    dead channel. An encoder may stand still legitimately, but not while its valve is
    driven at ``encoder_freeze_min_v`` or more: a count unchanged for ``encoder_freeze_s``
    under such a command is a dead encoder (the P loop would otherwise drive the joint to
    its stroke end on a reading that never moves). Times are the board's sample times.
    """

    def __init__(self, cfg: SafetyConfig) -> None:
        self.analog_s = cfg.analog_freeze_s
        self.encoder_s = cfg.encoder_freeze_s
        self.min_v = cfg.encoder_freeze_min_v
        # Per channel (hip, knee, string pot, accel): the last reading and when it last
        # changed, s. Plain attributes: the check runs every tick and allocates nothing
        # unless it finds a fault.
        self._started = False
        self._hip = self._knee = self._pot = self._acc = 0
        self._hip_t = self._knee_t = self._pot_t = self._acc_t = 0.0

    def check(self, raw: RawSample, hip_v: float, knee_v: float) -> str | None:
        """A fault description when a channel is frozen, else None. ``hip_v`` and
        ``knee_v`` are the valve commands in effect since the previous sample."""
        t = raw.board_time_us * 1e-6
        hip, knee, pot, acc = (raw.hip_counts, raw.knee_counts, raw.stringpot_counts,
                               raw.accel_counts)
        if not self._started:
            self._started = True
            self._hip, self._knee, self._pot, self._acc = hip, knee, pot, acc
            self._hip_t = self._knee_t = self._pot_t = self._acc_t = t
            return None
        if hip != self._hip or abs(hip_v) < self.min_v:
            self._hip_t = t
        if knee != self._knee or abs(knee_v) < self.min_v:
            self._knee_t = t
        if pot != self._pot:
            self._pot_t = t
        if acc != self._acc:
            self._acc_t = t
        self._hip, self._knee, self._pot, self._acc = hip, knee, pot, acc
        if self.analog_s > 0.0:
            if t - self._pot_t >= self.analog_s:
                return self._analog("string pot ADC", pot, t - self._pot_t)
            if t - self._acc_t >= self.analog_s:
                return self._analog("accelerometer", acc, t - self._acc_t)
        if self.encoder_s > 0.0:
            if t - self._hip_t >= self.encoder_s:
                return self._encoder("hip", hip, t - self._hip_t)
            if t - self._knee_t >= self.encoder_s:
                return self._encoder("knee", knee, t - self._knee_t)
        return None

    def _analog(self, name: str, counts: int, for_s: float) -> str:
        return (f"sensor frozen: {name} reads {counts} counts, unchanged for "
                f"{for_s * 1e3:.0f} ms (limit {self.analog_s * 1e3:g} ms)")

    def _encoder(self, name: str, counts: int, for_s: float) -> str:
        return (f"sensor frozen: {name} encoder reads {counts} counts, "
                f"unchanged for {for_s * 1e3:.0f} ms while its valve "
                f"was driven at {self.min_v:g} V or more")
