"""Training the KNODE residual on the transition dataset D (same budget rules as the PINN).

Loss: mean over the training transitions of ``sum_j ((RK4_T(f_nom + g)(x_k, u_k) - x_{k+1})_j
/ s_j)^2`` with ``s_j`` the std of the increment ``x_{k+1} - x_k`` over D (floored at 1e-6), so
all 13 components count on one footing, as the PINN's normalised data loss does. Torch,
float64, one RK4 step over T (the MPC's integrator).

Optimiser and budget as :mod:`rampnet.learning.pinn_train`, through the same loop
(:mod:`rampnet.learning.loop`), so that training times compare (paper Fig. 4): full-batch L-BFGS
(strong Wolfe, lr 1, history 100, one iteration = one epoch, at most ``MAX_EVAL`` = 25 loss
evaluations per line search), ``max_epochs`` and early stopping with ``patience`` on the
held-out split (``val_fraction`` of D, the same random split the PINN trainer draws for the same
seed), best-validation weights kept, an optional wall-time budget. Presets ``paper`` (2000
epochs, patience 200: the paper's 500 changed nothing but the time, P12; a gain below 0.1 %
does not restart the patience, P13) and ``quick`` (200, 100), as the PINN's. ``n_data`` caps
the training transitions at the PINN's |D| (2500 of the paper's |P| + |D| = 5000).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from rampnet.blas import limit_threads
from rampnet.errors import ConfigError, check_fit_size
from rampnet.learning.dataset import TransitionDataset
from rampnet.learning.loop import (
    BestWeights, CachedClosure, Stage, TrainingRun, make_optimizer, progress_bar, run_epochs)
# the settings live in a light module (read by --help without torch); re-exported here
from rampnet.learning.train_configs import KNODE_PRESETS as PRESETS
from rampnet.learning.train_configs import KnodeTrainConfig
from rampnet.learning.trained import Trained, epochs_trained
from rampnet.models.knode import DEFAULT_WIDTH, N_IN, N_OUT, KnodeModel, network_inputs
from rampnet.quadrotor.dynamics import nominal_ode
from rampnet.quadrotor.params import Airframe
from rampnet.integrators import rk4
from rampnet.models.nominal import NominalModel


#: what the validation loss (and the training loss) measures
VAL_UNIT = ("mean over {n} validation transitions of sum_j (e_j / s_j)^2: e_j the one-step error "
            "of state component j, s_j the std of its increment x_{{k+1}} - x_k over the "
            "training transitions (floored at 1e-6)")


class KnodeNet(torch.nn.Module):
    """g(x, u) = out_scale * (W2 tanh(W1 (z - mean) / std + b1) + b2), z = (q, v, w, u)."""

    def __init__(self, width: int = DEFAULT_WIDTH) -> None:
        super().__init__()
        self.l1 = torch.nn.Linear(N_IN, width, dtype=torch.float64)
        self.l2 = torch.nn.Linear(width, N_OUT, dtype=torch.float64)
        torch.nn.init.xavier_uniform_(self.l1.weight)
        torch.nn.init.zeros_(self.l1.bias)
        torch.nn.init.zeros_(self.l2.weight)
        torch.nn.init.zeros_(self.l2.bias)
        self.register_buffer("in_mean", torch.zeros(N_IN, dtype=torch.float64))
        self.register_buffer("in_std", torch.ones(N_IN, dtype=torch.float64))
        self.register_buffer("out_scale", torch.ones(N_OUT, dtype=torch.float64))

    def forward(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        z = (network_inputs(x, u) - self.in_mean) / self.in_std
        return self.out_scale * self.l2(torch.tanh(self.l1(z)))

    def weights(self) -> dict:
        t = lambda a: a.detach().cpu().numpy().astype(np.float64).copy()  # noqa: E731
        return {"W1": t(self.l1.weight), "b1": t(self.l1.bias), "W2": t(self.l2.weight),
                "b2": t(self.l2.bias), "in_mean": t(self.in_mean), "in_std": t(self.in_std),
                "out_scale": t(self.out_scale)}


def hybrid_step(net: KnodeNet, airframe: Airframe, x: torch.Tensor, u: torch.Tensor,
                dt: float, substeps: int = 1) -> torch.Tensor:
    """RK4 over dt of ``nominal_ode + g`` in torch."""
    def f(xx, uu):
        g = net(xx, uu)
        pad = torch.zeros(g.shape[:-1] + (7,), dtype=g.dtype)
        return nominal_ode(xx, uu, airframe) + torch.cat([pad, g], dim=-1)

    return rk4(f, x, u, dt, substeps)


def residual_targets(data: TransitionDataset) -> np.ndarray:
    """Finite-difference estimate (M, 6) of the residual: (x_{k+1} - nominal RK4)/T on v, w."""
    pred = NominalModel(data.airframe, data.dt).step(data.x, data.u)
    r = (data.x_next - pred) / data.dt
    return np.concatenate([r[:, 7:10], r[:, 10:13]], axis=1)


@dataclass(kw_only=True)
class KnodeTrainResult(TrainingRun):
    """A trained KNODE model (best validation epoch's weights) and how it got there."""

    model: KnodeModel
    config: KnodeTrainConfig
    data_sha256: str

    def summary(self) -> dict:
        return {**super().summary(),
                "final_loss": self.history["loss"][-1] if self.history["loss"] else math.nan}


def train_knode(config: KnodeTrainConfig, dataset: TransitionDataset,
                airframe: Airframe | None = None) -> KnodeTrainResult:
    """Fit the KNODE residual to ``dataset``; returns the model with the best val weights."""
    cfg = config
    airframe = airframe or dataset.airframe
    if dataset.airframe != airframe:
        raise ConfigError("dataset.airframe", dataset.airframe.name,
                          f"the training airframe {airframe.name!r} with equal parameters")
    with limit_threads(cfg.threads):
        return _train(cfg, dataset, airframe)


def _train(cfg: KnodeTrainConfig, dataset: TransitionDataset, airframe: Airframe):
    t_start = time.perf_counter()
    T = dataset.dt
    train_ds, val_ds = dataset.split(cfg.val_fraction, cfg.seed)
    if len(val_ds) == 0 or len(train_ds) == 0:
        raise ConfigError("KnodeTrainConfig.val_fraction", cfg.val_fraction,
                          f"a share of the {len(dataset)} transitions that leaves both a "
                          f"validation and a training split (got {len(val_ds)} / "
                          f"{len(train_ds)})")
    train_ds = train_ds.subset(cfg.n_data, cfg.seed)
    check_fit_size(len(train_ds), "dataset", f"the training split of its {len(dataset)} "
                                             "transitions")
    torch.manual_seed(cfg.seed)
    net = KnodeNet(cfg.hidden)
    # normalisation from the training split
    z = network_inputs(train_ds.x, train_ds.u)
    r = residual_targets(train_ds)
    with torch.no_grad():
        net.in_mean.copy_(torch.as_tensor(z.mean(0)))
        net.in_std.copy_(torch.as_tensor(np.maximum(z.std(0), 1e-3)))
        scale = np.maximum(r.std(0), 1e-3)
        net.out_scale.copy_(torch.as_tensor(scale))
        net.l2.bias.copy_(torch.as_tensor(r.mean(0) / scale))
    s = np.maximum((train_ds.x_next - train_ds.x).std(0), 1e-6)
    w = torch.as_tensor(1.0 / s)

    def tens(d):
        return (torch.as_tensor(d.x), torch.as_tensor(d.u), torch.as_tensor(d.x_next))

    D, Dv = tens(train_ds), tens(val_ds)

    def loss_of(d):
        x, u, xn = d
        e = (hybrid_step(net, airframe, x, u, T) - xn) * w
        return (e * e).sum(-1).mean()

    params = list(net.parameters())
    closure = CachedClosure(params, lambda: (loss_of(D), None))

    def val():
        with torch.no_grad():
            return float(loss_of(Dv))

    opt = make_optimizer(cfg.optimizer, params, cfg.lr, cfg.history_size, cfg.max_eval)
    best = BestWeights(net, cfg.min_delta)
    end = run_epochs([Stage(cfg.optimizer, cfg.max_epochs, opt)], closure, val=val, best=best,
                     patience=cfg.patience, budget_s=cfg.time_budget_s, t_start=t_start,
                     bar=progress_bar(cfg.progress, cfg.max_epochs, "KNODE"))
    history, stopped = end.history, end.stopped
    epochs_run = len(history["epoch"])
    best.restore()

    e = (NominalModel(airframe, T).step(val_ds.x, val_ds.u) - val_ds.x_next) * (1.0 / s)
    val_nominal = float((e * e).sum(axis=1).mean())  # the loss at g = 0, in float64
    wall = time.perf_counter() - t_start
    result = KnodeTrainResult(
        model=None, config=cfg, history=history, best_epoch=best.epoch,
        best_val=best.val, stopped_reason=stopped, epochs_run=epochs_run, wall_s=wall,
        n_data=len(train_ds), n_val=len(val_ds), data_sha256=dataset.sha256,
        val_nominal=val_nominal, val_unit=VAL_UNIT.format(n=len(val_ds)),
        loss_evals=closure.evals, extra={"signal": end.signum})
    header = {"training": {"config": cfg.to_dict(), **result.summary()},
              "data_sha256": dataset.sha256}
    result.model = KnodeModel(airframe, T, net.weights(), header=header)
    return result


def train_to_file(cfg: KnodeTrainConfig, data: TransitionDataset, airframe: Airframe,
                  out: Path) -> Trained:
    """Train KNODE with ``cfg`` on ``data`` for ``airframe`` and save it to ``out`` (the
    methods table's trainer of kind "knode")."""
    result = train_knode(cfg, data, airframe)
    h = result.history
    final = f"final loss {h['loss'][-1]:.3e}" if h["loss"] else "no epochs"
    return epochs_trained("knode", cfg, data, result, result.model, out,
                          {"total": h["loss"], "val": h["val"]}, final)


__all__ = ["KnodeTrainConfig", "KnodeNet", "KnodeTrainResult", "train_knode", "hybrid_step",
           "residual_targets", "PRESETS", "train_to_file"]
