"""Dynamics models behind one protocol (see :mod:`rampnet.models.base`)."""
from rampnet.models.base import DynamicsModel, Linearization, ReducedLinearization
from rampnet.models.nominal import NominalModel, OdeModel

__all__ = ["DynamicsModel", "Linearization", "ReducedLinearization", "NominalModel", "OdeModel"]
