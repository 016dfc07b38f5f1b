"""Demanded hop periods, per hop, and scenario events for the sim.

A demand schedule answers one question: what period is demanded of hop ``n``? Hop ``n``
runs from touchdown ``n`` to touchdown ``n + 1``. The forms (``--demand``):

- ``0.472``: a constant period, seconds;
- ``steps:0.40,0.50,0.45``: each value held for ``run.step_hops`` hops, the last one kept;
- ``random:0.38:0.57``: uniform random periods, each held for ``run.random_hold_hops``
  hops, from a seeded generator (the same seed, the same demands);
- ``FILE.csv``: one row per hop, a column ``period_s`` (a header line is required); the
  last row is kept after the file ends.

The first ``run.start_hops`` hops are held at the schedule's first value, so the leg is
hopping steadily before the demands begin.

Scenario events (``--at HOP:KEY=VALUE``): ``ground=hard|soft`` and ``belt=SPEED`` (m/s),
applied in the flight before touchdown ``HOP`` (after touchdown ``HOP - 1``), so hop
``HOP`` is the first on the new ground and the ground never changes under a loaded foot.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hopper_rt.errors import HopperError
from hopper_rt.inputs import InputFileError, read_bounded

#: The most a demand CSV may hold, bytes (a row a hop: about 600,000 hops).
CSV_MAX_BYTES = 16 << 20


class DemandError(HopperError):
    """A demand or scenario specification could not be understood."""


@dataclass(frozen=True)
class DemandSchedule:
    """Per-hop demanded periods: ``values[k]`` for schedule index ``k``, each held for
    ``hold`` hops, after ``start_hops`` hops at the first value."""

    values: tuple[float, ...]
    hold: int
    start_hops: int
    spec: str

    def period_s(self, hop: int) -> float:
        """The period demanded of hop ``hop`` (s)."""
        k = max(hop - self.start_hops, 0) // self.hold
        return self.values[min(k, len(self.values) - 1)]

    def hops(self) -> int:
        """Hops until the schedule's last value starts being held."""
        return self.start_hops + len(self.values) * self.hold


def _period(text: str, where: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise DemandError(f"{where}: {text!r} is not a number of seconds") from None
    if not (math.isfinite(value) and 0.05 <= value <= 5.0):
        raise DemandError(f"{where}: period {value:g} s is outside 0.05-5 s")
    return value


def parse_demand(spec: str, *, seed: int, hops: int, step_hops: int, random_hold: int,
                 start_hops: int) -> DemandSchedule:
    """Build a schedule from a ``--demand`` string (see the module docstring).

    ``hops`` is how many hops the run may take: a random schedule draws enough values.
    """
    where = f"--demand {spec!r}"
    if spec.startswith("steps:"):
        parts = spec[6:].split(",")
        if not spec[6:].replace(",", "").strip():
            raise DemandError(f"{where}: give at least one period after 'steps:'")
        if any(not p.strip() for p in parts):  # "0.4,,0.5": a typo, not a wish
            raise DemandError(f"{where}: an empty period between commas; write "
                              "steps:P1,P2,... (seconds)")
        values = tuple(_period(v, where) for v in parts)
        return DemandSchedule(values, step_hops, start_hops, spec)
    if spec.startswith("random:"):
        parts = spec[7:].split(":")
        if len(parts) != 2:
            raise DemandError(f"{where}: write random:LOW:HIGH, e.g. random:0.38:0.57")
        low, high = (_period(p, where) for p in parts)
        if not low < high:
            raise DemandError(f"{where}: LOW {low:g} must be below HIGH {high:g}")
        count = max(1, math.ceil(max(hops - start_hops, 1) / random_hold) + 1)
        values = np.random.default_rng(seed).uniform(low, high, count)
        return DemandSchedule(tuple(float(v) for v in values), random_hold, start_hops, spec)
    if spec.lower().endswith(".csv"):
        return DemandSchedule(_read_csv(Path(spec)), 1, start_hops, spec)
    return DemandSchedule((_period(spec, where),), 1, start_hops, spec)


def _read_csv(path: Path) -> tuple[float, ...]:
    try:
        text = read_bounded(path, CSV_MAX_BYTES).decode("utf-8-sig")  # (a BOM: Excel)
        rows = list(csv.DictReader(io.StringIO(text, newline="")))
    except InputFileError as err:  # a FIFO or a device would hang the run
        raise DemandError(f"{path}: {err}; a demand CSV must be a regular file of at most "
                          f"{CSV_MAX_BYTES:,} bytes") from err
    except OSError as err:
        raise DemandError(f"{path}: cannot read: {err.strerror}") from err
    except UnicodeDecodeError as err:
        raise DemandError(f"{path}: not UTF-8 text (byte {err.start}): a demand CSV must "
                          "be") from err
    except csv.Error as err:
        raise DemandError(f"{path}: not a CSV file: {err}") from err
    if not rows or "period_s" not in rows[0]:
        raise DemandError(f"{path}: needs a header line with a 'period_s' column")
    return tuple(_period(row["period_s"] or "", f"{path}:{i + 2}") for i, row in enumerate(rows))


@dataclass(frozen=True)
class ScenarioEvent:
    """Something the sim does in the flight before hop ``hop`` (see the module docstring)."""

    hop: int
    key: str
    value: str | float


def parse_event(spec: str) -> ScenarioEvent:
    """``HOP:ground=hard|soft`` or ``HOP:belt=SPEED`` (m/s)."""
    where = f"--at {spec!r}"
    hop_text, _, action = spec.partition(":")
    key, _, value = action.partition("=")
    hop_text = hop_text.strip()
    if not (hop_text.isascii() and hop_text.isdigit()) or not value:
        raise DemandError(f"{where}: write HOP:ground=soft or HOP:belt=0.37")
    if key == "ground":
        if value not in ("hard", "soft"):
            raise DemandError(f"{where}: ground must be 'hard' or 'soft'")
        return ScenarioEvent(int(hop_text), key, value)
    if key == "belt":
        try:
            speed = float(value)
        except ValueError:
            raise DemandError(f"{where}: belt speed {value!r} is not a number (m/s)") from None
        if not (math.isfinite(speed) and abs(speed) <= 3.0):
            raise DemandError(f"{where}: belt speed must be within +/-3 m/s")
        return ScenarioEvent(int(hop_text), key, speed)
    raise DemandError(f"{where}: unknown key {key!r}; known: ground, belt")
