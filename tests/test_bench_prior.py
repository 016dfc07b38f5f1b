"""The prior-code baseline of the benchmarks (hopper_rt.bench.prior): a commit's tree
extracted without touching the checkout, and a process on it answering line by line."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from hopper_rt.bench.prior import PriorProcess, prior_code

PRE_ISSUE_16 = "d8e0817"
REPO = Path(__file__).resolve().parents[1]  # the checkout the tests run in


def _has_commit(rev: str) -> bool:
    done = subprocess.run(["git", "-C", str(REPO), "cat-file", "-e", f"{rev}^{{commit}}"],
                          capture_output=True)
    return done.returncode == 0


@pytest.mark.skipif(not _has_commit(PRE_ISSUE_16), reason="a shallow clone without it")
def test_the_prior_tree_is_that_commit_and_its_code_is_what_runs():
    status_before = subprocess.run(["git", "-C", str(REPO), "status", "--porcelain"],
                                   capture_output=True, text=True).stdout
    with prior_code(PRE_ISSUE_16, root=REPO) as (tree, why):
        assert why == ""
        # The prior tree has no executor seam yet (issue 17): it is that commit's tree.
        assert (tree / "hopper_rt" / "controller.py").is_file()
        assert not (tree / "hopper_rt" / "executor.py").exists()
        script = ("import sys, hopper_rt\n"
                  "from importlib import resources\n"
                  "for line in sys.stdin:\n"
                  "    print(line.strip().upper(), hopper_rt.__file__,\n"
                  "          resources.files('hopper_rt.configs'), flush=True)\n")
        with PriorProcess(tree, script) as prior:
            word, where, configs = prior.ask("ping").split()
            assert word == "PING"
            assert where.startswith(str(tree))  # its own package, not the installed one
            # and its own default configs, not today's (whose keys it may not know)
            assert configs.startswith(str(tree))
            assert prior.ask("again").split()[0] == "AGAIN"
    assert not tree.exists()  # cleaned up
    after = subprocess.run(["git", "-C", str(REPO), "status", "--porcelain"],
                           capture_output=True, text=True).stdout
    assert after == status_before  # the checkout untouched


def test_no_prior_tree_outside_a_checkout_or_for_an_unknown_commit(tmp_path):
    with prior_code(PRE_ISSUE_16, root=tmp_path) as (tree, why):
        assert tree is None
        assert why == f"no prior-code baseline: {tmp_path} is not a git checkout"
    with prior_code("0" * 40, root=REPO) as (tree, why):
        assert tree is None
        assert why.startswith(f"no prior-code baseline: commit {'0' * 40}: ")


def test_a_prior_process_that_dies_is_one_line(tmp_path):
    with PriorProcess(tmp_path, "import sys\nsys.stdin.readline()\nraise SystemExit('gone')"
                      ) as prior, pytest.raises(RuntimeError,
                                                match="the prior code's process ended: gone"):
        prior.ask("x")


# On a Python that has the filter, extracting without it warns of 3.14's default: expected.
@pytest.mark.filterwarnings("ignore:Python 3.14 will:DeprecationWarning")
def test_without_the_data_filter_only_files_inside_the_tree_are_unpacked(tmp_path, monkeypatch):
    """Python 3.11.2 (Debian 12's) has no ``extractall(filter=...)``: the fallback keeps
    regular files and folders inside the tree and drops links and escaping paths."""
    import io
    import tarfile

    from hopper_rt.bench import prior

    archive = tmp_path / "a.tar"
    with tarfile.open(archive, "w") as tar:
        for name, data in (("pkg/mod.py", b"x = 1\n"), ("../escape.txt", b"no")):
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))
        link = tarfile.TarInfo("pkg/link")
        link.type, link.linkname = tarfile.SYMTYPE, "/etc/passwd"
        tar.addfile(link)
    monkeypatch.delattr(tarfile, "data_filter", raising=False)
    tree = tmp_path / "tree"
    with tarfile.open(archive) as tar:
        prior._extract(tar, tree)
    assert (tree / "pkg" / "mod.py").read_text() == "x = 1\n"
    assert not (tmp_path / "escape.txt").exists()
    assert not (tree / "pkg" / "link").exists() and not (tree / "pkg" / "link").is_symlink()
