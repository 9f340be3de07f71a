"""Methods written as CasADi expressions of one state vector (observer, params): their
Python path as buffered CasADi calls, and their C step generated from the same expressions.

A :class:`SymbolicMethod` supplies its linear estimate's maths (``prior_lin``,
``updated_lin``, ``stage_corrections``); this module builds from them, once per model:

* ``update(xo, ub, x, c, s) -> (s+, code)``: the prediction ``S(xo, ub) + c`` (S the
  model's symbolic step or base step, c the value of its numeric part), the residual ``y``
  of the measured ``x``, its checks and the update (``code``: :mod:`.window`'s; a
  non-finite update resets to the prior :attr:`SymbolicMethod.s0`);
* ``offsets(s[, X, U]) -> (D, clipped, a0, A)``: the per-stage state offsets D (13 x N) of
  the clipped correction, whether any component was clipped, the clipped correction at
  stage 0 (6) and the unclipped one (6 x N); and the two fused.

The estimator's whole state is one vector ``s``: the linear estimate and its covariance
(``n_lin`` and ``n_lin_cov`` entries), then the angular filter's estimate (3) and
covariance (3) (:mod:`.kalman`).

Python path: NumPy's ~2-5 us per call made the adapter ~25 such calls, several times the
arithmetic, so each function is one compiled call on fixed buffers (:class:`Buffered`). C
step: the same step is still ~25 NumPy calls around those, so :func:`native_step` builds
the whole control step (window, checks, update, offsets, record) as one C call: the
CasADi-generated code of the functions above and ``c/symbolic_step.c`` (the results are the
Python path's). Where it cannot be built the Python path runs (the reason logged once).
"""
from __future__ import annotations

import ctypes
import logging

import casadi as ca
import numpy as np

from rampnet.control.adapt.base import Method
from rampnet.control.adapt.kalman import kf_update
from rampnet.control.adapt.window import (REJECTED_GATE, REJECTED_NONFINITE, RESET, T_TOL,
                                          UPDATED, Ring, RingStep, c_call, c_source, renamed)
from rampnet.native import load_compiled
from rampnet.quadrotor.dynamics import NU, NX

log = logging.getLogger(__name__)

#: the C files of the step (``c/``), compiled after the generated functions
C_FILES = ("window.c", "symbolic_step.c")

__all__ = ["Buffered", "SymbolicMethod", "NativeStep", "native_step"]


def _all_finite(v):
    """1 where every entry of the CasADi vector v is finite, else 0 (NaN != NaN)."""
    ok = ca.logic_and(v == v, ca.fabs(v) < ca.inf)
    return ca.mmin(ok) if v.numel() > 1 else ok


class Buffered:
    """``fn`` evaluated through CasADi's buffer interface on fixed NumPy arrays (dense
    inputs and outputs, column-major): ``__call__(*arrays) -> outputs`` (views, valid until
    the next call). ``bound``: {input index: a contiguous float64 array} read in place on
    every call (no copy); ``__call__`` then takes the other inputs, in order."""

    def __init__(self, fn: ca.Function, bound: dict[int, np.ndarray] | None = None) -> None:
        self.fn = fn
        bound = bound or {}
        self.args = [bound[i] if i in bound else np.zeros(fn.nnz_in(i))
                     for i in range(fn.n_in())]
        self.res = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        self._copied = [a for i, a in enumerate(self.args) if i not in bound]
        self.buf, self.trig = fn.buffer()
        for i, a in enumerate(self.args):
            if a.dtype != np.float64 or not a.flags.c_contiguous or a.size != fn.nnz_in(i):
                raise ValueError(f"Buffered: input {i} of {fn.name()} wants a contiguous "
                                 f"float64 array of {fn.nnz_in(i)}")
            self.buf.set_arg(i, memoryview(a))
        for i, a in enumerate(self.res):
            self.buf.set_res(i, memoryview(a))

    def __call__(self, *arrays) -> list[np.ndarray]:
        for buf, a in zip(self._copied, arrays):
            buf[:] = a
        self.trig()
        return self.res


