"""control.motion.rotations against scipy.spatial.transform (xyzw there, wxyz here)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from control.motion import rotations as rot

RNG = np.random.default_rng(0)
ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")


def _random_quats(n: int) -> np.ndarray:
    q = RNG.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _scipy(q_wxyz: np.ndarray) -> Rotation:
    return Rotation.from_quat(q_wxyz[..., [1, 2, 3, 0]])


def _same_rotation(a: np.ndarray, b: np.ndarray) -> None:
    """Quaternions equal up to sign."""
    dots = np.abs(np.sum(a * b, axis=-1))
    np.testing.assert_allclose(dots, 1.0, atol=1e-10)


def test_product_conjugate_and_rotate_match_scipy():
    a, b = _random_quats(200), _random_quats(200)
    ref = (_scipy(a) * _scipy(b)).as_quat()[:, [3, 0, 1, 2]]
    _same_rotation(rot.quat_mul(a, b), ref)
    _same_rotation(rot.quat_conj(a), _scipy(a).inv().as_quat()[:, [3, 0, 1, 2]])
    v = RNG.normal(size=(200, 3))
    np.testing.assert_allclose(rot.quat_rotate(a, v), _scipy(a).apply(v), atol=1e-12)


def test_rotation_vectors_round_trip_and_match_scipy():
    q = _random_quats(200)
    rv = rot.quat_to_rotvec(q)
    np.testing.assert_allclose(rv, _scipy(q).as_rotvec(), atol=1e-10)
    _same_rotation(rot.rotvec_to_quat(rv), q)
    assert np.allclose(rot.quat_to_rotvec(np.array([1.0, 0, 0, 0])), 0.0)


def test_rotvec_between_is_the_relative_rotation():
    a, b = _random_quats(20), _random_quats(20)
    for qa, qb in zip(a, b):
        expected = (_scipy(qa).inv() * _scipy(qb)).as_rotvec()
        np.testing.assert_allclose(rot.rotvec_between(qa, qb), expected, atol=1e-10)


def test_slerp_matches_scipy():
    a, b = _random_quats(50), _random_quats(50)
    t = RNG.uniform(0, 1, 50)
    ours = rot.quat_slerp(a, b, t)
    for i in range(50):
        pair = Rotation.concatenate([_scipy(a[i]), _scipy(b[i])])
        _same_rotation(ours[i], Slerp([0, 1], pair)([t[i]]).as_quat()[0, [3, 0, 1, 2]])


def test_yaw_matches_scipy_heading():
    yaw = RNG.uniform(-3, 3, 100)
    q = rot.yaw_quat(yaw)
    np.testing.assert_allclose(rot.yaw_of(q), yaw, atol=1e-12)
    np.testing.assert_allclose(_scipy(q).as_euler("ZYX")[:, 0], yaw, atol=1e-12)


@pytest.mark.parametrize("order", ORDERS)
def test_euler_matrices_match_scipy_intrinsic(order):
    angles = RNG.uniform(-1.4, 1.4, (100, 3))
    ours = rot.euler_to_matrix(angles, order)
    np.testing.assert_allclose(ours, Rotation.from_euler(order, angles).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(rot.matrix_to_euler(ours, order), angles, atol=1e-9)


def test_matrix_quaternion_conversions_match_scipy():
    q = _random_quats(300)
    m = rot.quat_to_matrix(q)
    np.testing.assert_allclose(m, _scipy(q).as_matrix(), atol=1e-12)
    back = rot.matrix_to_quat(m)
    assert np.all(back[:, 0] >= 0)
    _same_rotation(back, q)


def test_axis_rotation_matches_scipy():
    angle = RNG.uniform(-3, 3, 10)
    for axis, name in enumerate("xyz"):
        np.testing.assert_allclose(rot.axis_rotation(axis, angle),
                                   Rotation.from_euler(name, angle[:, None]).as_matrix(), atol=1e-12)


def test_scalar_rpy_equals_the_matrix_path():
    from control.motion.rotations import matrix_to_euler, quat_normalize, quat_to_matrix, quat_to_rpy

    rng = np.random.default_rng(3)
    for _ in range(50):
        q = quat_normalize(rng.normal(size=4))
        expected = matrix_to_euler(quat_to_matrix(q), "ZYX")[::-1]
        assert np.allclose(np.exp(1j * quat_to_rpy(q)), np.exp(1j * expected), atol=1e-12)
