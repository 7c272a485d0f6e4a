"""BVH files the project writes itself: human skeletons with known motions.

Two skeletons of a 1.70 m performer, both Y-up and in centimetres like the real data sets:
- `seg_spec()`: SeG/MOCCA names (Hips, Chest, Chest2, ..., LeftCollar, LeftShoulder, LeftElbow,
  LeftWrist, 5x3 finger joints, LeftHip, LeftKnee, LeftAnkle, LeftToe), root channels
  `Xposition Yposition Zposition Zrotation Xrotation Yrotation`, others `Zrotation Xrotation
  Yrotation`; every joint frame is the file frame, so the zero pose is the T-pose (palms down).
- `lafan_spec()`: LAFAN1 names (Hips, LeftUpLeg, LeftLeg, LeftFoot, LeftToe, Spine, Spine1,
  Spine2, Neck, Head, LeftShoulder, LeftArm, LeftForeArm, LeftHand), six channels on every joint
  in `Zrotation Yrotation Xrotation` order, facing file +X, and each joint frame turned so its
  bone runs along local +x with an arbitrary twist, as in LAFAN1: its zero pose is not a T-pose,
  which is what defeats retargeting by renaming joints.

Poses are written as *global* rotations in the canonical frame (x forward, y left, z up), each
the rotation of that body from the T-pose; a joint without one keeps its parent's. So
`{"LeftShoulder": rot_x(-90)}` on the SeG skeleton hangs the left arm down at the side, and the
same motion can be written onto either skeleton.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from control.motion.rotations import axis_rotation
from gesture.mocap import Skeleton, pose_to_values, write_bvh

# ----------------------------------------------------------------------------- rotations


def _axis(axis: int, deg: np.ndarray | float) -> np.ndarray:
    return axis_rotation(axis, np.deg2rad(np.asarray(deg, dtype=np.float64)))


def rot_x(deg):
    return _axis(0, deg)


def rot_y(deg):
    return _axis(1, deg)


def rot_z(deg):
    return _axis(2, deg)


def align(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotations taking unit vectors a (...,3) onto b (...,3)."""
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    v = np.cross(a, b)
    c = np.sum(a * b, axis=-1)[..., None, None]
    k = np.zeros(v.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2], k[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    k = k - np.swapaxes(k, -1, -2)
    return np.eye(3) + k + k @ k / (1.0 + np.maximum(c, -1.0 + 1e-9))


# ----------------------------------------------------------------------------- skeletons

_CM = 100.0
# Y-up files facing +Z: file = P @ canonical (x forward, y left, z up).
_P_FACE_Z = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
# Y-up files facing +X (left is -Z).
_P_FACE_X = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


@dataclass(frozen=True)
class SkeletonSpec:
    """A human skeleton: joints (name, parent, canonical T-pose position in metres)."""

    name: str
    joints: tuple[tuple[str, str | None, tuple[float, float, float]], ...]
    roles: dict[str, str]  # role used by the motion helpers -> joint name
    root_channels: tuple[str, ...]
    joint_channels: tuple[str, ...]
    file_from_canonical: np.ndarray = field(default_factory=lambda: _P_FACE_Z)
    units: float = _CM  # file units per metre
    bone_x_frames: bool = False  # LAFAN1-style joint frames


def _side(side: str, sign: float, names: dict[str, str], fingers: bool, parents: dict[str, str]):
    """Arm and leg joints of one side (sign +1 left, -1 right)."""
    y = sign
    out = [
        (names["collar"], parents["arm"], (0.0, 0.02 * y, 1.41)),
        (names["upper_arm"], names["collar"], (0.0, 0.17 * y, 1.41)),
        (names["forearm"], names["upper_arm"], (0.0, 0.46 * y, 1.41)),
        (names["hand"], names["forearm"], (0.0, 0.71 * y, 1.41)),
    ]
    if fingers:
        # thumb forward of the palm, then index..pinky from front to back (palm down)
        bases = [(0.03, 0.74), (0.02, 0.80), (0.0, 0.805), (-0.02, 0.80), (-0.04, 0.79)]
        for f, (x, w) in enumerate(bases):
            parent = names["hand"]
            for k in range(3):
                name = f"{side}Finger{f}{k if k else ''}"  # LeftFinger0, LeftFinger01, ...
                out.append((name, parent, (x, (w + 0.03 * k) * y, 1.41)))
                parent = name
            out.append((f"{parent}_End", parent, (x, (w + 0.085) * y, 1.41)))
    else:
        out.append((f"{names['hand']}_End", names["hand"], (0.0, 0.89 * y, 1.41)))
    legs = [
        (names["thigh"], parents["leg"], (0.0, 0.09 * y, 0.91)),
        (names["shank"], names["thigh"], (0.0, 0.09 * y, 0.49)),
        (names["foot"], names["shank"], (0.0, 0.09 * y, 0.08)),
        (names["toe"], names["foot"], (0.13, 0.09 * y, 0.02)),
        (f"{names['toe']}_End", names["toe"], (0.19, 0.09 * y, 0.02)),
    ]
    return out, legs


def _spec_roles(names_l: dict[str, str], names_r: dict[str, str], extra: dict[str, str]):
    roles = dict(extra)
    for side, names in (("l", names_l), ("r", names_r)):
        for k, v in names.items():
            roles[f"{side}_{k}"] = v
    return roles


def seg_spec() -> SkeletonSpec:
    """SeG/MOCCA-named skeleton, T-pose zero pose, Y-up facing +Z, cm."""

    def names(side: str) -> dict[str, str]:
        return {"collar": f"{side}Collar", "upper_arm": f"{side}Shoulder",
                "forearm": f"{side}Elbow", "hand": f"{side}Wrist", "thigh": f"{side}Hip",
                "shank": f"{side}Knee", "foot": f"{side}Ankle", "toe": f"{side}Toe"}  # fmt: skip

    spine = [
        ("Hips", None, (0.0, 0.0, 0.96)),
        ("Chest", "Hips", (0.0, 0.0, 1.08)),
        ("Chest2", "Chest", (0.0, 0.0, 1.25)),
        ("Neck", "Chest2", (0.0, 0.0, 1.46)),
        ("Head", "Neck", (0.0, 0.0, 1.56)),
        ("Head_End", "Head", (0.0, 0.0, 1.70)),
    ]
    joints = list(spine)
    legs_all = []
    parents = {"arm": "Chest2", "leg": "Hips"}
    for side, sign in (("Left", 1.0), ("Right", -1.0)):
        arm, legs = _side(side, sign, names(side), True, parents)
        joints += arm
        legs_all += legs
    joints += legs_all
    extra = {"hips": "Hips", "spine": "Chest", "chest": "Chest2", "neck": "Neck", "head": "Head"}
    return SkeletonSpec(
        name="seg",
        joints=tuple(joints),
        roles=_spec_roles(names("Left"), names("Right"), extra),
        root_channels=(
            "Xposition",
            "Yposition",
            "Zposition",
            "Zrotation",
            "Xrotation",
            "Yrotation",
        ),
        joint_channels=("Zrotation", "Xrotation", "Yrotation"),
    )


def lafan_spec() -> SkeletonSpec:
    """LAFAN1-named skeleton with bone-along-x joint frames, Y-up facing +X, cm."""

    def names(side: str) -> dict[str, str]:
        return {"collar": f"{side}Shoulder", "upper_arm": f"{side}Arm",
                "forearm": f"{side}ForeArm", "hand": f"{side}Hand", "thigh": f"{side}UpLeg",
                "shank": f"{side}Leg", "foot": f"{side}Foot", "toe": f"{side}Toe"}  # fmt: skip

    joints = [("Hips", None, (0.0, 0.0, 0.96))]
    arms = []
    parents = {"arm": "Spine2", "leg": "Hips"}
    for side, sign in (("Left", 1.0), ("Right", -1.0)):
        arm, legs = _side(side, sign, names(side), False, parents)
        joints += legs  # LAFAN1 lists the legs first
        arms += arm
    joints += [
        ("Spine", "Hips", (0.0, 0.0, 1.05)),
        ("Spine1", "Spine", (0.0, 0.0, 1.15)),
        ("Spine2", "Spine1", (0.0, 0.0, 1.27)),
        ("Neck", "Spine2", (0.0, 0.0, 1.46)),
        ("Head", "Neck", (0.0, 0.0, 1.56)),
        ("Head_End", "Head", (0.0, 0.0, 1.70)),
    ]
    joints += arms
    extra = {"hips": "Hips", "spine": "Spine", "chest": "Spine2", "neck": "Neck", "head": "Head"}
    six = ("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation")
    return SkeletonSpec(
        name="lafan",
        joints=tuple(joints),
        roles=_spec_roles(names("Left"), names("Right"), extra),
        root_channels=six,
        joint_channels=six,
        file_from_canonical=_P_FACE_X,
        bone_x_frames=True,
    )


@dataclass(frozen=True)
class BuiltSkeleton:
    spec: SkeletonSpec
    skeleton: Skeleton
    frames: np.ndarray  # (J,3,3) joint frame in the T-pose: local -> canonical
    tpose: np.ndarray  # (J,3) canonical T-pose positions, metres


def build(spec: SkeletonSpec) -> BuiltSkeleton:
    names = [j[0] for j in spec.joints]
    index = {n: i for i, n in enumerate(names)}
    parents = np.array([index[p] if p is not None else -1 for _, p, _ in spec.joints])
    tpose = np.array([j[2] for j in spec.joints], dtype=np.float64)
    is_end = np.array([n.endswith("_End") for n in names])
    p = spec.file_from_canonical
    frames = np.broadcast_to(p.T, (len(names), 3, 3)).copy()  # file frame
    if spec.bone_x_frames:
        # A rig's limb joints share one frame along the limb (so the zero pose bends nothing
        # relative to it); the twist itself is arbitrary and differs between limbs.
        limb_twist = {}
        for k, role in enumerate(("l_upper_arm", "r_upper_arm", "l_thigh", "r_thigh")):
            limb = ("upper_arm", "forearm", "hand") if "arm" in role else ("thigh", "shank")
            for part in limb:
                limb_twist[spec.roles[role[:2] + part]] = 40.0 + 75.0 * k
        for j in range(len(names)):
            kids = [k for k in range(len(names)) if parents[k] == j]
            if not kids:
                continue
            bone = tpose[kids[0]] - tpose[j]
            if j == 0:
                bone = np.array([0.0, 0.0, 1.0])  # hips: along the spine
            twist = limb_twist.get(names[j], 25.0 + 17.0 * j)
            frames[j] = align(np.array([1.0, 0.0, 0.0]), bone) @ rot_x(twist)
    offsets = np.zeros((len(names), 3))
    for j in range(1, len(names)):
        par = parents[j]
        offsets[j] = frames[par].T @ (tpose[j] - tpose[par]) * spec.units
    channels = []
    for j, n in enumerate(names):
        if is_end[j]:
            channels.append(())
        else:
            channels.append(spec.root_channels if j == 0 else spec.joint_channels)
    skeleton = Skeleton(
        names=tuple(names),
        parents=parents,
        offsets=offsets,
        channels=tuple(channels),
        is_end=is_end,
    )
    return BuiltSkeleton(spec=spec, skeleton=skeleton, frames=frames, tpose=tpose)


# ----------------------------------------------------------------------------- motions


def motion_values(
    built: BuiltSkeleton, root_pos: np.ndarray, rotations: dict[str, np.ndarray]
) -> np.ndarray:
    """Channel values (T,C) for a root path (T,3) m and global canonical rotations per joint.

    rotations maps joint names to (T,3,3) or (3,3) rotations from the T-pose; joints not named
    follow their parent.
    """
    sk = built.skeleton
    t = len(root_pos)
    p = built.spec.file_from_canonical
    nj = sk.num_joints
    glob = np.empty((t, nj, 3, 3))
    for j in range(nj):
        name = sk.names[j]
        if name in rotations:
            glob[:, j] = np.broadcast_to(rotations[name], (t, 3, 3))
        elif j == 0:
            glob[:, j] = np.eye(3)
        else:
            glob[:, j] = glob[:, sk.parents[j]]
    # File-frame joint orientation: P @ A @ F (delta applied to the T-pose frame).
    file_rot = p @ glob @ built.frames
    local = np.empty_like(file_rot)
    local[:, 0] = file_rot[:, 0]
    for j in range(1, nj):
        local[:, j] = np.swapaxes(file_rot[:, sk.parents[j]], -1, -2) @ file_rot[:, j]
    root = (root_pos @ p.T) * built.spec.units
    trans = np.broadcast_to(sk.offsets, (t, nj, 3)).copy()
    trans[:, 0] = root
    return pose_to_values(sk, local, root_pos=root, local_trans=trans)


def write_motion(
    path: str | Path,
    spec: SkeletonSpec,
    root_pos: np.ndarray,
    rotations: dict[str, np.ndarray],
    fps: float = 60.0,
) -> Path:
    built = build(spec)
    values = motion_values(built, root_pos, rotations)
    return write_bvh(path, built.skeleton, values, 1.0 / fps)


def standing_root(frames: int, height: float = 0.96) -> np.ndarray:
    return np.tile([0.0, 0.0, height], (frames, 1))


def arm_rotations(
    spec: SkeletonSpec,
    side: str,
    flexion_deg: np.ndarray | float = 0.0,
    abduction_deg: np.ndarray | float = 0.0,
    elbow_deg: np.ndarray | float = 0.0,
    frames: int = 1,
    internal_deg: np.ndarray | float = 0.0,
) -> dict[str, np.ndarray]:
    """Global rotations of one arm: from hanging at the side, turned inwards about its own
    axis by internal_deg (the bent forearm swings towards the belly), raised forward by
    flexion and sideways by abduction, the elbow bent by elbow_deg (0 = straight)."""
    s = 1.0 if side == "l" else -1.0
    flex = np.broadcast_to(np.asarray(flexion_deg, dtype=float), (frames,))
    abd = np.broadcast_to(np.asarray(abduction_deg, dtype=float), (frames,))
    elb = np.broadcast_to(np.asarray(elbow_deg, dtype=float), (frames,))
    inner = np.broadcast_to(np.asarray(internal_deg, dtype=float), (frames,))
    upper = rot_y(-flex) @ rot_x(s * abd) @ rot_z(-s * inner) @ rot_x(-s * 90.0)
    fore = upper @ rot_z(-s * elb)  # T-pose elbow axis is vertical (palms down)
    r = spec.roles
    return {r[f"{side}_upper_arm"]: upper, r[f"{side}_forearm"]: fore}


def _leg_ik(hip: np.ndarray, ankle: np.ndarray, l1: float, l2: float, forward: np.ndarray):
    """Thigh and shank directions (T,3) reaching ankle from hip with the knee forward."""
    d = ankle - hip
    dist = np.linalg.norm(d, axis=1, keepdims=True)
    dist_c = np.minimum(dist, l1 + l2 - 1e-4)
    u = d / dist
    cos1 = np.clip((l1**2 + dist_c**2 - l2**2) / (2 * l1 * dist_c), -1.0, 1.0)
    n = forward - np.sum(forward * u, axis=1, keepdims=True) * u
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    thigh = cos1 * u + np.sqrt(1 - cos1**2) * n
    knee = hip + l1 * thigh
    shank = ankle - knee
    shank /= np.linalg.norm(shank, axis=1, keepdims=True)
    return thigh, shank


def gesture_clip(spec: SkeletonSpec, seconds: float = 4.0, fps: float = 60.0, seed: int = 0):
    """A synthetic conversational gesture take: weight shifts with planted feet, torso sway,
    head nods, and two-arm beats, holds and an open-arms gesture, with mocap-like noise.

    Returns (root_pos (T,3) m, rotations dict) for write_motion.
    """
    rng = np.random.default_rng(seed)
    n = round(seconds * fps) + 1
    t = np.arange(n) / fps
    r = spec.roles
    built = build(spec)
    tp = {name: built.tpose[i] for i, name in enumerate(built.skeleton.names)}

    def wave(amp, freq, phase=0.0):
        return amp * np.sin(2 * np.pi * freq * t + phase + rng.uniform(0, 2 * np.pi))

    # Slow envelope so gestures come and go like in speech.
    env = 0.5 - 0.5 * np.cos(2 * np.pi * t / max(seconds, 1e-6))
    root = np.stack([wave(0.01, 0.2), wave(0.03, 0.25), 0.96 + wave(0.006, 0.5)], axis=1)
    hips_yaw = wave(6.0, 0.15)
    hips = rot_z(hips_yaw) @ rot_y(wave(2.0, 0.3))
    chest = hips @ rot_z(wave(8.0, 0.3)) @ rot_y(3.0 + wave(4.0, 0.4)) @ rot_x(wave(3.0, 0.2))
    head = chest @ rot_y(wave(10.0, 0.9)) @ rot_z(wave(15.0, 0.25))
    rot: dict[str, np.ndarray] = {r["hips"]: hips, r["chest"]: chest, r["head"]: head}
    for side, s in (("l", 1.0), ("r", -1.0)):
        beat = np.clip(np.sin(2 * np.pi * 1.6 * t + (0.0 if s > 0 else 0.7)), 0, None) ** 2
        flex = 25.0 + 35.0 * env + 12.0 * beat + wave(4.0, 0.7)
        abd = 12.0 + 25.0 * env * (0.5 + 0.5 * np.sin(2 * np.pi * 0.3 * t)) + wave(3.0, 0.5)
        elbow = 55.0 + 30.0 * env + 15.0 * beat + wave(5.0, 0.8)
        arm = arm_rotations(spec, side, flex, abd, elbow, frames=n)
        upper = chest @ np.swapaxes(chest[:1], -1, -2) @ arm[r[f"{side}_upper_arm"]]
        fore = chest @ np.swapaxes(chest[:1], -1, -2) @ arm[r[f"{side}_forearm"]]
        # mocap noise: about 0.3 degrees per frame on the arm segments
        upper = upper @ rot_x(rng.normal(0, 0.3, n)) @ rot_y(rng.normal(0, 0.3, n))
        fore = fore @ rot_y(rng.normal(0, 0.3, n))
        hand = fore @ rot_y(wave(12.0, 0.6)) @ rot_x(s * wave(10.0, 0.4))
        rot[r[f"{side}_upper_arm"]] = upper
        rot[r[f"{side}_forearm"]] = fore
        rot[r[f"{side}_hand"]] = hand
        # Legs: feet planted where they stand at t=0 while the hips shift.
        hip_off = tp[r[f"{side}_thigh"]] - tp[r["hips"]]
        hip = root + np.einsum("tij,j->ti", hips, hip_off)
        ankle0 = tp[r[f"{side}_foot"]] - tp[r["hips"]] + np.array([0.0, 0.0, 0.96])
        ankle = np.tile(ankle0 + np.array([0.0, 0.04 * s, 0.0]), (n, 1))
        l1 = float(np.linalg.norm(tp[r[f"{side}_shank"]] - tp[r[f"{side}_thigh"]]))
        l2 = float(np.linalg.norm(tp[r[f"{side}_foot"]] - tp[r[f"{side}_shank"]]))
        fwd = np.einsum("tij,j->ti", hips, np.array([1.0, 0.0, 0.0]))
        thigh_dir, shank_dir = _leg_ik(hip, ankle, l1, l2, fwd)
        down = np.array([0.0, 0.0, -1.0])
        yaw = rot_z(hips_yaw)
        rot[r[f"{side}_thigh"]] = align(np.einsum("tij,j->ti", yaw, down), thigh_dir) @ yaw
        rot[r[f"{side}_shank"]] = align(np.einsum("tij,j->ti", yaw, down), shank_dir) @ yaw
        rot[r[f"{side}_foot"]] = np.broadcast_to(np.eye(3), (n, 3, 3))
    return root, rot


def renamed(spec: SkeletonSpec, names: dict[str, str], prefix: str = "") -> SkeletonSpec:
    """The same skeleton with joints renamed (names maps old -> new; prefix is prepended to
    every joint, like Mixamo's `mixamorig:`)."""

    def new(n: str | None) -> str | None:
        if n is None:
            return None
        if n.endswith("_End"):
            return new(n[: -len("_End")]) + "_End"
        return prefix + names.get(n, n)

    joints = tuple((new(n), new(p), pos) for n, p, pos in spec.joints)
    roles = {k: new(v) for k, v in spec.roles.items()}
    return SkeletonSpec(**{**spec.__dict__, "joints": joints, "roles": roles})


def walk_clip(spec: SkeletonSpec, seconds: float = 4.0, fps: float = 60.0, speed: float = 0.7):
    """A straight walk along +x: planted stance feet, swinging feet lifted 8 cm, arms swinging
    against the legs, a small vertical bob. Returns (root_pos, rotations) for write_motion."""
    n = round(seconds * fps) + 1
    t = np.arange(n) / fps
    r = spec.roles
    built = build(spec)
    tp = {name: built.tpose[i] for i, name in enumerate(built.skeleton.names)}
    stride = 1.1  # s per full gait cycle (two steps)
    step = speed * stride  # one foot's travel per cycle
    phase = (t / stride) % 1.0
    root = np.stack([speed * t, np.zeros(n), 0.92 + 0.01 * np.cos(4 * np.pi * t / stride)], 1)
    rot: dict[str, np.ndarray] = {}
    for side, s, offset in (("l", 1.0, 0.0), ("r", -1.0, 0.5)):
        ph = (phase + offset) % 1.0
        cycle = np.floor(t / stride + offset)
        swing = ph > 0.6  # 60 % stance, 40 % swing
        u = np.clip((ph - 0.6) / 0.4, 0, 1)
        # stance: the foot stays where it landed, under the hip at mid-stance (phase 0.3 of
        # its cycle); swing: it travels one cycle's distance forward
        x = (cycle - offset + 0.3 + np.where(swing, u * u * (3 - 2 * u), 0.0)) * step
        ankle = np.stack([x, np.full(n, 0.09 * s), 0.08 + 0.08 * np.sin(np.pi * u) * swing], 1)
        hip_off = tp[r[f"{side}_thigh"]] - tp[r["hips"]]
        hip = root + hip_off
        l1 = float(np.linalg.norm(tp[r[f"{side}_shank"]] - tp[r[f"{side}_thigh"]]))
        l2 = float(np.linalg.norm(tp[r[f"{side}_foot"]] - tp[r[f"{side}_shank"]]))
        fwd = np.tile([1.0, 0.0, 0.0], (n, 1))
        thigh_dir, shank_dir = _leg_ik(hip, ankle, l1, l2, fwd)
        down = np.tile([0.0, 0.0, -1.0], (n, 1))
        rot[r[f"{side}_thigh"]] = align(down, thigh_dir)
        rot[r[f"{side}_shank"]] = align(down, shank_dir)
        rot[r[f"{side}_foot"]] = np.broadcast_to(np.eye(3), (n, 3, 3))
        swing_arm = -25.0 * np.sin(2 * np.pi * (ph - 0.3))  # opposite to the same-side leg
        rot.update(
            arm_rotations(
                spec,
                side,
                flexion_deg=swing_arm,
                abduction_deg=8.0,
                elbow_deg=20.0 + 10.0 * np.sin(2 * np.pi * ph),
                frames=n,
            )
        )
    return root, rot


def _smoothstep(u: np.ndarray) -> np.ndarray:
    u = np.clip(u, 0.0, 1.0)
    return u * u * (3 - 2 * u)


def one_sided_crouch_clip(
    spec: SkeletonSpec,
    seconds: float = 4.0,
    fps: float = 60.0,
    knee_deg: float = 172.0,
    side: str = "l",
    stance_half_width: float = 0.2,
    shank_tilt_deg: float = 25.0,
):
    """A standing take with a deep one-sided crouch: both feet stay planted, flat, on a wide
    stance while the pelvis sinks behind one foot until that knee is bent by `knee_deg` (past
    the G1's 165 deg knee range by default), then rises back to standing.

    The bent shank leans forward by at most `shank_tilt_deg` (within the G1's ankle range), so
    the deep bend is reached by sitting back, the hips close to the heel. The crouch takes the
    middle 60 % of the clip (down, hold, up); the rest is quiet standing.
    Returns (root_pos (T,3) m, rotations dict) for write_motion.
    """
    n = round(seconds * fps) + 1
    t = np.arange(n) / fps
    r = spec.roles
    built = build(spec)
    tp = {name: built.tpose[i] for i, name in enumerate(built.skeleton.names)}
    s_bent = 1.0 if side == "l" else -1.0
    l1 = float(np.linalg.norm(tp[r[f"{side}_shank"]] - tp[r[f"{side}_thigh"]]))
    l2 = float(np.linalg.norm(tp[r[f"{side}_foot"]] - tp[r[f"{side}_shank"]]))
    hip_half = abs(float(tp[r["l_thigh"]][1]))
    ankle_z = float(tp[r["l_foot"]][2])
    hip_z0 = float(tp[r["l_thigh"]][2])
    u = t / max(seconds, 1e-9)  # crouch amount: down over 0.2..0.4 of the clip, up over 0.6..0.8
    amount = _smoothstep((u - 0.2) / 0.2) - _smoothstep((u - 0.6) / 0.2)
    flex = np.deg2rad(knee_deg) * amount
    beta = np.minimum(flex / 2, np.deg2rad(shank_tilt_deg))  # shank lean from vertical
    alpha = flex - beta  # thigh from the downward vertical, knee forward
    # bent leg in its sagittal plane: ankle -> knee (forward, up) -> hip (back, up or down)
    back = l2 * np.sin(beta) - l1 * np.sin(alpha)
    up = l2 * np.cos(beta) + l1 * np.cos(alpha)
    lateral = s_bent * (stance_half_width - hip_half) * amount  # pelvis over the bent foot
    side_off = s_bent * stance_half_width - (lateral + s_bent * hip_half)
    height = np.sqrt(np.maximum(up**2 - side_off**2, 1e-6))
    hip_z = np.minimum(ankle_z + height, hip_z0 - 0.005)
    root = np.stack([back, lateral, 0.96 + (hip_z - hip_z0)], axis=1)
    rot: dict[str, np.ndarray] = {}
    down = np.tile([0.0, 0.0, -1.0], (n, 1))
    fwd = np.tile([1.0, 0.0, 0.0], (n, 1))
    for leg, s in (("l", 1.0), ("r", -1.0)):
        hip = root + (tp[r[f"{leg}_thigh"]] - tp[r["hips"]])
        ankle = np.tile([0.0, s * stance_half_width, ankle_z], (n, 1))
        ll1 = float(np.linalg.norm(tp[r[f"{leg}_shank"]] - tp[r[f"{leg}_thigh"]]))
        ll2 = float(np.linalg.norm(tp[r[f"{leg}_foot"]] - tp[r[f"{leg}_shank"]]))
        thigh_dir, shank_dir = _leg_ik(hip, ankle, ll1, ll2, fwd)
        rot[r[f"{leg}_thigh"]] = align(down, thigh_dir)
        rot[r[f"{leg}_shank"]] = align(down, shank_dir)
        rot[r[f"{leg}_foot"]] = np.broadcast_to(np.eye(3), (n, 3, 3))
        rot.update(arm_rotations(spec, leg, flexion_deg=20.0 + 40.0 * amount,
                                 abduction_deg=10.0, elbow_deg=30.0, frames=n))  # fmt: skip
    return root, rot
