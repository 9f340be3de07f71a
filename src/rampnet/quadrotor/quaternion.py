"""Quaternion maps, one convention: unit quaternions [w, x, y, z], body -> world.

:func:`quat_rotate` / :func:`quat_rotate_inverse` work on components (NumPy, CasADi or torch,
see :mod:`rampnet.quadrotor.dynamics`); the others on NumPy arrays.
"""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np


def quat_rotate(q: Sequence[Any], v: Sequence[Any]) -> list:
    """Rotate vector components v (3) by unit quaternion components q = (w, x, y, z)."""
    qw, qx, qy, qz = q
    vx, vy, vz = v
    # v' = v + 2 qw (r x v) + 2 r x (r x v), r = (qx, qy, qz)
    cx = qy * vz - qz * vy
    cy = qz * vx - qx * vz
    cz = qx * vy - qy * vx
    return [
        vx + 2 * (qw * cx + qy * cz - qz * cy),
        vy + 2 * (qw * cy + qz * cx - qx * cz),
        vz + 2 * (qw * cz + qx * cy - qy * cx),
    ]


def quat_rotate_inverse(q: Sequence[Any], v: Sequence[Any]) -> list:
    """Rotate vector components v from world into body frame (by the conjugate of q)."""
    qw, qx, qy, qz = q
    return quat_rotate((qw, -qx, -qy, -qz), v)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3), body -> world, of one quaternion q (4) [w, x, y, z] (normalised here)."""
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def rotation_to_quaternion(rot: np.ndarray) -> np.ndarray:
    """Unit quaternions (K, 4) [w, x, y, z] with w >= 0 from rotation matrices (K, 3, 3).

    Shepperd's method: each sample uses the largest of the four candidate pivots.
    """
    r = rot
    tr = r[:, 0, 0] + r[:, 1, 1] + r[:, 2, 2]
    cand = np.stack(
        [1.0 + tr, 1.0 + 2 * r[:, 0, 0] - tr, 1.0 + 2 * r[:, 1, 1] - tr, 1.0 + 2 * r[:, 2, 2] - tr],
        axis=-1,
    )
    piv = np.argmax(cand, axis=-1)
    q = np.empty((r.shape[0], 4))
    s = np.sqrt(np.maximum(cand[np.arange(r.shape[0]), piv], 1e-300))  # s = 2 |q_pivot|
    d21 = r[:, 2, 1] - r[:, 1, 2]
    d02 = r[:, 0, 2] - r[:, 2, 0]
    d10 = r[:, 1, 0] - r[:, 0, 1]
    s21 = r[:, 2, 1] + r[:, 1, 2]
    s02 = r[:, 0, 2] + r[:, 2, 0]
    s10 = r[:, 1, 0] + r[:, 0, 1]
    rows = {
        0: (s / 2, d21 / (2 * s), d02 / (2 * s), d10 / (2 * s)),
        1: (d21 / (2 * s), s / 2, s10 / (2 * s), s02 / (2 * s)),
        2: (d02 / (2 * s), s10 / (2 * s), s / 2, s21 / (2 * s)),
        3: (d10 / (2 * s), s02 / (2 * s), s21 / (2 * s), s / 2),
    }
    for k, comps in rows.items():
        sel = piv == k
        if sel.any():
            q[sel] = np.stack([c[sel] for c in comps], axis=-1)
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def rotvec_to_quat(r: np.ndarray) -> np.ndarray:
    """Unit quaternions [w, x, y, z] of rotation vectors r (..., 3) (exponential map)."""
    r = np.asarray(r, dtype=np.float64)
    angle = np.linalg.norm(r, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(a/2)/a, with its series near 0
    k = np.where(angle > 1e-8, np.sin(half) / np.where(angle > 1e-8, angle, 1.0),
                 0.5 - angle**2 / 48.0)
    q = np.concatenate([np.cos(half), k * r], axis=-1)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quat_to_rotvec(q: np.ndarray) -> np.ndarray:
    """Rotation vectors (..., 3) of quaternions [w, x, y, z] (logarithm; sign chosen w >= 0)."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    q = np.where(q[..., :1] < 0, -q, q)
    vn = np.linalg.norm(q[..., 1:], axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(vn, q[..., :1])
    k = np.where(vn > 1e-12, angle / np.where(vn > 1e-12, vn, 1.0), 2.0)
    return k * q[..., 1:]


__all__ = ["quat_rotate", "quat_rotate_inverse", "quat_to_matrix", "rotation_to_quaternion",
           "rotvec_to_quat", "quat_to_rotvec"]
