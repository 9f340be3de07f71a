"""rampnet.experiments: resumable sweeps, the lock, infeasible points, the report, executors."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import fake_rows, report_of

from rampnet.errors import ConfigError
from rampnet.experiments import (
    SweepLocked, build_plan, load_results, make_config, plan_tasks, run_sweep, write_report)
from rampnet.experiments import sweep as sweep_mod
from rampnet.experiments.catalog.fig6 import PAPER_TABLE2
from rampnet.experiments.paper import FULL, parse_only
from rampnet.experiments.store import LOCK_FILE, ResultStore, SweepLock
from rampnet.experiments.sweep import collect_task, fly_task, train_task

#: fields that depend on the machine's timing, not on the computation
TIMING = {"wall_s", "flight_wall_s", "solve_ms_median", "solve_ms_p99", "solve_ms_mean",
          "train_s", "error",
          "row_sha256", "files"}  # checksums over rows and files that hold timings


def tiny_flights(n: int = 4) -> list:
    """Short flights (5 s) on the disturbed plant, all different."""
    grid = [("nominal-mpc", "circle", 1.0), ("nominal-mpc", "lemniscate", 1.0),
            ("ideal-mpc", "circle", 1.0), ("nominal-mpc", "circle", 1.5)][:n]
    return [fly_task(controller=c, trajectory=tr, speed=v, radius=3.0, duration=5.0,
                     disturbances="paper", seed=0) for c, tr, v in grid]


def comparable(rows: list[dict]) -> dict:
    return {r["key"]: {k: v for k, v in r.items() if k not in TIMING} for r in rows}


# ------------------------------------------------------------------ resume
def test_resume_after_interrupt_flies_only_the_rest(tmp_path):
    tasks = tiny_flights(4)
    ran_first = []

    def stop_after_two(task, row):
        ran_first.append(task.key)
        if len(ran_first) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(tasks, tmp_path / "a", workers=0, progress=False, on_row=stop_after_two)
    assert len(load_results(tmp_path / "a")) == 2
    assert not (tmp_path / "a" / LOCK_FILE).exists()  # released on the way out

    ran_second = []
    res = run_sweep(tasks, tmp_path / "a", workers=0, progress=False,
                    on_row=lambda t, r: ran_second.append(t.key))
    assert res.already_done == 2 and res.ran == 2
    assert set(ran_second) == {t.key for t in tasks} - set(ran_first)

    # a third run does nothing; no row is ever duplicated
    res3 = run_sweep(tasks, tmp_path / "a", workers=0, progress=False)
    assert res3.ran == 0 and res3.already_done == 4
    lines = (tmp_path / "a" / "results.jsonl").read_text().splitlines()
    assert len(lines) == 4

    run_sweep(tasks, tmp_path / "b", workers=0, progress=False)  # uninterrupted
    a, b = comparable(load_results(tmp_path / "a")), comparable(load_results(tmp_path / "b"))
    assert a == b
    assert all(r["status"] == "ok" and np.isfinite(r["rmse"]) for r in load_results(tmp_path / "b"))
    assert (tmp_path / "b" / "results.csv").exists()
    for t in tasks:  # logs beside the rows, keyed by hash
        assert (tmp_path / "b" / "flights" / t.key / "flight.npz").exists()


def test_sigkill_loses_nothing_finished_and_resume_takes_over_the_stale_lock(tmp_path):
    out = tmp_path / "killed"
    script = textwrap.dedent(f"""
        from rampnet.experiments.sweep import fly_task
        from rampnet.experiments import run_sweep
        tasks = [fly_task(controller="nominal-mpc", trajectory="circle", radius=3.0,
                          speed=1.0 + 0.1 * i, duration=5.0, seed=0) for i in range(12)]
        run_sweep(tasks, {str(out)!r}, workers=0, progress=False)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script])
    try:
        deadline = time.time() + 60
        while time.time() < deadline and len(load_results(out)) < 2:
            time.sleep(0.1)
        assert len(load_results(out)) >= 2, "the sweep did not get going"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    done = load_results(out)
    assert (out / LOCK_FILE).exists()  # a dead owner's lock is left behind...
    tasks = [fly_task(controller="nominal-mpc", trajectory="circle", radius=3.0,
                      speed=1.0 + 0.1 * i, duration=5.0, seed=0) for i in range(12)]
    ran = []
    res = run_sweep(tasks[:4], out, workers=0, progress=False,  # ...and taken over
                    on_row=lambda t, r: ran.append(t.key))
    assert res.already_done == min(4, len(done))
    assert not set(ran) & {r["key"] for r in done}
    rows = load_results(out)
    assert len({r["key"] for r in rows}) == len(rows)


