"""The leg's planar kinematics: pure geometry of the thigh and shank, below both the
controller (:mod:`hopper_rt.control.leg`) and the sim's experiments
(:mod:`drivers.sim.fidelity`), which share it.

Angles in radians (``θ1`` the hip, ``θ2`` the knee, as the encoders read them), lengths in
metres (``l1`` the thigh, ``l2`` the shank).
"""

from __future__ import annotations

import math

__all__ = ["foot_under_hip", "knee_for_reach"]


def foot_under_hip(theta2: float, l1: float, l2: float, x_m: float = 0.0) -> float:
    """The hip angle θ1 (rad) that puts the foot ``x_m`` ahead of the hip (straight under
    it by default) for knee angle ``θ2``.

    ``l1 sin θ1 + l2 sin(θ1 + θ2) = A sin θ1 + B cos θ1 = x`` with ``A = l1 + l2 cos θ2``,
    ``B = l2 sin θ2``, so ``θ1 = asin(x / R) - atan2(B, A)``, ``R = √(A² + B²)``; for
    ``x = 0``, ``tan θ1 = -l2 sin θ2 / (l1 + l2 cos θ2)``.
    """
    a, b = l1 + l2 * math.cos(theta2), l2 * math.sin(theta2)
    r = math.hypot(a, b)
    ratio = max(-1.0, min(1.0, x_m / r))
    return math.asin(ratio) - math.atan2(b, a)


def knee_for_reach(reach_m: float, l1: float, l2: float) -> float:
    """The knee angle θ2 (rad, bent back: negative) that makes the hip-foot distance
    ``reach_m``: ``reach² = l1² + l2² + 2 l1 l2 cos θ2``."""
    c = (reach_m * reach_m - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
    return -math.acos(max(-1.0, min(1.0, c)))
