"""Joint-level commands of the two states (Secs. 4.2-4.3).

Flight: position control back to the home pose. The hip's reference goes through a ZVD
shaper in the forward path of its P controller ("closed-loop signal shaping", Fig. 9),
so the step from where stance left the hip to home does not ring the hydraulic leg; the
knee has a plain P controller (Sec. 4.2 found shaping unnecessary there).

Stance: the knee valve is held at the hop's ``V_c``. The paper says only that the leg is
extended; with the hip held, an extending knee would drag the foot forward against the
ground's friction and stall, so the hip tracks the angle that keeps the foot under the hip
for the current knee angle, with a feed-forward proportional to ``V_c``. (Departure:
the paper does not describe the hip in stance.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hopper_rt.config.schema import FlightConfig, RigConfig, StanceConfig
from hopper_rt.control.zvd import ZVDShaper


@dataclass(frozen=True, slots=True)
class JointCommand:
    """Valve volts and the references they track (rad)."""

    hip_v: float
    knee_v: float
    hip_ref_rad: float
    knee_ref_rad: float


def foot_under_hip(theta2: float, l1: float, l2: float) -> float:
    """The hip angle θ1 (rad) that puts the foot straight under the hip for knee angle
    ``θ2``: ``l1 sin θ1 + l2 sin(θ1 + θ2) = 0``, so
    ``tan θ1 = -l2 sin θ2 / (l1 + l2 cos θ2)``."""
    return math.atan2(-l2 * math.sin(theta2), l1 + l2 * math.cos(theta2))


class LegController:
    """Flight and stance joint commands (see the module docstring).

    Parameters
    ----------
    flight, stance : FlightConfig, StanceConfig
        Gains and the shaper's mode.
    rig : RigConfig
        Link lengths and the home pose.
    dt_s : float
        Control period.
    """

    def __init__(self, flight: FlightConfig, stance: StanceConfig, rig: RigConfig,
                 dt_s: float) -> None:
        self.flight_cfg, self.stance_cfg = flight, stance
        self.home = (rig.home.hip_rad, rig.home.knee_rad)
        self._l1, self._l2 = rig.geometry.thigh_length_m, rig.geometry.shank_length_m
        self.shaper = ZVDShaper(flight.zvd_freq_hz, flight.zvd_zeta, dt_s) if flight.zvd \
            else None
        self.shaper_reset(rig.home.hip_rad)

    def shaper_reset(self, hip_rad: float) -> None:
        """Start the shaper from the hip angle now (at lift-off), so only the step from
        there to home is shaped."""
        if self.shaper is not None:
            self.shaper.reset(hip_rad)

    def flight(self, theta1: float, theta2: float) -> JointCommand:
        """Home-pose position control."""
        hip_home, knee_home = self.home
        ref = self.shaper(hip_home) if self.shaper is not None else hip_home
        f = self.flight_cfg
        return JointCommand(f.hip_kp_v_per_rad * (ref - theta1),
                            f.knee_kp_v_per_rad * (knee_home - theta2), ref, knee_home)

    def stance(self, theta1: float, theta2: float, v_c: float) -> JointCommand:
        """The knee at ``v_c``; the hip keeps the foot under the hip."""
        target = foot_under_hip(theta2, self._l1, self._l2)
        s = self.stance_cfg
        hip_v = s.hip_kp_v_per_rad * (target - theta1) + s.hip_feedforward * v_c
        return JointCommand(hip_v, v_c, target, theta2)
