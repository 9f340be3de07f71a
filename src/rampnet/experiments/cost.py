"""What a planned sweep costs, before it runs: estimated core seconds per task and the
``rampnet reproduce --plan`` table (tasks and core time per experiment and kind).

The model is deliberately small; each constant is a measured time of this project:

* a flight: ``FLIGHT_FIXED_S[c] + steps * FLIGHT_STEP_MS[c] / 1000`` for controller ``c``,
  ``steps`` = flight time x ``control_rate`` (the trajectory's own duration where the spec
  sets none), x :data:`ADAPT_FACTOR` with an online adaptation and x :data:`LAG_FACTOR` with
  the rotor thrusts as MPC states; a reference the airframe cannot fly costs
  :data:`INFEASIBLE_S` (it is refused before the flight is built);
* a training: ``epochs * EPOCH_S[(model, preset)] * n_points / 5000`` (an epoch is linear in
  |P| + |D|), ``epochs`` = ``patience`` + :data:`BEST_EPOCH` (early stopping), or
  ``max_epochs`` where the data carry no noise (a noise-free plant's D, a physics-only
  training: their gains stay above ``min_delta``, docs/performance.md); x
  :data:`NOISE_EPOCH_FACTOR` with f_hat sampled every epoch, x :data:`DATA_ONLY_FACTOR` for a
  data-only training; a GP fit :data:`GP_S`;
* a collect: :data:`COLLECT_S_PER_REFERENCE` per (radius, speed) flown;
* Table III: :data:`LATENCY_S_PER_REPEAT` per repeat (the four models timed).

Calibration (2026-12-22, the 2-core AMD EPYC box): flights by least squares of wall = a + b x
control steps, collects and Table III by their mean, over the rows of the quick run of that
day (warm caches, 2 workers; ``docs/results-quick``); the ``paper`` preset's epochs from the
195 trainings of that day's ``--full --seeds 3`` run on 2 workers (``docs/results``;
``scripts/calibrate_cost.py RUN`` prints these constants measured on any run, and
``rampnet reproduce --plan --out RUN`` a run's measured core time beside the estimate).
Expect +-30 % per task kind: epochs vary with the seed, and a loaded box is slower (a flight
took ~6.5 s at load 2 against ~1-3 s idle).
"""
from __future__ import annotations

from functools import lru_cache

from rampnet.errors import ConfigError
from rampnet.experiments.sweep import NOISE_FIELDS, seed_matters
from rampnet.flightspec import FlightSpec

#: controller -> fixed s, ms per control step (flight time x control_rate, take-off
#: included): least squares over the flights of docs/results-quick/results.csv (2026-12-22)
FLIGHT_FIXED_S = {"nominal-mpc": 0.05, "ideal-mpc": 1.75, "ramp-net": 0.02, "ramp-net-id": 0.46,
                  "knode-mpc": 0.19, "gp-mpc": 0.11, "pid": 0.02}
FLIGHT_STEP_MS = {"nominal-mpc": 0.58, "ideal-mpc": 0.52, "ramp-net": 0.91, "ramp-net-id": 1.36,
                  "knode-mpc": 1.23, "gp-mpc": 0.67, "pid": 0.90}
#: a controller of neither table (a user's own): the slowest of them
DEFAULT_STEP_MS, DEFAULT_FIXED_S = 1.36, 1.75
#: online adaptation (docs/performance.md "Online adaptation": +0.03-0.11 ms of ~1 ms)
ADAPT_FACTOR = 1.1
#: the rotor thrusts as MPC states (docs/performance.md "The rotor thrusts as MPC states")
LAG_FACTOR = 1.2
INFEASIBLE_S = 0.05

#: (model, preset) -> s per epoch at 5000 points, setup included (paper: the median over the
#: 195 trainings of the --full --seeds 3 run of 2026-12-22 on 2 workers, docs/results,
#: ``scripts/calibrate_cost.py``: 2.4x the 0.057 s of one idle training alone, the two
#: workers' trainings sharing the box; quick: the quick run's trainings)
EPOCH_S = {("pinn", "paper"): 0.136, ("pinn-id", "paper"): 0.153, ("knode", "paper"): 0.042,
           ("pinn", "quick"): 0.095, ("pinn-id", "quick"): 0.12, ("knode", "quick"): 0.014}
DEFAULT_EPOCH_S = 0.12
#: epochs past ``patience`` at which early stopping ends a noisy training (best epoch ~30)
BEST_EPOCH = 30
NOISE_EPOCH_FACTOR = 1.9   # noise = "epoch" (ablation): 44.9 s against 23.4 s
DATA_ONLY_FACTOR = 0.5     # mode = "data" (ablation): 11.6 s against 23.4 s
GP_S = 0.5
#: model kinds fitted at a fixed cost (no epochs): core s
FIT_S = {"gp": GP_S}
COLLECT_S_PER_REFERENCE = 0.46
LATENCY_S_PER_REPEAT = 0.0015
#: points per epoch that EPOCH_S is quoted at
REFERENCE_POINTS = 5000


