"""A sweep's results folder: ``results.jsonl`` (a row a point, appended as each finishes,
so an interrupted sweep keeps what it did), ``results.csv`` (the same rows in the spec's
order, rebuilt from ``results.jsonl`` at the end), the plot, and ``logs/`` when the spec
asks for logs.

One sweep at a time: a sweep holds an exclusive lock on ``.sweep.lock`` in the folder for
its whole life, and a second one into the same folder is refused in one line (two sweeps
rewriting the same files lost rows). No file of the folder is opened through a symlink.

A row: ``index``, ``key`` (the point's identity for ``--resume``), ``scenario``, ``seed``,
each swept key, each collected figure, ``fault`` (the run's own fault, a result),
``error`` (the point could not be run), ``wall_s`` and ``log``.
"""

from __future__ import annotations

import csv
import errno
import fcntl
import io
import json
import math
import os
from pathlib import Path
from typing import Any

import orjson

from hopper_rt.atomic import atomic_output
from hopper_rt.errors import HopperError

JSONL, CSV, LOCK = "results.jsonl", "results.csv", ".sweep.lock"
#: Opening a folder's file: never through a symlink (a planted link is refused).
_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)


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
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            self._lock = self._take_lock()
        except OSError as err:
            raise ResultsError(f"{self.folder}: cannot write results: "
                               f"{err.strerror or err}") from err
        try:
            self._open(resume)
        except BaseException:
            self._lock.close()
            raise

    def _take_lock(self):
        """The folder's lock, held until :meth:`finish` (or the process ends)."""
        fd = os.open(self.folder / LOCK, os.O_RDWR | os.O_CREAT | _NOFOLLOW, 0o666)
        lock = os.fdopen(fd, "r+b")
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            lock.close()
            if err.errno in (errno.EWOULDBLOCK, errno.EACCES):
                raise ResultsError(f"{self.folder}: another sweep is writing its results "
                                   "here: wait for it to end, or -o another folder") from err
            raise
        return lock

    def _open(self, resume: bool) -> None:
        holds = os.path.lexists(self.path)
        if holds and not resume:  # (the caller lets the lock go)
            raise ResultsError(f"{self.folder}: already holds {JSONL}: --resume to go on "
                               "with it, or -o another folder")
        try:
            if holds:
                self.rows, self.skipped_lines = self._read()
            fd = os.open(self.path, os.O_RDWR | os.O_APPEND | os.O_CREAT | _NOFOLLOW, 0o666)
            self._out = os.fdopen(fd, "a+b")
            self._end_line()
        except OSError as err:
            raise ResultsError(f"{self.path}: cannot write results: "
                               f"{_why(err)}") from err

    def _end_line(self) -> None:
        """Start the next row on a line of its own: a kill can leave the last line cut
        without its newline, and a row appended to it would be lost with it."""
        size = os.fstat(self._out.fileno()).st_size
        if size and os.pread(self._out.fileno(), 1, size - 1) != b"\n":
            self._out.write(b"\n")
            self._out.flush()

    def _read(self) -> tuple[dict[str, dict], int]:
        """The rows of ``results.jsonl`` by key (the last row of a key wins) and how many
        lines could not be read (cut by a kill: their points run again)."""
        rows, skipped = {}, 0
        with os.fdopen(os.open(self.path, os.O_RDONLY | _NOFOLLOW), "rb") as fh:
            for line in fh:
                try:
                    row = orjson.loads(line)
                    rows[row["key"]] = row
                except (orjson.JSONDecodeError, KeyError, TypeError):
                    skipped += 1
        return rows, skipped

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
        """The rows of ``keys`` in that order, read back from ``results.jsonl`` and
        written to ``results.csv``; ``results.jsonl`` rewritten with one row a point (a
        resumed point's older row gone), the rows of points no longer in the spec kept
        after them (:attr:`stale`). Releases the folder's lock."""
        try:
            self._out.close()
            try:
                self.rows = self._read()[0]  # what the file holds is what was kept
            except OSError as err:
                raise ResultsError(f"{self.path}: cannot read results back: "
                                   f"{_why(err)}") from err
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
        finally:
            self._lock.close()


def _why(err: OSError) -> str:
    if err.errno == errno.ELOOP:
        return "it is a symlink (refused: a results file is never written through one)"
    return err.strerror or str(err)


def _cell(value: Any) -> Any:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)  # every bit, as JSON keeps it
    if isinstance(value, list | dict):
        return json.dumps(value)
    return value
