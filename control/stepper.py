"""The one stepping loop: reference frame -> controller targets -> physics, frame by frame.

A `Stepper` owns the simulated robot's progress along a `ReferenceStream`: the global frame index
it is at and the root offset that anchors the reference where the robot stands. Rollouts of
finished clips (every benchmark, training evaluation, replays) and the chat's streamed turns
step through `Stepper.run`, so they feed the controller the same reference and the same
feed-forward.

Every controller's MotorTargets pass control.safety's TargetFilter (joint ranges, speed) on
the way to the robot. A controller that reads an estimated state (`controller.observer`, control.controllers) gets
its estimate from the Stepper: restarted from the robot's report at `anchor` / `restart_state`
(after every reset) and advanced after every physics step.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from control.reference import ReferenceFrame, ReferenceStream
from control.safety import TargetFilter
from control.sim import G1Sim, StepResult


@dataclass(frozen=True)
class Step:
    """One control step taken: the frame it tracked and what the physics did."""

    k: int  # global frame index the robot is at now
    frame: ReferenceFrame
    result: StepResult


class Stepper:
    """Steps `sim` with `controller` along `reference`, one control frame at a time."""

    def __init__(self, sim: G1Sim, controller, reference: ReferenceStream) -> None:
        self.sim = sim
        self.controller = controller
        self.reference = reference
        self.k = 0
        self.root_offset = np.zeros(3)
        self.observer = getattr(controller, "observer", None)
        self.safety = TargetFilter(dt=sim.control_dt)

    def restart_state(self) -> None:
        """The estimate starts anew where the robot stands (after a reset). Its frame is the
        one the robot was reset in: the start pose is known, nothing true is read after it."""
        if self.observer is not None:
            self.observer.restart(tuple(self.sim.root_pos[:2]))
        self.safety.reset(self.sim.joint_pos)

    def anchor(self) -> None:
        """Put the reference root's height where the robot's pelvis is now (x, y stay)."""
        self.restart_state()
        robot = self.observer if self.observer is not None else self.sim
        self.root_offset = robot.root_pos - self.reference.row(self.k)[:3]
        self.root_offset[:2] = 0.0

    def reference_qpos(self, k: int | None = None) -> np.ndarray:
        """The anchored reference pose (36,) at frame k (default: the current one)."""
        return self.reference.qpos(self.k if k is None else k, self.root_offset)

    def step(self) -> Step:
        """Advance one frame: the controller tracks the next reference frame."""
        if self.sim.ready():  # a robot just ramped to its first pose: filter from there
            self.safety.reset(self.sim.joint_pos)
        k = self.k + 1
        frame = self.reference.frame(k, self.root_offset)
        result = self.sim.step_motors(self.safety(self.controller.motor_targets(frame)))
        if self.observer is not None and not (result.fell or result.unstable):
            self.observer.sync(self.sim.control_dt)
        self.k = k
        return Step(k, frame, result)

    def run(self, k_end: int, *, before: Callable[[int], bool] | None = None,
            after: Callable[[Step], bool] | None = None) -> int:  # fmt: skip
        """Step until frame `k_end`; returns the frame reached.

        before(k) runs ahead of the step to frame k and may stop the loop (False); after(step)
        sees each step taken and may stop the loop after it (False).
        """
        while self.k < k_end:
            if before is not None and before(self.k + 1) is False:
                break
            step = self.step()
            if after is not None and after(step) is False:
                break
        return self.k
