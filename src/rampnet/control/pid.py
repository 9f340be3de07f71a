"""PID baseline: a geometric SE(3) tracking controller (Lee, Leok & McClamroch, CDC 2010) with
integral action on position and the paper's "oracle of the uncertainties" as feed-forward.

Per control call at time t, with the flatness reference (p_r, v_r, a_r, q_r, w_r, u_r) of
``trajectory.sample``:

* desired force (world)
  ``F = m (a_r + g e3 + Kp e_p + Kv e_v + Ki int e_p) - D_oracle``, ``e_p = p_r - p``,
  ``e_v = v_r - v``, gains diagonal (xy, xy, z); ``D_oracle`` is the plant's mean drag at the
  reference state (:func:`rampnet.control.oracle.oracle_drag_force`, the drag of
  ``plant_ode`` with the mean wind; zero without an oracle), the same oracle as Ideal MPC's.
  The integral is clamped so that ``|Ki int e_p| <= i_max`` per axis (anti-windup);
* collective thrust ``T = F . b3`` (b3 the current body z), desired attitude from
  ``b3_d = F / |F|`` and the reference heading ``b1_r = R_r e1``;
* attitude error ``e_R = vee(R_d^T R - R^T R_d) / 2``, rate error ``e_w = w - R^T R_d w_r``,
  torque ``tau = J (-K_R e_R - K_w e_w + dw_r) + w x J w`` (``J dw_r = tau_r - w_r x J w_r``
  from the feed-forward thrusts through the Eq. (8c) mixer), roll/pitch and yaw gains apart;
* mixing through the inverse of the Eq. (8c) mixer (:attr:`rampnet.quadrotor.Airframe.mixer`)
  with the yaw torque last: Eq. (8c) makes yaw torque cost ``1 / k_drag`` ~ 12 400 N of thrust
  difference per N m, so the yaw share is scaled down to what fits in [0, T_max] after thrust
  and roll/pitch; then each rotor command is divided by the oracle's motor efficiency and
  clipped to [0, T_max].

Gains: ``PidGains``; :class:`PidController` loads ``pid_gains.json`` (beside this file) by
default. They come from :func:`rampnet.pid_tune.tune_pid` (``rampnet tune-pid``), an
automated search on the training trajectories only.
"""
from __future__ import annotations

import logging
import math
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np

from rampnet.control.oracle import oracle_drag_force
from rampnet.control.reference import ReferenceTable
from rampnet.errors import ConfigError, ShapeError
from rampnet.fileio import read_json
from rampnet.filekind import require_kind
from rampnet.quadrotor.dynamics import NU, NX
from rampnet.quadrotor.params import Airframe
from rampnet.quadrotor.quaternion import quat_to_matrix
from rampnet.quadrotor.dynamics import mixer_matrix

log = logging.getLogger(__name__)

GAINS_FILE = Path(__file__).with_name("pid_gains.json")


