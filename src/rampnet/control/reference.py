"""A reference tabulated once per flight, so each control step only looks it up."""
from __future__ import annotations

import math

import numpy as np

from rampnet.quadrotor.params import Airframe

#: rows a lazy table samples at a time, along the pattern of the calls that missed
LAZY_BLOCK = 1024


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
        lazy: sample only the rows the lookups read (the MPC's nodes of a 100 Hz flight on a
            1 ms grid: every tenth row), :data:`LAZY_BLOCK` at a time along the pattern of the
            lookups. Equal to the eager table where ``sample`` is a function of each time
            alone (every built-in reference: ``tests/test_reference_table.py``).
    """

    def __init__(self, trajectory, airframe: Airframe, step: float, t_end: float,
                 accelerations: bool = False, lazy: bool = False) -> None:
        self.step = float(step)
        n = int(np.ceil(t_end / self.step)) + 1
        self._trajectory, self._airframe = trajectory, airframe
        self._accelerations = accelerations
        #: lazy tables: which rows hold samples, the last block's (stride, first, last row),
        #: the first row of the last lookup that missed
        self._have: np.ndarray | None = None
        self._span = (1, 0, -1)
        self._last_miss: int | None = None
        if not lazy:
            ref = trajectory.sample(np.arange(n) * self.step, airframe)
            self.X = np.ascontiguousarray(ref.state(), dtype=float)
            self.U = np.ascontiguousarray(ref.u, dtype=float)
            self.A = np.ascontiguousarray(ref.a, dtype=float) if accelerations else None
            return
        self.X, self.U = np.full((n, 13), np.nan), np.full((n, 4), np.nan)
        self.A = np.full((n, 3), np.nan) if accelerations else None
        self._have = np.zeros(n, dtype=bool)

    def _fill(self, rows: np.ndarray) -> None:
        """Sample the rows ``rows`` (int array) that the table lacks."""
        rows = rows[~self._have[rows]]
        if rows.size == 0:
            return
        ref = self._trajectory.sample(rows * self.step, self._airframe)
        self.X[rows] = ref.state()
        self.U[rows] = ref.u
        if self.A is not None:
            self.A[rows] = ref.a
        self._have[rows] = True

    def _fill_from(self, first: int, last: int) -> None:
        """Rows first..last and the :data:`LAZY_BLOCK` after them sampled (lookups off the
        nodes' grid: every row near the times asked)."""
        self._fill(np.arange(first, min(len(self._have) - 1, last + LAZY_BLOCK) + 1))

    def _ensure_nodes(self, i0: int, stride: int, last: int) -> None:
        """Rows i0, i0 + stride, ..., last sampled (a lazy table): a block along the lookups'
        pattern (the rows of every later lookup that steps its first row as the last two
        did) where they miss."""
        g, first, end = self._span
        if (i0 - first) % g == 0 and stride % g == 0 and first <= i0 and last <= end:
            return
        if self._have[i0:last + 1:stride].all():
            return
        step = i0 - self._last_miss if self._last_miss is not None else 0
        g = math.gcd(step, stride) if step > 0 else stride
        end = min(len(self._have) - 1, last + LAZY_BLOCK * g)
        self._fill(np.arange(i0, end + 1, g))
        self._span, self._last_miss = (g, i0, end), i0

    def at_time(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """State (13,), thrusts (4,) and acceleration (3,) (None if not tabulated) at one time
        t in s: :meth:`at` for a scalar, without array overhead (a controller's step)."""
        last = len(self.X) - 1
        s = min(max(t / self.step, 0.0), last)
        i = int(math.floor(s + 1e-7))
        f = s - i
        if self._have is not None and not (self._have[min(i, last)] and self._have[min(i + 1, last)]):
            self._fill_from(min(i, last), min(i + 1, last))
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
        exact = bool(np.all(np.abs(frac) < 1e-7))
        j = None if exact else np.minimum(i + 1, len(self.X) - 1)
        if self._have is not None:
            need = i if exact else np.concatenate([i, j])
            if not self._have[need].all():
                self._fill_from(int(need.min()), int(need.max()))
        if exact:
            return self.X[i], self.U[i]
        w = frac[:, None]
        return (1 - w) * self.X[i] + w * self.X[j], (1 - w) * self.U[i] + w * self.U[j]

    def at_nodes(self, t0: float, dt: float, n: int) -> tuple[np.ndarray, np.ndarray]:
        """``at(t0 + dt * arange(n))``; where t0 and dt fall on the grid (the MPC's case) the
        rows are a strided view of the table (no interpolation arithmetic): read-only use."""
        s0, m = t0 / self.step, dt / self.step
        i0, mi = int(math.floor(s0 + 1e-7)), int(round(m))
        last = i0 + mi * (n - 1)
        if abs(s0 - i0) < 1e-7 and abs(m - mi) < 1e-9 and mi >= 1 and 0 <= i0 \
                and last < len(self.X):
            if self._have is not None:
                self._ensure_nodes(i0, mi, last)
            return self.X[i0:last + 1:mi], self.U[i0:last + 1:mi]
        return self.at(t0 + dt * np.arange(n))
