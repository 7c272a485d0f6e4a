"""Run a reference G1Motion through the simulation with a controller, frame by frame.

The one place that turns a motion into per-step references, steps the sim and collects what
happened (errors, falls), optionally feeding a recorder.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from control.baseline import BaselineController, PDController, ReferenceFrame
from control.errors import UserError
from control.sim import G1Sim

# Reference frames ahead that the MotionTracker observes (kept here so rollouts need no torch).
FUTURE_OFFSETS = (3, 8)
from control.motion import G1Motion
CONTROLLERS = ("baseline", "pd", "policy")


class ControllerError(UserError):
    """An unknown controller name or a controller that cannot be built."""


def make_controller(name: str, sim: G1Sim, **kwargs):
    """A controller by CLI name: baseline (PD + inverse dynamics), pd, or policy (MotionTracker)."""
    if name == "baseline":
        return BaselineController(sim)
    if name == "pd":
        return PDController(sim)
    if name == "policy":
        try:
            from control.tracker.policy import TrackerController
        except ImportError as exc:
            raise ControllerError(f"the MotionTracker policy is not available ({exc})") from None
        return TrackerController(sim, **kwargs)
    raise ControllerError(f"unknown controller {name!r}; choose one of {', '.join(CONTROLLERS)}")


@dataclass
class MotionReference:
    """A motion at the control rate with the derivatives the controllers need."""

    motion: G1Motion
    joint_vel: np.ndarray
    joint_acc: np.ndarray

    @classmethod
    def of(cls, motion: G1Motion, control_dt: float) -> MotionReference:
        m = motion.resample(1.0 / control_dt)
        vel = m.joint_vel
        acc = np.gradient(vel, m.dt, axis=0) if m.num_frames > 1 else np.zeros_like(vel)
        return cls(m, vel, acc)

    def __len__(self) -> int:
        return self.motion.num_frames

    def frame(self, k: int, root_offset: np.ndarray | None = None) -> ReferenceFrame:
        k = min(max(k, 0), len(self) - 1)
        m = self.motion
        root = m.root_pos[k] if root_offset is None else m.root_pos[k] + root_offset
        ahead = np.minimum(k + np.array(FUTURE_OFFSETS), len(self) - 1)
        return ReferenceFrame(
            joint_pos=m.joint_pos[k], joint_vel=self.joint_vel[k], joint_acc=self.joint_acc[k],
            root_pos=root, root_quat=m.root_quat[k], future_joint_pos=m.joint_pos[ahead],
        )  # fmt: skip

    def qpos(self, k: int, root_offset: np.ndarray | None = None) -> np.ndarray:
        k = min(max(k, 0), len(self) - 1)
        q = self.motion.qpos()[k].copy()
        if root_offset is not None:
            q[:3] += root_offset
        return q


@dataclass
class Push:
    """A horizontal force on the pelvis: `force` N (world xyz) from `start` s for `duration` s."""

    force: np.ndarray
    start: float
    duration: float = 0.2


@dataclass
class RolloutResult:
    times: np.ndarray  # (T,) s
    ref_joint_pos: np.ndarray  # (T, 29)
    sim_joint_pos: np.ndarray  # (T, 29)
    ref_root_pos: np.ndarray  # (T, 3)
    sim_root_pos: np.ndarray  # (T, 3)
    fell: bool
    fall_time: float | None
    unstable: bool

    @property
    def joint_rmse(self) -> np.ndarray:
        """Per-joint RMSE (29,) in rad over the frames before any fall."""
        n = len(self.times)
        return np.sqrt(np.mean((self.ref_joint_pos[:n] - self.sim_joint_pos[:n]) ** 2, axis=0))

    @property
    def root_pos_rmse(self) -> np.ndarray:
        return np.sqrt(np.mean((self.ref_root_pos - self.sim_root_pos) ** 2, axis=0))


def rollout(
    motion: G1Motion,
    sim: G1Sim,
    controller,
    *,
    start_from_reference: bool = True,
    stop_on_fall: bool = True,
    push: Push | None = None,
    on_frame: Callable[[float, G1Sim, np.ndarray], None] | None = None,
    time_offset: float = 0.0,
) -> RolloutResult:
    """Track `motion` from its first frame; on_frame(t, sim, ref_qpos) is called every step."""
    ref = MotionReference.of(motion, sim.control_dt)
    if start_from_reference:
        sim.reset(ref.motion.joint_pos[0], root_xy=tuple(ref.motion.root_pos[0, :2]),
                  root_quat=ref.motion.root_quat[0])  # fmt: skip
    controller.reset()
    # The reference root is anchored where the robot actually stands (feet on the floor).
    root_offset = sim.root_pos - ref.motion.root_pos[0]
    root_offset[:2] = 0.0
    times, q_ref, q_sim, r_ref, r_sim = [], [], [], [], []
    fall_time = None
    if on_frame is not None:
        on_frame(time_offset, sim, ref.qpos(0, root_offset))
    for k in range(1, len(ref)):
        t = k * sim.control_dt
        if push is not None:
            if push.start <= t < push.start + push.duration:
                sim.apply_push(push.force)
            else:
                sim.clear_push()
        frame = ref.frame(k, root_offset)
        result = sim.step(controller.targets(frame))
        if result.unstable:
            break
        times.append(t)
        q_ref.append(frame.joint_pos)
        q_sim.append(sim.joint_pos)
        r_ref.append(frame.root_pos)
        r_sim.append(sim.root_pos)
        if on_frame is not None:
            on_frame(time_offset + t, sim, ref.qpos(k, root_offset))
        if result.fell and fall_time is None:
            fall_time = t
            if stop_on_fall:
                break
    sim.clear_push()
    empty = np.zeros((0, 29))
    return RolloutResult(
        times=np.array(times),
        ref_joint_pos=np.array(q_ref) if q_ref else empty,
        sim_joint_pos=np.array(q_sim) if q_sim else empty,
        ref_root_pos=np.array(r_ref) if r_ref else np.zeros((0, 3)),
        sim_root_pos=np.array(r_sim) if r_sim else np.zeros((0, 3)),
        fell=fall_time is not None,
        fall_time=fall_time,
        unstable=sim.unstable,
    )
