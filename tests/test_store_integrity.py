"""Issue 14, failures 5 and 6: a sweep store that defends itself (torn tails, full disks,
edited rows, swapped or deleted model files)."""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import types
from pathlib import Path

import pytest

from helpers import patch_everywhere
from rampnet.experiments import load_results, run_sweep
from rampnet.experiments import sweep as sweep_mod
from rampnet.experiments.store import (
    RESULTS_JSONL, ROW_CHECKSUM, ResultStore, is_final, row_checksum)
from rampnet.experiments.sweep import collect_task, fly_task, train_task
from rampnet.metrics import flight_metrics


def _row(key, **kw):
    return {"key": key, "kind": "fly", "status": "ok", "stop_reason": "completed", "rmse": 0.1,
            "dtw": 1.0, **kw}


def test_a_torn_tail_is_repaired_before_the_next_append(tmp_path, caplog):
    store = ResultStore(tmp_path)
    store.append(_row("a", rmse=0.1))
    with open(store.path, "a") as fh:
        fh.write('{"key": "b", "status": "o')  # a process killed mid-write
    store.append(_row("c", rmse=0.3))  # used to land on the torn line: both lost
    rows = {r["key"]: r for r in load_results(tmp_path)}
    assert set(rows) == {"a", "c"} and rows["c"]["rmse"] == 0.3
    lines = store.path.read_text().splitlines()
    assert len(lines) == 2 and all(json.loads(line) for line in lines)
    assert (tmp_path / (RESULTS_JSONL + ".torn")).read_text().startswith('{"key": "b"')
    assert "torn line" in caplog.text


def test_a_full_disk_never_leaves_part_of_a_row(tmp_path):
    """A real short write: RLIMIT_FSIZE lets the row's write store only part of it (as a
    full disk does); append must raise and leave the file as it was."""
    script = textwrap.dedent(f"""
        import os, resource, signal, sys
        from rampnet.experiments.store import ResultStore
        store = ResultStore({str(tmp_path)!r})
        store.append({{"key": "a", "status": "ok", "stop_reason": "completed", "rmse": 0.1}})
        size = os.path.getsize(store.path)
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (size + 40, size + 40))
        try:
            store.append({{"key": "b", "status": "ok", "stop_reason": "completed",
                           "pad": "x" * 500}})
        except OSError as exc:
            print("refused:", exc)
            sys.exit(0)
        sys.exit("append returned normally after a short write")
    """)
    res = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "refused:" in res.stdout
    rows = load_results(tmp_path)
    assert [r["key"] for r in rows] == ["a"]
    assert Path(tmp_path / RESULTS_JSONL).read_text().count("\n") == 1  # nothing half there


def _rewrite(path: Path, key: str, fix_checksum: bool, **changes) -> None:
    lines = []
    for line in path.read_text().splitlines():
        row = json.loads(line)
        if row["key"] == key:
            row.update(changes)
            if fix_checksum:
                row[ROW_CHECKSUM] = row_checksum(row)
        lines.append(json.dumps(row, sort_keys=True))
    path.write_text("\n".join(lines) + "\n")


def test_edited_or_implausible_rows_are_refused_and_rerun(tmp_path):
    task = fly_task(controller="nominal-mpc", trajectory="circle", radius=3.0, speed=1.0,
                    duration=5.0, seed=0)
    run_sweep([task], tmp_path, workers=0, progress=False)
    good = load_results(tmp_path)[0]
    assert good["status"] == "ok" and good[ROW_CHECKSUM] == row_checksum(good)
    path = tmp_path / RESULTS_JSONL
    for fix, value in ((False, 0.0100), (True, -0.5), (True, 1e308), (True, float("nan"))):
        _rewrite(path, task.key, fix, rmse=value)
        row = load_results(tmp_path)[0]
        assert row["status"].startswith("refused") and not is_final(row), value
        from rampnet.experiments.report_kit import num

        assert num(row, "rmse") != num(row, "rmse")  # never a number in the report
    res = run_sweep([task], tmp_path, workers=0, progress=False)
    assert res.ran == 1
    again = load_results(tmp_path)[0]
    assert again["status"] == "ok" and again["rmse"] == good["rmse"]


