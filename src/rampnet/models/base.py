"""The protocol every dynamics model follows: a discrete step x+ = F(x, u) over dt.

How a model reaches a solver and an adapter is one value, :meth:`DynamicsModel.form`
(a :class:`ModelForm`), computed once per controller from the hooks below:
  * ``casadi_step()`` returns a CasADi ``Function`` F(x, u) -> x+ when the model is cheap as a
    symbolic expression (nominal RK4, GP mean, small KNODE): the solver compiles it.
  * ``linearize(xs, us)`` returns batched values and Jacobians at N stage points; the MPC passes
    them as per-stage parameters (F0, A, B) of an affine model, the "Real-time Neural MPC" way,
    so a large network (the PINN) is never turned into generated C code.
  * hybrid: ``casadi_base_step()`` (a symbolic base B, compiled) plus a learned correction
    c = F - B entered as per-stage affine parameters from ``linearize_correction`` (RAMP-Net:
    the nominal base of its flow map compiled, only the network linearised outside).
Every model provides ``linearize``; ``casadi_step`` and ``casadi_base_step`` may return None.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any

import numpy as np

from rampnet.errors import ConfigError, ShapeError
from rampnet.quadrotor.dynamics import NU, NX
from rampnet.quadrotor.params import Airframe


@dataclass
class Linearization:
    """Batched values and Jacobians of F at N points.

    Attributes:
        F: (N, 13) next states F(x_i, u_i).
        A: (N, 13, 13) dF/dx.
        B: (N, 13, 4) dF/du.
    """

    F: np.ndarray
    A: np.ndarray
    B: np.ndarray

    def is_finite(self) -> bool:
        return bool(np.isfinite(self.F).all() and np.isfinite(self.A).all()
                    and np.isfinite(self.B).all())

    def max_abs_jacobian(self) -> float:
        """The largest |entry| of A and B."""
        return float(max(np.abs(self.A).max(), np.abs(self.B).max()))

    #: no network features (see :attr:`ReducedLinearization.features`)
    features = None


@dataclass
class ReducedLinearization:
    """Values and Jacobians of F at N points in the inputs F depends on, z = [x[x_cols], u].

    Attributes:
        F: (N, 13) values.
        J: (N, 13, k + 4) dF/dz: the columns ``x_cols`` of dF/dx, then dF/du (float32 or 64).
        z: (N, k + 4) the points [x[x_cols], u] (float64).
        x_cols: (k,) increasing state indices; dF/dx is zero in the other columns.
    ``A`` (N, 13, 13) and ``B`` (N, 13, 4) are the dense float64 Jacobians, built on access,
    so it reads as a :class:`Linearization`; ``features``: see below.
    """

    F: np.ndarray
    J: np.ndarray
    z: np.ndarray
    x_cols: np.ndarray
    #: (N, H) a network model's last hidden features at the points (what last-layer
    #: adaptation maps, :meth:`DynamicsModel.last_features`), or None
    features: np.ndarray | None = None

    @property
    def A(self) -> np.ndarray:
        A = np.zeros(self.F.shape + (self.F.shape[1],))
        A[:, :, self.x_cols] = self.J[:, :, :len(self.x_cols)]
        return A

    @property
    def B(self) -> np.ndarray:
        return self.J[:, :, len(self.x_cols):].astype(np.float64)

    def is_finite(self) -> bool:
        return bool(np.isfinite(self.F).all() and np.isfinite(self.J).all())

    def max_abs_jacobian(self) -> float:
        """The largest |entry| of dF/dx and dF/du."""
        return float(np.abs(self.J).max())


@dataclass(frozen=True)
class ModelForm:
    """How one model enters the MPC's solver and its adapter: one value, computed once per
    controller (:meth:`DynamicsModel.form`) and handed to both, instead of each probing the
    model's optional hooks in its own way.

    Attributes:
        solver: "compiled" (``solver_step`` becomes generated solver code), "hybrid" (``base``
            compiled, the learned correction c = F - B as per-stage affine parameters from
            ``linearize_correction``) or "affine" (the whole step as per-stage affine models
            from ``linearize``).
        solver_step: the CasADi step F(x, u) (or F(x, u, theta)) the solver compiles, or None.
        theta: the constants of a parametric ``solver_step`` (runtime parameters), or None.
        symbolic: the model's symbolic step F(x[nx], u[nu]) -> x+ whatever the solver form
            (what an adapter predicts with), or None.
        base: the symbolic base B of a step split as F = B + c, where the model has no
            ``symbolic`` step, or None.
        x_cols: the states the correction depends on (hybrid form), or None.
        nx, nu: the state and input sizes the solver works in (13 and 4 without an
            actuator state).
        motor_time_constant: s, the first-order rotor lag of a model with the rotor thrusts
            as states 13..16 (:class:`rampnet.models.actuator.ActuatedModel`); 0 = none.
    """

    solver: str
    solver_step: Any = None
    theta: np.ndarray | None = None
    symbolic: Any = None
    base: Any = None
    x_cols: tuple[int, ...] | None = None
    nx: int = NX
    nu: int = NU
    motor_time_constant: float = 0.0

    @property
    def hybrid(self) -> bool:
        """A compiled base step plus a learned correction linearised outside the solver."""
        return self.solver == "hybrid"

    @property
    def needs_linearization(self) -> bool:
        """The controller linearises the model (or its correction) at every step."""
        return self.solver != "compiled"


def check_state_input(x: np.ndarray, u: np.ndarray, nx: int = NX
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Validate and convert (…, nx) states (13; 17 with the rotor thrusts) and (…, 4) inputs
    to float64 arrays."""
    x = np.asarray(x, dtype=np.float64)
    u = np.asarray(u, dtype=np.float64)
    if x.ndim == 0 or x.shape[-1] != nx:
        raise ShapeError("x", x.shape, f"(..., {nx})")
    if u.ndim == 0 or u.shape[-1] != NU:
        raise ShapeError("u", u.shape, f"(..., {NU})")
    return x, u


