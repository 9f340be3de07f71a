"""RAMP-Net model: the trained PINN flow map ``x+ = phi(T; x, u)`` behind the model protocol.

Inference runs in NumPy on weights folded once at construction:
  * the input normalisation and the constant input t = T fold into the first layer
    (``W1' = W1 / std``, ``b1' = b1 - W1' mean + W1'[:, t] T``);
  * the output scaling folds into the last layer: ``x+ = x + [T f(x, u)] + MLP'(x, u)`` with
    ``Wo' = c diag(out_scale) Wo``, ``bo' = c (out_scale * bo + out_mean)``, c = T for the
    "taylor" ansatz (t^2 / T at t = T; the bracketed nominal Euler term only there), c = 1
    for "increment".
``linearize`` computes values and Jacobians of all N stages in one batched pass: one forward
through the layers keeping the activations (all layers side by side in one buffer, each
block followed by a column of ones, so the next layer's bias row is part of its GEMM), then
reverse mode through the layers, by hand (``tanh' = 1 - tanh^2``, all layers in one pass),
on the stacked (N * 13, width) row block: each hidden layer is one GEMM for all stages and
all 13 outputs. Reverse mode (13 rows) is cheaper than forward mode (17 columns). The pass
is one compiled call (:mod:`rampnet.models.pinn_kernel`: the same GEMMs through scipy's BLAS
pointers, the elementwise passes as C loops) where that can be built, else ~20 NumPy calls
(4 layers) whatever N (``network_pass``; the same numbers within rounding). The
"taylor" ansatz adds ``T df/dx`` and ``T df/du`` of the nominal ODE, the "nominal" ansatz the
exact Jacobians of its RK4 step (CasADi functions, mapped over the N stages).

``jacobian_dtype="float32"`` (what ``"auto"``, the default, picks for the "taylor" and
"nominal" ansatzes)
runs the reverse-mode GEMMs in float32: the network part of A and B is ~T * out_scale
small, so the float32 rounding (~1e-7 relative) leaves A, B within ~1e-8 of float64 (tested
to 1e-6), at ~half the cost; values F always come from the float64 forward pass.
``"float64"`` gives the reference numbers ("auto" picks it for "increment", whose network
part of A is ~1/T larger, measured 4e-6 off in float32). The result is
checked against torch autograd (``linearize_autograd``) and finite differences in the tests;
``casadi_step`` returns None: the network never becomes generated solver code (the
"Real-time Neural MPC" way). With a base ("nominal", "taylor") the acados MPC is a hybrid:
``casadi_base_step()`` (x + b(x, u), the same ``_base`` expression) is compiled into the
solver, which linearises it in C, and ``linearize_correction`` gives only the network part
as a :class:`~rampnet.models.base.ReducedLinearization` (values, the Jacobian in the
network's inputs z = [x[cols], u] (position columns skipped without position input) and z):
what the per-stage affine parameters hold, packed with three copies; ``linearize`` (base
Jacobian through a CasADi buffer) serves the other paths.
"""
from __future__ import annotations

import contextlib
import os
from functools import cached_property

import numpy as np
import torch

from rampnet import blas
from rampnet.errors import ConfigError, ShapeError, same_step
from rampnet.integrators import rk4
from rampnet.models.base import (
    DynamicsModel,
    Linearization,
    ReducedLinearization,
    check_state_input,
)
from rampnet.models.ansatz import Ansatz
from rampnet.models.pinn_net import NOMINAL_SUBSTEPS, load_pinn, save_pinn
from rampnet.models import pinn_kernel
from rampnet.models.stage_map import StageMap
from rampnet.quadrotor.dynamics import NU, NX, nominal_ode
from rampnet.quadrotor.params import Airframe


def _compiled_pass_loaded() -> None:
    """After the compiled pass first binds scipy's BLAS: see its library in the thread limit."""
    global _blas_rescanned
    if not _blas_rescanned:
        _blas_rescanned = True
        blas.rescan()


_blas_rescanned = False


