"""Post-processing of a solved clip: IK solution to G1Motion, smoothing, ground correction.

`to_motion` maps the IK model's qpos to a `G1Motion` (joints missing from the upper-body model
stay at `home_pose()`, the root is the fixed pose there). `smooth` is an optional Gaussian on
every trajectory, its joints clipped to their ranges. `correct_ground` puts the feet on the
floor per contact phase (gesture.mocap.contacts): a smooth vertical root offset that brings each
standing foot to z = 0. `ground_offset`, the clip-wide lift (the lowest sole point over the clip,
median-filtered over 5 frames), is its fallback for a clip in which no foot ever stands.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter1d, median_filter

from control.joints import home_pose
from control.motion import G1Motion
from gesture.mocap.contacts import GroundReport, detect_stance, ground_offsets, ground_report
from gesture.mocap.ik_model import IKRobot
from gesture.mocap.metrics import Kinematics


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


def correct_ground(motion: G1Motion, kin: Kinematics, hand_targets: np.ndarray,
                   planted: np.ndarray, blend_s: float) -> GroundReport:  # fmt: skip
    """Lower the root, frame by frame, so each standing foot's sole is at z = 0 (in place).

    `kin` (measured on `motion`) and the hand targets are shifted with the root, so the
    metrics see the corrected clip and the hand error is unchanged; `planted` (T,2) are the
    source's foot contacts. The report lists the stance frames the offset could not fix.
    """
    stance = detect_stance(kin.sole_z, kin.foot_xy, motion.fps, planted)
    offset = ground_offsets(kin.sole_z, stance, motion.fps, blend_s)
    if offset is None:  # nothing stands (a clip in the air): one lift for the whole clip
        offset = np.full(motion.num_frames, ground_offset(kin.sole_z))
    motion.root_pos[:, 2] -= offset
    kin.sole_z -= offset[:, None]
    kin.hands[..., 2] -= offset[:, None]
    hand_targets[..., 2] -= offset[:, None]
    return ground_report(stance, offset, kin.sole_z)
