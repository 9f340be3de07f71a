"""GP-MPC baseline (Torrente, Kaufmann, Foehn & Scaramuzza, RA-L 2021; uzh-rpg/data_driven_mpc).

Model: the nominal ODE plus a body-frame acceleration residual from three independent 1-D
Gaussian processes, GP_j: v_b,j -> a_b,j (j = x, y, z), each mapping one body-frame velocity
component to the residual acceleration on the same body axis:

    dv/dt = f_nom,v(x, u) + R(q) [mu_x(v_b,x), mu_y(v_b,y), mu_z(v_b,z)],   v_b = R(q)^T v

and RK4 over the MPC step T (:class:`OdeModel`), exactly as the nominal model.

Training targets (from the transition dataset D over T): the residual
``a_res = (v_{k+1} - v_nominal_RK4(x_k, u_k)) / T`` rotated into the body frame with the
attitude at k, against ``v_b = R(q_k)^T v_k``.

Support points (their "histogram" selection, ~20 per GP): the velocity range of D on each
axis (0.5 - 99.5 % quantiles) is cut into ``n_points`` equal bins; in each non-empty bin the
``per_bin`` samples nearest the bin centre are taken and averaged (velocity and residual) into
one support point. ``per_bin = 1`` is the authors' rule (one recorded sample per bin); the
default 10 averages the nearest ten because the paper's plant adds 1 N std of thrust noise per
rotor, which makes a single 0.05 s residual mostly noise (std ~0.5 m/s^2 against a drag
residual of ~0.3 m/s^2 at 1 m/s); see docs/deviations.md.

Hyper-parameters: ``ConstantKernel * RBF + WhiteKernel`` (squared exponential plus white
noise), fitted by scikit-learn's ``GaussianProcessRegressor`` (marginal likelihood, L-BFGS-B,
``n_restarts`` restarts, seeded) with ``normalize_y=True`` (a constant prior mean equal to the
data mean, which carries the efficiency / mean-wind offsets).

In the MPC the posterior mean is an exact CasADi expression,
``mu(v) = y_mean + sum_i c_i exp(-(v - v_i)^2 / (2 l^2))`` with ``c_i = y_std sigma_f^2 alpha_i``
(equal to ``GaussianProcessRegressor.predict`` to round-off), so acados compiles it
(``casadi_step()``) and ``linearize`` comes from CasADi ``map``. The variance is not used
(Torrente et al. use the mean only in the MPC).

Files: safetensors + JSON header (:mod:`rampnet.safefile`, format
``rampnet.gp/1``) with the support points, ``alpha``, and the hyper-parameters.
The fitting (support points, scikit-learn) is in :mod:`rampnet.learning.gp_fit`.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from rampnet.errors import ConfigError, ModelFileError
from rampnet.models.nominal import OdeModel
from rampnet.quadrotor.dynamics import (
    _is_casadi,
    _is_torch,
    nominal_ode,
    split,
    stack,
)
from rampnet.quadrotor.params import Airframe
from rampnet.quadrotor.quaternion import quat_rotate, quat_rotate_inverse
from rampnet.safefile import load_model_file, save_model_file

GP_FORMAT = "rampnet.gp/1"
AXES = ("x", "y", "z")


def _exp(a: Any) -> Any:
    if _is_casadi(a):
        return ca.exp(a)
    if _is_torch(a):
        import torch

        return torch.exp(a)
    return np.exp(a)


@dataclass
class Gp1d:
    """Posterior mean of one 1-D GP with an SE kernel: the numbers the MPC needs."""

    support: np.ndarray   # (n,) velocities v_i, m/s
    alpha: np.ndarray     # (n,) (K + s_n^2 I)^-1 (y - y_mean) / y_std
    sigma_f2: float       # signal variance (of the normalised targets)
    length: float         # length scale, m/s
    noise: float          # white-noise variance (of the normalised targets)
    y_mean: float         # m/s^2
    y_std: float          # m/s^2

    @classmethod
    def from_sklearn(cls, gp) -> "Gp1d":
        k = gp.kernel_
        return cls(support=np.asarray(gp.X_train_[:, 0], dtype=np.float64).copy(),
                   alpha=np.asarray(gp.alpha_, dtype=np.float64).reshape(-1).copy(),
                   sigma_f2=float(k.k1.k1.constant_value), length=float(k.k1.k2.length_scale),
                   noise=float(k.k2.noise_level),
                   y_mean=float(np.asarray(gp._y_train_mean).reshape(-1)[0]),
                   y_std=float(np.asarray(gp._y_train_std).reshape(-1)[0]))

    @property
    def coef(self) -> np.ndarray:
        return self.y_std * self.sigma_f2 * self.alpha

    def constants(self) -> dict[str, np.ndarray]:
        """What the mean needs: coefficients, support points, 1/(2 l^2) and the prior mean."""
        return {"coef": self.coef, "support": self.support,
                "inv": np.array([1.0 / (2.0 * self.length ** 2)]), "y_mean": np.array([self.y_mean])}

    def mean(self, v: Any, constants: dict | None = None) -> Any:
        """Posterior mean at v: NumPy/torch array (any shape) or a CasADi scalar.

        ``constants`` replaces :meth:`constants` (CasADi symbols for a parametric expression).
        """
        c, s, inv = self.coef, self.support, 1.0 / (2.0 * self.length ** 2)
        if _is_casadi(v):
            k = constants or {n: ca.DM(a) for n, a in self.constants().items()}
            d = v - k["support"]
            return k["y_mean"] + ca.dot(k["coef"], _exp(-(d * d) * k["inv"]))
        if _is_torch(v):
            import torch

            d = v[..., None] - torch.as_tensor(s)
            return self.y_mean + (torch.exp(-(d * d) * inv) * torch.as_tensor(c)).sum(-1)
        d = np.asarray(v)[..., None] - s
        return self.y_mean + np.exp(-(d * d) * inv) @ c

    def to_arrays(self, prefix: str) -> dict:
        return {f"{prefix}.support": self.support, f"{prefix}.alpha": self.alpha,
                f"{prefix}.hyper": np.array([self.sigma_f2, self.length, self.noise,
                                             self.y_mean, self.y_std])}

    @classmethod
    def from_arrays(cls, arrays: dict, prefix: str) -> "Gp1d":
        s, a, h = (np.asarray(arrays[f"{prefix}.{k}"], dtype=np.float64)
                   for k in ("support", "alpha", "hyper"))
        if s.ndim != 1 or a.shape != s.shape or h.shape != (5,) or not (
                np.isfinite(s).all() and np.isfinite(a).all() and np.isfinite(h).all()):
            raise ConfigError(f"GP {prefix}", (s.shape, a.shape, h.shape),
                              "support (n,), alpha (n,), hyper (5,), finite")
        if not (h[0] > 0 and h[1] > 0 and h[2] >= 0 and h[4] > 0):
            raise ConfigError(f"GP {prefix}.hyper", h.tolist(), "sigma_f2, length, y_std > 0")
        return cls(s, a, *map(float, h))


class GpModel(OdeModel):
    """x+ = RK4 over dt of the nominal ODE plus the GP body-frame acceleration residual."""

    name = "gp"

    def __init__(self, airframe: Airframe, dt: float, gps: list[Gp1d], substeps: int = 1,
                 header: dict | None = None) -> None:
        super().__init__(airframe, dt, substeps)
        if len(gps) != 3:
            raise ConfigError("gps", len(gps), "three 1-D GPs (body x, y, z)")
        self.gps = list(gps)
        self.header = header or {}

    def residual_world(self, x: Any) -> list:
        """World-frame residual acceleration components (3) at states x."""
        xs = split(x, 13)
        q, v = xs[3:7], xs[7:10]
        vb = quat_rotate_inverse(q, v)
        ab = []
        for j, gp in enumerate(self.gps):
            consts = ({n: self.param(f"gp{j}.{n}", vb[j]) for n in gp.constants()}
                      if _is_casadi(vb[j]) else None)
            ab.append(gp.mean(vb[j], consts))
        return quat_rotate(q, ab)

    def parameters(self) -> dict[str, np.ndarray]:
        """Every GP's constants: compiled solvers take them as parameters (one build per size)."""
        return {f"gp{j}.{n}": a for j, gp in enumerate(self.gps)
                for n, a in gp.constants().items()}

    def ode(self, x: Any, u: Any) -> Any:
        f = nominal_ode(x, u, self.airframe)
        fs = split(f, 13)
        a = self.residual_world(x)
        for j in range(3):
            fs[7 + j] = fs[7 + j] + a[j]
        return stack(fs, f)

    # ------------------------------------------------------------------ files
    def save(self, path: str | os.PathLike) -> os.PathLike:
        arrays: dict = {}
        for axis, gp in zip(AXES, self.gps):
            arrays.update(gp.to_arrays(axis))
        model = {"kind": "gp", "kernel": "ConstantKernel*RBF+WhiteKernel", "normalize_y": True,
                 "inputs": "body velocity (one axis each)", "outputs": "body acceleration "
                 "residual (same axis)", "substeps": self.substeps, "integrator": "rk4",
                 "hyper_order": ["sigma_f2", "length", "noise", "y_mean", "y_std"],
                 "hyper": {a: {"sigma_f2": g.sigma_f2, "length": g.length, "noise": g.noise,
                               "y_mean": g.y_mean, "y_std": g.y_std, "n": len(g.support)}
                           for a, g in zip(AXES, self.gps)}}
        return save_model_file(path, GP_FORMAT, arrays, self.airframe, self.dt, model,
                               training=self.header.get("training"),
                               data_sha256=self.header.get("data_sha256"))

    @classmethod
    def load(cls, path: str | os.PathLike, airframe: Airframe, dt: float) -> "GpModel":
        arrays, header = load_model_file(path, GP_FORMAT, airframe=airframe, T=dt)
        try:
            gps = [Gp1d.from_arrays(arrays, a) for a in AXES]
            return cls(airframe, dt, gps, substeps=int(header["model"].get("substeps", 1)),
                       header=header)
        except (ConfigError, KeyError) as exc:
            raise ModelFileError(f"model file {path}: not a valid GP model ({exc})") from None

    def describe(self) -> dict:
        return {**super().describe(),
                "gp": {a: {"n": len(g.support), "length": g.length} for a, g in
                       zip(AXES, self.gps)}, "data_sha256": self.header.get("data_sha256")}


__all__ = ["Gp1d", "GpModel", "GP_FORMAT"]
