"""Fitting the GP-MPC baseline's residual GPs to a transition dataset D (the model is
:class:`rampnet.models.gp.GpModel`; the method is described in :mod:`rampnet.models.gp`)."""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rampnet.errors import ConfigError, check_fit_size
from rampnet.learning.dataset import TransitionDataset
# the settings live in a light module (read by --help without torch); re-exported here
from rampnet.learning.train_configs import GP_PRESETS as PRESETS
from rampnet.learning.train_configs import GpConfig
from rampnet.learning.trained import Trained, judged, percent, record_data_use
from rampnet.models.gp import AXES, Gp1d, GpModel
from rampnet.models.nominal import NominalModel
from rampnet.quadrotor.dynamics import split
from rampnet.quadrotor.params import Airframe
from rampnet.quadrotor.quaternion import quat_rotate_inverse
from rampnet.warnsummary import counted_warnings

log = logging.getLogger(__name__)


def body_residuals(data: TransitionDataset) -> tuple[np.ndarray, np.ndarray]:
    """(v_b (M, 3), a_b (M, 3)): body velocity at k and the body-frame residual acceleration."""
    pred = NominalModel(data.airframe, data.dt).step(data.x, data.u)
    a_res = (data.x_next[:, 7:10] - pred[:, 7:10]) / data.dt
    q = split(data.x[:, 3:7], 4)
    vb = np.stack(quat_rotate_inverse(q, split(data.x[:, 7:10], 3)), axis=-1)
    ab = np.stack(quat_rotate_inverse(q, split(a_res, 3)), axis=-1)
    return vb, ab


def select_support(v: np.ndarray, y: np.ndarray, n_points: int, per_bin: int,
                   quantile: float = 0.005) -> tuple[np.ndarray, np.ndarray]:
    """Histogram selection: per equal-width bin of v, the mean of the ``per_bin`` samples
    nearest the bin centre. Returns (v_sel, y_sel), up to ``n_points`` each."""
    lo, hi = np.quantile(v, [quantile, 1.0 - quantile])
    if not hi > lo:
        lo, hi = lo - 0.5, hi + 0.5
    edges = np.linspace(lo, hi, n_points + 1)
    centres = 0.5 * (edges[:-1] + edges[1:])
    idx = np.clip(np.searchsorted(edges, v, side="right") - 1, 0, n_points - 1)
    inside = (v >= lo) & (v <= hi)
    vs, ys = [], []
    for b in range(n_points):
        members = np.flatnonzero(inside & (idx == b))
        if members.size == 0:
            continue
        near = members[np.argsort(np.abs(v[members] - centres[b]), kind="stable")[:per_bin]]
        vs.append(v[near].mean())
        ys.append(y[near].mean())
    return np.asarray(vs), np.asarray(ys)


def fit_sklearn_gp(v: np.ndarray, y: np.ndarray, n_restarts: int = 3, seed: int = 0):
    """A fitted ``GaussianProcessRegressor`` (SE + white noise, normalised targets)."""
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

    span = float(np.ptp(v)) or 1.0
    kernel = (ConstantKernel(1.0, (1e-3, 1e3)) * RBF(length_scale=0.3 * span,
                                                     length_scale_bounds=(1e-2, 1e2))
              + WhiteKernel(0.1, (1e-6, 1e1)))
    gp = GaussianProcessRegressor(kernel=kernel, normalize_y=True,
                                  n_restarts_optimizer=n_restarts, random_state=seed)
    gp.fit(np.asarray(v, dtype=np.float64).reshape(-1, 1), np.asarray(y, dtype=np.float64))
    return gp


@dataclass
class GpFitResult:
    model: GpModel
    config: GpConfig
    regressors: list          # the three fitted sklearn regressors
    wall_s: float
    n_data: int
    n_val: int
    train_rmse: list          # per axis, m/s^2, on all training residuals
    val_rmse: list            # per axis, on the held-out split
    nominal_val_rmse: list    # per axis, the residual itself (zero-residual model)

    def summary(self) -> dict:
        return {"wall_s": self.wall_s, "n_data": self.n_data, "n_val": self.n_val,
                "warnings": self.model.header["training"].get("warnings", {}),
                "train_rmse": self.train_rmse, "val_rmse": self.val_rmse,
                "nominal_val_rmse": self.nominal_val_rmse,
                "n_support": [len(g.support) for g in self.model.gps],
                "length": [g.length for g in self.model.gps]}


