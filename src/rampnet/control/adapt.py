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
  (:mod:`rampnet.control.adapt_params`: compiled, one call per step; near
  hover a vertical force would be collinear with s: it is left out, the thrust scale takes
  a vertical residual);
* ``last-layer``: ``a_lin = Theta^T [h(x, u), 1]``, h the network's last hidden features
  (:meth:`DynamicsModel.last_features`), Theta ((H + 1) x 3) by RLS with one covariance
  shared by the three outputs (Neural-Fly's law), forgetting, a covariance bound and a bound
  on |Theta| (projection: scaled back onto the ball).

The angular residual ``a_ang`` (with ``angular``) is, for every method, a constant with a
random-walk Kalman filter of its own measurement noise (the rotor-thrust noise makes one
0.05 s measurement of the body angular acceleration ~10 x noisier than the linear one).

Safety: a measurement that is non-finite or beyond ``gate`` is rejected; an estimate that
becomes non-finite resets the estimator; the correction is clipped to ``max_acceleration`` /
``max_angular``. Each is counted (:attr:`Adapter.counts`) and reported in the flight's
summary.
"""
from __future__ import annotations

from collections import Counter, deque
from itertools import islice

import numpy as np

from rampnet.control.adapt_params import ParamsCore
from rampnet.control.settings import AdaptSettings
from rampnet.errors import ConfigError
from rampnet.models.base import DynamicsModel
from rampnet.models.stage_map import StageMap
from rampnet.quadrotor.dynamics import NX

__all__ = ["Adapter", "make_adapter", "RandomWalkKf", "SharedRls"]

#: s: how close a buffered time must be to t - dt to start the measured window
_T_TOL = 1e-6


class RandomWalkKf:
    """Independent scalar Kalman filters of n random-walk states (measured directly).

    ``x_{k+1} = x_k + w``, ``w ~ N(0, q^2)``; ``y = x + v``, ``v ~ N(0, r^2)``.
    """

    def __init__(self, n: int, q: float, r: float, p0: float) -> None:
        self.n, self.q2, self.r2, self.p0 = n, q * q, r * r, p0 * p0
        self.reset()

    def reset(self) -> None:
        self.x = np.zeros(self.n)
        self.P = np.full(self.n, self.p0)

    def update(self, y: np.ndarray) -> None:
        self.P += self.q2
        k = self.P / (self.P + self.r2)
        self.x += k * (y - self.x)
        self.P *= 1.0 - k


class _ParamsState:
    """theta (6) and its covariance P (6, 6) of the params method (updated by
    :class:`~rampnet.control.adapt_params.ParamsCore`), from the prior."""

    def __init__(self, prior: np.ndarray) -> None:
        self.prior2 = np.asarray(prior, dtype=np.float64) ** 2
        self.reset()

    def reset(self) -> None:
        self.theta = np.zeros(self.prior2.shape[0])
        self.P = np.diag(self.prior2)


class SharedRls:
    """RLS of ``y = Theta^T phi`` (phi (n,), y (m,)) with one covariance P (n, n) for the m
    outputs (Neural-Fly), forgetting, each diagonal of the covariance bounded by its prior,
    and Theta projected onto the Frobenius ball of radius ``bound``."""

    def __init__(self, n: int, m: int, prior: float, r: float, forgetting: float,
                 bound: float) -> None:
        self.n, self.m, self.prior2 = n, m, prior * prior
        self.r2, self.lam, self.bound = r * r, forgetting, bound
        self.reset()

    def reset(self) -> None:
        self.Theta = np.zeros((self.n, self.m))
        self.P = np.eye(self.n) * self.prior2

    def update(self, phi: np.ndarray, y: np.ndarray) -> None:
        Pphi = self.P @ phi
        denom = self.lam * self.r2 + phi @ Pphi
        K = Pphi / denom
        self.Theta += np.outer(K, y - phi @ self.Theta)
        norm = np.linalg.norm(self.Theta)
        if norm > self.bound:
            self.Theta *= self.bound / norm
        P = (self.P - np.outer(K, Pphi)) / self.lam
        # bound each diagonal by the prior, shrinking only the directions beyond it (a
        # global scale would also kill the gain of the excited directions)
        scale = np.sqrt(np.maximum(np.diag(P) / self.prior2, 1.0))
        self.P = P / np.outer(scale, scale)


class Adapter:
    """The online correction of one MPC's model (see the module docstring).

    Call :meth:`observe` with the measured state at the start of each control step, then
    :meth:`correction` for the per-stage offsets, then :meth:`record` with the command
    applied. :attr:`history` holds one row of :meth:`estimate` per :meth:`record` (one per
    control step).
    """

    def __init__(self, settings: AdaptSettings, model: DynamicsModel) -> None:
        self.settings, self.model = settings, model
        self.dt = model.dt
        self.mass = model.airframe.mass
        s = settings
        # the linear residual: the observer's KF, else the method's RLS; the angular residual
        # (every method, with ``angular``): a KF with its own (larger) measurement noise
        self._kf = RandomWalkKf(3, s.process_std, s.measurement_std, s.max_acceleration)
        self._kf_ang = RandomWalkKf(3, s.angular_process_std, s.angular_measurement_std,
                                    s.max_angular)
        self._rls = None
        self._params = None
        if s.method == "params":
            # priors: thrust scale 0.3, drag 0.5 N/(m/s), force 0.5 g m N (scaled by prior_std)
            g = model.airframe.gravity
            prior = s.prior_std * np.array([0.3, 0.5, 0.5, 0.2] + [0.5 * g * self.mass] * 2)
            f_max = s.max_acceleration * self.mass
            lo = np.array([-0.8, -0.5, -0.5, -0.5, -f_max, -f_max])
            hi = np.array([0.8, 3.0, 3.0, 3.0, f_max, f_max])
            self._params = ParamsCore(self.mass, prior, s.measurement_std, s.forgetting,
                                      lo, hi)
            self._rls = _ParamsState(prior)
        elif s.method == "last-layer":
            h = model.last_features(np.zeros((1, NX)), np.zeros((1, 4)))
            if h is None:
                raise ConfigError("adapt.method", s.method, f"observer or params: model "
                                  f"{model.name!r} has no last hidden layer (last-layer "
                                  "adaptation is for the network models: ramp-net, knode)")
            self._rls = SharedRls(h.shape[1] + 1, 3, s.prior_std, s.measurement_std,
                                  s.forgetting, 4.0 * s.max_acceleration)
        elif s.method != "observer":
            raise ConfigError("adapt.method", s.method, "observer, params or last-layer")
        self.names = self._names()
        self._lim = np.array([s.max_acceleration] * 3 + [s.max_angular] * 3)
        step = model.casadi_step()
        #: the model's one-step prediction of one state: its symbolic step through a buffered
        #: CasADi map where it has one (the same RK4 expression, ~100x faster than the NumPy
        #: ODE for one state), else ``model.step``
        self._stage = StageMap(step) if step is not None else None
        self.reset()

    def _names(self) -> list[str]:
        ang = ["a_wx", "a_wy", "a_wz"] if self.settings.angular else []
        if self.settings.method == "observer":
            return ["a_x", "a_y", "a_z"] + ang
        if self.settings.method == "params":
            return ["thrust_scale", "k_x", "k_y", "k_z", "f_x", "f_y"] + ang
        return ["a_x", "a_y", "a_z"] + ang  # last-layer: its correction at the current state

    def _reset_estimates(self) -> None:
        self._kf.reset()
        self._kf_ang.reset()
        if self._rls is not None:
            self._rls.reset()

    def reset(self) -> None:
        self._reset_estimates()
        self._buffer: deque = deque()
        self.counts: Counter[str] = Counter()
        self.history: list[np.ndarray] = []
        self._a0 = np.zeros(6)  # the correction at stage 0 of the last step (m/s^2, rad/s^2)

    # -- the measurement -----------------------------------------------------------------
    def _window(self, t: float):
        """(x_old, u_bar) of the model step ending at t (the state dt ago and the mean of the
        commands applied since), or None."""
        buf = self._buffer
        while buf and buf[0][0] < t - self.dt - _T_TOL:
            buf.popleft()
        if not buf or abs(buf[0][0] - (t - self.dt)) > _T_TOL:
            return None
        u_sum = buf[0][2].copy()
        for e in islice(buf, 1, None):  # no copy of the window per control step
            u_sum += e[2]
        return buf[0][1], u_sum / len(buf)

    def observe(self, t: float, x: np.ndarray) -> None:
        """Update the estimate from the transition ending at (t, x)."""
        finite = bool(np.isfinite(x).all())
        if not finite:
            self.counts["rejected_nonfinite"] += 1
        win = self._window(t) if finite else None
        if win is not None:
            x_old, u_bar = win
            pred = (self._stage(x_old[None], u_bar[None], copy=False)[0][0]
                    if self._stage is not None else self.model.step(x_old[None], u_bar[None])[0])
            r = (x - pred) / self.dt
            y = np.concatenate([r[7:10], r[10:13]]) if self.settings.angular else r[7:10]
            if not np.isfinite(y).all():
                self.counts["rejected_nonfinite"] += 1
            elif np.abs(y).max() > self.settings.gate:
                self.counts["rejected_gate"] += 1
            else:
                self._update(y, x_old, u_bar)
                self.counts["updates"] += 1
                if not self._finite():
                    self.counts["resets"] += 1
                    self._reset_estimates()

    def _update(self, y, x_old, u_bar) -> None:
        method = self.settings.method
        if self.settings.angular:
            self._kf_ang.update(y[3:])
        if method == "observer":
            self._kf.update(y[:3])
        elif method == "params":
            st = self._rls
            st.P, st.theta = self._params.update(st.P, st.theta, x_old, u_bar, y[:3])
        else:
            h = self.model.last_features(x_old[None], u_bar[None])[0]
            self._rls.update(np.append(h, 1.0), y[:3])

    def _finite(self) -> bool:
        parts = [self._kf.x, self._kf.P, self._kf_ang.x, self._kf_ang.P]
        if self._rls is not None:
            parts += [getattr(self._rls, "theta", None), getattr(self._rls, "Theta", None),
                      self._rls.P]
        return all(np.isfinite(a).all() for a in parts if a is not None)

    # -- the correction ------------------------------------------------------------------
    def acceleration(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """The estimated residual acceleration (n, 6) at (n, 13), (n, 4), unclipped."""
        n = X.shape[0]
        a = np.zeros((n, 6))
        method = self.settings.method
        if method == "observer":
            a[:, :3] = self._kf.x
        elif method == "params":
            a[:, :3] = self._params.acceleration(X, U, self._rls.theta)
        else:
            h = self.model.last_features(X, U)
            a[:, :3] = h @ self._rls.Theta[:-1] + self._rls.Theta[-1]
        if self.settings.angular:
            a[:, 3:] = self._kf_ang.x
        return a

    def correction(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """Per-stage additive state offsets (n, 13) at the stage points (n, 13), (n, 4)."""
        observer = self.settings.method == "observer"  # one value for every stage
        a = self.acceleration(X[:1], U[:1]) if observer else self.acceleration(X, U)
        if (np.abs(a) > self._lim).any():
            self.counts["clipped"] += 1
            a = np.clip(a, -self._lim, self._lim)
        self._a0 = a[0]
        dt = self.dt
        out = np.zeros((a.shape[0], NX))
        out[:, 0:3] = 0.5 * dt * dt * a[:, :3]
        out[:, 7:10] = dt * a[:, :3]
        out[:, 10:13] = dt * a[:, 3:]
        return np.repeat(out, X.shape[0], axis=0) if observer else out

    def record(self, t: float, x: np.ndarray, u: np.ndarray) -> None:
        """The command ``u`` (4,) applied from time t at the measured state x (and one row of
        :meth:`estimate` in :attr:`history`: one per control step)."""
        self.history.append(self.estimate())
        if self._buffer and t <= self._buffer[-1][0]:  # time went back: a new window
            self._buffer.clear()
        if np.isfinite(x).all() and np.isfinite(u).all():
            self._buffer.append((float(t), np.array(x, dtype=float), np.array(u, dtype=float)))

    # -- what it knows -------------------------------------------------------------------
    def estimate(self) -> np.ndarray:
        """The current estimates, one per :attr:`names`."""
        s = self.settings
        ang = self._kf_ang.x if s.angular else np.zeros(0)
        if s.method == "observer":
            return np.concatenate([self._kf.x, ang])
        if s.method == "params":
            return np.concatenate([self._rls.theta, ang])
        return np.concatenate([self._a0[:3], ang])  # last-layer: its correction at the state

    def summary(self) -> dict:
        """Counts and the estimate names (what a flight's config records)."""
        return {"method": self.settings.method, "names": list(self.names),
                "counts": dict(self.counts)}


def make_adapter(settings: AdaptSettings, model: DynamicsModel) -> Adapter | None:
    """The adapter ``settings`` names for ``model``, None when adaptation is off."""
    return Adapter(settings, model) if settings.on else None
