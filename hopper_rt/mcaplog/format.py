"""The MCAP format's constants, in one place: the magic, and the chunk compressions this
package writes and reads (``zstd``, ``lz4``, ``none``) with their codecs."""

from __future__ import annotations

import contextlib
from collections.abc import Callable

from hopper_rt.mcaplog.errors import LogError

__all__ = ["COMPRESSIONS", "MAGIC", "compressor", "known_compressions",
           "resolve_compression"]

#: The 8 bytes that open and close every MCAP file (format version 0).
MAGIC = b"\x89MCAP0\r\n"

#: Compression by the name a user gives (``log`` config, a writer's ``compression``) ->
#: the name a Chunk record carries ("" for none).
COMPRESSIONS: dict[str, str] = {"zstd": "zstd", "lz4": "lz4", "none": ""}


def known_compressions() -> str:
    """The names, for a message: ``zstd, lz4, none``."""
    return ", ".join(COMPRESSIONS)


def resolve_compression(name: str) -> str:
    """The Chunk compression for ``name``: ``"auto"`` (zstd if installed, else lz4, else
    none), ``"zstd"``, ``"lz4"`` or ``"none"``.

    Raises
    ------
    LogError
        An unknown name, or one whose package is not installed (one line).
    """
    available = {"none": ""}
    with contextlib.suppress(ImportError):
        import lz4.frame  # noqa: F401

        available["lz4"] = "lz4"
    with contextlib.suppress(ImportError):
        import zstandard  # noqa: F401

        available["zstd"] = "zstd"
    if name == "auto":
        return available.get("zstd") or available.get("lz4") or ""
    if name not in COMPRESSIONS:
        raise LogError(f"unknown log compression {name!r}; known: auto, "
                       f"{known_compressions()}")
    if name not in available:
        raise LogError(f"log compression {name!r} needs a package that is not installed")
    return available[name]


def compressor(chunk_name: str) -> Callable[[bytes], bytes] | None:
    """The function compressing a chunk's records for the Chunk compression
    ``chunk_name`` (None: stored as they are); its package is imported now."""
    if chunk_name == "zstd":
        import zstandard

        return zstandard.ZstdCompressor().compress
    if chunk_name == "lz4":
        import lz4.frame

        return lz4.frame.compress
    if chunk_name == "":
        return None
    raise ValueError(f"unknown chunk compression {chunk_name!r} (known: "
                     f"{known_compressions()})")