def _noise_free(plant: dict | None) -> bool:
    if not plant:
        return False
    parts = [plant] + [e for e in plant.get("events") or () if isinstance(e, dict)]
    return all(float(p.get(n) or 0.0) == 0.0 for p in parts for n in NOISE_FIELDS)


@lru_cache(maxsize=4096)
def _reference(trajectory: str, speed: float, radius: float, height: float,
               duration: float | None, seed: int, trajectory_seed: int | None,
               params: str, airframe: str) -> tuple[float, bool]:
    """(flight time s, feasible) of a reference (built once per distinct reference)."""
    import json

    if ":" in trajectory:  # a user's import spec: not imported to plan; a 20 s flight
        return (20.0 if duration is None else float(duration)), True
    spec = FlightSpec(controller="nominal-mpc", trajectory=trajectory, speed=speed,
                      radius=radius, height=height, duration=duration, seed=seed,
                      trajectory_seed=trajectory_seed, trajectory_params=json.loads(params),
                      airframe=json.loads(airframe))
    try:
        traj = spec.build_trajectory()
    except ConfigError:  # the flight fails as it starts (an error row)
        return 0.0, False
    feasible = spec.feasibility().feasible
    return (traj.duration if duration is None else float(duration)), feasible


def flight_s(spec: dict) -> float:
    """Estimated core s of a flight of ``spec`` (a fly task's resolved FlightSpec dict)."""
    import json

    seeded = spec.get("trajectory_seed") is None and seed_matters({**spec, "plant": None})
    seconds, feasible = _reference(
        spec["trajectory"], float(spec["speed"]), float(spec["radius"]),
        float(spec["height"]), spec.get("duration"), int(spec.get("seed") or 0) * seeded,
        spec.get("trajectory_seed"), json.dumps(spec.get("trajectory_params"), sort_keys=True),
        json.dumps(spec.get("airframe"), sort_keys=True))
    if not feasible and (seconds == 0.0 or not spec.get("allow_infeasible")):
        return INFEASIBLE_S
    factor = 1.0
    mpc = spec.get("mpc") or {}
    if mpc.get("adapt"):
        factor *= ADAPT_FACTOR
    if mpc.get("motor_time_constant") or (spec.get("airframe") or {}).get("motor_time_constant"):
        factor *= LAG_FACTOR
    return steps_s(spec["controller"], seconds * float(spec.get("control_rate") or 100.0),
                   factor)


def steps_s(controller: str, steps: float, factor: float = 1.0) -> float:
    """Core s of a flight of ``steps`` control steps by ``controller``: its fixed part plus
    ``steps`` x its per-step cost x ``factor`` (adaptation, the actuator state)."""
    per = FLIGHT_STEP_MS.get(controller, DEFAULT_STEP_MS) / 1000.0 * factor
    return FLIGHT_FIXED_S.get(controller, DEFAULT_FIXED_S) + steps * per


def train_s(params: dict, preset: str | None, data_params: dict | None) -> float:
    """Estimated core s of a training (a train task's params; ``data_params``: its collect
    task's params, None when it reads no data)."""
    model, cfg = params["model"], params.get("config") or {}
    if model in FIT_S:  # a fit of fixed cost, not an epoch loop
        return FIT_S[model]
    max_epochs = int(cfg.get("max_epochs") or 2000)
    patience = int(cfg.get("patience") or 200)
    plant = ((data_params or {}).get("config") or {}).get("plant")
    quiet = cfg.get("mode") == "physics" or data_params is None or _noise_free(plant)
    epochs = max_epochs if quiet else min(max_epochs, patience + BEST_EPOCH)
    per = EPOCH_S.get((model, preset or "paper"), DEFAULT_EPOCH_S)
    per *= float(cfg.get("n_points") or REFERENCE_POINTS) / REFERENCE_POINTS  # KNODE: none
    if cfg.get("noise") == "epoch":
        per *= NOISE_EPOCH_FACTOR
    if cfg.get("mode") == "data":
        per *= DATA_ONLY_FACTOR
    return epochs * per


def collect_s(params: dict) -> float:
    cfg = params.get("config") or {}
    return COLLECT_S_PER_REFERENCE * max(1, len(cfg.get("radii") or [1])) * max(
        1, len(cfg.get("speeds") or [1]))


