"""The human side of retargeting: a BVH clip reduced to what the key-body targets need.

`human_motion` runs the skeleton's forward kinematics (only the role joints and their
ancestors), converts it to the world frame (z up, x forward), and measures against a canonical
T-pose that is computed, never hand-tuned (`rest_rotations`): the zero pose with hips and chest
squared up from their left/right children and every limb bone turned by the smallest rotation to
point sideways / down / forward; where the clip bends an elbow or knee, that limb's twist is set
from the measured hinge axis (`hinge_axes`) so it lies as the G1's does. Each role's rotation
away from that T-pose (`HumanMotion.delta`) is what the robot copies, so joint-frame conventions
(LAFAN1's bones along local x, SeG's world-aligned frames) cancel out. An arm whose twist the
clip cannot tell (never bent, and a zero pose unlike the T-pose) is marked `twist_known=False`.

Also here: the unit scale (from the file's units or the performer's stated height), the heading
alignment (start at the origin facing +x), foot orientation targets (flat at the foot's natural
pitch, the median ankle->toe slope of the lower foot; yawed with the human foot; roll is not
copied, the G1's ankle roll has +-15 deg) and foot contacts (`foot_contacts`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from control.motion.rotations import axis_rotation
from gesture.mocap.bvh import (
    BVH,
    UP_CONVERSION,
    Skeleton,
    detect_up_axis,
    forward_kinematics,
    unit_scale,
    with_ancestors,
)
from gesture.mocap.config import RetargetConfig
from gesture.mocap.geometry import align, axis_angle, frame_from, rotate, unit
from gesture.mocap.presets import SkeletonPreset


@dataclass
class HumanMotion:
    """The performer's motion in the world frame, reduced to what the targets need."""

    fps: float
    delta: dict[str, np.ndarray]  # role -> (T,3,3) rotation from the canonical T-pose
    hip_center: np.ndarray  # (T,3) m
    foot: dict[str, np.ndarray]  # l/r -> (T,3,3) robot foot orientation target
    contact: np.ndarray  # (T,2) the human's left/right foot is planted
    leg_length: float  # m
    height: float  # m
    # per side l/r: whether the arm's twist is known (its elbow bends in the clip, or the file's
    # zero pose already holds that arm like the T-pose)
    twist_known: dict[str, bool] = field(default_factory=dict)


def rest_rotations(
    skeleton: Skeleton,
    conv: np.ndarray,
    roles: dict[str, int],
    foot_slope: float,
    hinges: dict[str, np.ndarray],
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Each role joint's world rotation in the canonical T-pose, and the T-pose positions.

    Top-down, starting from the zero pose: hips and chest are squared up (left/right children
    along +y, the spine up); every limb bone is turned by the smallest rotation to its T-pose
    direction, so a limb's twist is inherited from its parent. An upper arm or thigh whose
    elbow / knee hinge axis was measured in the clip (`hinges`) is then twisted about its bone
    so that the hinge lies as the G1's does in its T-pose (elbow axis vertical, knee axis
    lateral): this fixes the limb's twist even when the zero pose is no T-pose (LAFAN1-style
    joint frames).
    """
    nj = skeleton.num_joints
    parents = skeleton.parents
    # Zero pose in world axes: every joint frame is the file frame.
    w = np.broadcast_to(conv, (nj, 3, 3)).copy()
    x = np.zeros((nj, 3))
    for j in range(1, nj):
        x[j] = x[parents[j]] + conv @ skeleton.offsets[j]
    subtree = [[j] for j in range(nj)]
    for j in range(nj - 1, 0, -1):  # depth-first order: children come after parents
        subtree[parents[j]] += subtree[j]
    subtree_idx = [np.array(sorted(set(t))) for t in subtree]

    def turn(j: int, q: np.ndarray) -> None:
        """Rotate joint j's subtree by the world rotation q about the joint."""
        idx = subtree_idx[j]
        w[idx] = q @ w[idx]
        x[idx] = x[j] + (x[idx] - x[j]) @ q.T

    def tip(j: int) -> np.ndarray | None:
        kids = skeleton.children(j)
        return x[kids].mean(axis=0) if kids else None

    r = roles
    up_end = r.get("neck", r.get("head"))
    # Hips: left thigh minus right thigh is +y, towards the chest is +z.
    hip_mid = 0.5 * (x[r["l_thigh"]] + x[r["r_thigh"]])
    frame = frame_from(x[r["l_thigh"]] - x[r["r_thigh"]], x[r["chest"]] - hip_mid)
    turn(r["hips"], frame.T)
    chest_up = x[up_end] - x[r["chest"]] if up_end is not None else x[r["chest"]] - hip_mid
    frame = frame_from(x[r["l_upper_arm"]] - x[r["r_upper_arm"]], chest_up)
    turn(r["chest"], frame.T)
    slope = np.array([math.cos(foot_slope), 0.0, -math.sin(foot_slope)])
    chains = []
    for side, y in (("l", 1.0), ("r", -1.0)):
        lateral = np.array([0.0, y, 0.0])
        chains += [
            (f"{side}_collar", f"{side}_upper_arm", lateral),
            (f"{side}_upper_arm", f"{side}_forearm", lateral),
            (f"{side}_forearm", f"{side}_hand", lateral),
            (f"{side}_hand", None, lateral),
            (f"{side}_thigh", f"{side}_shank", np.array([0.0, 0.0, -1.0])),
            (f"{side}_shank", f"{side}_foot", np.array([0.0, 0.0, -1.0])),
            (f"{side}_foot", f"{side}_toe", slope),
        ]
    for role, child, direction in chains:
        if role not in r:
            continue
        j = r[role]
        end = x[r[child]] if child in r else tip(j)
        if end is None or np.linalg.norm(end - x[j]) < 1e-9:
            continue
        turn(j, align(end - x[j], direction))
        if role in hinges:
            local_axis, want = hinges[role]
            have = w[j] @ local_axis
            have = have - (have @ direction) * direction
            if np.linalg.norm(have) > 1e-6:
                angle = math.atan2(direction @ np.cross(have, want), have @ want)
                turn(j, axis_angle(direction, angle))
    return {role: w[j].copy() for role, j in roles.items()}, x


