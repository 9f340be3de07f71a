"""The paper's experiments (Sanyal & Roy, ICRA 2023, Section V) as task lists.

:func:`make_config` resolves ``--quick`` / ``--full``, ``--only`` and ``--seeds`` into one
JSON-able dict (written to ``config.json`` beside the results); :func:`build_plan` turns it
into ``{experiment: [Task, ...]}``. This module holds the machinery and the keys every
experiment shares (``collect``, ``flight``, ``regimes``, the training preset); each experiment
is one module of :mod:`rampnet.experiments.catalog` with its grid, its plan, the paper's
numbers and its report section, and :data:`FULL` / :data:`QUICK` are assembled from them:
adding a trajectory, a speed or a method to an experiment is one entry in its module.

Experiments (:data:`rampnet.experiments.catalog.MODULES`, in this order):
  * ``fig4`` (``catalog/fig4.py``) -- data skewness |D|/|P| in {1/16 .. 1}, |P| + |D| fixed,
    RAMP-Net and KNODE-MPC on circles r = 3, 4 m at 1 m/s: DTW % of nominal and training time.
  * ``fig5`` (``catalog/fig5.py``) -- heatmaps of DTW % of nominal over radius x max speed,
    circle and lemniscate, RAMP-Net / KNODE-MPC / GP-MPC trained on the default dataset D.
  * ``fig6`` (+ Table II, ``catalog/fig6.py``) -- RMSE of all six controllers, r = 3 m,
    2.5 .. 12.5 m/s, random, circle, lemniscate, with models trained on D and on D-wide;
    Table II = relative increase from Ideal of the speed-averaged RMSE.
  * ``table3`` (``catalog/table3.py``) -- latency of one PINN step vs Euler, RK4, RK45.
  * ``ablations`` (``catalog/ablations.py``) -- variants of the RAMP-Net training vs the full
    RAMP-Net, circle r = 3 m at 1 m/s: DTW % of nominal.
  * ``generalization`` (not in the paper, ``catalog/generalization.py``) -- references absent
    from D, every controller, in each plant regime of its own ``regimes``: DTW and RMSE % of
    nominal per case.

Every experiment but ``table3`` and ``generalization`` (``PER_REGIME``) is planned once per
plant regime of ``regimes``: D collected, models trained and flights flown in that regime.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass
from collections.abc import Callable

from rampnet.errors import ConfigError
from rampnet.experiments.catalog import MODULES
from rampnet.experiments.sweep import Task, collect_task, fly_task, train_task
from rampnet.registry import MODEL_OF_CONTROLLER

EXPERIMENTS = tuple(MODULES)
#: ``--only`` also accepts the table names of experiments that share a sweep
ALIASES = {alias: name for name, mod in MODULES.items() for alias in mod.ALIASES}

# ------------------------------------------------------------------ grids
#: the keys every experiment reads; each experiment's own key is its module's FULL / QUICK
COMMON_FULL: dict = {
    "train_preset": "paper",
    "n_points": 5000,
    "collect": {"trajectory": "circle", "radii": [3.0, 4.0],
                "speeds": [0.5, 0.75, 1.0, 1.25, 1.5, 1.75],
                "disturbances": "paper", "excitation_std": 0.25},
    "flight": {"disturbances": "paper", "height": 1.0},
    # plant regimes of every PER_REGIME experiment (each: its own D): the literal plant (the
    # paper's words: 1 N thrust noise) and the calibrated one (docs/calibration.md: the
    # plant quantities the paper leaves open, searched on the Nominal-vs-Ideal rows only);
    # the report's headline is the calibrated one
    "regimes": ["paper", "calibrated"],
}
COMMON_QUICK: dict = {
    **COMMON_FULL,
    "train_preset": "quick",
    "n_points": 1000,
    # flights capped at 10 s (a full lap at 0.5 m/s is 38-50 s) but Fig. 6's (speed ramps):
    # the quick run is a smoke reproduction of every section, not the paper's numbers
    "flight": {**COMMON_FULL["flight"], "duration": 10.0},
}
FULL: dict = copy.deepcopy({**COMMON_FULL, **{name: m.FULL for name, m in MODULES.items()}})
QUICK: dict = copy.deepcopy({**COMMON_QUICK, **{name: m.QUICK for name, m in MODULES.items()}})
MODES = {"quick": QUICK, "full": FULL}


def parse_only(text: str | None) -> list[str]:
    """``"fig4,table2"`` -> ``["fig4", "fig6"]`` (validated, de-duplicated, paper order)."""
    if not text:
        return list(EXPERIMENTS)
    names = []
    for raw in text.split(","):
        name = raw.strip().lower()
        if not name:
            continue
        name = ALIASES.get(name, name)
        if name not in EXPERIMENTS:
            raise ConfigError("--only", raw.strip(),
                              f"a comma-separated list of {', '.join(EXPERIMENTS + tuple(ALIASES))}")
        names.append(name)
    return [e for e in EXPERIMENTS if e in names]


def make_config(mode: str = "quick", only: list[str] | str | None = None, seeds: int = 1,
                overrides: dict | None = None) -> dict:
    """The resolved configuration of a ``rampnet reproduce`` run (JSON-able)."""
    if mode not in MODES:
        raise ConfigError("mode", mode, " or ".join(MODES))
    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
        raise ConfigError("--seeds", seeds, "an integer >= 1")
    experiments = parse_only(only) if not isinstance(only, list) else parse_only(",".join(only))
    cfg = copy.deepcopy(MODES[mode])
    for key, value in (overrides or {}).items():
        if isinstance(value, dict) and isinstance(cfg.get(key), dict):
            cfg[key] = {**cfg[key], **value}
        else:
            cfg[key] = value
    if cfg.get("airframe") is not None:  # the vehicle of every dataset and flight, a value
        from rampnet.quadrotor.params import Airframe

        frame = Airframe.from_dict(cfg["airframe"]).to_dict()
        cfg["airframe"] = frame
        cfg["collect"] = {**cfg.get("collect", {}), "airframe": frame}
        cfg["flight"] = {**cfg.get("flight", {}), "airframe": frame}
    cfg.update(mode=mode, experiments=experiments, seeds=list(range(seeds)))
    return cfg


# ------------------------------------------------------------------ plan
@dataclass(frozen=True)
class PlanTools:
    """What :func:`build_plan` hands an experiment's ``plan(cfg, seed, tools)`` (the
    interface is in :mod:`rampnet.experiments.catalog`)."""

    add: Callable[..., Task]    # add(task, **labels) -> task: joins the experiment, labelled
    model: Callable[..., Task]  # model(method, data, seed, **opts) -> train task
    fly: Callable[..., Task]    # fly(method, data, seed, model_task=None, **spec) -> fly task
    regime: str | None = None   # PER_REGIME experiments: the plant regime ...
    data: Task | None = None    # ... and its dataset D (already added, role "data")


def plan_regimes(cfg: dict) -> list[str]:
    """The plant regimes of the PER_REGIME experiments: ``regimes``, else the flights' plant."""
    return list(cfg.get("regimes") or [cfg.get("flight", {}).get("disturbances", "paper")])


