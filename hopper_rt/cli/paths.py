"""Checks of output paths, made before the work that fills them (one line each)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import click

__all__ = ["check_writable", "png_path"]


def png_path(path: Path | None, option: str) -> Path | None:
    """A figure path must end in .png: matplotlib would otherwise pick another format, or
    fail, after all the work."""
    if path is not None and path.suffix.lower() != ".png":
        raise click.BadParameter(f"{path}: must end in .png", param_hint=f"'{option}'")
    return path


def check_writable(path: Path, option: str) -> None:
    """The output's folder exists (or is made now) and a file can be made in it: tried,
    with the exclusive temporary file :func:`~hopper_rt.atomic.atomic_output` writes
    through (``os.access`` says yes for root in ``/proc``, where nothing can be made)."""
    folder = path.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise click.BadParameter(f"{path}: cannot make its folder {folder}: "
                                 f"{err.strerror or err}", param_hint=f"'{option}'") from None
    if path.is_dir():
        raise click.BadParameter(f"{path}: is a folder", param_hint=f"'{option}'")
    try:
        fd, probe = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".probe", dir=folder)
        os.close(fd)
        os.remove(probe)
    except OSError as err:
        raise click.BadParameter(f"{path}: cannot be written here: {err.strerror or err}",
                                 param_hint=f"'{option}'") from None
