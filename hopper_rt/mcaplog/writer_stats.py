"""What a finished log reports: :class:`LogStats`, from :meth:`LogWriter.close`
(:mod:`~hopper_rt.mcaplog.writer`, which re-exports it).
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class LogStats:
    """How a log went, from :meth:`LogWriter.close`.

    Attributes
    ----------
    path : str
        The file.
    messages : dict of str to int
        Messages written per topic (``/loop``: the 1 Hz rows).
    ticks : int
        ``/loop/tick`` timings received.
    dropped : int
        Records the ring dropped because it was full.
    dropped_by_topic : dict of str to int
        The same per topic (topics without drops left out).
    ended : str
        ``"closed"``, ``"terminated"``, ``"parent-died"`` or ``"error"``.
    corrupt : int
        Ring slots that never passed their check (should be 0).
    bytes : int
        File size.
    cpu_s : float
        CPU time (user + system) of the writer process from the file's start to its end
        (its start-up imports left out).
    """

    path: str
    messages: dict[str, int] = field(default_factory=dict)
    ticks: int = 0
    dropped: int = 0
    dropped_by_topic: dict[str, int] = field(default_factory=dict)
    ended: str = "closed"
    corrupt: int = 0
    bytes: int = 0
    cpu_s: float = 0.0

    @property
    def total(self) -> int:
        """All messages written."""
        return sum(self.messages.values())
