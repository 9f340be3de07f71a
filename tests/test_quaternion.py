"""The quaternion module against scipy's Rotation (convention [w, x, y, z], body -> world)."""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from rampnet.quadrotor.quaternion import (
    quat_rotate, quat_rotate_inverse, quat_to_matrix, quat_to_rotvec, rotation_to_quaternion,
    rotvec_to_quat)


def _quats(n=50, seed=0):
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_matrices_and_rotations_agree_with_scipy():
    q = _quats()
    ref = Rotation.from_quat(q[:, [1, 2, 3, 0]])  # scipy: [x, y, z, w]
    mats = np.stack([quat_to_matrix(qi) for qi in q])
    np.testing.assert_allclose(mats, ref.as_matrix(), atol=1e-12)
    v = np.random.default_rng(1).normal(size=(len(q), 3))
    rotated = np.stack(quat_rotate(q.T, v.T), axis=-1)
    np.testing.assert_allclose(rotated, ref.apply(v), atol=1e-12)
    back = np.stack(quat_rotate_inverse(q.T, rotated.T), axis=-1)
    np.testing.assert_allclose(back, v, atol=1e-12)


def test_matrix_and_rotation_vector_round_trips():
    q = _quats()
    q = np.where(q[:, :1] < 0, -q, q)  # w >= 0, as rotation_to_quaternion returns
    np.testing.assert_allclose(rotation_to_quaternion(np.stack([quat_to_matrix(x) for x in q])),
                               q, atol=1e-12)
    r = Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_rotvec()
    np.testing.assert_allclose(quat_to_rotvec(q), r, atol=1e-10)
    np.testing.assert_allclose(rotvec_to_quat(r), q, atol=1e-12)
