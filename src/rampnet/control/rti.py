"""The tracking problem every RTI backend solves, and what a solve returns."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rampnet.control.settings import MpcSettings
from rampnet.quadrotor.params import Airframe


@dataclass(frozen=True)
class RtiProblem:
    """min sum_k |x_k - yx_k|^2_Q + |u_k - yu_k|^2_R + |x_N - yx_N|^2_Qe
    s.t. x_0 = x0, x_{k+1} = F_k(x_k, u_k), u_min <= u_k <= u_max, k = 0..N-1."""

    N: int
    dt: float
    Q: np.ndarray
    R: np.ndarray
    Q_terminal: np.ndarray
    u_min: np.ndarray
    u_max: np.ndarray

    @classmethod
    def from_settings(cls, settings: MpcSettings, airframe: Airframe) -> "RtiProblem":
        Q = np.asarray(settings.Q, dtype=float)
        return cls(N=settings.N, dt=settings.dt, Q=Q, R=np.asarray(settings.R, dtype=float),
                   Q_terminal=settings.terminal_scale * Q, u_min=np.zeros(4),
                   u_max=np.array(airframe.max_thrusts))


@dataclass
class RtiSolution:
    """X: (N+1, 13) planned states; U: (N, 4) planned thrusts; status 0 = success."""

    X: np.ndarray
    U: np.ndarray
    status: int
    message: str = ""