#: what the GP's validation numbers measure (the nominal model predicts a residual of 0)
VAL_UNIT = ("RMSE over {n} validation transitions of the body-frame acceleration residual "
            "(measured minus nominal) per axis, in m/s^2; nominal: the nominal model, whose "
            "residual is 0")


def fit_gp(config: GpConfig, dataset: TransitionDataset) -> GpFitResult:
    """Fit the three GPs to ``dataset`` (train split); returns the model and fit metrics."""
    start = time.perf_counter()
    train_ds, val_ds = dataset.split(config.val_fraction, config.seed)
    check_fit_size(len(train_ds), "dataset", f"the training split of its {len(dataset)} "
                                             "transitions")
    vb, ab = body_residuals(train_ds)
    regs, gps = [], []
    with counted_warnings() as warned:  # ConvergenceWarnings: counted, said once below
        for j in range(3):
            vs, ys = select_support(vb[:, j], ab[:, j], config.n_points, config.per_bin,
                                    config.quantile)
            if len(vs) < 2:
                raise ConfigError("dataset", f"{len(vs)} support points on body {AXES[j]}",
                                  "a dataset spanning a velocity range")
            gp = fit_sklearn_gp(vs, ys, config.n_restarts, config.seed + j)
            regs.append(gp)
            gps.append(Gp1d.from_sklearn(gp))
    if warned.total:
        log.warning("%s", warned.line("gp fit (scikit-learn: a hyperparameter at a bound of "
                                      "its range)"))
    wall = time.perf_counter() - start
    header = {"training": {"config": config.to_dict(), "wall_s": wall,
                           "warnings": warned.to_dict()},
              "data_sha256": dataset.sha256}
    model = GpModel(dataset.airframe, dataset.dt, gps, header=header)

    def rmse(v, a):
        return [float(np.sqrt(np.mean((gps[j].mean(v[:, j]) - a[:, j]) ** 2))) for j in range(3)]

    vbv, abv = body_residuals(val_ds) if len(val_ds) else (vb[:0], ab[:0])
    res = GpFitResult(model=model, config=config, regressors=regs, wall_s=wall,
                      n_data=len(train_ds), n_val=len(val_ds), train_rmse=rmse(vb, ab),
                      val_rmse=rmse(vbv, abv) if len(val_ds) else [math.nan] * 3,
                      nominal_val_rmse=[float(np.sqrt(np.mean(abv[:, j] ** 2)))
                                        for j in range(3)] if len(val_ds) else [math.nan] * 3)
    model.header["training"].update({k: v for k, v in res.summary().items()
                                     if k != "wall_s"})
    return res


def train_to_file(cfg: GpConfig, data: TransitionDataset, airframe: Airframe, out: Path
                  ) -> Trained:
    """Fit the GP with ``cfg`` on ``data`` and save it to ``out`` (the methods table's trainer
    of kind "gp"; ``airframe``: the dataset's, unused by the fit itself)."""
    result = fit_gp(cfg, data)
    record_data_use(result.model, cfg, data)
    path = result.model.save(out)

    def fmt(v):
        return "/".join(f"{a:.3f}" for a in v)

    n_support = "/".join(str(len(g.support)) for g in result.model.gps)
    warned = result.model.header["training"].get("warnings", {})
    share = "/".join(percent(a, b) for a, b in zip(result.val_rmse, result.nominal_val_rmse))
    line = (f"gp: fitted in {result.wall_s:.1f} s on {result.n_data} transitions "
            f"({n_support} support points); val residual RMSE x/y/z {fmt(result.val_rmse)} "
            f"m/s^2 (nominal {fmt(result.nominal_val_rmse)}, {share} of nominal; "
            f"{VAL_UNIT.format(n=result.n_val)})"
            + "".join(f"; {n} scikit-learn {name}s (a hyperparameter at a bound)"
                      for name, n in warned.items()))
    summary = {"wall_s": result.wall_s, "n_data": result.n_data, "n_val": result.n_val,
               "val_unit": VAL_UNIT.format(n=result.n_val),
               "val_rmse": list(map(float, result.val_rmse)),
               "nominal_val_rmse": list(map(float, result.nominal_val_rmse)),
               "stopped_reason": "converged", "warnings": warned}
    return judged(Trained("gp", Path(path), summary, line), result.model, data,
                  cfg.val_fraction, cfg.seed)


__all__ = ["GpConfig", "PRESETS", "VAL_UNIT", "GpFitResult", "fit_gp", "fit_sklearn_gp", "select_support",
           "body_residuals", "train_to_file"]
