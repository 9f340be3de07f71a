"""The true plant: the Eq. (8) rigid body plus seeded, switchable disturbances.

Two layers:

* :func:`plant_ode` - the deterministic part, ``dx/dt`` with efficiency-scaled thrusts,
  polynomial drag on the air-relative velocity and scaled mass/inertia.  Backend-generic like
  :func:`rampnet.quadrotor.dynamics.nominal_ode` (NumPy / torch arrays (..., 13) or CasADi
  column vectors (13, 1)), so an "Ideal MPC" can use it as its model.
* :class:`Plant` - the simulator: zero-order hold of the command, fixed-step RK4 at
  ``sim_rate``, and per sim step the stochastic parts (rotor-thrust noise, OU voltage noise,
  OU wind gusts) and the optional first-order motor lag.

Per sim step of length h = 1/sim_rate, the rotor thrusts held over that step are::

    c      = clip(u_cmd, 0, T_max)                     # the ESC cannot command more
    T_lag  = first-order lag of c (exact; the mean over the step is applied), or c if tau = 0
    T_i    = clip(eff_i * (1 + nu_i) * T_lag_i + n_i, 0, T_max)

with ``nu`` the voltage OU process, ``n ~ N(0, thrust_noise_std^2)`` drawn anew each step.
With ``thrust_noise_reading = "rotor-speed"`` the noise is added to the rotor speed instead:
``T_i = clip(c * max(sqrt(eff_i (1 + nu_i) T_lag_i / c) + n_i, 0)^2, 0, T_max)``, c the
rotor constant, n in rad/s (a spinning rotor's speed cannot go negative).
The final clip is physical (a rotor cannot push down nor exceed its maximum); near hover with
std 1 N it clips about 4 % of the samples at 0 and biases the mean thrust by about +0.016 N
per rotor (truncated-normal mean), see docs/deviations-sim.md.  The OU processes are advanced
exactly (AR(1) with a = exp(-h/tau)) at the start of each sim step, and their new value is
held over the step, as is the wind.

Random streams: one ``SeedSequence(seed)`` spawns independent generators for the thrust
noise, the voltage noise and the gusts, so switching one disturbance on or off does not change
the realisation of the others, and the realisation does not depend on how a flight is cut
into ``step`` calls.

The numerical core of one sim step (RK4 + quaternion renormalisation) is a CasADi function
built from the same expression as :func:`plant_ode` (the rigid body of
``rampnet.quadrotor.dynamics``), evaluated through CasADi's buffer interface: the plant
equations exist once. A ``step`` of n sim steps taken often (:data:`COMPILE_AFTER`) runs them
as one compiled C call (:mod:`rampnet.sim.compiled`, equal to the virtual machine's to the
bit); the noise is drawn in blocks (:mod:`rampnet.sim.noise`, the same numbers), so a
control step's plant costs a few NumPy calls and that one call.
"""
from __future__ import annotations

import math
from dataclasses import replace
from functools import lru_cache, partial
from typing import Any, Sequence

import casadi as ca
import numpy as np

from rampnet.errors import ConfigError, RampnetError
from rampnet.integrators import rk4_step
from rampnet.quadrotor.dynamics import (
    NU,
    NX,
    _is_casadi,
    _is_torch,
    body_torque,
    rigid_body_derivative,
    split,
    stack,
)
from rampnet.quadrotor.params import Airframe
from rampnet.quadrotor.quaternion import quat_rotate_inverse
from rampnet.sim.compiled import compiled_steps
from rampnet.sim.disturbances import N_THETA, TIME_TOL, Disturbances
from rampnet.sim.noise import NoiseStream

#: ``step`` calls of one length after which its sim steps run compiled (a plant stepped a few
#: times never waits for the compiler; a flight compiles at its 21st control step, or loads
#: the cached library)
COMPILE_AFTER = 20

#: (m/s)^2 under the square root of the smooth |v| = sqrt(v^2 + eps) of the quadratic drag:
#: |v| is overestimated by at most 1e-3 m/s (at v = 0) and by eps/(2|v|) = 5e-7 m/s at 1 m/s.
DRAG_ABS_EPS = 1e-6

__all__ = ["DRAG_ABS_EPS", "Plant", "PlantDivergedError", "plant_ode", "plant_ode_theta",
           "plant_airframe"]


def _compiled_after(cache: dict, n: int, bind):
    """``cache[n]``: the count of calls for n sim steps so far, then (the call after
    :data:`COMPILE_AFTER` of them) ``bind(n)``, the compiled steps or None (unavailable)."""
    entry = cache.get(n, 0)
    if type(entry) is int:
        if entry < COMPILE_AFTER:
            cache[n] = entry + 1
            return None
        entry = cache[n] = bind(n)
    return entry


