"""Tasks of a sweep and how one task runs.

A :class:`Task` is ``kind`` + JSON parameters + the keys of the tasks it needs. Its ``key``
is a hash of ``kind`` and parameters (dependencies enter the parameters as their keys), so the
same work asked by two experiments is one task, and a re-run finds it done. Kinds:

* ``collect`` -- dataset D (:func:`rampnet.collect.collect`), ``data/KEY.npz``.
* ``train`` -- a learned model from a dataset through :func:`train_model` (the one entry
  point of every trainer) with the task's stored config value (``from_dict`` of the kind's
  config class), ``models/KEY.<kind>``; its row records the training time.
* ``fly`` -- a :class:`~rampnet.flightspec.FlightSpec` (``model_file`` filled in from the
  ``model`` dependency), ``flights/KEY/flight.npz`` + ``summary.json``. A reference the
  airframe cannot fly is recorded with status ``infeasible`` and not flown.
* ``latency`` -- paper Table III timings (:func:`rampnet.experiments.latency.latency_table`).

:func:`run_task` never raises for a task's own failure: it returns a row whose ``status`` is
``ok`` / a flight status / ``infeasible`` (final), or ``error: ...`` / ``skipped: ...``
(tried again by the next run).
"""
from __future__ import annotations

import contextlib
import dataclasses
import importlib
import logging
import os
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

from rampnet.blas import limit_threads
from rampnet.errors import FLIGHT_DURATION_MAX, ConfigError, InfeasibleReferenceError
from rampnet.experiments.store import (FLIGHTS_DIR, TASK_KINDS, file_digests, stable_hash,
                                      task_fields)
from rampnet.registry import (MODEL_OF_CONTROLLER, MODEL_SUFFIX, resolve_train_config,
                              train_config, train_model)
from rampnet.warnsummary import counted_warnings, held_log_warnings
from rampnet.flightspec import (FlightSpec, check_flight_scalars, reference_feasibility,
                                resolve_values, run_flight)
from rampnet.collect import CollectConfig, collect
from rampnet.experiments.latency import latency_table
from rampnet.trajectories import TRAJECTORIES, trajectory_parameters
from rampnet.learning.dataset import TransitionDataset

log = logging.getLogger(__name__)

KINDS = TASK_KINDS


@dataclass(frozen=True)
class Task:
    """One unit of work. ``labels`` (e.g. the |D|/|P| of a fig4 point) are not part of the key."""

    kind: str
    params: dict
    deps: tuple = ()
    labels: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"task kind {self.kind!r}: expected one of {KINDS}")
        object.__setattr__(self, "deps", tuple(self.deps))

    @property
    def key(self) -> str:
        return stable_hash({"kind": self.kind, "params": self.params})

    def describe(self) -> str:
        p = self.params
        if self.kind == "fly":
            s = p["spec"]
            return (f"fly {s['controller']} {s['trajectory']} r={s['radius']:g} "
                    f"v={s['speed']:g} seed={s['seed']}")
        if self.kind == "train":
            return f"train {p['model']} {self.labels.get('opts', {})}"
        return f"{self.kind} {self.key}"

    def to_dict(self) -> dict:
        return {"key": self.key, "kind": self.kind, "params": self.params,
                "deps": list(self.deps), "labels": self.labels}


# ------------------------------------------------------------------ task constructors
def flight_params(**overrides) -> dict:
    """A FlightSpec's fields (defaults + ``overrides``) as a plain dict, not validated.

    Validation waits for the flight: a controller that this installation lacks then gives
    a ``skipped`` row rather than stopping the whole sweep at planning time.
    """
    names = [f.name for f in dataclasses.fields(FlightSpec)]
    bad = set(overrides) - set(names)
    if bad:
        raise ValueError(f"unknown FlightSpec fields {sorted(bad)}; known: {names}")

    out = {f.name: f.default for f in dataclasses.fields(FlightSpec)}
    out.update(overrides)
    d = out.get("duration")
    if d is not None and not (isinstance(d, (int, float)) and 0 < d <= FLIGHT_DURATION_MAX):
        raise ConfigError("duration", d, f"None or a flight time in (0, {FLIGHT_DURATION_MAX:g}] s")

    check_flight_scalars(out)  # bounded at planning, before any work starts
    for name in ("radius", "speed", "height"):
        out[name] = float(out[name])
    out.update(resolve_values(out))  # the values that fly, so that the key hashes them
    return out


