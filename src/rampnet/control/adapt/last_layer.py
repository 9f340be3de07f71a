"""``last-layer``: ``a_lin = Theta^T [h(x, u), 1]``, h the network's last hidden features
(:meth:`DynamicsModel.last_features`), Theta ((H + 1) x 3) by RLS with one covariance shared
by the three outputs (Neural-Fly's law), forgetting, a covariance bound and a bound on
|Theta| (projection: scaled back onto the ball). For the network models (ramp-net, knode).

The reference is the Python path here (NumPy: :class:`SharedRls`, the angular
:class:`~rampnet.control.adapt.kalman.RandomWalkKf`). The C step (:class:`LastLayerStep`,
``c/last_layer_step.c``) is the whole control step in one call: the window, the
prediction's symbolic part (CasADi-generated), the residual's checks, the angular filter
(generated from :func:`~rampnet.control.adapt.kalman.kf_update`), the shared RLS
(``c/shared_rls.c``) and the offsets; on a hybrid model (RAMP-Net) with the network's
compiled forward pass at the window's start inside it
(:meth:`~rampnet.models.base.DynamicsModel.correction_entry`), on any other model two calls
with the features (and the prediction's numeric part) computed between them. The same step
in Python is ~40 NumPy calls with the caches cold after the solver (~0.3 ms a control step
on the 2-core box). Both paths work on the same arrays (the window, the RLS's P and Theta,
the filter's x and P), so either can take the next step; equal to 1e-12
(``tests/test_adaptation.py``).
"""
from __future__ import annotations

import ctypes
import logging

import casadi as ca
import numpy as np
from scipy.linalg import blas

from rampnet.blas import BlasLimit, rescan as rescan_blas
from rampnet.control.adapt.base import Method
from rampnet.control.adapt.kalman import RandomWalkKf, kf_function
from rampnet.control.adapt.window import (RESET, T_TOL, UPDATED, Ring, RingStep, c_call,
                                          c_source, renamed)
from rampnet.errors import ConfigError
from rampnet.models.stage_map import StageMap
from rampnet.native import load_compiled, package_sources
from rampnet.quadrotor.dynamics import NU, NX

log = logging.getLogger(__name__)

__all__ = ["LastLayer", "LastLayerStep", "SharedRls", "last_layer_step", "rls_step"]

#: the C files (``c/``) of the RLS step built alone (SharedRls's C update), and its flags
RLS_FILES, RLS_FLAGS = ("shared_rls.c",), ("-O3", "-fno-math-errno")
#: the C files of the whole step, compiled after the generated functions (and, for a model
#: with no symbolic step, :data:`NO_STAGE` first)
C_FILES, NO_STAGE = ("window.c", "shared_rls.c", "last_layer_step.c"), "no_stage.c"


def _bind_rls(path) -> object:
    fn = ctypes.CDLL(str(path)).rampnet_shared_rls
    fn.argtypes = [ctypes.c_int, ctypes.c_int, *[ctypes.c_void_p] * 4,
                   *[ctypes.c_double] * 4, ctypes.c_void_p]
    fn.restype = ctypes.c_int
    return fn


def rls_step():
    """The compiled RLS step ``f(n, m, P, Theta, phi, y, lam, r2, prior2, bound, work) ->
    ok`` (``c/shared_rls.c``; arrays as ctypes addresses of C-contiguous float64), or None
    where it cannot be built here (the reason logged once per cache folder and compiler,
    :func:`rampnet.native.load_compiled`)."""
    source = package_sources(__package__, *(f"c/{n}" for n in RLS_FILES))
    return load_compiled(source, "rampnet-shared-rls", _bind_rls, RLS_FLAGS,
                         what="last-layer RLS in C", log=log, instead="the NumPy update runs")


def address(a: np.ndarray) -> int:
    """The data address of a C-contiguous float64 array (ValueError otherwise)."""
    if a.dtype != np.float64 or not a.flags.c_contiguous:
        raise ValueError("a C-contiguous float64 array is required")
    return a.ctypes.data


