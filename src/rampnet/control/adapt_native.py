"""The compiled adapter's whole control step as one C call (observer and params of a model
with a symbolic step): the measurement window, the finiteness checks, the update and the
offsets, and the record of the command applied.

Written here because the same step in Python is ~25 NumPy calls around the two CasADi
calls of :mod:`rampnet.control.adapt_compiled`, each a few microseconds with the caches
cold after the solver (~0.15 ms a control step on the 2-core box, where the arithmetic is
~10 us). The C source is the CasADi-generated code of the adapter's functions (the same
expressions: the results are those of :class:`~rampnet.control.adapt_compiled.AdapterCore`)
and a wrapper of ~60 lines, built once per expression into the rampnet build cache
(:mod:`rampnet.native`). Where it cannot be built the Python path runs (the reason logged
once).

The window rows live in the NumPy arrays of :class:`Ring`, which the Python path reads and
writes too: both paths see one window.
"""
from __future__ import annotations

import ctypes
import logging

import casadi as ca
import numpy as np

from rampnet.native import compiled_library, default_cache_root
from rampnet.quadrotor.dynamics import NU, NX

log = logging.getLogger(__name__)

#: the counters, in the order of the C array
COUNTS = ("updates", "resets", "rejected_gate", "rejected_nonfinite", "clipped")
#: the window's time tolerance (s): a recorded time within it of t - dt starts the window
T_TOL = 1e-6

#: the window's C functions (record, window, the window with a model's compiled entry) on
#: the pointer table ``p``: [0] t (cap),
#: [1] x (cap x 13), [2] u (cap x 4), [3] long long [start, end, cap], [9] counts (5),
#: [10] x_in (13), [11] u_in (4), [12] par [dt, tol, ...], [18] xo (13), [19] ub (4): the
#: window's start (shared with :mod:`rampnet.control.adapt_last_layer`)
RING_SOURCE = r"""
#include <float.h>
#include <math.h>
#include <string.h>

static int rn_all_finite(const double *v, int n)
{
    for (int i = 0; i < n; i++)
        if (!(fabs(v[i]) <= DBL_MAX)) return 0;
    return 1;
}

int rampnet_adapt_record(void **p, double t)
{
    double *rt = (double *)p[0], *rx = (double *)p[1], *ru = (double *)p[2];
    long long *ix = (long long *)p[3];
    const double *x = (const double *)p[10], *u = (const double *)p[11];
    if (ix[1] > ix[0] && t <= rt[ix[1] - 1]) ix[0] = ix[1] = 0;  /* time went back */
    if (!rn_all_finite(x, 13) || !rn_all_finite(u, 4)) return 0;
    if (ix[1] == ix[2]) {  /* full: the newest half to the front */
        long long keep = ix[1] - ix[0];
        if (keep > ix[2] / 2) { ix[0] = ix[1] - ix[2] / 2; keep = ix[1] - ix[0]; }
        memmove(rt, rt + ix[0], keep * sizeof(double));
        memmove(rx, rx + 13 * ix[0], 13 * keep * sizeof(double));
        memmove(ru, ru + 4 * ix[0], 4 * keep * sizeof(double));
        ix[0] = 0; ix[1] = keep;
    }
    long long i = ix[1];
    rt[i] = t;
    memcpy(rx + 13 * i, x, 13 * sizeof(double));
    memcpy(ru + 4 * i, u, 4 * sizeof(double));
    ix[1] = i + 1;
    return 1;
}

/* the window of the model step ending at (t, x_in): 1 and its start state and mean
   command in p[18], p[19]; 0 where there is none (a non-finite x_in counted) */
int rampnet_adapt_window(void **p, double t)
{
    double *rt = (double *)p[0], *rx = (double *)p[1], *ru = (double *)p[2];
    long long *ix = (long long *)p[3];
    double *counts = (double *)p[9], *par = (double *)p[12];
    double *xo = (double *)p[18], *ub = (double *)p[19];
    if (!rn_all_finite((const double *)p[10], 13)) {
        counts[3] += 1.0;
        return 0;
    }
    double t0 = t - par[0];
    long long i = ix[0];
    while (i < ix[1] && rt[i] < t0 - par[1]) i++;
    ix[0] = i;
    if (!(i < ix[1] && fabs(rt[i] - t0) <= par[1])) return 0;
    long long k = ix[1] - i;
    for (int j = 0; j < 4; j++) {
        double acc = ru[4 * i + j];
        for (long long r = i + 1; r < ix[1]; r++) acc += ru[4 * r + j];
        ub[j] = acc / (double)k;
    }
    memcpy(xo, rx + 13 * i, 13 * sizeof(double));
    return 1;
}

/* the window, then (where it has one) a model's compiled entry at its start: p[e] its
   function, p[e + 1] its argument, p[e + 2] its x (13), p[e + 3] its u (4), p[e + 4] the
   value (13) it writes, copied to c */
typedef void (*rn_entry_fn)(void *, int);
static int rn_window_entry(void **p, double t, int e, double *c)
{
    int have = rampnet_adapt_window(p, t);
    if (have) {
        memcpy(p[e + 2], p[18], 13 * sizeof(double));
        memcpy(p[e + 3], p[19], 4 * sizeof(double));
        ((rn_entry_fn)p[e])(p[e + 1], 1);
        memcpy(c, p[e + 4], 13 * sizeof(double));
    }
    return have;
}
"""

