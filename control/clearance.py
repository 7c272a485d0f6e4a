"""References that pass through the robot's own body: finding them, and keeping hands clear.

The simulated G1 collides with itself (forearms and hands against the torso, pelvis, thighs
and each other; control.robot), so a reference that puts a hand inside the hip or the other
hand cannot be tracked as given: the arm's servo pushes against the body. On held-out random
gesture 100039 the left wrist reaches the hip 33 mm deep at 3.2 s and both controllers fall
within 1-2 s of it; in synthesized speech the wrists can pass through each other.

`self_contact` reports the deepest such interpenetration of a motion. `HandClearance` moves an
arm out of the way: where its forearm or hand comes within `margin` of the body or the other
arm, the shoulder rolls out by the missing distance over the arm's lever. The correction is a
continuous function of the pose (zero wherever the arms are clear), so a motion stays smooth
and a streamed motion can be cleared piece by piece.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from control.joints import HOME_PELVIS_HEIGHT, JOINT_INDEX, NUM_JOINTS
from control.robot import RobotIndex, load_model, robot_contacts


@dataclass(frozen=True)
class SelfContact:
    """The deepest a reference drives one of the robot's bodies into another (floor aside)."""

    depth: float  # m
    bodies: tuple[str, str]
    time: float  # s into the clip


def self_contact(motion, model: mujoco.MjModel | None = None,
                 min_depth: float = 0.005) -> SelfContact | None:  # fmt: skip
    """Where a G1Motion's poses interpenetrate the robot's own collision geometry by more
    than `min_depth` (None if nowhere); kinematics only."""
    model = model if model is not None else load_model()
    idx = RobotIndex.of(model)
    d = mujoco.MjData(model)
    best: SelfContact | None = None
    for k in range(motion.num_frames):
        d.qpos[:3], d.qpos[3:7] = motion.root_pos[k], motion.root_quat[k]
        d.qpos[idx.qpos_adr] = motion.joint_pos[k]
        mujoco.mj_kinematics(model, d)
        mujoco.mj_collision(model, d)
        for a, b, depth in robot_contacts(model, d):
            if depth > max(min_depth, best.depth if best else 0.0):
                best = SelfContact(round(depth, 4), (a, b), round(k / motion.fps, 2))
    return best


_SIDES = ("left", "right")
# Shoulder roll that moves each arm away from the body: + on the left, - on the right.
_ROLL = {s: (JOINT_INDEX[f"{s}_shoulder_roll"], sign) for s, sign in zip(_SIDES, (1, -1))}


@dataclass(frozen=True)
class ClearanceConfig:
    margin: float = 0.02  # m kept between a forearm or hand and the body or the other arm
    lever: float = 0.3  # m, shoulder to the forearm's contact point (a shorter guess overshoots)
    iterations: int = 3  # at most; a fixed count keeps the correction continuous in the pose


class HandClearance:
    """Keeps a standing robot's forearms and hands `margin` away from its body and each other
    by rolling the shoulders out (see the module docstring)."""

    def __init__(self, config: ClearanceConfig = ClearanceConfig()):
        self.config = config
        self.model = m = load_model()  # a copy of the compiled robot (compiling takes 1 s)
        m.geom_contype[m.geom_bodyid == 0] = 0  # the robot's own contacts only: no floor
        m.geom_conaffinity[m.geom_bodyid == 0] = 0
        self.index = RobotIndex.of(m)
        self.data = mujoco.MjData(m)
        sides = [self._side(b) for b in range(m.nbody)]
        # Per geom: 0 left arm, 1 right arm, -1 neither (an index into _SIDES).
        self._geom_side = np.array([_SIDES.index(sides[b]) if sides[b] else -1
                                    for b in m.geom_bodyid])  # fmt: skip
        # Contacts are reported up to `margin` apart: a margin on the arm geoms does that.
        arm_geoms = np.flatnonzero((self._geom_side >= 0) & (m.geom_contype > 0))
        m.geom_margin[arm_geoms] = config.margin
        m.geom_gap[arm_geoms] = 0.0

    def _side(self, body: int) -> str | None:
        """Which arm a body belongs to (walking up to the shoulder), or None."""
        m = self.model
        while body > 0:
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, body)
            for side in _SIDES:
                if name == f"{side}_shoulder_pitch_link":
                    return side
            body = int(m.body_parentid[body])
        return None

    def shortfall(self, joint_pos: np.ndarray) -> dict[str, float]:
        """How far (m) each arm is inside the margin at one pose (0 where it is clear)."""
        m, d, cfg = self.model, self.data, self.config
        d.qpos[:3] = (0.0, 0.0, HOME_PELVIS_HEIGHT)
        d.qpos[3:7] = (1.0, 0.0, 0.0, 0.0)
        d.qpos[self.index.qpos_adr] = joint_pos
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        out = dict.fromkeys(_SIDES, 0.0)
        if d.ncon == 0:
            return out
        missing = cfg.margin - d.contact.dist  # arrays over the active contacts
        for geoms in (d.contact.geom1, d.contact.geom2):
            side = self._geom_side[geoms]
            for k, name in enumerate(_SIDES):
                hit = missing[side == k]
                if hit.size:
                    out[name] = max(out[name], float(hit.max()))
        return out

    def clear(self, joint_pos: np.ndarray) -> np.ndarray:
        """(T, 29) joint positions with the shoulders rolled out where an arm is too close."""
        q = np.array(joint_pos, dtype=float, copy=True)
        if q.ndim != 2 or q.shape[1] != NUM_JOINTS:
            raise ValueError(f"joint positions must be (T, {NUM_JOINTS}), got {q.shape}")
        for row in q:
            for _ in range(self.config.iterations):
                short = self.shortfall(row)
                if not any(short.values()):
                    break
                for side, (j, sign) in _ROLL.items():
                    row[j] += sign * short[side] / self.config.lever
        return q
