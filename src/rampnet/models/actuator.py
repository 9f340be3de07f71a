"""Rotor thrusts as states: a first-order motor lag in front of any dynamics model.

Real rotors follow their commands with a lag (ESC and rotor inertia, 10-50 ms is typical):
``dT/dt = (c - T) / tau`` per rotor, ``c`` the command (N). A flow map ``(x_k, u_k) -> x_{k+1}``
cannot represent it, since the thrust during step k depends on earlier commands too. Over one
step of length ``dt`` with the command ``c`` held, the lag is solved exactly:

    a(t)    = c + (a_k - c) exp(-t / tau)                        (0 <= t <= dt)
    a_{k+1} = c + e (a_k - c),            e = exp(-dt / tau)
    u_bar   = (1/dt) int_0^dt a(t) dt = c + g (a_k - c),   g = (tau / dt) (1 - e)

:class:`ActuatedModel` carries ``a`` (the rotors' thrusts, N) as four extra states,
``z = [x (13), a (4)]``, and takes the *command* as its input. Its state part is the wrapped
model's step at the step's mean thrust,

    x_{k+1} = F(x_k, u_bar_k)      [+ D(x_k, a_k, c_k) with ``timing=True``]

Every model of the project (nominal, ideal, PINN, KNODE, GP) is such an ``F(x, u)`` map:
trained on the mean thrusts (:func:`mean_thrusts`; ``rampnet.learning.actuator_data``), a
learned map sees the actuator through its input, and model files, networks and the PINN's
physics residual keep their shape (its ``u`` is then the step's mean thrust).

The mean thrust gives the step's exact thrust impulse (the velocity and rate change wherever
force and torque are linear in thrust at the step's attitude), not when within the step it
acts. ``D = R(x, a(t)) - R(x, u_bar)`` adds that by the nominal physics (R the RK4 step of the
nominal ODE with the lagged thrust a(t) at its stage times, and with u_bar held). On the
Hummingbird at dt = 50 ms, tau = 30 ms, commands hover + N(0, 0.05 N) per rotor and step, the
one-step RMSE over the 13 states against the plant is 2.7e-2 for the map of the commands,
1.0e-4 for the mean thrust and 4.7e-6 with ``D`` (tests/test_actuator.py). ``D`` costs 16
more ODE evaluations per stage and its Jacobian, several times a nominal step, for an error
two orders below any learned model's; the MPC's models go without it (docs/actuator.md).

A rate limit or a second-order rotor response are not this model: a rate limit makes
``u_bar`` a non-linear (piecewise) function of (a_k, c), a second-order response needs the
thrust's rate as four more states; both fit the same wrapper (more states, another
``u_bar``), neither is implemented.
"""
from __future__ import annotations

import math
from functools import cached_property

import numpy as np

from rampnet.errors import ConfigError, ShapeError
from rampnet.integrators import rk4
from rampnet.models.base import (DynamicsModel, Linearization, ModelForm, ReducedLinearization,
                                 check_state_input)
from rampnet.models.stage_map import StageMap
from rampnet.quadrotor.dynamics import NU, NX, nominal_ode
from rampnet.quadrotor.params import Airframe

#: states of the actuated model: the vehicle's 13, then the four rotor thrusts (N)
NA = NU
NZ = NX + NA


def lag_factors(tau: float, dt: float) -> tuple[float, float]:
    """(e, g) of a first-order lag with time constant ``tau`` (s) over a held step ``dt`` (s):
    ``a_{k+1} = c + e (a_k - c)`` and the step's mean ``u_bar = c + g (a_k - c)``.
    ``tau = 0``: (0, 0), the thrust follows its command at once."""
    tau, dt = float(tau), float(dt)
    if not (math.isfinite(tau) and tau >= 0):
        raise ConfigError("motor_time_constant", tau, "a finite number >= 0 (s)")
    if not (math.isfinite(dt) and dt > 0):
        raise ConfigError("dt", dt, "a finite step > 0 s")
    if tau == 0.0:
        return 0.0, 0.0
    e = math.exp(-dt / tau)
    return e, tau / dt * -math.expm1(-dt / tau)


