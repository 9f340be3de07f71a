"""Online adaptation of an MPC's prediction model from the flight's own transitions.

Generic over any :class:`~rampnet.models.base.DynamicsModel`: the model stays frozen, and an
estimated residual acceleration ``a(x, u)`` (6: world linear m/s^2, body angular rad/s^2) is
added to its step over the horizon, per stage k at the linearisation point::

    x+ = F(x, u) + [dt^2/2 a_lin, 0 (q), dt a_lin, dt a_ang]

(a constant acceleration over one model step; its effect on q within the step, second
order in dt, is left out: it enters through w at the next stage). The correction's Jacobian
is not passed to the QP: the solver sees per-stage values (an offset of F0), which reach
every solver path without new generated code (docs/adaptation.md).

Measurement: each control step at time t, the transition over one model step dt is
``x(t - dt) -> x(t)`` under the commands applied in between (their mean ``u_bar``, the
control period dividing dt); its residual ``y = (x(t) - F(x(t - dt), u_bar))[v, w] / dt``
(6) is what the model missed. Three estimators (``AdaptSettings.method``):

* ``observer``: ``a_lin = d`` constant, d a random walk, a Kalman filter per component
  (offset-free MPC's disturbance observer);
* ``params``: ``a_lin = Phi(x, u) theta``, theta = [thrust scale error s, body linear drag
  k (3, N/(m/s)), horizontal world force f (2, N: the wind's, f = R diag(k) R^T w)]:
  ``a_lin = s R e3 sum(u) / m - R diag(k) R^T v / m + [f, 0] / m`` (m the airframe's mass),
  fitted by recursive least squares with forgetting, a covariance bound and a box
  (:mod:`rampnet.control.adapt_params`; near hover a vertical force would be collinear with
  s: it is left out, the thrust scale takes a vertical residual);
* ``last-layer``: ``a_lin = Theta^T [h(x, u), 1]``, h the network's last hidden features
  (:meth:`DynamicsModel.last_features`), Theta ((H + 1) x 3) by RLS with one covariance
  shared by the three outputs (Neural-Fly's law), forgetting, a covariance bound and a bound
  on |Theta| (projection: scaled back onto the ball).

The angular residual ``a_ang`` (with ``angular``) is, for every method, a constant with a
random-walk Kalman filter of its own measurement noise (the rotor-thrust noise makes one
0.05 s measurement of the body angular acceleration ~10 x noisier than the linear one).

``observer`` and ``params`` run compiled (:mod:`rampnet.control.adapt_compiled`), as one C
call per control step (:mod:`rampnet.control.adapt_native`); ``last-layer`` too
(:mod:`rampnet.control.adapt_last_layer`, its RLS :mod:`rampnet.control.rls_native`). On a
hybrid model (RAMP-Net) the network's compiled forward pass at the window's start runs
inside that call (:meth:`~rampnet.models.base.DynamicsModel.correction_entry`). Where no C
compiler works, the Python path runs (the same results to 1e-12).

Safety: a measurement that is non-finite or beyond ``gate`` is rejected; an estimate that
becomes non-finite resets the estimator; the correction is clipped to ``max_acceleration`` /
``max_angular``. Each is counted (:attr:`Adapter.counts`) and reported in the flight's
summary.
"""
from __future__ import annotations

from collections import Counter

import numpy as np
from scipy.linalg import blas

from rampnet.blas import BlasLimit, rescan as rescan_blas
from rampnet.control.adapt_compiled import (REJECTED_GATE, REJECTED_NONFINITE, RESET, UPDATED,
                                            AdapterCore, kf_update)
from rampnet.control.adapt_last_layer import last_layer_step
from rampnet.control.adapt_native import COUNTS, Ring, native_step
from rampnet.control.rls_native import address, rls_step
from rampnet.control.settings import AdaptSettings
from rampnet.errors import ConfigError
from rampnet.models.base import DynamicsModel, ModelForm
from rampnet.models.stage_map import StageMap
from rampnet.quadrotor.dynamics import NX