def _bound(fn, in_sizes: tuple, out_sizes: tuple):
    """(buffer, evaluate, inputs, outputs) of the CasADi function ``fn``: a zero float64
    array of each size in ``in_sizes`` and ``out_sizes``, the first ``fn.n_in()`` inputs and
    every output bound to the buffer by address (the caller keeps the arrays alive)."""
    buf, evaluate = fn.buffer()
    ins = [np.zeros(k) for k in in_sizes]
    outs = [np.zeros(k) for k in out_sizes]
    for i, arr in enumerate(ins[:fn.n_in()]):
        buf.set_arg(i, memoryview(arr))
    for i, arr in enumerate(outs):
        buf.set_res(i, memoryview(arr))
    return buf, evaluate, ins, outs


class PlantDivergedError(RampnetError):
    """The plant state became non-finite (the vehicle diverged)."""


def _sqrt(a: Any) -> Any:
    """Square root for the array kind of ``a`` (CasADi, torch, NumPy or a Python float)."""
    if _is_casadi(a):
        return ca.sqrt(a)
    if _is_torch(a):
        import torch

        return torch.sqrt(a)
    return np.sqrt(a)


@lru_cache(maxsize=64)
def _scaled_airframe(airframe: Airframe, mass_scale: float, inertia_scale: float) -> Airframe:
    if mass_scale == 1.0 and inertia_scale == 1.0:
        return airframe
    return replace(airframe, mass=airframe.mass * mass_scale,
                   inertia=tuple(j * inertia_scale for j in airframe.inertia),
                   inertia_products=tuple(j * inertia_scale for j in airframe.inertia_products))


def plant_airframe(airframe: Airframe, dist: Disturbances) -> Airframe:
    """The airframe the plant flies: mass and inertia scaled by ``dist``."""
    return _scaled_airframe(airframe, dist.mass_scale, dist.inertia_scale)


def _components(a: Any, n: int) -> list:
    """Components of a vector given as a tuple/list of scalars, or an array/SX/tensor."""
    if isinstance(a, (tuple, list)):
        if len(a) != n:
            raise ConfigError("wind", a, f"{n} components (m/s, world)")
        return list(a)
    return split(a, n)


def _rotor_ode(x: Any, thrusts: Sequence[Any], frame: Airframe, dist: Disturbances,
               wind: Sequence[Any], like: Any) -> Any:
    """dx/dt under the given final rotor thrusts (efficiency, noise already applied)."""
    xs = split(x, NX)
    q = xs[3:7]
    vrel = [xs[7] - wind[0], xs[8] - wind[1], xs[9] - wind[2]]
    vb = quat_rotate_inverse(q, vrel)
    k1, k2 = dist.drag_linear, dist.drag_quadratic
    drag = []
    for i in range(3):
        d = k1[i] * vb[i] if k1[i] != 0.0 else 0.0 * vb[i]
        if k2[i] != 0.0:
            d = d + k2[i] * vb[i] * _sqrt(vb[i] * vb[i] + DRAG_ABS_EPS)
        drag.append(-d)
    t0, t1, t2, t3 = thrusts
    force_body = (drag[0], drag[1], (t0 + t1 + t2 + t3) + drag[2])
    zero = 0.0 * t0
    return rigid_body_derivative(x, force_body, (zero, zero, zero),
                                 body_torque(thrusts, frame), frame, like=like)