@dataclass(frozen=True)
class PidGains:
    """Gains (all >= 0): position 1/s^2, velocity 1/s, integral 1/s^3, attitude 1/s^2 (angular
    acceleration per rad), rate 1/s; ``i_max`` in m/s^2."""

    kp_xy: float = 4.0
    kp_z: float = 6.0
    kv_xy: float = 3.0
    kv_z: float = 4.0
    ki_xy: float = 1.0
    ki_z: float = 2.0
    kR_xy: float = 150.0
    kw_xy: float = 20.0
    kR_z: float = 4.0
    kw_z: float = 2.0
    i_max: float = 3.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                    or v < 0:
                raise ConfigError(f"PidGains.{f.name}", v, "a finite number >= 0")
            object.__setattr__(self, f.name, float(v))

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "PidGains":
        names = {f.name for f in fields(cls)}
        bad = sorted(set(d) - names)
        if bad:
            raise ConfigError(f"PidGains.{bad[0]}", d[bad[0]], f"a known gain: {sorted(names)}")
        return cls(**d)

    @classmethod
    def load(cls, path: str | Path = GAINS_FILE) -> "PidGains":
        path = Path(path)
        require_kind(path, ("json",), "pid gains file", "a JSON gains file (from rampnet "
                     "tune-pid)", hints={"safetensors": "a learned model? fly it with its "
                                                        "controller (ramp-net, knode-mpc, gp-mpc)"})
        try:
            data = read_json(path, "pid gains file", 1 << 20)
        except FileNotFoundError:
            raise ConfigError("pid gains file", str(path), "an existing JSON file") from None
        except (OSError, ValueError) as exc:
            raise ConfigError("pid gains file", str(path), f"readable JSON ({exc})") from None
        if not isinstance(data, dict) or not isinstance(data.get("gains"), dict):
            raise ConfigError("pid gains file", str(path), 'a JSON object with "gains"')
        missing = sorted({f.name for f in fields(cls)} - set(data["gains"]))
        if missing and set(data["gains"]) <= {f.name for f in fields(cls)}:
            raise ConfigError("pid gains file", str(path), f"every gain (missing: "
                              f"{', '.join(missing)}; a file never falls back on defaults "
                              "silently; rampnet tune-pid writes a complete one)")
        return cls.from_dict(data["gains"])


def _vee(s: np.ndarray) -> np.ndarray:
    return np.array([s[2, 1], s[0, 2], s[1, 0]])


