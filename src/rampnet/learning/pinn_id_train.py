"""Training RAMP-Net with identified physics (``ramp-net-id``): theta of the physics family
(:mod:`rampnet.quadrotor.idphysics`) from the data, then the paper's PINN training against
that family.

Two stages, one run:

1. **Identification** (:func:`identify_physics`): theta minimises the one-step prediction
   error of the family's base flow map alone, ``x_{k+1} - RK4_T^theta(x_k, u_k)``, over the
   PINN's training transitions (each state component divided by the std of the nominal
   model's one-step error, as the PINN's data loss is), plus a ridge ``id_prior *
   sum(((theta - theta_nom) / range)^2)`` toward nominal. Bounded nonlinear least squares
   (``scipy.optimize.least_squares``, trust-region reflective, inside :data:`BOUNDS
   <rampnet.quadrotor.idphysics.BOUNDS>`), exact Jacobian from CasADi, started at nominal.
   The efficiencies are fitted with mean 1 (the gauge; e_3 = 4 - e_0 - e_1 - e_2).
2. **The PINN** (:func:`rampnet.learning.pinn_train.train_pinn` with ``ode=`` the family at
   theta): its base and its physics residual are the identified physics; the network
   learns what the family does not explain.

Why theta is not trained jointly with the network inside the PINN loss: there it is not
identified. The physics residual of the "nominal" ansatz vanishes for any theta (the base
solves its own ODE to O(t^4)) and the data loss is met by any theta, the network absorbing
the difference; theta would drift wherever the optimiser's path takes it. The base-alone
fit is identified (15 parameters against ~30 000 residuals; the network has no part in it),
and with no data (mode "physics") there is nothing to fit: theta stays nominal *exactly*
and the model is the paper's RAMP-Net. Safe fallback: where the identified base predicts
the held-out split worse than the nominal one, theta is set back to nominal (said in the log
and in the summary's ``identification.fallback``).
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from rampnet.errors import ConfigError
from rampnet.integrators import rk4
from rampnet.learning.dataset import TransitionDataset
from rampnet.learning.pinn_train import TrainResult, pinn_trained, train_pinn
# the settings live in a light module (read by --help without torch); re-exported here
from rampnet.learning.train_configs import PINN_ID_PRESETS as PRESETS
from rampnet.learning.train_configs import IdTrainConfig
from rampnet.learning.trained import Trained, percent
from rampnet.models.pinn_id import IdPinnModel, family
from rampnet.models.pinn_net import NOMINAL_SUBSTEPS
from rampnet.quadrotor.dynamics import NX
from rampnet.quadrotor.idphysics import (NOMINAL_THETA, NTHETA, THETA_NAMES, PhysicsParams,
                                         family_ode, theta_bounds)
from rampnet.quadrotor.params import Airframe

log = logging.getLogger(__name__)

@dataclass(kw_only=True)
class IdTrainResult(TrainResult):
    """A PINN training over identified physics: theta and how it was found."""

    physics: PhysicsParams
    identification: dict

    def summary(self) -> dict:
        return {**super().summary(), "physics": self.physics.to_dict(),
                "identification": self.identification}


# ------------------------------------------------------------------ identification
def _weights(data: TransitionDataset, airframe: Airframe) -> np.ndarray:
    """1 / std over ``data`` of the nominal base's one-step error per state component (13,)."""
    nominal = family(airframe, PhysicsParams())
    err = data.x_next - rk4(nominal, data.x, data.u, data.dt, NOMINAL_SUBSTEPS)
    std = err.std(axis=0)
    return 1.0 / np.maximum(std, 1e-9 + 1e-6 * float(std.max()))


def _gauge():
    """theta = M p + c: the 14 free parameters p (e_3 = 4 - e_0 - e_1 - e_2)."""
    M = np.zeros((NTHETA, NTHETA - 1))
    c = np.zeros(NTHETA)
    M[:4, :4] = np.eye(4)
    M[4, 1:4] = -1.0
    c[4] = 4.0
    M[5:, 4:] = np.eye(NTHETA - 5)
    return M, c


