"""Interrupted trainings and sweeps (issue 14, failure 1): interrupted work is never stored as
done, nor exits 0."""
from __future__ import annotations

import importlib
import os
import signal
import subprocess
import sys
import textwrap
import types

import numpy as np
import pytest

from helpers import patch_everywhere
from rampnet.cli import main
from rampnet.experiments import load_results, run_sweep
from rampnet.experiments.store import is_final
from rampnet.experiments.sweep import collect_task, train_task
from rampnet.learning.dataset import synthetic_dataset
from rampnet.quadrotor.params import hummingbird

AF = hummingbird()
#: the module of the PINN trainer (the train task calls its ``train``)
PINN_TRAIN = "rampnet.learning.pinn_train"
TINY = dict(n_points=200, hidden=(16,), max_epochs=40, patience=40)


@pytest.fixture
def data_file(tmp_path):
    return synthetic_dataset(300, 0.05, AF, seed=1).save(tmp_path / "D.npz")


def _signal_at_epoch(monkeypatch, sig, at=3):
    """Make the PINN trainer send ``sig`` to this process after epoch ``at``."""
    pinn_train = importlib.import_module(PINN_TRAIN)

    real = pinn_train.train_pinn

    def train(cfg, airframe, dataset=None, **kw):
        def cb(epoch, rec):
            if epoch == at:
                os.kill(os.getpid(), sig)
        return real(cfg.__class__(**{**cfg.to_dict(), **TINY, "hidden": (16,)}), airframe,
                    dataset, callback=cb, **kw)

    monkeypatch.setattr(pinn_train, "train_pinn", train)


def test_train_cli_interrupted_by_sigint_exits_130_and_saves_only_a_partial(
        tmp_path, data_file, monkeypatch, capsys):
    _signal_at_epoch(monkeypatch, signal.SIGINT)
    out = tmp_path / "m.safetensors"
    code = main(["train", "pinn", "--data", str(data_file), "--out", str(out),
                 "--preset", "quick"])
    assert code == 130
    assert not out.exists()  # never under the asked name
    assert (tmp_path / "m.partial.safetensors").exists()
    err = capsys.readouterr().err
    assert "did not finish" in err and "SIGINT" in err and "Traceback" not in err


def test_train_cli_sigterm_in_a_real_process_exits_143(tmp_path, data_file):
    out = tmp_path / "m.safetensors"
    script = textwrap.dedent(f"""
        import importlib, os, signal, sys
        pinn_train = importlib.import_module({PINN_TRAIN!r})
        from rampnet.cli import main
        real = pinn_train.train_pinn
        def train(cfg, airframe, dataset=None, **kw):
            def cb(epoch, rec):
                if epoch == 2:
                    os.kill(os.getpid(), signal.SIGTERM)
            return real(cfg.__class__(**{{**cfg.to_dict(), **{TINY!r}}}), airframe, dataset,
                        callback=cb, **kw)
        pinn_train.train_pinn = train
        sys.exit(main(["train", "pinn", "--data", {str(data_file)!r}, "--out", {str(out)!r},
                       "--preset", "quick"]))
    """)
    res = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 128 + signal.SIGTERM, res.stderr
    assert not out.exists() and (tmp_path / "m.partial.safetensors").exists()
    assert "SIGTERM" in res.stderr and "Traceback" not in res.stderr


def test_untrained_weights_are_never_saved(tmp_path, data_file, monkeypatch, capsys):
    """max_epochs = 0: no epoch improved the validation loss; the PINN would save its initial
    weights (best epoch -1) and they would fly."""
    out = tmp_path / "m.safetensors"
    pinn_train = importlib.import_module(PINN_TRAIN)

    real = pinn_train.train_pinn
    monkeypatch.setattr(pinn_train, "train_pinn", lambda cfg, af, ds, **kw: real(
        cfg.__class__(**{**cfg.to_dict(), **TINY, "hidden": (16,), "max_epochs": 0}), af, ds))
    assert main(["train", "pinn", "--data", str(data_file), "--out", str(out),
                 "--preset", "quick"]) == 3
    assert not out.exists() and not (tmp_path / "m.partial.safetensors").exists()
    assert "no epoch improved" in capsys.readouterr().err


