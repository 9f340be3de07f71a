"""A reference tabulated once per flight, so each control step only looks it up."""
from __future__ import annotations

import math

import numpy as np

from rampnet.quadrotor.params import Airframe


class ReferenceTable:
    """States (13) and feed-forward thrusts (4) of ``trajectory`` on a uniform time grid.

    ``at(times)`` is exact at grid times (the MPC's nodes fall on the grid whenever the control
    period and the model step are multiples of ``step``) and linear in between; beyond the
    table's end the last sample is held (as ``Trajectory.sample`` clips time).

    Args:
        trajectory: object with ``sample(t, airframe)`` returning ``state()``, ``u`` (and ``a``
            when ``accelerations``).
        step: grid spacing in s.
        t_end: last tabulated time in s.
        accelerations: also tabulate the world-frame accelerations ``a`` (K, 3) in m/s^2
            (the PID's feed-forward), read by :meth:`at_time`.
    """

    def __init__(self, trajectory, airframe: Airframe, step: float, t_end: float,
                 accelerations: bool = False) -> None:
        self.step = float(step)
        n = int(np.ceil(t_end / self.step)) + 1
        ref = trajectory.sample(np.arange(n) * self.step, airframe)
        self.X = np.ascontiguousarray(ref.state(), dtype=float)
        self.U = np.ascontiguousarray(ref.u, dtype=float)
        self.A = np.ascontiguousarray(ref.a, dtype=float) if accelerations else None

    def at_time(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """State (13,), thrusts (4,) and acceleration (3,) (None if not tabulated) at one time
        t in s: :meth:`at` for a scalar, without array overhead (a controller's step)."""
        last = len(self.X) - 1
        s = min(max(t / self.step, 0.0), last)
        i = int(math.floor(s + 1e-7))
        f = s - i
        if f < 1e-7 or i >= last:
            i = min(i, last)
            return self.X[i], self.U[i], None if self.A is None else self.A[i]
        mix = (lambda a: (1 - f) * a[i] + f * a[i + 1])  # noqa: E731
        return mix(self.X), mix(self.U), None if self.A is None else mix(self.A)

    def at(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Reference states (K, 13) and thrusts (K, 4) at ``times`` (K,) in s."""
        s = np.clip(np.asarray(times, dtype=float) / self.step, 0.0, len(self.X) - 1)
        i = np.floor(s + 1e-7).astype(int)
        frac = s - i
        if np.all(np.abs(frac) < 1e-7):
            return self.X[i], self.U[i]
        j = np.minimum(i + 1, len(self.X) - 1)
        w = frac[:, None]
        return (1 - w) * self.X[i] + w * self.X[j], (1 - w) * self.U[i] + w * self.U[j]

    def at_nodes(self, t0: float, dt: float, n: int) -> tuple[np.ndarray, np.ndarray]:
        """``at(t0 + dt * arange(n))``; where t0 and dt fall on the grid (the MPC's case) the
        rows are a strided view of the table (no interpolation arithmetic): read-only use."""
        s0, m = t0 / self.step, dt / self.step
        i0, mi = int(np.floor(s0 + 1e-7)), int(round(m))
        last = i0 + mi * (n - 1)
        if abs(s0 - i0) < 1e-7 and abs(m - mi) < 1e-9 and mi >= 1 and 0 <= i0 \
                and last < len(self.X):
            return self.X[i0:last + 1:mi], self.U[i0:last + 1:mi]
        return self.at(t0 + dt * np.arange(n))