def foot_slope(pos: np.ndarray, roles: dict[str, int]) -> float:
    """Natural pitch (rad, toe down) of the feet: median slope of the lower foot."""
    if "l_toe" not in roles or "r_toe" not in roles:
        return 0.0
    slopes = []
    heights = []
    for side in ("l", "r"):
        d = pos[:, roles[f"{side}_toe"]] - pos[:, roles[f"{side}_foot"]]
        slopes.append(np.arctan2(-d[:, 2], np.linalg.norm(d[:, :2], axis=1)))
        heights.append(pos[:, roles[f"{side}_toe"], 2])
    lower = np.where(heights[0] <= heights[1], slopes[0], slopes[1])
    return float(np.clip(np.median(lower), 0.0, math.radians(45.0)))


def hinge_axes(pos: np.ndarray, rot: np.ndarray, roles: dict[str, int]) -> dict:
    """Elbow and knee flexion axes in the upper arm's / thigh's local frame, where they bend.

    The normal of the shoulder-elbow-wrist (hip-knee-ankle) plane, averaged in the parent
    segment's frame weighted by the bend (sin of the angle); only limbs bent enough (mean sin
    >= 0.1, consistent direction) are listed, since a straight limb says nothing of its hinge.
    Values: (axis in the joint's local frame, the axis it must have in the canonical T-pose).
    """
    out = {}
    for s in ("l", "r"):
        # palms-down T-pose: elbow flexion swings the forearm forward, so the hinge (upper arm
        # x forearm) is -z on the left and +z on the right; knees flex backwards: +y
        limbs = (("upper_arm", "forearm", "hand", np.array([0.0, 0.0, -1.0 if s == "l" else 1.0])),
                 ("thigh", "shank", "foot", np.array([0.0, 1.0, 0.0])))  # fmt: skip
        for a, b, c, want in limbs:
            ja, jb, jc = roles[f"{s}_{a}"], roles[f"{s}_{b}"], roles[f"{s}_{c}"]
            n = np.cross(unit(pos[:, jb] - pos[:, ja]), unit(pos[:, jc] - pos[:, jb]))
            local = np.einsum("tji,tj->ti", rot[:, ja], n)  # R^T n per frame
            total = local.sum(axis=0)
            strength = np.linalg.norm(total) / len(local)
            consistency = np.linalg.norm(total) / max(np.linalg.norm(local, axis=1).sum(), 1e-12)
            if strength >= 0.1 and consistency >= 0.6:
                out[f"{s}_{a}"] = (total / np.linalg.norm(total), want)
    return out


