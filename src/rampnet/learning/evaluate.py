"""Open-loop prediction accuracy of a dynamics model on recorded flight transitions.

``prediction_errors(model, dataset, horizon_steps)``: for every window of ``horizon_steps``
consecutive transitions *within one flight* (rows i, i+1, ... with ``x_next[i] == x[i+1]``
bit for bit, which is how :mod:`rampnet.collect` writes them), start at the recorded
``x_k``, apply the recorded ``u_k .. u_{k+H-1}`` through ``model.step`` and compare the
prediction with the recorded ``x_{k+H}``. ``horizon_steps = 1`` is the one-step error.

Per state group g in p (m), q (quaternion, unitless), v (m/s), w (rad/s) the reported
``rmse[g]`` is ``sqrt(mean_windows ||e_g||^2)``: the RMS of the Euclidean norm of the group's
error vector (for p this is the convention of the trajectory-tracking RMSE). The quaternion
error is taken between sign-aligned quaternions (q and -q are one attitude).

:func:`evaluate_models` (``rampnet evaluate``): nominal and several models at *every* horizon
step 1..H, per physical group (position m, velocity m/s, attitude as a geodesic angle rad,
body rates rad/s), as RMSE and as the mean error norm, over the whole dataset, per flight and
per condition (a flight-metadata key); see :class:`Evaluation`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rampnet.errors import ConfigError, same_step
from rampnet.learning.dataset import TransitionDataset

GROUPS = {"p": slice(0, 3), "q": slice(3, 7), "v": slice(7, 10), "w": slice(10, 13)}


def window_starts(dataset: TransitionDataset, horizon_steps: int) -> np.ndarray:
    """Row indices k such that rows k .. k+H-1 are consecutive transitions of one flight."""
    H = int(horizon_steps)
    m = len(dataset)
    if m < H:
        return np.zeros(0, dtype=np.int64)
    # link[i]: row i+1 continues row i
    link = np.all(dataset.x_next[:-1] == dataset.x[1:], axis=1)
    if H == 1:
        return np.arange(m, dtype=np.int64)
    # number of consecutive links starting at i must be >= H - 1
    c = np.concatenate([[0], np.cumsum(~link)])  # c[i] = breaks among links 0..i-1
    starts = np.arange(m - H + 1)
    ok = c[starts + H - 1] - c[starts] == 0
    return starts[ok]


def rollout(model, x0: np.ndarray, us: np.ndarray) -> np.ndarray:
    """States after applying ``us`` (n, H, 4) from ``x0`` (n, 13) through ``model.step``."""
    x = np.asarray(x0, dtype=np.float64)
    for j in range(us.shape[1]):
        x = model.step(x, us[:, j])
    return x


def group_rmse(pred: np.ndarray, true: np.ndarray) -> dict[str, float]:
    """``sqrt(mean ||e_g||^2)`` per group (quaternions sign-aligned first)."""
    pred = np.array(pred, dtype=np.float64)
    true = np.asarray(true, dtype=np.float64)
    flip = np.sum(pred[:, 3:7] * true[:, 3:7], axis=1) < 0
    pred[flip, 3:7] *= -1.0
    e = pred - true
    return {g: float(np.sqrt(np.mean(np.sum(e[:, sl] ** 2, axis=1)))) if len(e) else float("nan")
            for g, sl in GROUPS.items()}


def prediction_errors(model, dataset: TransitionDataset, horizon_steps: int = 1) -> dict:
    """Open-loop ``horizon_steps``-step prediction RMSE per state group (see module doc).

    Returns ``{"p": .., "q": .., "v": .., "w": .., "n_windows": n, "horizon_steps": H}``.
    """
    if isinstance(horizon_steps, bool) or int(horizon_steps) != horizon_steps \
            or horizon_steps < 1:
        raise ConfigError("horizon_steps", horizon_steps, "an integer >= 1")
    H = int(horizon_steps)
    if not same_step(getattr(model, "dt", dataset.dt), dataset.dt):
        raise ConfigError("model.dt", model.dt, f"the dataset's dt = {dataset.dt} s")
    k = window_starts(dataset, H)
    if len(k) == 0:
        raise ConfigError("dataset", f"{len(dataset)} rows",
                          f"at least one run of {H} consecutive transitions of one flight")
    idx = k[:, None] + np.arange(H)[None, :]
    pred = rollout(model, dataset.x[k], dataset.u[idx])
    out = group_rmse(pred, dataset.x_next[k + H - 1])
    out.update(n_windows=int(len(k)), horizon_steps=H)
    return out


def compare_models(models: dict, dataset: TransitionDataset, horizons=(1, 20)) -> dict:
    """``{name: {H: prediction_errors(...)}}`` for several models and horizons."""
    return {name: {int(H): prediction_errors(m, dataset, H) for H in horizons}
            for name, m in models.items()}


def format_table(results: dict) -> str:
    """A Markdown table of :func:`compare_models` output."""
    lines = ["| model | H | p (m) | q | v (m/s) | w (rad/s) | windows |",
             "|---|---|---|---|---|---|---|"]
    for name, by_h in results.items():
        for H, r in by_h.items():
            lines.append(f"| {name} | {H} | {r['p']:.3e} | {r['q']:.3e} | {r['v']:.3e} | "
                         f"{r['w']:.3e} | {r['n_windows']} |")
    return "\n".join(lines)


# ---------------------------------------------------------------- every horizon, every group
#: the physical state groups of :func:`evaluate_models` and their units
STATE_GROUPS = ("position", "velocity", "attitude", "rates")
UNITS = {"position": "m", "velocity": "m/s", "attitude": "rad", "rates": "rad/s"}
#: the baseline every evaluation includes, first
NOMINAL = "nominal"


def geodesic_angle(q_pred: np.ndarray, q_true: np.ndarray) -> np.ndarray:
    """(n,) rad in [0, pi]: the rotation angle between attitudes ``q_pred`` and ``q_true``
    ((n, 4) [w, x, y, z], each normalised first), ``2 arccos(|<q_pred, q_true>|)``, computed
    as ``2 atan2(|vec(q_true^* q_pred)|, |<q_pred, q_true>|)`` (accurate near 0 too)."""
    p = np.asarray(q_pred, dtype=np.float64)
    t = np.asarray(q_true, dtype=np.float64)
    p = p / np.linalg.norm(p, axis=-1, keepdims=True)
    t = t / np.linalg.norm(t, axis=-1, keepdims=True)
    dot = np.sum(p * t, axis=-1)
    # vector part of conj(t) * p
    vec = (t[..., :1] * p[..., 1:] - p[..., :1] * t[..., 1:]
           - np.cross(t[..., 1:], p[..., 1:]))
    return 2.0 * np.arctan2(np.linalg.norm(vec, axis=-1), np.abs(dot))


def error_norms(pred: np.ndarray, true: np.ndarray) -> np.ndarray:
    """(..., 4) error norms per :data:`STATE_GROUPS` of states ``pred``, ``true`` (..., 13):
    ``||p - p_true||`` m, ``||v - v_true||`` m/s, the geodesic angle rad,
    ``||w - w_true||`` rad/s."""
    pred = np.asarray(pred, dtype=np.float64)
    true = np.asarray(true, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.stack([np.linalg.norm(pred[..., 0:3] - true[..., 0:3], axis=-1),
                         np.linalg.norm(pred[..., 7:10] - true[..., 7:10], axis=-1),
                         geodesic_angle(pred[..., 3:7], true[..., 3:7]),
                         np.linalg.norm(pred[..., 10:13] - true[..., 10:13], axis=-1)], axis=-1)


def rollout_errors(model, data: TransitionDataset, starts: np.ndarray, H: int) -> np.ndarray:
    """(n, H, 4) error norms (:func:`error_norms`) of ``model``'s open-loop predictions from
    the recorded ``x[k]`` through the recorded ``u[k] .. u[k+H-1]``, against
    ``x_next[k] .. x_next[k+H-1]``, for each window start k of ``starts`` (n,)."""
    x = data.x[starts]
    out = np.empty((len(starts), H, len(STATE_GROUPS)))
    for j in range(H):
        x = np.asarray(model.step(x, data.u[starts + j]), dtype=np.float64)
        out[:, j] = error_norms(x, data.x_next[starts + j])
    return out


@dataclass
class Errors:
    """Errors of one model over a set of ``n_windows`` windows: ``rmse[group]`` (H,)
    ``sqrt(mean ||e||^2)`` and ``mean[group]`` (H,) ``mean ||e||`` at horizon steps 1..H, in
    the group's unit (:data:`UNITS`); NaN/inf where a prediction was not finite."""

    n_windows: int
    rmse: dict[str, np.ndarray]
    mean: dict[str, np.ndarray]

    @classmethod
    def of(cls, norms: np.ndarray) -> "Errors":
        """From (n, H, 4) error norms."""
        with np.errstate(invalid="ignore", over="ignore"):
            rmse = np.sqrt(np.mean(norms ** 2, axis=0))
            mean = np.mean(norms, axis=0)
        return cls(int(norms.shape[0]), {g: rmse[:, i] for i, g in enumerate(STATE_GROUPS)},
                   {g: mean[:, i] for i, g in enumerate(STATE_GROUPS)})

    def to_dict(self) -> dict:
        return {"n_windows": self.n_windows,
                "rmse": {g: _finite_list(v) for g, v in self.rmse.items()},
                "mean_norm": {g: _finite_list(v) for g, v in self.mean.items()}}


