"""Warnings said once per run, with counts (issue 34 class 5): a warning raised in N sweep
tasks (in worker processes or inline) is recorded in each task's row (``warnings``,
``warning_text``) and said once by the parent, "(N trainings)"; nothing is printed per task."""
from __future__ import annotations

import logging
import os
import re
from pathlib import Path

import pytest

from rampnet.experiments import load_results, write_report
from rampnet.experiments import sweep as sweep_mod
from rampnet.experiments.executors import run_sweep
from rampnet.experiments.sweep import collect_task, train_task
from rampnet.warnsummary import gist, held_log_warnings, said_once

N = 4


def test_gist_masks_numbers_and_quotes_only():
    a = "the pinn training: the loss rose 42 % after epoch 19 (to 1.401e+01, from 9.885e+00)"
    b = "the pinn training: the loss rose 105 % after epoch 7 (to 7.3e-02, from -3.5)"
    assert gist(a) == gist(b) == ("the pinn training: the loss rose # % after epoch # (to #, "
                                  "from #)")
    assert gist(a) != gist(a.replace("pinn", "knode"))  # another trainer: another warning
    assert gist("x (e.g. 'dimension 0 of k1')") == gist("x (e.g. 'dimension 2 of k2')")


def test_held_log_warnings_record_instead_of_printing_and_pass_info_on(caplog):
    log = logging.getLogger("rampnet.somewhere")
    with caplog.at_level(logging.INFO):
        with held_log_warnings() as held:
            for i in range(5):
                log.warning("rose %d %%", i)
            log.info("info passes")
        log.warning("after: printed")
    assert held.counts == {"rose # %": 5} and held.examples == {"rose # %": "rose 0 %"}
    assert [r.getMessage() for r in caplog.records] == ["info passes", "after: printed"]
    assert logging.getLogger("rampnet").propagate  # restored


def test_said_once_counts_tasks_by_kind():
    rows = [{"kind": "train", "warnings": {"w #": 1}, "warning_text": {"w #": f"w {i}"}}
            for i in range(12)]
    rows += [{"kind": "fly", "warnings": {"w #": 3}, "warning_text": {"w #": "w 99"}},
             {"kind": "train", "warnings": {"ConvergenceWarning": 2}},
             {"kind": "train", "warnings": {"g #": 1},
              "warning_text": {"g #": "gp fit: 2 x ConvergenceWarning (e.g. '...')"}},
             {"kind": "collect"}]
    text = said_once(rows)
    lines = text.splitlines()
    assert lines[0].startswith("2 distinct warning(s)")
    assert lines[1] == "  - w 0 (15 times in 12 trainings, 1 flight)"
    assert lines[2] == "  - gp fit: 2 x ConvergenceWarning (e.g. '...') (1 training)"
    assert len(lines) == 3  # the category the GP's line counts is not said twice
    assert said_once([{"kind": "fly"}]) is None


def _done_dataset(tmp_path, monkeypatch):
    """A collect task already finished in ``tmp_path`` (a stand-in file), so the trainings
    that follow it run in the workers without a real collection."""
    data = collect_task(seed=0, radii=(3.0,), speeds=(1.0,))

    def fake_collect(task, out):
        p = sweep_mod.data_path(out, task.key)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(b"dataset")
        return {"status": "ok", "files": sweep_mod.file_digests(out, [p])}

    monkeypatch.setattr(sweep_mod, "_run_collect", fake_collect)
    run_sweep([data], tmp_path, workers=0, progress=False)
    return data


@pytest.mark.parametrize("workers", [0, 2])
def test_n_tasks_raising_one_warning_say_it_once_with_count_n(tmp_path, monkeypatch, caplog,
                                                              capfd, workers):
    monkeypatch.syspath_prepend(str(Path(__file__).parent))  # warning_trainer
    monkeypatch.setenv("RAMPNET_TRAIN_MODEL", "warning_trainer:train_model")
    data = _done_dataset(tmp_path, monkeypatch)
    trains = [train_task("pinn", data, "quick", seed=s) for s in range(N)]
    with caplog.at_level(logging.WARNING):
        res = run_sweep([data, *trains], tmp_path, workers=workers, progress=False)
    assert res.ran == N and res.statuses == {"ok": N}, [
        (r.get("status"), r.get("error")) for r in load_results(tmp_path)]
    err = capfd.readouterr().err
    assert "validation loss rose" not in err and "python warning" not in err  # none per task
    said = [r for r in caplog.records if "validation loss rose" in r.getMessage()]
    assert len(said) == 1 and said[0].name == "rampnet.experiments.executors"
    text = said[0].getMessage()
    assert text == res.warnings
    (line,) = [ln for ln in text.splitlines() if "validation loss" in ln]
    first = re.search(r"rose (\d+) %", line).group(1)
    assert int(first) in range(40, 40 + N)
    assert line.endswith(f"({N} trainings)")
    assert f"({N} trainings)" in next(ln for ln in text.splitlines() if "python warning" in ln)
    rows = [r for r in load_results(tmp_path) if r["kind"] == "train"]
    key = gist("the pinn training: the validation loss rose 40 % after its best epoch 10")
    assert sorted(r["warnings"][key] for r in rows) == [1] * N
    assert sorted(r["warnings"]["RuntimeWarning"] for r in rows) == [1] * N
    assert sorted(r["warning_text"][key] for r in rows) == sorted(
        f"the pinn training: the validation loss rose {40 + s} % after its best epoch {10 + s}"
        for s in range(N))
    # the report says it once too
    from rampnet.experiments import make_config
    from rampnet.fileio import json_text

    (tmp_path / "config.json").write_text(json_text(make_config("quick", only="table3")))
    report = write_report(tmp_path).read_text()
    assert report.count("validation loss rose") == 1
    assert f"- {N} x in {N} task(s): the pinn training: the validation loss rose" in report
    assert f"- {N} x `RuntimeWarning` in {N} task(s) (e.g. 'a python warning" in report