class SharedRls:
    """RLS of ``y = Theta^T phi`` (phi (n,), y (m,)) with one covariance P (n, n) for the m
    outputs (Neural-Fly), forgetting, each diagonal of the covariance bounded by its prior,
    and Theta projected onto the Frobenius ball of radius ``bound``. One C call per update
    (:func:`rls_step`) where it builds, else NumPy, the reference (also for a P or Theta
    replaced by an array of another layout)."""

    def __init__(self, n: int, m: int, prior: float, r: float, forgetting: float,
                 bound: float, compiled: bool = True) -> None:
        self.n, self.m, self.prior2 = n, m, prior * prior
        self.r2, self.lam, self.bound = r * r, forgetting, bound
        self._c = rls_step() if compiled else None
        rescan_blas()  # scipy's BLAS (the NumPy update's dger) among the libraries limited
        #: one BLAS thread for the NumPy update's 129 x 129 products (:mod:`rampnet.blas`:
        #: several threads stall them on a busy machine)
        self._blas = BlasLimit(1)
        self.Theta, self.P = np.zeros((n, m)), np.zeros((n, n))
        if self._c is not None:
            self._io = np.zeros(n + m + 2 * n)  # phi, y, the C step's work
            self._phi, self._y = self._io[:n], self._io[n:n + m]
            io = address(self._io)
            self._args = (n, m, address(self.P), address(self.Theta), io, io + 8 * n,
                          self.lam, self.r2, self.prior2, self.bound, io + 8 * (n + m))
            self._bound_to = (self.P, self.Theta)
        self.reset()

    def reset(self) -> None:
        """Theta to 0, P to the prior, in place (a compiled step holds them)."""
        self.Theta[...] = 0.0
        self.P[...] = 0.0
        np.fill_diagonal(self.P, self.prior2)

    def update(self, phi: np.ndarray, y: np.ndarray) -> bool:
        """One update in place; whether P and Theta are finite after it."""
        if self._c is not None and self._bound_to[0] is self.P and self._bound_to[1] is self.Theta:
            self._phi[:] = phi
            self._y[:] = y
            return bool(self._c(*self._args))
        with self._blas:
            return self._update_numpy(phi, y)

    def _update_numpy(self, phi: np.ndarray, y: np.ndarray) -> bool:
        P = self.P
        Pphi = P @ phi
        K = Pphi / (self.lam * self.r2 + phi @ Pphi)
        self.Theta += np.outer(K, y - phi @ self.Theta)
        norm = np.linalg.norm(self.Theta)
        if norm > self.bound:
            self.Theta *= self.bound / norm
        # P <- (P - K Pphi^T) / lam, in place: P.T is P's Fortran-order view, so BLAS's
        # rank-1 update writes P itself (NumPy has no in-place outer-product update)
        out = blas.dger(-1.0, Pphi, K, a=P.T, overwrite_a=True)
        if not np.may_share_memory(out, P):  # f2py copied: a P not C-contiguous float64
            P[...] = out.T
        # bound each diagonal by the prior, shrinking only the directions beyond it (a
        # global scale would also kill the gain of the excited directions)
        scale = np.maximum(P.diagonal() / (self.lam * self.prior2), 1.0)
        if scale.max() > 1.0:  # P_ij / (lam r_i r_j), r = sqrt(scale): two row/column scalings
            w = 1.0 / np.sqrt(self.lam * scale)
            P *= w[:, None]
            P *= w
        else:
            P /= self.lam
        return bool(np.isfinite(norm) and np.isfinite(P).all())


