"""KNODE-MPC baseline (Chee, Jiahao & Hsieh, RA-L 2022): knowledge-based neural ODE.

Hybrid ODE ``x' = f_nom(x, u) + g(x, u)``: the nominal Eq. (8) plus a small MLP residual,
integrated by one RK4 step over the MPC step T (as the nominal model is), in training and in
the MPC alike.

The residual network ``g`` (one hidden layer, tanh, as the authors' code, github.com/TomZC/
KNODE-MPC; the hybrid model of its successor TomJZ/Online-KNODE-MPC is
``Linear(17, 64) - Tanh - Linear(64, 13)``; we keep the width 64):
  * inputs (14): ``q, v, w, u`` normalised by the mean/std of the training data. The position
    is left out: every disturbance of the plant (drag on the air-relative velocity, motor
    efficiency, mean wind) is translation invariant, and a position input only lets the net
    memorise where the training circles were (it extrapolates badly off them);
  * outputs (6): the world-frame acceleration residual (added to dv/dt) and the body angular
    acceleration residual (added to dw/dt), each scaled by a per-component output scale. The
    kinematic rows ``p' = v`` and ``q' = q (x) w / 2`` are identities, not models: no
    disturbance acts on them, so a residual there can only add error (the authors' net outputs
    all 13; we deviate, see docs/deviations.md).
The last layer starts at zero weights (and a bias equal to the mean residual of the data), so
an untrained KNODE is the nominal model plus a constant.

In the MPC the model enters as per-stage affine models (``solver_form = "affine"``):
``linearize`` propagates the forward sensitivities of the RK4 step through its four stages,
batched over the N stages, with the nominal ODE's exact Jacobian (a buffered CasADi map) and
the network's analytic one, ``W2 diag(1 - tanh^2) W1``, as one small GEMM: the same values
and Jacobians as differentiating the RK4 map (tested against the CasADi expression), at ~2 %
of the cost of evaluating that CasADi map. Compiled into acados instead
(``casadi_step_parametric()``, the MLP with its weights as runtime parameters), the generated
step Jacobian is ~112k instructions per stage (the forward sensitivities of RK4 through the
MLP, 4 evaluations with 17 directions each) and the MPC step several times slower (docs/performance.md); set
``solver_form = "compiled"`` on a model to take that path. ``step`` runs the same ODE in
NumPy; ``step_torch`` in torch (training, tests).

Training: :mod:`rampnet.learning.knode_train`. Files: safetensors + JSON header
(:mod:`rampnet.safefile`, format ``rampnet.knode/1``).
"""
from __future__ import annotations

import os
from functools import cached_property
from typing import Any

import casadi as ca
import numpy as np

from rampnet.errors import ConfigError, ModelFileError, ShapeError
from rampnet.integrators import rk4
from rampnet.models.base import Linearization, check_state_input
from rampnet.models.defaults import KNODE_WIDTH
from rampnet.models.nominal import OdeModel
from rampnet.models.stage_map import StageMap
from rampnet.quadrotor.dynamics import NU, NX, _is_casadi, _is_torch, nominal_ode
from rampnet.quadrotor.params import Airframe
from rampnet.safefile import load_model_file, save_model_file

KNODE_FORMAT = "rampnet.knode/1"
N_IN = NX - 3 + NU  # q, v, w, u
N_OUT = 6           # dv (world), dw (body)
DEFAULT_WIDTH = KNODE_WIDTH
WEIGHT_NAMES = ("W1", "b1", "W2", "b2", "in_mean", "in_std", "out_scale")


def _check_weights(w: dict) -> dict:
    w = {k: np.asarray(w[k], dtype=np.float64) for k in WEIGHT_NAMES}
    h = w["W1"].shape[0]
    want = {"W1": (h, N_IN), "b1": (h,), "W2": (N_OUT, h), "b2": (N_OUT,), "in_mean": (N_IN,),
            "in_std": (N_IN,), "out_scale": (N_OUT,)}
    for k, shape in want.items():
        if w[k].shape != shape:
            raise ConfigError(f"KNODE weights {k}", w[k].shape, f"shape {shape}")
        if not np.isfinite(w[k]).all():
            raise ConfigError(f"KNODE weights {k}", "non-finite values", "finite numbers")
    if (w["in_std"] <= 0).any():
        raise ConfigError("KNODE weights in_std", w["in_std"], "positive numbers")
    return w


def zero_weights(width: int = DEFAULT_WIDTH, seed: int = 0) -> dict:
    """Weights of a residual g = 0 (random first layer, zero last layer), unit normalisation."""
    rng = np.random.default_rng(seed)
    return {"W1": rng.normal(0, 1 / np.sqrt(N_IN), (width, N_IN)), "b1": np.zeros(width),
            "W2": np.zeros((N_OUT, width)), "b2": np.zeros(N_OUT), "in_mean": np.zeros(N_IN),
            "in_std": np.ones(N_IN), "out_scale": np.ones(N_OUT)}