# ------------------------------------------------------------------ store and lock
def test_load_results_dedupes_last_wins_and_skips_a_torn_line(tmp_path):
    store = ResultStore(tmp_path)
    store.append({"key": "a", "status": "error: x", "rmse": float("nan")})
    store.append({"key": "b", "status": "ok", "rmse": 1.0})
    store.append({"key": "a", "status": "ok", "rmse": 2.0})
    with open(store.path, "a") as fh:
        fh.write('{"key": "c", "status": "o')  # killed mid-write
    rows = load_results(tmp_path)
    assert [r["key"] for r in rows] == ["a", "b"]
    assert rows[0]["rmse"] == 2.0 and rows[0]["status"] == "ok"


def test_second_sweep_on_the_same_folder_is_refused(tmp_path):
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        import socket

        (tmp_path / LOCK_FILE).write_text(f"{sleeper.pid} {socket.gethostname()}\n")
        with pytest.raises(SweepLocked, match=f"process {sleeper.pid}"):
            run_sweep(tiny_flights(1), tmp_path, workers=0, progress=False)
        assert load_results(tmp_path) == []
    finally:
        sleeper.kill()
        sleeper.wait()
    # now its owner is dead: the lock is stale and taken over
    with SweepLock(tmp_path) as lock:
        assert lock.held
        assert (tmp_path / LOCK_FILE).read_text().split()[0] == str(os.getpid())
        with pytest.raises(SweepLocked):
            SweepLock(tmp_path).acquire()
    assert not (tmp_path / LOCK_FILE).exists()


def test_cli_refuses_a_locked_folder(tmp_path, capsys):
    from rampnet.cli import main

    with SweepLock(tmp_path):
        code = main(["reproduce", "--only", "table3", "--out", str(tmp_path)])
    assert code == 2
    assert "another sweep" in capsys.readouterr().err


# ------------------------------------------------------------------ task kinds
def test_infeasible_reference_is_recorded_not_flown(tmp_path):
    t = fly_task(controller="nominal-mpc", trajectory="circle", radius=3.0, speed=12.5)
    res = run_sweep([t], tmp_path, workers=0, progress=False)
    (row,) = load_results(tmp_path)
    assert row["status"] == "infeasible" and res.statuses["infeasible"] == 1
    assert row["feasible"] is False and row["peak_accel_needed"] > row["accel_available"]
    assert "infeasible" in row["error"]
    assert not (tmp_path / "flights" / t.key).exists()
    assert run_sweep([t], tmp_path, workers=0, progress=False).ran == 0  # final


def test_train_without_train_model_is_skipped_and_retried(tmp_path, monkeypatch):
    monkeypatch.setenv("RAMPNET_TRAIN_MODEL", "rampnet.no_such_trainers:train_model")
    data = collect_task(seed=0, radii=(3.0,), speeds=(1.0,))
    model = train_task("pinn", data, "quick", seed=0)
    fly = fly_task(model, controller="ramp-net", trajectory="circle", duration=5.0)
    def fake_collect(task, out):  # an ok collect records the file it wrote (issue 34)
        p = sweep_mod.data_path(out, task.key)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(b"dataset")
        return {"status": "ok", "files": sweep_mod.file_digests(out, [p])}

    monkeypatch.setattr(sweep_mod, "_run_collect", fake_collect)
    run_sweep([data, model, fly], tmp_path, workers=0, progress=False)
    rows = {r["key"]: r for r in load_results(tmp_path)}
    assert rows[model.key]["status"].startswith("skipped: trainer 'rampnet.no_such_trainers")
    assert rows[fly.key]["status"].startswith(f"skipped: model {model.key}")

    # once a trainer exists, the next run trains (and only then flies)
    import types

    calls = []

    def fake_train_model(kind, data_path, out_path, **opts):
        calls.append((kind, opts))
        Path(out_path).write_text("model")
        return {"epochs": 3}

    mod = types.ModuleType("rampnet_fake_trainers")
    mod.train_model = fake_train_model
    monkeypatch.setitem(sys.modules, "rampnet_fake_trainers", mod)
    monkeypatch.setenv("RAMPNET_TRAIN_MODEL", "rampnet_fake_trainers:train_model")
    res = run_sweep([data, model], tmp_path, workers=0, progress=False)
    assert res.already_done == 1 and res.ran == 1
    row = {r["key"]: r for r in load_results(tmp_path)}[model.key]
    assert row["status"] == "ok" and row["train_s"] >= 0 and row["train_info"] == {"epochs": 3}
    # the trainer gets the resolved config value (the one the task is keyed by), not a name
    from rampnet.learning.pinn_train import TrainConfig

    assert calls == [("pinn", {"config": TrainConfig.preset("quick", seed=0, progress=False)})]
    assert type(calls[0][1]["config"]) is TrainConfig