class LastLayer(Method):
    """The shared RLS of the last layer (:attr:`rls`) and the angular filter (:attr:`kf`).
    Its estimate is its correction at the current state (stage 0 of the last step)."""

    names = ("a_x", "a_y", "a_z")

    def __init__(self, settings, model, prediction) -> None:
        super().__init__(settings, model, prediction)
        s = settings
        h = model.last_features(np.zeros((1, NX)), np.zeros((1, 4)))
        if h is None:
            raise ConfigError("adapt.method", s.method, f"observer or params: model "
                              f"{model.name!r} has no last hidden layer (last-layer "
                              "adaptation is for the network models: ramp-net, knode)")
        self.rls = SharedRls(h.shape[1] + 1, 3, s.prior_std, s.measurement_std,
                             s.forgetting, 4.0 * s.max_acceleration)
        self.kf = RandomWalkKf(3, s.angular_process_std, s.angular_measurement_std,
                               s.max_angular)
        step = prediction.symbolic
        #: S over one stage through a buffered CasADi map (~100x the NumPy ODE's speed)
        self._stage = StageMap(step) if step is not None else None

    def reset(self) -> None:
        self.kf.reset()
        self.rls.reset()

    def point(self, x_old: np.ndarray, u_bar: np.ndarray):
        """(the prediction's numeric part (1, 13) or None, the features (1, H)) at the
        window's start (1, 13), (1, 4): on a hybrid model from one network pass. The Python
        update, and the C step without a compiled entry between two calls, ask for them."""
        model, pred = self.model, self.prediction
        if pred.hybrid:
            return model.correction_and_features(x_old, u_bar)
        c = None if pred.numeric is None else pred.numeric(x_old, u_bar)
        return c, model.last_features(x_old, u_bar)

    def update(self, point, x: np.ndarray) -> int:
        x_old, u_bar = point
        c, h = self.point(x_old[None], u_bar[None])
        c, h = (None if c is None else c[0]), h[0]
        # S (0 where the model has no symbolic step: the prediction is then c alone)
        pred = (0.0 if self._stage is None
                else self._stage(x_old[None], u_bar[None], copy=False)[0][0])
        pred = pred + c if c is not None else pred
        y = self.residual(x, pred)
        code = self.rejected(y)
        if code is not None:
            return code
        if self.settings.angular:
            self.kf.update(y[3:])
        finite = self.rls.update(np.append(h, 1.0), y[:3])
        finite = finite and bool(np.isfinite(self.kf.x).all() and np.isfinite(self.kf.P).all())
        if not finite:
            self.reset()
        return UPDATED if finite else RESET

    def acceleration(self, X, U, h=None) -> np.ndarray:
        a = np.zeros((X.shape[0], 6))
        h = self.model.last_features(X, U) if h is None else h
        a[:, :3] = h @ self.rls.Theta[:-1] + self.rls.Theta[-1]
        if self.settings.angular:
            a[:, 3:] = self.kf.x
        return a

    def estimate(self, a0) -> np.ndarray:
        ang = self.kf.x if self.settings.angular else np.zeros(0)
        return np.concatenate([a0[:3], ang])

    def native_step(self, n: int, ring: Ring, counts: np.ndarray, entry):
        return last_layer_step(self, n, ring, counts, entry)


