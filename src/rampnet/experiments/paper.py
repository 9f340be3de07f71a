"""The paper's experiments (Sanyal & Roy, ICRA 2023, Section V) as task lists, and its numbers.

:func:`make_config` resolves ``--quick`` / ``--full``, ``--only`` and ``--seeds`` into one
JSON-able dict (written to ``config.json`` beside the results); :func:`build_plan` turns it
into ``{experiment: [Task, ...]}``. The grids are plain lists in :data:`FULL` / :data:`QUICK`:
adding a trajectory, a speed or a method to an experiment is one entry there.

Experiments:
  * ``fig4`` -- data skewness |D|/|P| in {1/16 .. 1}, |P| + |D| fixed, RAMP-Net and KNODE-MPC
    on circles r = 3, 4 m at 1 m/s: DTW % of nominal and training time.
  * ``fig5`` -- heatmaps of DTW % of nominal over radius x max speed, circle and lemniscate,
    RAMP-Net / KNODE-MPC / GP-MPC trained on the default dataset (circles r = 3, 4 m).
  * ``fig6`` (+ Table II) -- RMSE of all six controllers, r = 3 m, 2.5 .. 12.5 m/s, random,
    circle, lemniscate; Table II = relative increase from Ideal of the speed-averaged RMSE.
  * ``table3`` -- latency of one PINN step vs Euler, RK4, RK45.
  * ``ablations`` -- sigma = 0, physics only, data only (vs the full RAMP-Net), circle r = 3 m
    at 1 m/s: DTW % of nominal.
  * ``generalization`` (not in the paper) -- references absent from D (other shapes, centres,
    heights, speeds, random references with seeds never used for D), every controller, in
    each plant regime of ``regimes`` (D collected and the models trained in that regime):
    DTW and RMSE % of nominal per case.

Fig. 6 runs once per dataset of ``fig6.datasets``: ``D`` (the default dataset, <= 1.75 m/s:
the fast references test extrapolation) and ``D-wide`` (D's circles also flown at the
evaluated speeds 2.5-7.5 m/s).
"""
from __future__ import annotations

import copy

from rampnet.errors import ConfigError
from rampnet.experiments.sweep import Task, collect_task, fly_task, latency_task, train_task
from rampnet.learning.collect import DATASETS
from rampnet.registry import CONTROLLERS, MODEL_OF_CONTROLLER

EXPERIMENTS = ("fig4", "fig5", "fig6", "table3", "ablations", "generalization")
#: ``--only`` also accepts the table names of experiments that share a sweep
ALIASES = {"table2": "fig6"}

# ------------------------------------------------------------------ published values
#: Table II: relative increase of the average RMSE from Ideal, |x - ideal| / ideal
PAPER_TABLE2 = {
    "nominal-mpc": {"random": 4.61, "circle": 44.23, "lemniscate": 51.45, "average": 33.43},
    "pid": {"random": 3.59, "circle": 29.81, "lemniscate": 46.67, "average": 26.67},
    "gp-mpc": {"random": 1.49, "circle": 13.35, "lemniscate": 30.01, "average": 14.95},
    "knode-mpc": {"random": 1.38, "circle": 11.02, "lemniscate": 26.97, "average": 13.12},
    "ramp-net": {"random": 1.05, "circle": 8.43, "lemniscate": 20.34, "average": 9.94},
}
#: Table III: seconds per model step, (mean, median); RAMP-Net on an RTX 2080 Ti (TensorFlow)
PAPER_TABLE3 = {"ramp-net": (4.14e-4, 2.67e-4), "euler": (5.25e-3, 5.09e-3),
                "rk4": (2.6e-3, 2.52e-3), "rk45": (9.4e-3, 5.4e-3)}
#: Fig. 5 text: DTW % of nominal averaged over the heatmap, and its std over the cells
PAPER_FIG5_MEAN = {"circle": {"ramp-net": 46.07, "knode-mpc": 53.63, "gp-mpc": 78.0},
                   "lemniscate": {"ramp-net": 47.41, "knode-mpc": 80.65, "gp-mpc": 92.79}}
