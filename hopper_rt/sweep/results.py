"""A sweep's results folder: ``results.jsonl`` (a row a point, appended as each finishes,
so an interrupted sweep keeps what it did), ``results.csv`` (the same rows in the spec's
order, written at the end), the plot, and ``logs/`` when the spec asks for logs.

A row: ``index``, ``key`` (the point's identity for ``--resume``), ``scenario``, ``seed``,
each swept key, each collected figure, ``fault`` (the run's own fault, a result),
``error`` (the point could not be run), ``wall_s`` and ``log``.
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import Any

import orjson

from hopper_rt.atomic import atomic_output
from hopper_rt.errors import HopperError

JSONL, CSV = "results.jsonl", "results.csv"


class ResultsError(HopperError):
    """The results folder cannot be used (one line)."""


def _clean(value: Any) -> Any:
    return None if isinstance(value, float) and not math.isfinite(value) else value


class ResultsFolder:
    """Rows kept on disk as they come (see the module docstring).

    Parameters
    ----------
    folder : Path
    resume : bool
        Keep the rows already in ``results.jsonl`` (their points are not run again unless
        they failed); without it a folder that holds results is refused.
    """

    def __init__(self, folder: Path, resume: bool) -> None:
        self.folder = Path(folder)
        self.path = self.folder / JSONL
        self.rows: dict[str, dict] = {}
        self.stale: list[dict] = []
        self.skipped_lines = 0
        if self.path.exists() and not resume:
            raise ResultsError(f"{self.folder}: already holds {JSONL}: --resume to go on "
                               "with it, or -o another folder")
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            if resume and self.path.exists():
                self._load()
            self._out = open(self.path, "ab")  # noqa: SIM115 - open for the sweep's life
        except OSError as err:
            raise ResultsError(f"{self.folder}: cannot write results: "
                               f"{err.strerror or err}") from err

    def _load(self) -> None:
        with open(self.path, "rb") as fh:
            for line in fh:
                try:
                    row = orjson.loads(line)
                    self.rows[row["key"]] = row
                except (orjson.JSONDecodeError, KeyError, TypeError):
                    self.skipped_lines += 1  # a line cut by a kill: its point runs again

    def done(self, key: str) -> bool:
        """Whether the point ``key`` has a row without an error."""
        row = self.rows.get(key)
        return row is not None and row.get("error") is None

    def add(self, row: dict) -> None:
        """Keep ``row`` and append it to ``results.jsonl`` at once."""
        row = {k: _clean(v) for k, v in row.items()}
        self.rows[row["key"]] = row
        self._out.write(orjson.dumps(row) + b"\n")
        self._out.flush()

    def finish(self, keys: list[str], columns: list[str]) -> list[dict]:
        """The rows of ``keys`` in that order, written to ``results.csv``;
        ``results.jsonl`` rewritten with one row a point (a resumed point's older row
        gone), the rows of points no longer in the spec kept after them (:attr:`stale`)."""
        self._out.close()
        rows = [self.rows[k] for k in keys if k in self.rows]
        wanted = set(keys)
        self.stale = [row for key, row in self.rows.items() if key not in wanted]
        with atomic_output(self.path) as fh:
            for row in rows + self.stale:
                fh.write(orjson.dumps(row) + b"\n")
        text = io.StringIO()
        writer = csv.DictWriter(text, fieldnames=columns, extrasaction="ignore",
                                lineterminator="\n")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _cell(row.get(k)) for k in columns})
        with atomic_output(self.folder / CSV) as fh:
            fh.write(text.getvalue().encode())
        return rows


def _cell(value: Any) -> Any:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)  # every bit, as JSON keeps it
    if isinstance(value, list | dict):
        return json.dumps(value)
    return value
