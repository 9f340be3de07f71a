"""Issue 14, failure 4: a damaged acados cache entry is detected before dlopen and rebuilt;
a copied or moved cache keeps working. Each load runs in a fresh process: a damaged library
must not be able to take it down (a truncated .so gave SIGBUS, garbage bytes SIGILL)."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import TESTS, child_env

from rampnet.control import acados as ab

OK, WHY = ab.acados_available()
pytestmark = pytest.mark.skipif(not OK, reason=f"acados unavailable: {WHY}")

SCRIPT = """
import json, sys
from rampnet.control import acados as ab
from test_acados_backend import _tiny_ocp, _tiny_u0
out = {}
for r in json.loads(sys.argv[2]):
    s = ab.build_solver(_tiny_ocp(r), sys.argv[1])
    out[str(r)] = {"hit": s.rampnet_cache_hit, "dir": str(s.rampnet_cache_dir),
                   "u0": _tiny_u0(s)}
print(json.dumps(out))
"""


def _build(root: Path, rs) -> dict:
    res = subprocess.run([sys.executable, "-c", SCRIPT, str(root), json.dumps(list(rs))],
                         capture_output=True, text=True, timeout=300,
                         env=child_env(TESTS, OMP_NUM_THREADS="1"))
    assert res.returncode == 0, f"exit {res.returncode}: {res.stderr[-3000:]}"
    return json.loads(res.stdout.strip().splitlines()[-1])


def _lib(entry: Path) -> Path:
    return next((entry / "code").glob("libacados_ocp_solver_*.so"))


DAMAGE = {
    "truncated_so": lambda e: _lib(e).write_bytes(_lib(e).read_bytes()[:len(_lib(e).read_bytes()) // 2]),
    "garbage_so": lambda e: _lib(e).write_bytes(os.urandom(_lib(e).stat().st_size)),
    "empty_so": lambda e: _lib(e).write_bytes(b""),
    "truncated_json": lambda e: (e / "acados_ocp_nlp.json").write_text(
        (e / "acados_ocp_nlp.json").read_text()[:100]),
    "deleted_so_marker_left": lambda e: _lib(e).unlink(),
    "truncated_marker": lambda e: (e / "rampnet_build.json").write_text('{"hash": "'),
}


def test_damaged_entries_are_verified_before_loading_and_rebuilt(tmp_path):
    rs = [0.5 + i for i in range(len(DAMAGE))]
    first = _build(tmp_path, rs)
    assert not any(v["hit"] for v in first.values())
    for (name, damage), r in zip(DAMAGE.items(), rs):
        entry = Path(first[str(r)]["dir"])
        damage(entry)
        assert ab.verify_entry(entry, "tiny") is not None, name
    again = _build(tmp_path, rs)  # used to die by SIGBUS / SIGILL, or raise, for ever
    for (name, _), r in zip(DAMAGE.items(), rs):
        got, want = again[str(r)], first[str(r)]
        assert not got["hit"] and got["dir"] == want["dir"] and got["u0"] == want["u0"], name
        assert ab.verify_entry(Path(got["dir"]), "tiny") is None
    third = _build(tmp_path, rs)  # healed: plain cache hits now
    assert all(v["hit"] for v in third.values())


def test_a_moved_cache_is_used_without_rebuilding(tmp_path):
    old, new = tmp_path / "old", tmp_path / "new"
    first = _build(old, [1.5])["1.5"]
    shutil.copytree(old, new)
    shutil.rmtree(old)  # the JSON used to name the old absolute path
    moved = _build(new, [1.5])["1.5"]
    assert moved["hit"] and moved["u0"] == first["u0"]
    assert Path(moved["dir"]).parent == new
    stored = json.loads((Path(moved["dir"]) / "acados_ocp_nlp.json").read_text())
    assert not os.path.isabs(stored["code_export_directory"])


def test_entries_of_another_recipe_are_never_shared(monkeypatch):
    """An older rampnet sharing the cache folder reads absolute JSON paths and no checksums:
    the new recipe's entries must live under other names (a shared ~/.cache broke it once)."""
    from test_acados_backend import _tiny_ocp

    now = ab.ocp_hash(_tiny_ocp(1.0))
    from rampnet.control.acados import build

    monkeypatch.setattr(build, "RECIPE_VERSION", build.RECIPE_VERSION - 1)
    assert ab.ocp_hash(_tiny_ocp(1.0)) != now
