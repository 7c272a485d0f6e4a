"""Human motion capture (BVH) onto the G1's 29 joints: the GMR method with mink.

Pipeline for one clip (`retarget_bvh`):
1. Skeleton preset: joint names are matched to roles (hips, chest, upper arms, forearms, hands,
   thighs, shanks, feet, toes...) by a built-in preset (SeG/MOCCA, LAFAN1, Mixamo-style for
   BEAT/ZEGGS, CMU) chosen automatically, or by a user TOML file (`load_preset`).
2. Rest-pose alignment, computed, never hand-tuned: the skeleton's zero pose is turned into a
   canonical T-pose (hips and chest squared up from their left/right children, every limb bone
   turned by the smallest rotation to point sideways / down / forward), and where the clip bends
   an elbow or knee, that limb's twist is set from the measured hinge axis so it lies as the
   G1's does. The G1 is put in the same T-pose (shoulder roll +-90 deg, elbows straight). A key
   body's target orientation is then `G(t) @ W_rest^T @ R_robot_tpose`: the human segment's
   rotation away from the T-pose applied to the robot body, so joint-frame conventions (LAFAN1's
   bones along local x, SeG's world-aligned frames) cancel out. An arm whose twist the clip
   cannot tell (never bent, and a zero pose unlike the T-pose) gets no cost on its twist axis.
3. Scaling, non-uniform and local: each target point is reached through the G1's own segments
   (pelvis->hip->knee->ankle->foot, pelvis->waist->shoulder->elbow->wrist->hand, turning about
   the least-squares pivot of each of its non-spherical joint groups) rotated like the human
   segment, i.e. every human bone is scaled to the G1's length of that bone. The root
   translation gets one uniform scale, G1 leg length / human leg length (steps keep their
   proportion to the legs). Units cancel: a cm and a m file give the same motion. While a human
   foot is planted (low and still) its target is held in place, which removes the drift that
   the G1's other leg proportions would add.
4. Two-stage differential IK with mink: a `FrameTask` per key body (a subclass computing the
   same residual faster), `solve_ik` with daqp and damping, joint-range (`ConfigurationLimit`)
   and velocity (`VelocityLimit`, 3*pi rad/s) limits, warm start from the previous frame
   (extrapolated at its velocity); stage 1 orientations + hands/feet positions, stage 2 all key
   bodies. The first frame iterates each stage until its error improves by less than `tol`;
   later frames take `max_iters` steps per stage (1 by default: from the warm start a second
   step changed hand error by 0.07 mm on the test clips and cost half again the time; GMR
   allows up to 10). A frame that ends in self-collision is solved again from the previous
   pose with mink's `CollisionAvoidanceLimit` (arm links vs torso/pelvis/thighs and each other).
5. Per-clip ground correction from the feet (the lowest sole point over the clip, median-
   filtered over 5 frames, touches z=0), optional Gaussian smoothing, quality metrics,
   resampling to `output_fps` (50 by default; the IK runs at the source frame rate and the
   metrics are measured there, jitter at 50 fps).

Upper-body mode (`upper_body=True`) keeps the legs at `home_pose()` and the pelvis at the home
stance height, upright, with the first frame's heading; only the waist and arms are solved, on a
fixed-base model with 17 joints.

Feet: the robot foot target is flat when the human foot is at its natural pitch (the median
ankle->toe slope of the lower foot over the clip), yawed with the human foot; foot roll is not
copied (the G1's ankle roll has +-15 deg).
"""

from __future__ import annotations

import functools
import math
import time
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path

import mink
import mujoco
import numpy as np
from scipy.ndimage import gaussian_filter1d, median_filter

from control.errors import UserError
from control.joints import G1_JOINTS, HOME_PELVIS_HEIGHT, LEG_JOINTS, home_pose
from control.robot import RobotConfig, build_spec
from gesture.mocap.bvh import (
    BVH,
    UNIT_SCALE,
    UP_CONVERSION,
    BVHError,
    Skeleton,
    detect_up_axis,
    forward_kinematics,
    load_bvh,
    matrix_to_quat,
    quat_to_matrix,
    unit_scale,
    with_ancestors,
)
from control.motion import REFERENCE_FPS, G1Motion

try:  # mink's compiled Lie-group ops; without them the plain FrameTask residual is used
    from mink.lie import _lie_ops_c as _lie_native
except ImportError:  # pragma: no cover - depends on the mink build
    _lie_native = None
class RetargetError(UserError, ValueError):
    """A clip or preset that cannot be retargeted; the message says what to pass instead."""


# ----------------------------------------------------------------------------- presets

REQUIRED_ROLES = (
    "hips", "chest",
    "l_upper_arm", "l_forearm", "l_hand", "r_upper_arm", "r_forearm", "r_hand",
    "l_thigh", "l_shank", "l_foot", "r_thigh", "r_shank", "r_foot",
)  # fmt: skip
OPTIONAL_ROLES = ("spine", "neck", "head", "l_collar", "r_collar", "l_toe", "r_toe")
ROLES = REQUIRED_ROLES + OPTIONAL_ROLES


@dataclass(frozen=True)
class SkeletonPreset:
    """Which joint plays which role: role -> candidate joint names (first present wins).

    Names match case-insensitively and ignore a namespace prefix (`mixamorig:Hips` is `Hips`).
    `markers` are names typical of the skeleton family, used to break ties in auto-detection.
    """

    name: str
    joints: dict[str, tuple[str, ...]]
    markers: tuple[str, ...] = ()
    up: str = "auto"
    units: str | float = "auto"


def _sided(left: str, right: str, **roles: str | tuple[str, ...]) -> dict[str, tuple[str, ...]]:
    """Expand `{side}` in role names for both sides."""
    out: dict[str, tuple[str, ...]] = {}
    for role, names in roles.items():
        names = (names,) if isinstance(names, str) else names
        if role.startswith("x_"):
            for prefix, side in (("l_", left), ("r_", right)):
                # {s}: the lower-case side letter of Daz-style names (lShldr, rThigh)
                out[prefix + role[2:]] = tuple(
                    n.format(side=side, s=side[0].lower()) for n in names
                )
        else:
            out[role] = names
    return out


