"""``rampnet reproduce --plan`` and what a plan costs (experiments/cost.py), and the rule
that no work runs twice: no two tasks of a plan with different keys do the same work."""
from __future__ import annotations

import collections
import functools
import json
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest

from rampnet.cli import main
from rampnet.experiments import cost, paper
from rampnet.experiments.store import stable_hash
from rampnet.experiments.sweep import NOISE_FIELDS, flight_params, fly_task, seed_matters


@functools.lru_cache(maxsize=8)
def _planned(mode, seeds, only, overrides_json):
    cfg = paper.make_config(mode, only, seeds, json.loads(overrides_json))
    return paper.build_plan(cfg, paper.MAX_TASKS_CEILING)


def _plan(mode="quick", seeds=1, only=None, overrides=None):
    """The plan of a run (planned once per module: the full one takes seconds)."""
    return _planned(mode, seeds, only, json.dumps(overrides))


# ------------------------------------------------------------------ the --plan table
def test_plan_rows_count_the_plans_tasks():
    """The "all" rows are len(plan_tasks) per kind; each experiment's rows its distinct
    tasks, split into shared-with-earlier and new, the new ones summing to the total."""
    plan = _plan("quick")
    tasks = paper.plan_tasks(plan)
    rows = cost.plan_costs(plan)
    want = collections.Counter(t.kind for t in tasks)
    got = {r["kind"]: r["tasks"] for r in rows if r["experiment"] == "all"}
    assert got == dict(want)
    for exp, ts in plan.items():
        mine = collections.Counter(t.kind for t in {t.key: t for t in ts}.values())
        assert {r["kind"]: r["tasks"] for r in rows if r["experiment"] == exp} == dict(mine)
        for r in (r for r in rows if r["experiment"] == exp):
            assert r["shared"] + r["new"] == r["tasks"]
    new = collections.Counter()
    for r in rows:
        if r["experiment"] != "all":
            new[r["kind"]] += r["new"]
    assert new == want
    c = cost.plan_task_s(plan)
    assert sum(r["core_s"] for r in rows if r["experiment"] == "all") == pytest.approx(
        sum(c.values()), rel=1e-12)


def test_cli_plan_prints_counts_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["reproduce", "--plan", "--only", "fig4,table3", "--out", str(out),
                 "--workers", "2"]) == 0
    text = capsys.readouterr().out
    assert not out.exists()
    tasks = paper.plan_tasks(_plan("quick", only="fig4,table3"))
    for kind, n in collections.Counter(t.kind for t in tasks).items():
        assert f"| **all** | {kind} | {n} |" in text
    assert f"{len(tasks)} tasks, estimated" in text and "on 2 worker(s)" in text