def _residual_function(airframe: Airframe, T: float, substeps: int):
    """CasADi (theta (15), x (13), u (4), x_next (13)) -> (x_next - RK4^theta, its Jacobian
    in theta (13, 15))."""
    import casadi as ca

    th, x, u, xn = (ca.SX.sym(n, k) for n, k in (("th", NTHETA), ("x", NX), ("u", 4),
                                                 ("xn", NX)))
    r = xn - rk4(lambda xx, uu: family_ode(xx, uu, airframe, th), x, u, T, substeps)
    return ca.Function("id_res", [th, x, u, xn], [r, ca.jacobian(r, th)])


def identify_physics(data: TransitionDataset, airframe: Airframe, *, prior: float = 1e-3,
                     max_evals: int = 100, substeps: int = NOMINAL_SUBSTEPS,
                     val: TransitionDataset | None = None) -> tuple[PhysicsParams, dict]:
    """theta of the family that best predicts ``data``'s transitions with its base alone.

    Returns ``(physics, info)``: ``info`` has the normalised one-step error (mean over rows of
    the summed squares, :func:`_weights` units) of the nominal and the identified base on
    ``data`` and, when given, on ``val``, the evaluations, the wall time and ``fallback``
    (True: the identified base predicted ``val`` worse than nominal; theta set to nominal).
    """
    from scipy.optimize import least_squares

    if len(data) < 1:
        raise ConfigError("dataset", len(data), "at least 1 transition to identify from")
    t0 = time.perf_counter()
    T, n = float(data.dt), len(data)
    w = _weights(data, airframe)
    lo, hi = theta_bounds(airframe)
    span = hi - lo
    M, c = _gauge()
    fmap = _residual_function(airframe, T, substeps).map(n, "thread", 1)
    X, U, XN = data.x.T, data.u.T, data.x_next.T
    root = math.sqrt(prior)
    scale = w[:, None] / math.sqrt(n)

    def theta_of(p):
        return M @ p + c

    def fun_jac(p):
        th = theta_of(p)
        r, J = fmap(th, X, U, XN)
        r = np.asarray(r) * scale                                  # (13, n)
        # mapped: (13, 15 n), point k's Jacobian in columns 15 k .. 15 k + 14
        J = np.asarray(J).reshape(NX, n, NTHETA) * scale[:, :, None]  # (13, n, 15)
        res = np.concatenate([r.reshape(-1), root * (th - NOMINAL_THETA) / span])
        jac = np.concatenate([J.reshape(-1, NTHETA), np.diag(root / span)]) @ M
        return res, jac

    cache: dict = {}

    def fun(p):
        cache["p"], (cache["r"], cache["j"]) = p.copy(), fun_jac(p)
        return cache["r"]

    def jac(p):
        if "p" not in cache or not np.array_equal(cache["p"], p):
            fun(p)
        return cache["j"]

    p0 = NOMINAL_THETA[[0, 1, 2, 3, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14]]
    plo = np.r_[lo[:4], lo[5:]]
    phi = np.r_[hi[:4], hi[5:]]
    sol = least_squares(fun, p0, jac=jac, bounds=(plo, phi), method="trf", x_scale="jac",
                        max_nfev=max_evals)
    theta = np.clip(theta_of(sol.x), lo, hi)
    physics = PhysicsParams.from_vector(theta)

    def err(ds, th):
        rr = ds.x_next - rk4(family(airframe, PhysicsParams.from_vector(th)), ds.x, ds.u,
                             ds.dt, substeps)
        return float(((rr * w) ** 2).sum(axis=1).mean())

    info = {"evals": int(sol.nfev), "status": int(sol.status), "rows": n,
            "train_error_nominal": err(data, NOMINAL_THETA), "train_error": err(data, theta),
            "fallback": False}
    if val is not None and len(val):
        info["val_error_nominal"] = err(val, NOMINAL_THETA)
        info["val_error"] = err(val, theta)
        if not info["val_error"] <= info["val_error_nominal"]:
            log.warning("identified physics predicts the validation split worse than nominal "
                        "(%.4g > %.4g): theta set back to nominal", info["val_error"],
                        info["val_error_nominal"])
            info["fallback"] = True
            physics = PhysicsParams()
    info["wall_s"] = time.perf_counter() - t0
    return physics, info


