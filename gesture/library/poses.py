"""Partial G1 poses for authoring gestures: joint name -> angle, joints left out stay at home.

`arm` names one arm's angles in the left arm's sign convention for either side, `arms` both
arms mirrored, `waist` the waist; `mirror` swaps left and right, `blend` interpolates two
poses. The empty pose `HOME` is the home pose itself.
"""

from __future__ import annotations

from control.joints import (
    G1_JOINTS,
    JOINT_INDEX,
    MIRROR_INDEX,
    MIRROR_SIGN,
    flips_in_mirror,
    home_pose,
)

Pose = dict[str, float]
HOME: Pose = {}
ARM_PARTS = ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow",
             "wrist_roll", "wrist_pitch", "wrist_yaw")  # fmt: skip
_HOME = home_pose()


def arm(side: str, pitch: float | None = None, roll: float | None = None,
        yaw: float | None = None, elbow: float | None = None, wroll: float | None = None,
        wpitch: float | None = None, wyaw: float | None = None) -> Pose:  # fmt: skip
    """One arm's joint angles, given in the left arm's sign convention for either side.

    pitch < 0 raises the arm forward, roll > 0 opens it sideways, yaw > 0 turns the forearm
    outward, elbow 0 is a right angle (larger straightens, home 1.28, 1.57 straight), wroll > 0
    turns the palm down (pronation) from the handshake orientation (palm facing in, thumb up),
    wpitch > 0 bends the hand away from the thumb, wyaw > 0 bends it back (extension).
    """
    if side not in ("left", "right"):
        raise ValueError(f"side must be left or right, got {side!r}")
    values = (pitch, roll, yaw, elbow, wroll, wpitch, wyaw)
    out = {}
    for part, value in zip(ARM_PARTS, values):
        if value is None:
            continue
        sign = -1.0 if (side == "right" and flips_in_mirror(part)) else 1.0
        out[f"{side}_{part}"] = sign * value
    return out


def arms(**angles: float) -> Pose:
    """Both arms in the same (mirrored) pose."""
    return {**arm("left", **angles), **arm("right", **angles)}


def waist(yaw: float = 0.0, roll: float = 0.0, pitch: float = 0.0) -> Pose:
    """Waist angles: yaw > 0 turns the chest to the robot's left, roll > 0 leans it to the right,
    pitch > 0 bows forward."""
    return {"waist_yaw": yaw, "waist_roll": roll, "waist_pitch": pitch}


def mirror(pose: Pose) -> Pose:
    """The same pose with left and right swapped, rolls and yaws reversed (control.joints)."""
    return {G1_JOINTS[MIRROR_INDEX[JOINT_INDEX[name]]]: MIRROR_SIGN[JOINT_INDEX[name]] * value
            for name, value in pose.items()}  # fmt: skip


def blend(a: Pose, b: Pose, s: float) -> Pose:
    """A pose a fraction s of the way from a to b (joints missing in one keep the home value)."""
    names = set(a) | set(b)
    home = {n: float(_HOME[JOINT_INDEX[n]]) for n in names}
    return {n: (1 - s) * a.get(n, home[n]) + s * b.get(n, home[n]) for n in names}
