"""The ``params`` adaptation's symbolic pieces (:mod:`rampnet.control.adapt`), compiled by
:mod:`rampnet.control.adapt_compiled`: its regressor and the RLS update, and the buffered
call of a CasADi function on NumPy arrays that the compiled adapter uses.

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
