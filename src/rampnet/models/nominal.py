"""Nominal model: RK4 of paper Eq. (8) over the MPC step."""
from __future__ import annotations

from functools import cached_property
from typing import Any

import casadi as ca
import numpy as np

from rampnet.errors import ConfigError
from rampnet.integrators import rk4
from rampnet.models.base import DynamicsModel, Linearization, check_state_input
from rampnet.models.stage_map import StageMap
from rampnet.quadrotor.dynamics import NU, NX, nominal_ode
from rampnet.quadrotor.params import Airframe


class OdeModel(DynamicsModel):
    """RK4 (``substeps`` per dt) of a continuous ODE ``ode(x, u)`` written over any array kind.

    Values and Jacobians come from one CasADi expression graph (exact derivatives of the RK4
    map, not of the ODE), evaluated batched through a :class:`~rampnet.models.stage_map.StageMap`.
    """

    name = "ode"

    def __init__(self, airframe: Airframe, dt: float, substeps: int = 1) -> None:
        super().__init__(airframe, dt)
        if int(substeps) != substeps or substeps < 1:
            raise ConfigError("substeps", substeps, "an integer >= 1")
        self.substeps = int(substeps)

    def ode(self, x: Any, u: Any) -> Any:
        raise NotImplementedError

    def parameters(self) -> dict[str, np.ndarray]:
        """Numeric constants (e.g. trained weights) that :meth:`ode` reads through :meth:`param`.

        Compiled solvers receive them as runtime parameters, so a retrained model of the same
        architecture reuses the compiled solver instead of generating and compiling a new one.
        """
        return {}

    def param(self, name: str, like: Any) -> Any:
        """Constant ``name``: its CasADi symbol while building a parametric expression (when
        ``like`` is symbolic), else its numeric value."""
        if type(like).__module__.startswith("casadi"):
            symbols = getattr(self, "_param_symbols", None)
            return symbols[name] if symbols is not None else ca.DM(self.parameters()[name])
        return self.parameters()[name]

    @cached_property
    def _parametric(self) -> tuple[ca.Function, ca.Function, np.ndarray]:
        """(F(x, u, theta), [F, dF/dx, dF/du](x, u, theta), theta value), theta = vec'd constants."""
        x = ca.SX.sym("x", NX)
        u = ca.SX.sym("u", NU)
        values = {k: np.asarray(v, dtype=float) for k, v in self.parameters().items()}
        shapes = {k: (v.shape[0], v.shape[1] if v.ndim == 2 else 1) for k, v in values.items()}
        symbols = {k: ca.SX.sym(k, *shape) for k, shape in shapes.items()}
        theta = ca.vertcat(*(ca.vec(s) for s in symbols.values())) if symbols else ca.SX(0, 1)
        self._param_symbols = symbols
        try:
            xn = rk4(self.ode, x, u, self.dt, self.substeps)
        finally:
            self._param_symbols = None
        value = np.concatenate([v.reshape(shapes[k]).ravel(order="F") for k, v in values.items()]
                               ) if values else np.zeros(0)
        step = ca.Function("F", [x, u, theta], [xn], ["x", "u", "theta"], ["x_next"])
        lin = ca.Function("F_lin", [x, u, theta],
                          [xn, ca.densify(ca.jacobian(xn, x)), ca.densify(ca.jacobian(xn, u))])
        return step, lin, value

    @cached_property
    def _symbolic(self) -> tuple[ca.Function, ca.Function]:
        step_p, lin_p, value = self._parametric
        x = ca.SX.sym("x", NX)
        u = ca.SX.sym("u", NU)
        theta = ca.DM(value)
        step = ca.Function("F", [x, u], [step_p(x, u, theta)], ["x", "u"], ["x_next"])
        lin = ca.Function("F_lin", [x, u], list(lin_p(x, u, theta)))
        return step, lin

    @cached_property
    def _linearized(self) -> StageMap:
        """(F, dF/dx, dF/du) of the RK4 step over any stage count."""
        return StageMap(self._symbolic[1])

    def casadi_step(self) -> ca.Function:
        return self._symbolic[0]

    def casadi_step_parametric(self) -> tuple[ca.Function, np.ndarray] | None:
        """(F(x, u, theta), theta) when the model has :meth:`parameters`, else None."""
        if not self.parameters():
            return None
        step, _, value = self._parametric
        return step, value

    def step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        x, u = check_state_input(x, u)
        return rk4(self.ode, x, u, self.dt, self.substeps)

    def linearize(self, x: np.ndarray, u: np.ndarray) -> Linearization:
        x, u = check_state_input(x, u)
        return Linearization(*self._linearized(x, u))

    def describe(self) -> dict:
        return {**super().describe(), "substeps": self.substeps}


class NominalModel(OdeModel):
    """x+ = RK4 of the nominal ODE (paper Eq. 8) over dt."""

    name = "nominal"

    def ode(self, x: Any, u: Any) -> Any:
        return nominal_ode(x, u, self.airframe)