# ------------------------------------------------------------------ plan
def test_plan_shares_models_and_only_validates():
    # the quick grids in both regimes, Fig. 6 on D and D-wide (the quick run's own default is
    # one regime and D-wide only)
    both = ["paper", "calibrated"]
    cfg = make_config("quick", overrides={"regimes": both, "generalization": {"regimes": both},
                                          "fig6": {"datasets": FULL["fig6"]["datasets"]}})
    plan = build_plan(cfg)
    assert set(plan) == {"fig4", "fig5", "fig6", "table3", "ablations", "generalization",
                         "robustness", "adaptation", "actuator"}
    default_data = {t.key for t in plan["fig5"] if t.kind == "collect"}
    trains = {e: {t.key for t in ts if t.kind == "train" and t.params["model"] == "pinn"
                  and t.labels["opts"]["data_ratio"] == 1.0 and len(t.labels["opts"]) == 3
                  and t.params["data"] in default_data}
              for e, ts in plan.items()}
    assert trains["fig4"] == trains["fig5"] == trains["fig6"] == trains["ablations"] \
        == trains["generalization"]
    # the robustness experiment's unchanged plant is the calibrated regime: its model is fig5's
    assert trains["robustness"] and trains["robustness"] <= trains["fig5"]
    # Fig. 6 also trains every learned model on D-wide; the generalization suite on each
    # regime's own D; every learned flight of a dataset/regime uses a model of that data
    collects = {t.key: t for t in plan_tasks(plan) if t.kind == "collect"}
    wide = [t for t in plan["fig6"] if t.kind == "collect" and t.labels.get("dataset") == "D-wide"]
    assert len(wide) == len(cfg["regimes"]) and 7.5 in wide[0].params["config"]["speeds"]
    models = {t.key: t for ts in plan.values() for t in ts if t.kind == "train"}
    for exp, label in (("fig6", "dataset"), ("generalization", "regime")):
        for t in plan[exp]:
            if t.kind == "fly" and t.params["model"]:
                data = collects[models[t.params["model"]].params["data"]]
                if label == "regime":
                    assert data.params["config"]["disturbances"] == t.params["spec"]["disturbances"]
                else:
                    assert (data.key in default_data) == (t.labels["dataset"] == "D")
    regimes = {t.params["spec"]["disturbances"] for t in plan["generalization"] if t.kind == "fly"}
    assert regimes == set(cfg["generalization"]["regimes"])
    tasks = plan_tasks(plan)
    keys = {t.key for t in tasks}
    assert len(keys) == len(tasks)
    assert all(d in keys for t in tasks if t.kind == "fly" for d in t.deps)
    methods = {t.params["spec"]["controller"] for t in tasks if t.kind == "fly"}
    assert methods == {"nominal-mpc", "ideal-mpc", "ramp-net", "knode-mpc", "gp-mpc", "pid",
                       "ramp-net-id"}
    quick = plan_tasks(build_plan(make_config("quick")))
    assert len(quick) < len(tasks)
    assert parse_only("fig4, table2") == ["fig4", "fig6"]
    with pytest.raises(ConfigError, match="--only"):
        parse_only("fig7")
    with pytest.raises(ConfigError, match="--seeds"):
        make_config("quick", seeds=0)