_WRAPPER = RING_SOURCE + r"""
/* p: the window's slots (RING_SOURCE), and [4] s (ns), [5] X (13 n), [6] U (4 n),
   [7] D (13 n), [8] a0 (6), [12] par [dt, tol, ns], [13] w, [14] iw, [15] s_next (ns),
   [16] A (6 n), [17] c (13: the prediction's numeric part, else 0) */

/* with a window (have): the update from it (prediction's numeric part in p[17]) and the
   offsets; else the offsets alone. Returns the update code (0: no update), -1 on failure */
int rampnet_adapt_update(void **p, int have)
{
    double *s = (double *)p[4], *counts = (double *)p[9], *par = (double *)p[12];
    double *w = (double *)p[13];
    long long *iw = (long long *)p[14];
    const int ns = (int)par[2];
    double clipped = 0.0, code = 0.0;
    const double *arg[16];
    double *res[16];
    if (have) {
        arg[0] = (const double *)p[18]; arg[1] = (const double *)p[19];
        arg[2] = (const double *)p[10]; arg[3] = (const double *)p[17];
        arg[4] = s; arg[5] = (const double *)p[5]; arg[6] = (const double *)p[6];
        res[0] = (double *)p[15]; res[1] = &code; res[2] = (double *)p[7];
        res[3] = &clipped; res[4] = (double *)p[8];
        if (rn_fused(arg, res, iw, w, 0)) return -1;
        memcpy(s, p[15], ns * sizeof(double));
        int c = (int)code;
        if (c == 1) counts[0] += 1.0;
        else if (c == 4) { counts[0] += 1.0; counts[1] += 1.0; }
        else if (c == 3) counts[2] += 1.0;
        else counts[3] += 1.0;
    } else {
        arg[0] = s; arg[1] = (const double *)p[5]; arg[2] = (const double *)p[6];
        res[0] = (double *)p[7]; res[1] = &clipped; res[2] = (double *)p[8];
        res[3] = (double *)p[16];
        if (rn_offsets(arg, res, iw, w, 0)) return -1;
    }
    if (clipped != 0.0) counts[4] += 1.0;
    return (int)code;
}

/* window and update in one call (no numeric part: p[17] stays 0) */
int rampnet_adapt_step(void **p, double t)
{
    return rampnet_adapt_update(p, rampnet_adapt_window(p, t));
}

/* window, the numeric part at its start from the model's compiled entry (p[20..24], see
   rn_window_entry) into p[17], and update: one call */
int rampnet_adapt_step_entry(void **p, double t)
{
    return rampnet_adapt_update(p, rn_window_entry(p, t, 20, (double *)p[17]));
}

int rampnet_adapt_work(long long *out)
{
    long long a, r, i, w;
    rn_fused_work(&a, &r, &i, &w);
    out[0] = a; out[1] = r; out[2] = i; out[3] = w;
    rn_offsets_work(&a, &r, &i, &w);
    out[4] = a; out[5] = r; out[6] = i; out[7] = w;
    return 0;
}
"""

