"""Making an imported clip robot-ready, to the standard the built-in library is authored to.

A retargeted performer may reach past the G1's joint ranges or pass a hand through its body.
`make_robot_ready` corrects both without adding a jerk:

- joint limits: every joint is kept `LIMIT_MARGIN` of its range inside each end by a soft limit,
  identity in the middle of the range and a tanh knee of width `knee` towards the bound, so the
  corrected curve has a continuous slope where it meets the original (a hard clip would add a
  kink and a velocity step at every crossing);
- self-collision: the forearms and hands are kept `hand_clearance_m` off the body and each other
  by control.clearance.HandClearance (the same guard the synthesizer applies), then the soft
  limit once more, since rolling a shoulder out can push it towards its bound.

What was changed is returned with the clip (`ReadyReport`), so an import can report it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from control.clearance import ClearanceConfig, HandClearance
from control.joints import G1_JOINTS
from control.motion import G1Motion
from control.robot import joint_limits
from gesture.library.validation import LIMIT_MARGIN


@dataclass(frozen=True)
class ReadyConfig:
    margin: float = LIMIT_MARGIN  # fraction of each joint range kept clear at both ends
    knee: float = 0.15  # fraction of the range over which the soft limit bends
    hand_clearance_m: float = 0.02


@dataclass(frozen=True)
class ReadyReport:
    limited_joints: tuple[str, ...]  # joints the soft limit changed by more than 1 mrad
    max_limit_change_rad: float
    max_clearance_change_rad: float


def soft_limit(q: np.ndarray, lo: np.ndarray, hi: np.ndarray, knee: np.ndarray) -> np.ndarray:
    """Values strictly inside (lo, hi): unchanged below `knee` of a bound, tanh-bent within it."""
    out = np.array(q, dtype=float, copy=True)
    top, bottom = hi - knee, lo + knee
    over = out > top
    out[over] = (top + knee * np.tanh((out - top) / knee))[over]
    under = out < bottom
    out[under] = (bottom - knee * np.tanh((bottom - out) / knee))[under]
    return out


class RobotReady:
    """Loads the clearance guard once; `__call__` makes one clip robot-ready."""

    def __init__(self, config: ReadyConfig = ReadyConfig()):
        self.config = config
        limits = joint_limits()
        span = limits[:, 1] - limits[:, 0]
        self.lo = limits[:, 0] + config.margin * span
        self.hi = limits[:, 1] - config.margin * span
        self.knee = np.maximum(config.knee * span, 1e-3)
        self.clearance = HandClearance(ClearanceConfig(margin=config.hand_clearance_m))

    def __call__(self, motion: G1Motion) -> tuple[G1Motion, ReadyReport]:
        q0 = motion.joint_pos
        q1 = soft_limit(q0, self.lo, self.hi, self.knee)
        q2 = self.clearance.clear(q1)
        q3 = soft_limit(q2, self.lo, self.hi, self.knee)
        change = np.abs(q1 - q0).max(axis=0)  # per joint
        report = ReadyReport(
            limited_joints=tuple(j for j, c in zip(G1_JOINTS, change) if c > 1e-3),
            max_limit_change_rad=round(float(change.max(initial=0.0)), 4),
            max_clearance_change_rad=round(float(np.abs(q3 - q1).max(initial=0.0)), 4),
        )  # fmt: skip
        ready = G1Motion(motion.fps, motion.root_pos.copy(), motion.root_quat.copy(), q3,
                         source=motion.source)  # fmt: skip
        return ready, report
