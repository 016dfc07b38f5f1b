"""Output files written whole or not at all, and never through a planted symlink.

:func:`atomic_output` writes through a temporary file that it creates exclusively
(``O_CREAT | O_EXCL``: a name that exists, a symlink included, is never opened) in the
target's folder, then renames it over the target; on any failure the temporary file is
removed and the target is left as it was.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from typing import BinaryIO


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike) -> Iterator[BinaryIO]:
    """A binary file object whose content replaces ``path`` when the block ends well.

    Raises
    ------
    OSError
        The folder does not exist or cannot be written (from creating the temporary file).
    """
    target = os.path.abspath(os.fspath(path))
    folder, name = os.path.split(target)
    fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=".part", dir=folder)
    try:
        os.fchmod(fd, 0o666 & ~_umask())  # the permissions an ordinary open() would give
        with os.fdopen(fd, "wb") as fh:
            yield fh
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            os.remove(tmp)
        raise


class OutputBusy(OSError):
    """Another command holds the output's lock (:func:`output_lock`)."""


@contextlib.contextmanager
def output_lock(path: str | os.PathLike) -> Iterator[None]:
    """Hold an exclusive lock on ``path``'s output for the block: ``.NAME.lock`` beside
    it, taken without waiting (:class:`OutputBusy` if another command holds it) and never
    through a symlink, so two commands writing the same file take turns instead of
    interleaving their work."""
    import errno
    import fcntl

    target = os.path.abspath(os.fspath(path))
    folder, name = os.path.split(target)
    lock_path = os.path.join(folder, f".{name}.lock")
    fd = os.open(lock_path, os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0), 0o666)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            if err.errno in (errno.EWOULDBLOCK, errno.EACCES):
                raise OutputBusy(err.errno, "another command is writing it now") from err
            raise
        yield
    finally:
        os.close(fd)
