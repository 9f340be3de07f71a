"""The ``observer`` and ``params`` adaptations (:mod:`rampnet.control.adapt`) as two buffered
CasADi calls per control step: the measurement update and the per-stage offsets.

Written here because the per-step arithmetic is small (a one-step prediction, two Kalman
filters or one RLS update, a regressor over N stages) and NumPy's ~2-5 us per call made
the adapter ~25 such calls, several times the arithmetic: one compiled function each keeps
the adaptation's cost per control step near the copies of its inputs.

The estimator's whole state is one vector ``s`` (:class:`Layout`): the linear estimate and
its covariance (observer: a (3), P (3) of the random-walk KF; params: theta (6), P (6 x 6)
column-major), then the angular KF's estimate (3) and covariance (3).

``update(xo, ub, x, c, s) -> (s+, code)`` (s is :attr:`AdapterCore.s`, read in place): the
prediction ``S(xo, ub) + c`` of the model
step from ``(xo, ub)`` (S the model's symbolic step or base step, c the value of its
numeric part), the residual ``y`` of the measured ``x``, and the update. ``code``: 1 the
estimate was updated, 2 y was not finite (the estimate kept), 3 y beyond the gate (kept),
4 the update was not finite (the estimator reset to its prior: :attr:`AdapterCore.s0`).

``offsets(s[, X, U]) -> (D, clipped, a0, A)``: the per-stage state offsets D (13 x N) of
the clipped correction (module docstring of :mod:`rampnet.control.adapt`), whether any
component was clipped, the clipped correction at stage 0 (6) and the unclipped one (6 x N).
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from rampnet.control.adapt_params import N_PARAMS, Buffered, regressor, rls_update
from rampnet.control.settings import AdaptSettings
from rampnet.quadrotor.dynamics import NU, NX

#: update codes (see the module docstring)
UPDATED, REJECTED_NONFINITE, REJECTED_GATE, RESET = 1, 2, 3, 4


def kf_update(x, P, y, q2: float, r2: float):
    """One step of independent random-walk Kalman filters (measured directly), elementwise:
    ``(x+, P+)``. The same arithmetic on NumPy arrays and CasADi vectors."""
    P = P + q2
    k = P / (P + r2)
    return x + k * (y - x), P * (1.0 - k)


def _all_finite(v):
    """1 where every entry of the CasADi vector v is finite, else 0 (NaN != NaN)."""
    ok = ca.logic_and(v == v, ca.fabs(v) < ca.inf)
    return ca.mmin(ok) if v.numel() > 1 else ok


@dataclass(frozen=True)
class Layout:
    """Where each part of the estimator's state lives in ``s``."""

    method: str

    @property
    def n_lin(self) -> int:
        """Entries of the linear estimate: 3 (observer) or 6 (params)."""
        return 3 if self.method == "observer" else N_PARAMS

    @property
    def n_lin_cov(self) -> int:
        return 3 if self.method == "observer" else N_PARAMS * N_PARAMS

    @property
    def ang(self) -> slice:
        start = self.n_lin + self.n_lin_cov
        return slice(start, start + 3)

    @property
    def ang_cov(self) -> slice:
        start = self.n_lin + self.n_lin_cov + 3
        return slice(start, start + 3)

    @property
    def size(self) -> int:
        return self.n_lin + self.n_lin_cov + 6


