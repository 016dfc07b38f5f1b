"""Errors of the logging subsystem: part of the project's tree (:mod:`hopper_rt.errors`).

Every message is one line saying what went wrong and with which file, so the CLI can print
it as it is.
"""

from __future__ import annotations

from hopper_rt.errors import HopperError


class LogError(HopperError):
    """A log cannot be written, read or recovered (bad path, not an MCAP file, a record
    that does not fit its topic, a writer process that failed)."""


class WriterLost(LogError):
    """The log writer can no longer keep the run's record (it died, stopped on an error,
    or stalled), found while the loop waited for room in the ring: the message is the
    fault, the same line the loop's health check gives."""


class TruncatedLogError(LogError):
    """A log ends before its summary (the run was killed); ``hopper-rt log recover`` or
    :func:`hopper_rt.mcaplog.recover` rewrites what it holds into a complete file."""


def one_line(text: object) -> str:
    """``text`` as a single line (newlines and runs of blanks folded to one space)."""
    return " ".join(str(text).split())