def foot_contacts(pos: np.ndarray, roles: dict[str, int], fps: float) -> np.ndarray:
    """(T,2) frames where each human foot is planted: near the clip's floor and nearly still.

    pos: world positions in metres. A foot is planted while its lowest point (ankle or toe) is
    within 3 cm of the lowest the feet get in the clip and it moves slower than 0.25 m/s;
    blips shorter than 4 frames are dropped.
    """
    lows, speeds = [], []
    for s in ("l", "r"):
        pts = [roles[f"{s}_foot"]] + ([roles[f"{s}_toe"]] if f"{s}_toe" in roles else [])
        low = pos[:, pts, 2].min(axis=1)
        xy = pos[:, pts, :2].mean(axis=1)
        v = np.zeros(len(xy))
        if len(xy) > 1:
            v[1:] = np.linalg.norm(np.diff(xy, axis=0), axis=1) * fps
            v[0] = v[1]
        lows.append(low)
        speeds.append(v)
    floor = np.percentile(np.minimum(lows[0], lows[1]), 5)
    contact = np.stack([(lo - floor < 0.03) & (v < 0.25) for lo, v in zip(lows, speeds)], 1)
    for i in range(2):
        drop_short(contact[:, i], 4)
    return contact


def true_runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) runs of True."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    return list(zip(edges[::2], edges[1::2]))


def drop_short(mask: np.ndarray, length: int) -> None:
    """Clear, in place, the runs of True shorter than `length` frames."""
    for a, b in true_runs(mask):
        if b - a < length:
            mask[a:b] = False


def human_motion(
    bvh: BVH, roles: dict[str, int], preset: SkeletonPreset, config: RetargetConfig
) -> HumanMotion:
    """The clip's role motion relative to the canonical T-pose, in metres, world frame."""
    sk = bvh.skeleton
    needed = with_ancestors(sk, roles.values())  # fingers and end sites are not needed
    rot, trans = bvh.local_transforms(needed)
    pos_f, rot_f = forward_kinematics(sk, rot, trans, needed)
    up = config.up if config.up != "auto" else preset.up
    if up == "auto":
        top = [roles[k] for k in ("head", "neck", "chest") if k in roles][:1]
        up = detect_up_axis(pos_f, top=top, bottom=[roles["l_foot"], roles["r_foot"]])
    conv = UP_CONVERSION[up]
    pos = pos_f @ conv.T  # file units, world axes
    glob = conv @ rot_f
    slope = foot_slope(pos, roles)
    hinges = hinge_axes(pos_f, rot_f, roles)
    rest, tpose = rest_rotations(sk, conv, roles, slope, hinges)
    twist_known = {}
    for s in ("l", "r"):
        # zero pose = every joint frame equal, so the rest's hips->hand rotation is what the
        # canonical T-pose changed in this arm; small means the zero pose was T-pose-like
        rel = rest["hips"].T @ rest[f"{s}_hand"]
        angle = math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(rel) - 1.0) / 2.0))))
        twist_known[s] = f"{s}_upper_arm" in hinges or angle <= 60.0
    stature = float(tpose[:, 2].max() - tpose[:, 2].min())
    if config.height is not None:
        scale = config.height / max(stature, 1e-9)
    else:
        units = config.units if config.units != "auto" else preset.units
        scale = unit_scale(sk, units)
    pos = pos * scale
    delta = {role: glob[:, j] @ rest[role].T for role, j in roles.items()}
    hip_center = 0.5 * (pos[:, roles["l_thigh"]] + pos[:, roles["r_thigh"]])
    if config.align_heading:
        fwd = delta["hips"][0] @ np.array([1.0, 0.0, 0.0])
        heading = axis_rotation(2, -math.atan2(fwd[1], fwd[0]))
        delta = {role: heading @ r for role, r in delta.items()}
        pos = pos @ heading.T
        hip_center = hip_center @ heading.T
        offset = np.array([hip_center[0, 0], hip_center[0, 1], 0.0])
        pos = pos - offset
        hip_center = hip_center - offset
    contact = foot_contacts(pos, roles, bvh.fps)
    foot = {}
    for side in ("l", "r"):
        if f"{side}_toe" in roles:
            d = pos[:, roles[f"{side}_toe"]] - pos[:, roles[f"{side}_foot"]]
            yaw = np.arctan2(d[:, 1], d[:, 0])
            pitch = np.arctan2(-d[:, 2], np.linalg.norm(d[:, :2], axis=1)) - slope
            foot[side] = axis_rotation(2, yaw) @ axis_rotation(1, pitch)
        else:  # no toe: keep the foot flat under the pelvis heading
            fwd = rotate(delta["hips"], np.array([1.0, 0.0, 0.0]))
            foot[side] = axis_rotation(2, np.arctan2(fwd[:, 1], fwd[:, 0]))
    legs = [np.linalg.norm(sk.offsets[roles[f"{s}_shank"]]) + np.linalg.norm(
        sk.offsets[roles[f"{s}_foot"]]) for s in ("l", "r")]  # fmt: skip
    return HumanMotion(
        fps=bvh.fps,
        delta=delta,
        hip_center=hip_center,
        foot=foot,
        contact=contact,
        leg_length=float(np.mean(legs)) * scale,
        height=stature * scale,
        twist_known=twist_known,
    )