#: the plant's random processes (:class:`rampnet.sim.Disturbances`): all zero, in the plant
#: and in each of its events, and its noise streams add exactly nothing
NOISE_FIELDS = ("thrust_noise_std", "voltage_noise_std", "wind_gust_std")


def seed_matters(spec: dict) -> bool:
    """Whether a flight without a model file (nominal, ideal, PID) depends on its ``seed``
    (:func:`flight_params`' resolved dict): the seed seeds the plant's noise and, where
    ``trajectory_seed`` is None, a seeded built-in reference (``random``). False on a
    noise-free plant (every :data:`NOISE_FIELDS` 0, in its events too) flying a reference
    without a seed: the flight is the same bit for bit whatever the seed. A reference given
    by import spec is not imported at planning time, so its seed is assumed to matter."""
    plant = spec.get("plant") or {}
    noisy = [plant] + [e for e in plant.get("events") or () if isinstance(e, dict)]
    if any(float(p.get(n) or 0.0) != 0.0 for p in noisy for n in NOISE_FIELDS):
        return True
    if spec.get("trajectory_seed") is not None:
        return False

    name = spec.get("trajectory")
    return name not in TRAJECTORIES or "seed" in trajectory_parameters(name)[0]


def collect_task(seed: int = 0, **config) -> Task:
    cfg = CollectConfig(seed=seed, **config)
    return Task("collect", {"config": cfg.to_dict()})


def train_task(model: str, data: Task, preset: str, motor_time_constant: float | str = 0.0,
               **opts) -> Task:
    """Training ``model`` on ``data``'s dataset with the config that ``preset`` and ``opts``
    name, resolved now (:func:`rampnet.registry.resolve_train_config`): the task stores and
    is keyed by that value, so editing a preset re-runs exactly the trainings it changes;
    ``preset`` and ``opts`` stay as labels. Keyed by what it reads: a training that reads
    nothing of the dataset but its step (``reads_data``, e.g. a physics-only PINN) has no
    dataset in its key, so the datasets of several plant regimes share it; it still runs
    after (and takes dt from) ``data``. ``motor_time_constant``: the rotor lag the model learns
    behind (s, ``"airframe"`` or ``"identified"``: :func:`rampnet.registry.train`); in the
    params (and key) only when not 0."""
    cfg = resolve_train_config(model, preset, progress=False, **opts)
    key = data.key if getattr(cfg, "reads_data", True) else None
    params = {"model": model, "data": key, "config": cfg.to_dict()}
    labels = {"preset": preset, "opts": dict(sorted(opts.items()))}
    if motor_time_constant != 0.0:
        params["motor_time_constant"] = motor_time_constant
        labels["opts"]["motor_time_constant"] = motor_time_constant
    return Task("train", params, deps=(data.key,), labels=labels)


def fly_task(model: Task | None = None, labels: dict | None = None,
             lag_from: Task | None = None, **spec) -> Task:
    """A flight of ``spec`` (FlightSpec fields), with the model ``model`` trains. ``lag_from``:
    a collect task whose dataset the MPC's rotor lag is identified from when the flight runs
    (:func:`rampnet.learning.actuator_data.identify_motor_time_constant`; for a controller
    without a model file, e.g. the nominal MPC beside models trained behind an identified
    lag)."""
    params = {"spec": flight_params(**spec), "model": None if model is None else model.key}
    if model is None and lag_from is None and not seed_matters(params["spec"]):
        params["spec"]["seed"] = 0  # keyed on what flies: the same flight for every seed
    deps = () if model is None else (model.key,)
    if lag_from is not None:
        params["lag_from"] = lag_from.key
        deps = deps + (lag_from.key,)
    return Task("fly", params, deps=deps, labels=labels or {})


def latency_task(**params) -> Task:
    return Task("latency", dict(sorted(params.items())))


# ------------------------------------------------------------------ files of a task
def data_path(out_dir, key: str) -> Path:
    return Path(out_dir) / "data" / f"{key}.npz"


def model_path(out_dir, key: str, model: str) -> Path:
    return Path(out_dir) / "models" / f"{key}{MODEL_SUFFIX.get(model, '.model')}"


def flight_dir(out_dir, key: str) -> Path:
    return Path(out_dir) / FLIGHTS_DIR / key


