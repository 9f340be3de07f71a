"""Closed-loop flight: a controller drives a plant along a reference; the result is a FlightLog.

The controller runs at ``control_rate`` (its output held by the plant in between); the plant
integrates at its own sim rate.  The flight ends early with status ``crashed`` on ground
contact, an attitude beyond ``max_tilt_deg``, a non-finite state, or a position error beyond
``max_position_error`` (divergence), and with status ``aborted`` when the controller returns
something other than 4 finite thrusts - the event and its time are recorded, never raised.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from rampnet.errors import ConfigError, ShapeError
from rampnet.flightlog import FlightLog
from rampnet.progress import track
from rampnet.quadrotor.dynamics import NU, NX
from rampnet.sim.plant import PlantDivergedError


@dataclass(frozen=True)
class CrashLimits:
    """When a flight counts as crashed.  Heights in m (world z), angles in degrees."""

    ground_height: float = 0.0
    max_tilt_deg: float = 80.0
    max_position_error: float = 10.0


def crash_event(x: np.ndarray, p_ref: np.ndarray, limits: CrashLimits) -> str:
    """Name of the crash condition ``x`` (13,) meets ("" when none); ``p_ref`` (3,) m.

    On Python floats (a flight checks every step: ~13 NumPy calls cost more than the
    arithmetic): the quaternion's norm and the position error as square roots of sums of
    squares."""
    v = x.tolist() if isinstance(x, np.ndarray) else [float(a) for a in x]
    if not all(map(math.isfinite, v)):
        return "non-finite state"
    if v[2] < limits.ground_height:
        return "ground contact"
    qw, qx, qy, qz = v[3:7]
    q2 = qw * qw + qx * qx + qy * qy + qz * qz
    cos_tilt = 1.0 - 2.0 * (qx * qx + qy * qy) / q2  # body z . world z
    if cos_tilt < math.cos(math.radians(limits.max_tilt_deg)):
        return f"attitude beyond {limits.max_tilt_deg:g} deg"
    px, py, pz = p_ref.tolist() if isinstance(p_ref, np.ndarray) else p_ref
    err = math.sqrt((v[0] - px) ** 2 + (v[1] - py) ** 2 + (v[2] - pz) ** 2)
    if err > limits.max_position_error:
        return f"position error beyond {limits.max_position_error:g} m"
    return ""


def fly(controller, plant, trajectory, control_rate: float = 100.0, duration: float | None = None,
        x0: np.ndarray | None = None, limits: CrashLimits = CrashLimits(),
        config: dict | None = None, progress: bool = False) -> FlightLog:
    """Fly ``trajectory`` with ``controller`` (``u = controller(t, x)``) on ``plant``.

    Args:
        controller: callable (t [s], x (13,)) -> u (4,) thrusts in N; may offer the rest of
            :class:`rampnet.control.ControllerProtocol` (``reset``, ``describe``,
            ``last_fallback``).
        plant: object with ``reset(x0)``, ``step(u, duration) -> x``, ``x`` and ``airframe``
            (:class:`rampnet.sim.PlantProtocol`: rampnet's ``Plant`` or your own).
        trajectory: reference with ``sample(t, airframe)``, ``duration`` and ``metric_start``.
        control_rate: controller calls per second (Hz); 1/control_rate must be a multiple of
            the plant's sim step.
        duration: flight time in s (default: the trajectory's).
        x0: initial state (default: the reference state at t = 0).
    """
    if not (math.isfinite(control_rate) and 0 < control_rate <= 10_000):
        raise ConfigError("control_rate", control_rate, "a rate in (0, 10000] Hz")
    airframe = plant.airframe
    duration = trajectory.duration if duration is None else duration
    if not (math.isfinite(duration) and duration > 0):
        raise ConfigError("duration", duration, "a time > 0 s")
    period = 1.0 / control_rate
    steps = int(round(duration * control_rate))
    times = np.arange(steps) * period
    ref = trajectory.sample(times, airframe)
    x_ref = np.asarray(ref.state(), dtype=float)
    x = np.array(x_ref[0] if x0 is None else x0, dtype=float)
    if x.shape != (NX,):
        raise ShapeError("x0", x.shape, f"({NX},)")
    plant.reset(x)
    if hasattr(controller, "reset"):
        controller.reset()
    xs = np.full((steps, NX), np.nan)
    us = np.full((steps, NU), np.nan)
    solve_ms = np.full(steps, np.nan)
    fallback = np.zeros(steps, dtype=np.int8)
    status, event, event_time, flown = "ok", "", float("nan"), steps
    # per step only what must be: Python floats for the times and the reference positions
    # (read once), a clock read either side of the controller
    t_list, p_refs = times.tolist(), x_ref[:, :3].tolist()
    clock, isfinite = time.perf_counter, math.isfinite
    for k in track(range(steps), progress, "flight", "step", leave=False):
        x = plant.x
        event = crash_event(x, p_refs[k], limits)
        if event:
            status, event_time, flown = "crashed", t_list[k], k
            break
        xs[k] = x
        start = clock()
        u = np.asarray(controller(t_list[k], x), dtype=float)
        solve_ms[k] = 1e3 * (clock() - start)
        fallback[k] = getattr(controller, "last_fallback", 0)
        if u.shape != (NU,) or not all(map(isfinite, u.tolist())):
            status, event, event_time, flown = (
                "aborted", f"controller returned {u.tolist()!r}, not {NU} finite thrusts",
                t_list[k], k)
            break
        us[k] = u
        try:
            plant.step(u, period)
        except PlantDivergedError as exc:
            status, event, event_time, flown = "crashed", f"plant diverged ({exc})", t_list[k], k + 1
            break
    cfg = dict(config or {})
    cfg.setdefault("control_rate", control_rate)
    cfg.setdefault("duration", duration)
    cfg.setdefault("max_thrust", airframe.max_thrust)
    if hasattr(controller, "describe"):
        cfg.setdefault("controller_config", controller.describe())
    if hasattr(controller, "fallback_reasons"):
        cfg["fallback_reasons"] = dict(controller.fallback_reasons)
    series = controller.series() if hasattr(controller, "series") else {}
    return FlightLog(t=times[:flown], x=xs[:flown], u=us[:flown], x_ref=x_ref[:flown],
                     solve_ms=solve_ms[:flown], fallback=fallback[:flown], status=status,
                     event=event, event_time=event_time,
                     metric_start=float(getattr(trajectory, "metric_start", 0.0)), config=cfg,
                     series={k: v[:flown] for k, v in series.items()})
