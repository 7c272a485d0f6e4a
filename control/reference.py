"""The reference the controllers follow: one stream of poses and the derivatives they feed forward.

`ReferenceStream` holds qpos rows (root position, root quaternion wxyz, 29 joints) at the control
rate. Motions are appended piece by piece (the chat appends each phrase's motion as it is
synthesized) or all at once (a rollout of a finished clip); `frame(k)` gives the controllers'
`ReferenceFrame` at global frame k. Joint velocity and acceleration are the central differences
of `numpy.gradient` applied twice (one-sided at the stream's first and last frame), so a stream
holding a whole motion gives exactly the derivatives the tracker's training bank computes from
that motion, and the chat feeds the controller what the benchmarks measure.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from control.motion import REFERENCE_FPS, G1Motion

# Reference frames ahead that the MotionTracker observes.
FUTURE_OFFSETS = (3, 8)
FUTURE_FRAMES = max(FUTURE_OFFSETS)
QPOS_DIM = 36  # root position 3 + root quaternion 4 + 29 joints


@dataclass(frozen=True)
class ReferenceFrame:
    """What a controller reads of the reference at one control step."""

    joint_pos: np.ndarray  # (29,)
    joint_vel: np.ndarray  # (29,)
    joint_acc: np.ndarray  # (29,)
    root_pos: np.ndarray  # (3,) world, anchored where the robot stands
    root_quat: np.ndarray  # (4,) wxyz
    future_joint_pos: np.ndarray | None = None  # (len(FUTURE_OFFSETS), 29)

    @staticmethod
    def still(joint_pos: np.ndarray, root_pos: np.ndarray) -> ReferenceFrame:
        """Standing still in `joint_pos` with the root at `root_pos`, upright, facing +x."""
        z = np.zeros_like(joint_pos)
        return ReferenceFrame(joint_pos, z, z, root_pos, np.array([1.0, 0.0, 0.0, 0.0]))


def joint_derivatives(joint_pos: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Velocity and acceleration of a whole joint trajectory (T, n), the stream's stencil."""
    if len(joint_pos) < 2:
        return np.zeros_like(joint_pos), np.zeros_like(joint_pos)
    vel = np.gradient(joint_pos, dt, axis=0)
    return vel, np.gradient(vel, dt, axis=0)


class ReferenceStream:
    """qpos rows at `fps`, appended piece by piece, read by global frame index."""

    def __init__(self, fps: float = REFERENCE_FPS) -> None:
        self.fps = float(fps)
        self.dt = 1.0 / self.fps
        self._rows = np.zeros((0, QPOS_DIM))
        self._base = 0  # global frame index of _rows[0]

    @classmethod
    def of(cls, motion: G1Motion, fps: float = REFERENCE_FPS) -> ReferenceStream:
        """A stream holding the whole of `motion`."""
        stream = cls(fps)
        stream.append(motion)
        return stream

    def __len__(self) -> int:
        return self.end

    @property
    def end(self) -> int:
        """Global index one past the last frame appended."""
        return self._base + len(self._rows)

    def append(self, motion: G1Motion) -> None:
        m = motion.resample(self.fps)  # a copy when the rate is already right
        self._rows = np.concatenate([self._rows, m.qpos()])

    def hold(self, frames: int) -> None:
        """Append `frames` copies of the last frame (a pause in place)."""
        if frames > 0 and len(self._rows):
            self._rows = np.concatenate([self._rows, np.repeat(self._rows[-1:], frames, 0)])

    def row(self, k: int) -> np.ndarray:
        """The qpos row at global frame k (clamped to the frames held)."""
        i = min(max(k - self._base, 0), len(self._rows) - 1)
        return self._rows[i]

    def qpos(self, k: int, root_offset: np.ndarray | None = None) -> np.ndarray:
        """A copy of row k with the root moved by `root_offset`."""
        q = self.row(k).copy()
        if root_offset is not None:
            q[:3] += root_offset
        return q

    def joint_vel(self, k: int) -> np.ndarray:
        return self._gradient(self._joints, k)

    def joint_acc(self, k: int) -> np.ndarray:
        return self._gradient(self.joint_vel, k)

    def _gradient(self, f, k: int) -> np.ndarray:
        """numpy.gradient of f over the stream at frame k: central inside, one-sided at the
        stream's first and last frame."""
        k = self._clamp(k)
        if self.end < 2:
            return np.zeros(QPOS_DIM - 7)
        if k == 0:  # the stream's true start (after a trim, k >= the first row held > 0)
            return (f(k + 1) - f(k)) / self.dt
        if k == self.end - 1:
            return (f(k) - f(k - 1)) / self.dt
        return (f(k + 1) - f(k - 1)) / (2.0 * self.dt)

    def frame(self, k: int, root_offset: np.ndarray | None = None) -> ReferenceFrame:
        """The controllers' ReferenceFrame at global frame k."""
        k = self._clamp(k)
        row = self.row(k)
        ahead = np.minimum(k + np.array(FUTURE_OFFSETS), self.end - 1)
        return ReferenceFrame(
            joint_pos=row[7:], joint_vel=self.joint_vel(k), joint_acc=self.joint_acc(k),
            root_pos=row[:3] if root_offset is None else row[:3] + root_offset,
            root_quat=row[3:7], future_joint_pos=np.stack([self._joints(a) for a in ahead]),
        )  # fmt: skip

    def trim(self, before: int) -> None:
        """Forget frames before global index `before`, keeping the two its differences need."""
        drop = min(max(before - 2 - self._base, 0), len(self._rows) - 1)
        if drop > 0:
            self._rows = self._rows[drop:]
            self._base += drop

    def _clamp(self, k: int) -> int:
        return min(max(k, self._base), self.end - 1)

    def _joints(self, k: int) -> np.ndarray:
        return self.row(k)[7:]