#: RK4 substeps of the timing term: the lag's exponential over one 50 ms step at tau = 30 ms
#: (dt / tau = 1.7) is resolved to 4.7e-6 RMSE over the states with 2 (7e-5 with 1; measured
#: against the 500 Hz plant, tests/test_actuator.py)
TIMING_SUBSTEPS = 2


def _timing(x, a, c, airframe: Airframe, dt: float, tau: float):
    """D(x, a, c) (..., 13) over any array kind: RK4 of the nominal ODE with the thrust
    a(t) = c + (a - c) exp(-t/tau) at its stage times, minus RK4 with the mean held
    (:data:`TIMING_SUBSTEPS` each)."""
    _, g = lag_factors(tau, dt)
    ubar = c + g * (a - c)

    def ode(y, u):
        return nominal_ode(y, u, airframe)

    h = dt / TIMING_SUBSTEPS
    timed = x
    for i in range(TIMING_SUBSTEPS):
        t0 = i * h
        w0, w1, w2 = (math.exp(-(t0 + s) / tau) for s in (0.0, 0.5 * h, h))
        k1 = ode(timed, c + w0 * (a - c))
        k2 = ode(timed + 0.5 * h * k1, c + w1 * (a - c))
        k3 = ode(timed + 0.5 * h * k2, c + w1 * (a - c))
        k4 = ode(timed + h * k3, c + w2 * (a - c))
        timed = timed + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return timed - rk4(ode, x, ubar, dt, TIMING_SUBSTEPS)


def timing_term(x: np.ndarray, a: np.ndarray, c: np.ndarray, airframe: Airframe, dt: float,
                tau: float) -> np.ndarray:
    """The lag's timing within a step, D (..., 13), at states (..., 13), rotor thrusts at the
    step's start (..., 4) and commands (..., 4) (N): what a map of the mean thrust leaves out
    (module docstring). ``tau = 0``: zeros."""
    x = np.asarray(x, dtype=np.float64)
    if float(tau) == 0.0:
        return np.zeros_like(x)
    return _timing(x, np.asarray(a, dtype=np.float64), np.asarray(c, dtype=np.float64),
                   airframe, float(dt), float(tau))


def lag_states(commands: np.ndarray, tau: float, dt: float,
               a0: np.ndarray | None = None) -> np.ndarray:
    """The rotor thrusts (K, 4) at the start of each step of a flight's commands (K, 4),
    each held for ``dt``: ``a_0 = a0`` (default: the first command, motors in steady state,
    as :class:`rampnet.sim.Plant` starts), ``a_{k+1} = c_k + e (a_k - c_k)``."""
    c = np.asarray(commands, dtype=np.float64)
    if c.ndim != 2 or c.shape[1] != NA:
        raise ShapeError("commands", c.shape, f"(K, {NA})")
    e, _ = lag_factors(tau, dt)
    a = np.empty_like(c)
    if c.shape[0] == 0:
        return a
    a[0] = c[0] if a0 is None else np.asarray(a0, dtype=np.float64)
    for k in range(c.shape[0] - 1):
        a[k + 1] = c[k] + e * (a[k] - c[k])
    return a


def mean_thrusts(commands: np.ndarray, tau: float, dt: float,
                 a0: np.ndarray | None = None) -> np.ndarray:
    """The mean rotor thrust (K, 4) over each step of a flight's commands (K, 4) through the
    lag (see :func:`lag_states`): what a map ``(x_k, u_k) -> x_{k+1}`` should be given as
    ``u_k`` on a lagged vehicle. ``tau = 0``: the commands themselves (a copy)."""
    c = np.asarray(commands, dtype=np.float64)
    if float(tau) == 0.0:
        return c.copy()
    _, g = lag_factors(tau, dt)
    return c + g * (lag_states(c, tau, dt, a0) - c)


