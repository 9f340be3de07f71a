"""What :func:`rampnet.flight.fly` and :func:`rampnet.collect.collect` need of a plant.

Any object with these four members flies: rampnet's own :class:`rampnet.sim.Plant`, a wrapper
around another simulator, or a few lines of your own (``examples/own_plant.py``). Conventions
(docs/architecture.md): state ``x`` (13,) = p (world, m), q (unit quaternion [w, x, y, z],
body to world), v (world, m/s), w (body rates, rad/s); input ``u`` (4,) = rotor thrusts
T0..T3 in N, 0 <= Ti <= ``airframe.max_thrust``; z up; time in s; float64.
"""
from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from rampnet.quadrotor.params import Airframe


@runtime_checkable
class PlantProtocol(Protocol):
    """A simulated (or real) quadrotor driven by held rotor thrusts.

    Attributes:
        airframe: the nominal airframe the plant stands for; ``fly`` samples the reference's
            feed-forward thrusts and ``collect`` builds its nominal MPC and labels dataset D
            with it.
        x: (13,) the current state (read after ``reset`` and after every ``step``).
    """

    airframe: Airframe

    @property
    def x(self) -> np.ndarray:
        """(13,) current state [p, q, v, w]."""
        ...

    def reset(self, x0: np.ndarray) -> None:
        """Start again from state ``x0`` (13,) at t = 0 (noise processes restart too)."""
        ...

    def step(self, u: np.ndarray, duration: float) -> np.ndarray:
        """Hold thrusts ``u`` (4,) N for ``duration`` s (zero-order hold); return the new x (13,).

        May raise :class:`rampnet.sim.PlantDivergedError` when the state becomes non-finite
        (``fly`` records a crash).
        """
        ...


__all__ = ["PlantProtocol"]
