"""Last-layer adaptation's control step in C: the window, the measurement update (the
model's symbolic part of the prediction, the residual, its checks, the angular Kalman
filter, the shared RLS) and the offsets over the horizon, with the record of the command.

The same step in Python (:class:`rampnet.control.adapt.Adapter`) is ~40 NumPy calls with the
caches cold after the solver (~0.3 ms a control step on the 2-core box). Here it is one C
call: on a hybrid model (RAMP-Net) with the network's compiled forward pass at the window's
start inside it (the model's
:meth:`~rampnet.models.base.DynamicsModel.correction_entry`: the learned correction's value
and the features there); on any other model two calls with the features (and the
prediction's numeric part) computed between them. The C is the window
of :mod:`rampnet.control.adapt_native`, the RLS of :mod:`rampnet.control.rls_native`,
CasADi's generated code of the model's symbolic step, and the wrapper below,
written against the Python path (equal to 1e-12, ``tests/test_adaptation.py``), which
stays the fallback where no compiler works. Both paths work on the same arrays (the
window, the RLS's P and Theta, the filter's x and P), so either can take the next step.
"""
from __future__ import annotations

import ctypes
import logging

import casadi as ca
import numpy as np

from rampnet.control.adapt_native import RING_SOURCE, T_TOL, Ring, RingStep, c_call, renamed
from rampnet.control.rls_native import SOURCE as RLS_SOURCE
from rampnet.native import compiled_library, default_cache_root
from rampnet.quadrotor.dynamics import NU, NX

log = logging.getLogger(__name__)

__all__ = ["LastLayerStep", "last_layer_step"]

