"""What the paper's oracle knows, in one place: used by Ideal MPC and by the PID.

The paper: Ideal MPC has "perfect oracle of the uncertainties applied as the residual
dynamics", and the PID "assumes an oracle of the uncertainties".  rampnet's oracle is the
plant's deterministic part (:func:`rampnet.sim.plant_ode` with the noise processes off: drag,
mean wind, motor efficiencies, mass / inertia scales), used twice:

* as the prediction model of Ideal MPC (:class:`rampnet.models.ideal.IdealModel`), and
* as the reference: :func:`oracle_reference` gives the attitude, rates and rotor thrusts that
  fly the reference path on the true plant's deterministic part (thrust axis tilted against
  the mean drag), so that an MPC penalising ``x - x_ref`` and ``u - u_ref`` does not pay for
  countering drag, wind and motor asymmetry.  The PID gets the same force through
  :func:`oracle_drag_force` (its attitude follows from that force by construction).

The realisations of the random processes (thrust noise, voltage and gust states) are not
known: see docs/deviations.md ("What the oracle knows") for the reasons and the measurement.
"""
from __future__ import annotations

import numpy as np

from rampnet.quadrotor.params import Airframe
from rampnet.sim import Disturbances, plant_airframe, plant_ode
from rampnet.errors import ConfigError
from rampnet.trajectories import ReferenceSample, flat_to_reference
from rampnet.trajectories.flatness import tilt_yaw_rate

__all__ = ["OracleReference", "oracle_drag_force", "oracle_reference"]


def oracle_drag_force(x: np.ndarray, airframe: Airframe, dist: Disturbances) -> np.ndarray:
    """Mean aerodynamic force of the plant (world frame, N) at states ``x`` (..., 13).

    The drag of :func:`plant_ode` on the air-relative velocity with the *mean* wind: the
    plant's acceleration with zero thrust, plus gravity, times the plant's mass.
    """
    x = np.asarray(x, dtype=np.float64)
    dx = plant_ode(x, np.zeros(x.shape[:-1] + (4,)), airframe, dist)
    m = plant_airframe(airframe, dist).mass
    return m * (dx[..., 7:10] + np.array([0.0, 0.0, airframe.gravity]))


#: 5-point central-difference stencil (multiples of delta) and its first / second derivative
_STENCIL = np.arange(-2, 3)
_D1 = np.array([1.0, -8.0, 0.0, 8.0, -1.0]) / 12.0
_D2 = np.array([-1.0, 16.0, -30.0, 16.0, -1.0]) / 12.0


def _effective_flat(trajectory, t: np.ndarray, airframe: Airframe, dist: Disturbances,
                    delta: float, iterations: int, heading=None):
    """Clipped times (K,), flat outputs (5, K, 3) and the acceleration, jerk and snap (K, 3)
    that the rotors' specific force must follow: ``a - D / m`` and its derivatives.
    ``heading``: t -> chi of ``attitude="free"`` (default: the nominal reference's)."""
    frame = plant_airframe(airframe, dist)
    K = t.shape[0]
    attitude = getattr(trajectory, "attitude", "yaw")
    ts, d = trajectory.flat_outputs((t[:, None] + _STENCIL * delta).ravel())
    if attitude == "free":  # the per-axis quadratic drag depends on the heading too
        heading = heading(ts) if heading is not None else trajectory.heading(ts, airframe.gravity)
    p, v, a, jerk, snap = d
    q = flat_to_reference(a, jerk, snap, frame, attitude, heading)[0]
    for _ in range(iterations):
        x = np.concatenate([p, q, v, np.zeros_like(v)], axis=-1)
        drag = oracle_drag_force(x, airframe, dist) / frame.mass  # m/s^2, world
        q = flat_to_reference(a - drag, jerk, snap, frame, attitude, heading)[0]
    drag = drag.reshape(K, 5, 3)
    c = np.arange(K) * 5 + 2
    return (ts[c], d[:, c], a[c] - drag[:, 2],
            jerk[c] - np.einsum("j,kji->ki", _D1, drag) / delta,
            snap[c] - np.einsum("j,kji->ki", _D2, drag) / delta**2)