_failed: list[str] = []


class Ring:
    """The window's rows: times (cap), states (cap, 13), commands (cap, 4), and
    ``idx`` = [start, end, cap] (int64), rows in time order, start..end the live ones."""

    def __init__(self, capacity: int = 256) -> None:
        self.t = np.zeros(capacity)
        self.x = np.zeros((capacity, NX))
        self.u = np.zeros((capacity, NU))
        self.idx = np.array([0, 0, capacity], dtype=np.int64)

    def clear(self) -> None:
        self.idx[:2] = 0

    def append(self, t: float, x: np.ndarray, u: np.ndarray) -> None:
        """Add a row (finite x and u only); a time not after the last one starts a new
        window (time went back)."""
        start, end, cap = (int(v) for v in self.idx)
        if end > start and t <= self.t[end - 1]:
            start = end = 0
        if not (np.isfinite(x).all() and np.isfinite(u).all()):
            self.idx[:2] = start, end
            return
        if end == cap:  # full: keep the newest half at the front
            if end - start > cap // 2:
                start = end - cap // 2
            keep = end - start
            for a in (self.t, self.x, self.u):
                a[:keep] = a[start:end]
            start, end = 0, keep
        self.t[end], self.x[end], self.u[end] = t, x, u
        self.idx[:2] = start, end + 1

    def window(self, t0: float):
        """(x at t0, the mean u of the rows from t0 on) with rows before t0 dropped; None
        when no row is at t0 (within :data:`T_TOL`)."""
        times, i, end = self.t, int(self.idx[0]), int(self.idx[1])
        while i < end and times[i] < t0 - T_TOL:
            i += 1
        self.idx[0] = i
        if i == end or abs(times[i] - t0) > T_TOL:
            return None
        return self.x[i], self.u[i:end].sum(axis=0) / (end - i)


def renamed(fn: ca.Function, name: str) -> ca.Function:
    """``fn`` under another name (the C symbol of its generated code)."""
    sym = ca.SX.sym if fn.is_a("SXFunction") else ca.MX.sym
    ins = [sym(f"i{k}", fn.sparsity_in(k)) for k in range(fn.n_in())]
    return ca.Function(name, ins, fn.call(ins))


def c_call(lib: ctypes.CDLL, symbol: str, second):
    """``symbol`` of ``lib`` typed as ``int symbol(void **table, second)``."""
    fn = getattr(lib, symbol)
    fn.argtypes, fn.restype = [ctypes.c_void_p, second], ctypes.c_int
    return fn


class RingStep:
    """A C step on a pointer table ``_address`` whose window slots are
    :data:`RING_SOURCE`'s (x_in and u_in in the arrays ``x``, ``u``): its window and record
    calls, and :meth:`record`."""

    def _bind_ring(self, lib: ctypes.CDLL) -> None:
        self._window = c_call(lib, "rampnet_adapt_window", ctypes.c_double)
        self._record = c_call(lib, "rampnet_adapt_record", ctypes.c_double)

    def record(self, t: float, x: np.ndarray, u: np.ndarray) -> None:
        """The command u applied at the measured (t, x): one row of the window."""
        self.x[:] = x
        self.u[:] = u
        self._record(self._address, t)