class ActuatedModel(DynamicsModel):
    """``z+ = [F(x, u_bar) (+ D), c + e (a - c)]`` over ``z = [x (13), a (4)]`` and commands
    ``c`` (4, N): ``model`` (any (x, u) -> x+ map over the same dt) behind a first-order lag of
    time constant ``tau`` (s) per rotor (see the module docstring); ``timing``: with the
    timing term D.

    Shapes: ``step`` takes (..., 17) and (..., 4); ``linearize`` (N, 17) and (N, 4) and returns
    A (N, 17, 17), B (N, 17, 4). The model's form (:meth:`form`) is the wrapped model's with
    its steps composed with the lag, so a compiled, hybrid or affine model stays so.
    """

    def __init__(self, model: DynamicsModel, tau: float, timing: bool = False) -> None:
        super().__init__(model.airframe, model.dt)
        if isinstance(model, ActuatedModel):
            raise ConfigError("model", model.name, "a model without an actuator state")
        self.inner = model
        self.tau = float(tau)
        #: add the lag's timing term D (module docstring): near-exact, but it multiplies the
        #: cost of a step (docs/actuator.md), so the MPC's models go without it
        self.timing = bool(timing)
        self.e, self.g = lag_factors(self.tau, self.dt)
        if self.tau <= 0.0:
            raise ConfigError("motor_time_constant", tau, "> 0 s (tau = 0 needs no actuator "
                                                          "state: use the model itself)")
        self.name = model.name
        self.solver_form = model.solver_form

    # -- values ---------------------------------------------------------------------------
    def _split(self, z: np.ndarray, c: np.ndarray):
        z, c = check_state_input(z, c, NZ)
        # contiguous copies: the inner models' batched paths (BLAS, compiled passes) want them
        x, a = np.ascontiguousarray(z[..., :NX]), z[..., NX:]
        return x, a, c, c + self.g * (a - c)

    def mean_thrust(self, z: np.ndarray, c: np.ndarray) -> np.ndarray:
        """The step's mean rotor thrust (..., 4) from the state's thrusts and the command."""
        return self._split(z, c)[3]

    def step(self, z: np.ndarray, c: np.ndarray) -> np.ndarray:
        x, a, c, ubar = self._split(z, c)
        xn = self.inner.step(x, ubar)
        if self.timing:
            xn = xn + _timing(x, a, c, self.airframe, self.dt, self.tau)
        return np.concatenate([xn, c + self.e * (a - c)], axis=-1)

    @cached_property
    def _timing_lin(self) -> StageMap:
        """(D, dD/dz, dD/dc) at (n, 17) states and (n, 4) commands, batched."""
        import casadi as ca

        z, c = ca.SX.sym("z", NZ), ca.SX.sym("c", NU)
        d = _timing(z[:NX], z[NX:], c, self.airframe, self.dt, self.tau)
        fn = ca.Function("timing_lin", [z, c], [d, ca.densify(ca.jacobian(d, z)),
                                                ca.densify(ca.jacobian(d, c))])
        return StageMap(fn, nx=NZ, nu=NU)

    def _add_timing(self, lin: Linearization, z: np.ndarray, c: np.ndarray) -> Linearization:
        D, Dz, Dc = self._timing_lin(np.ascontiguousarray(z), np.ascontiguousarray(c),
                                     copy=False)
        lin.F[:, :NX] += D
        lin.A[:, :NX, :] += Dz
        lin.B[:, :NX, :] += Dc
        return lin

    def _lift(self, F: np.ndarray, A: np.ndarray, B: np.ndarray) -> Linearization:
        """The actuated step's (F, A, B) from the inner step's at (x, u_bar): the chain rule
        through u_bar = (1 - g) c + g a, and the lag's rows."""
        n = F.shape[0]
        Fz = np.zeros((n, NZ))
        Fz[:, :NX] = F
        Az = np.zeros((n, NZ, NZ))
        Az[:, :NX, :NX] = A
        Az[:, :NX, NX:] = self.g * B
        Az[:, NX:, NX:] = self.e * np.eye(NA)
        Bz = np.zeros((n, NZ, NU))
        Bz[:, :NX] = (1.0 - self.g) * B
        Bz[:, NX:] = (1.0 - self.e) * np.eye(NA)
        return Linearization(Fz, Az, Bz)

    def linearize(self, z: np.ndarray, c: np.ndarray) -> Linearization:
        x, a, c, ubar = self._split(z, c)
        lin = self.inner.linearize(x, ubar)
        out = self._lift(lin.F, lin.A, lin.B)
        out.F[:, NX:] = c + self.e * (a - c)
        return self._add_timing(out, np.asarray(z, dtype=np.float64), c) if self.timing else out

    # -- symbolic forms -------------------------------------------------------------------
    def _compose(self, inner, parametric: bool = False):
        """A CasADi step over (z[17], c[4][, theta]) from the inner step over (x, u[, theta])."""
        import casadi as ca

        sym = ca.SX.sym if inner.is_a("SXFunction") else ca.MX.sym
        z, c = sym("x", NZ), sym("u", NU)
        x, a = z[:NX], z[NX:]
        ubar = c + self.g * (a - c)
        args = [x, ubar]
        ins = [z, c]
        if parametric:
            theta = sym("theta", inner.size1_in(2))
            args.append(theta)
            ins.append(theta)
        xn = inner(*args)
        if self.timing:
            xn = xn + _timing(x, a, c, self.airframe, self.dt, self.tau)
        out = ca.vertcat(xn, c + self.e * (a - c))
        names = ["x", "u", "theta"][:len(ins)]
        return ca.Function(f"{inner.name()}_lag", ins, [out], names, ["x_next"])

    def casadi_step(self):
        inner = self.inner.casadi_step()
        return None if inner is None else self._compose(inner)

    def casadi_step_parametric(self):
        inner = self.inner.casadi_step_parametric()
        if inner is None:
            return None
        step, theta = inner
        return self._compose(step, parametric=True), theta

    def casadi_base_step(self):
        inner = self.inner.casadi_base_step()
        return None if inner is None else self._compose(inner)

    @property
    def correction_x_cols(self):
        """The wrapped correction's states, then the rotor thrusts (it sees them via u_bar)."""
        return tuple(int(i) for i in self.inner.correction_x_cols) + tuple(range(NX, NZ))

    def linearize_correction(self, z: np.ndarray, c: np.ndarray
                             ) -> Linearization | ReducedLinearization:
        x, a, c, ubar = self._split(z, c)
        lin = self.inner.linearize_correction(x, ubar)
        if isinstance(lin, ReducedLinearization):
            n, k = lin.F.shape[0], len(lin.x_cols)
            F = np.zeros((n, NZ))
            F[:, :NX] = lin.F
            Ju = lin.J[:, :, k:]
            J = np.zeros((n, NZ, k + NA + NU), dtype=lin.J.dtype)
            J[:, :NX, :k] = lin.J[:, :, :k]
            J[:, :NX, k:k + NA] = self.g * Ju
            J[:, :NX, k + NA:] = (1.0 - self.g) * Ju
            zz = np.concatenate([z[:, lin.x_cols], a, c], axis=1)
            return ReducedLinearization(F, J, zz, np.asarray(self.correction_x_cols))
        out = self._lift(lin.F, lin.A, lin.B)
        # the correction has no lag rows: the base step carries the thrusts' update
        out.A[:, NX:, NX:] = 0.0
        out.B[:, NX:] = 0.0
        return out

    def correction_value(self, z: np.ndarray, c: np.ndarray) -> np.ndarray:
        x, _, _, ubar = self._split(z, c)
        val = self.inner.correction_value(x, ubar)
        return np.concatenate([val, np.zeros(val.shape[:-1] + (NA,))], axis=-1)

    def form(self) -> ModelForm:
        from dataclasses import replace

        return replace(super().form(), nx=NZ, motor_time_constant=self.tau)

    def set_time(self, t: float) -> None:
        self.inner.set_time(t)

    def describe(self) -> dict:
        return {**self.inner.describe(), "actuator": {"model": "first-order lag",
                                                      "motor_time_constant": self.tau}}