__all__ = ["Adapter", "make_adapter", "RandomWalkKf", "SharedRls"]

#: the counters (:data:`~rampnet.control.adapt_native.COUNTS`) each update code adds to
_COUNTED = {UPDATED: ("updates",), RESET: ("updates", "resets"),
            REJECTED_GATE: ("rejected_gate",), REJECTED_NONFINITE: ("rejected_nonfinite",)}
_COUNT_INDEX = {name: i for i, name in enumerate(COUNTS)}
_CLIPPED = _COUNT_INDEX["clipped"]


class RandomWalkKf:
    """Independent scalar Kalman filters of n random-walk states (measured directly).

    ``x_{k+1} = x_k + w``, ``w ~ N(0, q^2)``; ``y = x + v``, ``v ~ N(0, r^2)``. ``x`` and
    ``P`` (n,) are updated in place (a compiled step holds them).
    """

    def __init__(self, n: int, q: float, r: float, p0: float) -> None:
        self.n, self.q2, self.r2, self.p0 = n, q * q, r * r, p0 * p0
        self.x, self.P = np.zeros(n), np.zeros(n)
        self.reset()

    def reset(self) -> None:
        self.x[:] = 0.0
        self.P[:] = self.p0

    def update(self, y: np.ndarray) -> None:
        self.x[:], self.P[:] = kf_update(self.x, self.P, y, self.q2, self.r2)


class _ParamsView:
    """theta (6) and its covariance P (6, 6) of the params method: views of the compiled
    core's state vector (:class:`~rampnet.control.adapt_compiled.Layout`)."""

    def __init__(self, s: np.ndarray) -> None:
        n = 6
        self.theta = s[:n]
        self.P = s[n:n + n * n].reshape(n, n, order="F")  # a view: s is contiguous