class SymbolicMethod(Method):
    """A method whose estimator is the vector :attr:`s` and whose update and correction are
    CasADi expressions (module docstring). A subclass sets ``n_lin``, ``n_lin_cov`` and
    ``points`` and writes :meth:`prior_lin`, :meth:`updated_lin` and
    :meth:`stage_corrections`."""

    #: entries of the linear estimate and of its covariance in s
    n_lin: int = 0
    n_lin_cov: int = 0
    #: whether the correction depends on the stage points (X, U): they are inputs
    points: bool = True

    # -- what a subclass writes -------------------------------------------------------
    def prior_lin(self) -> np.ndarray:
        """The linear part of the prior state (n_lin + n_lin_cov): estimate, covariance."""
        raise NotImplementedError

    def updated_lin(self, sv, y, xo, ub) -> list:
        """The linear estimate and its covariance (CasADi, in s's order) after the
        measurement y (3 linear residuals first) from (xo, ub), no gate, no reset."""
        raise NotImplementedError

    def stage_corrections(self, sv, w, X, U, n: int):
        """The unclipped correction A (6 x n) over n stages (X (13 x n), U (4 x n)), with
        ``w`` (3) the angular one."""
        raise NotImplementedError

    # -- built from them ------------------------------------------------------------------
    def __init__(self, settings, model, prediction) -> None:
        super().__init__(settings, model, prediction)
        s, step = settings, prediction.symbolic
        self.mass = float(model.airframe.mass)
        size = self.n_lin + self.n_lin_cov + 6
        self.ang = slice(self.n_lin + self.n_lin_cov, self.n_lin + self.n_lin_cov + 3)
        self.ang_cov = slice(self.ang.stop, self.ang.stop + 3)
        self._sym = ca.MX.sym if step is not None and not step.is_a("SXFunction") else ca.SX.sym
        sym = self._sym
        s0 = np.zeros(size)
        s0[:self.n_lin + self.n_lin_cov] = self.prior_lin()
        s0[self.ang_cov] = s.max_angular ** 2
        #: the estimator's state at its prior (what a reset returns to)
        self.s0 = s0
        #: the estimator's state, read in place by every call (update it only in place)
        self.s = s0.copy()
        ang = list(range(self.ang.start, self.ang.stop)) if s.angular else []
        self._estimate_idx = np.array(list(range(self.n_lin)) + ang, dtype=np.intp)

        xo, ub, x, c = sym("xo", NX), sym("ub", NU), sym("x", NX), sym("c", NX)
        sv = sym("s", size)
        pred = (step(xo, ub) if step is not None else 0) + c
        r = (x - pred) / self.dt
        y = ca.vertcat(r[7:10], r[10:13]) if s.angular else r[7:10]
        finite_y = _all_finite(y)
        gate_ok = ca.mmax(ca.fabs(y)) <= s.gate
        new = self._updated(sv, y, xo, ub)
        finite_new = _all_finite(new)
        ok = ca.logic_and(finite_y, gate_ok)
        s_next = ca.if_else(ok, ca.if_else(finite_new, new, ca.DM(s0)), sv)
        code = ca.if_else(finite_y, ca.if_else(gate_ok, ca.if_else(finite_new, UPDATED, RESET),
                                               REJECTED_GATE), REJECTED_NONFINITE)
        self._update_fn = ca.Function("adapt_update", [xo, ub, x, c, sv], [s_next, code])
        self._update = Buffered(self._update_fn, {4: self.s})
        self._offsets: dict[int, Buffered] = {}
        self._fused: dict[int, Buffered] = {}
        self._zero_c = np.zeros(NX)

    def _updated(self, sv, y, xo, ub):
        """The state after the measurement y (no gate, no reset)."""
        s = self.settings
        parts = self.updated_lin(sv, y, xo, ub)
        w, Pw = sv[self.ang], sv[self.ang_cov]
        if s.angular:
            w, Pw = kf_update(w, Pw, y[3:6], s.angular_process_std ** 2,
                              s.angular_measurement_std ** 2)
        return ca.vertcat(*parts, w, Pw)

    def offsets_function(self, n: int) -> ca.Function:
        """(s[, X, U]) -> (D, clipped, a0, A) over n stages."""
        s, sym = self.settings, self._sym
        sv = sym("s", self.s.shape[0])
        X, U = sym("X", NX, n), sym("U", NU, n)
        w = sv[self.ang] if s.angular else ca.DM.zeros(3)
        lim = ca.DM([s.max_acceleration] * 3 + [s.max_angular] * 3)
        A = self.stage_corrections(sv, w, X, U, n)
        limits = ca.repmat(lim, 1, n)
        clipped = ca.mmax(ca.fabs(A) > limits)
        Ac = ca.fmin(ca.fmax(A, -limits), limits)
        dt = self.dt
        z = ca.DM.zeros(4, n)
        D = ca.vertcat(0.5 * dt * dt * Ac[0:3, :], z, dt * Ac[0:3, :], dt * Ac[3:6, :])
        ins = [sv, X, U] if self.points else [sv]
        return ca.Function(f"adapt_offsets_{n}", ins, [D, clipped, Ac[:, 0], A])

    def fused_function(self, n: int) -> ca.Function:
        """(xo, ub, x, c, s[, X, U]) -> (s+, code, D, clipped, a0): the update, then the
        offsets of the updated estimate."""
        sym = self._sym
        ins = [sym("xo", NX), sym("ub", NU), sym("x", NX), sym("c", NX),
               sym("s", self.s.shape[0])]
        s_next, code = self._update_fn(*ins)
        points = [sym("X", NX, n), sym("U", NU, n)] if self.points else []
        D, clipped, a0, _ = self.offsets_function(n)(s_next, *points)
        return ca.Function(f"adapt_fused_{n}", ins + points, [s_next, code, D, clipped, a0])

    def _offsets_fn(self, n: int) -> Buffered:
        """:meth:`offsets_function` over n stages, buffered on :attr:`s`."""
        fn = self._offsets.get(n)
        if fn is None:
            fn = self._offsets[n] = Buffered(self.offsets_function(n), {0: self.s})
        return fn

    def _fused_fn(self, n: int) -> Buffered:
        """:meth:`fused_function` over n stages, buffered on :attr:`s`."""
        fn = self._fused.get(n)
        if fn is None:
            fn = self._fused[n] = Buffered(self.fused_function(n), {4: self.s})
        return fn

    def _call_offsets(self, X, U):
        fn = self._offsets_fn(X.shape[0])
        if not self.points:
            return fn()
        # (n, 13) C-order is the (13, n) column-major buffer (ravel copies where it is not)
        return fn(X.ravel(), U.ravel())

    # -- the Method -----------------------------------------------------------------------
    def reset(self) -> None:
        self.s[:] = self.s0

    def update(self, point, x: np.ndarray) -> int:
        """Update :attr:`s` from the transition ``point`` -> x; returns the code."""
        c = self.prediction.numeric_at(point)
        s_next, code = self._update(*point, x, self._zero_c if c is None else c)
        self.s[:] = s_next
        return int(code[0])

    def update_offsets(self, point, x, X, U, h=None):
        """:meth:`update` then :meth:`offsets` in one call: (code, D, clipped, a0), D and a0
        views valid until the next call."""
        fn = self._fused_fn(X.shape[0])
        c = self.prediction.numeric_at(point)
        c = self._zero_c if c is None else c
        if self.points:
            s_next, code, D, clipped, a0 = fn(*point, x, c, X.ravel(), U.ravel())
        else:
            s_next, code, D, clipped, a0 = fn(*point, x, c)
        self.s[:] = s_next
        return int(code[0]), D.reshape(X.shape[0], NX), bool(clipped[0]), a0

    def offsets(self, X, U, h=None):
        """(D (n, 13) a copy, clipped, a0 (6) a view valid until the next call)."""
        D, clipped, a0, _ = self._call_offsets(X, U)
        return D.reshape(X.shape[0], NX).copy(), bool(clipped[0]), a0

    def acceleration(self, X, U, h=None) -> np.ndarray:
        return self._call_offsets(X, U)[3].reshape(X.shape[0], 6).copy()

    def estimate(self, a0) -> np.ndarray:
        return self.s[self._estimate_idx]

    def native_step(self, n: int, ring: Ring, counts: np.ndarray, entry):
        return native_step(self, n, ring, counts, entry)