class AdapterCore:
    """The compiled update and offsets of one adapter (observer or params) for one model.

    Args:
        settings: the adaptation (``method`` "observer" or "params").
        step: the model's symbolic step S (x[13], u[4]) -> x+ (SX or MX), or None (S = 0:
            the whole prediction comes as c).
        dt: the model step, s.
        mass: the airframe's mass, kg (params' regressor).
        prior, lo, hi: params: the prior std and the box of theta (6 each); unused else.
    """

    def __init__(self, settings: AdaptSettings, step, dt: float, mass: float,
                 prior: np.ndarray | None = None, lo: np.ndarray | None = None,
                 hi: np.ndarray | None = None) -> None:
        if settings.method not in ("observer", "params"):
            raise ValueError(f"AdapterCore is for observer and params, not {settings.method!r}")
        self.settings, self.dt, self.mass = settings, float(dt), float(mass)
        self.layout = lay = Layout(settings.method)
        s = settings
        self._sym = ca.MX.sym if step is not None and not step.is_a("SXFunction") else ca.SX.sym
        sym = self._sym
        # the prior state: estimates 0, covariances at their priors
        s0 = np.zeros(lay.size)
        if settings.method == "observer":
            s0[3:6] = s.max_acceleration ** 2
        else:
            self.prior2 = np.asarray(prior, dtype=np.float64) ** 2
            s0[N_PARAMS:N_PARAMS + N_PARAMS ** 2] = np.diag(self.prior2).ravel(order="F")
            self._lo, self._hi = np.asarray(lo, float), np.asarray(hi, float)
        s0[lay.ang_cov] = s.max_angular ** 2
        #: the estimator's state at its prior (what a reset returns to)
        self.s0 = s0
        #: the estimator's state, read in place by every call (update it only in place)
        self.s = s0.copy()

        xo, ub, x, c = sym("xo", NX), sym("ub", NU), sym("x", NX), sym("c", NX)
        sv = sym("s", lay.size)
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

    # -- the symbolic pieces ------------------------------------------------------------
    def _updated(self, sv, y, xo, ub):
        """The state after the measurement y (no gate, no reset)."""
        s, lay = self.settings, self.layout
        parts = []
        if s.method == "observer":
            a, P = kf_update(sv[0:3], sv[3:6], y[0:3], s.process_std ** 2,
                             s.measurement_std ** 2)
            parts += [a, P]
        else:
            n = N_PARAMS
            th, P = sv[0:n], ca.reshape(sv[n:n + n * n], n, n)
            Pn, thn = rls_update(P, th, regressor(xo, ub, self.mass), y[0:3], s.forgetting,
                                 s.measurement_std, self.prior2, self._lo, self._hi)
            parts += [thn, ca.vec(Pn)]
        w, Pw = sv[lay.ang], sv[lay.ang_cov]
        if s.angular:
            w, Pw = kf_update(w, Pw, y[3:6], s.angular_process_std ** 2,
                              s.angular_measurement_std ** 2)
        return ca.vertcat(*parts, w, Pw)

    def _offsets_casadi(self, n: int) -> ca.Function:
        """(s[, X, U]) -> (D, clipped, a0, A) over n stages."""
        s, lay, sym = self.settings, self.layout, self._sym
        sv = sym("s", lay.size)
        observer = s.method == "observer"
        X, U = sym("X", NX, n), sym("U", NU, n)
        w = sv[lay.ang] if s.angular else ca.DM.zeros(3)
        lim = ca.DM([s.max_acceleration] * 3 + [s.max_angular] * 3)
        if observer:  # one value for every stage
            A = ca.repmat(ca.vertcat(sv[0:3], w), 1, n)
        else:
            th = sv[0:N_PARAMS]
            A = ca.horzcat(*[ca.vertcat(regressor(X[:, k], U[:, k], self.mass) @ th, w)
                             for k in range(n)])
        limits = ca.repmat(lim, 1, n)
        clipped = ca.mmax(ca.fabs(A) > limits)
        Ac = ca.fmin(ca.fmax(A, -limits), limits)
        dt = self.dt
        z = ca.DM.zeros(4, n)
        D = ca.vertcat(0.5 * dt * dt * Ac[0:3, :], z, dt * Ac[0:3, :], dt * Ac[3:6, :])
        ins = [sv] if observer else [sv, X, U]
        return ca.Function(f"adapt_offsets_{n}", ins, [D, clipped, Ac[:, 0], A])

    def _offsets_fn(self, n: int) -> Buffered:
        fn = self._offsets.get(n)
        if fn is None:
            fn = self._offsets[n] = Buffered(self._offsets_casadi(n), {0: self.s})
        return fn

    def _fused_casadi(self, n: int) -> ca.Function:
        """(xo, ub, x, c, s[, X, U]) -> (s+, code, D, clipped, a0): the update, then the
        offsets of the updated estimate."""
        sym = self._sym
        ins = [sym("xo", NX), sym("ub", NU), sym("x", NX), sym("c", NX),
               sym("s", self.layout.size)]
        s_next, code = self._update_fn(*ins)
        points = [] if self.settings.method == "observer" else [sym("X", NX, n),
                                                               sym("U", NU, n)]
        D, clipped, a0, _ = self._offsets_casadi(n)(s_next, *points)
        return ca.Function(f"adapt_fused_{n}", ins + points, [s_next, code, D, clipped, a0])

    def _fused_fn(self, n: int) -> Buffered:
        """:meth:`_fused_casadi` over n stages, buffered on :attr:`s`."""
        fn = self._fused.get(n)
        if fn is None:
            fn = self._fused[n] = Buffered(self._fused_casadi(n), {4: self.s})
        return fn

    # -- the calls ----------------------------------------------------------------------
    def reset(self) -> None:
        """Back to the prior (in place)."""
        self.s[:] = self.s0

    def update(self, xo: np.ndarray, ub: np.ndarray, x: np.ndarray,
               c: np.ndarray | None = None) -> int:
        """Update :attr:`s` from the transition (xo, ub) -> x; ``c`` the numeric part of the
        prediction (None: 0). Returns the code (module docstring)."""
        s_next, code = self._update(xo, ub, x, self._zero_c if c is None else c)
        self.s[:] = s_next
        return int(code[0])

    def update_offsets(self, xo: np.ndarray, ub: np.ndarray, x: np.ndarray,
                       c: np.ndarray | None, X: np.ndarray, U: np.ndarray
                       ) -> tuple[int, np.ndarray, bool, np.ndarray]:
        """:meth:`update` then :meth:`offsets` in one call: (code, D, clipped, a0), D and a0
        views valid until the next call."""
        fn = self._fused_fn(X.shape[0])
        if self.settings.method == "observer":
            s_next, code, D, clipped, a0 = fn(xo, ub, x, self._zero_c if c is None else c)
        else:
            s_next, code, D, clipped, a0 = fn(xo, ub, x, self._zero_c if c is None else c,
                                              X.ravel(), U.ravel())
        self.s[:] = s_next
        return int(code[0]), D.reshape(X.shape[0], NX), bool(clipped[0]), a0

    def offsets(self, X: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, bool, np.ndarray]:
        """(D (n, 13), clipped, a0 (6)) at the stage points X (n, 13), U (n, 4); D and a0
        views valid until the next call."""
        D, clipped, a0, _ = self._call_offsets(X, U)
        return D.reshape(X.shape[0], NX), bool(clipped[0]), a0

    def acceleration(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """The unclipped correction (n, 6) (world linear m/s^2, body angular rad/s^2) at the
        stage points X (n, 13), U (n, 4)."""
        return self._call_offsets(X, U)[3].reshape(X.shape[0], 6).copy()

    def _call_offsets(self, X, U):
        fn = self._offsets_fn(X.shape[0])
        if self.settings.method == "observer":
            return fn()
        # (n, 13) C-order is the (13, n) column-major buffer (ravel copies where it is not)
        return fn(X.ravel(), U.ravel())