def _finite_list(a: np.ndarray) -> list:
    """Floats for strict JSON: a non-finite value is None."""
    return [float(v) if math.isfinite(v) else None for v in np.asarray(a, dtype=float)]


@dataclass
class Evaluation:
    """What :func:`evaluate_models` measured.

    Attributes:
        dt: the dataset's step T, s; ``horizon_steps`` H; ``horizons_s`` (H,) = dt * (1..H).
        models: the names evaluated, :data:`NOMINAL` first.
        overall: ``{model: Errors}`` over every window of the dataset.
        flights: ``[{"flight": id, "name": str, "n_windows": n, "errors": {model: Errors}}]``,
            the flights with at least one window (others are counted in ``flights_skipped``).
        conditions: ``{value: {"flights": [ids], "n_windows": n, "errors": {model: Errors}}}``
            of the flight-metadata key ``by`` (None without one; a flight lacking the key is
            under "None").
        inputs: ``{model: words}``: what the model was given as u (the commands, or the steps'
            mean thrusts behind a rotor lag, :func:`lagged_transitions`).
        lags: ``{model: tau s}`` of the models evaluated behind a rotor lag.
    The windows are every start k of H consecutive transitions of one flight (overlapping),
    the same windows for every model and horizon step.
    """

    dt: float
    horizon_steps: int
    models: list[str]
    overall: dict[str, Errors]
    flights: list[dict]
    conditions: dict | None
    by: str | None = None
    inputs: dict[str, str] = field(default_factory=dict)
    lags: dict[str, float] = field(default_factory=dict)
    flights_skipped: int = 0
    n_transitions: int = 0

    @property
    def horizons_s(self) -> np.ndarray:
        return self.dt * np.arange(1, self.horizon_steps + 1)

    @property
    def n_windows(self) -> int:
        return self.overall[NOMINAL].n_windows

    def to_dict(self) -> dict:
        """Strict-JSON-serialisable (``json.dumps(..., allow_nan=False)``): arrays as lists,
        non-finite values as null."""
        def errs(d):
            return {m: e.to_dict() for m, e in d.items()}

        return {"format": "rampnet.evaluate/1", "dt": self.dt,
                "horizon_steps": self.horizon_steps,
                "horizons_s": [float(h) for h in self.horizons_s], "units": dict(UNITS),
                "error": "rmse: sqrt(mean over windows of ||e||^2); mean_norm: mean ||e||; "
                         "attitude: geodesic angle 2 arccos(|<q_pred, q_true>|)",
                "models": list(self.models), "inputs": dict(self.inputs),
                "lags_s": dict(self.lags), "n_transitions": self.n_transitions,
                "n_windows": self.n_windows, "overall": errs(self.overall),
                "flights": [{**{k: v for k, v in f.items() if k != "errors"},
                             "errors": errs(f["errors"])} for f in self.flights],
                "flights_skipped": self.flights_skipped, "by": self.by,
                "conditions": None if self.conditions is None else {
                    c: {**{k: v for k, v in d.items() if k != "errors"},
                        "errors": errs(d["errors"])} for c, d in self.conditions.items()}}