#: the slots of the pointer table beyond the window's (RING_SOURCE's 0-3, 9-12, 18, 19)
_WRAPPER = r"""
/* p[20] lp [gate, max_acc, max_ang, q2a, r2a, p0a, angular, H, n, lam, r2, prior2, bound,
   has_stage], p[21] P ((H+1)^2), p[22] Theta ((H+1) x 3), p[23] kf x (3), p[24] kf P (3),
   p[25] h at the window's start (H), p[26] h at the stages (n x H), p[27] work (3 (H+1)),
   p[28] the stage function's w, p[29] its iw, p[30] pred (13), p[31] c (13: the
   prediction's numeric part, else 0), p[7] D (13 n), p[8] a0 (6); par = p[12] [dt, tol] */

/* with a window (have): the update; then the offsets. Returns the update code (0: no
   update; 1 updated, 2 rejected non-finite, 3 rejected at the gate, 4 reset), -1 on a
   failure of the stage function */
int rampnet_ll_update(void **p, int have)
{
    const double *lp = (const double *)p[20], *par = (const double *)p[12];
    double *P = (double *)p[21], *Th = (double *)p[22], *kx = (double *)p[23];
    double *kP = (double *)p[24], *work = (double *)p[27], *pred = (double *)p[30];
    double *counts = (double *)p[9], *D = (double *)p[7], *a0 = (double *)p[8];
    const double *x = (const double *)p[10], *c = (const double *)p[31];
    const double *hs = (const double *)p[26];
    const double dt = par[0], gate = lp[0], lim_a = lp[1], lim_w = lp[2];
    const int angular = (int)lp[6], H = (int)lp[7], n = (int)lp[8], nphi = H + 1;
    int code = 0;
    if (have) {
        if ((int)lp[13]) {
            const double *arg[2] = {(const double *)p[18], (const double *)p[19]};
            double *res[1] = {pred};
            if (rn_stage(arg, res, (long long *)p[29], (double *)p[28], 0)) return -1;
        } else {
            for (int i = 0; i < 13; i++) pred[i] = 0.0;
        }
        double y[6];
        for (int i = 0; i < 6; i++) y[i] = (x[7 + i] - (pred[7 + i] + c[7 + i])) / dt;
        int ny = angular ? 6 : 3;
        double big = 0.0;
        for (int i = 0; i < ny; i++) big = fabs(y[i]) > big ? fabs(y[i]) : big;
        if (!rn_all_finite(y, ny)) {
            code = 2; counts[3] += 1.0;
        } else if (big > gate) {
            code = 3; counts[2] += 1.0;
        } else {
            if (angular)
                for (int i = 0; i < 3; i++) {  /* kf_update, elementwise */
                    double Pi = kP[i] + lp[3];
                    double k = Pi / (Pi + lp[4]);
                    kx[i] = kx[i] + k * (y[3 + i] - kx[i]);
                    kP[i] = Pi * (1.0 - k);
                }
            double *phi = work;
            memcpy(phi, p[25], H * sizeof(double));
            phi[H] = 1.0;
            int ok = rampnet_shared_rls(nphi, 3, P, Th, phi, y, lp[9], lp[10], lp[11], lp[12],
                                        work + nphi);
            ok = ok && rn_all_finite(kx, 3) && rn_all_finite(kP, 3);
            if (!ok) {  /* reset to the prior */
                for (long i = 0; i < (long)nphi * nphi; i++) P[i] = 0.0;
                for (int i = 0; i < nphi; i++) P[(long)i * nphi + i] = lp[11];
                for (int i = 0; i < 3 * nphi; i++) Th[i] = 0.0;
                for (int i = 0; i < 3; i++) { kx[i] = 0.0; kP[i] = lp[5]; }
                code = 4; counts[0] += 1.0; counts[1] += 1.0;
            } else {
                code = 1; counts[0] += 1.0;
            }
        }
    }
    int clipped = 0;
    const double *bias = Th + 3 * H;
    for (int k = 0; k < n; k++) {
        const double *h = hs + (long)k * H;
        double a[6];
        for (int j = 0; j < 3; j++) {
            double acc = bias[j];
            for (int i = 0; i < H; i++) acc += h[i] * Th[3 * i + j];
            a[j] = acc;
            a[3 + j] = angular ? kx[j] : 0.0;
        }
        for (int j = 0; j < 6; j++) {
            double lim = j < 3 ? lim_a : lim_w;
            if (fabs(a[j]) > lim) { clipped = 1; a[j] = a[j] > 0 ? lim : -lim; }
        }
        double *d = D + 13L * k;
        for (int j = 0; j < 13; j++) d[j] = 0.0;
        for (int j = 0; j < 3; j++) {
            d[j] = 0.5 * dt * dt * a[j];
            d[7 + j] = dt * a[j];
            d[10 + j] = dt * a[3 + j];
        }
        if (k == 0) memcpy(a0, a, 6 * sizeof(double));
    }
    if (clipped) counts[4] += 1.0;
    return code;
}

/* window, the features and the numeric part at its start from the model's compiled entry
   (p[32] its function, p[33] its argument, p[34] its x (13), p[35] its u (4), p[36] the
   value (13) and p[37] the features (H) it writes), and update: one call */
int rampnet_ll_step_entry(void **p, double t)
{
    int have = rn_window_entry(p, t, 32, (double *)p[31]);
    if (have)
        memcpy(p[25], p[37], (int)((const double *)p[20])[7] * sizeof(double));
    return rampnet_ll_update(p, have);
}

int rampnet_ll_work(long long *out)
{
    long long a, r, i, w;
    rn_stage_work(&a, &r, &i, &w);
    out[0] = a; out[1] = r; out[2] = i; out[3] = w;
    return 0;
}
"""

_STUB_STAGE = r"""
/* no symbolic part: the prediction is the numeric part c alone */
static int rn_stage(const double **arg, double **res, long long *iw, double *w, int mem)
{
    return 0;
}
static int rn_stage_work(long long *a, long long *r, long long *i, long long *w)
{
    *a = 2; *r = 1; *i = 0; *w = 0;
    return 0;
}
"""

_failed: list[str] = []