def test_a_trainer_named_after_the_first_sweep_reaches_the_workers(tmp_path, monkeypatch):
    """The workers fork from a forkserver that keeps the environment and sys.path of its own
    start (a sweep before, here started by hand): a trainer named by ``RAMPNET_TRAIN_MODEL`` in a module
    of a folder added to sys.path later (here: one the forkserver cannot have seen) must
    still reach them (the rule: a worker takes the caller's RAMPNET_* and sys.path)."""
    from multiprocessing import forkserver

    from rampnet.experiments.executors import _mp_context

    _mp_context()  # its preload, then the forkserver up now, before the trainer is named
    forkserver.ensure_running()
    name = f"trainer_{tmp_path.name.replace('-', '_')}_{os.getpid()}"
    (tmp_path / "mods").mkdir()
    (tmp_path / "mods" / f"{name}.py").write_text(
        (Path(__file__).parent / "warning_trainer.py").read_text())
    monkeypatch.syspath_prepend(str(tmp_path / "mods"))
    monkeypatch.setenv("RAMPNET_TRAIN_MODEL", f"{name}:train_model")
    data = _done_dataset(tmp_path / "then", monkeypatch)
    trains = [train_task("pinn", data, "quick", seed=s) for s in range(2)]
    res = run_sweep([data, *trains], tmp_path / "then", workers=2, progress=False)
    assert res.statuses == {"ok": 2}, [r.get("error") for r in load_results(tmp_path / "then")]


@pytest.mark.parametrize("given", ["relative", "absolute"])
def test_a_tasks_warnings_name_the_run_folders_files_relative_to_it(given, tmp_path,
                                                                    monkeypatch):
    """A warning naming a file of the run (a dataset under ``out/data``) is stored in the row
    relative to the run folder, however the folder was given: the report reads the same
    wherever the run lives (it held /work/main/runs/q-head/... before)."""
    out = tmp_path / "run"
    out.mkdir()
    monkeypatch.chdir(tmp_path)
    folder = Path("run") if given == "relative" else out

    def warns(**_):
        logging.getLogger("rampnet.experiments").warning(
            "dataset %s: the vertical motion needs 0.739 x", out.resolve() / "data" / "a.npz")
        return {}

    monkeypatch.setattr(sweep_mod, "latency_table", warns)
    row = sweep_mod.run_task(sweep_mod.latency_task(seed=0), folder)
    (key, n), = row["warnings"].items()
    assert n == 1 and str(tmp_path) not in key
    assert row["warning_text"][key] == f"dataset {Path('data', 'a.npz')}: the vertical " \
                                       "motion needs 0.739 x"


def test_the_report_writes_the_runs_own_files_relative_to_the_run(tmp_path):
    """Rows recorded with absolute paths of the run's files (a run moved, or stored before
    the tasks wrote them relative) read relative in the report; a path to a file outside
    the run is left as it is."""
    from helpers import report_of

    from rampnet.experiments import make_config

    msg = "dataset {p}: the vertical motion needs 0.739 x (also /elsewhere/x.npz)"
    rows = [{"kind": "collect", "key": f"k{i}", "status": "ok", "files": {f"data/k{i}.npz": ""},
             "warnings": {gist(msg.format(p=f"/old/{i}/runs/q/data/k{i}.npz")): 1},
             "warning_text": {gist(msg.format(p=f"/old/{i}/runs/q/data/k{i}.npz")):
                              msg.format(p=f"/old/{i}/runs/q/data/k{i}.npz")}}
            for i in range(2)]
    text = report_of(tmp_path, make_config("quick", only="table3"), rows)
    assert "/old/" not in text
    assert "- 2 x in 2 task(s): dataset data/k0.npz: the vertical motion needs 0.739 x " \
           "(also /elsewhere/x.npz)" in text, text
