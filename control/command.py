"""What a controller asks of the G1's motors: per joint q*, dq*, tau_ff under the PD gains.

Each motor driver applies tau = kp (q* - q) + kd (dq* - dq) + tau_ff, clipped to its effort
limit: Unitree's MotorCmd_ law. The simulator's position servos apply kp (ctrl - q) - kd dq,
the same law with everything folded into one target, ctrl = q* + (kd dq* + tau_ff) / kp
(`servo_targets`). The DDS bridge sends the parts as they are, the feed-forward in `tau`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class MotorTargets:
    """(29,) arrays in G1_JOINTS order."""

    q: np.ndarray
    dq: np.ndarray
    tau: np.ndarray

    def servo_targets(self, kp: np.ndarray, kd: np.ndarray) -> np.ndarray:
        """The simulator's folded target with the same force law."""
        return self.q + (kd * self.dq + self.tau) / kp

    def with_q(self, q: np.ndarray) -> MotorTargets:
        return MotorTargets(np.asarray(q, dtype=np.float64), self.dq, self.tau)
