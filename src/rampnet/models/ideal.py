"""Ideal ("perfect oracle") model: RK4 of the plant's own deterministic part.

Drag, mean wind, motor asymmetry and any mass/inertia mismatch are known exactly; only the
random parts (thrust noise, voltage noise, gusts) are unknown.  The paper's best-case bound.

A plant whose disturbances change during the flight (``Disturbances.events``): the oracle
follows the change. Its ODE is :func:`rampnet.sim.plant_ode_theta` with the changeable values
as a parameter vector; the MPC tells the model the time (:meth:`set_time`) and
:meth:`linearize` uses the values of stage k at ``t + k dt`` (the schedule is known: the
floor), entering the solver as per-stage affine models (``solver_form = "affine"``).
"""
from __future__ import annotations

from typing import Any

import numpy as np

from rampnet.models.base import Linearization, check_state_input
from rampnet.models.nominal import OdeModel
from rampnet.quadrotor.dynamics import NX
from rampnet.quadrotor.params import Airframe
from rampnet.sim import Disturbances, plant_ode, plant_ode_theta


class IdealModel(OdeModel):
    """x+ = RK4 over dt of ``plant_ode`` (the true plant with its noise processes off)."""

    name = "ideal"

    def __init__(self, airframe: Airframe, dt: float, disturbances: Disturbances,
                 substeps: int = 1) -> None:
        super().__init__(airframe, dt, substeps)
        self.disturbances = disturbances
        self.changes = bool(disturbances.events)
        self.t = 0.0
        if self.changes:
            self.solver_form = "affine"

    def set_time(self, t: float) -> None:
        self.t = float(t)

    def parameters(self) -> dict[str, np.ndarray]:
        if not self.changes:
            return {}
        return {"theta": self.disturbances.theta_at([self.t])[0]}

    def ode(self, x: Any, u: Any) -> Any:
        if self.changes:
            return plant_ode_theta(x, u, self.airframe, self.param("theta", x))
        return plant_ode(x, u, self.airframe, self.disturbances)

    def casadi_step(self):
        return None if self.changes else super().casadi_step()

    def linearize(self, x: np.ndarray, u: np.ndarray) -> Linearization:
        if not self.changes:
            return super().linearize(x, u)
        x, u = check_state_input(x, u)
        n = x.shape[0]
        theta = self.disturbances.theta_at(self.t + self.dt * np.arange(n))
        lin = self._parametric[1].map(n)
        F, A, B = (np.asarray(a) for a in lin(x.T, u.T, theta.T))
        return Linearization(F.T.copy(), A.reshape(NX, n, NX).transpose(1, 0, 2).copy(),
                             B.reshape(NX, n, -1).transpose(1, 0, 2).copy())

    def describe(self) -> dict:
        return {**super().describe(), "disturbances": self.disturbances.to_dict()}
