"""Output whose reader may go away: ``hopper-rt run ... | head -2`` must not end the run.

Python ignores SIGPIPE, so a write to a closed pipe raises ``BrokenPipeError``; the first
one sends the rest of stdout to ``/dev/null`` (also what the interpreter flushes at exit,
which would otherwise print "Exception ignored ... BrokenPipeError").
"""

from __future__ import annotations

import contextlib
import os
import sys

__all__ = ["discard_stdout", "print_or_discard", "printable"]

#: The longest text from a file that a summary prints whole, characters.
PRINTABLE_MAX = 200


def discard_stdout() -> None:
    """From now on, stdout goes to /dev/null (its reader went away)."""
    with contextlib.suppress(OSError, ValueError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)


def print_or_discard(write, *args, **kwargs) -> bool:
    """``write(*args, **kwargs)`` (print, click.echo) to stdout; False, and stdout
    discarded, when its reader has gone."""
    try:
        write(*args, **kwargs)
    except BrokenPipeError:
        discard_stdout()
        return False
    return True


def printable(text: object, limit: int = PRINTABLE_MAX) -> str:
    """``text`` from a file (a log's topic names, event texts, metadata) made safe to
    print on one line: control characters (a newline, an escape sequence) shown escaped,
    and at most ``limit`` characters, with how many more were left out."""
    text = str(text)
    shown = "".join(c if c.isprintable() else repr(c)[1:-1] for c in text[:limit])
    if len(text) > limit:
        return f"{shown}... ({len(text) - limit:,} more characters)"
    return shown
