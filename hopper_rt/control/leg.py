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

Running (Secs. 5.2-5.3), with the belt moving at ``v`` (m/s, + towards +x): the flight
controller predicts the touchdown from the ballistic flight of the hip, places the foot
ahead of the target foothold and, in the last ``sweep_s`` before touchdown, sweeps it at
the belt's speed, so it meets the belt without slipping. The target foothold is
``-v t_s / 2`` from under the hip (``t_s`` the stance timeout), so the belt carries the
foot through under the hip during stance; in stance the hip follows the belt's motion
(target ``x = x_td + v (t - t_td)``, with a feed-forward on ``v``) instead of holding the
foot under the hip.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hopper_rt.config.schema import FlightConfig, RigConfig, StanceConfig
from hopper_rt.control.zvd import ZVDShaper
from hopper_rt.kinematics import foot_under_hip, knee_for_reach


# Slotted, not frozen: built every tick, and a frozen dataclass sets each field through
# object.__setattr__ (1.2 us against 0.26 us for seven fields). Treat as immutable.
@dataclass(slots=True)
class JointCommand:
    """Valve volts and the references they track (rad)."""

    hip_v: float
    knee_v: float
    hip_ref_rad: float
    knee_ref_rad: float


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
    stance_s : float
        The stance's expected length (the stance timeout), for the foothold.
    """

    def __init__(self, flight: FlightConfig, stance: StanceConfig, rig: RigConfig,
                 dt_s: float, stance_s: float) -> None:
        self.flight_cfg, self.stance_cfg = flight, stance
        self.stance_s = stance_s
        self.home = (rig.home.hip_rad, rig.home.knee_rad)
        self._l1, self._l2 = rig.geometry.thigh_length_m, rig.geometry.shank_length_m
        h1, h2 = self.home
        self._home_z = -(self._l1 * math.cos(h1) + self._l2 * math.cos(h1 + h2))
        self.shaper = ZVDShaper(flight.zvd_freq_hz, flight.zvd_zeta, dt_s) if flight.zvd \
            else None
        self.shaper_reset(rig.home.hip_rad)

    def derived(self) -> dict[str, float]:
        """The constants derived at start-up: the home pose's foot depth and the ZVD's."""
        out = {"leg.home_z_m": self._home_z}
        if self.shaper is not None:
            out |= {f"leg.zvd.{k}": v for k, v in self.shaper.derived().items()}
        return out

    def shaper_reset(self, hip_rad: float) -> None:
        """Start the shaper from the hip angle now (at lift-off), so only the step from
        there to home is shaped."""
        if self.shaper is not None:
            self.shaper.reset(hip_rad)

    def flight(self, theta1: float, theta2: float, to_touchdown_s: float = math.inf,
               belt_m_s: float = 0.0, retract_m: float = 0.0) -> JointCommand:
        """Home-pose position control; with a moving belt, the foot sweep before the
        predicted touchdown (``to_touchdown_s`` from now); the foot ``retract_m`` higher
        under the hip than at the home pose (the model law's preview)."""
        hip_home, knee_home = self.home
        ref = self.shaper(hip_home) if self.shaper is not None else hip_home
        knee_ref = knee_home
        if belt_m_s != 0.0 or retract_m != 0.0:
            x = 0.0
            if belt_m_s != 0.0:
                early = min(max(to_touchdown_s, 0.0), self.stance_cfg.sweep_s)
                x = self.foothold_x(belt_m_s) - belt_m_s * early
            knee_ref = knee_for_reach(math.hypot(x, self._home_z + retract_m), self._l1,
                                      self._l2)
            ref += foot_under_hip(knee_ref, self._l1, self._l2, x) - hip_home
        f = self.flight_cfg
        return JointCommand(f.hip_kp_v_per_rad * (ref - theta1),
                            f.knee_kp_v_per_rad * (knee_ref - theta2), ref, knee_ref)

    def foothold_x(self, belt_m_s: float) -> float:
        """Where the foot meets the belt, m ahead (+x) of the hip: half a stance upstream."""
        return -0.5 * belt_m_s * self.stance_s

    def stance(self, theta1: float, theta2: float, v_c: float, since_touchdown_s: float = 0.0,
               belt_m_s: float = 0.0) -> JointCommand:
        """The knee at ``v_c``; the hip keeps the foot under the hip, or, with a moving
        belt, lets the belt carry it from the foothold."""
        s = self.stance_cfg
        x = 0.0
        hip_v = s.hip_feedforward * v_c
        if belt_m_s != 0.0:
            x = self.foothold_x(belt_m_s) + belt_m_s * since_touchdown_s
            hip_v += s.belt_feedforward_v_s_per_m * belt_m_s
        target = foot_under_hip(theta2, self._l1, self._l2, x)
        hip_v += s.hip_kp_v_per_rad * (target - theta1)
        return JointCommand(hip_v, v_c, target, theta2)