def test_a_training_that_reads_no_data_is_keyed_without_it_and_shared_by_regimes():
    """A physics-only PINN with P from the flight envelope alone reads nothing of D but its
    step: trained on two different datasets it is the same network, so the plan keys it
    without the dataset and both plant regimes share one training per seed."""
    import torch

    from rampnet.learning.dataset import synthetic_dataset
    from rampnet.learning.pinn_train import TrainConfig, train_pinn
    from rampnet.quadrotor import hummingbird
    from rampnet.registry import reads_data

    af = hummingbird()
    cfg = TrainConfig.preset("quick", mode="physics", n_points=300, hidden=(8,), max_epochs=5,
                             threads=1)
    assert not cfg.reads_data and reads_data("pinn", "quick", mode="physics") is False
    a, b = (train_pinn(cfg, af, synthetic_dataset(400, 0.05, af, seed=s)) for s in (1, 2))
    for (k, x), (_, y) in zip(a.net.state_dict().items(), b.net.state_dict().items()):
        assert torch.equal(x, y), k
    box = TrainConfig.preset("quick", mode="physics", envelope_fraction=0.5)
    assert box.reads_data and reads_data("pinn", "quick", mode="physics", envelope_fraction=0.5)
    assert reads_data("pinn", "paper") and reads_data("knode", "paper") and reads_data("gp")

    cfg = make_config("full", seeds=2)
    trains = [t for t in plan_tasks(build_plan(cfg)) if t.kind == "train"]
    free = [t for t in trains if t.params["data"] is None]
    assert len(cfg["regimes"]) == 2 and len(free) == 2  # one per seed, not one per regime
    assert all(t.params["config"]["mode"] == "physics" for t in free)
    assert all(t.params["data"] is not None for t in trains if t not in free)


# ------------------------------------------------------------------ report
def test_report_has_every_section_and_figure(tmp_path):
    cfg = make_config("quick", seeds=2)
    text = report_of(tmp_path, cfg, fake_rows(cfg, np.random.default_rng(0)))
    heads = [line for line in text.splitlines() if line.startswith("## ")]
    assert heads[0] == "## Verdict: did the paper reproduce?"  # the report opens with it
    for head in ("## Task status", "## Fig. 4", "## Fig. 5", "## Fig. 6 and Table II",
                 "## Table III", "## Ablations", "## Solve times per controller",
                 "## Appendices"):
        assert head in text, head
    # the appendices are linked, not inlined
    appendix = (tmp_path / "appendix.md").read_text()
    for head in ("## Choices of this reproduction", "## Deviations from the paper"):
        assert head in appendix and head not in text, head
    assert "](appendix.md#choices-of-this-reproduction)" in text and "](config.json)" in text
    assert "Eq. (8b)" in appendix and "Eq. (8b)" not in text  # docs/deviations.md content
    for name in ("fig4_skewness.png", "fig5_heatmaps.png", "fig6_rmse.png", "paper_vs_ours.png",
                 "solve_times.png"):
        assert (tmp_path / name).stat().st_size > 10_000
        assert f"]({name})" in text
    assert f"({PAPER_TABLE2['nominal-mpc']['circle']:.2f})" in text  # paper beside ours
    assert "4.14e-04" in text and "46.07" in text and "1687" in text
    assert "infeasible" in text and "±" in text  # infeasible marked, seeds aggregated
    assert "torch" in text and "casadi" in text and "cores" in text


def test_report_runs_every_experiment_in_each_regime(tmp_path):
    """With two plant regimes each experiment (but Table III and the generalization suite,
    which has its own regimes) is planned and reported per regime, with its own D, models,
    figures and a side-by-side table of the key numbers."""
    regimes = ["paper", "paper-deterministic"]
    cfg = make_config("quick", only="fig5,fig6,table3,generalization",
                      overrides={"regimes": regimes, "fig6": {"datasets": FULL["fig6"]["datasets"]}})
    plan = build_plan(cfg)
    for exp in ("fig5", "fig6"):
        for t in plan[exp]:
            if t.kind == "fly":
                assert t.params["spec"]["disturbances"] == t.labels["regime"]
            if t.kind == "collect":
                assert t.params["config"]["disturbances"] == t.labels["regime"]
        assert {t.labels["regime"] for t in plan[exp]} == set(regimes)
    one = build_plan(make_config("quick", only="fig5", overrides={"regimes": ["paper"]}))
    assert {t.key for t in one["fig5"]} < {t.key for t in plan["fig5"]}  # paper tasks shared
    text = report_of(tmp_path, cfg, fake_rows(cfg, np.random.default_rng(1)))
    assert "## Plant regimes side by side" in text and "Table II average (D)" in text
    for regime in regimes:
        assert f"## Fig. 5 — DTW heatmaps, % of nominal — `{regime}` plant" in text
    for name in ("fig5_heatmaps.png", "fig5_heatmaps_paper-deterministic.png",
                 "fig6_rmse.png", "fig6_rmse_wide_paper-deterministic.png",
                 "generalization.png"):
        assert (tmp_path / name).stat().st_size > 10_000, name
    assert text.count("## Generalization") == 1 and text.count("## Table III") == 1


