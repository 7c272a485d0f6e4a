"""Roll a finished reference motion out in the simulation with a controller.

`rollout` puts the robot at the motion's first pose, steps it through the whole clip with the
shared `Stepper` and collects what happened (joint and root errors, falls), optionally feeding a
recorder frame by frame. Every benchmark, the trainer's evaluation and `g1talk replay` use it.

`follow` is a motion the controller follows instead of the one scored, e.g. the motion with its
hands kept clear of the body (control.clearance.HandClearance.clear_motion), the guard a deployed
controller needs against a reference that drives a wrist into the hip; errors are still
measured against the motion as given.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from control.motion import G1Motion
from control.reference import ReferenceStream
from control.sim import G1Sim
from control.stepper import Step, Stepper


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


class _Collector:
    """The per-step records of a rollout, with its push and its fall rule."""

    def __init__(self, stepper: Stepper, target: ReferenceStream, push: Push | None,
                 stop_on_fall: bool, on_frame: Callable[[float, G1Sim, np.ndarray], None] | None,
                 time_offset: float) -> None:  # fmt: skip
        self.stepper, self.push, self.stop_on_fall = stepper, push, stop_on_fall
        self.target = target  # the motion as given: what the errors are measured against
        self.on_frame, self.time_offset = on_frame, time_offset
        self.times, self.q_ref, self.q_sim, self.r_ref, self.r_sim = [], [], [], [], []
        self.fall_time: float | None = None

    def before(self, k: int) -> bool:
        sim, push = self.stepper.sim, self.push
        if push is not None:
            t = k * sim.control_dt
            if push.start <= t < push.start + push.duration:
                sim.apply_push(push.force)
            else:
                sim.clear_push()
        return True

    def after(self, step: Step) -> bool:
        if step.result.unstable:
            return False
        sim = self.stepper.sim
        t = step.k * sim.control_dt
        self.times.append(t)
        self.q_ref.append(self.target.row(step.k)[7:])
        self.q_sim.append(sim.joint_pos)
        self.r_ref.append(step.frame.root_pos)
        self.r_sim.append(sim.root_pos)
        if self.on_frame is not None:
            self.on_frame(self.time_offset + t, sim, self.stepper.reference_qpos())
        if step.result.fell and self.fall_time is None:
            self.fall_time = t
            if self.stop_on_fall:
                return False
        return True

    def result(self) -> RolloutResult:
        empty = np.zeros((0, 29))
        return RolloutResult(
            times=np.array(self.times),
            ref_joint_pos=np.array(self.q_ref) if self.q_ref else empty,
            sim_joint_pos=np.array(self.q_sim) if self.q_sim else empty,
            ref_root_pos=np.array(self.r_ref) if self.r_ref else np.zeros((0, 3)),
            sim_root_pos=np.array(self.r_sim) if self.r_sim else np.zeros((0, 3)),
            fell=self.fall_time is not None,
            fall_time=self.fall_time,
            unstable=self.stepper.sim.unstable,
        )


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
    follow: G1Motion | None = None,
) -> RolloutResult:
    """Track `motion` (or `follow`, scored against `motion`) from its first frame;
    on_frame(t, sim, ref_qpos) is called every step."""
    target = ReferenceStream.of(motion, 1.0 / sim.control_dt)
    reference = target if follow is None else ReferenceStream.of(follow, 1.0 / sim.control_dt)
    first = reference.row(0)
    if start_from_reference:
        sim.reset(first[7:], root_xy=tuple(first[:2]), root_quat=first[3:7])
    controller.reset()
    stepper = Stepper(sim, controller, reference)
    stepper.anchor()  # the reference root is anchored where the robot stands (feet on the floor)
    collect = _Collector(stepper, target, push, stop_on_fall, on_frame, time_offset)
    if on_frame is not None:
        on_frame(time_offset, sim, stepper.reference_qpos())
    stepper.run(reference.end - 1, before=collect.before, after=collect.after)
    sim.clear_push()
    return collect.result()