def task_s(task, by_key: dict) -> float:
    """Estimated core s of ``task`` (``by_key``: every task of the plan by key, to read a
    training's dataset)."""
    p = task.params
    if task.kind == "fly":
        return flight_s(p["spec"])
    if task.kind == "train":
        data = by_key.get(p.get("data")) if p.get("data") else None
        return train_s(p, task.labels.get("preset"), data.params if data is not None else None)
    if task.kind == "collect":
        return collect_s(p)
    return LATENCY_S_PER_REPEAT * float(p.get("repeats", 200))


# ------------------------------------------------------------------ the --plan table
def plan_costs(plan: dict, cost: dict[str, float] | None = None,
               measured: dict[str, float] | None = None) -> list[dict]:
    """One row per (experiment, kind) of ``plan`` (``{experiment: [Task, ...]}``, as
    :func:`rampnet.experiments.paper.build_plan` returns): ``tasks`` (distinct tasks of the
    experiment), ``shared`` (of them, already in an earlier experiment: run once), ``new``
    and ``core_s`` (estimated core s of the new ones); with ``measured`` (``{key: core s}``
    of the tasks a run finished, its rows' ``wall_s``), ``ran`` (of the new ones, how many
    it holds) and ``measured_s`` (their sum) beside ``ran_est_s`` (their estimate); then a
    row per kind over all experiments (``experiment`` = "all")."""
    cost = plan_task_s(plan) if cost is None else cost
    seen: set[str] = set()
    rows, totals = [], {}
    for exp, tasks in plan.items():
        mine: dict[str, object] = {}
        for t in tasks:
            mine.setdefault(t.key, t)
        for kind in ("collect", "train", "fly", "latency"):
            keys = [k for k, t in mine.items() if t.kind == kind]
            if not keys:
                continue
            new = [k for k in keys if k not in seen]
            row = {"experiment": exp, "kind": kind, "tasks": len(keys),
                   "shared": len(keys) - len(new), "new": len(new),
                   "core_s": sum(cost[k] for k in new)}
            summed = ("new", "core_s")
            if measured is not None:
                ran = [k for k in new if k in measured]
                row.update(ran=len(ran), measured_s=sum(measured[k] for k in ran),
                           ran_est_s=sum(cost[k] for k in ran))
                summed += ("ran", "measured_s", "ran_est_s")
            rows.append(row)
            tot = totals.setdefault(kind, {"experiment": "all", "kind": kind, "tasks": 0,
                                           "shared": 0, **{n: 0 for n in summed}})
            for n in summed:
                tot[n] += row[n]
            tot["tasks"] = tot["new"]
        seen.update(mine)
    return rows + list(totals.values())


def plan_task_s(plan: dict) -> dict[str, float]:
    """``{key: estimated core s}`` of every distinct task of ``plan``."""
    by_key = {t.key: t for tasks in plan.values() for t in tasks}
    return {k: task_s(t, by_key) for k, t in by_key.items()}


def critical_path_s(plan: dict, cost: dict[str, float] | None = None) -> float:
    """The longest chain of dependent tasks' estimated core s (the wall no number of workers
    goes below); ``cost``: :func:`plan_task_s` where already computed."""
    by_key = {t.key: t for tasks in plan.values() for t in tasks}
    cost = plan_task_s(plan) if cost is None else cost
    done: dict[str, float] = {}

    def finish(key: str) -> float:
        if key not in done:
            done[key] = cost[key] + max((finish(d) for d in by_key[key].deps if d in by_key),
                                        default=0.0)
        return done[key]

    return max((finish(k) for k in by_key), default=0.0)


def _clock(seconds: float) -> str:
    return f"{seconds / 60:.1f} min" if seconds >= 60 else f"{seconds:.0f} s"


def _ratio(measured: float, estimated: float) -> str:
    return f"{measured / estimated:.2f}x" if estimated > 0 else "-"