# ------------------------------------------------------------------ train_model lookup
def find_train_model():
    """The trainers' single entry point, :func:`rampnet.registry.train_model`.

    ``$RAMPNET_TRAIN_MODEL`` = ``module:function`` names another one (a user's own trainer).
    Returns ``(function, None)`` or ``(None, reason)``.
    """
    target = os.environ.get("RAMPNET_TRAIN_MODEL")
    if not target:
        return train_model, None
    module, _, name = target.partition(":")
    try:
        return getattr(importlib.import_module(module), name or "train_model"), None
    except (ImportError, AttributeError) as exc:
        return None, f"trainer {target!r} not available: {exc}"


# ------------------------------------------------------------------ running one task
def _base_row(task: Task) -> dict:
    """The row's start: its key, kind, dependencies and the fields copied from its task
    (:func:`~rampnet.experiments.store.task_fields`, which ``verify`` checks against the plan)."""
    return {"key": task.key, "kind": task.kind, "deps": list(task.deps),
            **task_fields(task.kind, task.params, task.labels)}


def _in_run_folder(held, out_dir: Path) -> tuple[dict, dict]:
    """A task's held warnings (counts, first texts by key) with the run folder's paths
    written relative to it (``data/KEY.npz``), so that the rows and the report read the same
    wherever the run lives."""
    prefixes = sorted({f"{p}{os.sep}" for p in (out_dir, out_dir.absolute(), out_dir.resolve())
                       if str(p) not in ("", ".")}, key=len, reverse=True)

    def rel(text: str) -> str:
        for prefix in prefixes:
            text = text.replace(prefix, "")
        return text

    counts: dict = {}
    for k, n in held.counts.items():
        counts[rel(k)] = counts.get(rel(k), 0) + n
    examples: dict = {}
    for k, text in held.examples.items():
        examples.setdefault(rel(k), rel(text))
    return counts, examples


def run_task(task: Task, out_dir, dep_rows: dict | None = None, threads: int | None = None
             ) -> dict:
    """Run ``task`` with its outputs under ``out_dir``; return its result row."""
    out_dir = Path(out_dir)
    dep_rows = dep_rows or {}
    row = _base_row(task)
    started = time.perf_counter()
    limiter = limit_threads(threads)  # None: torch's and the pools' own
    warned = contextlib.ExitStack()
    seen = warned.enter_context(counted_warnings())  # counted in the row, said once
    logged = warned.enter_context(held_log_warnings())  # (run_sweep says them at its end)
    try:
        bad = {k: r.get("status") for k, r in dep_rows.items() if r.get("status") != "ok"}
        missing = [k for k in task.deps if k not in dep_rows]
        if task.kind == "fly":
            row.update(_run_fly(task, out_dir, bad, missing))
        elif bad or missing:
            row["status"] = (f"skipped: dependency {next(iter(bad or missing))} "
                             f"{'not run' if missing else bad[next(iter(bad))]}")
        elif task.kind == "collect":
            row.update(_run_collect(task, out_dir))
        elif task.kind == "train":
            row.update(_run_train(task, out_dir))
        elif task.kind == "latency":
            row.update(status="ok", latency=latency_table(**task.params))
    except KeyboardInterrupt:
        raise
    except Exception as exc:  # noqa: BLE001 - a task's failure is a result, not a crash
        log.debug("task %s failed", task.key, exc_info=True)
        row["status"] = f"error: {exc.__class__.__name__}: {exc}"
        row["error"] = traceback.format_exc(limit=8)
        row["stop_reason"] = getattr(exc, "reason", None) or "error"
    finally:
        warned.close()
        limiter.restore()
    for held in (seen, logged):
        if held.total:
            counts, examples = _in_run_folder(held, out_dir)
            row["warnings"] = {k: row.get("warnings", {}).get(k, 0) + counts.get(k, 0)
                               for k in {**row.get("warnings", {}), **counts}}
            row["warning_text"] = {**examples, **row.get("warning_text", {})}
    row["wall_s"] = time.perf_counter() - started
    row.setdefault("error", "")
    row.setdefault("stop_reason", "completed")
    if "status" not in row:
        row["status"] = "error: task produced no status"
    return row


def _run_collect(task: Task, out_dir: Path) -> dict:
    cfg = dict(task.params["config"])
    for name in ("radii", "speeds"):
        cfg[name] = tuple(cfg[name])
    data = collect(CollectConfig(**cfg))
    path = data_path(out_dir, task.key)
    path.parent.mkdir(parents=True, exist_ok=True)
    data.save(path)
    return {"status": "ok", "transitions": len(data), "path": str(path.relative_to(out_dir)),
            "files": file_digests(out_dir, [path])}