def horizon_steps_of(horizon_s: float, dt: float) -> int:
    """H = round(horizon_s / dt), refused below one step."""
    if isinstance(horizon_s, bool) or not isinstance(horizon_s, (int, float)) \
            or not math.isfinite(horizon_s) or horizon_s <= 0:
        raise ConfigError("horizon", horizon_s, "a finite time > 0 s")
    H = int(round(horizon_s / dt))
    if H < 1:
        raise ConfigError("horizon", horizon_s, f"at least the dataset's step T = {dt:g} s")
    return H


def flight_name(meta: dict, index: int) -> str:
    """A flight's name from its metadata: the log file's name (and its flight in the log),
    else ``flight INDEX``."""
    src = (meta or {}).get("csv") or (meta or {}).get("ulog")
    if not src:
        return f"flight {index}"
    return Path(str(src)).name + (f" flight {meta['flight_in_log']}"
                                  if "flight_in_log" in meta else "")


def evaluate_models(data: TransitionDataset, models: dict, horizon_s: float = 0.5,
                    by: str | None = None, lags: dict[str, float] | None = None) -> Evaluation:
    """Open-loop errors of the nominal model and each of ``models`` (``{name: DynamicsModel}``
    of the dataset's step) on ``data`` at every horizon step 1..H, H = round(horizon_s / dt).

    ``lags`` (``{name: tau s}``): a model trained behind a rotor lag is given the steps' mean
    thrusts through that lag (:func:`~rampnet.learning.actuator_data.lagged_transitions`, as
    in its training) instead of the commands; its targets are the same recorded states. For
    each lag a nominal model behind it is added too (``"nominal (lag 30 ms)"``).
    ``by``: a flight-metadata key (e.g. ``"condition"``); errors per value of it.
    Returns an :class:`Evaluation`; ConfigError for a model of another step, an unknown key,
    or a dataset without one run of H consecutive transitions.
    """
    # ~20 ms: paid only where a rotor lag is learned or given
    from rampnet.learning.actuator_data import lagged_transitions
    from rampnet.models.nominal import NominalModel

    H = horizon_steps_of(horizon_s, data.dt)
    lags = {k: float(v) for k, v in (lags or {}).items() if v}
    models = dict(models)
    if NOMINAL in models:
        raise ConfigError("models", NOMINAL, "names other than 'nominal' (always included)")
    for name in lags:
        if name not in models:
            raise ConfigError("lags", name, f"a name of the models ({', '.join(models)})")
    for name, m in models.items():
        if not same_step(getattr(m, "dt", data.dt), data.dt):
            raise ConfigError(f"model {name!r} step", m.dt, f"the dataset's dt = {data.dt} s")
    if by is not None and not any(by in (f or {}) for f in data.flights):
        keys = sorted({k for f in data.flights for k in (f or {})})
        raise ConfigError("by", by, f"a key of the flights' metadata (present: {keys})")
    k = window_starts(data, H)
    if len(k) == 0:
        raise ConfigError("dataset", f"{len(data)} rows",
                          f"at least one run of {H} consecutive transitions of one flight "
                          f"({H * data.dt:g} s at T = {data.dt:g} s): a shorter --horizon")
    runs = {NOMINAL: (NominalModel(data.airframe, data.dt), 0.0)}
    for tau in sorted(set(lags.values())):
        runs[f"{NOMINAL} (lag {1e3 * tau:g} ms)"] = (runs[NOMINAL][0], tau)
    runs.update({name: (m, lags.get(name, 0.0)) for name, m in models.items()})
    inputs, lagged = {}, {0.0: data}
    norms = {}
    for name, (model, tau) in runs.items():
        if tau not in lagged:
            lagged[tau] = lagged_transitions(data, tau)
        norms[name] = rollout_errors(model, lagged[tau], k, H)
        inputs[name] = ("the commands" if tau == 0.0 else
                        f"the steps' mean thrusts behind a {1e3 * tau:g} ms rotor lag")
    names = list(runs)
    fl = data.flight[k]

    def errors(mask):
        return {n: Errors.of(norms[n][mask]) for n in names}

    flights = [{"flight": int(i), "name": flight_name(data.flights[i], int(i)),
                "n_windows": int(np.sum(fl == i)), "errors": errors(fl == i)}
               for i in np.unique(fl)]
    conditions = None
    if by is not None:
        value = np.array([str((f or {}).get(by)) for f in data.flights])[fl]
        conditions = {c: {"flights": sorted({int(i) for i in np.unique(fl[value == c])}),
                          "n_windows": int(np.sum(value == c)), "errors": errors(value == c)}
                      for c in sorted(set(value.tolist()))}
    all_ids = np.unique(data.flight)
    return Evaluation(data.dt, H, names, errors(np.ones(len(k), dtype=bool)), flights,
                      conditions, by, inputs, {n: t for n, (_, t) in runs.items() if t},
                      int(len(all_ids) - len(flights)), len(data))


