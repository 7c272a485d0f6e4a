"""Hand targets for authoring: arm angles that put a G1 hand at a point in the torso frame.

`HandTarget` says where a hand should be (palm centre or fingertips, optionally which way the
palm faces and the fingers point); `HandIK.solve` finds the arm's joint angles by bounded least
squares on the G1's forward kinematics, keeping the arm clear of the body and the other arm on
the collision model the library validates with, and inside its joint ranges.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.optimize import least_squares

from control.clearance import SelfCollisionChecker
from control.joints import HOME_PELVIS_HEIGHT, JOINT_INDEX, home_pose
from gesture.library.poses import ARM_PARTS, Pose

IK_LIMIT_MARGIN = 0.07  # keep IK solutions a little inside the 5 % validation margin


@dataclass(frozen=True)
class HandTarget:
    """Where one hand should be, in the torso frame (x forward, y left, z up; metres).

    point: the palm centre (or the fingertips with tips=True) relative to the torso link origin,
    which sits about 4 cm above the waist joint (the chest surface is at x ~0.085, z 0.1-0.25;
    the face at x ~0.06, z 0.33-0.45; shoulders at y +-0.10, z 0.25).
    palm / fingers: directions the palm faces and the fingers point (optional).
    """

    point: tuple[float, float, float]
    palm: tuple[float, float, float] | None = None
    fingers: tuple[float, float, float] | None = None
    tips: bool = False
    clearance: float = 0.025  # m kept between this arm and the body (and the other arm)


_PALM_POINT = np.array([0.09, 0.0, 0.0])  # palm centre in the wrist-yaw link frame
_TIP_POINT = np.array([0.165, 0.0, 0.0])


class HandIK:
    """Arm joint angles that put a hand at a HandTarget: bounded least squares on the G1's FK.

    The arm keeps `clearance` from the torso, head, pelvis, thighs and the other arm (measured
    with MuJoCo's geom distances on the collision model the library validates with), stays
    IK_LIMIT_MARGIN inside its joint ranges, and is pulled weakly toward a seed posture so the
    7-DoF redundancy resolves to a natural elbow.
    """

    def __init__(self) -> None:
        self.checker = SelfCollisionChecker()
        self.model, self.data = self.checker.model, self.checker.data
        self.index = self.checker.index
        lim = self.index.joint_limits
        span = lim[:, 1] - lim[:, 0]
        self.lo = lim[:, 0] + IK_LIMIT_MARGIN * span
        self.hi = lim[:, 1] - IK_LIMIT_MARGIN * span
        m = self.model
        body_of = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b): b for b in range(m.nbody)}
        self.torso = body_of["torso_link"]
        self.hand = {s: body_of[f"{s}_wrist_yaw_link"] for s in ("left", "right")}
        collidable = [g for g in range(m.ngeom) if m.geom_contype[g] or m.geom_conaffinity[g]]
        links = ("elbow_link", "wrist_roll_link", "wrist_pitch_link", "wrist_yaw_link")
        self.arm_geoms = {
            s: [g for g in collidable if m.geom_bodyid[g] in {body_of[f"{s}_{k}"] for k in links}]
            for s in ("left", "right")
        }
        core = {body_of[n] for n in ("pelvis", "torso_link", "left_hip_roll_link",
                                     "right_hip_roll_link", "left_hip_yaw_link",
                                     "right_hip_yaw_link")}  # fmt: skip
        self.body_geoms = [g for g in collidable if m.geom_bodyid[g] in core]
        self.misses: list[tuple[str, HandTarget, float]] = []  # (side, target, distance m)

    def _set(self, q: np.ndarray) -> None:
        d = self.data
        d.qpos[:] = 0.0
        d.qpos[:3] = [0.0, 0.0, HOME_PELVIS_HEIGHT]
        d.qpos[3] = 1.0
        d.qpos[self.index.qpos_adr] = q
        mujoco.mj_kinematics(self.model, d)

    def torso_frame(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self._set(q)
        return self.data.xpos[self.torso].copy(), self.data.xmat[self.torso].reshape(3, 3).copy()

    def clearance(self, side: str, limit: float = 0.1) -> float:
        """Smallest distance (m) from this arm to the body and the other arm, at the set pose."""
        other = self.arm_geoms["left" if side == "right" else "right"]
        best = limit
        for g in self.arm_geoms[side]:
            for h in self.body_geoms + other:
                best = min(best, mujoco.mj_geomDistance(self.model, self.data, g, h, limit, None))
        return best

    def solve(self, side: str, target: HandTarget, base: Pose, seed: Pose | None = None) -> Pose:
        """The arm angles of `side` (a Pose) reaching `target` with the rest of `base` fixed."""
        q0 = home_pose()
        for name, value in {**base, **(seed or {})}.items():
            q0[JOINT_INDEX[name]] = value
        ids = [JOINT_INDEX[f"{side}_{p}"] for p in ARM_PARTS]
        origin, rot = self.torso_frame(q0)
        want = origin + rot @ np.asarray(target.point, dtype=float)
        palm_sign = -1.0 if side == "left" else 1.0  # the palm faces -y (left) / +y (right)
        point = _TIP_POINT if target.tips else _PALM_POINT
        directions = []
        if target.palm is not None:
            directions.append((1, palm_sign, _unit(rot @ np.asarray(target.palm, float))))
        if target.fingers is not None:
            directions.append((0, 1.0, _unit(rot @ np.asarray(target.fingers, float))))
        seed_q = np.clip(q0[ids], self.lo[ids], self.hi[ids])

        def residual(x: np.ndarray) -> np.ndarray:
            q = q0.copy()
            q[ids] = x
            self._set(q)
            hand_rot = self.data.xmat[self.hand[side]].reshape(3, 3)
            p = self.data.xpos[self.hand[side]] + hand_rot @ point
            res = [(p - want) / 0.004]
            for axis, sign, direction in directions:
                res.append((sign * hand_rot[:, axis] - direction) / 0.12)
            res.append((x - seed_q) * 0.4)
            gap = self.clearance(side, target.clearance + 0.02)
            res.append(np.array([max(0.0, target.clearance - gap) / 0.0005]))
            return np.concatenate(res)

        fit = least_squares(residual, seed_q, bounds=(self.lo[ids], self.hi[ids]),
                            diff_step=1e-4, max_nfev=400)  # fmt: skip
        q = q0.copy()
        q[ids] = fit.x
        self._set(q)
        hand_rot = self.data.xmat[self.hand[side]].reshape(3, 3)
        miss = float(np.linalg.norm(self.data.xpos[self.hand[side]] + hand_rot @ point - want))
        self.misses.append((side, target, miss))
        return {f"{side}_{p}": float(v) for p, v in zip(ARM_PARTS, fit.x)}


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)
