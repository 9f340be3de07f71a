"""Dynamics models behind one protocol (see :mod:`rampnet.models.base`).

The names below are imported on first use (:mod:`rampnet.lazy`): the light constants of
``rampnet.models.defaults`` are read by the training configs without casadi."""
from rampnet.lazy import lazy_exports

_EXPORTS = {**dict.fromkeys(("DynamicsModel", "Linearization", "ReducedLinearization"), ".base"),
            **dict.fromkeys(("NominalModel", "OdeModel"), ".nominal")}
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

__all__ = ["DynamicsModel", "Linearization", "ReducedLinearization", "NominalModel", "OdeModel"]