def _tiny_log():
    """A 10-sample flight log 1 cm beside its reference."""
    import numpy as np

    from rampnet.flightlog import FlightLog

    t = np.arange(10) * 0.01
    x_ref = np.zeros((10, 13))
    x_ref[:, 3] = 1.0
    x = x_ref.copy()
    x[:, 0] = 0.01
    return FlightLog(t=t, x=x, u=np.zeros((10, 4)), x_ref=x_ref, solve_ms=np.ones(10),
                     fallback=np.zeros(10, dtype=int))


@pytest.fixture
def fake_pipeline(monkeypatch):
    """collect -> train -> fly with fast fakes (their files are real, their content small)."""
    calls = {"train": 0, "fly": 0}

    def fake_collect(task, out):
        p = sweep_mod.data_path(out, task.key)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(b"dataset")
        return {"status": "ok", "files": sweep_mod.file_digests(out, [p])}

    def fake_train_model(kind, data_path, out_path, **opts):
        calls["train"] += 1
        Path(out_path).write_text("model weights v1")
        return {"stopped_reason": "early_stopping"}

    mod = types.ModuleType("rampnet_fake_trainers2")
    mod.train_model = fake_train_model
    monkeypatch.setitem(sys.modules, "rampnet_fake_trainers2", mod)
    monkeypatch.setenv("RAMPNET_TRAIN_MODEL", "rampnet_fake_trainers2:train_model")
    monkeypatch.setattr(sweep_mod, "_run_collect", fake_collect)

    import rampnet.flightspec as experiment

    def fake_run_flight(spec, out_dir=None, plot=True, **kw):
        calls["fly"] += 1
        calls["model_seen"] = Path(spec.model_file).read_text()
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        log = _tiny_log()  # a real log and a summary that agree with the row
        log.save(out / "flight.npz")
        summary = {"status": "ok", **flight_metrics(log)}
        (out / "summary.json").write_text(json.dumps(summary))
        return experiment.FlightResult(summary, None, out / "flight.npz", None)

    patch_everywhere(monkeypatch, experiment, "run_flight", fake_run_flight)  # sweep's too
    data = collect_task(seed=0, radii=(3.0,), speeds=(1.0,))
    model = train_task("pinn", data, "quick", seed=0)
    fly = fly_task(model, controller="ramp-net", trajectory="circle", duration=5.0)
    return [data, model, fly], calls


def test_a_swapped_model_file_is_detected_and_retrained_and_reflown(tmp_path, fake_pipeline,
                                                                    caplog):
    tasks, calls = fake_pipeline
    run_sweep(tasks, tmp_path, workers=0, progress=False)
    assert calls["train"] == 1 and calls["fly"] == 1
    model_file = sweep_mod.model_path(tmp_path, tasks[1].key, "pinn")
    model_file.write_text("another valid model")  # swapped
    res = run_sweep(tasks, tmp_path, workers=0, progress=False)
    assert res.already_done == 1 and res.ran == 2  # trained and flown again
    assert calls["train"] == 2 and calls["fly"] == 2 and calls["model_seen"] == "model weights v1"
    assert "not the file this task wrote" in caplog.text
    assert run_sweep(tasks, tmp_path, workers=0, progress=False).ran == 0  # now trusted


def test_a_deleted_model_is_retrained_not_failed_forever(tmp_path, fake_pipeline):
    tasks, calls = fake_pipeline
    run_sweep(tasks, tmp_path, workers=0, progress=False)
    sweep_mod.model_path(tmp_path, tasks[1].key, "pinn").unlink()
    res = run_sweep(tasks, tmp_path, workers=0, progress=False)
    assert res.ran == 2 and calls["train"] == 2
    assert all(r["status"] == "ok" for r in load_results(tmp_path))


def test_a_vanished_dataset_reruns_everything_downstream(tmp_path, fake_pipeline):
    tasks, calls = fake_pipeline
    run_sweep(tasks, tmp_path, workers=0, progress=False)
    sweep_mod.data_path(tmp_path, tasks[0].key).unlink()
    res = run_sweep(tasks, tmp_path, workers=0, progress=False)
    assert res.already_done == 0 and res.ran == 3


# ------------------------------------------------------------------ issue 22, class 3
@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    """One real 5 s flight in a sweep folder (the folder is copied by each test)."""
    out = tmp_path_factory.mktemp("flown")
    task = fly_task(controller="nominal-mpc", trajectory="circle", radius=3.0, speed=1.0,
                    duration=5.0, seed=0)
    run_sweep([task], out, workers=0, progress=False)
    (out / "tasks.json").write_text(json.dumps([task.to_dict()]))
    return out, task