class SharedRls:
    """RLS of ``y = Theta^T phi`` (phi (n,), y (m,)) with one covariance P (n, n) for the m
    outputs (Neural-Fly), forgetting, each diagonal of the covariance bounded by its prior,
    and Theta projected onto the Frobenius ball of radius ``bound``. One C call per update
    (:mod:`rampnet.control.rls_native`) where it builds, else NumPy (also for a P or Theta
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


class Adapter:
    """The online correction of one MPC's model (see the module docstring).

    Call :meth:`observe` with the measured state at the start of each control step, then
    :meth:`correction` for the per-stage offsets, then :meth:`record` with the command
    applied. :attr:`history` holds one row of :meth:`estimate` per :meth:`record` (one per
    control step).

    Each method's control step is one C call where it builds (see the module docstring);
    last-layer takes the features at the stages from the MPC's linearisation where it has
    them. The Python path (NumPy, CasADi calls) is the fallback and the reference.
    """

    def __init__(self, settings: AdaptSettings, model: DynamicsModel,
                 form: ModelForm | None = None) -> None:
        """``form``: the model's :class:`~rampnet.models.base.ModelForm` (the controller's;
        ``model.form()`` when not given)."""
        self.settings, self.model = settings, model
        form = model.form() if form is None else form
        self.dt = model.dt
        self.mass = model.airframe.mass
        s = settings
        if s.method not in ("observer", "params", "last-layer"):
            raise ConfigError("adapt.method", s.method, "observer, params or last-layer")
        # the model's one-step prediction S(x, u) + c(x, u): S its symbolic step (or base
        # step, c then the value of its learned correction), else S = 0 and c its NumPy step
        step = form.symbolic
        self._numeric, self._hybrid = None, False
        if step is None:
            step = form.base
            self._hybrid = form.hybrid
            self._numeric = model.correction_value if self._hybrid else model.step
        self._core = self._rls = self._kf_ang = self._stage = self._stage_fn = None
        if s.method == "last-layer":
            h = model.last_features(np.zeros((1, NX)), np.zeros((1, 4)))
            if h is None:
                raise ConfigError("adapt.method", s.method, f"observer or params: model "
                                  f"{model.name!r} has no last hidden layer (last-layer "
                                  "adaptation is for the network models: ramp-net, knode)")
            self._rls = SharedRls(h.shape[1] + 1, 3, s.prior_std, s.measurement_std,
                                  s.forgetting, 4.0 * s.max_acceleration)
            self._kf_ang = RandomWalkKf(3, s.angular_process_std, s.angular_measurement_std,
                                        s.max_angular)
            #: S over one stage through a buffered CasADi map (~100x the NumPy ODE's speed)
            self._stage = StageMap(step) if step is not None else None
            self._stage_fn = step  # the C step's symbolic part (None: the prediction is c)
        else:
            prior = lo = hi = None
            if s.method == "params":
                # priors: thrust scale 0.3, drag 0.5 N/(m/s), force 0.5 g m N (x prior_std)
                g = model.airframe.gravity
                prior = s.prior_std * np.array([0.3, 0.5, 0.5, 0.2] + [0.5 * g * self.mass] * 2)
                f_max = s.max_acceleration * self.mass
                lo = np.array([-0.8, -0.5, -0.5, -0.5, -f_max, -f_max])
                hi = np.array([0.8, 3.0, 3.0, 3.0, f_max, f_max])
            self._core = AdapterCore(s, step, self.dt, self.mass, prior, lo, hi)
            #: the compiled estimator's state (:class:`~rampnet.control.adapt_compiled.Layout`)
            self._s = self._core.s
            lay = self._core.layout
            ang = list(range(lay.ang.start, lay.ang.stop)) if s.angular else []
            self._estimate_idx = np.array(list(range(lay.n_lin)) + ang, dtype=np.intp)
            if s.method == "params":
                self._rls = _ParamsView(self._s)
        self.names = self._names()
        self._lim = np.array([s.max_acceleration] * 3 + [s.max_angular] * 3)
        self.reset()

    def _names(self) -> list[str]:
        ang = ["a_wx", "a_wy", "a_wz"] if self.settings.angular else []
        if self.settings.method == "observer":
            return ["a_x", "a_y", "a_z"] + ang
        if self.settings.method == "params":
            return ["thrust_scale", "k_x", "k_y", "k_z", "f_x", "f_y"] + ang
        return ["a_x", "a_y", "a_z"] + ang  # last-layer: its correction at the current state

    def _reset_estimates(self) -> None:
        if self._core is not None:
            self._core.reset()  # in place: the views of _rls stay valid
            return
        self._kf_ang.reset()
        self._rls.reset()

    def reset(self) -> None:
        self._reset_estimates()
        if not hasattr(self, "_buffer"):
            self._buffer = Ring()
            self._counts = np.zeros(len(COUNTS))  # by COUNTS (the compiled step's array too)
            self._native: dict = {}  # the compiled step per stage count (None: Python path)
            self._record_native = None
        else:  # in place: a compiled step holds these arrays
            self._buffer.clear()
            self._counts[:] = 0.0
        self.history: list[np.ndarray] = []
        self._a0 = np.zeros(6)  # the correction at stage 0 of the last step (m/s^2, rad/s^2)

    # -- the measurement -----------------------------------------------------------------
    def _window(self, t: float):
        """(x_old, u_bar) of the model step ending at t (the state dt ago and the mean of the
        commands applied since), or None."""
        return self._buffer.window(t - self.dt)

    def measurement(self, t: float, x: np.ndarray):
        """The start (x_old (13), u_bar (4)) of the model step ending at the measured (t, x),
        or None (no such step recorded; a non-finite x is counted as rejected)."""
        if not np.isfinite(x).all():
            self._count(REJECTED_NONFINITE)
            return None
        return self._window(t)

    def observe(self, t: float, x: np.ndarray) -> None:
        """Update the estimate from the transition ending at (t, x)."""
        point = self.measurement(t, x)
        if point is not None:
            self._update(point, x)

    def _numeric_at(self, point) -> np.ndarray | None:
        """The numeric part of the prediction from ``point`` (None for a model whose step is
        symbolic)."""
        if self._numeric is None:
            return None
        x_old, u_bar = point
        return self._numeric(x_old[None], u_bar[None])[0]

    def _update(self, point, x: np.ndarray) -> None:
        x_old, u_bar = point
        if self._core is not None:
            self._count(self._core.update(x_old, u_bar, x, self._numeric_at(point)))
            return
        c, h = self._point(x_old[None], u_bar[None])
        c, h = (None if c is None else c[0]), h[0]
        # S (0 where the model has no symbolic step: the prediction is then c alone)
        pred = (0.0 if self._stage is None
                else self._stage(x_old[None], u_bar[None], copy=False)[0][0])
        pred = pred + c if c is not None else pred
        r = (x - pred) / self.dt
        y = np.concatenate([r[7:10], r[10:13]]) if self.settings.angular else r[7:10]
        if not np.isfinite(y).all():
            self._count(REJECTED_NONFINITE)
        elif np.abs(y).max() > self.settings.gate:
            self._count(REJECTED_GATE)
        else:
            if self.settings.angular:
                self._kf_ang.update(y[3:])
            finite = self._rls.update(np.append(h, 1.0), y[:3])
            finite = finite and bool(np.isfinite(self._kf_ang.x).all()
                                     and np.isfinite(self._kf_ang.P).all())
            if not finite:
                self._reset_estimates()
            self._count(UPDATED if finite else RESET)

    def observe_correction(self, t: float, x: np.ndarray, X: np.ndarray, U: np.ndarray,
                           h_stages: np.ndarray | None = None) -> np.ndarray:
        """:meth:`observe` (t, x), then :meth:`correction` (X, U) (``h_stages``: see
        :meth:`update_correction`). Where the method's C step builds, both run in it
        (:meth:`_compiled_step`; the offsets then a view, valid until the adapter's next
        call), else on the Python path."""
        n = X.shape[0]
        nat = self._native.get(n, False)
        if nat is False:
            nat = self._native[n] = self._compiled_step(n)
            if nat is not None and self._record_native is None:
                self._record_native = nat.record
        if nat is not None and self._core is not None:
            D = nat.step(t, x, X, U, self._numeric)
            self._a0 = nat.a0
            return D
        if nat is not None and nat.intact():
            h = self.model.last_features(X, U) if h_stages is None else h_stages
            D = nat.step(t, x, h, self._point)
            self._a0 = nat.a0
            return D
        return self.update_correction(self.measurement(t, x), x, X, U, h_stages=h_stages)

    def _compiled_step(self, n: int):
        """The C step over n stages (:mod:`~rampnet.control.adapt_native` for observer and
        params, :mod:`~rampnet.control.adapt_last_layer` for last-layer; on a hybrid model
        with the network's compiled forward pass inside it), or None (the Python path)."""
        entry = self.model.correction_entry() if self._hybrid else None
        if self._core is not None:
            return native_step(self._core, n, self._buffer, self._counts, entry)
        return last_layer_step(self._stage_fn, n, self._rls.n - 1, self.dt, self.settings,
                               self._buffer, self._counts, self._rls, self._kf_ang, entry)

    def _point(self, x_old: np.ndarray, u_bar: np.ndarray):
        """(the prediction's numeric part (1, 13) or None, the features (1, H)) at the
        window's start (1, 13), (1, 4), for last-layer: on a hybrid model from one network
        pass. Its Python update, and its C step without a compiled entry between two calls,
        ask for them."""
        if self._hybrid:
            return self.model.correction_and_features(x_old, u_bar)
        c = None if self._numeric is None else self._numeric(x_old, u_bar)
        return c, self.model.last_features(x_old, u_bar)

    def update_correction(self, point, x: np.ndarray, X: np.ndarray, U: np.ndarray,
                          h_stages: np.ndarray | None = None) -> np.ndarray:
        """The update from the transition ``point`` (:meth:`measurement`, or None: no
        update) -> x, then the per-stage offsets (n, 13) at X (n, 13), U (n, 4);
        ``h_stages`` (n, H): the model's last features at the stages where the caller has
        them (the MPC's batched linearisation of a network's correction gives them), else
        None (computed here). Compiled methods: one call, and the offsets a view of its
        output buffer, valid until the adapter's next call."""
        if self._core is None or point is None:
            if point is not None:
                self._update(point, x)
            return self.correction(X, U, h_stages)
        code, D, clipped, self._a0 = self._core.update_offsets(
            *point, x, self._numeric_at(point), X, U)
        self._count(code)
        if clipped:
            self._counts[_CLIPPED] += 1
        return D

    @property
    def counts(self) -> Counter:
        """Updates, resets, rejected measurements (non-finite, beyond the gate) and clipped
        corrections so far."""
        return Counter({k: int(v) for k, v in zip(COUNTS, self._counts) if v})

    def _count(self, code: int) -> None:
        """Count an update code (:mod:`~rampnet.control.adapt_compiled`) by :data:`COUNTS`,
        as the compiled step does."""
        for name in _COUNTED[code]:
            self._counts[_COUNT_INDEX[name]] += 1

    # -- the correction ------------------------------------------------------------------
    def acceleration(self, X: np.ndarray, U: np.ndarray, h: np.ndarray | None = None
                     ) -> np.ndarray:
        """The estimated residual acceleration (n, 6) at (n, 13), (n, 4), unclipped; ``h``
        (last-layer): the model's last features there, where the caller has them."""
        if self._core is not None:
            return self._core.acceleration(X, U)
        n = X.shape[0]
        a = np.zeros((n, 6))
        h = self.model.last_features(X, U) if h is None else h
        a[:, :3] = h @ self._rls.Theta[:-1] + self._rls.Theta[-1]
        if self.settings.angular:
            a[:, 3:] = self._kf_ang.x
        return a

    def correction(self, X: np.ndarray, U: np.ndarray, h: np.ndarray | None = None
                   ) -> np.ndarray:
        """Per-stage additive state offsets (n, 13) at the stage points (n, 13), (n, 4);
        ``h``: as :meth:`acceleration`'s."""
        if self._core is not None:
            D, clipped, self._a0 = self._core.offsets(X, U)
            if clipped:
                self._counts[_CLIPPED] += 1
            return D.copy()
        a = self.acceleration(X, U, h)
        if (np.abs(a) > self._lim).any():
            self._counts[_CLIPPED] += 1
            a = np.clip(a, -self._lim, self._lim)
        self._a0 = a[0]
        dt = self.dt
        out = np.zeros((a.shape[0], NX))
        out[:, 0:3] = 0.5 * dt * dt * a[:, :3]
        out[:, 7:10] = dt * a[:, :3]
        out[:, 10:13] = dt * a[:, 3:]
        return out

    def record(self, t: float, x: np.ndarray, u: np.ndarray) -> None:
        """The command ``u`` (4,) applied from time t at the measured state x (and one row of
        :meth:`estimate` in :attr:`history`: one per control step)."""
        self.history.append(self.estimate())
        if self._record_native is not None:
            self._record_native(t, x, u)
        else:
            self._buffer.append(float(t), x, u)

    # -- what it knows -------------------------------------------------------------------
    def estimate(self) -> np.ndarray:
        """The current estimates, one per :attr:`names`."""
        if self._core is not None:
            return self._s[self._estimate_idx]
        ang = self._kf_ang.x if self.settings.angular else np.zeros(0)
        return np.concatenate([self._a0[:3], ang])  # last-layer: its correction at the state

    def summary(self) -> dict:
        """Counts and the estimate names (what a flight's config records)."""
        return {"method": self.settings.method, "names": list(self.names),
                "counts": dict(self.counts)}


def make_adapter(settings: AdaptSettings, model: DynamicsModel,
                 form: ModelForm | None = None) -> Adapter | None:
    """The adapter ``settings`` names for ``model`` (entering as ``form``), None when
    adaptation is off."""
    return Adapter(settings, model, form) if settings.on else None