def _run_train(task: Task, out_dir: Path) -> dict:
    p = task.params
    fn, reason = find_train_model()
    if fn is None:
        return {"status": f"skipped: {reason}"}
    out = model_path(out_dir, task.key, p["model"])
    out.parent.mkdir(parents=True, exist_ok=True)
    data = data_path(out_dir, task.deps[0])  # the dataset it runs after (its key may omit it)
    inputs = file_digests(out_dir, [data])
    t0 = time.perf_counter()
    extra = {"motor_time_constant": p["motor_time_constant"]} if "motor_time_constant" in p else {}
    # the stored config is the run's value: rebuilt by its class, no preset name in between
    config = train_config(p["model"])[0].from_dict(p["config"])
    info = fn(p["model"], str(data), str(out), config=config, **extra)
    train_s = time.perf_counter() - t0
    row = {"status": "ok", "train_s": train_s, "path": str(out.relative_to(out_dir)),
           "inputs": inputs, "files": file_digests(out_dir, [out])}
    if isinstance(info, dict):
        row["train_info"] = {k: v for k, v in info.items()
                             if isinstance(v, (int, float, str, bool, type(None)))}
        # how the training ended: a trainer that returned without a stop reason finished
        row["stop_reason"] = str(info.get("stopped_reason") or "completed")
        if info.get("worse_than_nominal"):
            row["worse_than_nominal"] = True
        if info.get("still_improving"):  # ended at max_epochs, not converged
            row["still_improving"] = str(info.get("convergence") or True)
        if info.get("warnings"):  # counted by the trainer (a GP fit's ConvergenceWarnings)
            row["warnings"] = {str(k): int(v) for k, v in info["warnings"].items()}
    if not out.exists():
        row["status"] = f"error: train_model wrote no model file at {out}"
    return row


def _feasibility(spec: dict):
    # the controller and model are checked when flying
    return reference_feasibility(spec)


def _run_fly(task: Task, out_dir: Path, bad_deps: dict, missing: list) -> dict:
    spec = dict(task.params["spec"])
    if not spec.get("allow_infeasible"):
        feas = _feasibility(spec)
        if not feas.feasible:
            return {"status": "infeasible", "feasible": False, "error": feas.message,
                    "peak_accel_needed": feas.peak_accel_needed,
                    "accel_available": feas.accel_available}
    if bad_deps or missing:
        k = next(iter(bad_deps or missing))
        return {"status": f"skipped: model {k} "
                          f"{'not trained' if missing else bad_deps[k]}"}
    model = task.params["model"]
    inputs = {}
    if model is not None:
        kind = MODEL_OF_CONTROLLER.get(spec["controller"], "model")
        spec["model_file"] = str(model_path(out_dir, model, kind))
        inputs = file_digests(out_dir, [spec["model_file"]])
    identified = None
    if task.params.get("lag_from") is not None:
        # ~20 ms: paid only where a rotor lag is learned or given
        from rampnet.learning.actuator_data import identify_motor_time_constant

        path = data_path(out_dir, task.params["lag_from"])
        inputs.update(file_digests(out_dir, [path]))
        identified = identify_motor_time_constant(TransitionDataset.load(path))
        spec["mpc"] = {**(spec.get("mpc") or {}),
                       "motor_time_constant": identified["motor_time_constant"]}
    try:
        flight = FlightSpec(**spec)
    except ConfigError as exc:
        if exc.field == "controller":
            return {"status": f"skipped: {exc}"}
        raise
    out = flight_dir(out_dir, task.key)
    try:
        result = run_flight(flight, out_dir=out, plot=False)
    except InfeasibleReferenceError as exc:
        return {"status": "infeasible", "feasible": False, "error": str(exc)}
    s = result.summary
    keep = ("rmse", "dtw", "solve_ms_median", "solve_ms_p99", "solve_ms_mean", "failures",
            "steps", "failures_total", "steps_total", "truncated", "status", "feasible",
            "backend", "event")
    # a plant that changes in flight, online adaptation (issue 21): present only there
    extra = ("rmse_pre_change", "rmse_post_change", "worst_transient", "recovery_s",
             "adapt_updates", "adapt_resets", "adapt_rejected", "adapt_clipped")
    row = {k: s.get(k) for k in keep}
    row.update({k: s[k] for k in extra if k in s})
    row["flight_wall_s"] = s.get("wall_s")
    if identified is not None:
        row["motor_time_constant"] = identified["motor_time_constant"]
    row["path"] = os.path.relpath(out, out_dir)
    row["inputs"] = inputs
    row["files"] = file_digests(out_dir, [result.log_path, out / "summary.json"])
    return row
