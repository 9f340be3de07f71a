"""``params``: ``a_lin = Phi(x, u) theta``, theta = [thrust scale error s, body linear drag k
(3, N/(m/s)), horizontal world force f (2, N: the wind's, f = R diag(k) R^T w)], fitted by
recursive least squares with forgetting, a covariance bound and a box (near hover a vertical
force would be collinear with s: it is left out, the thrust scale takes a vertical residual).

Its reference maths is written here as CasADi expressions (the regressor and the RLS
update; tests/test_adaptation.py holds them against a NumPy RLS with its regressor from
rotation matrices); its Python path and its C step are built from them by
:class:`~rampnet.control.adapt.symbolic.SymbolicMethod`.

Regressor (3 x 6) at a state x and thrusts u, m the airframe's mass::

    Phi = [R e3 sum(u) / m,  -R e_j (R^T v)_j / m  (j = x, y, z),  e_x / m,  e_y / m]

so that ``Phi theta`` with theta = [thrust scale error, body linear drag (3), horizontal
world force (2)] is the residual world acceleration those parameters explain.

RLS update (forgetting lambda, measurement std r, prior std per parameter, box [lo, hi]),
with y (3) the measured residual::

    K = P Phi^T (Phi P Phi^T + lambda r^2 I)^-1
    theta+ = clip(theta + K (y - Phi theta), lo, hi)
    P+ = sym((P - K Phi P) / lambda), each diagonal bounded by its prior (rows and columns
    of a diagonal beyond it scaled back: no wind-up without excitation)
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from rampnet.control.adapt.symbolic import SymbolicMethod
from rampnet.quadrotor.quaternion import quat_rotate, quat_rotate_inverse

__all__ = ["Params", "regressor", "rls_update"]

#: thrust scale error, k_x, k_y, k_z, f_x, f_y
N_PARAMS = 6


def regressor(x, u, mass: float):
    """Phi (3, 6) SX at a state x (13) and thrusts u (4) (SX column vectors)."""
    q = [x[3 + i] for i in range(4)]
    norm = ca.sqrt(q[0] ** 2 + q[1] ** 2 + q[2] ** 2 + q[3] ** 2)
    q = [qi / norm for qi in q]
    vb = quat_rotate_inverse(q, [x[7], x[8], x[9]])
    axes = [quat_rotate(q, e) for e in ((1, 0, 0), (0, 1, 0), (0, 0, 1))]  # R e_j
    thrust = (u[0] + u[1] + u[2] + u[3]) / mass
    cols = [ca.vertcat(*[a * thrust for a in axes[2]])]
    cols += [ca.vertcat(*[-a * vb[j] / mass for a in axes[j]]) for j in range(3)]
    cols += [ca.DM([1.0 / mass, 0.0, 0.0]), ca.DM([0.0, 1.0 / mass, 0.0])]
    return ca.horzcat(*cols)


def rls_update(P, theta, Phi, y, forgetting: float, r: float, prior2, lo, hi):
    """``(P+, theta+)`` of the RLS update (module docstring) as CasADi expressions: P (n, n),
    theta (n), Phi (3, n), y (3); ``prior2`` the prior variances (n), [lo, hi] the box."""
    PPt = P @ Phi.T
    S = Phi @ PPt + forgetting * r * r * ca.DM.eye(3)
    K = ca.solve(S, PPt.T).T
    th_new = ca.fmin(ca.fmax(theta + K @ (y - Phi @ theta), ca.DM(lo)), ca.DM(hi))
    Pn = (P - K @ PPt.T) / forgetting
    Pn = 0.5 * (Pn + Pn.T)
    scale = ca.sqrt(ca.fmax(ca.diag(Pn) / ca.DM(prior2), 1.0))
    return Pn / (scale @ scale.T), th_new


class Params(SymbolicMethod):
    """theta (6) by the RLS above; s = [theta (6), P (6 x 6) column-major, angular].

    ``box``: (prior std, lo, hi) of theta (6 each) instead of the defaults (thrust scale 0.3,
    drag 0.5 N/(m/s), force 0.5 g m N, each x ``prior_std``; the box: thrust scale +-0.8,
    drag [-0.5, 3], the force bounded by ``max_acceleration`` m)."""

    names = ("thrust_scale", "k_x", "k_y", "k_z", "f_x", "f_y")
    n_lin, n_lin_cov = N_PARAMS, N_PARAMS * N_PARAMS
    points = True

    def __init__(self, settings, model, prediction, box=None) -> None:
        if box is None:
            mass, g = model.airframe.mass, model.airframe.gravity
            prior = settings.prior_std * np.array([0.3, 0.5, 0.5, 0.2] + [0.5 * g * mass] * 2)
            f_max = settings.max_acceleration * mass
            box = (prior, np.array([-0.8, -0.5, -0.5, -0.5, -f_max, -f_max]),
                   np.array([0.8, 3.0, 3.0, 3.0, f_max, f_max]))
        prior, lo, hi = box
        self.prior2 = np.asarray(prior, dtype=np.float64) ** 2
        self._lo, self._hi = np.asarray(lo, float), np.asarray(hi, float)
        super().__init__(settings, model, prediction)
        n = N_PARAMS
        #: theta (6) and its covariance P (6, 6): views of :attr:`s`
        self.theta = self.s[:n]
        self.P = self.s[n:n + n * n].reshape(n, n, order="F")  # a view: s is contiguous

    def prior_lin(self) -> np.ndarray:
        return np.concatenate([np.zeros(N_PARAMS), np.diag(self.prior2).ravel(order="F")])

    def updated_lin(self, sv, y, xo, ub) -> list:
        s, n = self.settings, N_PARAMS
        th, P = sv[0:n], ca.reshape(sv[n:n + n * n], n, n)
        Pn, thn = rls_update(P, th, regressor(xo, ub, self.mass), y[0:3], s.forgetting,
                             s.measurement_std, self.prior2, self._lo, self._hi)
        return [thn, ca.vec(Pn)]

    def stage_corrections(self, sv, w, X, U, n: int):
        th = sv[0:N_PARAMS]
        return ca.horzcat(*[ca.vertcat(regressor(X[:, k], U[:, k], self.mass) @ th, w)
                            for k in range(n)])