class NativeStep(RingStep):
    """The C step of one :class:`~rampnet.control.adapt_compiled.AdapterCore` over n stages,
    on the state ``core.s``, the counters ``counts`` (5, float64, :data:`COUNTS`) and the
    window ``ring``. Build it with :func:`native_step` (None where it cannot be built)."""

    def __init__(self, lib: ctypes.CDLL, core, n: int, ring: Ring, counts: np.ndarray,
                 entry=None) -> None:
        self.lib, self.core, self.n, self.ring, self.counts = lib, core, n, ring, counts
        self.X, self.U = np.zeros((n, NX)), np.zeros((n, NU))
        self.D, self.a0, self.A = np.zeros((n, NX)), np.zeros(6), np.zeros(6 * n)
        self.x, self.u = np.zeros(NX), np.zeros(NU)
        self.s_next, self.c = np.zeros(core.s.shape[0]), np.zeros(NX)
        self.xo, self.ub = np.zeros(NX), np.zeros(NU)
        self.points = core.settings.method != "observer"
        self.par = np.array([core.dt, T_TOL, core.s.shape[0]])
        sizes = np.zeros(8, dtype=np.int64)
        lib.rampnet_adapt_work.argtypes = [ctypes.c_void_p]
        lib.rampnet_adapt_work.restype = ctypes.c_int
        lib.rampnet_adapt_work(sizes.ctypes.data)
        if max(sizes[0], sizes[1], sizes[4], sizes[5]) > 16:
            raise RuntimeError("the adapter's functions take more than 16 arguments")
        self.w = np.zeros(int(max(sizes[3], sizes[7], 1)))
        self.iw = np.zeros(int(max(sizes[2], sizes[6], 1)), dtype=np.int64)
        arrays = (ring.t, ring.x, ring.u, ring.idx, core.s, self.X, self.U, self.D, self.a0,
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

    def step(self, t: float, x: np.ndarray, X: np.ndarray, U: np.ndarray, numeric=None
             ) -> np.ndarray:
        """The update from the window ending at (t, x) and the offsets at X (n, 13), U (n, 4):
        D (n, 13), a view valid until the next call. ``numeric(xo, ub)`` ((1, 13), (1, 4) ->
        (1, 13)): the numeric part of the model's prediction, evaluated at the window's
        start between two C calls (None: one C call, the part is 0). Built with the model's
        compiled ``entry``, the part comes from it inside one C call instead."""
        self.x[:] = x
        if self.points:
            self.X[:] = X
            self.U[:] = U
        if self._entry_limit is not None:
            with self._entry_limit():
                code = self._step_entry(self._address, t)
        elif numeric is None:
            code = self._step(self._address, t)
        else:
            have = self._window(self._address, t)
            if have:
                self.c[:] = numeric(self.xo[None], self.ub[None])[0]
            code = self._update(self._address, have)
        if code < 0:
            raise RuntimeError("the compiled adapter step failed")
        return self.D


def native_step(core, n: int, ring: Ring, counts: np.ndarray, entry=None
                ) -> NativeStep | None:
    """The C step of ``core`` over n stages, or None (no compiler, a failed build: logged
    once; the Python path runs). ``entry``: the model's compiled correction
    (:meth:`~rampnet.models.base.DynamicsModel.correction_entry`) for the prediction's
    numeric part, or None."""
    if _failed:
        return None
    try:
        cg = ca.CodeGenerator("rampnet_adapt.c", {"with_header": False})
        cg.add(renamed(core._fused_casadi(n), "rn_fused"))
        cg.add(renamed(core._offsets_casadi(n), "rn_offsets"))
        lib_path = compiled_library(cg.dump() + _WRAPPER, "rampnet-adapt",
                                    default_cache_root() / "native")
        return NativeStep(ctypes.CDLL(str(lib_path)), core, n, ring, counts, entry)
    except Exception as exc:  # noqa: BLE001 - any build/load failure: the Python path
        _failed.append(f"{type(exc).__name__}: {exc}")
        log.info("compiled adapter step unavailable (%s); the Python path runs",
                 _failed[0][:300])
        return None
