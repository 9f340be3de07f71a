"""What code a run ran: the installed rampnet's source digest and, where the package lies in
a git checkout, its commit.

A sweep's worker processes import rampnet's modules as their tasks need them, so a long run
whose package files change under it (a checkout moved to another commit, an editable install
edited) runs its later tasks on another tree. :func:`source_state` at a run's start and end
tells: equal digests, one tree.
"""
from __future__ import annotations

import hashlib
import subprocess
from pathlib import Path

from rampnet.fileio import read_bytes
from rampnet.pathcheck import package_dir

#: the files whose bytes make the digest (the code; package data such as pid_gains.json too)
SOURCE_SUFFIXES = (".py", ".c", ".h", ".json", ".toml")


def source_digest(root: Path | None = None) -> str:
    """SHA-256 (hex) over every source file under ``root`` (default the package), by its path
    relative to ``root`` and its bytes, in sorted order; caches (``__pycache__``) excluded."""
    root = package_dir() if root is None else Path(root)
    h = hashlib.sha256()
    for path in sorted(p for p in root.rglob("*") if p.suffix in SOURCE_SUFFIXES
                       and p.is_file() and "__pycache__" not in p.parts):
        h.update(path.relative_to(root).as_posix().encode() + b"\0")
        h.update(read_bytes(path, "source file", None) + b"\0")
    return h.hexdigest()


def _git(root: Path, *args: str) -> str | None:
    try:
        res = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True,
                             timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return res.stdout.strip() if res.returncode == 0 else None


def source_state(root: Path | None = None) -> dict:
    """``{"digest": hex, "commit": hex or None, "dirty": bool or None}`` of the source under
    ``root`` (default the package): ``commit`` the checkout's HEAD where ``root`` lies in a git
    checkout (None: not one, or no git), ``dirty`` whether its files differ from that commit."""
    root = package_dir() if root is None else Path(root)
    commit = _git(root, "rev-parse", "HEAD")
    dirty = None
    if commit is not None:
        status = _git(root, "status", "--porcelain", "--untracked-files=no", "--", ".")
        dirty = None if status is None else bool(status)
    return {"digest": source_digest(root), "commit": commit, "dirty": dirty}


def source_line(start: dict, end: dict | None = None) -> str:
    """One line for a report: the commit (or the digest) and, given ``end``, whether the
    source changed between the two states."""
    name = (f"commit {start['commit'][:12]}" + (" with local changes" if start["dirty"] else "")
            if start.get("commit") else f"source {start['digest'][:12]}")
    if end is not None and end.get("digest") != start.get("digest"):
        return name + (" at the start; the source CHANGED during the run (its tasks ran on two "
                       "trees)")
    return name


__all__ = ["source_digest", "source_line", "source_state"]
