"""Gesture phase detection for clips without authored marks (`detect_phases`).

Phase marks (prep start, stroke start, stroke peak, stroke end, retract end, in seconds) come
from the authoring keyframes for the built-in library; imported and added clips get them here,
from hand speed and hand displacement from the rest pose, via forward kinematics of the G1
(`HandKinematics`, in the pelvis frame). The detected marks mean the same as the authored ones.
"""

from __future__ import annotations

from collections.abc import Iterable

import mujoco
import numpy as np

from control.motion import G1Motion
from control.robot import RobotIndex, load_model
from gesture.library.entry import PhaseMarks


class HandKinematics:
    """Hand points of the G1 for each frame of a motion, in the pelvis frame (FK of the model)."""

    # A point in the middle of the rubber hand, in the wrist-yaw link frame (the hand's body).
    HAND_POINT = np.array([0.08, 0.0, 0.0])

    def __init__(self, model: mujoco.MjModel | None = None):
        self.model = model if model is not None else load_model()
        self.data = mujoco.MjData(self.model)
        self.index = RobotIndex.of(self.model)

    def hand_points(self, joint_pos: np.ndarray) -> np.ndarray:
        """(T, 2, 3) left and right hand points for joint angles (T, 29), pelvis at the origin."""
        m, d = self.model, self.data
        out = np.empty((len(joint_pos), 2, 3))
        d.qpos[:] = 0.0
        d.qpos[3] = 1.0  # the pelvis frame: hand motion from walking or swaying does not count
        for k, q in enumerate(joint_pos):
            d.qpos[self.index.qpos_adr] = q
            mujoco.mj_kinematics(m, d)
            for h, body in enumerate(self.index.hands):
                out[k, h] = d.xpos[body] + d.xmat[body].reshape(3, 3) @ self.HAND_POINT
        return out


def _smooth(x: np.ndarray, width: int) -> np.ndarray:
    if width <= 1 or len(x) < width:
        return x
    kernel = np.ones(width) / width
    padded = np.pad(x, (width // 2, width - 1 - width // 2), mode="edge")
    return np.convolve(padded, kernel, mode="valid")


def _settled(speed: np.ndarray, order: Iterable[int], start: int) -> int | None:
    """First frame from `start` on (in scan order) where the hand has nearly stopped (15 % of
    the peak speed so far) or slows through a local minimum below half of that peak."""
    peak, started, n = 0.0, False, len(speed)
    for k in order:
        peak = max(peak, float(speed[k]))
        started = started or k == start
        if not started or k <= 0 or k >= n - 1:
            continue
        if speed[k] <= 0.15 * peak:
            return k
        if speed[k] <= 0.5 * peak and speed[k] < speed[k - 1] and speed[k] < speed[k + 1]:
            return k
    return None


def detect_phases(motion: G1Motion, kinematics: HandKinematics | None = None) -> PhaseMarks:
    """Phase marks from hand displacement from the rest pose (first frame) and hand speed.

    prep start / retract end: where the hands leave and come back to rest (the movement onset
    before 10 % of the peak displacement, and the stop after it); stroke start / end: where the
    approach to the gesture space has slowed down after passing half of the peak displacement
    (and the mirror of that before the retraction); stroke peak: where the fastest movement of
    the stroke lands (the hit of a chop, the end of a push), or the start of a held stroke.
    The same meaning as the authored marks of the built-in library.
    """
    kin = kinematics or HandKinematics()
    fps = motion.fps
    pts = kin.hand_points(motion.joint_pos)
    disp = np.linalg.norm(pts - pts[:1], axis=2).max(axis=1)
    speed = np.linalg.norm(np.gradient(pts, 1.0 / fps, axis=0), axis=2).max(axis=1)
    width = max(1, round(0.1 * fps))
    disp, speed = _smooth(disp, width), _smooth(speed, width)
    n = len(disp)
    dmax, vmax = float(disp.max()), float(speed.max())
    if n < 5 or dmax < 0.03:  # the hands barely move: spread the phases evenly
        t = motion.duration
        return PhaseMarks(0.0, 0.25 * t, 0.5 * t, 0.75 * t, t)

    def above(fraction: float) -> np.ndarray:
        return np.flatnonzero(disp >= fraction * dmax)

    i10, i50 = above(0.1), above(0.5)
    still = speed < 0.05 * vmax
    prep = int(i10[0])
    while prep > 0 and not still[prep]:
        prep -= 1
    retract = int(i10[-1])
    while retract < n - 1 and not still[retract]:
        retract += 1
    s_start = _settled(speed, range(prep, retract + 1), int(i50[0]))
    s_end = _settled(speed, range(retract, prep - 1, -1), int(i50[-1]))
    if s_start is None or s_end is None or s_end < s_start:
        i80 = above(0.8)
        s_start, s_end = int(i80[0]), int(i80[-1])
    fastest = s_start + int(np.argmax(speed[s_start : s_end + 1]))
    if speed[fastest] >= 0.25 * vmax:  # a moving stroke: its peak is where that movement lands
        peak = _settled(speed, range(fastest, s_end + 1), fastest) or s_end
    else:  # a held stroke: the moment the hand arrives
        peak = s_start
    idx = np.maximum.accumulate(np.array([prep, s_start, peak, s_end, retract]))
    return PhaseMarks(*(float(i) / fps for i in idx))
