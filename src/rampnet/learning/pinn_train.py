"""Training the RAMP-Net PINN: physics loss on P + data loss on D, full-batch L-BFGS.

Loss (``residual_scaling = "normalised"``, the default; ``"none"`` gives the paper's raw sums):
  * physics: mean over P of sum_j (w_j (dphi_j/dt - f_j(phi, u) - f_hat_j))^2,
  * data:    mean over D of sum_j (v_j (phi_j(T; x_k, u_k) - x_{k+1, j}))^2.
``"nominal"`` (default) and ``"taylor"`` ansatz: w_j = 1 / s_j and v_j = 1 / (T s_j) with s_j
the network's output scale (std of the one-step remainder over the base, ``(x_{k+1} -
RK4_T(x_k, u_k)) / T`` or ``(x_{k+1} - x_k - T f) / T``, a derivative scale): both residuals
are measured in the unit of what the network learns. ``"increment"``:
w_j = 1 / sqrt((s_j / T)^2 + std(f_hat_j)^2), v_j = 1 / s_j with s_j the std of the nominal
increment T f (the first implementation). Raw residuals differ by orders of magnitude between
components and between terms (angular accelerations of ~100 rad/s^2 against position errors
of ~1e-3 m), so with raw sums and unit weights the body-rate physics residual decides nearly
everything; the scaled residuals put all 13 components and both terms on one footing.

``f_hat`` (parametric uncertainty, paper Sec. IV-B) is N(0, diag(sigma^2 c_j^2)):
``noise_scale = "relative"`` (default) takes c_j = the std of the one-step remainder of
component j over D and P (the typical model-mismatch derivative, so sigma = 1 is "an
uncertainty as large as the mismatch the network learns"); ``"raw"`` takes c_j = 1 (the ODE's
own units, the paper's literal sigma = 1: 1 m/s on dp/dt against a remainder of ~0.01 m/s,
which swamps the position physics).

f_hat enters the physics residual additively, so the physics loss's expectation over it is
exact in closed form: E mean_P sum_j (w_j (r_j - f_hat_j))^2 = mean_P sum_j (w_j r_j)^2 +
sum_j (w_j std_j)^2, with r the residual without f_hat. ``noise = "expected"`` (default)
minimises that expectation: the noise-free loss (what the optimiser sees, its gradient the
expected gradient) plus the constant, which is added to the reported physics and total loss
(``_Problem.loss_floor``) but not to the optimised value (a constant changes no step, and in
float32 it would swamp the line search's small differences). ``"epoch"`` is the Monte-Carlo
estimate of the same expectation, one draw (seeded) redrawn at the start of every epoch (one
L-BFGS iteration sees one draw, so each line search is on a deterministic function): an
unbiased estimate with gradient noise, and a second loss evaluation per epoch (the new draw
at the current point before the line search). ``"fixed"``: one draw for the whole run, a
different objective, which the network memorises. Measured in ``docs/pinn.md``.

An *epoch* is one L-BFGS iteration (one search direction and its line search; the paper's
TensorFlow L-BFGS counts the same way) or one Adam step (``batch_size`` > 0: one pass of
Adam steps over shuffled minibatches of P and D, :class:`~rampnet.learning.loop.Minibatches`;
for large data, docs/pinn.md). A closure cache avoids re-evaluating
the loss at a point already evaluated by the line search (torch's L-BFGS re-evaluates the
accepted point at the start of each ``step``), so an epoch costs ~1.0-1.1 loss+gradient
evaluations without noise redraws, ~2 with them. One evaluation (paper sizes, float32, one
thread) is a single pass of P and D through the network with the time tangent of P and its
backward by hand (:meth:`PinnNet.raw_and_dt_stacked`; timings in ``docs/performance.md``).
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from rampnet.blas import limit_threads
from rampnet.errors import ConfigError, check_fit_size, same_step
from rampnet.learning.collocation import (
    StateRanges, default_ranges, ranges_from_dataset, sample_mixture)
from rampnet.learning.dataset import TransitionDataset
from rampnet.learning.loop import (
    BestWeights, CachedClosure, Minibatches, Stage, TrainingRun, make_optimizer, progress_bar,
    run_epochs)
# the settings live in a light module (read by --help without torch); re-exported here
from rampnet.learning.train_configs import PINN_PRESETS as PRESETS
from rampnet.learning.train_configs import TrainConfig
from rampnet.learning.trained import Trained, epochs_trained
from rampnet.models.ansatz import Ansatz
from rampnet.models.pinn import PinnModel
from rampnet.models.pinn_net import (
    PinnNet, base_ode, nominal_flow, physics_residual, remainder_targets, rk4_np)
from rampnet.quadrotor.params import Airframe

log = logging.getLogger(__name__)

#: added to the seed of the minibatch shuffle (its own generator; the split, P and the
#: weights keep ``seed`` itself)
MINIBATCH_SEED = 104729

@dataclass(kw_only=True)
class TrainResult(TrainingRun):
    """A trained network (float64, best validation epoch's weights) and how it got there."""

    net: PinnNet
    config: TrainConfig
    n_colloc: int
    data_sha256: str | None
    ranges: StateRanges | None

    def summary(self) -> dict:
        return {**super().summary(), "n_colloc": self.n_colloc}


class _Problem:
    """Tensors and loss terms of one training run.

    Physics and data points go through the network in one pass (value rows of P and D, then
    the tangent rows of P; :meth:`PinnNet.raw_and_dt_stacked`), so every layer is one GEMM
    forward and two backward per loss evaluation.
    """

    def __init__(self, net: PinnNet, airframe: Airframe, cfg: TrainConfig, dtype,
                 colloc, colloc_val, data, data_val, gen: torch.Generator,
                 noise_unit: np.ndarray) -> None:
        self.net, self.airframe, self.cfg, self.dtype, self.gen = net, airframe, cfg, dtype, gen
        T = net.T
        self.ansatz = net.ansatz
        # "taylor" and "nominal": N is a remainder over a nominal base, in derivative units
        self.remainder = net.ansatz.has_base
        scale = net.out_scale.detach().to(dtype)
        # std of f_hat per component: sigma in ODE units ("raw", the paper's literal reading)
        # or sigma x the typical one-step remainder of each component ("relative")
        unit = (torch.as_tensor(noise_unit).to(dtype) if cfg.noise_scale == "relative"
                else torch.ones(13, dtype=dtype))
        self.noise_std = cfg.sigma * unit
        if cfg.residual_scaling == "normalised":
            if self.remainder:
                # N's scale s_j is a derivative scale: the physics residual (~ 2 N + t dN/dt
                # - (f(phi) - f(x0))) and the data residual / T are both measured in it
                self.phys_w = 1.0 / scale
                self.data_w = 1.0 / scale
            else:
                # physics: 1 / std of the target f + f_hat per component (derivative scale s/T
                # and the noise added in quadrature); data: 1 / s
                self.phys_w = 1.0 / torch.sqrt((scale / T) ** 2 + self.noise_std ** 2)
                self.data_w = 1.0 / scale
        else:
            self.phys_w = torch.ones_like(scale)
            self.data_w = torch.full_like(scale, T) if self.remainder else torch.ones_like(scale)

        def tens(a):
            return torch.as_tensor(np.asarray(a, dtype=np.float64)).to(dtype)

        def pts(c):
            if c is None:
                return None
            t, x0, u = tens(c.t), tens(c.x0), tens(c.u)
            f0 = None
            if self.ansatz is Ansatz.TAYLOR:
                f0 = tens(base_ode(airframe, net.ode)(c.x0, c.u))
            elif self.ansatz is Ansatz.NOMINAL:
                # the nominal flow and its time derivative do not depend on the weights:
                # computed once, in float64
                t64, x64, u64 = (torch.as_tensor(np.asarray(a, dtype=np.float64))
                                 for a in (c.t, c.x0, c.u))
                f0 = tuple(a.to(dtype) for a in nominal_flow(t64, x64, u64, airframe, net.ode))
            return t, x0, u, f0

        def dat(d):
            if d is None:
                return None
            if self.remainder:
                target = remainder_targets(d.x, d.u, d.x_next, T, airframe, self.ansatz,
                                           net.ode)
            else:
                target = d.x_next - d.x
            return tens(d.x), tens(d.u), tens(target)

        self.data_val = data_val
        self.P, self.Pval = pts(colloc), pts(colloc_val)
        self.D, self.Dval = dat(data), dat(data_val)
        # the network inputs of the fused pass (P then D) do not depend on the weights
        self.z_fused = None
        if self.P is not None and self.D is not None:
            nD = self.D[0].shape[0]
            self.z_fused = torch.cat([
                net.features(self.P[0], self.P[1], self.P[2]),
                net.features(torch.full((nD,), T, dtype=dtype), self.D[0], self.D[1])])
        self.f_hat = None
        self._batch = None  # the minibatch :meth:`loss` is on (None: the full batch)
        #: the physics loss's part that no weights change: E sum_j (w_j f_hat_j)^2 under
        #: ``noise = "expected"`` (added to the reported losses, not optimised), else 0
        self.loss_floor = 0.0
        if self.P is not None and cfg.noise == "expected":
            self.loss_floor = float(((self.phys_w.double() * self.noise_std.double()) ** 2).sum())
        self.resample_noise()

    def resample_noise(self) -> None:
        """A new draw of f_hat (``noise`` "epoch" or "fixed"); none without noise or under
        "expected" (its expectation is exact)."""
        if self.P is None or self.cfg.sigma == 0 or self.cfg.noise == "expected":
            self.f_hat = None
            return
        n = self.P[0].shape[0]
        eps = torch.randn(n, 13, generator=self.gen, dtype=torch.float64).to(self.dtype)
        self.f_hat = eps * self.noise_std

    def _phys_terms(self, P, phi, dphi, f_hat) -> torch.Tensor:
        r = physics_residual(phi, dphi, P[2], self.airframe, f_hat, self.net.ode) * self.phys_w
        return (r * r).sum(dim=-1).mean()

    def _data_terms(self, D, n_out) -> torch.Tensor:
        r = (n_out - D[2]) * self.data_w
        return (r * r).sum(dim=-1).mean()

    def physics(self, P, f_hat) -> torch.Tensor:
        t, x0, u, f0 = P
        phi, dphi = self.net.phi_and_dt(t, x0, u, f0=f0)
        return self._phys_terms(P, phi, dphi, f_hat)

    def data(self, D) -> torch.Tensor:
        x, u, target = D
        t = torch.full(x.shape[:1], self.net.T, dtype=self.dtype)
        return self._data_terms(D, self.net.correction(t, x, u))

    def select(self, batch) -> None:
        """Point :meth:`loss` at a minibatch ``batch`` (index tensors ``(rows of P, rows of
        D)``, None for an absent part: :class:`~rampnet.learning.loop.Minibatches` over
        ``(|P|, |D|)``) or back at the full batch (None)."""
        self._batch = batch

    def _batched(self):
        """``(P, D, fused inputs, f_hat)`` of the selected batch (the full ones without)."""
        if self._batch is None:
            return self.P, self.D, self.z_fused, self.f_hat
        iP, iD = self._batch
        P = D = z = f_hat = None
        if self.P is not None:
            t, x0, u, f0 = self.P
            f0 = (None if f0 is None else
                  tuple(a[iP] for a in f0) if isinstance(f0, tuple) else f0[iP])
            P = (t[iP], x0[iP], u[iP], f0)
            f_hat = None if self.f_hat is None else self.f_hat[iP]
        if self.D is not None:
            D = tuple(a[iD] for a in self.D)
        if self.z_fused is not None:
            nP = self.P[0].shape[0]
            z = torch.cat([self.z_fused[:nP][iP], self.z_fused[nP:][iD]])
        return P, D, z, f_hat

    def loss(self) -> tuple[torch.Tensor, float, float]:
        net = self.net
        P, D, z_fused, f_hat = self._batched()
        total = torch.zeros((), dtype=self.dtype)
        lp = ld = float("nan")
        if P is not None and D is not None:
            # one pass: values at P and D, then the tangents at P (one GEMM per layer)
            nP, n = P[0].shape[0], z_fused.shape[0]
            out = net.raw_and_dt_stacked(z_fused, nP)
            rawP, rawD, draw = out[:nP], out[nP:n], out[n:]
            phi, dphi = net.compose_and_dt(P[0], P[1], P[2], net.out_mean + net.out_scale * rawP,
                                           net.out_scale * draw, f0=P[3])
            p = self._phys_terms(P, phi, dphi, f_hat)
            d = self._data_terms(D, net.out_mean + net.out_scale * rawD)
        else:
            p = self.physics(P, f_hat) if P is not None else None
            d = self.data(D) if D is not None else None
        if p is not None:
            total = total + self.cfg.w_physics * p
            lp = float(p.detach()) + self.loss_floor
        if d is not None:
            total = total + self.cfg.w_data * d
            ld = float(d.detach())
        return total, lp, ld

    def val_of_prediction(self, x_next: np.ndarray) -> float:
        """The data validation loss of a prediction ``x_next`` (n_val, 13) of the validation
        transitions' next states, in float64 and in :meth:`val`'s units: mean over the rows of
        ``sum_j ((x_next - x_{k+1})_j c_j)^2`` with ``c_j`` the data weight over T ("nominal",
        "taylor": the residual is a remainder, the one-step error / T) or the data weight
        ("increment"). E.g. the nominal model's ``step`` gives the nominal model's value."""
        d = self.data_val
        c = self.data_w.double().numpy() / (self.net.T if self.remainder else 1.0)
        e = (np.asarray(x_next, dtype=np.float64) - d.x_next) * c
        return float((e * e).sum(axis=1).mean())

    def val_unit(self) -> str:
        """What :meth:`val` measures, in words (the closing line and the summary say it)."""
        if self.Dval is None or not len(self.Dval[0]):
            n = 0 if self.Pval is None else len(self.Pval[0])
            return (f"mean over {n} held-out collocation points of the summed squared physics "
                    "residual, each component over its weight (no data to validate on)")
        n = len(self.Dval[0])
        if self.cfg.residual_scaling == "none":
            return (f"mean over {n} validation transitions of the summed squared one-step error "
                    "of the 13 state components in their own units (m, -, m/s, rad/s)")
        base = "the nominal model's" if self.net.ode is None else "the base model's (the " \
            "identified physics')"
        scale = {Ansatz.NOMINAL: f"the std of {base} one-step error over the training "
                            "transitions",
                 Ansatz.TAYLOR: "the std of the one-step remainder x_{k+1} - x_k - T f over the "
                           "training transitions",
                 Ansatz.INCREMENT: "the std of the nominal increment T f over D and P"
                 }[self.ansatz]
        return (f"mean over {n} validation transitions of sum_j (e_j / s_j)^2: e_j the one-step "
                f"error of state component j, s_j {scale} (floored); 13 would be an error as "
                "large as that spread on every component")

    def val(self) -> float:
        if self.Dval is not None and len(self.Dval[0]):
            with torch.no_grad():
                return float(self.data(self.Dval))
        if self.Pval is not None and len(self.Pval[0]):
            with torch.no_grad():
                return float(self.physics(self.Pval, None))
        return float("nan")


def _sizes(cfg: TrainConfig, dataset: TransitionDataset | None) -> None:
    if cfg.mode != "physics" and dataset is None:
        raise ConfigError("dataset", None, f"a TransitionDataset for mode {cfg.mode!r}")


def train_pinn(config: TrainConfig, airframe: Airframe, dataset: TransitionDataset | None = None,
               *, T: float | None = None, ranges: StateRanges | None = None,
               val_dataset: TransitionDataset | None = None, init_net: PinnNet | None = None,
               callback=None, ode=None) -> TrainResult:
    """Train a PINN flow map over step ``T`` (default: ``dataset.dt``).

    Args:
        config: the settings (see :class:`TrainConfig`, ``TrainConfig.preset("paper")``).
        airframe: the airframe of the nominal ODE in the physics loss.
        dataset: the flight transitions D (not needed in mode "physics").
        T: the step; must equal ``dataset.dt`` when both are given.
        ranges: collocation boxes (default: from the dataset, else a hover envelope).
        val_dataset: explicit validation transitions (default: ``val_fraction`` of D).
        init_net: start from this network (its normalisation is kept; warm start).
        callback: optional ``callback(epoch, record)`` after every epoch.
        ode: the ODE (x, u) -> dx/dt of the flow map's base and of the physics residual
            (default None: the airframe's nominal ODE; ``learning/pinn_id_train.py`` passes
            an identified physics family).
    Returns:
        :class:`TrainResult` with the best validation epoch's weights, in float64.
    """
    cfg = config
    _sizes(cfg, dataset)
    if T is None:
        if dataset is None:
            raise ConfigError("T", None, "the flow-map step in s (no dataset to take dt from)")
        T = dataset.dt
    if not (isinstance(T, (int, float)) and math.isfinite(T) and T > 0):
        raise ConfigError("T", T, "a finite step > 0 s")
    if dataset is not None and not same_step(dataset.dt, T):
        raise ConfigError("T", T, f"the dataset's dt = {dataset.dt} s")
    if init_net is not None and not same_step(init_net.T, T):
        raise ConfigError("init_net.T", init_net.T, f"T = {T} s")
    if dataset is not None and dataset.airframe != airframe:
        raise ConfigError("dataset.airframe", dataset.airframe.name,
                          f"the training airframe {airframe.name!r} with equal parameters")
    dtype = torch.float64 if cfg.dtype == "float64" else torch.float32
    with limit_threads(cfg.threads):
        return _train(cfg, airframe, dataset, float(T), ranges, val_dataset, init_net, dtype,
                      callback, ode)


def _setup(cfg, airframe, dataset, T, ranges, val_dataset, init_net, dtype, ode=None):
    """The network and the :class:`_Problem` of one run (split, collocation, normalisation),
    before any optimiser step; returns ``(net, prob, data, data_val, colloc, colloc_val,
    ranges)``."""
    gen = torch.Generator().manual_seed(cfg.seed)
    # ---- data
    data = data_val = None
    if cfg.mode != "physics":
        if val_dataset is None:
            train_ds, data_val = dataset.split(cfg.val_fraction, cfg.seed)
        else:
            train_ds, data_val = dataset, val_dataset
        if len(data_val) == 0 or len(train_ds) == 0:
            raise ConfigError("TrainConfig.val_fraction", cfg.val_fraction,
                              f"a share of the {len(dataset)} transitions that leaves both a "
                              f"validation and a training split (got {len(data_val)} / "
                              f"{len(train_ds)})")
        data = train_ds.subset(cfg.n_data, cfg.seed)
        check_fit_size(len(data), "dataset", f"the training split of its {len(dataset)} "
                                             "transitions")
        if len(data) < cfg.n_data:
            log.warning("dataset has %d training transitions, fewer than the %d asked for; "
                        "using all of them", len(data), cfg.n_data)
    # ---- collocation points
    colloc = colloc_val = None
    if cfg.mode != "data":
        if ranges is None:
            ranges = (ranges_from_dataset(dataset, cfg.collocation_margin)
                      if dataset is not None else default_ranges(airframe))
        envelope = cfg.envelope()
        colloc = sample_mixture(cfg.n_colloc, T, ranges, envelope, cfg.envelope_fraction,
                                airframe, cfg.seed, cfg.collocation_method)
        if data_val is None:
            n_val = max(1, int(round(cfg.val_fraction * cfg.n_colloc)))
            colloc_val = sample_mixture(n_val, T, ranges, envelope, cfg.envelope_fraction,
                                        airframe, cfg.seed + 7919, cfg.collocation_method)
    # ---- network (normalisation from D u P, in float64, before any cast)
    # remainder targets (x_{k+1} - x_k - T f) / T: D from the data, P from nominal RK4
    ts, xs, us, rs = [], [], [], []
    if data is not None:
        ts.append(np.full(len(data), T))
        xs.append(data.x)
        us.append(data.u)
        rs.append(remainder_targets(data.x, data.u, data.x_next, T, airframe, cfg.ansatz, ode))
    if colloc is not None:
        ts.append(colloc.t)
        xs.append(colloc.x0)
        us.append(colloc.u)
        rs.append(remainder_targets(colloc.x0, colloc.u,
                                    rk4_np(colloc.x0, colloc.u, airframe, T, ode=ode), T,
                                    airframe, cfg.ansatz, ode))
    # "nominal": the remainder over P is only the RK4 truncation (~0); the output scale
    # and the noise unit are the size of what the data add to the nominal flow
    remainders = (rs[0] if (cfg.ansatz is Ansatz.NOMINAL and data is not None)
                  else np.concatenate(rs))
    noise_unit = np.maximum(remainders.std(axis=0), 1e-9)
    if init_net is None:
        torch.manual_seed(cfg.seed)
        net = PinnNet(T, cfg.hidden, cfg.position_input, dtype=torch.float64,
                      ansatz=cfg.ansatz, airframe=airframe)
        net.ode = ode
        x_all, u_all = np.concatenate(xs), np.concatenate(us)
        # "taylor"/"nominal": output statistics of the remainders above; "increment": default
        targets = remainders if cfg.ansatz.has_base else None
        net.fit_normalisation(np.concatenate(ts), x_all, u_all, airframe, targets=targets)
    else:
        net = PinnNet(T, init_net.hidden, init_net.position_input, dtype=torch.float64,
                      ansatz=init_net.ansatz, airframe=airframe)
        net.ode = ode
        net.load_state_dict(init_net.state_dict())
    net = net.to(dtype)
    prob = _Problem(net, airframe, cfg, dtype, colloc, colloc_val, data, data_val, gen,
                    noise_unit)
    return net, prob, data, data_val, colloc, colloc_val, ranges


def build_problem(cfg: TrainConfig, airframe: Airframe, dataset: TransitionDataset,
                  dtype=None, ode=None) -> "_Problem":
    """The loss of a run of ``cfg`` on ``dataset`` at its initial weights (benchmarks, tests)."""
    if dtype is None:
        dtype = torch.float64 if cfg.dtype == "float64" else torch.float32
    return _setup(cfg, airframe, dataset, float(dataset.dt), None, None, None, dtype, ode)[1]


def _train(cfg, airframe, dataset, T, ranges, val_dataset, init_net, dtype, callback,
           ode=None):
    t_start = time.perf_counter()
    net, prob, data, data_val, colloc, colloc_val, ranges = _setup(
        cfg, airframe, dataset, T, ranges, val_dataset, init_net, dtype, ode)
    params = [p for p in net.parameters()]

    def evaluate():
        loss, lp, ld = prob.loss()
        return loss, (lp, ld)

    closure = CachedClosure(params, evaluate)  # aux: the (physics, data) loss terms
    closure.aux = (float("nan"), float("nan"))

    best = BestWeights(net, cfg.min_delta)
    batches = minibatches_of(cfg, prob)
    if batches is not None:
        log.info("minibatch Adam: %d batch(es) per epoch of ~%d rows (|P| + |D| = %d)",
                 batches.n_batches, math.ceil(sum(batches.sizes) / batches.n_batches),
                 sum(batches.sizes))
    stages = []
    if cfg.adam_epochs:
        stages.append(Stage("adam", cfg.adam_epochs, torch.optim.Adam(params, lr=cfg.adam_lr),
                            batches, prob.select))
    if cfg.max_epochs:
        adam = cfg.optimizer == "adam"
        stages.append(Stage(cfg.optimizer, cfg.max_epochs,
                            make_optimizer(cfg.optimizer, params, cfg.lr, cfg.history_size,
                                           cfg.max_eval),
                            batches if adam else None, prob.select if adam else None))

    def before_epoch(epoch):
        if cfg.noise == "epoch" and epoch > 0 and prob.f_hat is not None:
            prob.resample_noise()
            closure.clear()

    def report(loss):
        # the expectation's constant added to the optimised loss; the terms of the last point
        return (loss + cfg.w_physics * prob.loss_floor, *closure.aux)

    end = run_epochs(stages, closure, val=prob.val, best=best, patience=cfg.patience,
                     budget_s=cfg.time_budget_s, t_start=t_start,
                     terms=(("loss", "L"), ("physics", "Lp"), ("data", "Ld")), report=report,
                     before_epoch=before_epoch, callback=callback,
                     bar=progress_bar(cfg.progress, cfg.adam_epochs + cfg.max_epochs, "PINN"))
    history, stopped, epoch = end.history, end.stopped, end.epochs
    best.restore()
    net = net.to(torch.float64)
    val_nominal = None
    if data_val is not None:
        # the nominal model imports casadi: paid only by the code that steps it
        from rampnet.models.nominal import NominalModel

        val_nominal = prob.val_of_prediction(NominalModel(airframe, T).step(data_val.x,
                                                                            data_val.u))
    n_val = (len(data_val) if data_val is not None else
             (len(colloc_val) if colloc_val is not None else 0))
    return TrainResult(
        net=net, config=cfg, history=history, best_epoch=best.epoch, best_val=best.val,
        stopped_reason=stopped, epochs_run=epoch, wall_s=time.perf_counter() - t_start,
        n_data=0 if data is None else len(data), n_colloc=0 if colloc is None else len(colloc),
        data_sha256=None if dataset is None else dataset.sha256, ranges=ranges,
        loss_evals=closure.evals, n_val=n_val, val_nominal=val_nominal,
        val_unit=prob.val_unit(), extra={"val_n": n_val, "signal": end.signum,
                                         **minibatch_record(cfg, batches)})


def minibatches_of(cfg: TrainConfig, prob: "_Problem") -> Minibatches | None:
    """The :class:`~rampnet.learning.loop.Minibatches` over (|P|, |D|) of ``cfg.batch_size``
    (None: full batch, ``batch_size`` 0); seeded by ``cfg.seed`` (a generator of its own)."""
    if not cfg.batch_size:
        return None
    sizes = tuple(0 if a is None else int(a[0].shape[0]) for a in (prob.P, prob.D))
    return Minibatches(sizes, cfg.batch_size, cfg.seed + MINIBATCH_SEED)


def minibatch_record(cfg: TrainConfig, batches: Minibatches | None) -> dict:
    """What the training record says of minibatches: ``{}`` for full batch (the record of
    every full-batch training as before), else ``{"batch_size", "n_batches"}`` (n_batches 1:
    the batch held every row, the full batch)."""
    if batches is None:
        return {}
    return {"batch_size": int(cfg.batch_size), "n_batches": int(batches.n_batches)}


def untrained_pinn(airframe: Airframe, dt: float = 0.05, seed: int = 0,
                   output_scale: float = 0.01, config: TrainConfig | None = None):
    """A RAMP-Net model of ``config``'s layout (default: the trainer's) with torch's seeded
    initial weights, its output layer scaled by ``output_scale`` (near the nominal model): a
    stand-in for timing the MPC and for tests, never a trained model."""
    cfg = TrainConfig() if config is None else config
    torch.manual_seed(seed)
    net = PinnNet(dt, cfg.hidden, cfg.position_input, ansatz=cfg.ansatz, airframe=airframe)
    with torch.no_grad():
        net.linears[-1].weight.mul_(output_scale)
    return PinnModel(net, airframe, dt)


def quick_config(**overrides) -> TrainConfig:
    return TrainConfig.preset("quick", **overrides)


def pinn_trained(kind: str, cfg: TrainConfig, data: TransitionDataset, result: TrainResult,
                 model, out: Path, line_extra: str = "") -> Trained:
    """The saved, judged :class:`~rampnet.learning.trained.Trained` of a PINN-network training
    (paper or identified): its curves by loss term and its closing loss phrase."""
    h = result.history
    curves = {"total": h["loss"], "physics": h["physics"], "data": h["data"], "val": h["val"]}
    final = (f"final loss {h['loss'][-1]:.3e} (physics {h['physics'][-1]:.3e}, "
             f"data {h['data'][-1]:.3e})" if h["loss"] else "no epochs")
    return epochs_trained(kind, cfg, data, result, model, out, curves, final, line_extra)


def train_to_file(cfg: TrainConfig, data: TransitionDataset, airframe: Airframe, out: Path
                  ) -> Trained:
    """Train RAMP-Net with ``cfg`` on ``data`` for ``airframe`` and save it to ``out``
    (the methods table's trainer of kind "pinn"; :func:`rampnet.registry.train`)."""
    # a run that reads nothing of D but its step is recorded as trained on no dataset
    result = train_pinn(cfg, airframe, data if cfg.reads_data else None, T=data.dt)
    return pinn_trained("pinn", cfg, data, result, PinnModel.from_training(result, airframe),
                        out)


__all__ = ["TrainConfig", "TrainResult", "PRESETS", "train_pinn", "quick_config", "train_to_file",
           "pinn_trained"]
