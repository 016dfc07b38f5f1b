"""What a backend can do beyond ``read()`` and ``write()``, declared, not guessed.

As ros2_control's hardware interfaces export what they provide, a backend class lists its
capabilities in :attr:`~drivers.base.Backend.provides`; the session code asks
:func:`provides`, never the backend's attributes. Each capability is a small protocol: the
contract kit (:mod:`drivers.testing`) checks that a backend declaring one implements it,
and that the log topics it declares (:attr:`~drivers.base.Backend.topics`) agree.

Capabilities
------------
:class:`SimulatedPlant`
    A simulated rig: its world changes mid-run (``--at`` scenario events), its ground
    truth is logged on ``/sim/truth``, its constructor takes the session's ``seed=``,
    ``ground=`` and ``belt_speed_m_s=``, and a study may run it unlogged or in parallel
    workers (nothing physical moves).
:class:`LinkHealth`
    A backend behind a link (the serial I/O board): its health record goes on
    ``/loop/link`` once a second, and its counters into the run's summary.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

__all__ = ["CAPABILITY_TOPICS", "LinkHealth", "SimulatedPlant", "provides"]


@runtime_checkable
class SimulatedPlant(Protocol):
    """A simulated rig whose world a scenario changes and whose truth is logged.

    The constructor takes ``seed: int | None``, ``ground: str | None`` and
    ``belt_speed_m_s: float | None`` (None: the backend's config); the session passes them.
    """

    def set_ground(self, ground: str) -> None:
        """Switch the ground to a named preset (``"hard"``, ``"soft"``)."""

    def set_belt_speed(self, speed_m_s: float) -> None:
        """Set the treadmill belt's speed, m/s."""

    def truth(self) -> Any:
        """The ground truth now: a record of ``/sim/truth`` (``t_s`` its sim time, s)."""


@runtime_checkable
class LinkHealth(Protocol):
    """A backend behind a link whose health is logged and summarised."""

    def link_record(self) -> Any:
        """The ``/loop/link`` record now (``t_s`` its board time, s), or None before the
        first sample."""

    def link_summary(self) -> dict:
        """The link's counters and round-trip figures over the session, for the run's
        summary (plain JSON values)."""


#: The log topic each capability adds (a backend declaring one declares its topic too).
CAPABILITY_TOPICS: dict[type, str] = {SimulatedPlant: "/sim/truth", LinkHealth: "/loop/link"}


def provides(backend: Any, capability: type) -> bool:
    """Whether ``backend`` (a backend or its class) declares ``capability``."""
    cls = backend if isinstance(backend, type) else type(backend)
    return capability in getattr(cls, "provides", ())
