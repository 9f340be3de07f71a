"""The ``params`` adaptation's numbers (:mod:`rampnet.control.adapt`) as buffered CasADi
functions: its regressor, the correction over N stages and the RLS update, each one call per
control step (a few microseconds, where the same arithmetic in NumPy is ~60 small calls).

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

from rampnet.quadrotor.quaternion import quat_rotate, quat_rotate_inverse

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


class _Buffered:
    """``fn`` evaluated through CasADi's buffer interface on fixed NumPy arrays (dense
    inputs and outputs, column-major): ``__call__(*arrays) -> outputs`` (views, valid until
    the next call)."""

    def __init__(self, fn: ca.Function) -> None:
        self.args = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self.res = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        self.buf, self.trig = fn.buffer()
        for i, a in enumerate(self.args):
            self.buf.set_arg(i, memoryview(a))
        for i, a in enumerate(self.res):
            self.buf.set_res(i, memoryview(a))

    def __call__(self, *arrays) -> list[np.ndarray]:
        for buf, a in zip(self.args, arrays):
            buf[:] = a
        self.trig()
        return self.res


class ParamsCore:
    """The regressor's correction over N stages and the RLS update of one airframe."""

    def __init__(self, mass: float, prior: np.ndarray, r: float, forgetting: float,
                 lo: np.ndarray, hi: np.ndarray) -> None:
        self.mass = float(mass)
        self.prior2 = np.asarray(prior, dtype=np.float64) ** 2
        self._acc: dict[int, _Buffered] = {}
        x, u, y = ca.SX.sym("x", 13), ca.SX.sym("u", 4), ca.SX.sym("y", 3)
        th, P = ca.SX.sym("theta", N_PARAMS), ca.SX.sym("P", N_PARAMS, N_PARAMS)
        Phi = regressor(x, u, self.mass)
        PPt = P @ Phi.T
        S = Phi @ PPt + forgetting * r * r * ca.DM.eye(3)
        K = ca.solve(S, PPt.T).T
        th_new = ca.fmin(ca.fmax(th + K @ (y - Phi @ th), ca.DM(lo)), ca.DM(hi))
        Pn = (P - K @ PPt.T) / forgetting
        Pn = 0.5 * (Pn + Pn.T)
        scale = ca.sqrt(ca.fmax(ca.diag(Pn) / ca.DM(self.prior2), 1.0))
        Pn = Pn / (scale @ scale.T)
        self._update = _Buffered(ca.Function("rls_update", [P, th, x, u, y], [Pn, th_new]))

    def update(self, P: np.ndarray, theta: np.ndarray, x: np.ndarray, u: np.ndarray,
               y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(P+, theta+) after the measurement y (3) at (x (13), u (4)): fresh arrays."""
        Pn, th = self._update(P.ravel(order="F"), theta, x, u, y)
        return Pn.reshape(N_PARAMS, N_PARAMS, order="F").copy(), th.copy()

    def acceleration(self, X: np.ndarray, U: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """``Phi(x_k, u_k) theta`` (n, 3) at states (n, 13) and thrusts (n, 4)."""
        n = X.shape[0]
        fn = self._acc.get(n)
        if fn is None:
            Xs, Us = ca.SX.sym("X", 13, n), ca.SX.sym("U", 4, n)
            th = ca.SX.sym("theta", N_PARAMS)
            out = ca.horzcat(*[regressor(Xs[:, k], Us[:, k], self.mass) @ th
                               for k in range(n)])
            fn = self._acc[n] = _Buffered(ca.Function("params_acc", [Xs, Us, th], [out]))
        return fn(X.ravel(), U.ravel(), theta)[0].reshape(n, 3).copy()
