"""The catalog of experiments (rampnet.experiments.catalog): one module per experiment, one
registry that the planner and the report both read."""
from __future__ import annotations

import inspect
import json
import types

import pytest

from rampnet.experiments import catalog, paper, report
from rampnet.experiments.catalog import MODULES
from rampnet.experiments.report_kit import Ctx


def test_every_experiment_has_a_module_in_the_registry():
    assert tuple(MODULES) == paper.EXPERIMENTS
    assert paper.EXPERIMENTS == ("fig4", "fig5", "fig6", "table3", "ablations", "generalization",
                                 "robustness", "adaptation", "actuator")
    for name, mod in MODULES.items():
        assert mod.NAME == name
        assert mod.__name__ == f"rampnet.experiments.catalog.{name}"


@pytest.mark.parametrize("name", list(MODULES))
def test_every_experiment_module_offers_the_same_interface(name):
    mod = MODULES[name]
    assert isinstance(mod.ALIASES, tuple) and all(isinstance(a, str) for a in mod.ALIASES)
    assert isinstance(mod.PER_REGIME, bool)
    assert isinstance(mod.FULL, dict) and isinstance(mod.QUICK, dict)
    assert set(mod.QUICK) == set(mod.FULL)  # the quick grid is the full one, made smaller
    assert isinstance(mod.NOTES, list) and all(isinstance(n, str) for n in mod.NOTES)
    assert list(inspect.signature(mod.plan).parameters) == ["cfg", "seed", "tools"]
    assert list(inspect.signature(mod.section).parameters) == ["ctx"]
    # the grids of the run are the modules' grids
    assert paper.FULL[name] == mod.FULL and paper.QUICK[name] == mod.QUICK


def test_the_grids_are_the_common_keys_and_one_key_per_experiment():
    for mode, common in (("full", paper.COMMON_FULL), ("quick", paper.COMMON_QUICK)):
        assert set(paper.MODES[mode]) == set(common) | set(MODULES)
        assert not set(common) & set(MODULES)


def test_aliases_are_unique_and_resolve():
    aliases = [a for m in MODULES.values() for a in m.ALIASES]
    assert len(set(aliases)) == len(aliases) and not set(aliases) & set(MODULES)
    assert paper.ALIASES == {"table2": "fig6"}
    assert paper.parse_only("table2,fig4") == ["fig4", "fig6"]


def test_regime_free_experiments():
    assert [n for n, m in MODULES.items() if not m.PER_REGIME] == ["table3", "generalization",
                                                                      "robustness", "adaptation",
                                                                      "actuator"]


def test_one_module_is_an_experiment_for_the_planner_and_the_report(tmp_path, monkeypatch):
    """An experiment registered in MODULES is planned, reported and noted, with no other edit."""
    fake = types.ModuleType("fake")
    fake.NAME, fake.ALIASES, fake.PER_REGIME = "fake", (), True
    fake.FULL = fake.QUICK = {"speed": 1.25}
    fake.NOTES = ["Fake: a choice of the fake experiment."]

    def plan(cfg, seed, tools):
        tools.add(tools.fly("nominal-mpc", tools.data, seed, trajectory="circle", radius=3.0,
                            speed=cfg["fake"]["speed"]), role="baseline")

    def section(ctx: Ctx):
        speeds = sorted({t.params["spec"]["speed"] for t in ctx.flights("fake", "baseline")})
        return f"## Fake experiment\n{len(ctx.tasks('fake'))} tasks at {speeds} m/s\n", []

    fake.plan, fake.section = plan, section
    monkeypatch.setitem(catalog.MODULES, "fake", fake)
    cfg = {**paper.make_config("quick", "table3", overrides={"regimes": ["paper", "calibrated"]}),
           "fake": fake.QUICK}
    cfg["experiments"] = ["table3", "fake"]
    plan_ = paper.build_plan(cfg)
    regimes = paper.plan_regimes(cfg)
    assert len(regimes) == 2
    # per regime: its D and one flight, labelled with the experiment and the regime
    assert [(t.kind, t.labels["regime"]) for t in plan_["fake"]] == \
        [(k, r) for r in regimes for k in ("collect", "fly")]
    assert all(t.labels["experiment"] == "fake" for t in plan_["fake"])
    (tmp_path / "config.json").write_text(json.dumps(cfg))
    text = report.write_report(tmp_path, rows=[]).read_text()
    for r in regimes:
        assert f"## Fake experiment — `{r}` plant\n2 tasks at [1.25] m/s" in text
    # its choices are in the linked appendix
    assert "- Fake: a choice of the fake experiment." in (tmp_path / "appendix.md").read_text()
    assert "## Table III" in text


def test_reproduce_help_names_every_experiment(capsys):
    """The CLI's --only help is written out (the CLI does not import the experiments at start-up);
    it must name every experiment and alias of the catalog."""
    from rampnet.cli import main
    from rampnet.experiments.paper import ALIASES, EXPERIMENTS

    with pytest.raises(SystemExit):
        main(["reproduce", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for name in (*EXPERIMENTS, *ALIASES):
        assert name in text, name


def _airframes_in(value) -> list[dict]:
    """Every airframe value (a dict with ``mass`` and ``inertia``) nested in ``value``."""
    if isinstance(value, dict):
        if "mass" in value and "inertia" in value:
            return [value]
        return [a for v in value.values() for a in _airframes_in(v)]
    if isinstance(value, (list, tuple)):
        return [a for v in value for a in _airframes_in(v)]
    return []


@pytest.mark.parametrize("mode", ["quick", "full"])
def test_every_task_works_on_the_runs_airframe(mode):
    """The rule behind Table III timing the Hummingbird under --airframe: with a user's airframe,
    every task that builds a vehicle (collect, fly, latency) carries that airframe and no other,
    and every training reads it from its collected data (it depends on a collect task)."""
    from rampnet.quadrotor.params import hummingbird

    frame = {**hummingbird().to_dict(), "name": "user", "mass": 0.9}
    cfg = paper.make_config(mode, overrides={"airframe": frame})
    tasks = paper.plan_tasks(paper.build_plan(cfg))
    by_key = {t.key: t for t in tasks}
    kinds = set()
    for t in tasks:
        kinds.add(t.kind)
        if t.kind == "train":
            assert any(by_key[d].kind == "collect" for d in t.deps if d in by_key), t.describe()
            assert _airframes_in(t.params) == [], t.describe()
            continue
        found = _airframes_in(t.params)
        assert found and all(a["name"] == "user" and a["mass"] == 0.9 for a in found), \
            t.describe()
    assert kinds == {"collect", "train", "fly", "latency"}


def test_latency_table_times_the_given_airframe(monkeypatch):
    """latency_table builds its data and model on the airframe it is given, not the
    Hummingbird (stopped at the first use of the vehicle)."""
    from rampnet.experiments import latency
    from rampnet.quadrotor.params import hummingbird

    seen = []

    def spy(n, T, af, seed=0):
        seen.append(af)
        raise RuntimeError("stop")

    monkeypatch.setattr(latency, "synthetic_dataset", spy)
    frame = {**hummingbird().to_dict(), "name": "user", "mass": 0.9}
    for given, name in ((frame, "user"), (None, hummingbird().name)):
        with pytest.raises(RuntimeError, match="stop"):
            latency.latency_table(repeats=1, airframe=given)
        assert seen[-1].name == name
