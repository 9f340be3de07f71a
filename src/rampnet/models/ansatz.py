"""The PINN's ansatz, the form of its flow map ``phi(t; x0, u)`` (each has ``phi(0) == x0``):
one small value, parsed once where a name is typed or read (a config, a model file) and
written back as that name (``str(Ansatz.TAYLOR) == "taylor"``), so configs, sweep keys and
model files keep their strings.

Light (no torch): the training configs and ``rampnet train --help`` read it.
"""
from __future__ import annotations

from enum import StrEnum

from rampnet.errors import ConfigError


class Ansatz(StrEnum):
    """``NOMINAL``: ``RK4_t(x0, u) + (t^2/T) N``; ``TAYLOR``: ``x0 + t f(x0, u) + (t^2/T) N``;
    ``INCREMENT``: ``x0 + (t/T) N`` (the first implementation). N is the scaled network
    output (:mod:`rampnet.models.pinn_net`)."""

    NOMINAL = "nominal"
    TAYLOR = "taylor"
    INCREMENT = "increment"

    def __repr__(self) -> str:
        """Its name as written (``'taylor'``): the help and the docs' defaults show that."""
        return repr(self.value)

    @classmethod
    def parse(cls, value, name: str = "ansatz") -> "Ansatz":
        """The ansatz ``value`` names (an Ansatz or its name); ConfigError naming ``name``
        and the allowed names for anything else."""
        try:
            return cls(value)
        except ValueError:
            raise ConfigError(name, value, " or ".join(repr(a.value) for a in cls)) from None

    @property
    def has_base(self) -> bool:
        """A base map of the nominal ODE under the network (taylor's Euler term, nominal's
        RK4): the network learns the O(t^2) remainder over it, and the model can be
        linearised about the base alone."""
        return self is not Ansatz.INCREMENT

    @property
    def flow_map(self) -> str:
        """The flow map in words (a model file's ``architecture.flow_map``)."""
        return _FLOW_MAPS[self]


_FLOW_MAPS = {Ansatz.NOMINAL: "RK4_t(x0, u) + (t^2/T) (out_mean + out_scale MLP(z))",
              Ansatz.TAYLOR: "x0 + t f(x0, u) + (t^2/T) (out_mean + out_scale MLP(z))",
              Ansatz.INCREMENT: "x0 + (t/T) * (out_mean + out_scale * MLP(z))"}

#: the names, in the order the help lists them
ANSATZES = tuple(a.value for a in Ansatz)

__all__ = ["Ansatz", "ANSATZES"]
