"""The run's own guard (conftest.truncated_mappings) sees a library damaged in place under a
process, and not one replaced by a rename; checked in a child process (the damage would end
this one by SIGBUS)."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import TESTS, child_env

CHILD = r"""
import ctypes, os, shutil, sys
from conftest import truncated_mappings
src, a, b = sys.argv[1], sys.argv[2], sys.argv[3]
shutil.copyfile(src, a); shutil.copyfile(src, b)
ctypes.CDLL(a); ctypes.CDLL(b)
assert truncated_mappings() == [], truncated_mappings()
open(a, "wb").write(b"x")                      # damaged in place
tmp = b + ".new"; shutil.copyfile(src, tmp); os.replace(tmp, b)  # replaced: harmless
print(truncated_mappings())
os._exit(0)                                    # never run the damaged library's finalizers
"""


def _map_files_readable() -> bool:
    """Whether this kernel lets a process stat its own /proc/self/map_files entries (older
    kernels and some containers need CAP_SYS_ADMIN: the guard then checks nothing)."""
    try:
        span = open("/proc/self/maps").readline().split()[0]
        os.stat(f"/proc/self/map_files/{span}")
        return True
    except (OSError, IndexError):
        return False


@pytest.mark.skipif(not _map_files_readable(), reason="needs a readable /proc/self/map_files")
def test_guard_names_a_library_truncated_in_place_only(tmp_path):
    src = next((p for p in ("/lib/x86_64-linux-gnu/libm.so.6", "/usr/lib64/libm.so.6",
                            "/lib64/libm.so.6") if Path(p).is_file()), None)
    if src is None:
        pytest.skip("no libm file to copy")
    a, b = tmp_path / "a.so", tmp_path / "b.so"
    res = subprocess.run([sys.executable, "-c", CHILD, src, str(a), str(b)],
                         capture_output=True, text=True, timeout=60, env=child_env(TESTS))
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == repr([str(a)])