def _copy(flown, tmp_path):
    import shutil

    out = tmp_path / "sweep"
    shutil.copytree(flown[0], out)
    return out, flown[1]


def _edit_summary(out, key, **changes):
    p = out / "flights" / key / "summary.json"
    s = json.loads(p.read_text())
    s.update(changes)
    p.write_text(json.dumps(s))
    rows = [json.loads(line) for line in (out / RESULTS_JSONL).read_text().splitlines()]
    for r in rows:  # ... and the digest the row recorded, and the row's checksum: a
        if r["key"] == key:  # careful hand edit of everything but flight.npz
            r["files"][f"flights/{key}/summary.json"] = __import__(
                "rampnet.fileio", fromlist=["file_sha256"]).file_sha256(p)
            r.update(changes)
            r[ROW_CHECKSUM] = row_checksum(r)
    (out / RESULTS_JSONL).write_text("".join(json.dumps(r) + "\n" for r in rows))


@pytest.mark.parametrize("edit", ["row", "row+summary", "null", "missing", "no_files",
                                  "no_files_no_path", "no_summary_record", "path_elsewhere"])
def test_rows_are_checked_against_their_own_flight_files(edit, flown, tmp_path, capsys):
    """An RMSE edited with a recomputed checksum, also in summary.json (with its digest), a
    null RMSE, a row without DTW: refused by --report-only and `rampnet verify` (exit 1),
    flown again by the next run (the same RMSE as before), then verify exits 0."""
    from rampnet.cli import main

    out, task = _copy(flown, tmp_path)
    good = load_results(out)[0]
    assert main(["verify", str(out)]) == 0
    assert "1 tasks, 1 verified, 0 would run again" in capsys.readouterr().out
    if edit == "row":
        _rewrite(out / RESULTS_JSONL, task.key, True, rmse=0.0100)
    elif edit == "row+summary":
        _edit_summary(out, task.key, rmse=0.0100)
    elif edit == "null":
        _rewrite(out / RESULTS_JSONL, task.key, True, rmse=None)
    else:  # the row edited, its checksum recomputed
        rows = [json.loads(line) for line in (out / RESULTS_JSONL).read_text().splitlines()]
        if edit == "missing":
            del rows[0]["dtw"]
        elif edit.startswith("no_files"):  # the record of its flight files deleted
            del rows[0]["files"]
            if edit == "no_files_no_path":
                del rows[0]["path"]
        elif edit == "no_summary_record":
            rows[0]["files"] = {k: v for k, v in rows[0]["files"].items()
                                if not k.endswith("summary.json")}
        else:
            rows[0]["path"] = "flights/elsewhere"
        rows[0][ROW_CHECKSUM] = row_checksum(rows[0])
        (out / RESULTS_JSONL).write_text(json.dumps(rows[0]) + "\n")
    assert main(["verify", str(out)]) == 1
    said = capsys.readouterr().out
    assert "would run again: fly nominal-mpc circle" in said and task.key in said
    assert {"row": "summary.json", "row+summary": "recomputed from flights/",
            "null": "no rmse", "missing": "no dtw", "no_files": "does not record its flight",
            "no_files_no_path": "does not record its flight",
            "no_summary_record": "summary.json of flights/",
            "path_elsewhere": "is not its own flight folder"}[edit] in said, said
    from rampnet.experiments.report_kit import num
    from rampnet.experiments.store import audited_results

    shown = audited_results(out)[0]  # the rows --report-only reports (report.write_report)
    assert shown["status"].startswith("refused") and num(shown, "rmse") != num(shown, "rmse")
    res = run_sweep([task], out, workers=0, progress=False)
    assert res.ran == 1
    assert load_results(out)[0]["rmse"] == good["rmse"]
    assert main(["verify", str(out)]) == 0


def test_verify_names_tasks_that_never_finished(flown, tmp_path, capsys):
    from rampnet.cli import main

    out, task = _copy(flown, tmp_path)
    other = fly_task(controller="nominal-mpc", trajectory="circle", radius=3.0, speed=1.5,
                     duration=5.0, seed=0)
    (out / "tasks.json").write_text(json.dumps([task.to_dict(), other.to_dict()]))
    assert main(["verify", str(out)]) == 1
    said = capsys.readouterr().out
    assert other.key in said and "never finished" in said and "1 would run again" in said
    assert main(["verify", str(tmp_path)]) == 2  # not a sweep folder
