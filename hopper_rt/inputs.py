"""Input files read whole: a regular file of bounded size, or a one-line refusal.

A path can name a device (``/dev/zero`` grew a config read past 4 GB in seconds), a FIFO
(the read waits for a writer that never comes) or a file far larger than any config; so
every whole-file input is opened without blocking, checked on the open descriptor to be
a regular file, and read to at most its bound. Parsed documents are checked for depth
too: a 3,000-deep inline table made the parser, or the code walking its result, raise
``RecursionError``.
"""

from __future__ import annotations

import os
import stat

#: The most a TOML input (config, sweep spec, calibration) may hold, bytes.
TOML_MAX_BYTES = 1 << 20
#: The deepest a parsed document may nest tables and lists.
MAX_DEPTH = 32


class InputFileError(ValueError):
    """An input file that is not one a command can read (the message says why)."""


def read_bounded(path: str | os.PathLike, max_bytes: int) -> bytes:
    """The bytes of the regular file ``path``, at most ``max_bytes`` of them.

    Raises
    ------
    InputFileError
        Not a regular file, or larger than ``max_bytes``.
    OSError
        It cannot be opened or read (missing, no permission).
    """
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)
    fd = os.open(path, flags)  # non-blocking: opening a FIFO does not wait for a writer
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise InputFileError("not a regular file (a device, a FIFO or a folder)")
        if info.st_size > max_bytes:
            raise InputFileError(f"{info.st_size:,} bytes, too large")
        chunks, left = [], max_bytes + 1
        while left > 0:
            chunk = os.read(fd, min(left, 1 << 16))
            if not chunk:
                break
            chunks.append(chunk)
            left -= len(chunk)
        data = b"".join(chunks)
        if len(data) > max_bytes:  # it grew while being read
            raise InputFileError("grew too large while it was read")
        return data
    finally:
        os.close(fd)


def open_regular(path: str | os.PathLike):
    """``path`` opened for binary reading, once it is checked to be a regular file (a
    log is read in pieces, not whole: its size bound is each reader's, per chunk).

    Raises
    ------
    InputFileError
        Not a regular file (a device, a FIFO: the open would wait for a writer; a folder).
    OSError
        It cannot be opened.
    """
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)
    fd = os.open(path, flags)
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            raise InputFileError("is a directory" if stat.S_ISDIR(mode) else
                                 "not a regular file (a device or a FIFO)")
        os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def check_depth(doc: object, max_depth: int = MAX_DEPTH) -> None:
    """Raise :class:`InputFileError` if ``doc`` (dicts and lists) nests deeper than
    ``max_depth`` (walked without recursion)."""
    stack = [(doc, 0)]
    while stack:
        node, depth = stack.pop()
        if depth > max_depth:
            raise InputFileError(f"nested more than {max_depth} levels deep (at most "
                                 f"{max_depth} allowed)")
        if isinstance(node, dict):
            stack.extend((v, depth + 1) for v in node.values())
        elif isinstance(node, list):
            stack.extend((v, depth + 1) for v in node)