def _cell(value: float, base: float | None) -> str:
    text = f"{value:.3e}" if math.isfinite(value) else str(value)
    if base is not None and math.isfinite(base) and base > 0 and math.isfinite(value):
        text += f" ({100 * value / base:.0f} %)"
    return text


def format_evaluation(ev: Evaluation, steps=None) -> str:
    """A Markdown table of ``ev.overall``: per model the RMSE per group at horizon steps
    ``steps`` (default 1 and H), each with its share of nominal's; then what each model was
    given as inputs where that is not the commands."""
    steps = sorted({1, ev.horizon_steps} if steps is None else set(steps))
    head = " | ".join(f"{g} ({UNITS[g]})" for g in STATE_GROUPS)
    lines = [f"| model | horizon | {head} |", "|---|---|" + "---|" * len(STATE_GROUPS)]
    base = ev.overall[NOMINAL]
    for name in ev.models:
        e = ev.overall[name]
        for h in steps:
            cells = " | ".join(_cell(float(e.rmse[g][h - 1]),
                                     None if name == NOMINAL else float(base.rmse[g][h - 1]))
                               for g in STATE_GROUPS)
            lines.append(f"| {name} | {h} ({h * ev.dt:g} s) | {cells} |")
    notes = [f"{n}: evaluated on the dataset taken through its {1e3 * t:g} ms rotor lag "
             f"(inputs: {ev.inputs[n]}, as in its training)" for n, t in ev.lags.items()
             if not n.startswith(NOMINAL)]
    notes += [f"{n}: the nominal model given those lagged inputs (the lagged models' baseline)"
              for n in ev.lags if n.startswith(NOMINAL)]
    return "\n".join(lines + ([""] + notes if notes else []))


__all__ = ["GROUPS", "window_starts", "rollout", "group_rmse", "prediction_errors",
           "compare_models", "format_table", "STATE_GROUPS", "UNITS", "NOMINAL",
           "geodesic_angle", "error_norms", "rollout_errors", "Errors", "Evaluation",
           "horizon_steps_of", "flight_name", "evaluate_models", "format_evaluation"]
