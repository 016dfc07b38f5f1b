"""Where a run came from: the host, the wall-clock anchor of its log, the code's version and
git commit (when known), for the log's ``hopper-rt`` metadata record.

The commit is looked up in the package's own folder (an editable install or a checkout),
else in the source folder pip recorded for a ``pip install .`` (its ``direct_url.json``);
an install from a wheel or an index has none, and says so ("").
"""

from __future__ import annotations

import contextlib
import json
import socket
import subprocess
import time
from importlib import metadata
from pathlib import Path
from urllib.parse import unquote, urlparse

from hopper_rt import __version__

__all__ = ["git_commit", "provenance"]

_GIT_TIMEOUT_S = 2.0


def provenance() -> dict[str, str]:
    """``start_unix_ns`` (now), ``host``, ``version`` and ``git_commit`` ("" if unknown)."""
    return {"start_unix_ns": str(time.time_ns()), "host": socket.gethostname(),
            "version": __version__, "git_commit": git_commit()}


def git_commit() -> str:
    """The commit the running code was built from, with ``+dirty`` when the work tree had
    changes, or "" when unknown."""
    for folder in _source_folders():
        commit = _git(folder, "rev-parse", "HEAD")
        if commit:
            dirty = _git(folder, "status", "--porcelain", "--untracked-files=no")
            return commit + ("+dirty" if dirty else "")
    return ""


def _source_folders() -> list[Path]:
    folders = [Path(__file__).resolve().parent]
    with contextlib.suppress(Exception):
        text = metadata.distribution("hopper-rt").read_text("direct_url.json")
        url = json.loads(text or "{}").get("url", "")
        if url.startswith("file://"):
            folders.append(Path(unquote(urlparse(url).path)))
    return folders


def _git(folder: Path, *args: str) -> str:
    if not folder.is_dir():
        return ""
    try:
        out = subprocess.run(["git", "-C", str(folder), *args], capture_output=True,
                             text=True, timeout=_GIT_TIMEOUT_S, check=False)
    except (OSError, subprocess.SubprocessError):
        return ""
    return out.stdout.strip() if out.returncode == 0 else ""
