"""Controller building blocks of the rig (Sections 4-5 of the paper), free of I/O.

Each block is a small deterministic object with explicit parameters (python-control
style). The per-tick methods work on plain Python floats and allocate nothing, so they fit
the 1 kHz loop; the per-hop controller runs once per touchdown.

:mod:`~hopper_rt.control.zvd`
    :class:`ZVDShaper`, the Zero Vibration and Derivative input shaper that sits in the
    forward path of the hip's flight-phase P position controller ("closed loop signal
    shaping", Fig. 9).
:mod:`~hopper_rt.control.lookup`
    :class:`SteadyStateLookup`, the steady-state feed-forward ``f_ss(T)`` (Eq. 20) and the
    performance envelope of demands it can serve.
:mod:`~hopper_rt.control.law`
    :class:`HopLaw`, the interface of a once-per-touchdown stance-command law.
:mod:`~hopper_rt.control.hop`
    :class:`HopController`, the paper law: the once-per-touchdown feed-forward + PI
    stance command with the adaptive ``K_P`` of Eq. 21 (Fig. 11), and its
    :class:`HopDecision`.
:mod:`~hopper_rt.control.model_law`
    :class:`ModelLaw`, the model law: a per-hop model of the period and the next
    touchdown speed from ``V_c`` and the touchdown speed, identified online
    (:mod:`~hopper_rt.control.quadratic`), solved for the demand, with a one-hop preview.
:mod:`~hopper_rt.control.phase`
    :class:`PhaseDetector`, the flight/stance state machine (accelerometer threshold in,
    stance timeout out, Sec. 4.1).
"""

from hopper_rt.control.hop import HopController, HopDecision, HopGains
from hopper_rt.control.law import HopLaw
from hopper_rt.control.lookup import SteadyStateLookup
from hopper_rt.control.model_law import ModelLaw, ModelLawParams
from hopper_rt.control.phase import (
    FLIGHT,
    LIFTOFF,
    NONE,
    STANCE,
    TOUCHDOWN,
    PhaseDetector,
)
from hopper_rt.control.zvd import ZVDShaper

__all__ = [
    "FLIGHT",
    "LIFTOFF",
    "NONE",
    "STANCE",
    "TOUCHDOWN",
    "HopController",
    "HopDecision",
    "HopGains",
    "HopLaw",
    "ModelLaw",
    "ModelLawParams",
    "PhaseDetector",
    "SteadyStateLookup",
    "ZVDShaper",
]
