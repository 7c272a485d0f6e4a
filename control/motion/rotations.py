"""Rotation maths for the whole project, in numpy, broadcasting over leading axes.

Conventions: quaternions are wxyz (MuJoCo's order) and unit length; rotation matrices act on
column vectors; Euler angles are intrinsic, in an axis-order string such as "ZXY" (BVH's channel
order). `tests/control/test_rotations.py` checks every function against `scipy.spatial.transform`; the
functions here stay hand-written because they are called per frame in tight loops, where scipy's
object construction costs more than the maths.
"""

from __future__ import annotations

import math

import numpy as np

AXIS_INDEX = {"X": 0, "Y": 1, "Z": 2}

# ----------------------------------------------------------------------------- quaternions

def quat_normalize(q: np.ndarray) -> np.ndarray:
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of wxyz quaternions, broadcasting."""
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_conj(q: np.ndarray) -> np.ndarray:
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product over the last axis (np.cross's axis juggling costs more than the math)."""
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    bx, by, bz = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx], axis=-1)


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors v (...,3) by unit quaternions q (...,4)."""
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * _cross(u, v)
    return v + w * t + _cross(u, t)


def quat_to_rotvec(q: np.ndarray) -> np.ndarray:
    """Axis-angle vectors (...,3) of unit quaternions, shortest rotation."""
    q = np.where(q[..., :1] < 0, -q, q)
    s = np.linalg.norm(q[..., 1:], axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., :1])
    scale = np.where(s > 1e-9, angle / np.maximum(s, 1e-12), 2.0)
    return q[..., 1:] * scale


def rotvec_to_quat(r: np.ndarray) -> np.ndarray:
    angle = np.linalg.norm(r, axis=-1, keepdims=True)
    half = 0.5 * angle
    k = np.where(angle > 1e-9, np.sin(half) / np.maximum(angle, 1e-12), 0.5)
    return np.concatenate([np.cos(half), r * k], axis=-1)


def quat_slerp(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Spherical interpolation between matching rows of a and b at fractions t (N,)."""
    dot = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(dot < 0, -b, b)
    delta = quat_to_rotvec(quat_mul(quat_conj(a), b))
    return quat_normalize(quat_mul(a, rotvec_to_quat(delta * t[:, None])))


def rotvec_between(q: np.ndarray, q_ref: np.ndarray) -> tuple[float, float, float]:
    """Rotation vector of conj(q) * q_ref (wxyz), in q's frame, for one pair (scalar fast path)."""
    aw, ax, ay, az = float(q[0]), -float(q[1]), -float(q[2]), -float(q[3])
    bw, bx, by, bz = (float(v) for v in q_ref)
    w = aw * bw - ax * bx - ay * by - az * bz
    x = aw * bx + ax * bw + ay * bz - az * by
    y = aw * by - ax * bz + ay * bw + az * bx
    z = aw * bz + ax * by - ay * bx + az * bw
    if w < 0:  # shortest rotation
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    k = 2.0 * math.atan2(s, w) / s if s > 1e-9 else 2.0
    return (k * x, k * y, k * z)


