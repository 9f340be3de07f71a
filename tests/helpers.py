"""Helpers shared by several test files (fixtures live in ``conftest.py``): fake sweep rows and
the report over them, the stand-in for work that must not start, and the environment of a child
Python process. Light to import (``conftest.py`` imports it): rampnet's heavy parts load
where a helper needs them."""
from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import rampnet

TESTS = Path(__file__).resolve().parent
# the folder holding the rampnet this process imports (PYTHONPATH may be relative)
SRC = Path(rampnet.__file__).resolve().parents[1]


def fake_rows(cfg: dict, rng) -> list[dict]:
    """One made-up row per task of the plan of ``cfg``, as if each ended normally: flights at
    10 m/s and above infeasible, the others with RMSE / DTW proportional to the speed (nominal
    MPC's scale 1, every other controller's drawn from ``rng`` in [0.3, 0.8))."""
    from rampnet.experiments import build_plan, plan_tasks
    from rampnet.experiments.catalog.table3 import PAPER_TABLE3

    rows = []
    for t in plan_tasks(build_plan(cfg)):
        row = {"key": t.key, "kind": t.kind, "status": "ok", "wall_s": 1.0,
               "stop_reason": "completed"}  # rows of tasks that ended normally
        if t.kind == "fly":
            s = t.params["spec"]
            if s["speed"] >= 10:
                row["status"] = "infeasible"
            else:
                scale = 1.0 if s["controller"] == "nominal-mpc" else 0.3 + 0.5 * rng.random()
                row.update(rmse=0.1 * scale * s["speed"], dtw=2.0 * scale * s["speed"],
                           solve_ms_median=1.0 + scale, solve_ms_p99=3.0 + scale)
        elif t.kind == "train":
            row["train_s"] = 10 + 5 * rng.random()
        elif t.kind == "latency":
            row["latency"] = {k: {"mean_s": m / 10, "median_s": md / 10}
                              for k, (m, md) in PAPER_TABLE3.items()}
        rows.append(row)
    return rows


def report_of(out: Path, cfg: dict, rows: list[dict]) -> str:
    """The text of the report of a run of ``cfg`` in ``out`` whose store holds ``rows``."""
    from rampnet.experiments import load_results, write_report
    from rampnet.experiments.store import ResultStore

    (out / "config.json").write_text(json.dumps(cfg))
    store = ResultStore(out)
    for r in rows:
        store.append(r)
    # fake rows without flight files: unprovable, so given as the rows to report (issue 34)
    return write_report(out, rows=load_results(out)).read_text()


def patch_everywhere(monkeypatch, module, name: str, replacement) -> list[str]:
    """Set ``module.name`` and every loaded ``rampnet`` module's global bound to the same
    object to ``replacement`` (undone by ``monkeypatch``); returns the modules patched. A
    module that imported the function at its top (``rampnet.cli`` imports ``run_flight``,
    ``train``, ``collect`` ... there) keeps its own binding, which ``monkeypatch.setattr`` of
    one module leaves alone: a test meant to forbid or fake the work would run it."""
    original = getattr(module, name)
    monkeypatch.setattr(module, name, replacement)
    patched = [module.__name__]
    for mod in list(sys.modules.values()):
        if (mod is not module and getattr(mod, "__name__", "").startswith("rampnet")
                and getattr(mod, "__dict__", {}).get(name) is original):
            monkeypatch.setattr(mod, name, replacement)
            patched.append(mod.__name__)
    return patched


def work_started(*args, **kwargs):
    """Stands in for an entry point that does work (``conftest.no_work``): the checks were
    meant to refuse before it."""
    raise AssertionError("work started before the checks refused")


def child_env(*folders: str | Path, **extra: str) -> dict[str, str]:
    """This process's environment for a child Python, with ``folders`` (e.g. :data:`SRC`,
    :data:`TESTS`) put before the inherited ``PYTHONPATH`` and ``extra`` set (e.g.
    ``OMP_NUM_THREADS="1"``)."""
    inherited = [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
    return {**os.environ, **extra,
            "PYTHONPATH": os.pathsep.join([*map(str, folders), *inherited])}