class LastLayerStep(RingStep):
    """The C step of one :class:`LastLayer` over n stages, on its window ``ring``, counters
    ``counts`` (5), RLS (P, Theta: C-contiguous, updated in place) and angular filter (x, P:
    in place). Build it with :func:`last_layer_step`."""

    def __init__(self, lib: ctypes.CDLL, method: LastLayer, n: int, ring: Ring,
                 counts: np.ndarray, entry=None) -> None:
        s, rls, kf = method.settings, method.rls, method.kf
        H = rls.n - 1
        self.lib, self.n, self.H = lib, n, H
        self.ring, self.rls, self.kf = ring, rls, kf
        self._point, self._model = method.point, method.model
        self.bound = (rls.P, rls.Theta, kf.x, kf.P)
        sizes = np.zeros(8, dtype=np.int64)
        lib.rampnet_ll_work.argtypes, lib.rampnet_ll_work.restype = [ctypes.c_void_p], ctypes.c_int
        lib.rampnet_ll_work(sizes.ctypes.data)
        if sizes[0] > 2 or sizes[1] > 1 or sizes[4] > 3 or sizes[5] > 2:
            raise RuntimeError("a generated function of the step takes more inputs or outputs "
                               "than its call gives")
        self.w = np.zeros(max(int(sizes[3]), int(sizes[7]), 1))
        self.iw = np.zeros(max(int(sizes[2]), int(sizes[6]), 1), dtype=np.int64)
        self.x, self.u = np.zeros(NX), np.zeros(NU)
        self.xo, self.ub = np.zeros(NX), np.zeros(NU)
        self.D, self.a0 = np.zeros((n, NX)), np.zeros(6)
        self.c, self.pred = np.zeros(NX), np.zeros(NX)
        self.h_point, self.h_stages = np.zeros(H), np.zeros((n, H))
        self.work = np.zeros(3 * (H + 1))
        self.par = np.array([method.dt, T_TOL])
        self.lp = np.array([s.gate, s.max_acceleration, s.max_angular, s.max_angular ** 2,
                            float(s.angular), H, n, rls.lam, rls.r2, rls.prior2, rls.bound,
                            float(method.prediction.symbolic is not None)])
        slots = {0: ring.t, 1: ring.x, 2: ring.u, 3: ring.idx, 7: self.D, 8: self.a0,
                 9: counts, 10: self.x, 11: self.u, 12: self.par, 18: self.xo, 19: self.ub,
                 20: self.lp, 21: rls.P, 22: rls.Theta, 23: kf.x, 24: kf.P, 25: self.h_point,
                 26: self.h_stages, 27: self.work, 28: self.w, 29: self.iw, 30: self.pred,
                 31: self.c}
        #: the BLAS limit around the model's compiled entry (None: no entry)
        self._entry_limit = None
        addresses = {}
        if entry is not None:  # (fn, arg, x (1, 13), u (1, 4), c (1, 13), h (1, H), limit)
            fn, arg, ex, eu, ec, eh, self._entry_limit = entry
            if eh is None or eh.shape != (1, H):
                raise RuntimeError("the model's entry gives no features of width H")
            addresses = {32: fn, 33: arg}
            slots.update({34: ex, 35: eu, 36: ec, 37: eh})
        for a in slots.values():
            if not a.flags.c_contiguous:
                raise RuntimeError("an array of the step is not C-contiguous")
        addresses.update({i: a.ctypes.data for i, a in slots.items()})
        self._keep = tuple(slots.values())
        self.table = (ctypes.c_void_p * 38)(*(addresses.get(i) for i in range(38)))
        self._address = ctypes.addressof(self.table)
        self._bind_ring(lib)
        self._update = c_call(lib, "rampnet_ll_update", ctypes.c_int)
        self._step_entry = c_call(lib, "rampnet_ll_step_entry", ctypes.c_double)

    def intact(self) -> bool:
        """Whether the RLS and the filter still hold the arrays this step was bound to."""
        P, Theta, x, Pk = self.bound
        return (self.rls.P is P and self.rls.Theta is Theta and self.kf.x is x
                and self.kf.P is Pk)

    def step(self, t: float, x: np.ndarray, X: np.ndarray, U: np.ndarray,
             h_stages: np.ndarray | None = None) -> np.ndarray:
        """The update from the window ending at (t, x) and the offsets at the stages' features
        ``h_stages`` (n, H; None: the model's at X (n, 13), U (n, 4)): D (n, 13), a view
        valid until the next call. The numeric part of the prediction and the features at
        the window's start come from the method's ``point`` between two C calls, or (built
        with the model's compiled entry) from that inside one C call."""
        h_stages = self._model.last_features(X, U) if h_stages is None else h_stages
        self.x[:] = x
        self.h_stages[:] = h_stages
        if self._entry_limit is not None:
            with self._entry_limit():
                code = self._step_entry(self._address, t)
        else:
            have = self._window(self._address, t)
            if have:
                c, h = self._point(self.xo[None], self.ub[None])
                self.h_point[:] = h[0]
                if c is not None:
                    self.c[:] = c[0]
            code = self._update(self._address, have)
        if code < 0:
            raise RuntimeError("the compiled last-layer step failed")
        return self.D


def last_layer_step(method: LastLayer, n: int, ring: Ring, counts: np.ndarray, entry=None
                    ) -> LastLayerStep | None:
    """The C step of ``method`` over n stages, with the symbolic part of its prediction
    generated (none: the prediction is the numeric part alone), or None (no compiler, a
    failed build: logged once per source, cache folder and compiler,
    :func:`rampnet.native.load_compiled`; the Python path runs). ``entry``: the model's
    compiled correction and features
    (:meth:`~rampnet.models.base.DynamicsModel.correction_entry`), or None."""
    s, stage = method.settings, method.prediction.symbolic
    cg = ca.CodeGenerator("rampnet_ll.c", {"with_header": False})
    if stage is not None:
        cg.add(renamed(stage, "rn_stage"))
    cg.add(kf_function("rn_kf", 3, s.angular_process_std ** 2,
                       s.angular_measurement_std ** 2))
    files = ((NO_STAGE,) if stage is None else ()) + C_FILES
    lib = load_compiled(cg.dump() + c_source(*files), "rampnet-last-layer",
                        lambda path: ctypes.CDLL(str(path)), ("-O3",),
                        what="compiled last-layer step", log=log)
    return None if lib is None else LastLayerStep(lib, method, n, ring, counts, entry)
