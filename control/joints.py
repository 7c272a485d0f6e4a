"""The G1's 29 joints, their order, gains and home pose: the one place these are written down.

Everything in g1talk indexes joints in `G1_JOINTS` order (the menagerie model's order and the
paper's tables). Gains are the two published sets (Any2Track / OpenTrack and BeyondMimic / mjlab).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np

G1_JOINTS: tuple[str, ...] = (
    "left_hip_pitch", "left_hip_roll", "left_hip_yaw", "left_knee",
    "left_ankle_pitch", "left_ankle_roll",
    "right_hip_pitch", "right_hip_roll", "right_hip_yaw", "right_knee",
    "right_ankle_pitch", "right_ankle_roll",
    "waist_yaw", "waist_roll", "waist_pitch",
    "left_shoulder_pitch", "left_shoulder_roll", "left_shoulder_yaw", "left_elbow",
    "left_wrist_roll", "left_wrist_pitch", "left_wrist_yaw",
    "right_shoulder_pitch", "right_shoulder_roll", "right_shoulder_yaw", "right_elbow",
    "right_wrist_roll", "right_wrist_pitch", "right_wrist_yaw",
)  # fmt: skip
NUM_JOINTS = len(G1_JOINTS)
JOINT_INDEX = {name: i for i, name in enumerate(G1_JOINTS)}

LEG_JOINTS = tuple(range(0, 12))
WAIST_JOINTS = tuple(range(12, 15))
ARM_JOINTS = tuple(range(15, 29))
LEFT_ARM_JOINTS = tuple(range(15, 22))
RIGHT_ARM_JOINTS = tuple(range(22, 29))


def flips_in_mirror(name: str) -> bool:
    """Whether a joint's angle changes sign in the robot's left-right mirror.

    Mirroring in the sagittal (x-z) plane reverses every rotation about x or z: rolls and
    yaws flip, pitches and knees/elbows keep their sign. The same rule gives the right arm's
    angles from the left arm's convention. `name` is a joint name or a part ("wrist_yaw").
    """
    return name.endswith(("roll", "yaw"))


def _mirror_map() -> tuple[tuple[int, ...], tuple[float, ...]]:
    """Which joint each joint becomes in the mirror (sides swapped), and with which sign."""
    index, sign = [], []
    for name in G1_JOINTS:
        side, _, part = name.partition("_")
        other = {"left": "right", "right": "left"}.get(side)
        index.append(JOINT_INDEX[f"{other}_{part}"] if other else JOINT_INDEX[name])
        sign.append(-1.0 if flips_in_mirror(name) else 1.0)
    return tuple(index), tuple(sign)


MIRROR_INDEX, MIRROR_SIGN = _mirror_map()


def signed_permutation(x, index, sign):
    """x[..., index] * sign for a numpy array or a torch tensor (sign as x's type)."""
    sign = np.asarray(sign) if isinstance(x, np.ndarray) else x.new_tensor(sign)
    return x[..., index] * sign


def mirror_joints(q):
    """(..., 29) per-joint values, numpy or torch -> the left-right mirrored robot's."""
    return signed_permutation(q, list(MIRROR_INDEX), MIRROR_SIGN)


def joint_ids(*names: str) -> list[int]:
    """Indices into G1_JOINTS; raises with the valid names when one is unknown."""
    unknown = [n for n in names if n not in JOINT_INDEX]
    if unknown:
        raise KeyError(f"unknown G1 joint(s) {unknown}; valid: {', '.join(G1_JOINTS)}")
    return [JOINT_INDEX[n] for n in names]


class GainSet(str, Enum):
    """Which published PD gain set the actuators use."""

    ANY2TRACK = "any2track"  # OpenTrack's real-G1 gains (default, the paper's MotionTracker)
    BEYONDMIMIC = "beyondmimic"  # motor-derived: kp = armature*w^2, kd = 2*zeta*armature*w


@dataclass(frozen=True)
class JointGains:
    kp: np.ndarray  # (29,) N*m/rad
    kd: np.ndarray  # (29,) N*m*s/rad
    effort_limit: np.ndarray  # (29,) N*m
    armature: np.ndarray  # (29,) kg*m^2 (reflected rotor inertia)
    velocity_limit: np.ndarray  # (29,) rad/s


# Motor classes: armature, BeyondMimic kp/kd, effort, velocity limit.
_MOTORS = {
    "5020": (0.00361, 14.25, 0.907, 25.0, 37.0),
    "7520-14": (0.01018, 40.18, 2.558, 88.0, 32.0),
    "7520-22": (0.02510, 99.10, 6.309, 139.0, 20.0),
    "4010": (0.00425, 16.78, 1.068, 5.0, 22.0),
    "2x5020": (0.00722, 28.50, 1.814, 50.0, 37.0),
}
_LEG_MOTORS = ("7520-14", "7520-22", "7520-14", "7520-22", "2x5020", "2x5020")
_ARM_MOTORS = ("5020", "5020", "5020", "5020", "5020", "4010", "4010")
_MOTOR_OF_JOINT = _LEG_MOTORS * 2 + ("7520-14", "2x5020", "2x5020") + _ARM_MOTORS * 2

# Any2Track / OpenTrack per-joint gains (what OpenTrack runs the real G1 with).
_A2T_LEG = ((100, 100, 100, 200, 80, 20), (2, 2, 2, 4, 2, 1), (88, 139, 88, 139, 50, 50))
_A2T_WAIST = ((300, 300, 300), (10, 10, 10), (88, 50, 50))
_A2T_ARM = ((90, 60, 20, 60, 20, 20, 20), (2, 2, 1, 1, 1, 1, 1), (25, 25, 25, 25, 25, 5, 5))


def _motor_column(col: int) -> np.ndarray:
    return np.array([_MOTORS[m][col] for m in _MOTOR_OF_JOINT], dtype=np.float64)


def gains(gain_set: GainSet | str = GainSet.ANY2TRACK) -> JointGains:
    """Per-joint gains in G1_JOINTS order for one of the published sets."""
    gain_set = GainSet(gain_set)
    armature = _motor_column(0)
    velocity_limit = _motor_column(4)
    if gain_set is GainSet.BEYONDMIMIC:
        kp, kd, effort = _motor_column(1), _motor_column(2), _motor_column(3)
    else:
        rows = [np.concatenate([_A2T_LEG[i], _A2T_LEG[i], _A2T_WAIST[i], _A2T_ARM[i], _A2T_ARM[i]])
                for i in range(3)]  # fmt: skip
        kp, kd, effort = (r.astype(np.float64) for r in rows)
    return JointGains(kp=kp, kd=kd, effort_limit=effort, armature=armature,
                      velocity_limit=velocity_limit)  # fmt: skip


def home_pose() -> np.ndarray:
    """Joint angles (29,) of a stance that stands under feedback."""
    q = np.zeros(NUM_JOINTS)
    for side, sign in (("left", 1.0), ("right", -1.0)):
        q[JOINT_INDEX[f"{side}_hip_pitch"]] = -0.1
        q[JOINT_INDEX[f"{side}_knee"]] = 0.3
        q[JOINT_INDEX[f"{side}_ankle_pitch"]] = -0.2
        q[JOINT_INDEX[f"{side}_shoulder_pitch"]] = 0.2
        q[JOINT_INDEX[f"{side}_shoulder_roll"]] = 0.2 * sign
        q[JOINT_INDEX[f"{side}_elbow"]] = 1.28
    return q


HOME_PELVIS_HEIGHT = 0.7837  # m, pelvis z of the home pose with feet on the floor
