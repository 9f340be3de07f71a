"""The RAMP-Net PINN: a flow map ``phi(t; x0, u)`` with the initial condition built in, and its
model file (:func:`save_pinn`, :func:`load_pinn`, at the end).

Three ansatzes (``PinnNet(..., ansatz=...)``; ``PinnNet``'s own default is ``"taylor"``, the
trainers' ``TrainConfig.ansatz`` is ``"nominal"``), all with ``phi(0; x0, u) == x0`` exactly:

``"nominal"``:  ``phi = RK4_t(x0, u) + (t^2 / T) N(t, x0, u)``
    with RK4_t one RK4 step of size t of the nominal ODE (or of ``ode``, an identified
    family): N = 0 is the nominal MPC's model, so the network learns only what the plant adds
    (the data loss at t = T fits ``N(T) = (x_{k+1} - RK4_T(x_k, u_k)) / T``), and where no
    loss term asks for a correction the model falls back on the nominal RK4 step.
``"taylor"``:  ``phi = x0 + t f(x0, u) + (t^2 / T) N(t, x0, u)``
    with f the nominal ODE (paper Eq. 8). The first-order Taylor term is exact, so
    ``dphi/dt(0) = f(x0, u)`` holds for any weights and the physics residual vanishes at
    t = 0; the network learns only the O(t^2) remainder: the nominal second-order term plus
    whatever the disturbed plant adds over one step (the data loss at t = T fits
    ``N(T) = (x_{k+1} - x_k - T f(x_k, u_k)) / T``). That remainder is smaller than the
    increment (28x for the position on the paper data; 1.5-2x for q, v, w, whose one-step
    changes are mostly plant noise), so a given relative network error costs less, and
    far from the data (an open-loop rollout that drifts off, the MPC's first iterations) the
    model falls back on the Euler step of the nominal ODE plus a bounded correction
    (tanh layers) instead of an unconstrained extrapolation. Measured in ``docs/pinn.md``.
``"increment"`` (the first implementation, kept for comparison):
    ``phi = x0 + (t / T) N(t, x0, u)``: at t = T the network gives the whole increment.

Normalisation (stored in the network as buffers, hence in model files):
  * inputs (t, x0, u) (x0 without position when ``position_input`` is False) are
    standardised with the mean/std over D and P (std floored per group, see ``_IN_FLOOR``);
  * outputs are scaled per state component: ``N = out_mean + out_scale * MLP(...)``;
    ``"taylor"`` / ``"nominal"``: mean/std of the one-step remainder over the base
    (``(x_{k+1} - x_k - T f) / T`` / ``(x_{k+1} - RK4_T) / T``) over D and of the nominal RK4
    remainder over P (:func:`remainder_targets`); ``"increment"``:
    mean/std of the nominal Euler increment ``T f(x0, u)`` over D and P. Std floored at 1e-9
    (and, for "taylor" and "nominal", at 1e-4 x the std of f_j).

Physics residual: ``r = dphi/dt - (f(phi, u) + f_hat)`` with ``f`` the nominal ODE at the
network output (as PINC does). ``dphi/dt`` by forward mode in t: :meth:`PinnNet.phi_and_dt`
propagates the tangent through the tanh layers by hand, stacked with the values so each
layer is one GEMM (the same numbers as ``torch.func.jvp``, checked in the tests, ~2x faster
to differentiate through); :func:`time_jvp` is the generic ``torch.func.jvp`` version.
"""
from __future__ import annotations

import os
import warnings
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
from torch.func import jvp as _torch_jvp

from rampnet.errors import ConfigError, ModelFileError
from rampnet.models.defaults import NOMINAL_SUBSTEPS
from rampnet.integrators import rk4
from rampnet.quadrotor.dynamics import NU, NX, nominal_ode
from rampnet.quadrotor.params import Airframe
from rampnet.models.ansatz import Ansatz
from rampnet.safefile import load_model_file, save_model_file

