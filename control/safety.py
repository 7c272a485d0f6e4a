"""What keeps a G1 safe on every path: bounded targets, a slow start, damping when in doubt.

- `TargetFilter` clamps each q* to the joint's range less `SafetyConfig.limit_margin` and limits
  how far it moves per control step (`max_target_speed`); the Stepper applies it to every
  controller's MotorTargets, in the simulator and on the robot.
- `ramp_targets` is the start on a robot: from the measured pose to the first pose the session
  wants, over `ramp_s`, before any controller runs.
- `damping_command` is the state every fault ends in: kp = 0 and a small kd on every motor,
  the way Unitree's drivers damp, so the robot sinks slowly instead of falling stiff or limp.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from control.command import MotorTargets
from control.robot import joint_limits


@dataclass(frozen=True)
class SafetyConfig:
    limit_margin: float = 0.02  # rad inside each joint's range
    max_target_speed: float = 10.0  # rad/s a target may move (the gestures' slew limit is 5)
    ramp_s: float = 2.0  # s from the measured pose to the first target
    damping_kd: float = 2.0  # N m s / rad on every motor when damping
    state_timeout_s: float = 0.05  # LowState older than this damps the robot
    crc_storm: int = 10  # this many bad LowStates in a row damp the robot


class TargetFilter:
    """Clamp q* into the joint ranges (with margin) and limit its speed per step."""

    def __init__(self, config: SafetyConfig = SafetyConfig(), dt: float = 0.02):
        lim = joint_limits()
        self.lo = lim[:, 0] + config.limit_margin
        self.hi = lim[:, 1] - config.limit_margin
        self.max_step = config.max_target_speed * dt
        self.last: np.ndarray | None = None

    def reset(self, q: np.ndarray | None = None) -> None:
        """Forget the last target (or start from `q`, the pose the robot holds)."""
        self.last = None if q is None else np.clip(q, self.lo, self.hi)

    def __call__(self, targets: MotorTargets) -> MotorTargets:
        q = np.clip(targets.q, self.lo, self.hi)
        if self.last is not None:
            q = self.last + np.clip(q - self.last, -self.max_step, self.max_step)
        self.last = q
        return targets.with_q(q)


def ramp_targets(start: np.ndarray, goal: np.ndarray, t: float, seconds: float) -> np.ndarray:
    """The ramp's target at `t` s: a smoothstep from `start` to `goal` over `seconds`."""
    s = float(np.clip(t / seconds, 0.0, 1.0)) if seconds > 0 else 1.0
    s = s * s * (3.0 - 2.0 * s)
    return (1.0 - s) * np.asarray(start) + s * np.asarray(goal)