PAPER_FIG5_STD = {"circle": {"ramp-net": 8.45, "knode-mpc": 6.24, "gp-mpc": 4.98},
                  "lemniscate": {"ramp-net": 11.65, "knode-mpc": 10.17, "gp-mpc": 4.42}}
#: Fig. 4 text / caption
PAPER_FIG4 = {"ramp_vs_knode_lower_error_pct": {3.0: 61.0, 4.0: 59.0},
              "ramp_faster_training_pct": 11.0, "training_time_range_s": (568.0, 1687.0),
              "ratio_1_16_over_100pct": "3 of 4 DTW errors exceed 100 % of nominal"}
#: Fig. 6 text: final multiples of Ideal's RMSE
PAPER_FIG6_TEXT = {"pid": 27.0, "gp-mpc": 15.0, "knode-mpc": 13.0, "ramp-net": 10.0}

# ------------------------------------------------------------------ grids
#: references absent from D (circles r = 3, 4 m about the origin at 1 m height, <= 1.75 m/s);
#: random references use trajectory seeds >= 1000, never used for D or tuning
GENERALIZATION_CASES = [
    {"name": "circle, 2 m height", "trajectory": "circle", "radius": 3.0, "speed": 1.0,
     "height": 2.0},
    {"name": "circle r = 2 m", "trajectory": "circle", "radius": 2.0, "speed": 1.5,
     "height": 1.0},
    {"name": "ellipse off-centre, 1.5 m height", "trajectory": "ellipse", "radius": 4.0,
     "speed": 1.5, "height": 1.5, "trajectory_params": {"centre": [6.0, -4.0], "aspect": 0.5}},
    {"name": "lemniscate 2.5 m/s", "trajectory": "lemniscate", "radius": 3.0, "speed": 2.5,
     "height": 1.0},
    {"name": "circle 4 m/s", "trajectory": "circle", "radius": 3.0, "speed": 4.0,
     "height": 1.0},
    {"name": "ellipse 3 m/s, 3 m height", "trajectory": "ellipse", "radius": 3.0,
     "speed": 3.0, "height": 3.0, "trajectory_params": {"centre": [-5.0, 5.0], "aspect": 0.6}},
    {"name": "random #1001 at 2 m/s", "trajectory": "random", "radius": 3.0, "speed": 2.0,
     "height": 1.0, "trajectory_seed": 1001},
    {"name": "random #1002 at 3 m/s, 2 m height", "trajectory": "random", "radius": 4.0,
     "speed": 3.0, "height": 2.0, "trajectory_seed": 1002},
]

