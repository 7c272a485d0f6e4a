"""The G1 side of retargeting: the IK model, its key bodies and its T-pose geometry.

`ik_robot(upper_body)` builds (once per process and mode) a light MuJoCo model of the G1 for the
IK: geoms only where self-collision or the soles need them, no actuators; in upper-body mode the
pelvis is welded at the home stance and the leg joints are baked at `home_pose()`, leaving the
waist and arms (17 joints). With it come the key bodies the IK drives (`KeyBody`: which human
role, which task costs per stage), and the robot's canonical T-pose (shoulder roll +-90 deg,
elbows straight): body frames and the least-squares pivots of its non-spherical joint groups,
which the targets are built from. `joint_limits()` gives the full model's joint ranges.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import mujoco
import numpy as np

from control.joints import G1_JOINTS, HOME_PELVIS_HEIGHT, LEG_JOINTS, home_pose
from control.motion.rotations import quat_to_matrix
from control.robot import RobotConfig, build_spec
from gesture.mocap.geometry import unit


@dataclass(frozen=True)
class KeyBody:
    """A G1 body driven by a human role, with its task costs in each IK stage.

    Costs are per metre (position) and per radian (orientation). `twist_axis` is the body's
    local axis along its limb: its orientation cost is dropped when the clip cannot tell the
    limb's twist (see `HumanMotion.twist_known` in gesture.mocap.skeleton).
    """

    body: str
    role: str
    stage1: tuple[float, float]  # (position, orientation) cost
    stage2: tuple[float, float]
    twist_axis: int | None = None
    side: str = ""


def key_bodies(upper_body: bool) -> tuple[KeyBody, ...]:
    # GMR's split: stage 1 orientations + hands/feet positions, stage 2 everything. A 6-DoF
    # leg is fixed by its foot pose, so knees need no task; the arm's seventh DoF (elbow
    # swivel) is pinned by the upper-arm and forearm orientations and a weak elbow position.
    keys = [
        KeyBody("pelvis", "hips", (0.0, 10.0), (10.0, 10.0)),
        KeyBody("torso_link", "chest", (0.0, 5.0), (0.0, 5.0)),
    ]
    for side, s in (("left", "l"), ("right", "r")):
        keys += [
            KeyBody(f"{side}_ankle_roll_link", f"{s}_foot", (10.0, 3.0), (10.0, 3.0)),
            KeyBody(f"{side}_wrist_yaw_link", f"{s}_hand", (10.0, 1.0), (10.0, 1.0), 0, s),
            KeyBody(f"{side}_shoulder_yaw_link", f"{s}_upper_arm", (0.0, 0.0), (0.0, 3.0), 2, s),
            KeyBody(f"{side}_elbow_link", f"{s}_forearm", (0.0, 0.0), (2.0, 3.0), 0, s),
        ]
    if upper_body:
        keys = [k for k in keys if k.body != "pelvis" and "ankle" not in k.body]
    return tuple(keys)


HANDS = ("left_wrist_yaw_link", "right_wrist_yaw_link")
FEET = ("left_ankle_roll_link", "right_ankle_roll_link")
ARM_COLLIDERS = ("elbow_link", "wrist_roll_link", "wrist_pitch_link", "wrist_yaw_link")
BODY_COLLIDERS = ("pelvis", "torso_link", "left_hip_roll_link", "right_hip_roll_link",
                  "left_hip_yaw_link", "right_hip_yaw_link")  # fmt: skip


def tpose_angles() -> np.ndarray:
    """G1 joint angles (29,) of the canonical T-pose: arms sideways, elbows straight."""
    q = np.zeros(len(G1_JOINTS))
    q[G1_JOINTS.index("left_shoulder_roll")] = math.pi / 2
    q[G1_JOINTS.index("right_shoulder_roll")] = -math.pi / 2
    q[G1_JOINTS.index("left_elbow")] = math.pi / 2
    q[G1_JOINTS.index("right_elbow")] = math.pi / 2
    return q


def strip_for_ik(spec: mujoco.MjSpec) -> None:
    """Keep only geoms that take part in self-collision or mark the soles; no actuators."""
    for key in list(spec.keys):  # keyframes would not match the changed model
        spec.delete(key)
    for act in list(spec.actuators):
        spec.delete(act)
    for geom in list(spec.geoms):
        body = geom.parent.name if geom.parent is not None else "world"
        if body == "world" or (geom.contype == 0 and geom.conaffinity == 0):
            spec.delete(geom)


def fix_legs(spec: mujoco.MjSpec) -> None:
    """Weld the pelvis at the home stance and bake the leg joints at home_pose()."""
    home = home_pose()
    pelvis = spec.body("pelvis")
    for joint in list(spec.joints):
        if joint.type == mujoco.mjtJoint.mjJNT_FREE:
            spec.delete(joint)
    pelvis.pos = np.array([0.0, 0.0, HOME_PELVIS_HEIGHT])
    pelvis.quat = np.array([1.0, 0.0, 0.0, 0.0])
    for j in LEG_JOINTS:
        joint = spec.joint(f"{G1_JOINTS[j]}_joint")
        body = joint.parent
        axis = unit(np.asarray(joint.axis, dtype=np.float64))
        qa = np.concatenate([[math.cos(home[j] / 2)], math.sin(home[j] / 2) * axis])
        # Rotation about the joint anchor p (body frame): pos += R_body (p - Ra p)
        rb = np.zeros(9)
        mujoco.mju_quat2Mat(rb, np.asarray(body.quat, dtype=np.float64))
        ra = quat_to_matrix(qa)
        p = np.asarray(joint.pos, dtype=np.float64)
        body.pos = np.asarray(body.pos) + rb.reshape(3, 3) @ (p - ra @ p)
        out = np.zeros(4)
        mujoco.mju_mulQuat(out, np.asarray(body.quat, dtype=np.float64), qa)
        body.quat = out
        spec.delete(joint)


@dataclass
class IKRobot:
    """One compiled IK model and what the retargeter needs to know about it."""

    model: mujoco.MjModel
    upper_body: bool
    keys: tuple[KeyBody, ...]
    key_ids: np.ndarray
    qpos_adr: np.ndarray  # (29,) -1 where the joint is not in this model
    dof_names: list[str]
    sole_geoms: tuple[np.ndarray, np.ndarray]  # per foot
    sole_radius: float
    # T-pose geometry with the pelvis at the origin, upright
    points: dict[str, np.ndarray]
    key_rest_rot: np.ndarray  # (K,3,3)
    leg_length: float
    arm_geoms: tuple[list[int], list[int]]
    body_geoms: list[int]


def hinge_pivot(data: mujoco.MjData, joints: list[int]) -> np.ndarray:
    """The point closest (least squares) to the axes of a group of hinge joints.

    The G1's shoulders, hips and wrists are not spherical (their axes miss each other by 1-5
    cm); the chain of targets turns about this point so that it stays reachable.
    """
    a_sum = np.zeros((3, 3))
    b_sum = np.zeros(3)
    for j in joints:
        axis = unit(data.xaxis[j])
        proj = np.eye(3) - np.outer(axis, axis)
        a_sum += proj
        b_sum += proj @ data.xanchor[j]
    return np.linalg.lstsq(a_sum, b_sum, rcond=None)[0]


def tpose_geometry(model: mujoco.MjModel, adr: np.ndarray, free: bool):
    """Body frames and joint pivots of the G1 in the T-pose, pelvis at the origin."""
    data = mujoco.MjData(model)
    q = tpose_angles()
    if free:
        data.qpos[:7] = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
    for i, a in enumerate(adr):
        if a >= 0:
            data.qpos[a] = q[i]
    mujoco.mj_kinematics(model, data)
    origin = data.xpos[model.body("pelvis").id].copy()
    data.xpos[:] -= origin
    data.xanchor[:] -= origin

    def body(name: str) -> np.ndarray:
        return data.xpos[model.body(name).id].copy()

    def joints(*names: str) -> list[int]:
        # legs are welded in the upper-body model: fall back to the body frames there
        return [model.joint(n).id for n in names
                if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) >= 0]  # fmt: skip

    def pivot(fallback: str, *names: str) -> np.ndarray:
        ids = joints(*names)
        return hinge_pivot(data, ids) if len(ids) >= 2 else body(fallback)

    pts = {
        "pelvis": body("pelvis"),
        "torso": body("torso_link"),
        "waist": pivot("torso_link", "waist_yaw_joint", "waist_roll_joint", "waist_pitch_joint"),
    }
    for side in ("left", "right"):
        pts[f"{side}_hip"] = pivot(f"{side}_hip_roll_link", *(f"{side}_hip_{a}_joint"
                                   for a in ("pitch", "roll", "yaw")))  # fmt: skip
        pts[f"{side}_knee"] = body(f"{side}_knee_link")
        pts[f"{side}_ankle"] = pivot(f"{side}_ankle_roll_link", f"{side}_ankle_pitch_joint",
                                     f"{side}_ankle_roll_joint")  # fmt: skip
        pts[f"{side}_foot"] = body(f"{side}_ankle_roll_link")
        pts[f"{side}_shoulder"] = pivot(f"{side}_shoulder_roll_link", *(
            f"{side}_shoulder_{a}_joint" for a in ("pitch", "roll", "yaw")))  # fmt: skip
        pts[f"{side}_elbow"] = body(f"{side}_elbow_link")
        pts[f"{side}_wrist"] = pivot(f"{side}_wrist_pitch_link", *(
            f"{side}_wrist_{a}_joint" for a in ("roll", "pitch", "yaw")))  # fmt: skip
        pts[f"{side}_hand"] = body(f"{side}_wrist_yaw_link")
    return data, pts


@functools.lru_cache(maxsize=2)
def ik_robot(upper_body: bool) -> IKRobot:
    """The IK model (cached per process): light, geoms only where self-collision needs them."""
    spec = build_spec(RobotConfig(self_collision=True, floor=False))
    strip_for_ik(spec)
    if upper_body:
        fix_legs(spec)
    model = spec.compile()
    adr = np.full(len(G1_JOINTS), -1)
    for i, name in enumerate(G1_JOINTS):
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"{name}_joint")
        if jid >= 0:
            adr[i] = model.jnt_qposadr[jid]
    keys = key_bodies(upper_body)
    key_ids = np.array([model.body(k.body).id for k in keys])
    data, pts = tpose_geometry(model, adr, free=not upper_body)
    key_rest = np.stack([data.xmat[i].reshape(3, 3) for i in key_ids])
    soles = []
    radius = 0.0
    for foot in FEET:
        bid = model.body(foot).id
        ids = [g for g in range(model.ngeom) if model.geom_bodyid[g] == bid
               and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE]  # fmt: skip
        soles.append(np.array(ids, dtype=int))
        radius = max([radius] + [float(model.geom_size[g, 0]) for g in ids])
    full_pts = pts if not upper_body else ik_robot(False).points
    leg = float(np.mean([
        np.linalg.norm(full_pts[f"{s}_knee"] - full_pts[f"{s}_hip"])
        + np.linalg.norm(full_pts[f"{s}_ankle"] - full_pts[f"{s}_knee"])
        for s in ("left", "right")]))  # fmt: skip

    def geoms_of(bodies) -> list[int]:
        ids = {model.body(b).id for b in bodies}
        return [g for g in range(model.ngeom) if model.geom_bodyid[g] in ids
                and (model.geom_contype[g] or model.geom_conaffinity[g])
                and model.geom_type[g] != mujoco.mjtGeom.mjGEOM_SPHERE]  # fmt: skip

    arm_l = geoms_of([f"left_{b}" for b in ARM_COLLIDERS])
    arm_r = geoms_of([f"right_{b}" for b in ARM_COLLIDERS])
    return IKRobot(
        model=model,
        upper_body=upper_body,
        keys=keys,
        key_ids=key_ids,
        qpos_adr=adr,
        dof_names=[f"{n}_joint" for i, n in enumerate(G1_JOINTS) if adr[i] >= 0],
        sole_geoms=(soles[0], soles[1]),
        sole_radius=radius,
        points=pts,
        key_rest_rot=key_rest,
        leg_length=leg,
        arm_geoms=(arm_l, arm_r),
        body_geoms=geoms_of(BODY_COLLIDERS),
    )


@functools.lru_cache(maxsize=1)
def joint_limits() -> np.ndarray:
    """(29,2) joint ranges of the full-body model, in G1_JOINTS order."""
    model = ik_robot(False).model
    return np.array([model.jnt_range[model.joint(f"{n}_joint").id] for n in G1_JOINTS])
