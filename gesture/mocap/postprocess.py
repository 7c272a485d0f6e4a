"""Post-processing of a solved clip: IK solution to G1Motion, smoothing, ground correction.

`to_motion` maps the IK model's qpos to a `G1Motion` (joints missing from the upper-body model
stay at `home_pose()`, the root is the fixed pose there). `smooth` is an optional Gaussian on
every trajectory, its joints clipped to their ranges. `ground_offset` is the per-clip ground correction from the feet: the lowest sole
point over the clip, median-filtered over 5 frames, is the height to subtract so it touches z=0.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter1d, median_filter

from control.joints import home_pose
from control.motion import G1Motion
from gesture.mocap.ik_model import IKRobot


def _gaussian(x: np.ndarray, sigma_frames: float) -> np.ndarray:
    return gaussian_filter1d(x, sigma_frames, axis=0, mode="nearest")


def to_motion(
    qpos: np.ndarray, robot: IKRobot, fps: float, root: np.ndarray | None, source: str
) -> G1Motion:
    """G1Motion from the IK model's qpos (T,nq); `root` (7,) is the fixed pelvis pose, if any."""
    t = len(qpos)
    joints = np.tile(home_pose(), (t, 1))
    for i, a in enumerate(robot.qpos_adr):
        if a >= 0:
            joints[:, i] = qpos[:, a]
    if root is None:
        root_pos, root_quat = qpos[:, :3].copy(), qpos[:, 3:7].copy()
    else:
        root_pos = np.tile(root[:3], (t, 1))
        root_quat = np.tile(root[3:], (t, 1))
    return G1Motion(fps, root_pos, root_quat, joints, source=source)


def smooth(motion: G1Motion, sigma_s: float, limits: np.ndarray) -> G1Motion:
    """Gaussian smoothing; convex weights keep joints inside their ranges."""
    sigma = sigma_s * motion.fps
    if sigma <= 0 or motion.num_frames < 3:
        return motion
    q = motion.root_quat.copy()
    for i in range(1, len(q)):  # one hemisphere so averaging is meaningful
        if np.dot(q[i], q[i - 1]) < 0:
            q[i] = -q[i]
    joints = np.clip(_gaussian(motion.joint_pos, sigma), limits[:, 0], limits[:, 1])
    return G1Motion(motion.fps, _gaussian(motion.root_pos, sigma), _gaussian(q, sigma), joints,
                    source=motion.source)  # fmt: skip


def ground_offset(sole_z: np.ndarray) -> float:
    """Height to subtract so the lowest sole point of the clip sits on the floor.

    The per-frame minimum is median-filtered over 5 frames so one glitch frame cannot lift
    the whole clip.
    """
    low = sole_z.min(axis=1)
    if len(low) >= 5:
        low = median_filter(low, size=5, mode="nearest")
    return float(low.min())
