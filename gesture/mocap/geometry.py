"""Small vector and rotation-matrix helpers of the retargeter that `control.motion.rotations`
does not provide: unit vectors, the smallest rotation between two directions, a frame from two
axes, axis-angle matrices and batched matrix-vector rotation. numpy, float64, no state.
"""

from __future__ import annotations

import math

import numpy as np


def unit(v: np.ndarray) -> np.ndarray:
    """v scaled to unit length over its last axis (zero vectors stay near zero)."""
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def align(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotation (3,3) taking direction a onto direction b."""
    a, b = unit(a), unit(b)
    c = float(a @ b)
    if c < -1.0 + 1e-8:  # opposite: half turn about any axis normal to a
        axis = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(axis) < 1e-6:
            axis = np.cross(a, [0.0, 1.0, 0.0])
        axis = unit(axis)
        return 2.0 * np.outer(axis, axis) - np.eye(3)
    k = _skew(np.cross(a, b))
    return np.eye(3) + k + k @ k / (1.0 + c)


def frame_from(left: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Rotation whose columns are (forward, left, up), left exact, up orthogonalized."""
    y = unit(left)
    z = unit(up - (up @ y) * y)
    return np.stack([np.cross(y, z), y, z], axis=1)


def axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation matrix (3,3) by `angle` radians about the unit vector `axis` (Rodrigues)."""
    k = _skew(axis)
    return np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * (k @ k)


def rotate(r: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors: r (...,3,3) @ v (...,3)."""
    return np.einsum("...ij,...j->...i", r, v)