class NativeStep(RingStep):
    """The C step of one :class:`SymbolicMethod` over n stages, on the state ``method.s``,
    the counters ``counts`` (5, float64, :data:`~.window.COUNTS`) and the window ``ring``.
    Build it with :func:`native_step` (None where it cannot be built)."""

    def __init__(self, lib: ctypes.CDLL, method: SymbolicMethod, n: int, ring: Ring,
                 counts: np.ndarray, entry=None) -> None:
        self.lib, self.method, self.n, self.ring, self.counts = lib, method, n, ring, counts
        s = method.s
        #: the prediction's numeric part, evaluated between two C calls (None: 0 or entry)
        self.numeric = method.prediction.numeric
        self.X, self.U = np.zeros((n, NX)), np.zeros((n, NU))
        self.D, self.a0, self.A = np.zeros((n, NX)), np.zeros(6), np.zeros(6 * n)
        self.x, self.u = np.zeros(NX), np.zeros(NU)
        self.s_next, self.c = np.zeros(s.shape[0]), np.zeros(NX)
        self.xo, self.ub = np.zeros(NX), np.zeros(NU)
        self.points = method.points
        self.par = np.array([method.dt, T_TOL, s.shape[0]])
        sizes = np.zeros(8, dtype=np.int64)
        lib.rampnet_adapt_work.argtypes = [ctypes.c_void_p]
        lib.rampnet_adapt_work.restype = ctypes.c_int
        lib.rampnet_adapt_work(sizes.ctypes.data)
        if max(sizes[0], sizes[1], sizes[4], sizes[5]) > 16:
            raise RuntimeError("the adapter's functions take more than 16 arguments")
        self.w = np.zeros(int(max(sizes[3], sizes[7], 1)))
        self.iw = np.zeros(int(max(sizes[2], sizes[6], 1)), dtype=np.int64)
        arrays = (ring.t, ring.x, ring.u, ring.idx, s, self.X, self.U, self.D, self.a0,
                  counts, self.x, self.u, self.par, self.w, self.iw, self.s_next, self.A,
                  self.c, self.xo, self.ub)
        addresses = [a.ctypes.data for a in arrays] + [None] * 5
        #: the BLAS limit around a model's compiled entry (None: no entry)
        self._entry_limit = None
        if entry is not None:  # (fn, arg, x (1, 13), u (1, 4), c (1, 13), h, BLAS limit)
            fn, arg, ex, eu, ec, _, self._entry_limit = entry
            addresses[20:] = [fn, arg, ex.ctypes.data, eu.ctypes.data, ec.ctypes.data]
            arrays = (*arrays, ex, eu, ec)
        self._keep = arrays
        self.table = (ctypes.c_void_p * len(addresses))(*addresses)
        self._bind_ring(lib)
        self._step = c_call(lib, "rampnet_adapt_step", ctypes.c_double)
        self._update = c_call(lib, "rampnet_adapt_update", ctypes.c_int)
        self._step_entry = c_call(lib, "rampnet_adapt_step_entry", ctypes.c_double)
        self._address = ctypes.addressof(self.table)

    def step(self, t: float, x: np.ndarray, X: np.ndarray, U: np.ndarray, h=None
             ) -> np.ndarray:
        """The update from the window ending at (t, x) and the offsets at X (n, 13), U (n, 4):
        D (n, 13), a view valid until the next call. The prediction's numeric part is
        evaluated at the window's start between two C calls (none: one C call, the part is
        0); built with the model's compiled ``entry``, it comes from that inside one C
        call instead."""
        self.x[:] = x
        if self.points:
            self.X[:] = X
            self.U[:] = U
        if self._entry_limit is not None:
            with self._entry_limit():
                code = self._step_entry(self._address, t)
        elif self.numeric is None:
            code = self._step(self._address, t)
        else:
            have = self._window(self._address, t)
            if have:
                self.c[:] = self.numeric(self.xo[None], self.ub[None])[0]
            code = self._update(self._address, have)
        if code < 0:
            raise RuntimeError("the compiled adapter step failed")
        return self.D


def native_step(method: SymbolicMethod, n: int, ring: Ring, counts: np.ndarray, entry=None
                ) -> NativeStep | None:
    """The C step of ``method`` over n stages, or None (no compiler, a failed build: logged
    once per source, cache folder and compiler, :func:`rampnet.native.load_compiled`; the
    Python path runs). ``entry``: the model's compiled correction
    (:meth:`~rampnet.models.base.DynamicsModel.correction_entry`) for the prediction's
    numeric part, or None."""
    cg = ca.CodeGenerator("rampnet_adapt.c", {"with_header": False})
    cg.add(renamed(method.fused_function(n), "rn_fused"))
    cg.add(renamed(method.offsets_function(n), "rn_offsets"))
    lib = load_compiled(cg.dump() + c_source(*C_FILES), "rampnet-adapt",
                        lambda path: ctypes.CDLL(str(path)), what="compiled adapter step",
                        log=log)
    return None if lib is None else NativeStep(lib, method, n, ring, counts, entry)
