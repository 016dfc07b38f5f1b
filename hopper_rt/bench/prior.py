"""The project's own code at an earlier commit, as a benchmark's baseline in the same run.

An issue states its aims on the machine it was measured on ("replay 28x real time today,
aim 100x"); this machine may be slower or faster by far more than the change being
measured (the 2-core VMs here have swung 1.8x in a day). Timing the code the issue was
measured on, on this machine, in the same run, turns the aim into a speed-up that travels:
``aim / issue's figure``.

:func:`prior_code` extracts a commit's tree with ``git archive`` (read-only: no worktree,
no checkout, the repository untouched) into a temporary folder; :class:`PriorProcess`
runs a script there with the same interpreter, so the prior code uses the same installed
dependencies, and keeps that process open, handing it one command line at a time, so a
benchmark can interleave its own runs with the prior code's (the machine's speed drifts
within minutes: measured back to back, the first of two may run on a faster machine than
the second). Outside a git checkout of the project (an
installed wheel), there is no prior code, and the benchmark says so in a note instead of
the figure.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
import sys
import tarfile
import tempfile
from collections.abc import Iterator
from pathlib import Path

PROJECT_ROOT = Path(__file__).resolve().parents[2]


def _checkout() -> Path:
    """The project's git checkout: the one this package runs from (an editable install),
    else the current folder (a checkout with the package installed from it)."""
    for candidate in (PROJECT_ROOT, Path.cwd()):
        if (candidate / ".git").exists() and (candidate / "hopper_rt").is_dir():
            return candidate
    return PROJECT_ROOT


@contextlib.contextmanager
def prior_code(rev: str, root: Path | None = None) -> Iterator[tuple[Path | None, str]]:
    """The tree of the git checkout ``root`` (default: the project's) at ``rev``,
    extracted: ``(folder, "")``, or ``(None, why)`` when it cannot be had (not a git
    checkout, no git, an unknown commit, a shallow clone without it)."""
    root = _checkout() if root is None else root
    if not (root / ".git").exists():
        yield None, f"no prior-code baseline: {root} is not a git checkout"
        return
    with tempfile.TemporaryDirectory(prefix=f"hopper-rt-{rev}-") as tmp:
        archive = Path(tmp) / "tree.tar"
        try:
            subprocess.run(["git", "-C", str(root), "archive", "-o", str(archive), rev],
                           check=True, capture_output=True, text=True)
        except FileNotFoundError:
            yield None, "no prior-code baseline: git is not installed"
            return
        except subprocess.CalledProcessError as err:
            why = (err.stderr.strip().splitlines() or ["git archive failed"])[-1]
            yield None, f"no prior-code baseline: commit {rev}: {why}"
            return
        tree = Path(tmp) / "tree"
        with tarfile.open(archive) as tar:
            _extract(tar, tree)
        _own_configs(tree)
        yield tree, ""


def _own_configs(tree: Path) -> None:
    """Give the prior code its own default configs as the package data it looks for
    (``hopper_rt.configs``, which only a wheel holds): else, beside an editable install,
    that import finds today's ``configs/``, whose keys the prior code may not know."""
    if (tree / "configs").is_dir() and (tree / "hopper_rt").is_dir():
        shutil.copytree(tree / "configs", tree / "hopper_rt" / "configs")
        (tree / "hopper_rt" / "configs" / "__init__.py").touch()


def _extract(tar: tarfile.TarFile, tree: Path) -> None:
    """Unpack ``git archive``'s tarball into ``tree``: with the ``data`` filter where the
    Python has it (3.11.4 and newer), else only regular files and folders whose paths stay
    inside ``tree`` (Debian 12's 3.11.2 has no ``filter`` argument)."""
    if hasattr(tarfile, "data_filter"):
        tar.extractall(tree, filter="data")
        return
    for member in tar.getmembers():
        target = (tree / member.name).resolve()
        inside = target == tree.resolve() or tree.resolve() in target.parents
        if inside and (member.isfile() or member.isdir()):
            tar.extract(member, tree, set_attrs=False)


class PriorProcess:
    """One long-lived Python process on the prior code in ``tree``, running ``script``:
    the script reads one command a line from stdin and answers one line on stdout.

    Use as a context manager; :meth:`ask` sends a line and returns the answer.
    """

    def __init__(self, tree: Path, script: str) -> None:
        env = dict(os.environ, PYTHONPATH=str(tree))
        self._proc = subprocess.Popen([sys.executable, "-c", script], cwd=tree, env=env,
                                      stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                      stderr=subprocess.PIPE, text=True, bufsize=1)

    def ask(self, line: str) -> str:
        assert self._proc.stdin is not None and self._proc.stdout is not None
        self._proc.stdin.write(line + "\n")
        self._proc.stdin.flush()
        answer = self._proc.stdout.readline()
        if not answer:
            self._proc.wait()
            tail = (self._proc.stderr.read().strip().splitlines() or ["(no output)"])[-1]
            raise RuntimeError(f"the prior code's process ended: {tail}")
        return answer.strip()

    def __enter__(self) -> PriorProcess:
        return self

    def __exit__(self, *exc) -> None:
        if self._proc.stdin is not None:
            self._proc.stdin.close()
        try:
            self._proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()
