"""``observer``: a constant residual acceleration ``a_lin = d``, d a random walk, estimated by
a Kalman filter per component (offset-free MPC's disturbance observer).

Its reference maths is :func:`~rampnet.control.adapt.kalman.kf_update` (on NumPy:
:class:`~rampnet.control.adapt.kalman.RandomWalkKf`); its Python path and its C step are
built from the same expressions by :class:`~rampnet.control.adapt.symbolic.SymbolicMethod`.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from rampnet.control.adapt.kalman import kf_update
from rampnet.control.adapt.symbolic import SymbolicMethod

__all__ = ["Observer"]


class Observer(SymbolicMethod):
    """The random-walk Kalman filter of the linear residual; s = [d (3), P (3), angular]."""

    names = ("a_x", "a_y", "a_z")
    n_lin = n_lin_cov = 3
    points = False  # one value at every stage

    def prior_lin(self) -> np.ndarray:
        return np.concatenate([np.zeros(3), np.full(3, self.settings.max_acceleration ** 2)])

    def updated_lin(self, sv, y, xo, ub) -> list:
        s = self.settings
        a, P = kf_update(sv[0:3], sv[3:6], y[0:3], s.process_std ** 2, s.measurement_std ** 2)
        return [a, P]

    def stage_corrections(self, sv, w, X, U, n: int):
        return ca.repmat(ca.vertcat(sv[0:3], w), 1, n)
