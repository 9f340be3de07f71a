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
"""
from __future__ import annotations

import numpy as np

from rampnet.errors import ConfigError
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
    if abs(getattr(model, "dt", dataset.dt) - dataset.dt) > 1e-12 * dataset.dt:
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


__all__ = ["GROUPS", "window_starts", "rollout", "group_rmse", "prediction_errors",
           "compare_models", "format_table"]