FULL: dict = {
    "train_preset": "paper",
    "n_points": 5000,
    "collect": {"trajectory": "circle", "radii": [3.0, 4.0],
                "speeds": [0.5, 0.75, 1.0, 1.25, 1.5, 1.75],
                "disturbances": "paper", "excitation_std": 0.25},
    "flight": {"disturbances": "paper", "height": 1.0},
    "fig4": {"ratios": [1 / 16, 1 / 8, 1 / 4, 1 / 2, 1.0], "methods": ["ramp-net", "knode-mpc"],
             "trajectory": "circle", "radii": [3.0, 4.0], "speed": 1.0},
    "fig5": {"trajectories": ["circle", "lemniscate"], "radii": [2.0, 3.0, 4.0],
             "speeds": [0.5, 0.75, 1.0, 1.25, 1.5, 1.75],
             "methods": ["ramp-net", "knode-mpc", "gp-mpc"]},
    "fig6": {"trajectories": ["random", "circle", "lemniscate"], "radius": 3.0,
             "speeds": [2.5, 5.0, 7.5, 10.0, 12.5], "methods": list(CONTROLLERS),
             # dataset name -> overrides of "collect"
             "datasets": {name: {k: list(v) for k, v in DATASETS[name].items()}
                          for name in ("D", "D-wide")}},
    "table3": {"repeats": 2000, "T": 0.05, "hidden": [128, 128, 128, 128], "N": 20},
    "ablations": {"variants": {"ramp-net": {}, "sigma=0": {"sigma": 0.0},
                               "physics only": {"mode": "physics"},
                               "data only": {"mode": "data"},
                               "position input": {"position_input": True},
                               "D's box only": {"envelope_fraction": 0.0},
                               "w_physics = 1 (paper)": {"w_physics": 1.0},
                               "taylor ansatz": {"ansatz": "taylor"}},
                  "trajectory": "circle", "radius": 3.0, "speed": 1.0},
    # plant regimes of every experiment but table3 and generalization (each: its own D)
    # the literal plant (the paper's words: 1 N thrust noise) and the calibrated one
    # (docs/calibration.md: the plant quantities the paper leaves open, searched on the
    # Nominal-vs-Ideal rows only); the report's headline is the calibrated one
    "regimes": ["paper", "calibrated"],
    "generalization": {"regimes": ["paper", "paper-deterministic", "calibrated"],
                       "methods": list(CONTROLLERS), "cases": GENERALIZATION_CASES},
}
QUICK: dict = copy.deepcopy(FULL)
QUICK.update({
    "train_preset": "quick",
    "n_points": 1000,
    "fig4": {**FULL["fig4"], "ratios": [1 / 16, 1 / 4, 1.0], "radii": [3.0]},
    "fig5": {**FULL["fig5"], "radii": [3.0], "speeds": [0.5, 1.75]},
    "fig6": {**FULL["fig6"], "speeds": [2.5, 5.0]},
    "table3": {**FULL["table3"], "repeats": 200},
    # flights capped at 10 s (a full lap at 0.5 m/s is 38-50 s) but Fig. 6's (speed ramps):
    # the quick run is a smoke reproduction of every section, not the paper's numbers
    "flight": {**FULL["flight"], "duration": 10.0},
})
QUICK["generalization"] = {**FULL["generalization"], "regimes": ["paper", "calibrated"],
                           "cases": [GENERALIZATION_CASES[i] for i in (2, 4, 6)]}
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
    cfg.update(mode=mode, experiments=experiments, seeds=list(range(seeds)))
    return cfg


# ------------------------------------------------------------------ plan
def _labelled(task: Task, experiment: str, **labels) -> Task:
    return Task(task.kind, task.params, task.deps, {"experiment": experiment, **labels})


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

    regimes = list(cfg.get("regimes") or [flight.get("disturbances", "paper")])
    for exp in cfg["experiments"]:
        tasks: list[Task] = []

        def add(t: Task, **labels) -> Task:
            tasks.append(_labelled(t, exp, **labels))  # noqa: B023 - called in this iteration only
            return t

        for seed in cfg["seeds"]:
            if exp == "table3":
                add(latency_task(**cfg["table3"], seed=seed), seed=seed)
                continue
            if exp == "generalization":  # its own regimes, labelled per task
                _plan_generalization(cfg, seed, add, model, fly)
                continue
            for regime in regimes:
                _plan_in_regime(exp, cfg, seed, regime, add, model, fly)
        plan[exp] = tasks
    return plan


