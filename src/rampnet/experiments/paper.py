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
  * ``robustness`` (not in the paper, ``catalog/robustness.py``) -- the plant's mass, inertia
    and one motor's efficiency changed, each alone and combined, every controller, models
    trained on the changed plant's D and on the unchanged plant's D: RMSE and DTW % of
    nominal per case.

Every experiment but ``table3`` and ``generalization`` (``PER_REGIME``) is planned once per
plant regime of ``regimes``: D collected, models trained and flights flown in that regime.
"""
from __future__ import annotations

import copy
import difflib
import math
from dataclasses import dataclass
from collections.abc import Callable
from pathlib import Path

from rampnet.errors import FLIGHT_DURATION_MAX, ConfigError, check_hidden, shorten
from rampnet.fileio import read_json
from rampnet.filekind import require_kind
from rampnet.experiments.catalog import MODULES
from rampnet.experiments.sweep import Task, collect_task, fly_task, train_task
from rampnet.registry import CONTROLLERS, MODEL_OF_CONTROLLER, train_config
from rampnet.sim import PRESETS
from rampnet.collect import CollectConfig
from rampnet.flightspec import FlightSpec, resolve_airframe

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
    # flights capped at 6 s (a full lap at 0.5 m/s is 38-50 s) but Fig. 6's (speed ramps),
    # one plant regime, the calibrated one of the headline: the quick run is a smoke
    # reproduction of every section in about 3 minutes, not the paper's numbers (--full)
    "flight": {**COMMON_FULL["flight"], "duration": 6.0},
    "regimes": ["calibrated"],
    # D on three of the six speeds: ~2300 transitions, still more than n_points
    "collect": {**COMMON_FULL["collect"], "speeds": [0.5, 1.0, 1.75]},
}
FULL: dict = copy.deepcopy({**COMMON_FULL, **{name: m.FULL for name, m in MODULES.items()}})
QUICK: dict = copy.deepcopy({**COMMON_QUICK, **{name: m.QUICK for name, m in MODULES.items()}})
MODES = {"quick": QUICK, "full": FULL}

#: the most tasks a planned sweep may have without ``max_tasks`` (``--max-tasks``) raised:
#: ``--full --seeds 3`` is 2880 tasks (docs/reproduce.md "What --full costs"); an overrides
#: file with 10000 variants is refused
MAX_TASKS = 8000
#: the hard ceiling of ``max_tasks`` (a sweep's plan and rows are held in memory)
MAX_TASKS_CEILING = 1_000_000
#: the longest list an ``--overrides`` entry may hold (radii, speeds, cases, methods, ...)
MAX_LIST = 1000


# ------------------------------------------------------------------ the --overrides schema
#: the keys every experiment shares whose entries are settings dataclasses' fields
#: (each experiment module adds its own in ``OVERRIDE_FIELDS``)
COMMON_FIELDS = {"collect": "collect", "flight": "flight"}
#: fields a plan sets itself: an override of them would collide (a TypeError in the plan)
_PLANNED = {"collect": {"seed"}, "flight": {"controller", "seed", "model_file"},
            "train:pinn": set()}


def _dataclass_fields(kind: str) -> dict:
    """``{field: spec}`` of the settings dataclass behind ``kind`` (its type hints)."""
    import dataclasses
    import types
    import typing

    if kind == "collect":
        cls = CollectConfig
    elif kind == "flight":
        cls = FlightSpec
    else:
        cls, _ = train_config(kind.split(":", 1)[1])
    hints = typing.get_type_hints(cls)
    out = {}
    for f in dataclasses.fields(cls):
        if f.name in _PLANNED.get(kind, ()):
            continue
        hint, optional = hints[f.name], False
        if typing.get_origin(hint) in (typing.Union, types.UnionType):
            args = [a for a in typing.get_args(hint) if a is not type(None)]
            optional = len(args) < len(typing.get_args(hint))
            hint = args[0] if len(args) == 1 else object
        origin = typing.get_origin(hint) or hint
        if origin is tuple or origin is list:
            item = (typing.get_args(hint) or (float,))[0]
            spec = ("list", _scalar_spec(item if item is not Ellipsis else float))
        elif origin is dict:
            spec = ("object",)
        else:
            spec = _scalar_spec(hint)
        out[f.name] = ("optional", spec) if optional else spec
    return out


def _scalar_spec(kind) -> tuple:
    if kind is bool:
        return ("bool",)
    if kind is int:
        return ("int",)
    if kind is float:
        return ("number",)
    if kind is str or (isinstance(kind, type) and issubclass(kind, str)):
        return ("str",)  # a name (an Ansatz is parsed by its config)
    return ("any",)


def _infer(value) -> tuple:
    """The spec of a grid value as the catalog writes it."""
    if isinstance(value, bool):
        return ("bool",)
    if isinstance(value, int):
        return ("int",)
    if isinstance(value, float):
        return ("number",)
    if isinstance(value, str):
        return ("str",)
    if isinstance(value, (list, tuple)):
        items = [_infer(v) for v in value]
        if items and all(i == ("int",) or i == ("number",) for i in items):
            return ("list", ("number",) if ("number",) in items else ("int",))
        return ("list", items[0] if items and all(i == items[0] for i in items) else ("any",))
    if isinstance(value, dict):
        return ("record", {k: _infer(v) for k, v in value.items()})
    return ("any",)


def _with_fields(value, kind: str) -> tuple:
    """The spec of a grid value whose entries are ``kind``'s fields (``OVERRIDE_FIELDS``):
    a record of them, a list of records (``cases``: the keys the catalog's entries add, such
    as ``name``, beside them) or a map of free names to records (``variants``, ``datasets``)."""
    fields = _dataclass_fields(kind)
    if isinstance(value, list):
        extra = {k: _infer(v) for e in value if isinstance(e, dict) for k, v in e.items()
                 if k not in fields}
        return ("list", ("record", {**extra, **fields}))
    if isinstance(value, dict) and value and all(isinstance(v, dict) for v in value.values()):
        return ("map", ("record", fields))
    return ("record", fields)


#: choices of some string values, by key (a grid key, wherever it is)
def _choices() -> dict[str, tuple]:
    return {"methods": tuple(CONTROLLERS), "regimes": tuple(PRESETS),
            "disturbances": tuple(PRESETS), "controller": tuple(CONTROLLERS),
            "train_preset": ("paper", "quick", "fast")}


def overrides_schema() -> dict[str, tuple]:
    """The schema of ``--overrides`` / ``overrides=``: ``{top-level key: spec}``, generated
    from the grids (:data:`FULL`: the shared keys and every experiment's ``FULL`` in
    :mod:`rampnet.experiments.catalog`) and the settings dataclasses named by
    :data:`COMMON_FIELDS` and each module's ``OVERRIDE_FIELDS``. A spec is ``("int",)``,
    ``("number",)``, ``("bool",)``, ``("str",)``, ``("any",)``, ``("object",)`` (any JSON
    object), ``("optional", spec)``, ``("list", item)``, ``("record", {key: spec})`` (these
    keys only) or ``("map", spec)`` (names of your choice)."""
    schema = {}
    for key, value in COMMON_FULL.items():
        schema[key] = (_with_fields(value, COMMON_FIELDS[key]) if key in COMMON_FIELDS
                       else _infer(value))
    # the vehicle of every dataset and flight: an Airframe.to_dict() (checked by Airframe)
    schema["airframe"] = ("optional", ("object",))
    for name, mod in MODULES.items():
        own = getattr(mod, "OVERRIDE_FIELDS", {})
        schema[name] = ("record", {k: _with_fields(v, own[k]) if k in own else _infer(v)
                                   for k, v in mod.FULL.items()})
    return schema


def schema_keys(schema: dict | None = None) -> list[str]:
    """The documented keys: every top-level key and every key of an experiment
    (``"fig4.ratios"``, ...), sorted (``docs/reproduce.md`` lists exactly these)."""
    schema = overrides_schema() if schema is None else schema
    keys = []
    for key, spec in schema.items():
        keys.append(key)
        if key in MODULES:
            keys.extend(f"{key}.{k}" for k in spec[1])
    return sorted(keys)


def _unknown(where: str, name, known) -> ConfigError:
    known = list(known)
    near = difflib.get_close_matches(str(name), known, n=1, cutoff=0.6)
    hint = f" (did you mean {near[0]!r}?)" if near else ""
    return ConfigError(where, name, f"one of {', '.join(map(str, known))}{hint}")


def _check(value, spec: tuple, where: str, choices: dict, name: str) -> None:
    """Raise a ConfigError naming ``where`` unless ``value`` fits ``spec``."""
    kind = spec[0]
    if kind == "optional":
        if value is not None:
            _check(value, spec[1], where, choices, name)
        return
    if kind == "any":
        return
    if kind == "bool":
        if not isinstance(value, bool):
            raise ConfigError(where, value, "true or false")
        return
    if kind in ("int", "number"):
        is_int = isinstance(value, int) and not isinstance(value, bool)
        if kind == "int" and not is_int:
            raise ConfigError(where, value, "an integer")
        if not (is_int or (isinstance(value, float) and math.isfinite(value))):
            raise ConfigError(where, value, "a finite number")
        if name == "duration" and not 0 < value <= FLIGHT_DURATION_MAX:
            raise ConfigError(where, value, f"a flight time in (0, {FLIGHT_DURATION_MAX:g}] s")
        return
    if kind == "str":
        if not isinstance(value, str):
            raise ConfigError(where, value, "a string")
        return
    if kind == "object":
        if not isinstance(value, dict):
            raise ConfigError(where, value, "a JSON object")
        return
    if kind == "list":
        if not isinstance(value, list):
            raise ConfigError(where, value, "a JSON list")
        if len(value) > MAX_LIST:
            raise ConfigError(where, f"a list of {len(value)} entries",
                              f"at most {MAX_LIST} entries")
        if name == "hidden":  # network widths, bounded before any weight is allocated
            check_hidden(where, value)
        for i, v in enumerate(value):
            if name in choices and isinstance(v, str) and v not in choices[name]:
                raise _unknown(f"{where}[{i}]", v, choices[name])
            _check(v, spec[1], f"{where}[{i}]", choices, name)
        return
    if not isinstance(value, dict):
        raise ConfigError(where, value, "a JSON object")
    if kind == "map":
        if len(value) > MAX_LIST:
            raise ConfigError(where, f"an object of {len(value)} entries",
                              f"at most {MAX_LIST} entries")
        for k, v in value.items():
            _check(v, spec[1], f"{where}[{k!r}]", choices, name)
        return
    fields = spec[1]  # a record
    for k, v in value.items():
        if k not in fields:
            raise _unknown(f"a key of {where}", k, fields)
        if k in choices and isinstance(v, str) and v not in choices[k]:
            raise _unknown(f"{where}[{k!r}]", v, choices[k])
        _check(v, fields[k], f"{where}[{k!r}]", choices, k)


def check_overrides(overrides) -> None:
    """Refuse ``overrides`` that do not fit :func:`overrides_schema`: an unknown key at any
    level (the ConfigError names the nearest valid one), a value of the wrong type, a list
    longer than :data:`MAX_LIST`, a flight ``duration`` beyond :data:`FLIGHT_DURATION_MAX`."""
    if not isinstance(overrides, dict):
        raise ConfigError("--overrides", type(overrides).__name__, "a JSON object")
    _check(overrides, ("record", overrides_schema()), "--overrides", _choices(), "")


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


#: the keys of a run's config.json beside the grids of the --overrides schema: what
#: :func:`make_config` adds, and the sweep's own record (``sweep``: its result line, executor,
#: machine and versions, written by :func:`rampnet.experiments.reproduce` when it ends)
RUN_KEYS = ("mode", "experiments", "seeds", "sweep")


#: largest --overrides file read, bytes (the full grids as JSON are ~5 kB)
MAX_OVERRIDES_BYTES = 1 << 20


def read_overrides(path: str | Path) -> dict:
    """The JSON object of an ``--overrides`` file (not yet checked against the schema:
    :func:`check_overrides`); ConfigError ``--overrides`` for a file that is not JSON, not
    readable, or not an object."""
    require_kind(path, ("json",), "--overrides", "a JSON object file")
    try:
        overrides = read_json(path, "--overrides", MAX_OVERRIDES_BYTES)
    except (OSError, ValueError) as exc:
        raise ConfigError("--overrides", str(path), f"a readable JSON file ({exc})") from None
    if not isinstance(overrides, dict):
        raise ConfigError("--overrides", str(path), "a JSON object")
    return overrides


def check_sweep_config(path: Path) -> None:
    """ConfigError unless ``path`` is a sweep's resolved configuration (what ``reproduce``
    writes): readable, bounded JSON; its sections of the ``--overrides`` schema's types;
    ``mode``, ``experiments``, ``seeds`` and the sweep's record of their kinds (a truncated or
    wrong-typed config.json gave internal errors in --report-only). The errors name
    ``--out`` (the sweep's folder)."""
    try:
        cfg = read_json(path, "config.json", MAX_OVERRIDES_BYTES)
    except (OSError, ValueError) as exc:
        raise ConfigError("--out", str(path.parent), f"a sweep folder with a readable "
                          f"config.json ({shorten(exc, 300)})") from None
    why = None
    if not isinstance(cfg, dict):
        why = "a JSON object"
    elif cfg.get("mode") not in ("quick", "full"):
        why = f"mode quick or full, not {shorten(repr(cfg.get('mode')), 60)}"
    elif not (isinstance(cfg.get("experiments"), list)
              and all(isinstance(e, str) and e in MODULES for e in cfg["experiments"])):
        why = f"experiments a list of {', '.join(MODULES)}"
    elif not (isinstance(cfg.get("seeds"), list) and cfg["seeds"] and all(
            isinstance(s, int) and not isinstance(s, bool) for s in cfg["seeds"])):
        why = "seeds a list of integers"
    elif not isinstance(cfg.get("sweep", {}), dict):
        why = "sweep (the run's record) a JSON object"
    else:
        try:
            check_overrides({k: v for k, v in cfg.items() if k not in RUN_KEYS})
        except ConfigError as exc:
            why = f"sections of the --overrides schema ({shorten(exc, 300)})"
    if why:
        raise ConfigError("--out", str(path.parent), f"a sweep folder whose config.json is "
                          f"the configuration rampnet reproduce wrote: {why}")


def make_config(mode: str = "quick", only: list[str] | str | None = None, seeds: int = 1,
                overrides: dict | None = None) -> dict:
    """The resolved configuration of a ``rampnet reproduce`` run (JSON-able); ``overrides``
    are checked against :func:`overrides_schema` first."""
    if mode not in MODES:
        raise ConfigError("mode", mode, " or ".join(MODES))
    if isinstance(seeds, bool) or not isinstance(seeds, int) or not 1 <= seeds <= MAX_SEEDS:
        raise ConfigError("--seeds", seeds, f"an integer in [1, {MAX_SEEDS}]")
    if overrides is not None:
        check_overrides(overrides)
    experiments = parse_only(only) if not isinstance(only, list) else parse_only(",".join(only))
    cfg = copy.deepcopy(MODES[mode])
    for key, value in (overrides or {}).items():
        if isinstance(value, dict) and isinstance(cfg.get(key), dict):
            cfg[key] = {**cfg[key], **value}
        else:
            cfg[key] = value
    if cfg.get("airframe") is not None:  # the vehicle of every dataset and flight, a value
        frame = resolve_airframe(cfg["airframe"])
        cfg["airframe"] = frame
        cfg["collect"] = {**cfg.get("collect", {}), "airframe": frame}
        cfg["flight"] = {**cfg.get("flight", {}), "airframe": frame}
    cfg.update(mode=mode, experiments=experiments, seeds=list(range(seeds)))
    return cfg


#: most seeds per point (``--seeds``)
MAX_SEEDS = 100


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


def build_plan(cfg: dict, max_tasks: int = MAX_TASKS) -> dict[str, list[Task]]:
    """``{experiment: [Task, ...]}`` (dependencies included in each list, tasks shared by key).

    Every learned model of a seed is trained on that seed's dataset D; ``n_points`` and
    ``data_ratio`` are passed explicitly, so the fig4 point |D|/|P| = 1 *is* the model of
    fig5, fig6 and the ablations (one training run, one key). Planning stops with a
    ConfigError as soon as the plan holds more than ``max_tasks`` distinct tasks (default
    :data:`MAX_TASKS`; ``rampnet reproduce --max-tasks N`` raises it, up to
    :data:`MAX_TASKS_CEILING`), before anything runs.
    """
    if (isinstance(max_tasks, bool) or not isinstance(max_tasks, int)
            or not 1 <= max_tasks <= MAX_TASKS_CEILING):
        raise ConfigError("--max-tasks", max_tasks, f"an integer in [1, {MAX_TASKS_CEILING}]")
    plan: dict[str, list[Task]] = {}
    keys: set[str] = set()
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
            keys.add(t.key)
            if len(keys) > max_tasks:
                raise ConfigError("the sweep's grid", f"more than {max_tasks} tasks",
                                  f"at most {max_tasks} tasks (--max-tasks N raises the cap, "
                                  f"up to {MAX_TASKS_CEILING})")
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
