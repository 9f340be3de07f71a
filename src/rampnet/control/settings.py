"""Validated MPC settings (paper Table I defaults)."""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from rampnet.errors import ConfigError
from rampnet.quadrotor.dynamics import NU, NX

TABLE_I_Q = (0.5,) * 3 + (0.1,) * 4 + (0.05,) * 3 + (0.01,) * 3
TABLE_I_R = (0.1,) * 4
BACKENDS = ("auto", "acados", "casadi")
CASADI_QP_SOLVERS = ("qrqp", "osqp")


def __getattr__(name: str):
    # ADAPT_METHODS, the online adaptation methods (``MpcSettings.adapt``; docs/adaptation.md):
    # "off" and the rows of :data:`rampnet.control.adapt.ADAPTERS` (the table; validation
    # reads it at each call). Read on use: the table imports casadi and scipy, which these
    # settings (read by the command line's parser and by every flight) do not need (issue 32)
    if name == "ADAPT_METHODS":
        from rampnet.control.adapt import ADAPTERS

        return ("off", *ADAPTERS)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


@dataclass(frozen=True)
class AdaptSettings:
    """Online adaptation of the MPC's prediction model (docs/adaptation.md).

    Every method estimates, from the flight's own transitions over one model step (measured
    x(t) against the model's F(x(t - dt), mean u)), a residual acceleration a(x, u) (world
    linear, m/s^2, and body angular, rad/s^2) added over the horizon: per stage
    ``x+ += [dt^2/2 a_lin, 0, dt a_lin, dt a_ang]``.

    Attributes:
        method: "off" (the frozen model), "observer" (a random-walk Kalman filter of a
            constant residual: offset-free MPC), "params" (recursive least squares of thrust
            scale, body linear drag and a world force (the wind's), plus a body angular
            bias), "last-layer" (RLS of a linear map from the network's last hidden features
            to the residual, Neural-Fly style; PINN and KNODE models only).
        measurement_std: std of one linear residual measurement, m/s^2.
        process_std: observer: random-walk std of the linear residual per update, m/s^2.
        angular_measurement_std: std of one angular residual measurement, rad/s^2 (1 N of
            thrust noise per rotor at 500 Hz: ~7 rad/s^2 over 0.05 s on the Hummingbird).
        angular_process_std: random-walk std of the angular residual per update, rad/s^2.
        forgetting: RLS forgetting factor in (0.9, 1] (params, last-layer).
        prior_std: RLS: prior std of each parameter (scaled per parameter, see adapt/params.py).
        angular: also estimate the body angular acceleration residual.
        max_acceleration: bound on each linear correction component, m/s^2 (clipped, counted).
        max_angular: bound on each angular correction component, rad/s^2.
        gate: a residual measurement beyond this (m/s^2, any component) is rejected, counted.
    """

    method: str = "off"
    measurement_std: float = 0.5
    process_std: float = 0.03
    angular_measurement_std: float = 7.0
    angular_process_std: float = 0.2
    forgetting: float = 0.99
    prior_std: float = 1.0
    angular: bool = True
    max_acceleration: float = 8.0
    max_angular: float = 30.0
    gate: float = 50.0

    def __post_init__(self) -> None:
        if self.method != "off":  # local: the table imports casadi and scipy (see above)
            from rampnet.control.adapt import ADAPTERS

            if self.method not in ADAPTERS:
                raise ConfigError("adapt.method", self.method,
                                  f"one of off, {', '.join(ADAPTERS)}")
        for name, lo, hi in (("measurement_std", 1e-6, 1e3), ("process_std", 0.0, 1e3),
                             ("angular_measurement_std", 1e-6, 1e4),
                             ("angular_process_std", 0.0, 1e4),
                             ("prior_std", 1e-6, 1e3), ("max_acceleration", 1e-3, 100.0),
                             ("max_angular", 1e-3, 1e3), ("gate", 1e-3, 1e4)):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool)
                    and math.isfinite(v) and lo <= v <= hi):
                raise ConfigError(f"adapt.{name}", v, f"a number in [{lo:g}, {hi:g}]")
            object.__setattr__(self, name, float(v))
        f = self.forgetting
        if not (isinstance(f, (int, float)) and math.isfinite(f) and 0.9 < f <= 1.0):
            raise ConfigError("adapt.forgetting", f, "a number in (0.9, 1]")
        object.__setattr__(self, "forgetting", float(f))
        if not isinstance(self.angular, bool):
            raise ConfigError("adapt.angular", self.angular, "true or false")

    @property
    def on(self) -> bool:
        return self.method != "off"

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def coerce(cls, value) -> "AdaptSettings":
        """From an AdaptSettings, a method name, a dict of fields or None (off)."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, str):
            return cls(method=value)
        if isinstance(value, dict):
            known = set(cls.__dataclass_fields__)
            bad = sorted(set(value) - known)
            if bad:
                raise ConfigError(f"adapt.{bad[0]}", value[bad[0]],
                                  "a field of AdaptSettings: " + ", ".join(sorted(known)))
            return cls(**value)
        raise ConfigError("adapt", value, "a method name, a dict of AdaptSettings fields or None")


@dataclass(frozen=True)
class MpcSettings:
    """Multiple-shooting tracking MPC, solved by one real-time iteration (RTI) per control step.

    Attributes:
        horizon: prediction horizon in s (Table I: 1 s).
        N: shooting intervals; the model step is dt = horizon / N (default 0.05 s).
        Q: (13,) diagonal state weights on x - x_ref (Table I).
        R: (4,) diagonal input weights on u - u_ref (u_ref: flatness feed-forward thrusts;
            the paper penalises u itself, see docs/deviations.md).
        terminal_scale: terminal weight = terminal_scale * Q.
        backend: "acados" (SQP-RTI, HPIPM), "casadi" (Gauss-Newton RTI QP, qrqp/osqp), or
            "auto" (acados when it loads, else casadi).
        qp_solver: QP solver of the casadi backend.
        time_budget_ms: a solve slower than this counts as a fault (fallback); None: no budget.
        adapt: online adaptation (:class:`AdaptSettings`, or its method name / dict);
            default off: the frozen model.
        motor_time_constant: s, the first-order rotor lag the prediction model carries
            (the rotor thrusts as four more states, the command as the decision variable:
            :class:`rampnet.models.actuator.ActuatedModel`); 0 (default): none, today's MPC.
    """

    horizon: float = 1.0
    N: int = 20
    Q: tuple[float, ...] = TABLE_I_Q
    R: tuple[float, ...] = TABLE_I_R
    terminal_scale: float = 1.0
    backend: str = "auto"
    qp_solver: str = "qrqp"
    time_budget_ms: float | None = None
    adapt: AdaptSettings = field(default_factory=AdaptSettings)
    motor_time_constant: float = 0.0
    extra: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        if not (isinstance(self.horizon, (int, float)) and math.isfinite(self.horizon)
                and 0 < self.horizon <= 10):
            raise ConfigError("horizon", self.horizon, "a time in (0, 10] s")
        if not (isinstance(self.N, (int, np.integer)) and not isinstance(self.N, bool)
                and 2 <= self.N <= 200):
            raise ConfigError("N", self.N, "an integer in [2, 200]")
        for name, n in (("Q", NX), ("R", NU)):
            w = tuple(getattr(self, name))
            if len(w) != n or not all(isinstance(v, (int, float)) and math.isfinite(v) and v >= 0
                                      for v in w):
                raise ConfigError(name, getattr(self, name), f"{n} finite weights >= 0")
            object.__setattr__(self, name, tuple(float(v) for v in w))
        if not any(self.R) or min(self.R) <= 0:
            raise ConfigError("R", self.R, "weights > 0 (the QP needs a positive-definite R)")
        if not (math.isfinite(self.terminal_scale) and self.terminal_scale >= 0):
            raise ConfigError("terminal_scale", self.terminal_scale, "a finite number >= 0")
        if self.backend not in BACKENDS:
            raise ConfigError("backend", self.backend, f"one of {', '.join(BACKENDS)}")
        if self.qp_solver not in CASADI_QP_SOLVERS:
            raise ConfigError("qp_solver", self.qp_solver, f"one of {', '.join(CASADI_QP_SOLVERS)}")
        if self.time_budget_ms is not None and not (
                math.isfinite(self.time_budget_ms) and self.time_budget_ms > 0):
            raise ConfigError("time_budget_ms", self.time_budget_ms, "None or a time > 0 ms")
        object.__setattr__(self, "adapt", AdaptSettings.coerce(self.adapt))
        tau = self.motor_time_constant
        if not (isinstance(tau, (int, float)) and not isinstance(tau, bool)
                and math.isfinite(tau) and 0 <= tau <= 1):
            raise ConfigError("motor_time_constant", tau, "a time in [0, 1] s (0: no lag)")
        object.__setattr__(self, "motor_time_constant", float(tau))

    @property
    def dt(self) -> float:
        """Model step in s."""
        return self.horizon / self.N

    def to_dict(self) -> dict:
        d = asdict(self)
        d.pop("extra")
        if self.adapt.on:
            d["adapt"] = self.adapt.to_dict()
        else:  # the frozen MPC's dict (and every sweep key) as before adaptation existed
            d.pop("adapt")
        if not self.motor_time_constant:  # likewise as before the actuator state existed
            d.pop("motor_time_constant")
        return d