def _plan_in_regime(exp: str, cfg: dict, seed: int, regime: str, add_task, model, fly_in
                    ) -> None:
    """The tasks of experiment ``exp`` (fig4, fig5, fig6, ablations) for one seed in plant
    regime ``regime``: D collected, models trained and flights flown in that regime (every
    task labelled with it)."""
    def add(t: Task, **labels) -> Task:
        return add_task(t, regime=regime, **labels)

    def fly(*args, **spec) -> Task:
        return fly_in(*args, **{"disturbances": regime, **spec})

    data = add(collect_task(seed=seed, **{**cfg["collect"], "disturbances": regime}),
               role="data")
    if exp == "fig4":
        c = cfg["fig4"]
        for ratio in c["ratios"]:
            for method in c["methods"]:
                m = add(model(method, data, seed, data_ratio=float(ratio)),
                        role="model", ratio=float(ratio))
                for r in c["radii"]:
                    add(fly(method, data, seed, m, trajectory=c["trajectory"], radius=r,
                            speed=c["speed"]), role="flight", ratio=float(ratio))
        for r in c["radii"]:
            add(fly("nominal-mpc", data, seed, trajectory=c["trajectory"], radius=r,
                    speed=c["speed"]), role="baseline")
    elif exp == "fig5":
        c = cfg["fig5"]
        for method in c["methods"]:
            add(model(method, data, seed), role="model")
        for traj in c["trajectories"]:
            for r in c["radii"]:
                for v in c["speeds"]:
                    for method in ["nominal-mpc", *c["methods"]]:
                        add(fly(method, data, seed, trajectory=traj, radius=r, speed=v),
                            role="baseline" if method == "nominal-mpc" else "flight")
    elif exp == "fig6":
        c = cfg["fig6"]
        for ds_name, ds_opts in c.get("datasets", {"D": {}}).items():
            d = data if not ds_opts else add(
                collect_task(seed=seed, **{**cfg["collect"], "disturbances": regime,
                                           **ds_opts}), role="data", dataset=ds_name)
            for method in c["methods"]:
                if method in MODEL_OF_CONTROLLER:
                    add(model(method, d, seed), role="model", dataset=ds_name)
            for traj in c["trajectories"]:
                for v in c["speeds"]:
                    for method in c["methods"]:
                        # the references' own durations: at 2.5-12.5 m/s the speed ramps
                        # alone take most of them (no cap of the quick run applies)
                        add(fly(method, d, seed, trajectory=traj, radius=c["radius"],
                                speed=v, duration=None), role="flight", dataset=ds_name)
    elif exp == "ablations":
        c = cfg["ablations"]
        geo = dict(trajectory=c["trajectory"], radius=c["radius"], speed=c["speed"])
        for variant, opts in c["variants"].items():
            m = add(model("ramp-net", data, seed, **opts), role="model", variant=variant)
            add(fly("ramp-net", data, seed, m, **geo), role="flight", variant=variant)
        add(fly("nominal-mpc", data, seed, **geo), role="baseline")


def _plan_generalization(cfg: dict, seed: int, add, model, fly) -> None:
    """The generalization suite of one seed: per regime of its own list, D collected and
    the learned models trained in that regime, every case flown by every method."""
    c = cfg["generalization"]
    for regime in c["regimes"]:
        d = add(collect_task(seed=seed, **{**cfg["collect"], "disturbances": regime}),
                role="data", regime=regime)
        models = {m: add(model(m, d, seed), role="model", regime=regime)
                  for m in c["methods"] if m in MODEL_OF_CONTROLLER}
        for i, case in enumerate(c["cases"]):
            geo = {k: v for k, v in case.items() if k != "name"}
            others = [m for m in c["methods"] if m != "nominal-mpc"]
            for method in ["nominal-mpc", *others]:
                add(fly(method, d, seed, models.get(method), **{**geo, "disturbances": regime}),
                    role="baseline" if method == "nominal-mpc" else "flight", regime=regime,
                    case=i)


def plan_tasks(plan: dict[str, list[Task]]) -> list[Task]:
    """All tasks of ``plan`` once each, with the experiments that use them in ``labels``."""
    merged: dict[str, Task] = {}
    users: dict[str, list[str]] = {}
    for exp, tasks in plan.items():
        for t in tasks:
            merged.setdefault(t.key, t)
            if exp not in users.setdefault(t.key, []):
                users[t.key].append(exp)
    return [Task(t.kind, t.params, t.deps, {"experiments": users[k]})
            for k, t in merged.items()]
