"""The nominal quadrotor ODE of paper Eq. (8), written once for NumPy, CasADi and PyTorch.

State x (13): p (3, world, m), q (4, unit quaternion [w, x, y, z], body->world),
v (3, world, m/s), w (3, body rates, rad/s).  Input u (4): rotor thrusts T0..T3 in N.

The same function body runs on three array kinds; the backend only decides how a state is
split into components and how components are stacked again:
  * NumPy / torch: arrays of shape (..., 13) and (..., 4), batched over leading axes;
  * CasADi: column vectors ``SX``/``MX`` of shape (13, 1) and (4, 1), for symbolic use.
Jacobians come from the frameworks (CasADi ``jacobian``, ``torch.func.jacrev``), never by hand.
"""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from rampnet.quadrotor.params import Airframe
from rampnet.quadrotor.quaternion import quat_rotate

NX, NU = 13, 4
P, Q, V, W = slice(0, 3), slice(3, 7), slice(7, 10), slice(10, 13)
#: the state layout named in every stored file (datasets, model files)
STATE_LAYOUT = "p3,q4wxyz,v3,w3"
STATE_NAMES = ("px", "py", "pz", "qw", "qx", "qy", "qz", "vx", "vy", "vz", "wx", "wy", "wz")


def _is_casadi(a: Any) -> bool:
    return type(a).__module__.startswith("casadi")


def _is_torch(a: Any) -> bool:
    return type(a).__module__.startswith("torch")


def split(a: Any, n: int) -> list:
    """Components of a vector along its last axis (CasADi: its rows)."""
    if _is_casadi(a):
        return [a[i] for i in range(n)]
    return [a[..., i] for i in range(n)]


def stack(parts: Sequence[Any], like: Any) -> Any:
    """Inverse of :func:`split` for the array kind of ``like``."""
    if _is_casadi(like):
        import casadi as ca

        return ca.vertcat(*parts)
    if _is_torch(like):
        import torch

        return torch.stack(torch.broadcast_tensors(*parts), dim=-1)
    return np.stack(np.broadcast_arrays(*parts), axis=-1)


def _weighted_sum(coeffs: Sequence[float], terms: Sequence[Any]) -> Any:
    """sum_i c_i t_i over the nonzero c_i; written ``|c| (+-t0 +- t1 ...)`` when every nonzero
    |c_i| is the same (a symmetric layout), which keeps Eq. (8c)'s numbers to the bit."""
    pairs = [(c, t) for c, t in zip(coeffs, terms) if c != 0.0]
    if not pairs:
        return 0.0 * terms[0]
    mags = {abs(c) for c, _ in pairs}
    if len(mags) == 1:
        (c0, t0), *rest = pairs
        acc = t0 if c0 > 0 else -t0
        for c, t in rest:
            acc = acc + t if c > 0 else acc - t
        return mags.pop() * acc
    acc = pairs[0][0] * pairs[0][1]
    for c, t in pairs[1:]:
        acc = acc + c * t
    return acc


def body_torque(u: Sequence[Any], frame: Airframe) -> list:
    """Body torque (3) in N m from rotor thrusts u = (T0, T1, T2, T3): rows 1-3 of the
    airframe's mixer (:attr:`Airframe.mixer`; paper Eq. 8c for the Hummingbird)."""
    rows = frame.mixer[1:]
    return [_weighted_sum([float(c) for c in row], list(u)) for row in rows]


def mixer_matrix(frame: Airframe) -> np.ndarray:
    """M (4, 4) with [collective thrust; body torque] = M @ u (a copy of the airframe's)."""
    return np.array(frame.mixer)


def rigid_body_derivative(
    x: Any, force_body: Sequence[Any], force_world: Sequence[Any], torque_body: Sequence[Any],
    frame: Airframe, like: Any | None = None,
) -> Any:
    """dx/dt of the rigid body under a body-frame force, a world-frame force and a body torque.

    ``force_world`` excludes gravity (added here).  Used by the nominal ODE and by the plant,
    which adds drag and wind forces, so that the rigid-body equations exist once.
    """
    xs = split(x, NX)
    q = xs[3:7]
    vel = xs[7:10]
    wx, wy, wz = xs[10:13]
    qw, qx, qy, qz = q
    jx, jy, jz = frame.inertia
    m = frame.mass
    fw = quat_rotate(q, force_body)
    acc = [(fw[i] + force_world[i]) / m for i in range(3)]
    acc[2] = acc[2] - frame.gravity
    dq = [
        0.5 * (-qx * wx - qy * wy - qz * wz),
        0.5 * (qw * wx + qy * wz - qz * wy),
        0.5 * (qw * wy - qx * wz + qz * wx),
        0.5 * (qw * wz + qx * wy - qy * wx),
    ]
    tx, ty, tz = torque_body
    if frame.principal_axes:
        dw = [
            (tx - (jz - jy) * wy * wz) / jx,
            (ty - (jx - jz) * wz * wx) / jy,
            (tz - (jy - jx) * wx * wy) / jz,
        ]
    else:  # dw = J^-1 (tau - w x J w) with products of inertia
        jm = frame.inertia_matrix
        jinv = np.linalg.inv(jm)
        hx, hy, hz = (sum(float(jm[r, c]) * wc for c, wc in enumerate((wx, wy, wz)))
                      for r in range(3))
        rhs = (tx - (wy * hz - wz * hy), ty - (wz * hx - wx * hz), tz - (wx * hy - wy * hx))
        dw = [sum(float(jinv[r, c]) * rhs[c] for c in range(3)) for r in range(3)]
    return stack([*vel, *dq, *acc, *dw], like if like is not None else x)


def nominal_ode(x: Any, u: Any, frame: Airframe) -> Any:
    """Paper Eq. (8): dx/dt = f(x, u) with thrust along body z and the Eq. (8c) torque map.

    Args:
        x: state, (..., 13) NumPy/torch or (13, 1) CasADi.
        u: rotor thrusts in N, (..., 4) or (4, 1).
    Returns:
        dx/dt with the shape of ``x`` broadcast against ``u``.
    """
    us = split(u, NU)
    zero = 0 * us[0]
    thrust = us[0] + us[1] + us[2] + us[3]
    return rigid_body_derivative(
        x, (zero, zero, thrust), (zero, zero, zero), body_torque(us, frame), frame
    )


def hover_state(position: Sequence[float] = (0.0, 0.0, 1.0)) -> np.ndarray:
    """State (13,) at rest at ``position`` with identity attitude."""
    x = np.zeros(NX)
    x[P] = position
    x[3] = 1.0
    return x


def hover_input(frame: Airframe) -> np.ndarray:
    """Thrusts (4,) in N holding hover (:attr:`Airframe.hover_thrusts`)."""
    return np.array(frame.hover_thrusts)