def test_cli_plan_on_a_runs_folder_puts_its_measured_core_time_beside(tmp_path, capsys):
    """``--plan --out RUN``: each row also gives the tasks RUN finished, their summed wall_s
    and its ratio to their estimate (here: every fig4 flight done at twice its estimate, the
    rest not run)."""
    from rampnet.experiments.store import ResultStore

    plan = _plan("quick", only="fig4,table3")
    est = cost.plan_task_s(plan)
    flights = {t.key for t in paper.plan_tasks(plan) if t.kind == "fly"}
    out = tmp_path / "run"
    out.mkdir()
    store = ResultStore(out)
    for k in sorted(flights):
        store.append({"key": k, "kind": "fly", "status": "ok", "rmse": 0.1, "dtw": 1.0,
                      "wall_s": 2.0 * est[k]})
    store.append({"key": "not-in-the-plan", "kind": "fly", "status": "ok", "wall_s": 1e6})
    assert main(["reproduce", "--plan", "--only", "fig4,table3", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    total = sum(est[k] for k in flights)
    row = next(ln for ln in text.splitlines() if ln.startswith("| **all** | fly |"))
    assert row.endswith(f"| {len(flights)} | {2 * total:.0f} | 2.00x |"), row
    assert next(ln for ln in text.splitlines()
                if ln.startswith("| **all** | train |")).endswith("| 0 | 0 | - |")
    assert f"The run holds {len(flights)} of them: {2 * total:.0f} core s measured" in text


def test_cli_plan_follows_seeds_and_overrides(tmp_path, capsys):
    ov = tmp_path / "ov.json"
    ov.write_text(json.dumps({"fig4": {"ratios": [1.0]}}))
    assert main(["reproduce", "--plan", "--only", "fig4", "--seeds", "2", "--overrides",
                 str(ov), "--out", str(tmp_path / "o")]) == 0
    text = capsys.readouterr().out
    plan = _plan("quick", 2, "fig4", {"fig4": {"ratios": [1.0]}})
    n = len(paper.plan_tasks(plan))
    assert f"{n} tasks, estimated" in text
    assert n < len(paper.plan_tasks(_plan("quick", 2, "fig4")))


def test_plan_and_report_only_together_refused(tmp_path):
    assert main(["reproduce", "--plan", "--report-only", "--out", str(tmp_path)]) == 2


def test_plan_imports_no_torch():
    code = ("import sys; from rampnet.cli import main; main(['reproduce', '--plan', '--only', "
            "'fig5', '--out', '/nonexistent-rampnet-plan']); "
            "assert 'torch' not in sys.modules, 'torch imported'")
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)


# ------------------------------------------------------------------ the cost model
def test_flight_cost_is_fixed_plus_steps():
    """Analytic: fixed + flight time x control_rate x ms per step; twice the flight time
    twice the step part; an infeasible reference costs INFEASIBLE_S."""
    short = flight_params(controller="nominal-mpc", trajectory="circle", duration=10.0)
    long = {**short, "duration": 20.0}
    a, b = cost.flight_s(short), cost.flight_s(long)
    step = cost.FLIGHT_STEP_MS["nominal-mpc"] / 1000.0
    assert a == pytest.approx(cost.FLIGHT_FIXED_S["nominal-mpc"] + 1000 * step, rel=1e-12)
    assert b - a == pytest.approx(1000 * step, rel=1e-12)
    fast = flight_params(controller="nominal-mpc", trajectory="circle", speed=12.5)
    assert cost.flight_s(fast) == cost.INFEASIBLE_S
    adapt = {**short, "mpc": {**short["mpc"], "adapt": {"method": "observer"}}}
    assert cost.flight_s(adapt) - cost.FLIGHT_FIXED_S["nominal-mpc"] == pytest.approx(
        1000 * step * cost.ADAPT_FACTOR, rel=1e-12)


def test_training_on_noise_free_data_runs_to_max_epochs():
    """Early stopping on noisy D: patience + BEST_EPOCH epochs; on a noise-free plant's D
    (no gradient noise, docs/performance.md) every epoch up to max_epochs."""
    plan = _plan("full", 1, "generalization",
                 {"generalization": {"regimes": ["paper", "paper-deterministic"]}})
    by = {t.key: t for t in paper.plan_tasks(plan)}
    pinn = {by[t.params["data"]].params["config"]["disturbances"]: t for t in by.values()
            if t.kind == "train" and t.params["model"] == "pinn"}
    cfg = pinn["paper"].params["config"]
    per = cost.EPOCH_S[("pinn", "paper")] * cfg["n_points"] / cost.REFERENCE_POINTS
    assert cost.task_s(pinn["paper"], by) == pytest.approx(
        (cfg["patience"] + cost.BEST_EPOCH) * per, rel=1e-12)
    assert cost.task_s(pinn["paper-deterministic"], by) == pytest.approx(
        cfg["max_epochs"] * per, rel=1e-12)


def test_full_plan_is_accepted_with_headroom():
    n = len(paper.plan_tasks(_plan("full", 3)))
    assert n <= paper.MAX_TASKS // 2


def test_docs_full_table_is_todays_plan():
    """docs/reproduce.md's `--full --seeds 3` table: today's plan, count for count and
    (the model's constants being in the code) estimate for estimate."""
    doc = (Path(__file__).parents[1] / "docs" / "reproduce.md").read_text()
    block = doc.split("<!-- plan-full -->")[1]
    assert block.strip() == cost.plan_table(_plan("full", 3), 2).strip(), (
        "docs/reproduce.md's --full table is stale: paste `rampnet reproduce --full --seeds 3 "
        "--plan --workers 2` (its table) between the <!-- plan-full --> marks")


# ------------------------------------------------------------------ no work twice
def _effective(plan) -> dict[str, str]:
    """``{key: hash of the work}``: a task's params with what does not change the work
    removed (a flight's plant label ``disturbances`` beside its resolved ``plant``; the
    ``horizon`` / ``N`` / ``backend`` that ``mpc`` repeats; the seed of a flight that cannot
    depend on it, by a rule of its own here: no model, a plant with every noise std 0, a
    reference that takes no seed) and dependencies by their own effective hash."""
    by = {t.key: t for t in paper.plan_tasks(plan)}
    memo: dict[str, str] = {}

    def eff(key):
        if key is None:
            return None
        if key not in memo:
            t = by[key]
            p = json.loads(json.dumps(t.params))
            if t.kind == "collect":
                p["config"].pop("disturbances", None)
            elif t.kind == "train":
                p["data"] = eff(p["data"])
            elif t.kind == "fly":
                s = p["spec"]
                for name in ("disturbances", "horizon", "N", "backend"):
                    s.pop(name, None)
                p["model"] = eff(p["model"])
                if "lag_from" in p:
                    p["lag_from"] = eff(p["lag_from"])
                parts = [s["plant"], *s["plant"].get("events", [])]
                quiet = all(q.get(n, 0) == 0 for q in parts for n in NOISE_FIELDS)
                seeded = s["trajectory"] == "random" and s["trajectory_seed"] is None
                if quiet and p["model"] is None and "lag_from" not in p and not seeded:
                    s["seed"] = None
            memo[key] = stable_hash({"kind": t.kind, "params": p})
        return memo[key]

    return {k: eff(k) for k in by}


@pytest.mark.parametrize("overrides", [
    None,
    # the grids --full had before they were sized (noise-free plants, lemniscates, 5 m/s)
    {"generalization": {"regimes": ["paper", "paper-deterministic", "calibrated"]},
     "adaptation": {"regimes": ["paper-deterministic"], "trajectories": ["circle", "lemniscate"],
                    "speeds": [2.5, 5.0]},
     "actuator": {"regimes": ["paper"], "taus": [0.0, 0.03],
                  "variants": ["unknown", "airframe", "identified"]}},
])
def test_no_two_keys_do_the_same_work(overrides):
    plan = _plan("full", 2 if overrides else 3, overrides=overrides)
    eff = _effective(plan)
    groups = collections.defaultdict(list)
    for key, h in eff.items():
        groups[h].append(key)
    dups = [g for g in groups.values() if len(g) > 1]
    assert not dups, f"{len(dups)} pieces of work under several keys, e.g. {dups[0]}"


def test_seed_matters_rule():
    noisy = flight_params(controller="nominal-mpc", disturbances="paper")
    quiet = flight_params(controller="nominal-mpc", disturbances="paper-deterministic")
    assert seed_matters(noisy) and not seed_matters(quiet)
    assert seed_matters({**quiet, "trajectory": "random"})
    assert not seed_matters({**quiet, "trajectory": "random", "trajectory_seed": 7})
    assert seed_matters({**quiet, "trajectory": "mymodule:Mine"})
    events = {**quiet["plant"], "events": [{"time": 1.0, "wind_gust_std": 0.5}]}
    assert seed_matters({**quiet, "plant": events})
    # a flight keyed without its seed: seed 0 whatever seed it was asked with
    a = fly_task(None, controller="nominal-mpc", disturbances="paper-deterministic", seed=2)
    b = fly_task(None, controller="nominal-mpc", disturbances="paper-deterministic", seed=0)
    c = fly_task(None, controller="nominal-mpc", disturbances="paper", seed=2)
    assert a.key == b.key and c.params["spec"]["seed"] == 2


def test_a_flight_the_rule_keys_without_seed_is_the_same_for_every_seed():
    """The rule against the flights themselves: on the noise-free plant two seeds fly the
    same bits; on a noisy one they differ (so the comparison can fail)."""
    from rampnet.flightspec import FlightSpec, run_flight

    def fly(dist, seed):
        spec = FlightSpec(controller="nominal-mpc", trajectory="circle", speed=1.0,
                          duration=9.0, disturbances=dist, seed=seed)
        return run_flight(spec, plot=False).log.x

    assert np.array_equal(fly("paper-deterministic", 0), fly("paper-deterministic", 1))
    assert not np.array_equal(fly("paper", 0), fly("paper", 1))


def test_fit_constants_recovers_the_constants_rows_were_made_with():
    """Rows made from known costs give them back: flights at 1.5x the model's estimate give
    scale 1.5; trainings at 0.2 s per epoch at 2500 points give 0.4 s at REFERENCE_POINTS;
    rows not ok or without a wall_s are not read."""
    rows = []
    for steps in (1000, 2000, 3000):
        est = cost.FLIGHT_FIXED_S["ramp-net"] + steps * cost.FLIGHT_STEP_MS["ramp-net"] / 1e3
        rows.append({"kind": "fly", "status": "ok", "method": "ramp-net",
                     "steps_total": steps, "wall_s": 1.5 * est})
    rows += [{"kind": "train", "status": "ok", "method": "pinn", "preset": "paper",
              "opts": {"n_points": cost.REFERENCE_POINTS // 2}, "wall_s": 0.2 * n,
              "train_info": {"epochs_run": n}} for n in (100, 230)]
    rows += [{"kind": "fly", "status": "error: x", "method": "ramp-net", "steps_total": 9,
              "wall_s": 1e6}, {"kind": "train", "status": "ok", "method": "pinn"}]
    fit = cost.fit_constants(rows)
    assert fit["flight"] == {"ramp-net": {"scale": pytest.approx(1.5, rel=1e-12), "n": 3}}
    assert fit["epoch"] == {("pinn", "paper"): {"s": pytest.approx(0.4, rel=1e-12), "n": 2}}
    assert fit["collect"] == {"s": None, "n": 0}


def test_calibrate_cost_script_prints_the_fit_of_a_run(tmp_path):
    from rampnet.experiments.store import ResultStore

    store = ResultStore(tmp_path)
    store.append({"key": "a", "kind": "train", "status": "ok", "method": "knode",
                  "preset": "paper", "wall_s": 5.0, "train_info": {"epochs_run": 100}})
    script = Path(__file__).parents[1] / "scripts" / "calibrate_cost.py"
    out = subprocess.run([sys.executable, str(script), str(tmp_path)], check=True,
                         capture_output=True, text=True).stdout
    assert f"| knode, paper | 1 | 0.050 | {cost.EPOCH_S[('knode', 'paper')]:.3f} |" in out, out


@pytest.mark.parametrize("path", sorted((Path(__file__).parents[1] / "examples" / "overrides")
                                        .glob("*.json")), ids=lambda p: p.name)
def test_every_example_overrides_file_is_a_valid_plan(path):
    """examples/overrides/: each file is read and checked as --overrides is, and plans its
    experiment (named by the file's first word) in both modes without being refused."""
    overrides = paper.read_overrides(path)
    only = path.stem.split("-")[0]
    for mode in ("quick", "full"):
        plan = paper.build_plan(paper.make_config(mode, only, 1, overrides))
        assert paper.plan_tasks(plan), (path.name, mode)