class PinnModel(DynamicsModel):
    """x+ = phi(T; x, u) of a trained :class:`rampnet.models.pinn_net.PinnNet` (T = dt).

    ``blas_threads`` (default 1): BLAS threads during :meth:`linearize` (NumPy backend). The
    GEMMs of one MPC linearisation are small (260 x 128): more threads than free cores stall
    a call on a busy machine, one thread is as fast when idle (measured: docs/performance.md,
    Notes). None leaves the process setting alone.

    ``network_pass`` (NumPy backend): "auto" (default) runs the batched network pass of
    :meth:`_network_jac` as one compiled call (:mod:`rampnet.models.pinn_kernel`) where it
    can be built here, else the NumPy pass (logged once, counted by reason in
    ``pinn_kernel.FALLBACKS``; :attr:`network_pass` says which);
    "numpy" always the NumPy pass; "compiled" requires the compiled one (ConfigError).
    """

    name = "ramp-net"

    def __init__(self, net, airframe: Airframe, dt: float | None = None,
                 header: dict | None = None, backend: str = "numpy",
                 jacobian_dtype: str = "auto", blas_threads: int | None = 1,
                 network_pass: str = "auto") -> None:
        if backend not in ("numpy", "torch"):
            raise ConfigError("backend", backend, "'numpy' or 'torch'")
        if network_pass not in ("auto", "numpy", "compiled"):
            raise ConfigError("network_pass", network_pass, "'auto', 'numpy' or 'compiled'")
        self._network_pass_request = network_pass
        if jacobian_dtype not in ("auto", "float32", "float64"):
            raise ConfigError("jacobian_dtype", jacobian_dtype, "'auto', 'float32' or 'float64'")
        self.backend = backend
        self.blas_threads = blas_threads
        ansatz = Ansatz.parse(getattr(net, "ansatz", Ansatz.INCREMENT))
        if jacobian_dtype == "auto":
            jacobian_dtype = "float32" if ansatz.has_base else "float64"
        self.jacobian_dtype = jacobian_dtype
        self._torch_w = None
        dt = net.T if dt is None else float(dt)
        if not same_step(dt, net.T):
            raise ConfigError("dt", dt, f"the network's step T = {net.T} s")
        super().__init__(airframe, dt)
        self.net = net.to(torch.float64).eval()
        if getattr(self.net, "airframe", None) is None:
            self.net.airframe = airframe
        for p in self.net.parameters():
            p.requires_grad_(False)
        # the nominal base increment b(x, u) that the network output adds to:
        # T f(x, u) ("taylor"), RK4_T(x, u) - x ("nominal"), none ("increment")
        self.ansatz = ansatz
        self.has_base = ansatz.has_base
        self.header = header or {}
        self._fold()

    # ----------------------------------------------------------------- folding
    def _fold(self) -> None:
        net = self.net
        lins = [(lin.weight.detach().numpy().astype(np.float64),
                 lin.bias.detach().numpy().astype(np.float64)) for lin in net.linears]
        mean = net.in_mean.numpy().astype(np.float64)
        std = net.in_std.numpy().astype(np.float64)
        w1, b1 = lins[0]
        w1s = w1 / std
        b1s = b1 - w1s @ mean + w1s[:, 0] * net.T
        # columns of the (x, u) inputs: state columns (all 13 or without position) then u
        cols = w1s[:, 1:]
        w_in = np.zeros((w1.shape[0], NX + NU))
        if net.position_input:
            w_in[:, :NX] = cols[:, :NX]
            w_in[:, NX:] = cols[:, NX:]
        else:
            w_in[:, 3:NX] = cols[:, :NX - 3]
            w_in[:, NX:] = cols[:, NX - 3:]
        wo, bo = lins[-1]
        c = net.T if self.has_base else 1.0
        osc = c * net.out_scale.numpy().astype(np.float64)
        omu = c * net.out_mean.numpy().astype(np.float64)
        self._w_in = np.ascontiguousarray(w_in.T)            # (17, H1): z @ w_in
        self._b_in = b1s
        self._hidden = [(np.ascontiguousarray(w.T), b.copy()) for w, b in lins[1:-1]]
        self._w_out = np.ascontiguousarray((osc[:, None] * wo).T)  # (H_L, 13)
        self._b_out = osc * bo + omu
        jd = np.float32 if self.jacobian_dtype == "float32" else np.float64
        self._hidden_w = [np.ascontiguousarray(w, dtype=jd) for w, _ in lins[1:-1]]
        self._w_out_rows = np.ascontiguousarray(osc[:, None] * wo, dtype=jd)  # (13, H_L)
        # the network's (x, u) inputs: without position input its position columns are zero,
        # so the reverse pass skips them (the last GEMM has 14 columns instead of 17)
        self._x_cols = np.arange(NX) if net.position_input else np.arange(3, NX)
        self._x_slice = slice(int(self._x_cols[0]), NX)   # the same columns, as a slice
        # hidden and output layers with the bias as the last weight row (rows of ones in the
        # activations buffer multiply it)
        self._hidden_aug = [np.vstack([w, b]) for w, b in self._hidden]
        self._w_out_aug = np.vstack([self._w_out, self._b_out])
        z_cols = np.concatenate([self._x_cols, NX + np.arange(NU)])
        self._w_in_sel = np.ascontiguousarray(w_in[:, z_cols].T)           # (k + 4, H1)
        self._w_in_aug = np.vstack([self._w_in_sel, self._b_in])           # (k + 5, H1)
        self._w_in_rows = np.ascontiguousarray(w_in[:, z_cols], dtype=jd)  # (H1, k + 4)
        self._work: dict = {}
        self._pass = self._compiled_pass()
        #: which batched network pass :meth:`_network_jac` runs: "compiled" or "numpy"
        self.network_pass = "compiled" if self._pass is not None else "numpy"

    def __getstate__(self) -> dict:
        # the compiled pass holds C pointers: not copied, rebuilt by __setstate__
        return {**self.__dict__, "_pass": None}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._pass = self._compiled_pass()
        self.network_pass = "compiled" if self._pass is not None else "numpy"

    def _compiled_pass(self):
        """The compiled network pass on these folded weights, or None (NumPy pass)."""
        if self._network_pass_request == "numpy" or self.backend != "numpy":
            return None
        if len(self._hidden_w) + 1 > pinn_kernel.MAX_LAYERS:
            pinn_kernel.FALLBACKS[f"more than {pinn_kernel.MAX_LAYERS} hidden layers"] += 1
            return None
        if pinn_kernel.kernel() is None:
            if self._network_pass_request == "compiled":
                raise ConfigError("network_pass", "compiled",
                                  f"a buildable pass ({pinn_kernel.failure()})")
            pinn_kernel.FALLBACKS[pinn_kernel.failure()] += 1
            return None
        _compiled_pass_loaded()
        return pinn_kernel.NetworkPass(
            [self._w_in_aug, *self._hidden_aug, self._w_out_aug],
            [self._w_out_rows, *reversed(self._hidden_w), self._w_in_rows],
            self._x_slice.start, self._w_out_rows.dtype)

    def _base(self, x, u):
        """The nominal base increment b(x, u) (see ``__init__``); NumPy (n, 13), (n, 4) or
        CasADi symbols."""
        if self.ansatz is Ansatz.NOMINAL:
            return rk4(lambda xx, uu: nominal_ode(xx, uu, self.airframe), x, u, self.dt,
                       NOMINAL_SUBSTEPS) - x
        return self.dt * nominal_ode(x, u, self.airframe)

    @cached_property
    def _f_jac(self) -> StageMap:
        """(b, db/dx, db/du) of the nominal base increment, dense, over any stage count."""
        import casadi as ca

        x = ca.SX.sym("x", NX)
        u = ca.SX.sym("u", NU)
        f = self._base(x, u)
        return StageMap(ca.Function("f_jac", [x, u], [f, ca.densify(ca.jacobian(f, x)),
                                                      ca.densify(ca.jacobian(f, u))]))

    @cached_property
    def _f_only(self) -> StageMap:
        """b(x, u) alone, over any stage count."""
        import casadi as ca

        x = ca.SX.sym("x", NX)
        u = ca.SX.sym("u", NU)
        return StageMap(ca.Function("f", [x, u], [self._base(x, u)]))

    def _base_jac(self, x: np.ndarray, u: np.ndarray, copy: bool = True):
        """b (n, 13), db/dx (n, 13, 13), db/du (n, 13, 4) of the base increment at n stages.

        ``copy=False`` returns views of the shared output buffers (valid until the next call;
        :class:`~rampnet.models.stage_map.StageMap`, not thread-safe).
        """
        return self._f_jac(x, u, copy=copy)

    # ----------------------------------------------------------------- values
    def _forward(self, z: np.ndarray, keep: bool = False):
        h = np.tanh(z @ self._w_in + self._b_in)
        acts = [h] if keep else None
        for w, b in self._hidden:
            h = np.tanh(h @ w + b)
            if keep:
                acts.append(h)
        return h @ self._w_out + self._b_out, acts

    def last_features(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The last hidden layer's activations (n, H) at (n, 13), (n, 4) (float64)."""
        h = np.tanh(np.concatenate([x, u], axis=1) @ self._w_in + self._b_in)
        for w, b in self._hidden:
            h = np.tanh(h @ w + b)
        return h

    def correction_value(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The network's part of the step (n, 13) at (n, 13), (n, 4): F minus
        :meth:`casadi_base_step` (float64)."""
        if self._forward_compiled(x.shape[0]):  # one compiled call, no Jacobian
            with self._blas_limit():
                return self._pass.forward(np.ascontiguousarray(x, dtype=np.float64),
                                          np.ascontiguousarray(u, dtype=np.float64))
        return self._forward(np.concatenate([x, u], axis=1))[0]

    def correction_entry(self):
        """:meth:`correction_value` at one state as a C entry (the compiled pass's forward
        part): (fn address, argument address, x (1, 13), u (1, 4), c (1, 13), h (1, H) the
        last features it leaves, the BLAS limit to hold around the call), ``fn(arg, 1)``
        computing c and h from x and u; None on the NumPy pass."""
        if self._pass is None:
            return None
        return (*self._pass.forward_entry(1), self._blas_limit)

    def correction_and_features(self, x: np.ndarray, u: np.ndarray
                                ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`correction_value` and :meth:`last_features` at (n, 13), (n, 4) from one
        compiled forward pass (small n), else the NumPy ones."""
        c = self.correction_value(x, u)
        if self._forward_compiled(x.shape[0]):  # the pass's buffers hold the features
            return c, self._pass.last_activations(x.shape[0])
        return c, self.last_features(x, u)

    def _forward_compiled(self, n: int) -> bool:
        """Whether :meth:`correction_value` over n rows runs the compiled forward pass."""
        return self._pass is not None and n <= 64

    def step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        x, u = check_state_input(x, u)
        lead = np.broadcast_shapes(x.shape[:-1], u.shape[:-1])
        x, u = np.broadcast_to(x, lead + (NX,)), np.broadcast_to(u, lead + (NU,))
        shape = x.shape
        z = np.concatenate([x.reshape(-1, NX), u.reshape(-1, NU)], axis=1)
        n, _ = self._forward(z)
        out = z[:, :NX] + n
        if self.has_base:
            out += self._base_value(z[:, :NX], z[:, NX:])
        return out.reshape(shape)

    def _base_value(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The base increment b(x, u) at (n, 13), (n, 4): a buffered CasADi map for small n
        (about 4x faster than the NumPy expression for one state), NumPy otherwise."""
        if x.shape[0] > 64:
            return self._base(x, u)
        return self._f_only(x, u)[0]

    def _blas_limit(self):
        """Context limiting BLAS to ``blas_threads`` (see the class doc)."""
        if self.blas_threads is None or self.backend == "torch":
            return contextlib.nullcontext()
        return blas.BlasLimit(self.blas_threads)

    def linearize(self, x: np.ndarray, u: np.ndarray) -> Linearization:
        x, u = check_state_input(x, u)
        if x.ndim != 2 or u.shape != (x.shape[0], NU):
            raise ShapeError("x/u", (x.shape, u.shape), f"(N, {NX}) and (N, {NU})")
        x, u = np.ascontiguousarray(x), np.ascontiguousarray(u)
        if self.backend == "torch":
            F, A, B = self._linearize_torch(x, u)
        else:
            with self._blas_limit():
                F, A, B = self._linearize_numpy(x, u)
            F += x
            A[:, np.arange(NX), np.arange(NX)] += 1.0
        if self.has_base:
            f, jx, ju = self._base_jac(x, u, copy=False)
            F += f
            A += jx
            B += ju
        return Linearization(F, A, B)

    def _workspace(self, m: int) -> dict:
        """Preallocated buffers of the batched pass for m stages (reused: not thread-safe).

        ``act`` (m, sum(H_l + 1)) holds every hidden layer's activations side by side, each
        block followed by a column of ones (the next layer's bias row folds into its GEMM, as
        the first layer's does with the ones column ``ones`` after z);
        ``d`` (same shape, ``jacobian_dtype``) their tanh', one pass over all layers."""
        ws = self._work.get(m)
        if ws is None:
            jd = self._w_out_rows.dtype
            widths = [self._w_in_sel.shape[1], *(w.shape[1] for w, _ in self._hidden)]
            ends = np.cumsum([h + 1 for h in widths])
            starts = ends - np.array(widths) - 1
            act = np.ones((m, int(ends[-1])))
            d = np.empty(act.shape, dtype=jd)
            ws = {"act": act, "sq": np.empty_like(act), "d": d, "ones": np.ones((m, 1)),
                  "h": [act[:, s:s + h] for s, h in zip(starts, widths)],
                  "h1": [act[:, s:s + h + 1] for s, h in zip(starts, widths)],
                  "dl": [d[:, s:s + h] for s, h in zip(starts, widths)],
                  "g": [np.empty((m, NX, h), dtype=jd) for h in widths]}
            self._work[m] = ws
        return ws

    def _network_jac(self, x: np.ndarray, u: np.ndarray):
        """The network part N(x, u) (m, 13) (float64, folded output scale), its Jacobian
        (m, 13, k + 4) (``jacobian_dtype``) in the network's inputs z = [x[:, x_cols], u]
        (k = 13, or 10 without position input) and z (m, k + 4): fresh arrays. One compiled
        call where :attr:`network_pass` is "compiled", else :meth:`_network_jac_numpy`."""
        if self._pass is not None:
            F, J, z, _ = self._pass(x, u)
            return F, J, z
        return self._network_jac_numpy(x, u)

    def _network_jac_numpy(self, x: np.ndarray, u: np.ndarray):
        """:meth:`_network_jac` in NumPy: the same calls for any m (the intermediates live in
        :meth:`_workspace`)."""
        m, k = x.shape[0], len(self._x_cols)
        ws = self._workspace(m)
        z1 = np.concatenate([x[:, self._x_slice], u, ws["ones"]], axis=1)   # [z, 1]
        # forward (float64), keeping the activations; every bias in its layer's GEMM
        h, h1 = ws["h"], ws["h1"]
        np.matmul(z1, self._w_in_aug, out=h[0])
        np.tanh(h[0], out=h[0])
        for i, w in enumerate(self._hidden_aug):
            np.matmul(h1[i], w, out=h[i + 1])
            np.tanh(h[i + 1], out=h[i + 1])
        out = np.matmul(h1[-1], self._w_out_aug)
        # tanh' = 1 - tanh^2 of all layers at once (the ones columns give 0, unused)
        np.multiply(ws["act"], ws["act"], out=ws["sq"])
        np.subtract(1.0, ws["sq"], out=ws["d"], casting="same_kind")
        # reverse mode: G = dN/dh_l for all stages, rows (stage, output) stacked
        dl, gs = ws["dl"], ws["g"]
        g = gs[-1]
        np.multiply(self._w_out_rows[None, :, :], dl[-1][:, None, :], out=g)
        for i in range(len(self._hidden_w) - 1, -1, -1):
            gn = gs[i]
            np.matmul(g.reshape(m * NX, -1), self._hidden_w[i], out=gn.reshape(m * NX, -1))
            gn *= dl[i][:, None, :]
            g = gn
        jz = np.matmul(g.reshape(m * NX, -1), self._w_in_rows).reshape(m, NX, k + NU)
        return out, jz, z1[:, :-1]

    def _linearize_numpy(self, x: np.ndarray, u: np.ndarray):
        """The network part as dense float64 (F, A, B) (:meth:`_network_jac` densified)."""
        lin = ReducedLinearization(*self._network_jac(x, u), self._x_cols)
        return lin.F, lin.A, lin.B

    # ------------------------------------------------------- hybrid MPC model
    def casadi_base_step(self):
        """CasADi Function (x[13], u[4]) -> x + b(x, u) (the nominal base of the flow map,
        the same expression as :meth:`_base`), or None for the "increment" ansatz."""
        if not self.has_base:
            return None
        import casadi as ca

        x, u = ca.SX.sym("x", NX), ca.SX.sym("u", NU)
        return ca.Function("base_step", [x, u], [x + self._base(x, u)], ["x", "u"], ["x_next"])

    @property
    def correction_x_cols(self) -> np.ndarray:
        """The states the correction depends on (its other Jacobian columns are zero)."""
        return self._x_cols

    def linearize_correction(self, x: np.ndarray, u: np.ndarray
                             ) -> ReducedLinearization | Linearization:
        """Values and Jacobians of the correction c = F - (x + b): the network part alone, for
        a solver that compiles the base (:meth:`casadi_base_step`). NumPy backend: a
        :class:`ReducedLinearization` in :attr:`correction_x_cols` and u (F (N, 13), J
        (N, 13, k + 4), z (N, k + 4)); torch backend: a dense :class:`Linearization` with
        zero columns outside :attr:`correction_x_cols`."""
        if not self.has_base:
            raise ConfigError("ansatz", self.ansatz.value,
                              "'nominal' or 'taylor' (a model with a base)")
        if not (isinstance(x, np.ndarray) and isinstance(u, np.ndarray)
                and x.dtype == np.float64 and u.dtype == np.float64):
            x, u = check_state_input(x, u)
        if x.ndim != 2 or x.shape[1] != NX or u.shape != (x.shape[0], NU):
            raise ShapeError("x/u", (x.shape, u.shape), f"(N, {NX}) and (N, {NU})")
        if self.backend == "torch":
            x, u = np.ascontiguousarray(x), np.ascontiguousarray(u)
            F, A, B = self._linearize_torch(x, u)
            A[:, np.arange(NX), np.arange(NX)] -= 1.0
            return Linearization(F - x, A, B)
        with self._blas_limit():
            F, J, z = self._network_jac(x, u)
        return ReducedLinearization(F, J, z, self._x_cols, self._pass_features(x.shape[0]))

    def _pass_features(self, m: int) -> np.ndarray:
        """The last hidden layer's activations (m, H) of the latest :meth:`_network_jac`
        over m points (a copy; what :meth:`last_features` computes)."""
        if self._pass is not None:
            return self._pass.last_activations(m)
        return self._workspace(m)["h"][-1].copy()

    def _linearize_torch(self, x: np.ndarray, u: np.ndarray):
        """The same analytic pass as the NumPy one on torch matmuls."""
        if self._torch_w is None:
            self._torch_w = (torch.from_numpy(self._w_in), torch.from_numpy(self._b_in),
                             [(torch.from_numpy(w), torch.from_numpy(b)) for w, b in self._hidden],
                             [torch.from_numpy(w) for w in self._hidden_w],
                             torch.from_numpy(self._w_out), torch.from_numpy(self._b_out),
                             torch.from_numpy(self._w_out_rows),
                             torch.from_numpy(np.ascontiguousarray(
                                 self._w_in.T, dtype=self._w_out_rows.dtype)))
        w_in, b_in, hid, hid_w, w_out, b_out, w_out_rows, w_in_rows = self._torch_w
        jd = w_out_rows.dtype
        with torch.inference_mode():
            z = torch.cat([torch.from_numpy(x), torch.from_numpy(u)], 1)
            m = z.shape[0]
            h = torch.tanh(torch.addmm(b_in, z, w_in))
            acts = [h]
            for w, b in hid:
                h = torch.tanh(torch.addmm(b, h, w))
                acts.append(h)
            F = z[:, :NX] + torch.addmm(b_out, h, w_out)
            d = [(1 - a * a).to(jd) for a in acts]
            g = w_out_rows[None] * d[-1][:, None, :]
            for w, dl in zip(reversed(hid_w), reversed(d[:-1])):
                g = (g.reshape(m * NX, -1) @ w).reshape(m, NX, -1)
                g.mul_(dl[:, None, :])
            jz = (g.reshape(m * NX, -1) @ w_in_rows).reshape(m, NX, NX + NU).to(torch.float64)
            A = jz[:, :, :NX].clone()
            A.diagonal(dim1=1, dim2=2).add_(1.0)
            return F.numpy(), A.numpy(), jz[:, :, NX:].contiguous().numpy()

    # ----------------------------------------------------------- torch reference
    def step_torch(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        t = torch.full(x.shape[:-1], self.net.T, dtype=x.dtype)
        return self.net(t, x, u)

    def linearize_autograd(self, x: np.ndarray, u: np.ndarray) -> Linearization:
        """Reference: values and Jacobians of the torch network by ``torch.func`` (slow)."""
        from torch.func import jacrev, vmap

        x, u = check_state_input(x, u)
        xt, ut = torch.as_tensor(x), torch.as_tensor(u)

        def one(xx, uu):
            return self.step_torch(xx[None], uu[None])[0]

        with torch.no_grad():
            F = self.step_torch(xt, ut)
        A, B = vmap(jacrev(one, argnums=(0, 1)))(xt, ut)
        return Linearization(F.numpy(), A.detach().numpy(), B.detach().numpy())

    def casadi_step(self):
        return None

    # ------------------------------------------------------------------ files
    def save(self, path: str | os.PathLike, **kwargs):
        kwargs.setdefault("training", self.header.get("training"))
        kwargs.setdefault("data_sha256", self.header.get("data_sha256"))
        return save_pinn(path, self.net, self.airframe, **kwargs)

    @classmethod
    def load(cls, path: str | os.PathLike, airframe: Airframe, dt: float,
             backend: str = "numpy", jacobian_dtype: str = "auto",
             network_pass: str = "auto") -> "PinnModel":
        """Read a model file, refusing another airframe, step, layout or a damaged file."""
        net, header = load_pinn(path, airframe=airframe, T=dt)
        return cls(net, airframe, dt, header, backend=backend, jacobian_dtype=jacobian_dtype,
                   network_pass=network_pass)

    @classmethod
    def from_training(cls, result, airframe: Airframe, **kwargs) -> "PinnModel":
        header = {"training": {"config": result.config.to_dict(), **result.summary()},
                  "data_sha256": result.data_sha256}
        return cls(result.net, airframe, result.net.T, header, **kwargs)

    def describe(self) -> dict:
        arch = self.net.architecture()
        return {**super().describe(), "hidden": arch["hidden"],
                "position_input": arch["position_input"], "ansatz": arch["ansatz"],
                "jacobian_dtype": self.jacobian_dtype,
                "data_sha256": self.header.get("data_sha256")}
