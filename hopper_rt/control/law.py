"""The hop law interface: what decides the stance command once per touchdown.

Two laws implement it, chosen by ``[controller.hop] law``
(:func:`hopper_rt.control.controller.make_hop_controller`): ``paper``
(:class:`~hopper_rt.control.hop.HopController`, Fig. 11) and ``model``
(:class:`~hopper_rt.control.model_law.ModelLaw`); the calibration's transient stage has a
dithering one of its own (:class:`~hopper_rt.calibration.transient.DitherLaw`). A law is
deterministic and does no I/O: :class:`~hopper_rt.control.controller.HopperController` calls it
at each touchdown and logs what it returns and, after the call, its ``model_record`` and
``events``.
"""

from __future__ import annotations

from typing import Protocol

from hopper_rt.control.lookup import SteadyStateLookup
from hopper_rt.records import EventRecord, HopRecord, ModelRecord


class HopLaw(Protocol):
    """A once-per-touchdown stance-command law.

    Attributes
    ----------
    name : str
        ``paper``, ``model``, ...: logged in every ``HopRecord.law``.
    lookup : SteadyStateLookup
        The steady-state lookup; its envelope limits the demands.
    hops : int
        Touchdowns seen.
    model_record : ModelRecord or None
        After a touchdown: the law's model, if it has one and the touchdown changed it.
    events : tuple of EventRecord
        After a touchdown: what the law has to say (warnings), usually nothing.
    """

    name: str
    lookup: SteadyStateLookup
    hops: int
    model_record: ModelRecord | None
    events: tuple[EventRecord, ...]

    def derived(self) -> dict[str, float]:
        """The constants the law derived at start-up, by name (the log's ``derived``
        record; replay recomputes and compares them)."""
        ...

    def on_touchdown(self, t_s: float, next_demand_s: float, belt_speed_m_s: float = 0.0,
                     touchdown_speed_m_s: float = float("nan"),
                     following_demand_s: float = float("nan"),
                     peak_accel_m_s2: float = float("nan")) -> HopRecord:
        """Close the hop that just ended and decide the stance starting now.

        Parameters
        ----------
        t_s : float
            Touchdown time on the board's clock, s.
        next_demand_s : float
            Demanded period of the hop starting now, s.
        belt_speed_m_s : float
            Treadmill speed (the speed offset's input), m/s.
        touchdown_speed_m_s : float
            Estimated downward hip speed at this touchdown, m/s.
        following_demand_s : float
            Demanded period of the hop after it, s (NaN: unknown).
        peak_accel_m_s2 : float
            The largest accelerometer reading (absolute) over the hop that just ended,
            m/s² (NaN: unknown).
        """
        ...