def plan_table(plan: dict, workers: int, measured: dict[str, float] | None = None) -> str:
    """The ``--plan`` text: a markdown table of :func:`plan_costs` and the estimated wall on
    ``workers`` workers (core time / workers, at least the critical path); with ``measured``
    (``{key: core s}`` of a run's finished tasks) each row also gives the tasks the run
    holds, their measured core s and its ratio to their estimate."""
    cost = plan_task_s(plan)
    rows, chain = plan_costs(plan, cost, measured), critical_path_s(plan, cost)
    m = measured is not None
    lines = ["| experiment | kind | tasks | shared with earlier | to run | est. core s |"
             + (" ran | measured core s | measured / est. |" if m else ""),
             "|---|---|---|---|---|---|" + ("---|---|---|" if m else "")]
    for r in rows:
        name = "**all**" if r["experiment"] == "all" else r["experiment"]
        lines.append(f"| {name} | {r['kind']} | {r['tasks']} | {r['shared']} | {r['new']} | "
                     f"{r['core_s']:.0f} |" + (
                         f" {r['ran']} | {r['measured_s']:.0f} | "
                         f"{_ratio(r['measured_s'], r['ran_est_s'])} |" if m else ""))
    total = sum(r["core_s"] for r in rows if r["experiment"] == "all")
    n = sum(r["new"] for r in rows if r["experiment"] == "all")
    per_exp: dict[str, list[float]] = {}
    for r in rows:
        if r["experiment"] != "all":
            acc = per_exp.setdefault(r["experiment"], [0.0, 0.0, 0.0])
            acc[0] += r["core_s"]
            acc[1] += r.get("measured_s", 0.0)
            acc[2] += r.get("ran_est_s", 0.0)
    wall = max(total / max(1, workers), chain)
    lines += ["", "| experiment | est. core s (of the tasks it adds) | share |"
              + (" measured core s | measured / est. |" if m else ""),
              "|---|---|---|" + ("---|---|" if m else "")]
    lines += [f"| {e} | {s[0]:.0f} | {100 * s[0] / total if total else 0:.0f} % |"
              + (f" {s[1]:.0f} | {_ratio(s[1], s[2])} |" if m else "")
              for e, s in per_exp.items()]
    lines += ["", f"{n} tasks, estimated {total:.0f} core s ({_clock(total)}); on {workers} "
              f"worker(s) about {_clock(wall)} of wall (core time / workers, at least the "
              f"longest chain of dependent tasks, {_clock(chain)})."]
    if m:
        done = [r for r in rows if r["experiment"] == "all"]
        ran, got, est = (sum(r[k] for r in done) for k in ("ran", "measured_s", "ran_est_s"))
        lines.append(f"The run holds {ran} of them: {got:.0f} core s measured ({_clock(got)}) "
                     f"against {est:.0f} estimated for the same tasks "
                     f"({_ratio(got, est)}; core s = each task's wall_s).")
    return "\n".join(lines) + "\n"


def estimated_wall_s(plan: dict, workers: int) -> float:
    """Core time / ``workers``, at least the critical path (s)."""
    cost = plan_task_s(plan)
    return max(sum(cost.values()) / max(1, workers), critical_path_s(plan, cost))


# ------------------------------------------------------------------ calibration
def fit_constants(rows) -> dict:
    """The model's constants measured on a run's rows (``results.jsonl``; ok rows), to put
    beside the ones above: ``flight`` ``{controller: {"scale", "n"}}``, the median over the
    controller's flights of ``wall_s`` against this model's ``fixed + steps_total x per
    step`` (the flights of a run barely vary in length, so a scale of both is what the rows
    can tell); ``epoch`` ``{(model, preset): {"s", "n"}}``, s per epoch at
    :data:`REFERENCE_POINTS` (median over the trainings of ``wall_s / epochs_run x
    REFERENCE_POINTS / n_points``); ``collect`` and ``latency``: the median task's wall_s.
    ``n``: the rows each rests on."""
    import numpy as np

    scales: dict[str, list[float]] = {}
    epochs: dict[tuple[str, str], list[float]] = {}
    collects, latencies = [], []
    for r in rows:
        if r.get("status") != "ok" or not isinstance(r.get("wall_s"), (int, float)):
            continue
        kind, wall = r.get("kind"), float(r["wall_s"])
        if kind == "fly" and isinstance(r.get("steps_total"), int) and r.get("method"):
            scales.setdefault(r["method"], []).append(wall / steps_s(r["method"],
                                                                      r["steps_total"]))
        elif kind == "train":
            n_ep = (r.get("train_info") or {}).get("epochs_run")
            if isinstance(n_ep, int) and n_ep > 0:
                pts = float((r.get("opts") or {}).get("n_points") or REFERENCE_POINTS)
                epochs.setdefault((r.get("method"), r.get("preset") or "paper"), []).append(
                    wall / n_ep * REFERENCE_POINTS / pts)
        elif kind == "collect":
            collects.append(wall)
        elif kind == "latency":
            latencies.append(wall)

    def med(v):
        return float(np.median(v)) if len(v) else None

    return {"flight": {c: {"scale": med(v), "n": len(v)} for c, v in scales.items()},
            "epoch": {k: {"s": med(v), "n": len(v)} for k, v in epochs.items()},
            "collect": {"s": med(collects), "n": len(collects)},
            "latency": {"s": med(latencies), "n": len(latencies)}}


__all__ = ["task_s", "flight_s", "train_s", "collect_s", "plan_task_s", "plan_costs",
           "plan_table", "critical_path_s", "estimated_wall_s", "fit_constants"]
