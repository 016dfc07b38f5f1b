"""The constants a controller derives at start-up, as the log records them (exact hex
floats), and how a replay's own compare with them.

A run writes :meth:`hopper_rt.control.controller.HopperController.derived_constants` to its log's
``derived`` metadata record (:func:`as_metadata`); replay rebuilds the controller, derives
them again and compares (:func:`compare`): a constant that differs (a gain computed by
other arithmetic, or by a library whose bits changed) is the first thing to name when a
replayed command differs from the recorded one.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from hopper_rt.environment import ENVIRONMENT_METADATA, environment

__all__ = ["DERIVED_METADATA", "ConstantDiff", "as_metadata", "compare", "from_metadata",
           "replay_records"]

DERIVED_METADATA = "derived"  #: the log's metadata record of the derived constants


def replay_records(controller) -> dict[str, dict[str, str]]:
    """The two metadata records a replay checks, for a log's start: the environment
    (:func:`hopper_rt.environment.environment`) and the controller's derived constants."""
    return {ENVIRONMENT_METADATA: environment(),
            DERIVED_METADATA: as_metadata(controller.derived_constants())}


def as_metadata(values: dict[str, float]) -> dict[str, str]:
    """Each value as an exact string: ``float.hex()`` for floats, decimal for ints."""
    return {k: (v.hex() if isinstance(v, float) else str(v)) for k, v in values.items()}


def from_metadata(record: dict[str, str]) -> dict[str, float]:
    """The values of an :func:`as_metadata` record (an unreadable value is NaN, which
    then compares as a difference)."""
    out = {}
    for key, text in record.items():
        try:
            out[key] = float.fromhex(text) if "0x" in text or "inf" in text or "nan" in text \
                else float(int(text))
        except (ValueError, OverflowError):
            out[key] = math.nan
    return out


@dataclass(frozen=True)
class ConstantDiff:
    """One derived constant that differs between the recording and the replay."""

    name: str
    recorded: float | None  # None: not in the log
    replayed: float | None  # None: this code derives no such constant

    @property
    def ulps(self) -> int | None:
        """The distance in units in the last place (None when one side is missing or
        not finite)."""
        a, b = self.recorded, self.replayed
        if a is None or b is None or not (math.isfinite(a) and math.isfinite(b)):
            return None
        return abs(_ordered(a) - _ordered(b))

    def text(self) -> str:
        if self.recorded is None:
            return f"{self.name} (not recorded)"
        if self.replayed is None:
            return f"{self.name} (no longer derived)"
        ulps = self.ulps
        far = f"{ulps} ulp{'s' if ulps != 1 else ''}" if ulps is not None else "not finite"
        return f"{self.name} {self.recorded.hex()} -> {self.replayed.hex()} ({far})"

    def as_dict(self) -> dict:
        return {"name": self.name, "ulps": self.ulps,
                "recorded": None if self.recorded is None else self.recorded.hex(),
                "replayed": None if self.replayed is None else self.replayed.hex()}


def compare(recorded: dict[str, str], replayed: dict[str, float]) -> list[ConstantDiff]:
    """The constants that differ bit for bit, in the replay's order, then those only the
    log has."""
    old = from_metadata(recorded)
    diffs = [ConstantDiff(k, old.get(k), v) for k, v in replayed.items()
             if k not in old or struct.pack("<d", old[k]) != struct.pack("<d", float(v))]
    diffs += [ConstantDiff(k, v, None) for k, v in old.items() if k not in replayed]
    return diffs


def _ordered(x: float) -> int:
    """The float's bits as an integer that orders like the floats (for ulp distances)."""
    (n,) = struct.unpack("<q", struct.pack("<d", x))
    return n if n >= 0 else -(n & 0x7FFF_FFFF_FFFF_FFFF)