BUILTIN_PRESETS: dict[str, SkeletonPreset] = {
    "seg": SkeletonPreset(
        "seg",
        _sided(
            "Left",
            "Right",
            hips="Hips",
            spine="Chest",
            chest="Chest2",
            neck="Neck",
            head="Head",
            x_collar="{side}Collar",
            x_upper_arm="{side}Shoulder",
            x_forearm="{side}Elbow",
            x_hand="{side}Wrist",
            x_thigh="{side}Hip",
            x_shank="{side}Knee",
            x_foot="{side}Ankle",
            x_toe="{side}Toe",
        ),
        markers=("Chest2", "LeftCollar", "LeftWrist"),
    ),
    "lafan1": SkeletonPreset(
        "lafan1",
        _sided(
            "Left",
            "Right",
            hips="Hips",
            spine="Spine",
            chest="Spine2",
            neck="Neck",
            head="Head",
            x_collar="{side}Shoulder",
            x_upper_arm="{side}Arm",
            x_forearm="{side}ForeArm",
            x_hand="{side}Hand",
            x_thigh="{side}UpLeg",
            x_shank="{side}Leg",
            x_foot="{side}Foot",
            x_toe="{side}Toe",
        ),
        markers=("LeftToe",),
    ),
    "mixamo": SkeletonPreset(
        "mixamo",
        _sided(
            "Left",
            "Right",
            hips="Hips",
            spine="Spine",
            chest=("Spine3", "Spine2"),
            neck="Neck",
            head="Head",
            x_collar="{side}Shoulder",
            x_upper_arm="{side}Arm",
            x_forearm="{side}ForeArm",
            x_hand="{side}Hand",
            x_thigh="{side}UpLeg",
            x_shank="{side}Leg",
            x_foot="{side}Foot",
            x_toe="{side}ToeBase",
        ),
        markers=("LeftToeBase", "Spine3", "LeftHandThumb1"),
    ),
    "cmu": SkeletonPreset(
        "cmu",
        _sided(
            "Left",
            "Right",
            hips=("Hips", "hip"),
            spine=("LowerBack", "abdomen"),
            chest=("Spine1", "chest"),
            neck=("Neck", "neck"),
            head=("Head", "head"),
            x_collar=("{side}Shoulder", "{s}Collar"),
            x_upper_arm=("{side}Arm", "{s}Shldr"),
            x_forearm=("{side}ForeArm", "{s}ForeArm"),
            x_hand=("{side}Hand", "{s}Hand"),
            x_thigh=("{side}UpLeg", "{s}Thigh"),
            x_shank=("{side}Leg", "{s}Shin"),
            x_foot=("{side}Foot", "{s}Foot"),
            x_toe=("{side}ToeBase",),
        ),
        markers=("LHipJoint", "LowerBack", "lShldr", "abdomen"),
    ),
}


def _norm(name: str) -> str:
    return name.rsplit(":", 1)[-1].strip().lower()


def load_preset(path: str | Path) -> SkeletonPreset:
    """A user preset from TOML: `[joints]` role = "JointName" (or a list), optional name/up/units.

    Example::

        name = "my_rig"
        up = "y"            # y, z or auto
        units = "cm"        # m, cm, mm, auto or metres per unit
        [joints]
        hips = "pelvis"
        chest = "spine_03"
        l_upper_arm = "upperarm_l"
        ...
    """
    path = Path(path)
    if not path.is_file():
        raise RetargetError(f"preset file not found: {path}")
    try:
        data = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise RetargetError(f"{path}: not valid TOML ({exc})") from None
    joints = data.get("joints")
    if not isinstance(joints, dict) or not joints:
        raise RetargetError(f"{path}: needs a [joints] table mapping roles to joint names")
    unknown = [k for k in joints if k not in ROLES]
    if unknown:
        raise RetargetError(f"{path}: unknown role(s) {unknown}; roles are {', '.join(ROLES)}")
    missing = [r for r in REQUIRED_ROLES if r not in joints]
    if missing:
        raise RetargetError(f"{path}: [joints] lacks the required role(s) {', '.join(missing)}")
    parsed: dict[str, tuple[str, ...]] = {}
    for role, value in joints.items():
        names = (value,) if isinstance(value, str) else value
        if not isinstance(names, (list, tuple)) or not all(isinstance(n, str) for n in names):
            raise RetargetError(f"{path}: joints.{role} must be a joint name or a list of names")
        parsed[role] = tuple(names)
    up = data.get("up", "auto")
    if up not in ("auto", "y", "z"):
        raise RetargetError(f"{path}: up must be auto, y or z, got {up!r}")
    units = data.get("units", "auto")
    if not (units == "auto" or units in UNIT_SCALE or isinstance(units, (int, float))):
        raise RetargetError(f"{path}: units must be auto, m, cm, mm or a number, got {units!r}")
    return SkeletonPreset(str(data.get("name", path.stem)), parsed, up=up, units=units)


def resolve_roles(skeleton: Skeleton, preset: SkeletonPreset) -> tuple[dict[str, int], list[str]]:
    """(role -> joint index, required roles not found) for a skeleton under a preset."""
    index = {_norm(n): i for i, n in enumerate(skeleton.names) if not skeleton.is_end[i]}
    found: dict[str, int] = {}
    for role, names in preset.joints.items():
        for name in names:
            if _norm(name) in index:
                found[role] = index[_norm(name)]
                break
    missing = [r for r in REQUIRED_ROLES if r not in found]
    return found, missing


def detect_preset(skeleton: Skeleton, source: str = "") -> tuple[SkeletonPreset, dict[str, int]]:
    """The built-in preset that names the most of this skeleton's joints."""
    names = {_norm(n) for n in skeleton.names}
    best = None
    report = []
    for preset in BUILTIN_PRESETS.values():
        roles, missing = resolve_roles(skeleton, preset)
        if missing:
            report.append(f"{preset.name} lacks {', '.join(missing[:4])}")
            continue
        score = len(roles) + 2 * sum(_norm(m) in names for m in preset.markers)
        if best is None or score > best[0]:
            best = (score, preset, roles)
    if best is None:
        where = f"{source}: " if source else ""
        raise RetargetError(
            f"{where}cannot tell which skeleton this is ({'; '.join(report)}); pass --preset with "
            f"one of {', '.join(BUILTIN_PRESETS)} or a TOML file mapping roles to joint names"
        )
    return best[1], best[2]


def get_preset(preset: str | SkeletonPreset | None, skeleton: Skeleton, source: str = ""):
    """(preset, roles) from a name, a TOML path, a preset object, or None (auto-detect)."""
    if preset is None:
        return detect_preset(skeleton, source)
    if isinstance(preset, str):
        if preset in BUILTIN_PRESETS:
            preset = BUILTIN_PRESETS[preset]
        elif preset.endswith(".toml") or Path(preset).is_file():
            preset = load_preset(preset)
        else:
            raise RetargetError(
                f"unknown preset {preset!r}: use one of {', '.join(BUILTIN_PRESETS)} or a .toml file"
            )
    roles, missing = resolve_roles(skeleton, preset)
    if missing:
        wanted = ", ".join(f"{r}={'/'.join(preset.joints.get(r, ('?',)))}" for r in missing[:4])
        raise RetargetError(
            f"{source}: preset {preset.name} needs joints not in the file: {wanted}"
        )
    return preset, roles


