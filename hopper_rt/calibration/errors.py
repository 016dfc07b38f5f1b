"""The calibration's errors (part of the project's tree, :mod:`hopper_rt.errors`)."""

from __future__ import annotations

from hopper_rt.errors import HopperError


class CalibrationError(HopperError):
    """The calibration cannot run or produced nothing usable."""


class CalibrationInterrupted(CalibrationError):
    """SIGINT or SIGTERM stopped a point (the valves were nulled and disarmed)."""

    def __init__(self, message: str, signal: int | None = None) -> None:
        super().__init__(message)
        self.signal = signal