# floors of input std per group: t (fraction of T), p (m), q, v (m/s), w (rad/s), u (N)
_IN_FLOOR = {"t": 0.05, "p": 0.1, "q": 0.01, "v": 0.05, "w": 0.05, "u": 0.05}
_OUT_FLOOR = 1e-9
#: an ODE (x, u) -> dx/dt over any array kind (NumPy, torch, CasADi)
Ode = Callable[[Any, Any], Any]
_REL_FLOOR = 1e-4  # "taylor": out_scale_j >= 1e-4 x std of f_j over the points


def input_groups(position_input: bool) -> list[str]:
    """Group name of each network input column."""
    return ["t"] + (["p"] * 3 if position_input else []) + ["q"] * 4 + ["v"] * 3 + ["w"] * 3 \
        + ["u"] * NU


def base_ode(airframe: Airframe, ode: Ode | None = None) -> Ode:
    """The ODE of the flow map's base: ``ode`` (e.g. an identified physics family,
    :mod:`rampnet.quadrotor.idphysics`) or, by default, the nominal ODE of ``airframe``."""
    if ode is not None:
        return ode
    return lambda x, u: nominal_ode(x, u, airframe)


def rk4_np(x0: np.ndarray, u: np.ndarray, airframe: Airframe, T: float, substeps: int = 4,
           ode: Ode | None = None) -> np.ndarray:
    """Nominal RK4 over T (NumPy), for output statistics on collocation points."""
    return rk4(base_ode(airframe, ode), np.asarray(x0, dtype=np.float64), u, T, substeps)


def remainder_targets(x0: np.ndarray, u: np.ndarray, x_next: np.ndarray, T: float,
                      airframe: Airframe, ansatz: Ansatz | str = Ansatz.TAYLOR,
                      ode: Ode | None = None) -> np.ndarray:
    """What the network must output at t = T, (n, 13): ``(x_next - x0 - T f(x0, u)) / T``
    for "taylor", ``(x_next - RK4_T(x0, u)) / T`` for "nominal"."""
    if Ansatz.parse(ansatz) is Ansatz.NOMINAL:
        base = rk4_np(x0, u, airframe, T, NOMINAL_SUBSTEPS, ode)
    else:
        base = np.asarray(x0) + T * base_ode(airframe, ode)(x0, u)
    return (np.asarray(x_next) - base) / T


def jvp(fn, primals: tuple, tangents: tuple):
    """``torch.func.jvp``, without the DeprecationWarning torch 2.13 raises inside it
    (its forward-mode decompositions load through ``torch.jit.script`` on a process's first
    call): torch's own code, nothing a user of rampnet can change, which the sweeps counted
    as 18 warnings of the first training in every worker."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r"`torch\.jit\.script` is deprecated",
                                category=DeprecationWarning)
        return _torch_jvp(fn, primals, tangents)


def nominal_rk4(t: torch.Tensor, x0: torch.Tensor, u: torch.Tensor, airframe: Airframe,
                ode: Ode | None = None) -> torch.Tensor:
    """The base of the "nominal" ansatz, ``RK4_t(x0, u)``: (n,), (n, 13), (n, 4) -> (n, 13)."""
    return rk4(base_ode(airframe, ode), x0, u, t.unsqueeze(-1), NOMINAL_SUBSTEPS)


def nominal_flow(t: torch.Tensor, x0: torch.Tensor, u: torch.Tensor, airframe: Airframe,
                 ode: Ode | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`nominal_rk4` and its derivative in t, (n, 13) each.

    The derivative is forward mode in the step size t (the exact derivative of the RK4 map,
    not f at its output): with it the physics residual of N = 0 is the RK4 truncation error,
    O(t^4).
    """
    return jvp(lambda tt: nominal_rk4(tt, x0, u, airframe, ode), (t,), (torch.ones_like(t),))


