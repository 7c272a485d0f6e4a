"""Human motion capture (BVH) onto the G1's 29 joints: the GMR method with mink.

The package's entry points: `retarget_bvh` (a file) and `retarget_skeleton_motion` (a parsed
clip) return a `RetargetResult` holding the `G1Motion` and its `RetargetMetrics`. One clip goes
through, in order:

1. presets.py: joint names are matched to roles (hips, chest, upper arms, forearms, hands,
   thighs, shanks, feet, toes...) by a built-in preset (SeG/MOCCA, LAFAN1, Mixamo-style for
   BEAT/ZEGGS, CMU) chosen automatically, or by a user TOML file (`load_preset`).
2. skeleton.py: forward kinematics in the world frame and each role's rotation away from a
   computed canonical T-pose; the G1 is put in the same T-pose (ik_model.py), so joint-frame
   conventions cancel out.
3. targets.py: key-body targets through the G1's own segment lengths, the root scaled by leg
   length, planted feet held in place.
4. ik.py: two-stage differential IK with mink, frame by frame, warm-started, with joint-range,
   velocity and self-collision limits.
5. postprocess.py, contacts.py and metrics.py: optional Gaussian smoothing, foot contacts and
   the per-contact-phase ground correction (each standing foot on z = 0; feet it cannot fix
   are listed in `RetargetResult.ground` and `warnings`), quality metrics (at the source frame
   rate, jitter at 50 fps), then resampling to `output_fps` (50 by default; the IK runs at the
   source frame rate).

Upper-body mode (`upper_body=True`) keeps the legs at `home_pose()` and the pelvis at the home
stance height, upright, with the first frame's heading; only the waist and arms are solved, on a
fixed-base model with 17 joints.

Errors: a clip, preset or setting that cannot be used raises `RetargetError` (a `BVHError` for
a file that cannot be read), both `UserError`s.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from control.joints import HOME_PELVIS_HEIGHT
from control.motion import G1Motion
from control.motion.rotations import quat_to_matrix
from gesture.mocap.bvh import BVH, load_bvh
from gesture.mocap.config import RetargetConfig, RetargetError
from gesture.mocap.contacts import GroundReport
from gesture.mocap.geometry import rotate
from gesture.mocap.ik import TwoStageSolver
from gesture.mocap.ik_model import HANDS, ik_robot, joint_limits
from gesture.mocap.metrics import RetargetMetrics, clip_metrics, measure_kinematics
from gesture.mocap.postprocess import correct_ground, smooth, to_motion
from gesture.mocap.presets import get_preset
from gesture.mocap.skeleton import human_motion
from gesture.mocap.targets import key_body_targets

__all__ = [
    "RetargetConfig",
    "RetargetError",
    "RetargetMetrics",
    "RetargetResult",
    "retarget_bvh",
    "retarget_skeleton_motion",
]


@dataclass
class RetargetResult:
    """One retargeted clip: the motion, its quality and what the run cost."""

    motion: G1Motion
    metrics: RetargetMetrics
    preset: str
    source_fps: float
    human_height_m: float  # the skeleton's stature in its T-pose
    seconds: float = 0.0  # wall time of the retargeting
    ik_solves: int = 0  # mink solve_ik calls over the clip
    collision_frames: int = 0  # frames solved again to avoid a self-collision
    hand_targets: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 3)), repr=False)
    ground: GroundReport | None = field(default=None, repr=False)  # None in upper-body mode
    warnings: list[str] = field(default_factory=list)  # e.g. a foot the IK left in the air


def retarget_skeleton_motion(bvh: BVH, config: RetargetConfig = RetargetConfig()) -> RetargetResult:
    """Retarget an already-parsed BVH clip; see the module docstring for the method."""
    start = time.perf_counter()
    source = bvh.path or "<bvh>"
    preset, roles = get_preset(config.preset, bvh.skeleton, source)
    human = human_motion(bvh, roles, preset, config)
    robot = ik_robot(config.upper_body)
    pos, rot, root = key_body_targets(human, robot)
    solver = TwoStageSolver(robot, config, human.twist_known)
    if root is None:
        qpos = solver.solve(pos, rot, human.fps)
    else:  # the fixed-base model has its pelvis at the home stance facing +x
        r_root = quat_to_matrix(root[3:]).T
        home_root = np.array([0.0, 0.0, HOME_PELVIS_HEIGHT])
        local_pos = rotate(r_root, pos - root[:3]) + home_root
        qpos = solver.solve(local_pos, r_root @ rot, human.fps)
    motion = to_motion(qpos, robot, human.fps, root, source)
    limits = joint_limits()
    motion = smooth(motion, config.smooth, limits)
    kin = measure_kinematics(motion)
    hand_k = [i for i, key in enumerate(robot.keys) if key.body in HANDS]
    hand_targets = pos[:, hand_k].copy()
    ground = None
    if not config.upper_body:
        ground = correct_ground(motion, kin, hand_targets, human.contact, config.ground_blend)
    standing = human.contact.any(axis=1)  # the performer stands on at least one foot
    metrics = clip_metrics(motion, kin, hand_targets, limits, standing)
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
        ground=ground,
        warnings=[f"{source}: {w}" for w in ground.warnings] if ground else [],
    )


def retarget_bvh(path: str | Path, config: RetargetConfig = RetargetConfig()) -> RetargetResult:
    """Read a BVH file and retarget it onto the G1 (`RetargetResult.motion` is a G1Motion at
    `config.output_fps`, 50 fps by default, or the source rate when that is None)."""
    return retarget_skeleton_motion(load_bvh(path), config)