# ----------------------------------------------------------------------------- small geometry


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def _align(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotation (3,3) taking direction a onto direction b."""
    a, b = _unit(a), _unit(b)
    c = float(a @ b)
    if c < -1.0 + 1e-8:  # opposite: half turn about any axis normal to a
        axis = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(axis) < 1e-6:
            axis = np.cross(a, [0.0, 1.0, 0.0])
        axis = _unit(axis)
        return 2.0 * np.outer(axis, axis) - np.eye(3)
    v = np.cross(a, b)
    k = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + k + k @ k / (1.0 + c)


def _frame_from(left: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Rotation whose columns are (forward, left, up), left exact, up orthogonalized."""
    y = _unit(left)
    z = _unit(up - (up @ y) * y)
    return np.stack([np.cross(y, z), y, z], axis=1)


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * (k @ k)


def _rot_z(angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    m = np.zeros(np.shape(angle) + (3, 3))
    m[..., 0, 0], m[..., 0, 1], m[..., 1, 0], m[..., 1, 1] = c, -s, s, c
    m[..., 2, 2] = 1.0
    return m


def _rot_y(angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    m = np.zeros(np.shape(angle) + (3, 3))
    m[..., 0, 0], m[..., 0, 2], m[..., 2, 0], m[..., 2, 2] = c, s, -s, c
    m[..., 1, 1] = 1.0
    return m


def _apply(r: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors: r (...,3,3) @ v (...,3)."""
    return np.einsum("...ij,...j->...i", r, v)


# ----------------------------------------------------------------------------- robot side


@dataclass(frozen=True)
class KeyBody:
    """A G1 body driven by a human role, with its task costs in each IK stage.

    Costs are per metre (position) and per radian (orientation). `twist_axis` is the body's
    local axis along its limb: its orientation cost is dropped when the clip cannot tell the
    limb's twist (see `_Human.twist_known`).
    """

    body: str
    role: str
    stage1: tuple[float, float]  # (position, orientation) cost
    stage2: tuple[float, float]
    twist_axis: int | None = None
    side: str = ""


def _key_bodies(upper_body: bool) -> tuple[KeyBody, ...]:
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


_HANDS = ("left_wrist_yaw_link", "right_wrist_yaw_link")
_FEET = ("left_ankle_roll_link", "right_ankle_roll_link")
_ARM_COLLIDERS = ("elbow_link", "wrist_roll_link", "wrist_pitch_link", "wrist_yaw_link")
_BODY_COLLIDERS = ("pelvis", "torso_link", "left_hip_roll_link", "right_hip_roll_link",
                   "left_hip_yaw_link", "right_hip_yaw_link")  # fmt: skip


def _tpose() -> np.ndarray:
    """G1 joint angles (29,) of the canonical T-pose: arms sideways, elbows straight."""
    q = np.zeros(len(G1_JOINTS))
    q[G1_JOINTS.index("left_shoulder_roll")] = math.pi / 2
    q[G1_JOINTS.index("right_shoulder_roll")] = -math.pi / 2
    q[G1_JOINTS.index("left_elbow")] = math.pi / 2
    q[G1_JOINTS.index("right_elbow")] = math.pi / 2
    return q


def _strip_for_ik(spec: mujoco.MjSpec) -> None:
    """Keep only geoms that take part in self-collision or mark the soles; no actuators."""
    for key in list(spec.keys):  # keyframes would not match the changed model
        spec.delete(key)
    for act in list(spec.actuators):
        spec.delete(act)
    for geom in list(spec.geoms):
        body = geom.parent.name if geom.parent is not None else "world"
        if body == "world" or (geom.contype == 0 and geom.conaffinity == 0):
            spec.delete(geom)


def _fix_legs(spec: mujoco.MjSpec) -> None:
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
        axis = _unit(np.asarray(joint.axis, dtype=np.float64))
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
class _Robot:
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


def _pivot(data: mujoco.MjData, joints: list[int]) -> np.ndarray:
    """The point closest (least squares) to the axes of a group of hinge joints.

    The G1's shoulders, hips and wrists are not spherical (their axes miss each other by 1-5
    cm); the chain of targets turns about this point so that it stays reachable.
    """
    a_sum = np.zeros((3, 3))
    b_sum = np.zeros(3)
    for j in joints:
        axis = _unit(data.xaxis[j])
        proj = np.eye(3) - np.outer(axis, axis)
        a_sum += proj
        b_sum += proj @ data.xanchor[j]
    return np.linalg.lstsq(a_sum, b_sum, rcond=None)[0]


def _tpose_geometry(model: mujoco.MjModel, adr: np.ndarray, free: bool):
    """Body frames and joint pivots of the G1 in the T-pose, pelvis at the origin."""
    data = mujoco.MjData(model)
    q = _tpose()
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
        return _pivot(data, ids) if len(ids) >= 2 else body(fallback)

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
def _robot(upper_body: bool) -> _Robot:
    """The IK model (cached per process): light, geoms only where self-collision needs them."""
    spec = build_spec(RobotConfig(self_collision=True, floor=False))
    _strip_for_ik(spec)
    if upper_body:
        _fix_legs(spec)
    model = spec.compile()
    adr = np.full(len(G1_JOINTS), -1)
    for i, name in enumerate(G1_JOINTS):
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"{name}_joint")
        if jid >= 0:
            adr[i] = model.jnt_qposadr[jid]
    keys = _key_bodies(upper_body)
    key_ids = np.array([model.body(k.body).id for k in keys])
    data, pts = _tpose_geometry(model, adr, free=not upper_body)
    key_rest = np.stack([data.xmat[i].reshape(3, 3) for i in key_ids])
    soles = []
    radius = 0.0
    for foot in _FEET:
        bid = model.body(foot).id
        ids = [g for g in range(model.ngeom) if model.geom_bodyid[g] == bid
               and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE]  # fmt: skip
        soles.append(np.array(ids, dtype=int))
        radius = max([radius] + [float(model.geom_size[g, 0]) for g in ids])
    full_pts = pts if not upper_body else _robot(False).points
    leg = float(np.mean([
        np.linalg.norm(full_pts[f"{s}_knee"] - full_pts[f"{s}_hip"])
        + np.linalg.norm(full_pts[f"{s}_ankle"] - full_pts[f"{s}_knee"])
        for s in ("left", "right")]))  # fmt: skip

    def geoms_of(bodies) -> list[int]:
        ids = {model.body(b).id for b in bodies}
        return [g for g in range(model.ngeom) if model.geom_bodyid[g] in ids
                and (model.geom_contype[g] or model.geom_conaffinity[g])
                and model.geom_type[g] != mujoco.mjtGeom.mjGEOM_SPHERE]  # fmt: skip

    arm_l = geoms_of([f"left_{b}" for b in _ARM_COLLIDERS])
    arm_r = geoms_of([f"right_{b}" for b in _ARM_COLLIDERS])
    return _Robot(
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
        body_geoms=geoms_of(_BODY_COLLIDERS),
    )


def prepare(upper_body: bool = False) -> None:
    """Build and cache the models and warm the QP solver (the one-time cost a benchmark
    leaves out)."""
    robot = _robot(upper_body)
    _robot(False)  # the metrics always use the full-body model
    solver = _Solver(robot, RetargetConfig(upper_body=upper_body), {})
    mink.solve_ik(solver.cfg, solver.stages[0].tasks, 0.02, "daqp", limits=solver.limits)


# ----------------------------------------------------------------------------- config / results


@dataclass(frozen=True)
class RetargetConfig:
    """How to retarget a clip. Defaults follow GMR where it gives a number."""

    preset: str | None = None  # built-in name, TOML path, or None to auto-detect
    upper_body: bool = False  # legs at home, pelvis fixed; waist and arms retargeted
    height: float | None = None  # performer's stature (m); sets the file's unit scale
    smooth: float = 0.0  # Gaussian sigma (s) on the solved trajectories; 0 = off
    output_fps: float | None = REFERENCE_FPS  # None keeps the source frame rate
    up: str = "auto"  # file up axis: y, z or auto
    units: str | float = "auto"  # m, cm, mm, metres per unit, or auto
    align_heading: bool = True  # start at the origin facing +x
    max_iters: int = 1  # IK iterations per stage per frame (warm-started; see module doc)
    first_frame_iters: int = 80  # the first frame starts from the home pose
    tol: float = 1e-3  # stop a stage when its error improves by less than this (m / rad)
    damping: float = 0.5  # mink solve_ik Levenberg-Marquardt damping
    velocity_limit: float = 3.0 * math.pi  # rad/s on every joint
    avoid_self_collision: bool = True

    def __post_init__(self) -> None:
        if self.height is not None and not (0.5 <= self.height <= 2.6):
            raise RetargetError(f"--height is the performer's stature in metres, got {self.height}")
        if self.smooth < 0:
            raise RetargetError(f"smooth must be >= 0 seconds, got {self.smooth}")
        if self.output_fps is not None and not self.output_fps > 0:
            raise RetargetError(f"output fps must be positive, got {self.output_fps}")
        if self.up not in ("auto", "y", "z"):
            raise RetargetError(f"up must be auto, y or z, got {self.up!r}")
        if self.max_iters < 1 or self.first_frame_iters < 1:
            raise RetargetError("IK iteration counts must be >= 1")


@dataclass
class RetargetMetrics:
    """Quality of one retargeted clip (measured at the source frame rate, jitter at 50 fps)."""

    foot_slide_mm: float  # horizontal foot travel per frame while the foot is on the ground
    penetration_mm: float  # deepest sole point below the floor
    self_collision_frames_pct: float  # frames with any robot-robot MuJoCo contact
    limit_violations: int  # joint values (frame x joint) outside the model's ranges
    keybody_err_mm: float  # hands vs the scaled human targets, mean over frames and hands
    jitter: float  # mean |joint acceleration| (rad/s^2) at 50 fps, comparable across sources
    frames: int = 0

    def as_dict(self) -> dict[str, float]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass
class RetargetResult:
    motion: G1Motion
    metrics: RetargetMetrics
    preset: str
    source_fps: float
    human_height_m: float  # the skeleton's stature in its T-pose
    seconds: float = 0.0  # wall time of the retargeting
    ik_solves: int = 0  # mink solve_ik calls over the clip
    collision_frames: int = 0  # frames solved again to avoid a self-collision
    hand_targets: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 3)), repr=False)


# ----------------------------------------------------------------------------- human side


@dataclass
class _Human:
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


def _rest_rotations(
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
    frame = _frame_from(x[r["l_thigh"]] - x[r["r_thigh"]], x[r["chest"]] - hip_mid)
    turn(r["hips"], frame.T)
    chest_up = x[up_end] - x[r["chest"]] if up_end is not None else x[r["chest"]] - hip_mid
    frame = _frame_from(x[r["l_upper_arm"]] - x[r["r_upper_arm"]], chest_up)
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
        turn(j, _align(end - x[j], direction))
        if role in hinges:
            local_axis, want = hinges[role]
            have = w[j] @ local_axis
            have = have - (have @ direction) * direction
            if np.linalg.norm(have) > 1e-6:
                angle = math.atan2(direction @ np.cross(have, want), have @ want)
                turn(j, _axis_angle(direction, angle))
    return {role: w[j].copy() for role, j in roles.items()}, x


def _foot_slope(pos: np.ndarray, roles: dict[str, int]) -> float:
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


def _hinges(pos: np.ndarray, rot: np.ndarray, roles: dict[str, int]) -> dict:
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
            n = np.cross(_unit(pos[:, jb] - pos[:, ja]), _unit(pos[:, jc] - pos[:, jb]))
            local = np.einsum("tji,tj->ti", rot[:, ja], n)  # R^T n per frame
            total = local.sum(axis=0)
            strength = np.linalg.norm(total) / len(local)
            consistency = np.linalg.norm(total) / max(np.linalg.norm(local, axis=1).sum(), 1e-12)
            if strength >= 0.1 and consistency >= 0.6:
                out[f"{s}_{a}"] = (total / np.linalg.norm(total), want)
    return out


def _foot_contacts(pos: np.ndarray, roles: dict[str, int], fps: float) -> np.ndarray:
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
        _drop_short(contact[:, i], 4)
    return contact


def _segments(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) runs of True."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    return list(zip(edges[::2], edges[1::2]))


def _drop_short(mask: np.ndarray, length: int) -> None:
    for a, b in _segments(mask):
        if b - a < length:
            mask[a:b] = False


def _lock(target: np.ndarray, contact: np.ndarray, blend: int = 4) -> np.ndarray:
    """Foot targets (T,3) held in place on the ground plane while the human foot is planted.

    The scaled human's planted foot drifts a little (the G1's thigh:shank ratio and hip width
    differ from the performer's); holding its horizontal position at the mean over the contact
    removes that slide (height is left to the legs: holding it too makes the stance ends
    unreachable). Each hold blends in and out over `blend` frames so the foot never jumps.
    """
    out = target.copy()
    t = len(target)
    for a, b in _segments(contact):
        anchor = target[a:b, :2].mean(axis=0)
        out[a:b, :2] = anchor
        for k in range(1, blend + 1):  # ease from the free path into the hold and back out
            w = 1.0 - k / (blend + 1)
            if a - k >= 0 and not contact[a - k]:
                out[a - k, :2] = w * anchor + (1 - w) * target[a - k, :2]
            if b - 1 + k < t and not contact[b - 1 + k]:
                out[b - 1 + k, :2] = w * anchor + (1 - w) * target[b - 1 + k, :2]
    return out


def _human(bvh: BVH, roles: dict[str, int], preset: SkeletonPreset, config: RetargetConfig):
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
    slope = _foot_slope(pos, roles)
    hinges = _hinges(pos_f, rot_f, roles)
    rest, tpose = _rest_rotations(sk, conv, roles, slope, hinges)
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
        heading = _rot_z(-math.atan2(fwd[1], fwd[0]))
        delta = {role: heading @ r for role, r in delta.items()}
        pos = pos @ heading.T
        hip_center = hip_center @ heading.T
        offset = np.array([hip_center[0, 0], hip_center[0, 1], 0.0])
        pos = pos - offset
        hip_center = hip_center - offset
    contact = _foot_contacts(pos, roles, bvh.fps)
    foot = {}
    for side in ("l", "r"):
        if f"{side}_toe" in roles:
            d = pos[:, roles[f"{side}_toe"]] - pos[:, roles[f"{side}_foot"]]
            yaw = np.arctan2(d[:, 1], d[:, 0])
            pitch = np.arctan2(-d[:, 2], np.linalg.norm(d[:, :2], axis=1)) - slope
            foot[side] = _rot_z(yaw) @ _rot_y(pitch)
        else:  # no toe: keep the foot flat under the pelvis heading
            fwd = _apply(delta["hips"], np.array([1.0, 0.0, 0.0]))
            foot[side] = _rot_z(np.arctan2(fwd[:, 1], fwd[:, 0]))
    legs = [np.linalg.norm(sk.offsets[roles[f"{s}_shank"]]) + np.linalg.norm(
        sk.offsets[roles[f"{s}_foot"]]) for s in ("l", "r")]  # fmt: skip
    return _Human(
        fps=bvh.fps,
        delta=delta,
        hip_center=hip_center,
        foot=foot,
        contact=contact,
        leg_length=float(np.mean(legs)) * scale,
        height=stature * scale,
        twist_known=twist_known,
    )


# ----------------------------------------------------------------------------- targets


def _targets(human: _Human, robot: _Robot) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Key-body target positions (T,K,3), rotations (T,K,3,3) and the fixed root (7,) if any."""
    d = human.delta
    p = robot.points
    t = len(human.hip_center)
    if robot.upper_body:
        fwd = d["hips"][0] @ np.array([1.0, 0.0, 0.0])
        yaw = math.atan2(fwd[1], fwd[0])
        r_pel = np.broadcast_to(_rot_z(np.array(yaw)), (t, 3, 3))
        xy = human.hip_center[0, :2] * robot.leg_length / max(human.leg_length, 1e-9)
        pel = np.broadcast_to(np.array([xy[0], xy[1], HOME_PELVIS_HEIGHT]), (t, 3))
        root = np.concatenate([pel[0], matrix_to_quat(r_pel[0])])
    else:
        s_root = robot.leg_length / max(human.leg_length, 1e-9)
        hip_mid = 0.5 * (p["left_hip"] + p["right_hip"])
        r_pel = d["hips"]
        pel = human.hip_center * s_root + _apply(r_pel, p["pelvis"] - hip_mid)
        root = None
    pts = {"pelvis": pel}
    waist = pel + _apply(r_pel, p["waist"] - p["pelvis"])
    torso = waist + _apply(d["chest"], p["torso"] - p["waist"])
    for side, s in (("left", "l"), ("right", "r")):
        sh = waist + _apply(d["chest"], p[f"{side}_shoulder"] - p["waist"])
        el = sh + _apply(d[f"{s}_upper_arm"], p[f"{side}_elbow"] - p[f"{side}_shoulder"])
        wr = el + _apply(d[f"{s}_forearm"], p[f"{side}_wrist"] - p[f"{side}_elbow"])
        pts[f"{side}_elbow_link"] = el
        pts[f"{side}_wrist_yaw_link"] = wr + _apply(
            d[f"{s}_hand"], p[f"{side}_hand"] - p[f"{side}_wrist"])  # fmt: skip
        if not robot.upper_body:
            hip = pel + _apply(r_pel, p[f"{side}_hip"] - p["pelvis"])
            kn = hip + _apply(d[f"{s}_thigh"], p[f"{side}_knee"] - p[f"{side}_hip"])
            ankle = kn + _apply(d[f"{s}_shank"], p[f"{side}_ankle"] - p[f"{side}_knee"])
            pts[f"{side}_knee_link"] = kn
            pts[f"{side}_ankle_roll_link"] = ankle + _apply(
                human.foot[s], p[f"{side}_foot"] - p[f"{side}_ankle"])  # fmt: skip
    pts["torso_link"] = torso
    if not robot.upper_body:
        for i, side in enumerate(("left", "right")):
            key = f"{side}_ankle_roll_link"
            pts[key] = _lock(pts[key], human.contact[:, i])
    pos = np.empty((t, len(robot.keys), 3))
    rot = np.empty((t, len(robot.keys), 3, 3))
    for k, key in enumerate(robot.keys):
        pos[:, k] = pts.get(key.body, 0.0)  # orientation-only keys get no position cost
        if key.body in _FEET:
            rot[:, k] = human.foot[key.role[0]] @ robot.key_rest_rot[k]
        elif key.body == "pelvis":
            rot[:, k] = r_pel @ robot.key_rest_rot[k]
        else:
            rot[:, k] = d[key.role] @ robot.key_rest_rot[k]
    return pos, rot, root


# ----------------------------------------------------------------------------- IK


class _KeyBodyTask(mink.FrameTask):
    """mink's FrameTask on one body, with the residual computed into preallocated buffers.

    Same error and Jacobian as FrameTask (mink's own compiled SE(3) ops), minus the per-call
    frame lookups and allocations; this is most of the IK time, so it sets the frame rate.
    """

    def __init__(self, model: mujoco.MjModel, body: str, position_cost: float,
                 orientation_cost: float | np.ndarray, target: np.ndarray):  # fmt: skip
        """target: a (7,) wxyz_xyz array the task reads its target pose from, shared by the
        tasks of a body in both stages and rewritten in place each frame."""
        super().__init__(body, "body", position_cost, orientation_cost)
        self._model = model
        self._id = model.body(body).id
        self._jac_world = np.zeros((6, model.nv))
        self._weighted_jac = np.zeros((6, model.nv))
        # costs are fixed after construction: fold them into the per-call products
        self._neg_cost_col = -self.cost[:, None]
        self._neg_gain_cost = -self.gain * self.cost
        self.transform_target_to_world = mink.SE3(target)

    def compute_qp_residual(self, configuration: mink.Configuration):
        if _lie_native is None:
            return super().compute_qp_residual(configuration)
        data = configuration.data
        xmat = data.xmat[self._id]
        jw = self._jac_world
        mujoco.mj_jacBody(self._model, data, jw[:3], jw[3:], self._id)
        frame = _lie_native.xmat_xpos_to_wxyz_xyz(xmat, data.xpos[self._id])
        target = self.transform_target_to_world.wxyz_xyz
        jlog = _lie_native.se3_jlog(_lie_native.se3_inverse_multiply(target, frame))
        # FrameTask's -cost * jlog @ [R^T Jp; R^T Jr]: the rotation is folded into the 6x6
        # first (both 3-column blocks at once), so only one product has nv columns
        mix = np.matmul(jlog.reshape(6, 2, 3), xmat.reshape(3, 3).T).reshape(6, 6)
        mix *= self._neg_cost_col
        wj = self._weighted_jac
        np.matmul(mix, jw, out=wj)
        return wj, self._neg_gain_cost * _lie_native.se3_rminus(target, frame), 0.0


class _Configuration(mink.Configuration):
    """mink Configuration without the per-solve limit check.

    solve_ik calls check_limits on every solve and, with safety_break off, only logs;
    ConfigurationLimit keeps every iterate inside the ranges already, so the check is skipped.
    """

    def check_limits(self, tol: float = 1e-6, safety_break: bool = True) -> None:
        return None


class _ConfigurationLimit(mink.ConfigurationLimit):
    """mink ConfigurationLimit with its constant G built once (the G1 has only hinges here).

    Same bounds as the parent: gain * (q_max - q) and gain * (q - q_min) per limited dof.
    """

    def __init__(self, model: mujoco.MjModel, gain: float = 0.95):
        super().__init__(model, gain=gain)
        if len(self._ball_qposadr):  # pragma: no cover - the G1 has no ball joints
            raise ValueError("ball joints need mink's own ConfigurationLimit")
        self._g = np.vstack([self.projection_matrix, -self.projection_matrix])
        self._to_upper = np.empty(model.nv)
        self._from_lower = np.empty(model.nv)

    def compute_qp_inequalities(self, configuration: mink.Configuration, dt: float):
        q = configuration.data.qpos
        mujoco.mj_differentiatePos(self.model, self._to_upper, 1.0, q, self.upper)
        mujoco.mj_differentiatePos(self.model, self._from_lower, 1.0, self.lower, q)
        h = np.concatenate([self._to_upper[self.indices], self._from_lower[self.indices]])
        h *= self.gain
        return mink.Constraint(G=self._g, h=h)


class _VelocityLimit(mink.VelocityLimit):
    """mink VelocityLimit whose constant (G, h) is built once per time step, not per solve."""

    _cached: tuple[float, mink.Constraint] | None = None

    def compute_qp_inequalities(self, configuration: mink.Configuration, dt: float):
        if self._cached is None or self._cached[0] != dt:
            self._cached = (dt, super().compute_qp_inequalities(configuration, dt))
        return self._cached[1]


class _CollisionLimit(mink.CollisionAvoidanceLimit):
    """mink's collision avoidance with its bound on the displacement solve_ik solves for.

    mink 1.3 divides the allowed approach (distance - minimum) by dt as if the QP variable
    were a velocity, but solve_ik's variable is the displacement dq; at 60 fps that lets a
    hand close 60 times the remaining gap in one step. Evaluating with dt=1 restores the
    intended bound: dq may close at most `gain` of the gap per iteration.
    """

    def compute_qp_inequalities(self, configuration: mink.Configuration, dt: float):
        return super().compute_qp_inequalities(configuration, 1.0)


@dataclass
class _Stage:
    tasks: list[_KeyBodyTask]
    keys: np.ndarray  # indices into the key bodies
    pos_ids: np.ndarray  # body ids / key indices with a position cost
    pos_keys: np.ndarray
    ori_ids: np.ndarray
    ori_keys: np.ndarray


class _Solver:
    """Per-frame two-stage IK over a clip, warm-started from the previous frame."""

    def __init__(self, robot: _Robot, config: RetargetConfig, twist_known: dict[str, bool]):
        self.robot = robot
        self.config = config
        model = robot.model
        self.cfg = _Configuration(model)
        # one row per key body, wxyz_xyz; every task's target is a view of its row
        self.targets = np.tile([1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], (len(robot.keys), 1))
        self.stages: list[_Stage] = []
        for stage in (1, 2):
            tasks, keys, pos_k, ori_k = [], [], [], []
            for k, key in enumerate(robot.keys):
                pc, oc = key.stage1 if stage == 1 else key.stage2
                if pc == 0 and oc == 0:
                    continue
                ocost = np.full(3, oc)
                if key.twist_axis is not None and not twist_known.get(key.side, True):
                    ocost[key.twist_axis] = 0.0  # unknown twist: leave it to the warm start
                tasks.append(_KeyBodyTask(model, key.body, pc, ocost, self.targets[k]))
                keys.append(k)
                if pc > 0:
                    pos_k.append(k)
                if oc > 0:
                    ori_k.append(k)
            ids = robot.key_ids
            self.stages.append(_Stage(tasks, np.array(keys), ids[pos_k], np.array(pos_k, int),
                                      ids[ori_k], np.array(ori_k, int)))  # fmt: skip
        self.limits: list[mink.Limit] = [
            _ConfigurationLimit(model),
            _VelocityLimit(model, {n: config.velocity_limit for n in robot.dof_names}),
        ]
        self.collision_limit = None
        if config.avoid_self_collision:
            arm_l, arm_r = robot.arm_geoms
            self.collision_limit = _CollisionLimit(
                model,
                geom_pairs=[(arm_l + arm_r, robot.body_geoms), (arm_l, arm_r)],
                minimum_distance_from_collisions=0.005,
                collision_detection_distance=0.08,
            )
        self.qadr = np.array([model.jnt_qposadr[model.joint(n).id] for n in robot.dof_names])
        self.lower = model.jnt_range[[model.joint(n).id for n in robot.dof_names], 0]
        self.upper = model.jnt_range[[model.joint(n).id for n in robot.dof_names], 1]
        self.iterations = 0
        self.collision_frames = 0

    def _stage_error(self, st: _Stage, pos: np.ndarray, rot: np.ndarray) -> float:
        """Unweighted error of a stage: metres of position plus radians of orientation."""
        data = self.cfg.data
        dp = data.xpos[st.pos_ids] - pos[st.pos_keys]
        r = data.xmat[st.ori_ids].reshape(-1, 3, 3)
        cos = 0.5 * (np.einsum("kij,kij->k", r, rot[st.ori_keys]) - 1.0)
        ang = np.arccos(np.clip(cos, -1.0, 1.0))
        return math.sqrt(float(np.sum(dp * dp) + np.sum(ang * ang)))

    def _run_stage(self, st: _Stage, pos, rot, dt: float, iters: int, limits) -> None:
        prev = self._stage_error(st, pos, rot) if iters > 1 else 0.0
        for i in range(iters):
            v = mink.solve_ik(self.cfg, st.tasks, dt, "daqp", damping=self.config.damping,
                              limits=limits)  # fmt: skip
            self.cfg.integrate_inplace(v, dt)
            self.iterations += 1
            if i + 1 == iters:
                break
            err = self._stage_error(st, pos, rot)
            if prev - err < self.config.tol:
                break
            prev = err

    def _in_collision(self) -> bool:
        mujoco.mj_collision(self.robot.model, self.cfg.data)
        return self.cfg.data.ncon > 0

    def solve(self, pos: np.ndarray, rot: np.ndarray, fps: float) -> np.ndarray:
        """Joint solution (T, nq) for target positions (T,K,3) and rotations (T,K,3,3)."""
        robot, cfg, config = self.robot, self.cfg, self.config
        t = len(pos)
        quat = matrix_to_quat(rot)
        poses = np.concatenate([quat, pos], axis=-1)  # (T,K,7) wxyz_xyz
        q = cfg.q.copy()
        home = home_pose()
        for i, a in enumerate(robot.qpos_adr):
            if a >= 0:
                q[a] = home[i]
        if not robot.upper_body:
            q[:3] = pos[0, 0]
            q[3:7] = quat[0, 0]
        cfg.update(q)
        self._home_q = q.copy()
        out = np.empty((t, robot.model.nq))
        dt = 1.0 / fps
        max_step = config.velocity_limit * dt
        a = self.qadr
        for f in range(t):
            self.targets[:] = poses[f]
            first = f == 0
            prev_q = cfg.data.qpos.copy()
            if f >= 2:  # warm start: the previous frame carried on at its velocity
                guess = 2.0 * out[f - 1, a] - out[f - 2, a]
                cfg.data.qpos[a] = np.clip(guess, self.lower, self.upper)
                cfg.update()
            step_dt = 1.0 if first else dt  # the first frame may move freely
            iters = config.first_frame_iters if first else config.max_iters
            for st in self.stages:
                self._run_stage(st, pos[f], rot[f], step_dt, iters, self.limits)
            if not first:
                self._clamp_velocity(prev_q, max_step)
            if self.collision_limit is not None and self._in_collision():
                self.collision_frames += 1
                self._resolve_collision(prev_q, pos[f], rot[f], step_dt, iters, max_step, first)
            out[f] = cfg.data.qpos
        return out

    def _clamp_velocity(self, prev_q: np.ndarray, max_step: float) -> None:
        q = self.cfg.data.qpos
        a = self.qadr
        step = q[a] - prev_q[a]
        if np.any(np.abs(step) > max_step):
            q[a] = prev_q[a] + np.clip(step, -max_step, max_step)
            self.cfg.update()

    def _resolve_collision(self, prev_q, pos, rot, dt, iters, max_step, first) -> None:
        """Solve the frame again from the previous pose with collision avoidance.

        The previous pose is collision-free (by this same rule), and the frame's motion budget
        is split over the sub-steps so no clamp afterwards can push a link back into another.
        If the result still touches, the frame keeps the previous pose.
        """
        start = prev_q if not first else self._home_q
        self.cfg.update(start)
        steps = 2 * iters
        sub_dt = dt / steps  # VelocityLimit then bounds the whole frame's motion
        limits = self.limits + [self.collision_limit]
        st = self.stages[1]
        for _ in range(steps):
            v = mink.solve_ik(self.cfg, st.tasks, sub_dt, "daqp", damping=self.config.damping,
                              limits=limits)  # fmt: skip
            self.cfg.integrate_inplace(v, sub_dt)
            self.iterations += 1
        if self._in_collision():
            self.cfg.update(start)


# ----------------------------------------------------------------------------- post-processing


def _gaussian(x: np.ndarray, sigma_frames: float) -> np.ndarray:
    return gaussian_filter1d(x, sigma_frames, axis=0, mode="nearest")


def _to_motion(qpos: np.ndarray, robot: _Robot, fps: float, root: np.ndarray | None, source: str):
    t = len(qpos)
    joints = np.tile(home_pose(), (t, 1))
    for i, a in enumerate(robot.qpos_adr):
        if a >= 0:
            joints[:, i] = qpos[:, a]
    if root is None:
        root_pos, root_quat = qpos[:, :3].copy(), qpos[:, 3:7].copy()
    else:
        root_pos = np.tile(root[:3], (t, 1))
        root_quat = np.tile(root[3:], (t, 1))
    return G1Motion(fps, root_pos, root_quat, joints, source=source)


def _smooth(motion: G1Motion, sigma_s: float, limits: np.ndarray) -> G1Motion:
    """Gaussian smoothing; convex weights keep joints inside their ranges."""
    sigma = sigma_s * motion.fps
    if sigma <= 0 or motion.num_frames < 3:
        return motion
    q = motion.root_quat.copy()
    for i in range(1, len(q)):  # one hemisphere so averaging is meaningful
        if np.dot(q[i], q[i - 1]) < 0:
            q[i] = -q[i]
    joints = np.clip(_gaussian(motion.joint_pos, sigma), limits[:, 0], limits[:, 1])
    return G1Motion(motion.fps, _gaussian(motion.root_pos, sigma), _gaussian(q, sigma), joints,
                    source=motion.source)  # fmt: skip


@dataclass
class _Kinematics:
    sole_z: np.ndarray  # (T,2) lowest sole point per foot
    foot_xy: np.ndarray  # (T,2,2)
    hands: np.ndarray  # (T,2,3)
    collision: np.ndarray  # (T,) bool


def _measure(motion: G1Motion) -> _Kinematics:
    """Forward kinematics and self-collision of a motion on the full-body check model."""
    robot = _robot(False)  # same geoms and filters as the sim's self-collision
    model = robot.model
    data = mujoco.MjData(model)
    qpos = motion.qpos()
    adr = np.array([model.jnt_qposadr[model.joint(f"{n}_joint").id] for n in G1_JOINTS])
    feet = [model.body(b).id for b in _FEET]
    hands = [model.body(b).id for b in _HANDS]
    soles = robot.sole_geoms
    t = motion.num_frames
    out = _Kinematics(np.empty((t, 2)), np.empty((t, 2, 2)), np.empty((t, 2, 3)),
                      np.zeros(t, dtype=bool))  # fmt: skip
    for f in range(t):
        data.qpos[:7] = qpos[f, :7]
        data.qpos[adr] = qpos[f, 7:]
        mujoco.mj_kinematics(model, data)
        mujoco.mj_collision(model, data)
        out.collision[f] = data.ncon > 0
        out.sole_z[f, 0] = data.geom_xpos[soles[0], 2].min()
        out.sole_z[f, 1] = data.geom_xpos[soles[1], 2].min()
        out.foot_xy[f] = data.xpos[feet, :2]
        out.hands[f] = data.xpos[hands]
    out.sole_z -= robot.sole_radius
    return out


def _ground_offset(sole_z: np.ndarray) -> float:
    """Height to subtract so the lowest sole point of the clip sits on the floor.

    The per-frame minimum is median-filtered over 5 frames so one glitch frame cannot lift
    the whole clip.
    """
    low = sole_z.min(axis=1)
    if len(low) >= 5:
        low = median_filter(low, size=5, mode="nearest")
    return float(low.min())


def _metrics(
    motion: G1Motion, kin: _Kinematics, hand_targets: np.ndarray, limits
) -> RetargetMetrics:
    contact = kin.sole_z < 0.02  # sole within 2 cm of the floor
    slide = np.linalg.norm(np.diff(kin.foot_xy, axis=0), axis=-1)  # (T-1,2)
    both = contact[1:] & contact[:-1]
    foot_slide = float(slide[both].mean() * 1e3) if both.any() else 0.0
    penetration = float(max(0.0, -kin.sole_z.min()) * 1e3)
    q = motion.joint_pos
    violations = int(np.sum((q < limits[:, 0] - 1e-6) | (q > limits[:, 1] + 1e-6)))
    hand_err = float(np.linalg.norm(kin.hands - hand_targets, axis=-1).mean() * 1e3)
    # finite differences amplify noise with the frame rate: measure at the reference rate
    ref = motion.resample(REFERENCE_FPS) if motion.num_frames >= 2 else motion
    if ref.num_frames >= 3:
        acc = np.diff(ref.joint_pos, n=2, axis=0) * ref.fps**2
        jitter = float(np.abs(acc).mean())
    else:
        jitter = 0.0
    return RetargetMetrics(
        foot_slide_mm=round(foot_slide, 3),
        penetration_mm=round(penetration, 3),
        self_collision_frames_pct=round(100.0 * float(kin.collision.mean()), 3),
        limit_violations=violations,
        keybody_err_mm=round(hand_err, 3),
        jitter=round(jitter, 4),
        frames=motion.num_frames,
    )


# ----------------------------------------------------------------------------- API


def retarget_skeleton_motion(bvh: BVH, config: RetargetConfig = RetargetConfig()) -> RetargetResult:
    """Retarget an already-parsed BVH clip; see the module docstring for the method."""
    start = time.perf_counter()
    source = bvh.path or "<bvh>"
    preset, roles = get_preset(config.preset, bvh.skeleton, source)
    human = _human(bvh, roles, preset, config)
    robot = _robot(config.upper_body)
    pos, rot, root = _targets(human, robot)
    solver = _Solver(robot, config, human.twist_known)
    if root is None:
        qpos = solver.solve(pos, rot, human.fps)
    else:  # the fixed-base model has its pelvis at the home stance facing +x
        r_root = quat_to_matrix(root[3:]).T
        home_root = np.array([0.0, 0.0, HOME_PELVIS_HEIGHT])
        local_pos = _apply(r_root, pos - root[:3]) + home_root
        qpos = solver.solve(local_pos, r_root @ rot, human.fps)
    motion = _to_motion(qpos, robot, human.fps, root, source)
    limits = _joint_limits()
    motion = _smooth(motion, config.smooth, limits)
    kin = _measure(motion)
    hand_k = [i for i, key in enumerate(robot.keys) if key.body in _HANDS]
    hand_targets = pos[:, hand_k].copy()
    if not config.upper_body:
        ground = _ground_offset(kin.sole_z)
        motion.root_pos[:, 2] -= ground
        kin.sole_z -= ground
        kin.hands[..., 2] -= ground
        hand_targets[..., 2] -= ground
    metrics = _metrics(motion, kin, hand_targets, limits)
    if config.output_fps is not None:
        motion = motion.resample(config.output_fps)
    return RetargetResult(
        motion=motion,
        metrics=metrics,
        preset=preset.name,
        source_fps=human.fps,
        human_height_m=round(human.height, 4),
        seconds=time.perf_counter() - start,
        ik_solves=solver.iterations,
        collision_frames=solver.collision_frames,
        hand_targets=hand_targets,
    )


def retarget_bvh(path: str | Path, config: RetargetConfig = RetargetConfig()) -> RetargetResult:
    """Read a BVH file and retarget it onto the G1 (`RetargetResult.motion` is a G1Motion at
    `config.output_fps`, 50 fps by default, or the source rate when that is None)."""
    return retarget_skeleton_motion(load_bvh(path), config)


@functools.lru_cache(maxsize=1)
def _joint_limits() -> np.ndarray:
    model = _robot(False).model
    return np.array([model.jnt_range[model.joint(f"{n}_joint").id] for n in G1_JOINTS])


__all__ = [
    "BUILTIN_PRESETS",
    "BVHError",
    "RetargetConfig",
    "RetargetError",
    "RetargetMetrics",
    "RetargetResult",
    "SkeletonPreset",
    "detect_preset",
    "load_preset",
    "prepare",
    "retarget_bvh",
    "retarget_skeleton_motion",
]