class DynamicsModel(ABC):
    """A discrete-time model x+ = F(x, u) over a fixed step ``dt`` (s).

    Shapes: ``step`` takes (..., 13) and (..., 4) NumPy arrays (float64) and returns (..., 13);
    ``linearize`` takes (N, 13) and (N, 4).
    """

    name: str = "model"

    def __init__(self, airframe: Airframe, dt: float) -> None:
        if not (np.isfinite(dt) and dt > 0):
            raise ConfigError("dt", dt, "a finite step > 0 s")
        self.airframe = airframe
        self.dt = float(dt)

    @abstractmethod
    def step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Next state(s) F(x, u), shape (..., 13)."""

    @abstractmethod
    def linearize(self, x: np.ndarray, u: np.ndarray) -> Linearization:
        """Values and Jacobians of F at (N, 13) states and (N, 4) inputs."""

    def casadi_step(self):
        """A CasADi Function F(x[13], u[4]) -> x+[13], or None if the model has none."""
        return None

    def casadi_step_parametric(self):
        """(F(x, u, theta), theta value) with the model's constants as a parameter vector, so a
        compiled solver serves every model of one architecture; None if not offered."""
        return None

    def casadi_base_step(self):
        """A CasADi SX Function B(x[13], u[4]) -> x+[13] with F = B + c, c a learned correction
        that :meth:`linearize_correction` linearises; None if the model has no such split."""
        return None

    #: how a compiled solver takes a model that offers a symbolic step: "compiled" (the step
    #: becomes generated solver code, linearised there) or "affine" (the controller's batched
    #: :meth:`linearize` as per-stage affine models: for models whose batched Jacobian is
    #: much cheaper than the generated one). Either way the RTI QP is the same.
    solver_form = "compiled"

    #: states the correction of :meth:`linearize_correction` depends on (others: zero columns)
    correction_x_cols = tuple(range(NX))

    def linearize_correction(self, x: np.ndarray, u: np.ndarray
                             ) -> Linearization | ReducedLinearization:
        """Values and Jacobians of c = F - B at (N, 13), (N, 4) (see :meth:`casadi_base_step`);
        a :class:`ReducedLinearization` in ``correction_x_cols`` and u where the model gives
        that form (cheaper to check and pack)."""
        raise NotImplementedError(f"{type(self).__name__} has no base step / correction split")

    def correction_value(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The value of c = F - B (n, 13) at (n, 13), (n, 4) (see :meth:`casadi_base_step`);
        this default evaluates both (a model with a cheaper way overrides it)."""
        base = self.casadi_base_step()
        if base is None:
            raise NotImplementedError(f"{type(self).__name__} has no base step / correction split")
        x, u = check_state_input(x, u)
        return self.step(x, u) - np.asarray(base.map(x.shape[0])(x.T, u.T)).T

    def last_features(self, x: np.ndarray, u: np.ndarray) -> np.ndarray | None:
        """The last hidden layer's activations (n, H) of a network model at (n, 13), (n, 4)
        (what last-layer adaptation maps linearly); None for a model without one."""
        return None

    def correction_entry(self):
        """The learned correction's value (and the last features) at one state (see
        :meth:`correction_value`, :meth:`last_features`) as a C entry for a caller's own C
        step, or None (this default: the model has none). See
        :meth:`rampnet.models.pinn.PinnModel.correction_entry`."""
        return None

    def correction_and_features(self, x: np.ndarray, u: np.ndarray
                                ) -> tuple[np.ndarray, np.ndarray | None]:
        """(:meth:`correction_value`, :meth:`last_features`) at (n, 13), (n, 4): (n, 13) and
        (n, H) or None; a model whose one pass gives both overrides it."""
        return self.correction_value(x, u), self.last_features(x, u)

    def set_time(self, t: float) -> None:
        """Told the flight time t (s) before each control step (a model that follows a known
        schedule, e.g. the oracle of a changing plant, uses it; others ignore it)."""
        return None

    def form(self) -> ModelForm:
        """How this model enters a solver and an adapter (see :class:`ModelForm`), built from
        the hooks :meth:`casadi_step`, :meth:`casadi_step_parametric`,
        :meth:`casadi_base_step`, :attr:`solver_form` and :attr:`correction_x_cols`."""
        if self.solver_form not in ("compiled", "affine"):
            raise ConfigError(f"{type(self).__name__}.solver_form", self.solver_form,
                              '"compiled" or "affine"')
        symbolic = self.casadi_step()
        solver_step = theta = None
        if self.solver_form == "compiled":
            parametric = self.casadi_step_parametric()
            solver_step, theta = parametric if parametric is not None else (symbolic, None)
        base = self.casadi_base_step() if solver_step is None else None
        if solver_step is not None:
            return ModelForm("compiled", solver_step=solver_step, theta=theta, symbolic=symbolic)
        if base is not None:
            return ModelForm("hybrid", symbolic=symbolic, base=base,
                             x_cols=tuple(int(i) for i in self.correction_x_cols))
        return ModelForm("affine", symbolic=symbolic)

    def describe(self) -> dict:
        """Metadata stored with flight logs."""
        return {"model": self.name, "dt": self.dt, "airframe": self.airframe.name}