def oracle_reference(trajectory, t, airframe: Airframe, dist: Disturbances,
                     delta: float = 1e-3, iterations: int = 4, heading_step: float = 1e-2):
    """The reference of ``trajectory`` at times ``t`` flown on the plant's deterministic part:
    a :class:`rampnet.trajectories.ReferenceSample`.

    Differential flatness (:func:`rampnet.trajectories.flat_to_reference`, the trajectory's own
    attitude mode) with the rotors' force ``m (a + g e3) - D`` in place of ``m (a + g e3)``:
    ``D`` the mean drag of the plant (:func:`oracle_drag_force`), which depends on the attitude
    (a few fixed-point ``iterations``), its first and second time derivatives by 5-point
    central differences over ``delta`` s; plant mass and inertia; each rotor thrust divided by
    its efficiency.  With ``attitude="free"`` (zero body yaw rate) the heading is integrated
    anew for the tilted frame (trapezoid on a ``heading_step`` grid over the whole flight, read
    back by cubic Hermite interpolation with the exact rates at the nodes).
    Positions, velocities, accelerations are the trajectory's.  With ``Disturbances()`` this
    is the trajectory's own reference.
    """
    from scipy.interpolate import CubicHermiteSpline

    if not hasattr(trajectory, "flat_outputs"):
        raise ConfigError("trajectory", type(trajectory).__name__,
                          "a path trajectory with flat_outputs (circle, lemniscate, random)")
    t = np.atleast_1d(np.asarray(t, dtype=np.float64))
    attitude = getattr(trajectory, "attitude", "yaw")
    drag = any(dist.drag_linear) or any(dist.drag_quadratic)
    heading_fn = None
    if attitude == "free" and drag:  # two rounds: heading <-> drag
        n = max(1, int(np.ceil(trajectory.duration / heading_step)))
        nodes = np.linspace(0.0, trajectory.duration, n + 1)
        for _ in range(2):
            _, _, an, jn, sn = _effective_flat(trajectory, nodes, airframe, dist, delta,
                                               iterations, heading_fn)
            rate, _ = tilt_yaw_rate(an, jn, sn, airframe.gravity)
            chi = np.concatenate([[0.0], np.cumsum(-(rate[1:] + rate[:-1]) / 2 * np.diff(nodes))])
            heading_fn = CubicHermiteSpline(nodes, chi, -rate)
    ts, d, a_eff, jerk_eff, snap_eff = _effective_flat(trajectory, t, airframe, dist, delta,
                                                      iterations, heading_fn)
    heading = None
    if attitude == "free":
        heading = heading_fn(ts) if heading_fn is not None else trajectory.heading(
            ts, airframe.gravity)
    q, w, u = flat_to_reference(a_eff, jerk_eff, snap_eff, plant_airframe(airframe, dist),
                                attitude, heading)
    u = u / np.asarray(dist.motor_efficiency)
    return ReferenceSample(t=ts, p=d[0], v=d[1], a=d[2], q=q, w=w, u=u)


def changing_oracle_reference(trajectory, t, airframe: Airframe, dist: Disturbances):
    """:func:`oracle_reference` of a plant whose disturbances change (``dist.events``): between
    changes the reference under the values in force (``dist.at``); during a ramp the blend
    ``(1 - a) r_before + a r_after`` (a the ramp's fraction; the quaternion renormalised), an
    approximation of the reference under the ramping values (the oracle's model is exact)."""
    t = np.atleast_1d(np.asarray(t, dtype=np.float64))
    bounds = [-np.inf] + [b for span in dist.change_times() for b in span] + [np.inf]
    parts = {name: np.zeros((t.shape[0],) + shape)
             for name, shape in (("p", (3,)), ("v", (3,)), ("a", (3,)), ("q", (4,)),
                                 ("w", (3,)), ("u", (4,)))}
    ts = t.copy()
    for i in range(len(bounds) - 1):
        lo, hi = bounds[i], bounds[i + 1]
        sel = (t >= lo) & (t < hi)
        if not sel.any():
            continue
        if i % 2 == 0:  # between changes: the values in force
            ref = oracle_reference(trajectory, t[sel], airframe, dist.at(max(lo, 0.0)))
            blend = [(1.0, ref)]
        else:           # inside a ramp from lo to hi
            a = (t[sel] - lo) / (hi - lo)
            r0 = oracle_reference(trajectory, t[sel], airframe, dist.at(lo - 1e-6))
            r1 = oracle_reference(trajectory, t[sel], airframe, dist.at(hi))
            blend = [(1.0 - a, r0), (a, r1)]
        ts[sel] = blend[0][1].t
        for name in parts:
            parts[name][sel] = sum(np.asarray(wt)[..., None] * getattr(r, name)
                                   for wt, r in blend)
    parts["q"] /= np.linalg.norm(parts["q"], axis=-1, keepdims=True)
    return ReferenceSample(t=ts, **parts)


class OracleReference:
    """``trajectory`` whose samples are :func:`oracle_reference`'s (a plant with changes:
    :func:`changing_oracle_reference`'s); duration, metric_start, label and to_dict are the
    wrapped trajectory's."""

    def __init__(self, trajectory, dist: Disturbances) -> None:
        self.trajectory = trajectory
        self.dist = dist

    def sample(self, t, airframe: Airframe):
        if self.dist.events:
            return changing_oracle_reference(self.trajectory, t, airframe, self.dist)
        return oracle_reference(self.trajectory, t, airframe, self.dist)

    def __getattr__(self, name: str):
        if name in ("trajectory", "dist"):  # not set yet (e.g. while unpickling)
            raise AttributeError(name)
        return getattr(self.trajectory, name)