# ------------------------------------------------------------------ the run
def train_pinn_id(config: IdTrainConfig, airframe: Airframe,
                  dataset: TransitionDataset | None = None, *, T: float | None = None,
                  **kwargs) -> IdTrainResult:
    """Identify theta on the PINN's training split of ``dataset`` (skipped in mode
    "physics" or with ``identify=False``: nominal theta), then train the PINN over the
    family at theta (:func:`~rampnet.learning.pinn_train.train_pinn`; ``kwargs`` go there).
    """
    if not isinstance(config, IdTrainConfig):
        raise ConfigError("config", type(config).__name__, "an IdTrainConfig")
    t0 = time.perf_counter()
    physics, info = PhysicsParams(), {"skipped": True}
    if config.identify and config.mode != "physics" and dataset is not None:
        train_ds, val_ds = dataset.split(config.val_fraction, config.seed)
        fit = train_ds.subset(config.n_data, config.seed)  # the rows the PINN fits
        physics, info = identify_physics(fit, airframe, prior=config.id_prior,
                                         max_evals=config.id_max_evals,
                                         substeps=config.id_substeps, val=val_ds)
        log.info("identified physics in %.1f s: %s", info["wall_s"], physics.table())
    result = train_pinn(config, airframe, dataset, T=T, ode=family(airframe, physics),
                        **kwargs)
    base = {f.name: getattr(result, f.name) for f in fields(result)}
    base["wall_s"] = time.perf_counter() - t0
    return IdTrainResult(**base, physics=physics, identification=info)


def train_to_file(cfg: IdTrainConfig, data: TransitionDataset, airframe: Airframe, out: Path
                  ) -> Trained:
    """Identify theta, train RAMP-Net over it with ``cfg`` on ``data`` for ``airframe`` and
    save it to ``out`` (the methods table's trainer of kind "pinn-id"); the summary carries
    the identified physics (``physics``, flat ``theta_NAME``, ``identification_fallback``)."""
    result = train_pinn_id(cfg, airframe, data if cfg.reads_data else None, T=data.dt)
    model = IdPinnModel.from_training(result, airframe)
    ident = result.identification
    base = ""
    if "val_error" in ident:  # the identified base alone against nominal, on validation
        base = (f"; its base alone: one-step val error {ident['val_error']:.3e} (nominal "
                f"{ident['val_error_nominal']:.3e}, "
                f"{percent(ident['val_error'], ident['val_error_nominal'])} of nominal; "
                "mean over the validation transitions of sum_j (e_j / s_j)^2, s_j the std of "
                "the nominal model's one-step error over the fitted transitions)")
    trained = pinn_trained("pinn-id", cfg, data, result, model, out,
                           f"; identified physics: {result.physics.table()}"
                           + (" (fallback to nominal)" if ident.get("fallback") else "")
                           + base)
    trained.summary["physics"] = result.physics.to_dict()
    trained.summary["identification"] = result.identification
    # flat numbers too: a sweep's results row keeps the scalars of a summary
    trained.summary.update({f"theta_{n}": float(v) for n, v in
                            zip(THETA_NAMES, result.physics.vector())})
    trained.summary["identification_fallback"] = bool(result.identification.get("fallback"))
    return trained


__all__ = ["IdTrainConfig", "IdTrainResult", "PRESETS", "identify_physics", "train_pinn_id",
           "train_to_file"]
