"""RAMP-Net with identified physics: the PINN flow map of :class:`~rampnet.models.pinn.PinnModel`
whose base is the physics family :func:`rampnet.quadrotor.idphysics.family_ode` at the
identified parameters theta instead of the nominal ODE.

``phi(T; x, u) = RK4_T^theta(x, u) + T N(T, x, u)`` ("nominal" ansatz; "taylor":
``x + T f_theta(x, u) + T N``). Everything else is the paper RAMP-Net's: the network, its
batched values and Jacobians (``linearize_correction``) and the hybrid acados MPC, which
compiles ``casadi_base_step`` (the family with theta as constants) and takes the network
part as per-stage parameters. At the nominal theta the model is the paper's RAMP-Net
exactly (tested). The model file is a PINN file of its own format ``rampnet.pinn-id/1`` with
theta in its header (``extra.physics``, JSON); no pickle.
"""
from __future__ import annotations

import os

from rampnet.errors import ConfigError, ModelFileError
from rampnet.integrators import rk4
from rampnet.models.ansatz import Ansatz
from rampnet.models.pinn import PinnModel
from rampnet.models.pinn_net import NOMINAL_SUBSTEPS, load_pinn
from rampnet.quadrotor.idphysics import PhysicsParams, family_ode
from rampnet.quadrotor.params import Airframe

MODEL_FORMAT = "rampnet.pinn-id/1"


def family(airframe: Airframe, physics: PhysicsParams):
    """The ODE (x, u) -> dx/dt of ``physics`` on ``airframe`` (theta as float constants)."""
    theta = [float(v) for v in physics.vector()]

    def ode(x, u):
        return family_ode(x, u, airframe, theta)
    return ode


class IdPinnModel(PinnModel):
    """x+ = phi(T; x, u) over the identified physics ``physics`` (module doc)."""

    name = "ramp-net-id"

    def __init__(self, net, airframe: Airframe, dt: float | None = None,
                 header: dict | None = None, physics: PhysicsParams | None = None,
                 **kwargs) -> None:
        physics = PhysicsParams() if physics is None else physics
        if not isinstance(physics, PhysicsParams):
            raise ConfigError("physics", physics, "a rampnet.quadrotor.idphysics.PhysicsParams")
        self.physics = physics.check_bounds(airframe)
        net.ode = family(airframe, self.physics)  # the base of the net's own torch flow map
        super().__init__(net, airframe, dt, header, **kwargs)

    def _base(self, x, u):
        """b(x, u) over the identified family (NumPy (n, 13), (n, 4) or CasADi symbols)."""
        if self.ansatz is Ansatz.NOMINAL:
            return rk4(self.net.ode, x, u, self.dt, NOMINAL_SUBSTEPS) - x
        return self.dt * self.net.ode(x, u)

    def save(self, path: str | os.PathLike, **kwargs):
        extra = {**(kwargs.pop("extra", None) or {}), "physics": self.physics.to_dict()}
        return super().save(path, extra=extra, fmt=MODEL_FORMAT, **kwargs)

    @classmethod
    def load(cls, path: str | os.PathLike, airframe: Airframe, dt: float,
             backend: str = "numpy", jacobian_dtype: str = "auto") -> "IdPinnModel":
        """Read a model file, refusing another airframe, step, layout, format, a damaged
        file or parameters outside the family's bounds."""
        net, header = load_pinn(path, airframe=airframe, T=dt, fmt=MODEL_FORMAT)
        try:
            physics = PhysicsParams.from_dict((header.get("extra") or {})["physics"])
            physics.check_bounds(airframe)
        except (KeyError, TypeError, ConfigError) as exc:
            raise ModelFileError(f"model file {path}: no valid identified physics in its "
                                 f"header ({type(exc).__name__}: {exc})") from None
        return cls(net, airframe, dt, header, physics=physics, backend=backend,
                   jacobian_dtype=jacobian_dtype)

    @classmethod
    def from_training(cls, result, airframe: Airframe, **kwargs) -> "IdPinnModel":
        return super().from_training(result, airframe, physics=result.physics, **kwargs)

    def describe(self) -> dict:
        return {**super().describe(), "physics": self.physics.to_dict(),
                "physics_nominal": self.physics.is_nominal}


__all__ = ["IdPinnModel", "MODEL_FORMAT", "family"]