class PinnNet(torch.nn.Module):
    """The flow map ``phi(t; x0, u)`` (see the module doc); tensors (...,), (..., 13), (..., 4).

    ``airframe`` (the nominal ODE of the "taylor" and "nominal" ansatzes) may be given later by
    :meth:`fit_normalisation` or by assigning ``net.airframe``. ``ode`` ((x, u) -> dx/dt,
    default None: the airframe's nominal ODE) replaces the ODE of the base (an identified
    physics family; it is not part of the weights: the model file's owner restores it).
    """

    def __init__(self, T: float, hidden=(128, 128, 128, 128), position_input: bool = True,
                 dtype: torch.dtype = torch.float64, ansatz: Ansatz | str = Ansatz.TAYLOR,
                 airframe: Airframe | None = None) -> None:
        super().__init__()
        ansatz = Ansatz.parse(ansatz)
        self.T = float(T)
        self.hidden = tuple(int(h) for h in hidden)
        self.position_input = bool(position_input)
        self.ansatz = ansatz
        self.airframe = airframe
        self.ode: Ode | None = None
        self.n_in = len(input_groups(self.position_input))
        dims = [self.n_in, *self.hidden, NX]
        self.linears = torch.nn.ModuleList(
            torch.nn.Linear(a, b, dtype=dtype) for a, b in zip(dims[:-1], dims[1:]))
        for lin in self.linears:  # Glorot init, zero bias (the usual PINN choice with tanh)
            torch.nn.init.xavier_normal_(lin.weight)
            torch.nn.init.zeros_(lin.bias)
        self.register_buffer("in_mean", torch.zeros(self.n_in, dtype=dtype))
        self.register_buffer("in_std", torch.ones(self.n_in, dtype=dtype))
        self.register_buffer("out_mean", torch.zeros(NX, dtype=dtype))
        self.register_buffer("out_scale", torch.ones(NX, dtype=dtype))

    # --------------------------------------------------------------- normalisation
    @torch.no_grad()
    def fit_normalisation(self, t: np.ndarray, x0: np.ndarray, u: np.ndarray,
                          airframe: Airframe, targets: np.ndarray | None = None) -> None:
        """Set input/output statistics from the union of D (t = T) and P.

        ``targets`` ((m, 13), any rows): what N should output at t = T, whose mean and std
        set the output scaling (for "taylor"/"nominal" the remainder, see
        :func:`remainder_targets`); default: from the nominal ODE at the given points (the
        Euler increment for "increment", the nominal RK4 remainder otherwise).
        """
        self.airframe = airframe
        z = self._features_np(t, x0, u)
        mean, std = z.mean(axis=0), z.std(axis=0)
        floors = np.array([_IN_FLOOR[g] * (self.T if g == "t" else 1.0)
                           for g in input_groups(self.position_input)])
        std = np.maximum(std, floors)
        if targets is None:
            if not self.ansatz.has_base:
                targets = self.T * nominal_ode(x0, u, airframe)
            else:
                targets = remainder_targets(x0, u, rk4_np(x0, u, airframe, self.T, ode=self.ode),
                                            self.T, airframe, self.ansatz, self.ode)
        targets = np.asarray(targets, dtype=np.float64)
        floor = _OUT_FLOOR
        if self.ansatz.has_base:
            # a component whose remainder vanishes on these points (e.g. the yaw rate under
            # constant thrusts when jx = jy) must not get a weight of 1e9: floor relative to
            # the component's derivative scale
            floor = np.maximum(_REL_FLOOR * self._ode(x0, u).std(axis=0), _OUT_FLOOR)
        self.set_normalisation(mean, std, targets.mean(axis=0),
                               np.maximum(targets.std(axis=0), floor))

    @torch.no_grad()
    def set_normalisation(self, in_mean, in_std, out_mean, out_scale) -> None:
        for name, val in (("in_mean", in_mean), ("in_std", in_std), ("out_mean", out_mean),
                          ("out_scale", out_scale)):
            buf = getattr(self, name)
            buf.copy_(torch.as_tensor(np.asarray(val), dtype=buf.dtype))

    def _features_np(self, t, x0, u) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64)
        xs = np.asarray(x0, dtype=np.float64)
        xs = xs if self.position_input else xs[..., 3:]
        return np.concatenate([t[..., None], xs, np.asarray(u, dtype=np.float64)], axis=-1)

    # --------------------------------------------------------------------- forward
    def _require_airframe(self) -> Airframe:
        if self.airframe is None:
            raise ConfigError("PinnNet.airframe", None,
                              f"an Airframe (the nominal ODE of the {self.ansatz.value!r} "
                              "ansatz)")
        return self.airframe

    def _ode(self, x, u):
        return base_ode(self._require_airframe(), self.ode)(x, u)

    def features(self, t: torch.Tensor, x0: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        xs = x0 if self.position_input else x0[..., 3:]
        if t.shape != x0.shape[:-1]:
            t = t.expand(x0.shape[:-1])
        return torch.cat([t.unsqueeze(-1), xs, u], dim=-1)

    def raw(self, z: torch.Tensor) -> torch.Tensor:
        """MLP on already-assembled features (unnormalised input, unscaled output)."""
        h = (z - self.in_mean) / self.in_std
        for lin in self.linears[:-1]:
            h = torch.tanh(lin(h))
        return self.linears[-1](h)

    def correction(self, t: torch.Tensor, x0: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """N(t, x0, u): the scaled network output."""
        return self.out_mean + self.out_scale * self.raw(self.features(t, x0, u))

    def compose(self, t, x0, u, n, f0=None):
        """phi from the network output ``n`` = N(t, x0, u) (f0 = f(x0, u) if known)."""
        s = (t / self.T).unsqueeze(-1)
        if self.ansatz is Ansatz.INCREMENT:
            return x0 + s * n
        if self.ansatz is Ansatz.NOMINAL:
            return (nominal_rk4(t, x0, u, self._require_airframe(), self.ode)
                    + (t.unsqueeze(-1) * s) * n)
        if f0 is None:
            f0 = self._ode(x0, u)
        tt = t.unsqueeze(-1)
        return x0 + tt * (f0 + s * n)

    def forward(self, t: torch.Tensor, x0: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        return self.compose(t, x0, u, self.correction(t, x0, u))

    def raw_and_dt(self, z_t: torch.Tensor, z_v: torch.Tensor | None = None
                   ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """MLP and d MLP / dt at the rows ``z_t``, MLP alone at the rows ``z_v`` (or None).

        Forward mode by hand (:class:`_TangentMLP`): the tangent enters through column 0 (t)
        of the first layer and follows ``dh = (1 - h^2) W dh_prev``, stacked under the values
        so each layer is one GEMM forward and two backward, with a hand-written backward.
        """
        z = z_t if z_v is None else torch.cat([z_t, z_v])
        out = self.raw_and_dt_stacked(z, z_t.shape[0])
        n, nt = z.shape[0], z_t.shape[0]
        return out[:nt], out[n:], None if z_v is None else out[nt:n]

    def raw_and_dt_stacked(self, z: torch.Tensor, n_dt: int) -> torch.Tensor:
        """MLP at the rows of ``z`` and d MLP / dt at its first ``n_dt`` rows, stacked:
        (len(z) + n_dt, 13), the values then the tangents. Differentiable in the parameters
        (not in ``z``)."""
        lins = self.linears
        w0 = lins[0].weight
        # fold the input normalisation into the first layer (differentiable in w0, b0)
        w0s = w0 / self.in_std
        b0s = lins[0].bias - w0s @ self.in_mean
        flat = [w0s, b0s]
        for lin in lins[1:]:
            flat += [lin.weight, lin.bias]
        return _TangentMLP.apply(z.detach(), int(n_dt), *flat)

    def phi_and_dt(self, t, x0, u, n_dt: int | None = None, f0=None
                   ) -> tuple[torch.Tensor, torch.Tensor]:
        """phi at all n points and dphi/dt (all 13 components) at the first ``n_dt`` (all).

        Differentiable in the parameters; ``f0`` = f(x0, u) ("taylor") or the pair
        (RK4_t, d RK4_t / dt) of :func:`nominal_flow` ("nominal") may be passed precomputed.
        """
        n = x0.shape[0]
        n_dt = n if n_dt is None else int(n_dt)
        if t.shape != x0.shape[:-1]:
            t = t.expand(x0.shape[:-1])
        z = self.features(t, x0, u)
        raw_t, draw, raw_v = self.raw_and_dt(z[:n_dt], z[n_dt:] if n_dt < n else None)
        raw = raw_t if raw_v is None else torch.cat([raw_t, raw_v])
        return self.compose_and_dt(t, x0, u, self.out_mean + self.out_scale * raw,
                                   self.out_scale * draw, f0)

    def compose_and_dt(self, t, x0, u, n, dn, f0=None) -> tuple[torch.Tensor, torch.Tensor]:
        """phi (all n rows) and dphi/dt (the first ``len(dn)`` rows) from the scaled network
        output ``n`` = N and its time derivative ``dn`` = dN/dt; ``f0`` as in
        :meth:`phi_and_dt`. The one place each ansatz's flow map and its derivative are
        written (used by :meth:`phi_and_dt` and by the trainer's fused loss pass)."""
        n_dt = dn.shape[0]
        s = (t / self.T).unsqueeze(-1)
        sd = s[:n_dt]
        if self.ansatz is Ansatz.INCREMENT:
            return x0 + s * n, n[:n_dt] / self.T + sd * dn
        tt = t.unsqueeze(-1)
        if self.ansatz is Ansatz.NOMINAL:
            base, dbase = (nominal_flow(t, x0, u, self._require_airframe(), self.ode)
                           if f0 is None else f0)
            return (base + tt * s * n,
                    dbase[:n_dt] + sd * (2.0 * n[:n_dt] + tt[:n_dt] * dn))
        if f0 is None:
            f0 = self._ode(x0, u)
        return (x0 + tt * (f0 + s * n),
                f0[:n_dt] + sd * (2.0 * n[:n_dt] + tt[:n_dt] * dn))

    def n_params(self) -> int:
        return sum(p.numel() for p in self.parameters())

    def architecture(self) -> dict:
        return {"kind": "mlp", "activation": "tanh", "hidden": list(self.hidden),
                "n_in": self.n_in, "n_out": NX, "position_input": self.position_input,
                "T": self.T, "ansatz": self.ansatz.value, "flow_map": self.ansatz.flow_map}


class _TangentMLP(torch.autograd.Function):
    """tanh MLP values at all rows of z and their derivative in input column 0 at the first
    ``n_dt`` rows, with the backward written out.

    Layout of every layer's activations: ``[values (n rows); tangents (n_dt rows)]`` in one
    tensor, so a layer is one GEMM forward (the bias added to the value rows) and one GEMM
    per gradient backward. With ``h = tanh(a)``, ``s = 1 - h^2`` and the tangent
    ``dh = s * da``, the chain rule gives ``g_da = s * g_dh`` and
    ``g_a = s * g_h - 2 h dh g_dh`` (``tanh_backward(g, h)`` is ``g * (1 - h^2)`` in one
    pass, ``s`` is never stored).
    """

    @staticmethod
    def forward(ctx, z, n_dt, w0, b0, *wb):
        n = z.shape[0]
        ws, bs = [w0, *wb[0::2]], [b0, *wb[1::2]]
        tbo = torch.ops.aten.tanh_backward.grad_input  # tbo(g, h) = g * (1 - h^2)
        # first layer: the input tangent is e_0, so the pre-activation tangent is w0[:, 0]
        a = torch.empty(n + n_dt, w0.shape[0], dtype=z.dtype)
        torch.addmm(b0, z, w0.T, out=a[:n])
        torch.tanh(a[:n], out=a[:n])
        tbo(w0[:, 0].expand(n_dt, -1), a[:n_dt], grad_input=a[n:])
        acts = [a]
        for w, b in zip(ws[1:-1], bs[1:-1]):
            h = acts[-1]
            a = torch.mm(h, w.T)
            a[:n] += b
            torch.tanh(a[:n], out=a[:n])
            tbo(a[n:], a[:n_dt], grad_input=a[n:])
            acts.append(a)
        out = torch.mm(acts[-1], ws[-1].T)
        out[:n] += bs[-1]
        ctx.n, ctx.n_dt = n, n_dt
        ctx.save_for_backward(z, *ws, *acts)
        return out

    @staticmethod
    def backward(ctx, g_out):
        n, n_dt = ctx.n, ctx.n_dt
        z, *rest = ctx.saved_tensors
        nl = (len(rest) + 1) // 2
        ws, acts = rest[:nl], rest[nl:]
        tbo = torch.ops.aten.tanh_backward.grad_input
        g_out = g_out.contiguous()
        grads = [None] * (2 * nl)
        grads[-2] = g_out.T @ acts[-1]
        grads[-1] = g_out[:n].sum(0)
        g = g_out @ ws[-1]  # gradient of the last activations, [values; tangents]
        ga = None  # [g_a on the value rows; g_da]; g and ga are reused while widths agree
        for i in range(nl - 2, -1, -1):
            h = acts[i]
            if ga is None or ga.shape != g.shape:
                ga = torch.empty_like(g)
                gv, gt = ga[:n], ga[n:]
            hv, dh = h[:n_dt], h[n:]
            g_dh = g[n:]
            torch.mul(g_dh, dh, out=gt)  # h dh g_dh, parked in the g_da rows
            gt *= hv
            tbo(g[:n], h[:n], grad_input=gv)
            gv[:n_dt].add_(gt, alpha=-2.0)
            tbo(g_dh, hv, grad_input=gt)
            if i > 0:
                grads[2 * i] = ga.T @ acts[i - 1]
                grads[2 * i + 1] = gv.sum(0)
                if ws[i].shape[1] == g.shape[1]:
                    torch.mm(ga, ws[i], out=g)
                else:  # the next layer down is of another width
                    g = ga @ ws[i]
            else:
                gw0 = gv.T @ z
                gw0[:, 0] += gt.sum(0)
                grads[0] = gw0
                grads[1] = gv.sum(0)
        return (None, None, *grads)


FlowMap = Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]


def time_jvp(phi: FlowMap, t: torch.Tensor, x0: torch.Tensor, u: torch.Tensor
             ) -> tuple[torch.Tensor, torch.Tensor]:
    """``(phi(t; x0, u), d phi/dt)`` for any differentiable flow map by ``torch.func.jvp``.

    The tangent is 1 on every t (t has shape (n,) and points are independent), so one JVP
    gives the time derivative of all 13 outputs at all points; gradients with respect to the
    parameters flow through both outputs (double-backward through forward mode).
    """
    return jvp(lambda tt: phi(tt, x0, u), (t,), (torch.ones_like(t),))


def physics_residual(phi: torch.Tensor, dphi_dt: torch.Tensor, u: torch.Tensor,
                     airframe: Airframe, f_hat: torch.Tensor | None = None,
                     ode: Ode | None = None) -> torch.Tensor:
    """``dphi/dt - (f(phi, u) + f_hat)`` with f the nominal ODE (paper Eq. 8, 9, 10), or
    ``ode`` where given (:func:`base_ode`)."""
    f = base_ode(airframe, ode)(phi, u)
    if f_hat is not None:
        f = f + f_hat
    return dphi_dt - f


def flow_residual(phi_fn: FlowMap, t, x0, u, airframe: Airframe, f_hat=None) -> torch.Tensor:
    """Physics residual of a flow map at collocation points (JVP + :func:`physics_residual`)."""
    phi, dphi = time_jvp(phi_fn, t, x0, u)
    return physics_residual(phi, dphi, u, airframe, f_hat)


def rk4_flow(airframe: Airframe, substeps: int = 200) -> FlowMap:
    """A differentiable flow map built from RK4 of the nominal ODE (``substeps`` steps of t/n).

    A reference "exact" solution for tests: its residual under :func:`flow_residual` is
    O((t/n)^4), ~1e-12 for the default.
    """
    def phi(t, x0, u):  # t (B,) -> a per-sample step, broadcast over the 13 states
        return rk4(lambda x, uu: nominal_ode(x, uu, airframe), x0, u, t.unsqueeze(-1), substeps)
    return phi


# ------------------------------------------------------------------ model files
# PINN model files: safetensors weights + a JSON header in the safetensors metadata.
#
# Layout: one ``.safetensors`` file (no pickle anywhere). Tensors: every entry of the network's
# ``state_dict`` (weights, biases and the normalisation buffers ``in_mean``, ``in_std``,
# ``out_mean``, ``out_scale``), all float64. Metadata (strings):
#   * ``rampnet.header``: JSON with ``format``, ``architecture`` (hidden widths, activation,
#     inputs, T, ``ansatz``: "taylor" or "increment"; absent means "increment"), ``T``,
#     ``airframe`` (dict), ``state_layout``, ``training`` (config and summary),
#     ``data_sha256``, ``rampnet_version``, ``tensors_sha256`` (sha256 over the sorted tensor
#     names, dtypes, shapes and bytes) and free-form ``extra``;
#   * ``rampnet.header_sha256``: sha256 of the header string itself, so a flipped bit in the
#     header (e.g. in a number) is caught even where it leaves valid JSON.
# Reading, writing and every check are those of :mod:`rampnet.safefile`, shared with
# the KNODE and GP files.
MODEL_FORMAT = "rampnet.pinn/1"


def save_pinn(path: str | os.PathLike, net: PinnNet, airframe: Airframe, *,
              training: dict | None = None, data_sha256: str | None = None,
              extra: dict | None = None, fmt: str = MODEL_FORMAT) -> Path:
    """Write the network and its provenance to ``path`` atomically; returns the path.
    ``fmt``: the format string (another model built on the PINN network names its own)."""
    arrays = {k: v.detach().to(torch.float64).cpu().contiguous().numpy()
              for k, v in net.state_dict().items()}
    return save_model_file(path, fmt, arrays, airframe, net.T, training=training,
                           data_sha256=data_sha256, architecture=net.architecture(),
                           extra=extra or {})


def load_pinn(path: str | os.PathLike, airframe: Airframe | None = None,
              T: float | None = None, fmt: str = MODEL_FORMAT) -> tuple[PinnNet, dict]:
    """Read a model file of format ``fmt``; returns ``(net, header)``, the net in float64
    and eval mode."""
    arrays, header = load_model_file(path, fmt, airframe=airframe, T=T)
    arch = header.get("architecture", {})
    try:
        ansatz = arch.get("ansatz", "increment")  # files before the "taylor" ansatz
        net = PinnNet(float(header["T"]), tuple(arch["hidden"]), bool(arch["position_input"]),
                      dtype=torch.float64, ansatz=ansatz,
                      airframe=airframe if airframe is not None
                      else Airframe.from_dict(header["airframe"]))
        net.load_state_dict({k: torch.from_numpy(np.array(v)) for k, v in arrays.items()},
                            strict=True)
    except Exception as exc:
        raise ModelFileError(f"model file {path}: weights do not fit the architecture "
                             f"({type(exc).__name__}: {exc})") from None
    net.eval()
    for p in net.parameters():
        p.requires_grad_(False)
    return net, header
