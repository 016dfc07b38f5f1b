"""When a scenario event (``--at HOP:KEY=VALUE``) applies: one rule for run and replay.

An event for hop ``n`` applies in the flight before touchdown ``n`` (after touchdown
``n - 1``), so the ground never changes under a loaded foot; several due at once apply
in hop order. ``run`` applies each to the sim and the controller
(:class:`~hopper_rt.session.Session`); ``replay`` applies the belt events to the
controller at the same ticks (:mod:`replay.engine`), so a replayed run is told the belt
speed when the recorded one was.
"""

from __future__ import annotations

from collections.abc import Iterable

from hopper_rt.demand import ScenarioEvent
from hopper_rt.records import FLIGHT, StateRecord

__all__ = ["ScenarioSchedule"]


class ScenarioSchedule:
    """The events of one run still to apply, in hop order.

    Parameters
    ----------
    events : iterable of ScenarioEvent
        The run's events, in any order.
    """

    def __init__(self, events: Iterable[ScenarioEvent]) -> None:
        self.pending: list[ScenarioEvent] = sorted(events, key=lambda e: e.hop)

    def pop_due(self, hops: int, state: StateRecord | None) -> ScenarioEvent | None:
        """The next event due now, taken off the schedule, or None.

        Parameters
        ----------
        hops : int
            Touchdowns the controller has seen (``HopperController.hops``).
        state : StateRecord or None
            This tick's state (None: a tick that estimated none, e.g. a faulted one).
        """
        pending = self.pending
        if (pending and hops >= pending[0].hop and state is not None
                and state.phase == FLIGHT):
            return pending.pop(0)
        return None
