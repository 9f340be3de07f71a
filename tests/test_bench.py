"""The bench/ scripts run (``-m slow``: tiny repeats), so that a move cannot break them silently."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import SRC, child_env

ROOT = Path(__file__).resolve().parents[1]
#: tiny-repeat arguments of every script in bench/ (``{tmp}``: a temporary folder)
SMOKE_ARGS = {
    "bench_latency.py": ["--repeats", "5", "--hidden", "8", "8", "--json", "{tmp}/lat.json",
                         "--write", "{tmp}/perf.md"],
    "bench_mpc.py": ["--repeats", "1", "--write", "{tmp}/perf.md"],
    "bench_startup.py": ["--before", "HEAD", "--repeats", "1", "--write", "{tmp}/perf.md"],
    # one latency task, local workers only (the slow distributed test covers the Ray nodes)
    "bench_scaling.py": ["--only", "table3", "--no-ray", "--write", "{tmp}/perf.md"],
    "profile_flight.py": ["--duration", "2", "--top", "3"],  # prints a profile, writes nothing
    "bench_train_scale.py": ["--parts", "grid", "--limit", "1", "--max-epochs", "3",
                             "--json", "{tmp}/scale.json"],
    "bench_train.py": ["--repeats", "2", "--n-points", "120", "--hidden", "8", "8", "--lbfgs",
                       "--lbfgs-epochs", "1", "--train", "--train-epochs", "5",
                       "--write", "{tmp}/perf.md"],
}


def test_every_bench_script_has_a_smoke_run():
    assert sorted(p.name for p in (ROOT / "bench").glob("*.py")) == sorted(SMOKE_ARGS)


@pytest.mark.slow
@pytest.mark.parametrize("script", sorted(SMOKE_ARGS))
def test_bench_script_runs(script, tmp_path):
    args = [a.replace("{tmp}", str(tmp_path)) for a in SMOKE_ARGS[script]]
    run = subprocess.run([sys.executable, str(ROOT / "bench" / script), *args], cwd=tmp_path,
                         env=child_env(SRC), capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    if "--write" in args:
        section = script.removesuffix(".py")
        assert f"<!-- {section}:start -->" in (tmp_path / "perf.md").read_text()
    if script == "bench_latency.py":
        assert json.loads((tmp_path / "lat.json").read_text())
