"""Key-body targets: where each G1 key body should be, frame by frame, and how it is turned.

Scaling is non-uniform and local: each target point is reached through the G1's own segments
(pelvis->hip->knee->ankle->foot, pelvis->waist->shoulder->elbow->wrist->hand, turning about the
least-squares pivot of each of its non-spherical joint groups) rotated like the human segment,
so every human bone is scaled to the G1's length of that bone. The root translation gets one
uniform scale, G1 leg length / human leg length (steps keep their proportion to the legs); units
cancel, a cm and a m file give the same motion. While a human foot is planted its target is held
in place (`hold_planted_feet`), which removes the drift the G1's other leg proportions would add.
A key body's target orientation is `G(t) @ W_rest^T @ R_robot_tpose` (`HumanMotion.delta` is
`G(t) @ W_rest^T`): the human segment's rotation away from its T-pose applied to the robot body
in its T-pose.

Upper-body mode: the pelvis stays at the home stance height, upright, with the first frame's
heading (`key_body_targets` returns that fixed root pose); legs get no targets.
"""

from __future__ import annotations

import math

import numpy as np

from control.joints import HOME_PELVIS_HEIGHT
from control.motion.rotations import axis_rotation, matrix_to_quat
from gesture.mocap.geometry import rotate
from gesture.mocap.ik_model import FEET, IKRobot
from gesture.mocap.skeleton import HumanMotion, true_runs


def hold_planted_feet(target: np.ndarray, contact: np.ndarray, blend: int = 4) -> np.ndarray:
    """Foot targets (T,3) held in place on the ground plane while the human foot is planted.

    The scaled human's planted foot drifts a little (the G1's thigh:shank ratio and hip width
    differ from the performer's); holding its horizontal position at the mean over the contact
    removes that slide (height is left to the legs: holding it too makes the stance ends
    unreachable). Each hold blends in and out over `blend` frames so the foot never jumps.
    """
    out = target.copy()
    t = len(target)
    for a, b in true_runs(contact):
        anchor = target[a:b, :2].mean(axis=0)
        out[a:b, :2] = anchor
        for k in range(1, blend + 1):  # ease from the free path into the hold and back out
            w = 1.0 - k / (blend + 1)
            if a - k >= 0 and not contact[a - k]:
                out[a - k, :2] = w * anchor + (1 - w) * target[a - k, :2]
            if b - 1 + k < t and not contact[b - 1 + k]:
                out[b - 1 + k, :2] = w * anchor + (1 - w) * target[b - 1 + k, :2]
    return out


def key_body_targets(
    human: HumanMotion, robot: IKRobot
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Key-body target positions (T,K,3), rotations (T,K,3,3) and the fixed root (7,) if any."""
    d = human.delta
    p = robot.points
    t = len(human.hip_center)
    if robot.upper_body:
        fwd = d["hips"][0] @ np.array([1.0, 0.0, 0.0])
        yaw = math.atan2(fwd[1], fwd[0])
        r_pel = np.broadcast_to(axis_rotation(2, np.array(yaw)), (t, 3, 3))
        xy = human.hip_center[0, :2] * robot.leg_length / max(human.leg_length, 1e-9)
        pel = np.broadcast_to(np.array([xy[0], xy[1], HOME_PELVIS_HEIGHT]), (t, 3))
        root = np.concatenate([pel[0], matrix_to_quat(r_pel[0])])
    else:
        s_root = robot.leg_length / max(human.leg_length, 1e-9)
        hip_mid = 0.5 * (p["left_hip"] + p["right_hip"])
        r_pel = d["hips"]
        pel = human.hip_center * s_root + rotate(r_pel, p["pelvis"] - hip_mid)
        root = None
    pts = {"pelvis": pel}
    waist = pel + rotate(r_pel, p["waist"] - p["pelvis"])
    torso = waist + rotate(d["chest"], p["torso"] - p["waist"])
    for side, s in (("left", "l"), ("right", "r")):
        sh = waist + rotate(d["chest"], p[f"{side}_shoulder"] - p["waist"])
        el = sh + rotate(d[f"{s}_upper_arm"], p[f"{side}_elbow"] - p[f"{side}_shoulder"])
        wr = el + rotate(d[f"{s}_forearm"], p[f"{side}_wrist"] - p[f"{side}_elbow"])
        pts[f"{side}_elbow_link"] = el
        pts[f"{side}_wrist_yaw_link"] = wr + rotate(
            d[f"{s}_hand"], p[f"{side}_hand"] - p[f"{side}_wrist"])  # fmt: skip
        if not robot.upper_body:
            hip = pel + rotate(r_pel, p[f"{side}_hip"] - p["pelvis"])
            kn = hip + rotate(d[f"{s}_thigh"], p[f"{side}_knee"] - p[f"{side}_hip"])
            ankle = kn + rotate(d[f"{s}_shank"], p[f"{side}_ankle"] - p[f"{side}_knee"])
            pts[f"{side}_knee_link"] = kn
            pts[f"{side}_ankle_roll_link"] = ankle + rotate(
                human.foot[s], p[f"{side}_foot"] - p[f"{side}_ankle"])  # fmt: skip
    pts["torso_link"] = torso
    if not robot.upper_body:
        for i, side in enumerate(("left", "right")):
            key = f"{side}_ankle_roll_link"
            pts[key] = hold_planted_feet(pts[key], human.contact[:, i])
    pos = np.empty((t, len(robot.keys), 3))
    rot = np.empty((t, len(robot.keys), 3, 3))
    for k, key in enumerate(robot.keys):
        pos[:, k] = pts.get(key.body, 0.0)  # orientation-only keys get no position cost
        if key.body in FEET:
            rot[:, k] = human.foot[key.role[0]] @ robot.key_rest_rot[k]
        elif key.body == "pelvis":
            rot[:, k] = r_pel @ robot.key_rest_rot[k]
        else:
            rot[:, k] = d[key.role] @ robot.key_rest_rot[k]
    return pos, rot, root