def test_sigterm_during_a_sweep_training_is_not_ok_and_is_rerun(tmp_path, monkeypatch):
    """The issue's case: SIGTERM reaches the process training a sweep task; the task must not
    be stored as ok, and the next run trains it again to its stop rule."""
    data = collect_task(seed=0, radii=(3.0,), speeds=(1.0,))
    model = train_task("pinn", data, "quick", seed=0, **{k: v for k, v in TINY.items()
                                                          if k != "hidden"})
    mod = types.ModuleType("rampnet_sigterm_trainers")

    def sigterm_train_model(kind, data_path, out_path, **opts):
        pinn_train = importlib.import_module(PINN_TRAIN)
        from rampnet.registry import train_model

        real = pinn_train.train_pinn

        def train(cfg, airframe, dataset=None, **kw):
            def cb(epoch, rec):
                if epoch == 2:
                    os.kill(os.getpid(), signal.SIGTERM)
            return real(cfg, airframe, dataset, callback=cb, **kw)

        pinn_train.train_pinn = train
        try:
            return train_model(kind, data_path, out_path, **opts)
        finally:
            pinn_train.train_pinn = real

    mod.train_model = sigterm_train_model
    monkeypatch.setitem(sys.modules, "rampnet_sigterm_trainers", mod)
    monkeypatch.setenv("RAMPNET_TRAIN_MODEL", "rampnet_sigterm_trainers:train_model")
    caught = []  # if the trainer did not handle SIGTERM, this keeps pytest alive
    old = signal.signal(signal.SIGTERM, lambda s, f: caught.append(s))
    try:
        run_sweep([data, model], tmp_path, workers=0, progress=False)
    finally:
        signal.signal(signal.SIGTERM, old)
    assert not caught
    row = {r["key"]: r for r in load_results(tmp_path)}[model.key]
    assert row["status"].startswith("error: TrainingIncomplete")
    assert row["stop_reason"] == "interrupted" and not is_final(row)
    assert not (tmp_path / row.get("path", "models/none")).exists() or "path" not in row

    monkeypatch.setenv("RAMPNET_TRAIN_MODEL", "rampnet.registry:train_model")
    res = run_sweep([data, model], tmp_path, workers=0, progress=False)
    assert res.already_done == 1 and res.ran == 1  # the collect is kept, the training redone
    row = {r["key"]: r for r in load_results(tmp_path)}[model.key]
    assert row["status"] == "ok" and row["stop_reason"] in ("max_epochs", "early_stopping")
    assert is_final(row)


def test_every_row_records_how_its_task_ended(tmp_path, monkeypatch):
    from rampnet.experiments import sweep as sweep_mod

    data = collect_task(seed=0, radii=(3.0,), speeds=(1.0,))
    monkeypatch.setattr(sweep_mod, "_run_collect", lambda task, out: 1 / 0)
    run_sweep([data], tmp_path, workers=0, progress=False)
    row = load_results(tmp_path)[0]
    assert row["stop_reason"] == "error" and not is_final(row)
    # a row without stop_reason (an older store, or edited) is not final: it is re-run
    assert not is_final({"key": "k", "status": "ok"})
    assert is_final({"key": "k", "status": "ok", "stop_reason": "completed"})


def test_report_does_not_use_rows_that_did_not_end_normally():
    from rampnet.experiments.report_kit import num

    assert num({"status": "ok", "stop_reason": "completed", "rmse": 0.1}, "rmse") == 0.1
    assert np.isnan(num({"status": "ok", "stop_reason": "interrupted", "rmse": 0.1}, "rmse"))
    assert np.isnan(num({"status": "ok", "rmse": 0.1}, "rmse"))


def test_reproduce_with_failed_tasks_exits_non_zero(tmp_path, monkeypatch, capsys):
    import rampnet.experiments as experiments
    from collections import Counter

    from rampnet.experiments.executors import SweepResult

    report = tmp_path / "report.md"
    report.write_text("r")
    patch_everywhere(monkeypatch, experiments, "reproduce", lambda *a, **k: (
        SweepResult(total=3, already_done=0, ran=3, statuses=Counter(ok=2, error=1)), report))
    assert main(["reproduce", "--out", str(tmp_path)]) == 3
    assert "1 task(s) failed" in capsys.readouterr().err
    patch_everywhere(monkeypatch, experiments, "reproduce", lambda *a, **k: (
        SweepResult(total=3, already_done=0, ran=3, statuses=Counter(ok=3)), report))
    assert main(["reproduce", "--out", str(tmp_path)]) == 0


@pytest.mark.slow
def test_sigterm_to_a_real_pool_worker_during_training(tmp_path):
    """The issue's scenario with a real process pool: ``kill -TERM <worker pid>`` while the
    worker trains; the training is stored as failed and the next run trains it again."""
    import time

    out = tmp_path / "sweep"
    script = textwrap.dedent(f"""
        import sys
        from rampnet.experiments import run_sweep
        from rampnet.experiments.sweep import collect_task, train_task
        data = collect_task(seed=0, radii=(3.0,), speeds=(1.0,))
        model = train_task("pinn", data, "quick", seed=0, n_points=400, max_epochs=5000,
                           patience=5000)
        res = run_sweep([data, model], {str(out)!r}, workers=1, progress=False,
                        limit=int(sys.argv[1]))
        print(res.line())
    """)
    proc = subprocess.Popen([sys.executable, "-c", script, "2"], stdout=subprocess.PIPE,
                            text=True)
    try:
        deadline = time.time() + 120
        while time.time() < deadline and not list((out / "data").glob("*.npz")):
            time.sleep(0.2)
        time.sleep(3.0)  # the worker is training now

        def kids(pid):
            ps = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True,
                                text=True).stdout
            return [int(p) for p in ps.split()]

        workers = [w for c in kids(proc.pid) for w in kids(c)]
        assert workers, "no pool worker found"
        for w in workers:
            os.kill(w, signal.SIGTERM)
        proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    rows = {r["kind"]: r for r in load_results(out)}
    assert rows["train"]["stop_reason"] == "interrupted" and not is_final(rows["train"])
    assert "SIGTERM" in rows["train"]["status"]
