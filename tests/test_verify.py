"""``rampnet verify`` and the provable row (issue 34, class 6): every stored row is provable. A
row's kind and fields must be its task's (the plan's task of its key, whose kind and params
hash to it), its status a final status of its kind that its artifacts agree with; a row that
cannot be checked is reported as unverifiable (``rampnet verify`` exits 1) and runs again on
resume; ``verify`` refuses a folder that is not a sweep; a FIFO where a sweep's file should be
is refused, never waited on."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import SRC, child_env

from rampnet.cli import main
from rampnet.experiments import load_results, run_sweep
from rampnet.experiments.report_kit import num
from rampnet.experiments.store import (RESULTS_JSONL, ROW_CHECKSUM, audited_results,
                                       row_checksum, stable_hash)
from rampnet.experiments.sweep import fly_task


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """A real sweep: one 5 s flight and one reference the airframe cannot fly, its plan."""
    out = tmp_path_factory.mktemp("provable")
    flown = fly_task(controller="nominal-mpc", trajectory="circle", radius=3.0, speed=1.0,
                     duration=5.0, seed=0)
    infeasible = fly_task(controller="nominal-mpc", trajectory="circle", radius=3.0,
                          speed=12.5, duration=30.0, seed=0)
    tasks = [flown, infeasible]
    run_sweep(tasks, out, workers=0, progress=False)
    (out / "tasks.json").write_text(json.dumps([t.to_dict() for t in tasks]))
    rows = {r["key"]: r for r in load_results(out)}
    assert rows[flown.key]["status"] == "ok" and rows[infeasible.key]["status"] == "infeasible"
    return out, tasks


def _copy(sweep, tmp_path):
    out = tmp_path / "sweep"
    shutil.copytree(sweep[0], out)
    return out, sweep[1]


def _forge(out: Path, key: str, edit) -> None:
    """Edit the row of ``key`` with ``edit(row)`` and recompute its checksum (a careful
    forger: the checksum alone cannot tell)."""
    rows = [json.loads(line) for line in (out / RESULTS_JSONL).read_text().splitlines()]
    for r in rows:
        if r["key"] == key:
            edit(r)
            r[ROW_CHECKSUM] = row_checksum(r)
    (out / RESULTS_JSONL).write_text("".join(json.dumps(r) + "\n" for r in rows))


def _set(**kw):
    return lambda r: r.update(kw)


def _drop_files_and_folder(out, key):
    def edit(r):
        r.pop("files", None)
        r.pop("path", None)
    shutil.rmtree(out / "flights" / key)
    return edit


#: (name, which task's row, edit, what the reason says)
FORGERIES = [
    ("kind fly->flyx", 0, _set(kind="flyx"), "kind 'flyx' is none of"),
    ("kind fly->collect", 0, _set(kind="collect"), "the key of a fly task"),
    ("status ok->infeasible", 0, _set(status="infeasible"), "its reference is feasible"),
    ("status ok->crashed", 0, _set(status="crashed"), "status = 'crashed' in the row"),
    ("status ok->done", 0, _set(status="done"), "its row is not final"),
    ("status infeasible->ok", 1, _set(status="ok", rmse=0.01, dtw=1.0),
     "does not record its flight files"),
    ("speed edited", 0, _set(speed=1.5), "speed = 1.5, but its task has 1.0"),
    ("controller edited", 0, _set(method="ideal-mpc"), "method = 'ideal-mpc'"),
    ("deps edited", 0, _set(deps=["0123456789abcdef"]), "deps"),
    ("key of another kind", 0, None, "no task of the sweep's plan"),
    ("files, path and folder gone", 0, "drop", "does not record its flight files"),
    ("files gone, ok->infeasible, folder gone", 0, "drop+infeasible",
     "its reference is feasible"),
]


@pytest.mark.parametrize("name,which,edit,reason", FORGERIES, ids=[f[0] for f in FORGERIES])
def test_a_forged_row_is_unverifiable_reported_refused_and_run_again(
        sweep, tmp_path, capsys, name, which, edit, reason):
    out, tasks = _copy(sweep, tmp_path)
    task = tasks[which]
    good = {r["key"]: r for r in load_results(out)}[task.key]
    assert main(["verify", str(out)]) == 0
    capsys.readouterr()
    if edit is None:  # a new key for the edited kind, hashed as a task's would be
        def edit(r):
            r["kind"] = "collect"
            r["key"] = stable_hash({"kind": "collect", "params": task.params})
        _forge(out, task.key, edit)
    elif isinstance(edit, str):
        drop = _drop_files_and_folder(out, task.key)
        _forge(out, task.key, drop if edit == "drop" else
               lambda r: (drop(r), r.update(status="infeasible")))
    else:
        _forge(out, task.key, edit)
    assert main(["verify", str(out)]) == 1
    said = capsys.readouterr().out
    assert reason in said, said
    assert "would run again" in said
    shown = {r["key"]: r for r in audited_results(out)}  # what --report-only reports
    forged = shown.get(task.key) or next(r for k, r in shown.items()
                                         if k not in {t.key for t in tasks})
    assert num(forged, "rmse") != num(forged, "rmse")  # never a number in the report
    assert forged["status"].startswith("refused") or name == "status ok->done"  # not final
    res = run_sweep(tasks, out, workers=0, progress=False)  # resumed: flown again
    assert res.ran == 1
    again = {r["key"]: r for r in load_results(out)}[task.key]
    assert again["status"] == good["status"] and again.get("rmse") == good.get("rmse")
    capsys.readouterr()
    code = main(["verify", str(out)])
    said = capsys.readouterr().out
    # the forged row of another key stays unverifiable: it is no task of the plan
    assert code == (1 if name == "key of another kind" else 0), said


# ------------------------------------------------------------------ not a sweep
def _not_a_sweep(p: Path, case: str) -> None:
    if case == "empty":
        return
    if case == "results only":
        (p / RESULTS_JSONL).write_text('{"key": "a", "status": "ok"}\n')
    elif case == "config only (a calibrate folder)":
        (p / "config.json").write_text("{}")
    elif case == "tasks.json not JSON":
        (p / "tasks.json").write_text("{not json")
    elif case == "tasks.json a task of a wrong key":
        task = fly_task(controller="nominal-mpc", duration=5.0).to_dict()
        (p / "tasks.json").write_text(json.dumps([{**task, "key": "0" * 16}]))
    elif case == "tasks.json a folder":
        (p / "tasks.json").mkdir()
    elif case == "tasks.json deep":
        (p / "tasks.json").write_text("[" * 30_000 + "]" * 30_000)


NOT_SWEEPS = ["empty", "results only", "config only (a calibrate folder)",
              "tasks.json not JSON", "tasks.json a task of a wrong key", "tasks.json a folder",
              "tasks.json deep"]


@pytest.mark.parametrize("case", NOT_SWEEPS)
def test_verify_refuses_a_folder_that_is_not_a_sweep(tmp_path, capsys, case):
    _not_a_sweep(tmp_path, case)
    assert main(["verify", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "sweep" in err and "internal error" not in err


# ------------------------------------------------------------------ special files
def test_a_fifo_as_results_jsonl_is_refused_not_waited_on(sweep, tmp_path):
    """verify and --report-only hung on a FIFO as results.jsonl (issue 34): each runs in a
    subprocess with a deadline, so a hang fails the test instead of stalling the suite."""
    out, _ = _copy(sweep, tmp_path)
    (out / RESULTS_JSONL).unlink()
    os.mkfifo(out / RESULTS_JSONL)
    (out / "config.json").write_text(json.dumps(
        __import__("rampnet.experiments", fromlist=["make_config"]).make_config("quick")))
    env = child_env(SRC)
    for argv in (["verify", str(out)], ["reproduce", "--report-only", "--out", str(out)]):
        proc = subprocess.run([sys.executable, "-m", "rampnet.cli", *argv], env=env,
                              capture_output=True, text=True, timeout=120)
        assert proc.returncode == 2, (argv, proc.stdout, proc.stderr)
        assert "FIFO" in proc.stderr and "internal error" not in proc.stderr