def network_inputs(x: Any, u: Any) -> Any:
    """The 14 network inputs (q, v, w, u) of NumPy/torch (..., 13), (..., 4) arrays."""
    if _is_torch(x):
        import torch

        lead = torch.broadcast_shapes(x.shape[:-1], u.shape[:-1])
        return torch.cat([x[..., 3:].expand(*lead, NX - 3), u.expand(*lead, NU)], dim=-1)
    x, u = np.asarray(x), np.asarray(u)
    lead = np.broadcast_shapes(x.shape[:-1], u.shape[:-1])
    return np.concatenate([np.broadcast_to(x[..., 3:], lead + (NX - 3,)),
                           np.broadcast_to(u, lead + (NU,))], axis=-1)


class KnodeModel(OdeModel):
    """x+ = RK4 over dt of ``nominal_ode + g`` with the trained residual MLP ``g``.

    Args:
        weights: dict with ``W1`` (H, 14), ``b1`` (H,), ``W2`` (6, H), ``b2`` (6,), ``in_mean``,
            ``in_std`` (14,), ``out_scale`` (6,): ``g = out_scale * (W2 tanh(W1 (z - mean) / std
            + b1) + b2)``, placed on the rows dv/dt (world) and dw/dt (body).
        header: provenance (training config and summary) kept for :meth:`save`.
    """

    name = "knode"
    solver_form = "affine"

    def __init__(self, airframe: Airframe, dt: float, weights: dict, substeps: int = 1,
                 header: dict | None = None) -> None:
        super().__init__(airframe, dt, substeps)
        self.weights = _check_weights(weights)
        self.header = header or {}
        w = self.weights
        # normalisation and output scale folded into the layers (NumPy and CasADi paths)
        self._W1 = w["W1"] / w["in_std"][None, :]
        self._b1 = w["b1"] - self._W1 @ w["in_mean"]
        self._W2 = w["out_scale"][:, None] * w["W2"]
        self._b2 = w["out_scale"] * w["b2"]
        self._W1x_t = np.ascontiguousarray(self._W1[:, :NX - 3].T)  # (10, H): q, v, w
        self._W1u_t = np.ascontiguousarray(self._W1[:, NX - 3:].T)  # (4, H): u
        self._W2W1 = np.einsum("ih,hj->hij", self._W2, self._W1).reshape(self.width, -1)

    def parameters(self) -> dict[str, np.ndarray]:
        """The folded layers: compiled solvers take them as parameters (one build per width)."""
        return {"W1": self._W1, "b1": self._b1, "W2": self._W2, "b2": self._b2}

    @property
    def width(self) -> int:
        return int(self.weights["W1"].shape[0])

    # ------------------------------------------------------------------ the ODE
    def residual(self, x: Any, u: Any) -> Any:
        """g(x, u): (..., 6) for NumPy, (6, 1) for CasADi."""
        if _is_casadi(x) or _is_casadi(u):
            z = ca.vertcat(x[3:NX], u)
            W1, b1, W2, b2 = (self.param(k, z) for k in ("W1", "b1", "W2", "b2"))
            return ca.mtimes(W2, ca.tanh(ca.mtimes(W1, z) + b1)) + b2
        if _is_torch(x):
            return self.torch_residual(x, u)
        z = network_inputs(x, u)
        return np.tanh(z @ self._W1.T + self._b1) @ self._W2.T + self._b2

    def last_features(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The residual network's hidden activations (n, H) at (n, 13), (n, 4)."""
        return np.tanh(x[:, 3:] @ self._W1x_t + u @ self._W1u_t + self._b1)

    def ode(self, x: Any, u: Any) -> Any:
        f = nominal_ode(x, u, self.airframe)
        g = self.residual(x, u)
        # the residual acts on the rows dv/dt (7:10) and dw/dt (10:13) only
        if _is_casadi(f):
            return f + ca.vertcat(ca.DM.zeros(7, 1), g)
        if _is_torch(f):
            import torch

            return f + torch.cat([torch.zeros(g.shape[:-1] + (7,), dtype=g.dtype), g], dim=-1)
        return f + np.concatenate([np.zeros(g.shape[:-1] + (7,)), g], axis=-1)

    # ------------------------------------------------------------------ linearisation
    @cached_property
    def _nominal_jac(self) -> StageMap:
        """f_nom (13,) and [df/dx df/du] (13, 17) of the nominal ODE, over any stage count."""
        x, u = ca.SX.sym("x", NX), ca.SX.sym("u", NU)
        f = nominal_ode(x, u, self.airframe)
        return StageMap(ca.Function("f_nom_jac", [x, u],
                                    [f, ca.densify(ca.jacobian(f, ca.vertcat(x, u)))]),
                        compile=True)

    def _ode_jac(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The hybrid ODE's values (n, 13) and Jacobian [d/dx d/du] (n, 13, 17)."""
        f, jac = self._nominal_jac(x, u, copy=False)  # jac: a view, used before the next call
        f = f.copy()
        n = x.shape[0]
        a = np.tanh(x[:, 3:] @ self._W1x_t + u @ self._W1u_t + self._b1)  # (n, H)
        f[:, 7:] += a @ self._W2.T + self._b2
        # dg/dz = W2 diag(1 - a^2) W1, z = (q, v, w, u) = columns 3: of (x, u): one GEMM of
        # (1 - a^2) (n, H) with the outer products W2[:, h] W1[h, :] stacked as (H, 6 * 14)
        jac[:, 7:, 3:] += ((1.0 - a * a) @ self._W2W1).reshape(n, N_OUT, N_IN)
        return f, jac

    def linearize(self, x: np.ndarray, u: np.ndarray) -> Linearization:
        """F, dF/dx, dF/du of the RK4 step at (N, 13), (N, 4), by forward sensitivities."""
        x, u = check_state_input(x, u)
        if x.ndim != 2 or u.shape != (x.shape[0], NU):
            raise ShapeError("x/u", (x.shape, u.shape), f"(N, {NX}) and (N, {NU})")
        n, h = x.shape[0], self.dt / self.substeps
        sens = np.zeros((n, NX, NX + NU))  # d(stage state)/d(x0, u)
        sens[:, :, :NX] = np.eye(NX)

        def stage(xs: np.ndarray, dxs: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
            """k = f(xs, u) and dk/d(x0, u) = df/dx dxs + [0, df/du] (dxs None: [I, 0])."""
            k, jac = self._ode_jac(xs, u)
            if dxs is None:
                return k, jac.copy()
            dk = jac[:, :, :NX] @ dxs
            dk[:, :, NX:] += jac[:, :, NX:]
            return k, dk

        for i in range(self.substeps):
            k1, d1 = stage(x, None if i == 0 else sens)
            k2, d2 = stage(x + 0.5 * h * k1, sens + 0.5 * h * d1)
            k3, d3 = stage(x + 0.5 * h * k2, sens + 0.5 * h * d2)
            k4, d4 = stage(x + h * k3, sens + h * d3)
            x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            sens = sens + (h / 6.0) * (d1 + 2.0 * d2 + 2.0 * d3 + d4)
        return Linearization(x, sens[:, :, :NX].copy(), sens[:, :, NX:].copy())

    # ------------------------------------------------------------------ torch
    def torch_residual(self, x, u):
        """g in torch with the unfolded weights (the training network's own arithmetic)."""
        import torch

        w = {k: torch.as_tensor(v) for k, v in self.weights.items()}
        z = (network_inputs(x, u) - w["in_mean"]) / w["in_std"]
        return w["out_scale"] * (torch.tanh(z @ w["W1"].T + w["b1"]) @ w["W2"].T + w["b2"])

    def step_torch(self, x, u):
        """RK4 of the hybrid ODE in torch (float64): the training forward pass."""
        return rk4(self.ode, x, u, self.dt, self.substeps)

    # ------------------------------------------------------------------ files
    def save(self, path: str | os.PathLike) -> os.PathLike:
        model = {"kind": "knode", "hidden": [self.width], "activation": "tanh",
                 "inputs": "q4,v3,w3,u4", "outputs": "dv_world3,dw_body3",
                 "substeps": self.substeps, "integrator": "rk4"}
        return save_model_file(path, KNODE_FORMAT, self.weights, self.airframe, self.dt, model,
                               training=self.header.get("training"),
                               data_sha256=self.header.get("data_sha256"))

    @classmethod
    def load(cls, path: str | os.PathLike, airframe: Airframe, dt: float) -> "KnodeModel":
        """Read a KNODE file, refusing another airframe, step, layout or a damaged file."""
        arrays, header = load_model_file(path, KNODE_FORMAT, airframe=airframe, T=dt)
        try:
            return cls(airframe, dt, arrays, substeps=int(header["model"].get("substeps", 1)),
                       header=header)
        except (ConfigError, KeyError) as exc:
            raise ModelFileError(f"model file {path}: weights do not fit a KNODE ({exc})") \
                from None

    def describe(self) -> dict:
        return {**super().describe(), "hidden": [self.width],
                "data_sha256": self.header.get("data_sha256")}