def _labelled(task: Task, experiment: str, **labels) -> Task:
    return Task(task.kind, task.params, task.deps,
                {**task.labels, "experiment": experiment, **labels})


def build_plan(cfg: dict) -> dict[str, list[Task]]:
    """``{experiment: [Task, ...]}`` (dependencies included in each list, tasks shared by key).

    Every learned model of a seed is trained on that seed's dataset D; ``n_points`` and
    ``data_ratio`` are passed explicitly, so the fig4 point |D|/|P| = 1 *is* the model of
    fig5, fig6 and the ablations (one training run, one key).
    """
    plan: dict[str, list[Task]] = {}
    preset, n_points = cfg["train_preset"], int(cfg["n_points"])
    flight = dict(cfg.get("flight", {}))

    def model(method: str, data: Task, seed: int, **opts) -> Task:
        opts = {"n_points": n_points, "data_ratio": 1.0, "seed": seed, **opts}
        return train_task(MODEL_OF_CONTROLLER[method], data, preset, **opts)

    def fly(method, data, seed, model_task=None, **spec):
        if method in MODEL_OF_CONTROLLER and model_task is None:
            model_task = model(method, data, seed)
        return fly_task(model_task, controller=method, seed=seed, **{**flight, **spec})

    regimes = plan_regimes(cfg)
    for exp in cfg["experiments"]:
        experiment = MODULES[exp]
        tasks: list[Task] = []

        def add(t: Task, **labels) -> Task:
            tasks.append(_labelled(t, exp, **labels))  # noqa: B023 - called in this iteration only
            return t

        for seed in cfg["seeds"]:
            if not experiment.PER_REGIME:
                experiment.plan(cfg, seed, PlanTools(add, model, fly))
                continue
            for regime in regimes:
                experiment.plan(cfg, seed, _in_regime(cfg, seed, regime, add, model, fly))
        plan[exp] = tasks
    return plan


def _in_regime(cfg: dict, seed: int, regime: str, add_task, model, fly_in) -> PlanTools:
    """The tools of a PER_REGIME experiment for one seed in plant regime ``regime``: its D
    collected (and added) in that regime, flights flown in it, every task labelled with it."""
    def add(t: Task, **labels) -> Task:
        return add_task(t, regime=regime, **labels)

    def fly(*args, **spec) -> Task:
        return fly_in(*args, **{"disturbances": regime, **spec})

    data = add(collect_task(seed=seed, **{**cfg["collect"], "disturbances": regime}),
               role="data")
    return PlanTools(add, model, fly, regime, data)


def plan_tasks(plan: dict[str, list[Task]]) -> list[Task]:
    """All tasks of ``plan`` once each, with the experiments that use them in ``labels``."""
    merged: dict[str, Task] = {}
    users: dict[str, list[str]] = {}
    for exp, tasks in plan.items():
        for t in tasks:
            merged.setdefault(t.key, t)
            if exp not in users.setdefault(t.key, []):
                users[t.key].append(exp)
    # a task's own labels (a training's preset and options) travel with it
    own = ("preset", "opts")
    return [Task(t.kind, t.params, t.deps,
                 {**{n: t.labels[n] for n in own if n in t.labels}, "experiments": users[k]})
            for k, t in merged.items()]