class LastLayerStep(RingStep):
    """The C step of one last-layer adapter over n stages, on its window ``ring``, counters
    ``counts`` (5), RLS ``rls`` (P, Theta: C-contiguous, updated in place) and angular
    filter ``kf`` (x, P: in place). Build it with :func:`last_layer_step`."""

    def __init__(self, lib: ctypes.CDLL, n: int, H: int, dt: float, settings, ring: Ring,
                 counts: np.ndarray, rls, kf, has_stage: bool, entry=None) -> None:
        s = settings
        self.lib, self.n, self.H = lib, n, H
        self.ring, self.rls, self.kf = ring, rls, kf
        self.bound = (rls.P, rls.Theta, kf.x, kf.P)
        sizes = np.zeros(4, dtype=np.int64)
        lib.rampnet_ll_work.argtypes, lib.rampnet_ll_work.restype = [ctypes.c_void_p], ctypes.c_int
        lib.rampnet_ll_work(sizes.ctypes.data)
        if sizes[0] > 2 or sizes[1] > 1:
            raise RuntimeError("the stage function takes more than 2 inputs or 1 output")
        self.w, self.iw = np.zeros(max(int(sizes[3]), 1)), np.zeros(max(int(sizes[2]), 1),
                                                                     dtype=np.int64)
        self.x, self.u = np.zeros(NX), np.zeros(NU)
        self.xo, self.ub = np.zeros(NX), np.zeros(NU)
        self.D, self.a0 = np.zeros((n, NX)), np.zeros(6)
        self.c, self.pred = np.zeros(NX), np.zeros(NX)
        self.h_point, self.h_stages = np.zeros(H), np.zeros((n, H))
        self.work = np.zeros(3 * (H + 1))
        self.par = np.array([dt, T_TOL])
        self.lp = np.array([s.gate, s.max_acceleration, s.max_angular,
                            s.angular_process_std ** 2, s.angular_measurement_std ** 2,
                            s.max_angular ** 2, float(s.angular), H, n, rls.lam, rls.r2,
                            rls.prior2, rls.bound, float(has_stage)])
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

    def step(self, t: float, x: np.ndarray, h_stages: np.ndarray, point) -> np.ndarray:
        """The update from the window ending at (t, x) and the offsets at the stages'
        features ``h_stages`` (n, H): D (n, 13), a view valid until the next call.
        ``point(xo, ub)`` ((1, 13), (1, 4)) -> (c (1, 13) or None, h (1, H)): the numeric
        part of the prediction and the features at the window's start (built with the
        model's compiled entry: these come from it inside one C call instead)."""
        self.x[:] = x
        self.h_stages[:] = h_stages
        if self._entry_limit is not None:
            with self._entry_limit():
                code = self._step_entry(self._address, t)
        else:
            have = self._window(self._address, t)
            if have:
                c, h = point(self.xo[None], self.ub[None])
                self.h_point[:] = h[0]
                if c is not None:
                    self.c[:] = c[0]
            code = self._update(self._address, have)
        if code < 0:
            raise RuntimeError("the compiled last-layer step failed")
        return self.D


def last_layer_step(stage: ca.Function | None, n: int, H: int, dt: float, settings,
                    ring: Ring, counts: np.ndarray, rls, kf, entry=None
                    ) -> LastLayerStep | None:
    """The C step over n stages with the symbolic part ``stage`` (x[13], u[4]) -> x+[13]
    of the prediction (None: it is the numeric part alone), or None (no compiler, a failed
    build: logged once; the Python path runs). ``entry``: the model's compiled correction
    and features (:meth:`~rampnet.models.base.DynamicsModel.correction_entry`), or None."""
    if _failed:
        return None
    try:
        if stage is not None:
            cg = ca.CodeGenerator("rampnet_ll.c", {"with_header": False})
            cg.add(renamed(stage, "rn_stage"))
            code = cg.dump()
        else:
            code = "#include <string.h>\n" + _STUB_STAGE
        source = code + RING_SOURCE + RLS_SOURCE + _WRAPPER
        lib_path = compiled_library(source, "rampnet-last-layer",
                                    default_cache_root() / "native", ("-O3",))
        return LastLayerStep(ctypes.CDLL(str(lib_path)), n, H, dt, settings, ring, counts,
                             rls, kf, stage is not None, entry)
    except Exception as exc:  # noqa: BLE001 - any build/load failure: the Python path
        _failed.append(f"{type(exc).__name__}: {exc}")
        log.info("compiled last-layer step unavailable (%s); the Python path runs",
                 _failed[0][:300])
        return None
