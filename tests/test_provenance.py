"""Provenance: what code a run ran (the package's source digest and git commit), and a sweep
that says so, and says when its source changed under it."""
from __future__ import annotations

import json
import shutil
import subprocess

import pytest

from rampnet.provenance import source_digest, source_line, source_state


def _tree(root):
    (root / "pkg" / "sub").mkdir(parents=True)
    (root / "pkg" / "a.py").write_text("x = 1\n")
    (root / "pkg" / "sub" / "b.c").write_text("int f(void) { return 2; }\n")
    return root / "pkg"


def test_the_digest_follows_every_source_byte_and_nothing_else(tmp_path):
    pkg = _tree(tmp_path)
    d0 = source_digest(pkg)
    assert source_digest(pkg) == d0  # deterministic
    (pkg / "__pycache__").mkdir()
    (pkg / "__pycache__" / "a.cpython-311.pyc").write_bytes(b"\0junk")
    (pkg / "notes.txt").write_text("not source")
    assert source_digest(pkg) == d0  # caches and other files are not the code
    (pkg / "sub" / "b.c").write_text("int f(void) { return 3; }\n")
    assert source_digest(pkg) != d0  # one byte of one file
    (pkg / "sub" / "b.c").write_text("int f(void) { return 2; }\n")
    assert source_digest(pkg) == d0
    (pkg / "sub" / "b.c").rename(pkg / "b.c")  # the same bytes under another path
    assert source_digest(pkg) != d0


@pytest.mark.skipif(shutil.which("git") is None, reason="no git")
def test_the_state_names_the_checkouts_commit_and_its_local_changes(tmp_path):
    pkg = _tree(tmp_path)

    def git(*args):
        return subprocess.run(["git", "-C", str(tmp_path), *args], check=True,
                              capture_output=True, text=True).stdout.strip()

    git("init", "-q")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "one")
    state = source_state(pkg)
    assert state["commit"] == git("rev-parse", "HEAD") and state["dirty"] is False
    assert source_line(state) == f"commit {state['commit'][:12]}"
    (pkg / "a.py").write_text("x = 2\n")
    changed = source_state(pkg)
    assert changed["dirty"] is True and changed["digest"] != state["digest"]
    assert "CHANGED during the run" in source_line(state, changed)
    assert "CHANGED" not in source_line(state, state)


def test_a_folder_outside_git_has_no_commit(tmp_path):
    pkg = _tree(tmp_path)
    state = source_state(pkg)
    assert state["commit"] is None and state["dirty"] is None
    assert source_line(state) == f"source {state['digest'][:12]}"


def test_a_sweep_records_the_source_it_ran(tmp_path):
    from rampnet.experiments import reproduce

    reproduce("quick", "table3", out=tmp_path, workers=0, progress=False, report=False)
    cfg = json.loads((tmp_path / "config.json").read_text())
    start, end = cfg["sweep"]["source"]["start"], cfg["sweep"]["source"]["end"]
    assert start["digest"] == end["digest"] == source_digest()
    assert "CHANGED" not in cfg["sweep"]["versions"]["rampnet source"]