def _scaled_rotor_ode(x: Any, thrusts: Sequence[Any], airframe: Airframe, mass_scale: Any,
                      inertia_scale: Any, k1: Sequence[Any], k2: Sequence[Any],
                      wind: Sequence[Any], like: Any) -> Any:
    """dx/dt under final rotor thrusts with mass, inertia and drag given as values that may be
    symbols (the plant's and the oracle's parameters of a flight whose plant changes).

    Mass and inertia scales act exactly: with d1 the rigid body under the forces and torques
    and d0 under none (gravity and the gyroscopic term only), ``dv = d0 + (d1 - d0) / s_m``
    and ``dw = d0 + (d1 - d0) / s_J`` (``(s J)^-1 (tau - w x s J w) = J^-1 tau / s - J^-1
    (w x J w)``).  Drag: ``-(k1 vb + k2 vb sqrt(vb^2 + eps))`` on every axis.
    """
    xs = split(x, NX)
    q = xs[3:7]
    vb = quat_rotate_inverse(q, [xs[7] - wind[0], xs[8] - wind[1], xs[9] - wind[2]])
    drag = [-(k1[i] * vb[i] + k2[i] * vb[i] * _sqrt(vb[i] * vb[i] + DRAG_ABS_EPS))
            for i in range(3)]
    t0, t1, t2, t3 = thrusts
    zero = 0.0 * t0
    force_body = (drag[0], drag[1], (t0 + t1 + t2 + t3) + drag[2])
    d1 = split(rigid_body_derivative(x, force_body, (zero, zero, zero),
                                     body_torque(thrusts, airframe), airframe, like=like), NX)
    d0 = split(rigid_body_derivative(x, (zero, zero, zero), (zero, zero, zero),
                                     (zero, zero, zero), airframe, like=like), NX)
    dv = [d0[i] + (d1[i] - d0[i]) / mass_scale for i in range(7, 10)]
    dw = [d0[i] + (d1[i] - d0[i]) / inertia_scale for i in range(10, 13)]
    return stack([*d1[:7], *dv, *dw], like)


def plant_ode_theta(x: Any, u_actual: Any, airframe: Airframe, theta: Any) -> Any:
    """:func:`plant_ode` with the changeable values as one vector ``theta`` (N_THETA,) in
    :data:`rampnet.sim.disturbances.CHANGEABLE` order (numbers or CasADi symbols): what a
    plant whose disturbances change during a flight, and its oracle, evaluate."""
    th = [theta[i] for i in range(N_THETA)]
    us = split(u_actual, NU)
    thrusts = [us[i] * th[8 + i] for i in range(NU)]
    like = x
    if not _is_casadi(x) and _is_casadi(u_actual):
        like = u_actual
    return _scaled_rotor_ode(x, thrusts, airframe, th[0], th[1], th[2:5], th[5:8],
                             th[12:15], like)


def plant_ode(x: Any, u_actual: Any, airframe: Airframe, dist: Disturbances,
              wind: Any = None) -> Any:
    """Deterministic part of the true plant: dx/dt at state ``x`` under thrusts ``u_actual``.

    Rotor i produces ``motor_efficiency[i] * u_actual[i]`` (``u_actual`` includes lag and
    noise if any; no clipping here, the caller bounds ``u``).  Drag ``-(k1 vb + k2 vb |vb|)``
    acts in body axes on the air-relative velocity ``vb = R^T (v - wind)``; mass and inertia
    are scaled by ``dist``.  Same array kinds as ``nominal_ode``: NumPy/torch (..., 13) and
    (..., 4), or CasADi (13, 1) and (4, 1).

    Args:
        wind: world wind (3) in m/s: a tuple, an array (..., 3), a CasADi (3, 1); default
            ``dist.wind_mean``.
    """
    frame = plant_airframe(airframe, dist)
    us = split(u_actual, NU)
    eff = dist.motor_efficiency
    thrusts = [us[i] * eff[i] if eff[i] != 1.0 else us[i] for i in range(NU)]
    w = _components(dist.wind_mean if wind is None else wind, 3)
    like = x
    if not _is_casadi(x) and _is_casadi(u_actual):
        like = u_actual
    return _rotor_ode(x, thrusts, frame, dist, w, like)


def _renormalise(x: Any) -> Any:
    """State with its quaternion scaled to unit norm (CasADi column vector)."""
    n = ca.sqrt(x[3] ** 2 + x[4] ** 2 + x[5] ** 2 + x[6] ** 2)
    return ca.vertcat(x[0:3], x[3:7] / n, x[7:13])


def _efficiencies(eff: np.ndarray, volt: np.ndarray) -> np.ndarray:
    """Rotor efficiencies (n, 4) under the voltage noise ``volt`` (n, 4): eff (1 + nu)."""
    return eff * (1.0 + volt)


def _plus(mean: np.ndarray, gust: np.ndarray) -> np.ndarray:
    """World wind (n, 3): the mean plus the gusts."""
    return mean + gust


