"""Transitions of a vehicle whose rotors lag their commands, as a map of the mean thrust can
learn them; and the lag's time constant identified from such transitions.

A dataset's ``u`` are the commands the vehicle was sent (collected or imported). With a
first-order rotor lag ``tau`` (:mod:`rampnet.models.actuator`), the thrust during step k
depends on earlier commands too; :func:`lagged_transitions` runs the lag over each flight's
commands and gives the transitions ``(x_k, u_bar_k) -> x_{k+1}`` that a model of
:class:`~rampnet.models.actuator.ActuatedModel` learns, ``u_bar`` the step's mean thrust
(``timing``: ``x_{k+1} - D_k``, D the lag's timing within the step). A flight's rows must
follow each other (``x_next[k] == x[k + 1]``); where they do not, the lag restarts from the command
(motors in steady state) and the break is counted.
"""
from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np

from rampnet.errors import ConfigError
from rampnet.learning.dataset import TransitionDataset
from rampnet.models.actuator import lag_factors, lag_states, timing_term

log = logging.getLogger(__name__)

#: identified time constants are searched in [0, TAU_MAX] s (real ESC + rotor lags: 10-50 ms)
TAU_MAX = 0.2


def chains(data: TransitionDataset, tol: float = 1e-9) -> np.ndarray:
    """(M,) bool: row k starts a new chain (a new flight, or x[k] != x_next[k - 1])."""
    start = np.ones(len(data), dtype=bool)
    if len(data) > 1:
        same_flight = (data.flight[1:] == data.flight[:-1]) if data.flight is not None else True
        follows = np.abs(data.x[1:] - data.x_next[:-1]).max(axis=1) <= tol * (
            1.0 + np.abs(data.x[1:]).max(axis=1))
        start[1:] = ~(same_flight & follows)
    return start


def lag_states_of(data: TransitionDataset, tau: float,
                  start: np.ndarray | None = None) -> np.ndarray:
    """The rotor thrusts (M, 4) at each row's start: the lag over each chain's commands
    (:func:`rampnet.models.actuator.lag_states` per chain; ``start``: :func:`chains`)."""
    start = chains(data) if start is None else start
    bounds = list(np.flatnonzero(start)) + [len(data)]
    a = np.empty_like(data.u)
    for lo, hi in zip(bounds[:-1], bounds[1:]):
        a[lo:hi] = lag_states(data.u[lo:hi], tau, data.dt)
    return a


def lagged_transitions(data: TransitionDataset, tau: float,
                       timing: bool = False) -> TransitionDataset:
    """``data`` as a map of the mean thrust learns it under a rotor lag ``tau`` (s): u the
    steps' mean thrusts (``timing``: x_next less the lag's timing term, for a model flown
    with it, :class:`~rampnet.models.actuator.ActuatedModel`); ``tau = 0``: ``data``
    itself. The metadata records the lag (``meta["actuator"]``)."""
    tau = float(tau)
    if tau == 0.0:
        return data
    if not (np.isfinite(tau) and 0 < tau <= 1):
        raise ConfigError("motor_time_constant", tau, "a time in [0, 1] s")
    start = chains(data)
    a = lag_states_of(data, tau, start)
    _, g = lag_factors(tau, data.dt)
    ubar = data.u + g * (a - data.u)
    x_next = data.x_next
    if timing:
        x_next = x_next - timing_term(data.x, a, data.u, data.airframe, data.dt, tau)
    breaks = int(start.sum())
    meta = {**data.meta, "actuator": {"model": "first-order lag", "motor_time_constant": tau,
                                      "timing": bool(timing), "chains": breaks}}
    return replace(data, u=ubar, x_next=x_next, meta=meta)


def identify_motor_time_constant(data: TransitionDataset, init: float | None = None,
                                 bounds: tuple[float, float] = (0.0, TAU_MAX)) -> dict:
    """The rotor lag (s) under which the nominal model best predicts ``data``'s body rates.

    The rates answer the thrusts first (a torque acts within the step, drag and wind act on
    the velocity), so the cost is the mean squared one-step error of the rates (rad/s) of the
    nominal model behind the lag (:class:`~rampnet.models.actuator.ActuatedModel`), minimised
    over ``tau`` in ``bounds`` by a bounded scalar search (scipy) started from ``init``
    (default the airframe's ``motor_time_constant``) and compared with tau = 0.

    Returns {"motor_time_constant": s, "rate_rmse": rad/s at it, "rate_rmse_no_lag": rad/s at
    0, "init": s, "bounds": [lo, hi]}.
    """
    from scipy.optimize import minimize_scalar

    # the nominal model imports casadi: paid only by the code that steps it
    from rampnet.models.nominal import NominalModel

    lo, hi = (float(b) for b in bounds)
    if not (0.0 <= lo < hi <= 1.0):
        raise ConfigError("bounds", bounds, "0 <= lo < hi <= 1 s")
    init = data.airframe.motor_time_constant if init is None else float(init)
    nominal = NominalModel(data.airframe, data.dt)

    def cost(tau: float) -> float:
        lagged = lagged_transitions(data, tau) if tau > 1e-6 else data
        err = nominal.step(lagged.x, lagged.u)[:, 10:13] - lagged.x_next[:, 10:13]
        return float(np.mean(err * err))

    res = minimize_scalar(cost, bounds=(max(lo, 1e-6), hi), method="bounded",
                          options={"xatol": 1e-4})
    candidates = {float(res.x): float(res.fun), 0.0: cost(0.0)}
    if lo < init < hi:
        candidates[init] = cost(init)
    tau = min(candidates, key=candidates.get)
    return {"motor_time_constant": tau, "rate_rmse": float(np.sqrt(candidates[tau])),
            "rate_rmse_no_lag": float(np.sqrt(candidates[0.0])), "init": init,
            "bounds": [lo, hi]}
