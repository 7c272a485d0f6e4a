"""`G1Motion`: the reference motion type every module exchanges.

Root pose in the world frame (z up, x forward, metres, quaternions wxyz) and 29 joint angles in
`G1_JOINTS` order. Velocities are derived, never stored separately from the poses they come from.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from control.errors import UserError
from control.joints import G1_JOINTS, NUM_JOINTS, mirror_joints
from control.motion.rotations import quat_conj, quat_mul, quat_rotate, quat_slerp, quat_to_rotvec

REFERENCE_FPS = 50.0


class MotionError(UserError, ValueError):
    """A motion file or array that cannot be used; the message says what and where."""


# ----------------------------------------------------------------------------- the type


@dataclass(eq=False)
class G1Motion:
    """A G1 reference motion sampled at `fps`.

    root_pos (T,3) m, root_quat (T,4) wxyz, joint_pos (T,29) rad in G1_JOINTS order.
    """

    fps: float
    root_pos: np.ndarray
    root_quat: np.ndarray
    joint_pos: np.ndarray
    source: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        self.root_pos = np.asarray(self.root_pos, dtype=np.float64)
        self.root_quat = np.asarray(self.root_quat, dtype=np.float64)
        self.joint_pos = np.asarray(self.joint_pos, dtype=np.float64)
        self.fps = float(self.fps)
        self.check_shapes()

    # -- shape and value checks
    def check_shapes(self) -> None:
        where = f" in {self.source}" if self.source else ""
        if not np.isfinite(self.fps) or self.fps <= 0:
            raise MotionError(f"fps must be positive{where}, got {self.fps}")
        if self.joint_pos.ndim != 2 or self.joint_pos.shape[1] != NUM_JOINTS:
            raise MotionError(
                f"joint_pos must be (T, {NUM_JOINTS}){where}, got {self.joint_pos.shape}"
            )
        t = self.joint_pos.shape[0]
        if t < 1:
            raise MotionError(f"motion has no frames{where}")
        if self.root_pos.shape != (t, 3):
            raise MotionError(f"root_pos must be ({t}, 3){where}, got {self.root_pos.shape}")
        if self.root_quat.shape != (t, 4):
            raise MotionError(f"root_quat must be ({t}, 4){where}, got {self.root_quat.shape}")
        for name in ("root_pos", "root_quat", "joint_pos"):
            bad = ~np.isfinite(getattr(self, name))
            if bad.any():
                frame = int(np.argwhere(bad)[0][0])
                raise MotionError(f"{name} has a non-finite value at frame {frame}{where}")
        norms = np.linalg.norm(self.root_quat, axis=1)
        if np.any(norms < 1e-6):
            frame = int(np.argmax(norms < 1e-6))
            raise MotionError(f"root_quat is zero at frame {frame}{where}")
        self.root_quat = self.root_quat / norms[:, None]

    def validate(self, limits: np.ndarray | None = None, margin: float = 0.0) -> list[str]:
        """Problems with the joint values against limits (29,2); empty when the motion is fine.

        margin is a fraction of each joint's range kept clear at both ends.
        """
        if limits is None:
            from control.robot import joint_limits

            limits = joint_limits()
        span = limits[:, 1] - limits[:, 0]
        lo = limits[:, 0] + margin * span
        hi = limits[:, 1] - margin * span
        problems = []
        for j, name in enumerate(G1_JOINTS):
            q = self.joint_pos[:, j]
            below, above = q < lo[j] - 1e-9, q > hi[j] + 1e-9
            if below.any() or above.any():
                frame = int(np.argmax(below | above))
                problems.append(
                    f"{name} = {q[frame]:.3f} rad at frame {frame} is outside "
                    f"[{lo[j]:.3f}, {hi[j]:.3f}]"
                )
        return problems

    def allclose(self, other: G1Motion, atol: float = 1e-9) -> bool:
        """Same frame rate and frames, within atol."""
        return (
            self.fps == other.fps
            and self.num_frames == other.num_frames
            and np.allclose(self.root_pos, other.root_pos, atol=atol)
            and np.allclose(self.root_quat, other.root_quat, atol=atol)
            and np.allclose(self.joint_pos, other.joint_pos, atol=atol)
        )

    # -- derived quantities
    @property
    def num_frames(self) -> int:
        return self.joint_pos.shape[0]

    @property
    def duration(self) -> float:
        return (self.num_frames - 1) / self.fps

    @property
    def dt(self) -> float:
        return 1.0 / self.fps

    @property
    def times(self) -> np.ndarray:
        return np.arange(self.num_frames) / self.fps

    @property
    def joint_vel(self) -> np.ndarray:
        return _derivative(self.joint_pos, self.dt)

    @property
    def root_lin_vel(self) -> np.ndarray:
        """World-frame linear velocity of the root (T,3)."""
        return _derivative(self.root_pos, self.dt)

    @property
    def root_ang_vel(self) -> np.ndarray:
        """World-frame angular velocity of the root (T,3), from consecutive orientations."""
        q = self.root_quat
        if len(q) < 2:
            return np.zeros((len(q), 3))
        # w such that q[k+1] = exp(w dt) * q[k] (world frame)
        step = quat_to_rotvec(quat_mul(q[1:], quat_conj(q[:-1]))) / self.dt
        w = np.empty((len(q), 3))
        w[0], w[-1] = step[0], step[-1]
        w[1:-1] = 0.5 * (step[1:] + step[:-1])
        return w

    def qpos(self) -> np.ndarray:
        """MuJoCo generalized positions (T, 36): root pos, root quat wxyz, joints."""
        return np.concatenate([self.root_pos, self.root_quat, self.joint_pos], axis=1)

    def qvel(self) -> np.ndarray:
        """MuJoCo generalized velocities (T, 35); the root angular velocity in the body frame."""
        local_w = quat_rotate(quat_conj(self.root_quat), self.root_ang_vel)
        return np.concatenate([self.root_lin_vel, local_w, self.joint_vel], axis=1)

    # -- transforms
    def resample(self, fps: float = REFERENCE_FPS) -> G1Motion:
        """The same motion at another frame rate (linear joints and position, slerp rotation)."""
        if abs(fps - self.fps) < 1e-9:
            return self.copy()
        n = max(1, int(np.floor(self.duration * fps + 1e-6)) + 1)
        t_new = np.arange(n) / fps
        src = t_new * self.fps
        i0 = np.clip(np.floor(src).astype(int), 0, self.num_frames - 1)
        i1 = np.clip(i0 + 1, 0, self.num_frames - 1)
        a = (src - i0)[:, None]

        def lerp(x: np.ndarray) -> np.ndarray:
            return x[i0] * (1 - a) + x[i1] * a

        quat = quat_slerp(self.root_quat[i0], self.root_quat[i1], a[:, 0])
        return G1Motion(fps, lerp(self.root_pos), quat, lerp(self.joint_pos), self.source)

    def slice(self, start: int, stop: int) -> G1Motion:
        return G1Motion(
            self.fps,
            self.root_pos[start:stop],
            self.root_quat[start:stop],
            self.joint_pos[start:stop],
            self.source,
        )

    def copy(self) -> G1Motion:
        return G1Motion(
            self.fps, self.root_pos.copy(), self.root_quat.copy(), self.joint_pos.copy(),
            self.source,
        )  # fmt: skip

    def mirrored(self) -> G1Motion:
        """The same motion with left and right swapped (reflected in the x-z plane)."""
        pos = self.root_pos * [1.0, -1.0, 1.0]
        quat = self.root_quat * [1.0, -1.0, 1.0, -1.0]  # rotation axes reflect: x, z flip
        return G1Motion(self.fps, pos, quat, mirror_joints(self.joint_pos), f"{self.source} (mirrored)")

    # -- files
    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(
            path,
            fps=np.float64(self.fps),
            root_pos=self.root_pos,
            root_quat=self.root_quat,
            joint_pos=self.joint_pos,
            root_lin_vel=self.root_lin_vel,
            root_ang_vel=self.root_ang_vel,
            joint_vel=self.joint_vel,
            joint_names=np.array(G1_JOINTS),
        )
        return path

    @classmethod
    def load(cls, path: str | Path) -> G1Motion:
        """Read a G1Motion .npz; any problem raises MotionError naming the file."""
        path = Path(path)
        if not path.is_file():
            raise MotionError(f"motion file not found: {path}")
        try:
            data = np.load(path, allow_pickle=False)
        except Exception as exc:  # numpy raises several kinds for a corrupt zip
            raise MotionError(f"{path} is not a readable .npz motion file ({exc})") from None
        with data:
            missing = [k for k in ("fps", "root_pos", "root_quat", "joint_pos") if k not in data]
            if missing:
                raise MotionError(f"{path} lacks the key(s) {', '.join(missing)}")
            if "joint_names" in data:
                names = tuple(str(n) for n in data["joint_names"])
                if names != G1_JOINTS:
                    raise MotionError(f"{path} has joints in another order than G1_JOINTS")
            try:
                return cls(
                    float(data["fps"]),
                    data["root_pos"],
                    data["root_quat"],
                    data["joint_pos"],
                    source=str(path),
                )
            except (TypeError, ValueError) as exc:
                if isinstance(exc, MotionError):
                    raise
                raise MotionError(f"{path}: {exc}") from None

    @classmethod
    def standing(cls, seconds: float, fps: float = REFERENCE_FPS) -> G1Motion:
        """The home pose held still for `seconds`."""
        from control.joints import HOME_PELVIS_HEIGHT, home_pose

        n = int(round(seconds * fps)) + 1
        root = np.tile([0.0, 0.0, HOME_PELVIS_HEIGHT], (n, 1))
        quat = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
        return cls(fps, root, quat, np.tile(home_pose(), (n, 1)), source="standing")


def _derivative(x: np.ndarray, dt: float) -> np.ndarray:
    if len(x) < 2:
        return np.zeros_like(x)
    return np.gradient(x, dt, axis=0)
