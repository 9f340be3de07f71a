"""rampnet.native: C sources compiled once into the cache, verified on load."""
from __future__ import annotations

import ctypes
import shutil

import pytest

from rampnet.native import compiled_library, source_digest

SOURCE = "int rampnet_test_add(int a, int b) { return a + b; }\n"
needs_cc = pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")


@needs_cc
def test_build_once_reuse_and_rebuild_a_damaged_library(tmp_path):
    """The first call builds, the second reuses the same file; a damaged library (checksum
    mismatch) is rebuilt; the name follows the source and the flags."""
    lib = compiled_library(SOURCE, "t", tmp_path)
    assert lib.name == f"t-{source_digest(SOURCE, ('-O2',))}.so"
    # load a copy: damaging a library this process has mapped (below) would end the whole
    # pytest run by SIGBUS at exit, when the loader runs the library's finalizers
    probe = tmp_path / "probe" / lib.name
    probe.parent.mkdir()
    shutil.copyfile(lib, probe)
    assert ctypes.CDLL(str(probe)).rampnet_test_add(2, 3) == 5
    stamp = lib.stat().st_mtime_ns
    assert compiled_library(SOURCE, "t", tmp_path) == lib and lib.stat().st_mtime_ns == stamp
    lib.write_bytes(b"not a library")
    again = compiled_library(SOURCE, "t", tmp_path)
    assert again == lib and lib.read_bytes() != b"not a library"
    assert source_digest(SOURCE, ("-O3",)) != source_digest(SOURCE, ("-O2",))
    assert source_digest(SOURCE + " ") != source_digest(SOURCE)


@needs_cc
def test_compiler_errors_and_a_missing_compiler_raise(tmp_path, monkeypatch):
    with pytest.raises(RuntimeError, match="failed"):
        compiled_library("this is not C", "bad", tmp_path)
    monkeypatch.setenv("CC", "/nonexistent/cc")
    with pytest.raises(RuntimeError, match="not found"):
        compiled_library(SOURCE + "\n", "t", tmp_path)
