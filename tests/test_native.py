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


def _adaptation_units():
    """The C sources of the adaptation's steps as their builders join them (the prelude and
    the package's files, less the generated code, which they declare)."""
    from rampnet.control.adapt import last_layer, symbolic
    from rampnet.control.adapt.window import c_prelude, c_source
    from rampnet.native import package_sources

    return {"symbolic step": c_source(*symbolic.C_FILES),
            "last-layer step": c_source(last_layer.NO_STAGE, *last_layer.C_FILES),
            "shared RLS": package_sources("rampnet.control.adapt",
                                          *(f"c/{n}" for n in last_layer.RLS_FILES)),
            "prelude": c_prelude()}


@needs_cc
@pytest.mark.parametrize("unit", ["symbolic step", "last-layer step", "shared RLS"])
def test_the_adaptation_c_compiles_without_warnings(unit, tmp_path):
    """Each C source of the adaptation's steps, as built, with -Wall -Wextra as errors."""
    import subprocess

    src = tmp_path / "unit.c"
    src.write_text(_adaptation_units()[unit])
    res = subprocess.run(["cc", "-Wall", "-Wextra", "-Werror", "-fsyntax-only", str(src)],
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr


def test_every_adaptation_c_file_is_built_and_packaged():
    """Each file in control/adapt/c/ is part of a step's source, and the wheel carries them
    (pyproject's package data); the C names the counters and codes of window.py, not
    numbers."""
    import sys
    from pathlib import Path

    import rampnet.control.adapt as pkg
    from rampnet.control.adapt.window import COUNTS

    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover
        import tomli as tomllib
    files = sorted(p.name for p in (Path(pkg.__file__).parent / "c").glob("*.c"))
    units = _adaptation_units()
    for name in files:
        text = (Path(pkg.__file__).parent / "c" / name).read_text()
        assert any(text in u for u in units.values()), name
        assert "counts[" not in text.replace("counts[RN_COUNT_", ""), name
    root = Path(__file__).resolve().parents[1]
    data = tomllib.loads((root / "pyproject.toml").read_text())
    assert "c/*.c" in data["tool"]["setuptools"]["package-data"]["rampnet.control.adapt"]
    assert all(f"#define RN_COUNT_{c.upper()} {i}" in units["prelude"]
               for i, c in enumerate(COUNTS))


def test_every_compiled_helper_loads_through_load_compiled():
    """The rule behind the per-process latches (a build failure under one environment, a
    missing compiler or HOME, switched the compiled path off for the whole process, seen in
    the suite's order): no module but :mod:`rampnet.native` builds a library itself, so every
    helper's failure is remembered per cache folder, compiler and source."""
    import ast
    from pathlib import Path

    import rampnet

    root = Path(rampnet.__file__).parent
    callers = []
    for path in root.rglob("*.py"):
        if path.name == "native.py" and path.parent == root:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            name = (node.func.attr if isinstance(node, ast.Call) and isinstance(
                node.func, ast.Attribute) else node.func.id if isinstance(node, ast.Call)
                and isinstance(node.func, ast.Name) else None)
            if name == "compiled_library":
                callers.append(f"{path.relative_to(root)}:{node.lineno}")
    assert callers == [], callers


def test_a_failure_under_one_environment_does_not_stop_a_build_under_another(tmp_path,
                                                                            monkeypatch):
    """load_compiled: no compiler -> None (logged once, :func:`failure` says why); the same
    source under a working compiler then builds and loads."""
    from rampnet.native import failure, load_compiled

    source = "int rampnet_seven(void) { return 7; }\n"
    monkeypatch.setenv("RAMPNET_CACHE", str(tmp_path))
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    bind = lambda p: ctypes.CDLL(str(p)).rampnet_seven  # noqa: E731
    assert load_compiled(source, "seven", bind) is None
    assert "not found" in failure(source, "seven")
    monkeypatch.delenv("CC")
    if shutil.which("cc") is None:
        pytest.skip("no C compiler here")
    assert load_compiled(source, "seven", bind)() == 7
    assert failure(source, "seven") is None
