"""Joint-space keyframe animation with minimum-jerk timing.

A gesture authored for the G1 is a list of keyframes, each a time and the joint angles that differ
from the home pose; between keyframes every joint follows a minimum-jerk (quintic) profile, so
velocity and acceleration are zero at each keyframe and the motion has no velocity jumps.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from control.joints import HOME_PELVIS_HEIGHT, JOINT_INDEX, home_pose, joint_ids
from control.motion.g1motion import REFERENCE_FPS, G1Motion


@dataclass(frozen=True)
class Keyframe:
    """Joint angles at time `t` (s); joints not named keep the home pose."""

    t: float
    joints: dict[str, float] = field(default_factory=dict)

    def pose(self) -> np.ndarray:
        q = home_pose()
        joint_ids(*self.joints)  # clear error on a misspelt joint
        for name, value in self.joints.items():
            q[JOINT_INDEX[name]] = value
        return q


def minimum_jerk(s: np.ndarray) -> np.ndarray:
    """Quintic blend 10s^3 - 15s^4 + 6s^5 on s in [0, 1]."""
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s * s)


def animate(keyframes: list[Keyframe], fps: float = REFERENCE_FPS, name: str = "") -> G1Motion:
    """Sample a keyframe list into a G1Motion with the pelvis fixed at the home height."""
    if len(keyframes) < 2:
        raise ValueError("an animation needs at least two keyframes")
    times = np.array([k.t for k in keyframes])
    if np.any(np.diff(times) <= 0):
        raise ValueError(f"keyframe times must increase: {times.tolist()}")
    poses = np.stack([k.pose() for k in keyframes])
    t = times[0] + np.arange(int(round((times[-1] - times[0]) * fps)) + 1) / fps
    seg = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    s = minimum_jerk((t - times[seg]) / (times[seg + 1] - times[seg]))[:, None]
    joint_pos = poses[seg] * (1.0 - s) + poses[seg + 1] * s
    n = len(t)
    root = np.tile([0.0, 0.0, HOME_PELVIS_HEIGHT], (n, 1))
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    return G1Motion(fps, root, quat, joint_pos, source=name)


def demo_wave() -> G1Motion:
    """The bundled replay motion: a greeting wave with the right arm, then a two-arm open gesture.

    Authored by hand for g1talk (no dataset involved); 6 s, starts and ends at home.
    """
    raise_arm = {"right_shoulder_pitch": -1.2, "right_shoulder_roll": -0.6,
                 "right_elbow": 0.5, "right_shoulder_yaw": 0.3}  # fmt: skip
    wave_out = {**raise_arm, "right_elbow": 0.25, "right_wrist_roll": -0.3}
    wave_in = {**raise_arm, "right_elbow": 0.85, "right_wrist_roll": 0.3}
    open_arms = {"left_shoulder_pitch": -0.3, "left_shoulder_roll": 0.55, "left_elbow": 0.6,
                 "right_shoulder_pitch": -0.3, "right_shoulder_roll": -0.55, "right_elbow": 0.6,
                 "left_wrist_roll": -0.5, "right_wrist_roll": 0.5, "waist_pitch": 0.05}  # fmt: skip
    frames = [
        Keyframe(0.0),
        Keyframe(0.4),
        Keyframe(1.2, raise_arm),
        Keyframe(1.55, wave_out),
        Keyframe(1.9, wave_in),
        Keyframe(2.25, wave_out),
        Keyframe(2.6, wave_in),
        Keyframe(3.3),
        Keyframe(4.1, open_arms),
        Keyframe(4.8, open_arms),
        Keyframe(5.6),
        Keyframe(6.0),
    ]
    return animate(frames, name="demo_wave")


BUNDLED_MOTION = Path(__file__).parent / "data" / "demo_wave.npz"


def write_bundled_motion() -> Path:
    """Regenerate the shipped demo motion file (run once when the gesture changes)."""
    return demo_wave().save(BUNDLED_MOTION)


if __name__ == "__main__":
    print(write_bundled_motion())
