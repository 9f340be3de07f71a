"""What :func:`rampnet.flight.fly` and :func:`rampnet.collect.collect` need of a
controller.

The minimum is a callable ``u = controller(t, x)``: ``t`` in s since the start of the flight,
``x`` (13,) the measured state (docs/architecture.md: p world m, q [w, x, y, z] body to world,
v world m/s, w body rad/s), ``u`` (4,) rotor thrusts in N. :class:`ControllerProtocol` adds
what rampnet's own controllers (:class:`~rampnet.control.MpcController`,
:class:`~rampnet.control.pid.PidController`) offer and ``fly`` uses when present: ``reset()``
before a flight, ``describe()`` for the flight log's metadata and ``last_fallback`` (0: the
controller's own answer; 1: the shifted previous plan; 2: hover) after each call.
"""
from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class ControllerProtocol(Protocol):
    """A tracking controller; ``fly`` also flies bare callables (t, x) -> u."""

    #: how the last call was answered (0 = by the controller itself, >0 = a fallback)
    last_fallback: int

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        """Thrusts u (4,) in N for state x (13,) at time t (s)."""
        ...

    def reset(self) -> None:
        """Forget the state of the last flight (plans, integrators, counters)."""
        ...

    def describe(self) -> dict:
        """JSON-able settings, stored with the flight log."""
        ...


__all__ = ["ControllerProtocol"]
