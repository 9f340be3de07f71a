"""The tracking problem every RTI backend solves, and what a solve returns."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rampnet.control.settings import MpcSettings
from rampnet.quadrotor.params import Airframe


#: with the rotor thrusts as states, the weight of the commands relative to R: small, so the
#: MPC may lead the lag with its commands as it pays for the thrusts (R) it makes; > 0 keeps
#: the QP's Hessian positive definite. Measured on the paper-lag plant (tau = 30 ms, circle
#: 3 m at 1.5 m/s, seed 1, Ideal MPC): RMSE 0.176 / 0.137 / 0.132 m at 1 / 0.1 / 0.01
COMMAND_WEIGHT = 0.01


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

    @property
    def nx(self) -> int:
        """The state size: 13, or 17 with the rotor thrusts as states (unweighted in Q)."""
        return int(self.Q.shape[0])

    @classmethod
    def from_settings(cls, settings: MpcSettings, airframe: Airframe,
                      nx: int = 13) -> "RtiProblem":
        """``nx`` = 17, the rotor thrusts as states 13..16: R weighs the thrusts (the paper's
        u, the rotors' thrusts) and ``COMMAND_WEIGHT x R`` the commands (see there)."""
        R = np.asarray(settings.R, dtype=float)
        Q = np.zeros(nx)
        Q[:13] = np.asarray(settings.Q, dtype=float)
        if nx > 13:
            Q[13:] = R
            R = COMMAND_WEIGHT * R
        return cls(N=settings.N, dt=settings.dt, Q=Q, R=R,
                   Q_terminal=settings.terminal_scale * Q, u_min=np.zeros(4),
                   u_max=np.array(airframe.max_thrusts))


@dataclass
class RtiSolution:
    """X: (N+1, 13) planned states; U: (N, 4) planned thrusts; status 0 = success;
    ``finite``: whether X and U are all finite, where the backend knows it (None: not
    checked)."""

    X: np.ndarray
    U: np.ndarray
    status: int
    message: str = ""
    finite: bool | None = None

    def all_finite(self) -> bool:
        """Whether X and U are all finite (the backend's answer where it gave one)."""
        if self.finite is not None:
            return self.finite
        return bool(np.isfinite(self.U).all() and np.isfinite(self.X).all())
