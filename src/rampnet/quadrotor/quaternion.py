"""Quaternion maps, one convention: unit quaternions [w, x, y, z], body -> world."""
from __future__ import annotations

import numpy as np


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