def _as_float(name: str, value: Any, allowed: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(name, value, allowed) from None
    if not math.isfinite(v):
        raise ConfigError(name, value, allowed)
    return v


class Plant:
    """The simulated quadrotor: Eq. (8) rigid body + :class:`Disturbances`, RK4 at sim_rate.

    Attributes:
        x: (13,) current state.
        t: current time in s.
        thrust: (4,) rotor thrusts in N applied during the last sim step (after lag,
            efficiency, voltage noise, thrust noise and clipping).
        wind: (3,) world wind in m/s during the last sim step (mean + gust).
        steps: number of sim steps taken since :meth:`reset`.
    """

    def __init__(self, airframe: Airframe, disturbances: Disturbances,
                 sim_rate: float = 500.0, seed: int = 0) -> None:
        if not isinstance(airframe, Airframe):
            raise ConfigError("airframe", airframe, "an rampnet.quadrotor.Airframe")
        if not isinstance(disturbances, Disturbances):
            raise ConfigError("disturbances", disturbances,
                              "a rampnet.sim.Disturbances (e.g. Disturbances.preset('paper'))")
        rate = _as_float("sim_rate", sim_rate, "a finite number > 0 (Hz)")
        if rate <= 0:
            raise ConfigError("sim_rate", sim_rate, "a finite number > 0 (Hz)")
        self.airframe = airframe
        self.disturbances = disturbances
        self.sim_rate = rate
        self.h = 1.0 / rate
        self.seed = self._check_seed(seed)
        d = disturbances
        self._t_max = np.asarray(airframe.max_thrusts, dtype=np.float64)  # (4,) N
        self._duration = (math.nan, 0)  # (duration, sim steps) of the last step call
        self._decay: dict[int, np.ndarray] = {}  # n -> the lag's a^k, k < n, (n, 1)
        self._eff = np.asarray(d.motor_efficiency, dtype=np.float64)
        self._wind_mean = np.asarray(d.wind_mean, dtype=np.float64)
        self._a_volt = math.exp(-self.h / d.voltage_noise_tau)
        self._a_gust = math.exp(-self.h / d.wind_gust_tau)
        # the disturbances' lag, else the airframe's own motors' (0 = thrust follows at once)
        tau = d.motor_time_constant or airframe.motor_time_constant
        if tau > 0:
            self._a_lag = math.exp(-self.h / tau)
            # mean of the lag's deviation over one step, relative to its value at the start
            self._g_lag = tau / self.h * (1.0 - self._a_lag)
        else:
            self._a_lag = self._g_lag = 0.0
        self._build()
        self.reset(np.array([0.0, 0.0, 0.0, 1.0] + [0.0] * 9))

    # --- construction ------------------------------------------------------------------
    @staticmethod
    def _check_seed(seed: Any) -> int:
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ConfigError("seed", seed, "an integer >= 0")
        return int(seed)

    def _build(self) -> None:
        frame = plant_airframe(self.airframe, self.disturbances)
        x = ca.SX.sym("x", NX)
        thrust = ca.SX.sym("T", NU)
        wind = ca.SX.sym("wind", 3)
        ts = [thrust[i] for i in range(NU)]
        ws = [wind[i] for i in range(3)]
        #: a plant whose disturbances change: mass scale, inertia scale, k1 (3), k2 (3) are
        #: inputs of the sim step (theta[:8]); efficiencies and wind already are (per step)
        self._changes = bool(self.disturbances.events)
        scaled = ca.SX.sym("s", 8)
        ins = [x, thrust, wind]

        def f(xx: Any, _u: Any) -> Any:
            if self._changes:
                return _scaled_rotor_ode(xx, ts, self.airframe, scaled[0], scaled[1],
                                         [scaled[i] for i in range(2, 5)],
                                         [scaled[i] for i in range(5, 8)], ws, xx)
            return _rotor_ode(xx, ts, frame, self.disturbances, ws, xx)

        if self._changes:
            ins.append(scaled)
        xn = _renormalise(rk4_step(f, x, thrust, self.h))
        self._step_fn = ca.Function("plant_step", ins, [xn])
        # Fast numeric calls through CasADi's buffer interface (about 2 us per sim step,
        # against about 60 us for a regular Python call): fixed arrays, written in place.
        self._bx, self._bt, self._bw, self._bo = np.zeros(NX), np.zeros(NU), np.zeros(3), np.zeros(NX)
        self._bs = np.zeros(8)
        self._buf, self._eval = self._step_fn.buffer()
        for i, arr in enumerate((self._bx, self._bt, self._bw, self._bs)[:len(ins)]):
            self._buf.set_arg(i, memoryview(arr))
        self._buf.set_res(0, memoryview(self._bo))
        #: n -> the compiled n sim steps bound to their buffers (None: unavailable), or the
        #: number of step calls of that length so far (:data:`COMPILE_AFTER`); the same for
        #: the whole step from the command (:meth:`_sim_step_fn`)
        self._fast_steps: dict[int, Any] = {}
        self._fast_commands: dict[int, Any] = {}
        self._command_fn = self._sim_step_fn()

    def _sim_step_fn(self) -> ca.Function:
        """One sim step of :meth:`step` from the held command, as :meth:`step`'s NumPy
        arithmetic writes it, operation by operation: (x, u, lag0, a^k, a^n, eff, noise,
        wind[, scaled]) -> (x next, rotor thrusts, lag state after the n steps); ``eff`` the
        efficiencies of the step (with the voltage noise), ``noise`` the thrust noise (N or
        rad/s), ``a`` the lag's decay per sim step (inputs unused where off)."""
        d = self.disturbances
        x, u, lag0 = ca.SX.sym("x", NX), ca.SX.sym("u", NU), ca.SX.sym("lag0", NU)
        decay, a_n = ca.SX.sym("decay"), ca.SX.sym("a_n")
        eff, noise, wind = ca.SX.sym("eff", NU), ca.SX.sym("noise", NU), ca.SX.sym("wind", 3)
        scaled = ca.SX.sym("s", 8)
        t_max = ca.DM(self._t_max)
        c = ca.fmin(ca.fmax(u, 0.0), t_max)
        if self._a_lag > 0.0:
            base = c + ((lag0 - c) * decay) * self._g_lag
            lag_next = c + (lag0 - c) * a_n
        else:
            base, lag_next = c, lag0
        thrust = base * eff
        if d.thrust_noise_std > 0:
            if d.thrust_noise_reading == "rotor-speed":
                k = self.airframe.rotor_constant
                omega = ca.fmax(ca.sqrt(ca.fmax(thrust, 0.0) / k) + noise, 0.0)
                thrust = k * (omega * omega)
            else:
                thrust = thrust + noise
        thrust = ca.fmin(ca.fmax(thrust, 0.0), t_max)
        extra = [scaled] if self._changes else []
        x_next = self._step_fn(x, thrust, wind, *extra)
        return ca.Function("plant_sim_step", [x, u, lag0, decay, a_n, eff, noise, wind, *extra],
                           [x_next, thrust, lag_next])

    def _fast_command(self, n: int) -> dict | None:
        """The compiled n sim steps of :meth:`_sim_step_fn` bound to buffers (row k of each
        (n, .) view is sim step k), once :data:`COMPILE_AFTER` calls have asked."""
        return _compiled_after(self._fast_commands, n, self._bind_command)

    def _bind_command(self, n: int) -> dict | None:
        fn = compiled_steps(self._command_fn, n)
        if fn is None:
            return None
        buf, evaluate, ins, outs = _bound(
            fn, (NX, n * NU, n * NU, n, n, n * NU, n * NU, n * 3, n * 8), (n * NX, n * NU, n * NU))
        # the arrays stay referenced here: the buffer holds their addresses only
        b = {"eval": evaluate, "buf": buf, "arrays": (ins, outs), "x": ins[0], "u": ins[1].reshape(n, NU),
             "lag0": ins[2].reshape(n, NU), "eff": ins[5].reshape(n, NU),
             "noise": ins[6].reshape(n, NU), "wind": ins[7].reshape(n, 3),
             "scaled": ins[8].reshape(n, 8) if self._changes else None,
             "x_out": outs[0].reshape(n, NX), "thrust": outs[1].reshape(n, NU),
             "lag": outs[2].reshape(n, NU)}
        if self._a_lag > 0.0:  # the same powers as the NumPy step's
            ins[3][:] = (self._a_lag ** np.arange(n)[:, None])[:, 0]
            ins[4][:] = self._a_lag ** n
        # what does not change from step to step, written once
        b["eff"][:] = self._eff
        b["wind"][:] = self._wind_mean
        return b

    def _fast(self, n: int) -> tuple | None:
        """(evaluate, x in, thrusts (n, 4) in, wind (n, 3) in, scaled (n, 8) in, states (n, 13)
        out) of the compiled n sim steps, once :data:`COMPILE_AFTER` calls have asked."""
        return _compiled_after(self._fast_steps, n, self._bind_fast)

    def _bind_fast(self, n: int) -> tuple | None:
        fn = compiled_steps(self._step_fn, n)
        if fn is None:
            return None
        buf, evaluate, (bx, bt, bw, bs), (bo,) = _bound(
            fn, (NX, n * NU, n * 3, n * 8), (n * NX,))
        # column-major (4, n), (3, n), (8, n), (13, n): row k of the C-order (n, .) views is step k
        # the views keep the arrays alive (the buffer holds their addresses only)
        return (evaluate, bx, bt.reshape(n, NU), bw.reshape(n, 3), bs.reshape(n, 8),
                bo.reshape(n, NX), buf)

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        for key in ("_step_fn", "_buf", "_eval", "_bx", "_bt", "_bw", "_bs", "_bo",
                    "_fast_steps", "_fast_commands", "_command_fn"):
            state.pop(key, None)
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._build()

    def _substeps(self, duration: Any) -> int:
        last, n = self._duration
        if duration == last:  # a flight's every step: checked once
            return n
        dur = _as_float("duration", duration, "a finite number of seconds > 0")
        n = round(dur * self.sim_rate)
        if n < 1 or abs(n * self.h - dur) > 1e-9:
            raise ConfigError("duration", duration,
                              f"a positive multiple of 1/sim_rate = {self.h:g} s (within 1e-9 s)")
        self._duration = (dur, n)
        return n

    # --- state ---------------------------------------------------------------------------
    def reset(self, x0: np.ndarray, t0: float = 0.0, seed: int | None = None) -> None:
        """Set the state (its quaternion normalised), the time, and restart every noise process
        from the seed (``seed`` replaces the constructor's seed when given)."""
        x = self._check_state("x0", x0)
        self.t0 = _as_float("t0", t0, "a finite time in s")
        if seed is not None:
            self.seed = self._check_seed(seed)
        self.x = x
        self.steps = 0
        self.t = self.t0
        d = self.disturbances
        ss = np.random.SeedSequence(self.seed)
        self._rng_thrust, self._rng_volt, self._rng_gust = (
            np.random.default_rng(s) for s in ss.spawn(3))
        # OU processes start in their stationary distribution
        self._volt = (self._rng_volt.standard_normal(NU) * d.voltage_noise_std
                      if d.voltage_noise_std > 0 else np.zeros(NU))
        self._gust = (self._rng_gust.standard_normal(3) * d.wind_gust_std
                      if d.wind_gust_std > 0 else np.zeros(3))
        # the per-sim-step draws, in blocks (the same numbers, rng.standard_normal((n, .))
        # per step): thrust noise, the voltage and gust OU processes from their start
        self._noise_thrust = (NoiseStream(self._rng_thrust, NU, d.thrust_noise_std)
                              if d.thrust_noise_std > 0 else None)
        # without changes the step's arithmetic on them is the same every step: done per
        # block, the rows are the efficiencies eff (1 + nu) and the wind mean + gust
        still = not self._changes
        eff, mean = self._eff, self._wind_mean
        self._noise_volt = (NoiseStream(self._rng_volt, NU, d.voltage_noise_std, self._a_volt,
                                        self._volt,
                                        then=partial(_efficiencies, eff) if still else None)
                            if d.voltage_noise_std > 0 else None)
        self._noise_gust = (NoiseStream(self._rng_gust, 3, d.wind_gust_std, self._a_gust,
                                        self._gust, then=partial(_plus, mean) if still else None)
                            if d.wind_gust_std > 0 else None)
        self._lag: np.ndarray | None = None  # set to the first command (motors in steady state)
        self._theta_cache = (math.inf, -math.inf, None)  # (from, until, theta) of _theta_steps
        self.thrust = np.zeros(NU)
        self.wind = self._wind_mean + self._gust

    def _check_state(self, name: str, x0: Any) -> np.ndarray:
        x = np.array(x0, dtype=np.float64)
        if x.shape != (NX,):
            raise ConfigError(name, x.shape, f"an array of shape ({NX},)")
        if not np.isfinite(x).all():
            raise ConfigError(name, x0, "13 finite numbers")
        qn = math.sqrt(float(x[3:7] @ x[3:7]))
        if not qn > 1e-9:
            raise ConfigError(f"{name}[3:7] (quaternion)", x[3:7], "a quaternion with norm > 0")
        x[3:7] /= qn
        return x

    def _check_input(self, u: Any) -> np.ndarray:
        try:
            a = np.asarray(u, dtype=np.float64)
        except (TypeError, ValueError):
            raise ConfigError("u_cmd", u, f"{NU} finite rotor thrusts in N") from None
        if a.shape != (NU,):
            raise ConfigError("u_cmd", a.shape, f"an array of shape ({NU},) (rotor thrusts, N)")
        if not all(map(math.isfinite, a.tolist())):  # 4 floats: cheaper than np.isfinite
            raise ConfigError("u_cmd", u, f"{NU} finite rotor thrusts in N")
        return a

    # --- simulation ----------------------------------------------------------------------
    def _lag_decay(self, n: int) -> np.ndarray:
        decay = self._decay.get(n)
        if decay is None:
            decay = self._decay[n] = self._a_lag ** np.arange(n)[:, None]
        return decay

    def step(self, u_cmd: np.ndarray, duration: float) -> np.ndarray:
        """Hold ``u_cmd`` (4,) over ``duration`` s and return the new state (13,)."""
        u = self._check_input(u_cmd)
        n = self._substeps(duration)
        d = self.disturbances
        # the changeable values at each sim step's start (a plant whose disturbances change)
        theta = self._theta_steps(n) if self._changes else None
        fast = self._fast_command(n)
        if fast is not None:
            return self._step_compiled(fast, u, n, theta)
        t_max = self._t_max
        c = np.minimum(np.maximum(u, 0.0), t_max)  # np.clip's arithmetic, without its cost
        # rotor thrust before efficiency: lagged command, mean over each sim step; (4,) rows
        # broadcast over the n sim steps where they are the same
        if self._a_lag > 0.0:
            lag0 = c if self._lag is None else self._lag
            dev = (lag0 - c) * self._lag_decay(n)        # deviation at each step start
            base = c + dev * self._g_lag
            self._lag = c + (lag0 - c) * self._a_lag ** n
        else:
            base = c
        # efficiencies (static x slow voltage noise)
        if self._noise_volt is None:
            thrust = base * (self._eff if theta is None else theta[:, 8:12])
        elif theta is None:   # the rows are eff (1 + nu) already
            thrust = base * self._noise_volt.take(n)
        else:
            thrust = base * (theta[:, 8:12] * (1.0 + self._noise_volt.take(n)))
        if self._noise_thrust is not None:
            noise = self._noise_thrust.take(n)
            if d.thrust_noise_reading == "rotor-speed":   # rad/s on omega = sqrt(T / c)
                k = self.airframe.rotor_constant
                omega = np.sqrt(np.maximum(thrust, 0.0) / k) + noise
                thrust = k * np.square(np.maximum(omega, 0.0))
            else:
                thrust = thrust + noise
        thrust = np.minimum(np.maximum(thrust, 0.0), t_max)
        if self._noise_gust is None:
            wind = self._wind_mean if theta is None else theta[:, 12:15]
        elif theta is None:   # the rows are mean + gust already
            wind = self._noise_gust.take(n)
        else:
            wind = theta[:, 12:15] + self._noise_gust.take(n)
        xs = self._integrate(self.x, thrust, wind, n, None if theta is None else theta[:, :8],
                             fast=False)
        return self._advance(xs, thrust, wind, n, u)

    def _step_compiled(self, b: dict, u: np.ndarray, n: int, theta: np.ndarray | None
                       ) -> np.ndarray:
        """:meth:`step` through the compiled n sim steps (:meth:`_sim_step_fn`); the noise
        and the changeable values as the NumPy step computes them."""
        b["x"][:] = self.x
        b["u"][:] = u
        if self._a_lag > 0.0:
            b["lag0"][:] = np.minimum(np.maximum(u, 0.0), self._t_max) if self._lag is None \
                else self._lag
        if self._noise_volt is not None:
            b["eff"][:] = (self._noise_volt.take(n) if theta is None
                           else theta[:, 8:12] * (1.0 + self._noise_volt.take(n)))
        elif theta is not None:
            b["eff"][:] = theta[:, 8:12]
        if self._noise_thrust is not None:
            b["noise"][:] = self._noise_thrust.take(n)
        if self._noise_gust is not None:
            wind = (self._noise_gust.take(n) if theta is None
                    else theta[:, 12:15] + self._noise_gust.take(n))
            b["wind"][:] = wind
        elif theta is not None:
            wind = b["wind"][:] = theta[:, 12:15]
        else:
            wind = self._wind_mean
        if theta is not None:
            b["scaled"][:] = theta[:, :8]
        b["eval"]()
        if self._a_lag > 0.0:
            self._lag = b["lag"][-1].copy()
        return self._advance(b["x_out"][-1].copy(), b["thrust"], wind, n, u)

    def _advance(self, xs: np.ndarray, thrust: np.ndarray, wind: np.ndarray, n: int,
                 u: np.ndarray) -> np.ndarray:
        """Take the state ``xs`` after n sim steps under ``thrust``, ``wind`` (their last
        rows the attributes)."""
        # one sum of 13 floats; an overflow of finite values is told apart by the full test
        if not math.isfinite(sum(xs.tolist())) and not np.isfinite(xs).all():
            raise PlantDivergedError(
                f"plant state became non-finite at t = {self.t:.4f} s (u_cmd = {u.tolist()})")
        self.x = xs
        self.thrust = np.array(thrust[-1] if thrust.ndim == 2 else thrust)
        self.wind = np.array(wind[-1] if wind.ndim == 2 else wind)
        self.steps += n
        self.t = self.t0 + self.steps * self.h
        return self.x.copy()

    def _theta_steps(self, n: int) -> np.ndarray:
        """The changeable values (n, N_THETA) at the next n sim steps' starts; between two
        change boundaries outside a ramp they are constant, computed once per interval."""
        times = self.t + self.h * np.arange(n)
        lo, hi, row = self._theta_cache
        if lo <= times[0] and times[-1] < hi:
            return np.broadcast_to(row, (n, N_THETA))
        th = self.disturbances.theta_at(times)
        bounds = sorted({b for ev in self.disturbances.events
                         for b in (ev.time - TIME_TOL, ev.time + ev.ramp)})
        lo = max([b for b in bounds if b <= times[0]], default=-math.inf)
        hi = min([b for b in bounds if b > times[-1]], default=math.inf)
        mid = 0.5 * (max(lo, times[0] - 1.0) + min(hi, times[-1] + 1.0))
        ramping = any(ev.time < mid < ev.time + ev.ramp for ev in self.disturbances.events)
        if not ramping and (th == th[0]).all():
            self._theta_cache = (lo, hi, th[0].copy())
        return th

    def _integrate(self, x: np.ndarray, thrust: np.ndarray, wind: np.ndarray,
                   n: int, scaled: np.ndarray | None = None, fast: bool = True) -> np.ndarray:
        """n sim steps from x; ``thrust`` (n, 4) or (4,) for all, ``wind`` (n, 3) or (3,);
        ``scaled`` (n, 8): mass/inertia scales and drag per step (a plant with changes;
        default: the values at t = 0); ``fast``: compiled once asked often enough."""
        if self._changes and scaled is None:
            scaled = self.disturbances.theta()[:8]
        fast = self._fast(n) if fast else None
        if fast is not None:  # the compiled n steps (the same arithmetic)
            evaluate, fx, ft, fw, fs, fo, _ = fast
            fx[:] = x
            ft[:] = thrust
            fw[:] = wind
            if scaled is not None:
                fs[:] = scaled
            evaluate()
            return fo[-1].copy()
        thrust = np.broadcast_to(thrust, (n, NU))
        wind = np.broadcast_to(wind, (n, 3))
        if scaled is not None:
            scaled = np.broadcast_to(scaled, (n, 8))
        bx, bt, bw, bo, ev = self._bx, self._bt, self._bw, self._bo, self._eval
        bx[:] = x
        for k in range(n):
            bt[:] = thrust[k]
            bw[:] = wind[k]
            if scaled is not None:
                self._bs[:] = scaled[k]
            ev()
            bx[:] = bo
        return bo.copy()

    def deterministic_step(self, x: np.ndarray, u: np.ndarray, duration: float) -> np.ndarray:
        """What an oracle model knows: RK4 of :func:`plant_ode` with noise off, mean wind and
        no motor lag (thrust = command), over the same sim steps as :meth:`step` (quaternion
        renormalised after each), ``u`` clipped to [0, T_max] as in :meth:`step`.

        ``x`` (13,) or (N, 13); ``u`` (4,) or (N, 4).  Does not touch the plant's state.
        """
        n = self._substeps(duration)
        xa = np.asarray(x, dtype=np.float64)
        ua = np.asarray(u, dtype=np.float64)
        if xa.ndim == 1 and ua.ndim == 1:
            xa = self._check_state("x", xa)
            thrust = np.clip(self._check_input(ua), 0.0, self._t_max) * self._eff
            return self._integrate(xa, thrust, self._wind_mean, n)
        if xa.shape[-1:] != (NX,) or ua.shape[-1:] != (NU,):
            raise ConfigError("x, u", (xa.shape, ua.shape), f"(..., {NX}) and (..., {NU})")
        if not (np.isfinite(xa).all() and np.isfinite(ua).all()):
            raise ConfigError("x, u", "non-finite values", "finite numbers")
        ua = np.clip(ua, 0.0, self._t_max)
        frame, dist = self.airframe, self.disturbances

        def f(xx: np.ndarray, uu: np.ndarray) -> np.ndarray:
            return plant_ode(xx, uu, frame, dist)

        for _ in range(n):
            xa = rk4_step(f, xa, ua, self.h)
            xa = np.concatenate(
                [xa[..., 0:3], xa[..., 3:7] / np.linalg.norm(xa[..., 3:7], axis=-1,
                                                              keepdims=True), xa[..., 7:13]],
                axis=-1)
        return xa
