"""The rest stance of a bootstrap take: breathing, weight shifts and waist drift.

`rest_stance` gives joint offsets from the home pose and the pelvis positions of a speaker
standing at rest: breathing (chest and arms, a few mrad, rate drifting around 15/min), slow
weight shifts and small waist turns and leans. A weight shift tilts the legs as a
parallelogram (both hip rolls +theta, both ankle rolls -theta); `WeightShift` moves the pelvis
by forward kinematics of the G1 so the feet stay planted. Every random choice comes from the
generator passed in, in a fixed order.
"""

from __future__ import annotations

import numpy as np

from control.joints import G1_JOINTS, HOME_PELVIS_HEIGHT, JOINT_INDEX, NUM_JOINTS, home_pose
from control.motion import REFERENCE_FPS
from gesture.corpus.tracks import drift_keyframes, keyframe_track


def _breath_gains() -> np.ndarray:
    g = np.zeros(NUM_JOINTS)
    g[JOINT_INDEX["waist_pitch"]] = -0.006
    for side, sign in (("left", 1.0), ("right", -1.0)):
        g[JOINT_INDEX[f"{side}_shoulder_roll"]] = sign * 0.008
        g[JOINT_INDEX[f"{side}_shoulder_pitch"]] = -0.01
        g[JOINT_INDEX[f"{side}_elbow"]] = -0.012
    return g


# rad per unit of breath (amplitude about 1): how far each joint moves with a breath.
BREATH_GAINS = _breath_gains()
BREATH_RATE_HZ = (0.2, 0.3)  # a speaker's resting rate, drawn per take


class WeightShift:
    """Pelvis displacement (y, z) for a leg tilt theta (both hip rolls +theta, ankle rolls
    -theta) that keeps the feet where they stand, by forward kinematics of the G1."""

    GRID = np.linspace(-0.06, 0.06, 25)

    def __init__(self, model=None):
        import mujoco

        from control.robot import FOOT_BODIES, load_model

        model = model if model is not None else load_model()
        data = mujoco.MjData(model)
        jid = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"{n}_joint")
               for n in G1_JOINTS]  # fmt: skip
        adr = np.array([model.jnt_qposadr[j] for j in jid])
        feet = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in FOOT_BODIES]
        shifts = []
        for theta in self.GRID:
            q = home_pose()
            for side in ("left", "right"):
                q[JOINT_INDEX[f"{side}_hip_roll"]] += theta
                q[JOINT_INDEX[f"{side}_ankle_roll"]] -= theta
            data.qpos[:] = 0.0
            data.qpos[:3] = (0.0, 0.0, HOME_PELVIS_HEIGHT)
            data.qpos[3] = 1.0
            data.qpos[adr] = q
            mujoco.mj_kinematics(model, data)
            shifts.append(np.mean([data.xpos[f] for f in feet], axis=0))
        shifts = np.array(shifts)
        self.foot = shifts - shifts[len(self.GRID) // 2]

    def root_offset(self, theta: np.ndarray) -> np.ndarray:
        """(T,3) pelvis offset that cancels the feet's motion for leg tilts theta (T,)."""
        return -np.stack([np.interp(theta, self.GRID, self.foot[:, k]) for k in range(3)], axis=1)


def rest_stance(rng: np.random.Generator, shift: WeightShift,
                t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Joint offsets (T,29) and root positions (T,3) of the rest stance at times `t`."""
    n, duration = len(t), float(t[-1]) if len(t) else 0.0
    off = np.zeros((n, NUM_JOINTS))
    # Breathing: rate drifting around 0.25 Hz, amplitude swelling slowly.
    f0 = rng.uniform(*BREATH_RATE_HZ)
    rate = f0 * (1.0 + 0.12 * np.sin(2 * np.pi * t / rng.uniform(15, 30) + rng.uniform(0, 6.3)))
    phase = 2 * np.pi * np.cumsum(rate) / REFERENCE_FPS + rng.uniform(0, 6.3)
    amp = rng.uniform(0.7, 1.3) * (1.0 + 0.2 * np.sin(2 * np.pi * t / rng.uniform(10, 20)))
    breath = amp * np.sin(phase)
    off += breath[:, None] * BREATH_GAINS[None]

    # Weight shifts: the legs tilt as a parallelogram, the pelvis follows sideways.
    def next_theta(prev: float) -> float:
        side = -np.sign(prev) if prev and rng.uniform() < 0.8 else rng.choice([-1.0, 1.0])
        return float(side * rng.uniform(0.008, 0.03))

    kt, kv = drift_keyframes(rng, duration, (3.0, 9.0), (0.8, 1.6), next_theta)
    theta = keyframe_track(np.array(kt), np.array(kv)[:, None], t)[:, 0]
    for side in ("left", "right"):
        off[:, JOINT_INDEX[f"{side}_hip_roll"]] += theta
        off[:, JOINT_INDEX[f"{side}_ankle_roll"]] -= theta
    root = np.tile([0.0, 0.0, HOME_PELVIS_HEIGHT], (n, 1)) + shift.root_offset(theta)
    # Waist drift: small turns and leans that come and go.
    for joint, lo, hi in (("waist_yaw", -0.05, 0.05), ("waist_roll", -0.015, 0.015),
                          ("waist_pitch", -0.01, 0.03)):  # fmt: skip
        kt, kv = drift_keyframes(rng, duration, (2.0, 6.0), (1.0, 2.0),
                                 lambda _p, lo=lo, hi=hi: rng.uniform(lo, hi))  # fmt: skip
        off[:, JOINT_INDEX[joint]] += keyframe_track(np.array(kt), np.array(kv)[:, None], t)[:, 0]
    return off, root