class PidController:
    """``u = controller(t, x)``: geometric tracking with position integral and oracle
    feed-forward (see the module docstring).

    Args:
        airframe: the nominal airframe (mass, inertia, mixer).
        trajectory: object with ``sample(t, airframe)`` (fields p, v, a, q, w, u) and
            ``duration``.
        gains: :class:`PidGains` (default: loaded from ``pid_gains.json``).
        oracle: a :class:`rampnet.sim.Disturbances` whose mean drag, mean wind and motor
            efficiencies are fed forward (None: none, the nominal plant).
    """

    name = "pid"

    def __init__(self, airframe: Airframe, trajectory, gains: PidGains | None = None,
                 oracle=None) -> None:
        self.airframe = airframe
        self.trajectory = trajectory
        self.gains = gains if gains is not None else PidGains.load()
        if not isinstance(self.gains, PidGains):
            raise ConfigError("gains", self.gains, "a PidGains")
        self.oracle = oracle
        self.mass = airframe.mass
        self.J = np.asarray(airframe.inertia, dtype=np.float64)
        self.Minv = np.linalg.inv(mixer_matrix(airframe))
        self.t_max = airframe.max_thrusts  # (4,) N
        #: full inertia matrix (kg m^2) when the airframe has products of inertia, else None
        self._Jm = None if airframe.principal_axes else airframe.inertia_matrix
        self._M = mixer_matrix(airframe)
        g = self.gains
        self._kp = np.array([g.kp_xy, g.kp_xy, g.kp_z])
        self._kv = np.array([g.kv_xy, g.kv_xy, g.kv_z])
        self._ki = np.array([g.ki_xy, g.ki_xy, g.ki_z])
        self._kR = np.array([g.kR_xy, g.kR_xy, g.kR_z])
        self._kw = np.array([g.kw_xy, g.kw_xy, g.kw_z])
        if oracle is not None:
            self._eff = np.asarray(oracle.motor_efficiency, dtype=np.float64)
            self._k1 = np.asarray(oracle.drag_linear, dtype=np.float64)
            self._k2 = np.asarray(oracle.drag_quadratic, dtype=np.float64)
            self._mass_true = airframe.mass * oracle.mass_scale
            self.J = self.J * oracle.inertia_scale
            if self._Jm is not None:
                self._Jm = self._Jm * oracle.inertia_scale
        else:
            self._eff = np.ones(NU)
            self._k1 = self._k2 = np.zeros(3)
            self._mass_true = airframe.mass
        self._table: ReferenceTable | None = None
        self.reset()

    def reset(self) -> None:
        self._integral = np.zeros(3)
        self._t_prev: float | None = None
        self.last_fallback = 0

    def describe(self) -> dict:
        return {"controller": self.name, "gains": self.gains.to_dict(),
                "oracle": None if self.oracle is None else self.oracle.to_dict()}

    def _oracle_drag(self, ref_state: np.ndarray) -> np.ndarray:
        """Mean drag force (world, N) at the reference state (13,): the shared oracle."""
        if self.oracle is None or not (self._k1.any() or self._k2.any()):
            return np.zeros(3)
        return oracle_drag_force(ref_state, self.airframe, self.oracle)

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        if x.shape != (NX,):
            raise ShapeError("x", x.shape, f"({NX},)")
        if self._table is None:
            t_end = max(getattr(self.trajectory, "duration", 0.0), t) + 1.0
            self._table = ReferenceTable(self.trajectory, self.airframe, 1e-3, t_end,
                                         accelerations=True)
        x_r, u_r, a_r = self._table.at_time(t)
        p_r, q_r, v_r, w_r = x_r[0:3], x_r[3:7], x_r[7:10], x_r[10:13]
        p, q, v, w = x[0:3], x[3:7], x[7:10], x[10:13]
        gk = self.gains
        dt = 0.0 if self._t_prev is None else min(max(t - self._t_prev, 0.0), 0.1)
        self._t_prev = t
        e_p, e_v = p_r - p, v_r - v
        self._integral += e_p * dt
        if gk.i_max >= 0:
            lim = np.where(self._ki > 0, gk.i_max / np.maximum(self._ki, 1e-12), 0.0)
            self._integral = np.clip(self._integral, -lim, lim)
        R_r = quat_to_matrix(q_r)
        R = quat_to_matrix(q)
        acc = a_r + np.array([0.0, 0.0, self.airframe.gravity]) + self._kp * e_p + \
            self._kv * e_v + self._ki * self._integral
        F = self._mass_true * acc - self._oracle_drag(x_r)
        b3 = R[:, 2]
        thrust = float(F @ b3)
        nF = np.linalg.norm(F)
        b3d = F / nF if nF > 1e-9 else np.array([0.0, 0.0, 1.0])
        b1r = R_r[:, 0]
        b2d = np.cross(b3d, b1r)
        n2 = np.linalg.norm(b2d)
        b2d = b2d / n2 if n2 > 1e-9 else R[:, 1]
        Rd = np.column_stack([np.cross(b2d, b3d), b2d, b3d])
        e_R = 0.5 * _vee(Rd.T @ R - R.T @ Rd)
        e_w = w - R.T @ Rd @ w_r
        J = self.J
        tau_r = self._M[1:] @ u_r
        if self._Jm is None:
            dw_r = (tau_r - np.cross(w_r, J * w_r)) / J
            tau = J * (-self._kR * e_R - self._kw * e_w + dw_r) + np.cross(w, J * w)
        else:
            Jm = self._Jm
            dw_r = np.linalg.solve(Jm, tau_r - np.cross(w_r, Jm @ w_r))
            tau = Jm @ (-self._kR * e_R - self._kw * e_w + dw_r) + np.cross(w, Jm @ w)
        u = self._mix(thrust, tau)
        return u

    def _mix(self, thrust: float, tau: np.ndarray) -> np.ndarray:
        Minv, eff, tmax = self.Minv, self._eff, self.t_max
        base = Minv @ np.array([thrust, tau[0], tau[1], 0.0]) / eff
        yaw = Minv @ np.array([0.0, 0.0, 0.0, tau[2]]) / eff
        s = 1.0
        if np.all(base >= 0) and np.all(base <= tmax):
            for b, y, top in zip(base, yaw, tmax):
                if b + s * y > top:
                    s = min(s, (top - b) / y)
                elif b + s * y < 0:
                    s = min(s, -b / y)
        else:
            s = 0.0
        return np.clip(base + max(s, 0.0) * yaw, 0.0, tmax)


__all__ = ["PidGains", "PidController", "GAINS_FILE"]
