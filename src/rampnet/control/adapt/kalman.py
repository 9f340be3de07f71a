"""The random-walk Kalman filter of the adaptation methods, written once.

``x_{k+1} = x_k + w``, ``w ~ N(0, q^2)``; ``y = x + v``, ``v ~ N(0, r^2)``, independent per
component. :func:`kf_update` is the same arithmetic on NumPy arrays and CasADi vectors: the
NumPy filter (:class:`RandomWalkKf`), the CasADi expressions of the observer and of every
method's angular estimate, and the C of last-layer's step (:func:`kf_function`, generated
from it) all run it.
"""
from __future__ import annotations

import casadi as ca
import numpy as np


def kf_update(x, P, y, q2: float, r2: float):
    """One step of independent random-walk Kalman filters (measured directly), elementwise:
    ``(x+, P+)``. The same arithmetic on NumPy arrays and CasADi vectors."""
    P = P + q2
    k = P / (P + r2)
    return x + k * (y - x), P * (1.0 - k)


def kf_function(name: str, n: int, q2: float, r2: float) -> ca.Function:
    """:func:`kf_update` of n components as a CasADi function ``(x, P, y) -> (x+, P+)``
    (what a C step generates its filter from)."""
    x, P, y = ca.SX.sym("x", n), ca.SX.sym("P", n), ca.SX.sym("y", n)
    return ca.Function(name, [x, P, y], list(kf_update(x, P, y, q2, r2)))


class RandomWalkKf:
    """Independent scalar Kalman filters of n random-walk states (measured directly).

    ``x`` and ``P`` (n,) are updated in place (a compiled step holds them).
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