def test_report_lists_every_reference_where_ramp_net_is_above_nominal(tmp_path):
    """The prior section counts, over Fig. 5, Fig. 6 and the generalization suite in every
    regime, the references where RAMP-Net's seed-mean DTW / RMSE exceeds nominal's; the
    expected counts are computed here from the plan directly (a second grouping)."""
    cfg = make_config("quick", seeds=2, overrides={"regimes": ["paper", "calibrated"]})
    rows = fake_rows(cfg, np.random.default_rng(2))
    plan = build_plan(cfg)
    by_key = {r["key"]: r for r in rows}
    # make RAMP-Net worse than nominal on two references, one only in RMSE
    flights = [t for exp in ("fig5", "fig6", "generalization") for t in plan[exp]
               if t.kind == "fly" and t.params["spec"]["controller"] == "ramp-net"
               and by_key[t.key]["status"] == "ok"]
    by_key[flights[0].key]["dtw"] *= 10
    by_key[flights[0].key]["rmse"] *= 10
    by_key[flights[-1].key]["rmse"] *= 10
    groups = {}
    for exp in ("fig5", "fig6", "generalization"):
        for t in plan[exp]:
            if t.kind != "fly":
                continue
            spec = dict(t.params["spec"])
            ctrl, seed = spec.pop("controller"), spec.pop("seed")
            g = groups.setdefault((exp, t.labels.get("regime"), t.labels.get("dataset"),
                                   json.dumps(spec, sort_keys=True)), {})
            row = by_key[t.key]
            if row["status"] == "ok":
                g.setdefault(ctrl, {})[seed] = (row["dtw"], row["rmse"])
    n = above_dtw = above_rmse = 0
    for g in groups.values():
        seeds = set(g.get("ramp-net", {})) & set(g.get("nominal-mpc", {}))
        if not seeds:
            continue
        n += 1
        mean = {m: np.mean([[g[m][sd][i] for sd in seeds] for i in (0, 1)], axis=1)
                for m in ("ramp-net", "nominal-mpc")}
        above_dtw += mean["ramp-net"][0] > mean["nominal-mpc"][0]
        above_rmse += mean["ramp-net"][1] > mean["nominal-mpc"][1]
    assert above_dtw >= 1 and above_rmse >= 2 and n >= 10
    text = report_of(tmp_path, cfg, rows)
    assert "## RAMP-Net against its nominal prior" in text
    assert (f"DTW is above nominal's on **{above_dtw} of {n}** references, its RMSE on "
            f"**{above_rmse} of {n}**") in text
    assert (tmp_path / "prior.png").stat().st_size > 10_000


def test_report_of_a_partial_sweep(tmp_path):
    cfg = make_config("quick", only="fig4,table3")
    (tmp_path / "config.json").write_text(json.dumps(cfg))
    text = write_report(tmp_path, rows=[]).read_text()
    assert "not run" in text and "## Fig. 4" in text and "## Fig. 5" not in text


# ------------------------------------------------------------------ executors
def test_process_pool_matches_inline(tmp_path):
    tasks = tiny_flights(3)
    run_sweep(tasks, tmp_path / "inline", workers=0, progress=False)
    run_sweep(tasks, tmp_path / "pool", workers=2, progress=False)
    assert comparable(load_results(tmp_path / "inline")) == \
        comparable(load_results(tmp_path / "pool"))


def test_ray_matches_local(tmp_path):
    pytest.importorskip("ray", reason="ray not installed (pip install 'rampnet[ray]')")
    tasks = tiny_flights(3)
    run_sweep(tasks, tmp_path / "local", workers=1, progress=False)
    run_sweep(tasks, tmp_path / "ray", executor="ray", workers=2, progress=False)
    assert comparable(load_results(tmp_path / "local")) == \
        comparable(load_results(tmp_path / "ray"))


@pytest.mark.parametrize("mode", ["quick", "full"])
def test_every_planned_flight_builds_its_reference(mode):
    """A planned flight whose spec or reference is refused would only show up as an error row
    after the sweep (a 10 s quick cap once broke Fig. 6's ramp-limited references): every
    fly task of the plan validates and builds its trajectory up front."""
    from rampnet.flightspec import FlightSpec

    specs = {json.dumps(t.params["spec"], sort_keys=True)
             for t in plan_tasks(build_plan(make_config(mode)))
             if t.kind == "fly" and t.params["spec"]["controller"] == "nominal-mpc"}
    assert len(specs) > 10
    for text in specs:
        FlightSpec(**json.loads(text)).build_trajectory()