def yaw_of(q: np.ndarray) -> np.ndarray:
    """Heading angle (rad, about z) of wxyz quaternions (...,4)."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def yaw_quat(yaw: np.ndarray) -> np.ndarray:
    """Quaternions (...,4) of rotations by `yaw` about z."""
    yaw = np.asarray(yaw, dtype=float)
    zero = np.zeros_like(yaw)
    return np.stack([np.cos(yaw / 2), zero, zero, np.sin(yaw / 2)], axis=-1)


# ----------------------------------------------------------------------------- matrices and Euler

def axis_rotation(axis: int, angle: np.ndarray) -> np.ndarray:
    """Rotation matrices (...,3,3) about coordinate axis 0/1/2 by angle (radians)."""
    c, s = np.cos(angle), np.sin(angle)
    m = np.zeros(np.shape(angle) + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    m[..., axis, axis] = 1.0
    m[..., i, i] = c
    m[..., j, j] = c
    m[..., i, j] = -s
    m[..., j, i] = s
    return m


def euler_to_matrix(angles: np.ndarray, order: str) -> np.ndarray:
    """Intrinsic Euler angles (...,3) radians in axis order like "ZXY" -> (...,3,3)."""
    r = axis_rotation(AXIS_INDEX[order[0]], angles[..., 0])
    for k in (1, 2):
        r = r @ axis_rotation(AXIS_INDEX[order[k]], angles[..., k])
    return r


def matrix_to_euler(r: np.ndarray, order: str) -> np.ndarray:
    """Inverse of euler_to_matrix for a Tait-Bryan order (three distinct axes)."""
    i, j, k = (AXIS_INDEX[a] for a in order)
    even = (j - i) % 3 == 1  # xyz, yzx, zxy
    s = 1.0 if even else -1.0
    beta = np.arcsin(np.clip(s * r[..., i, k], -1.0, 1.0))
    alpha = np.arctan2(-s * r[..., j, k], r[..., k, k])
    gamma = np.arctan2(-s * r[..., i, j], r[..., i, i])
    # Gimbal lock: put the whole rotation about the first axis.
    lock = np.abs(s * r[..., i, k]) > 1.0 - 1e-9
    if np.any(lock):
        alpha = np.where(lock, np.arctan2(s * r[..., k, j], r[..., j, j]), alpha)
        gamma = np.where(lock, 0.0, gamma)
    return np.stack([alpha, beta, gamma], axis=-1)


def matrix_to_quat(r: np.ndarray) -> np.ndarray:
    """Rotation matrices (...,3,3) -> unit quaternions (...,4) wxyz with w >= 0."""
    m = r.reshape(-1, 3, 3)
    tr = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    cand = np.stack(
        [
            1.0 + tr,
            1.0 + m[:, 0, 0] - m[:, 1, 1] - m[:, 2, 2],
            1.0 - m[:, 0, 0] + m[:, 1, 1] - m[:, 2, 2],
            1.0 - m[:, 0, 0] - m[:, 1, 1] + m[:, 2, 2],
        ],
        axis=1,
    )
    best = np.argmax(cand, axis=1)  # Shepperd: divide by the largest component
    q = np.empty((len(m), 4))
    w = 0.5 * np.sqrt(np.maximum(cand[np.arange(len(m)), best], 1e-300))
    f = 0.25 / w
    sel = best == 0
    q[sel] = np.stack([w[sel], (m[sel, 2, 1] - m[sel, 1, 2]) * f[sel],
                       (m[sel, 0, 2] - m[sel, 2, 0]) * f[sel],
                       (m[sel, 1, 0] - m[sel, 0, 1]) * f[sel]], axis=1)  # fmt: skip
    sel = best == 1
    q[sel] = np.stack([(m[sel, 2, 1] - m[sel, 1, 2]) * f[sel], w[sel],
                       (m[sel, 0, 1] + m[sel, 1, 0]) * f[sel],
                       (m[sel, 0, 2] + m[sel, 2, 0]) * f[sel]], axis=1)  # fmt: skip
    sel = best == 2
    q[sel] = np.stack([(m[sel, 0, 2] - m[sel, 2, 0]) * f[sel],
                       (m[sel, 0, 1] + m[sel, 1, 0]) * f[sel], w[sel],
                       (m[sel, 1, 2] + m[sel, 2, 1]) * f[sel]], axis=1)  # fmt: skip
    sel = best == 3
    q[sel] = np.stack([(m[sel, 1, 0] - m[sel, 0, 1]) * f[sel],
                       (m[sel, 0, 2] + m[sel, 2, 0]) * f[sel],
                       (m[sel, 1, 2] + m[sel, 2, 1]) * f[sel], w[sel]], axis=1)  # fmt: skip
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    return (q / np.linalg.norm(q, axis=1, keepdims=True)).reshape(r.shape[:-2] + (4,))


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Unit quaternions (...,4) wxyz -> rotation matrices (...,3,3)."""
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def quat_to_rpy(q) -> np.ndarray:
    """One wxyz quaternion -> (roll, pitch, yaw) of R = Rz(yaw) Ry(pitch) Rx(roll), in scalar
    arithmetic (a 500 Hz loop's cost; the same as matrix_to_euler(quat_to_matrix(q), "ZYX")
    reversed)."""
    w, x, y, z = (float(v) for v in q)
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.array([roll, pitch, yaw])
