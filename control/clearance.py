"""References that pass through the robot's own body: finding them, and keeping hands clear.

The simulated G1 collides with itself (forearms and hands against the torso, pelvis, thighs
and each other; control.robot), so a reference that puts a hand inside the hip or the other
hand cannot be tracked as given: the arm's servo pushes against the body. On held-out random
gesture 100039 the left wrist reaches the hip 33 mm deep at 3.2 s and both controllers fall
within 1-2 s of it; in synthesized speech the wrists can pass through each other.

`self_contact` reports the deepest such interpenetration of a motion. `HandClearance` moves an
arm out of the way: where its forearm or hand comes within `margin` of the body or the other
arm, the shoulder rolls out by the missing distance over the arm's lever (up to 3 times). The
correction is a continuous function of the pose (zero wherever the arms are clear), so a motion
stays smooth and a streamed motion can be cleared piece by piece. It is approximate: a fixed
lever and 3 steps, and limits applied after it (as the synthesizer's slew limit) can take back
a millimetre or so of the margin.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from control.joints import HOME_PELVIS_HEIGHT, JOINT_INDEX, NUM_JOINTS, home_pose
from control.motion import REFERENCE_FPS, G1Motion
from control.robot import ARM_LINKS, RobotIndex, load_model, robot_contacts


@dataclass(frozen=True)
class SelfContact:
    """The deepest a reference drives one of the robot's bodies into another (floor aside)."""

    depth: float  # m
    bodies: tuple[str, str]
    time: float  # s into the clip


class SelfCollisionChecker:
    """Robot-robot contacts of single poses (kinematics + collision, no dynamics).

    Uses the simulation's robot model (its rubber hands collide too, see control.robot), so
    what passes here also passes in the sim. `margin` (m) also counts near misses closer than
    that.
    """

    def __init__(self, margin: float = 0.0):
        self.model = load_model()  # a copy of the compiled robot (compiling takes 1 s)
        if margin > 0:
            self.model.geom_margin[:] = margin
        self.data = mujoco.MjData(self.model)
        self.index = RobotIndex.of(self.model)

    def collide(self, qpos: np.ndarray) -> mujoco.MjData:
        """Place the robot at one qpos (36,) and find its contacts (in the returned data)."""
        self.data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_collision(self.model, self.data)
        return self.data

    def contacts(self, qpos: np.ndarray) -> list[tuple[str, str, float]]:
        """(body a, body b, penetration depth m; negative: a near miss) at one qpos (36,)."""
        return robot_contacts(self.model, self.collide(qpos))

    def colliding_frames(self, motion) -> tuple[int, set[tuple[str, str]]]:
        """(frames of a G1Motion with any robot-robot contact, the body pairs involved)."""
        frames, pairs = 0, set()
        for qpos in motion.qpos():
            hits = self.contacts(qpos)
            if hits:
                frames += 1
                pairs.update((a, b) for a, b, _ in hits)
        return frames, pairs


def self_contact(motion, checker: SelfCollisionChecker | None = None,
                 min_depth: float = 0.005) -> SelfContact | None:  # fmt: skip
    """Where a G1Motion's poses interpenetrate the robot's own collision geometry by more
    than `min_depth` (None if nowhere)."""
    checker = checker if checker is not None else SelfCollisionChecker()
    best: SelfContact | None = None
    for k, qpos in enumerate(motion.qpos()):
        for a, b, depth in checker.contacts(qpos):
            if depth > max(min_depth, best.depth if best else 0.0):
                best = SelfContact(round(depth, 4), (a, b), round(k / motion.fps, 2))
    return best


_SIDES = ("left", "right")
# Shoulder roll that moves each arm away from the body: + on the left, - on the right.
_ROLL = {s: (JOINT_INDEX[f"{s}_shoulder_roll"], sign) for s, sign in zip(_SIDES, (1, -1))}


def _arm_side(body_name: str) -> int:
    """0 for a link of the left forearm or hand, 1 for the right's, -1 for any other body."""
    return _SIDES.index(body_name.split("_", 1)[0]) if body_name in ARM_LINKS else -1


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
        self.checker = SelfCollisionChecker()
        m = self.checker.model
        m.geom_contype[m.geom_bodyid == 0] = 0  # the robot's own contacts only: no floor
        m.geom_conaffinity[m.geom_bodyid == 0] = 0
        # Per geom: 0 on the left arm's forearm or hand, 1 on the right's, -1 elsewhere.
        body_side = [_arm_side(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b))
                     for b in range(m.nbody)]  # fmt: skip
        self._geom_side = np.asarray(body_side)[m.geom_bodyid]
        # Contacts are reported up to `margin` apart: a margin on the arm geoms does that.
        m.geom_margin[self._geom_side >= 0] = config.margin
        self._qpos = np.concatenate([[0.0, 0.0, HOME_PELVIS_HEIGHT, 1.0, 0.0, 0.0, 0.0],
                                     home_pose()])  # fmt: skip
        # A turn ends at the rest pose, which must stay as it is.
        if any(self.shortfall(home_pose()).values()):
            raise ValueError(f"a clearance of {config.margin} m reaches the rest pose's arms")

    def shortfall(self, joint_pos: np.ndarray) -> dict[str, float]:
        """How far (m) each arm is inside the margin at one pose (0 where it is clear)."""
        self._qpos[7:] = joint_pos
        contact = self.checker.collide(self._qpos).contact  # arrays over the active contacts
        missing = self.config.margin - contact.dist
        out = dict.fromkeys(_SIDES, 0.0)
        for geoms in (contact.geom1, contact.geom2):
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

    def clear_motion(self, motion: G1Motion, fps: float = REFERENCE_FPS) -> G1Motion:
        """`motion` at `fps` (the rate a controller follows it) with the hands cleared."""
        m = motion.resample(fps)
        m.joint_pos = self.clear(m.joint_pos)
        return m
