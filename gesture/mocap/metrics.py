"""Quality metrics of a retargeted clip, measured on the full-body G1 model.

`measure_kinematics` replays a motion on the IK model's full-body variant (same geoms and
collision filters as the simulator's self-collision) and records per frame the lowest sole
point of each foot, the feet's horizontal positions, the hand positions and whether any
robot-robot contact exists. `clip_metrics` turns that into `RetargetMetrics`: foot slide while
a sole is within 2 cm of the floor, floor penetration, self-collision share, joint-limit
violations, hand error against the scaled human targets, jitter (mean |joint acceleration|)
measured at the 50 fps reference rate, since finite differences amplify noise with frame rate,
and floating: the share of the performer's standing frames in which both soles are in the air.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import mujoco
import numpy as np

from control.joints import G1_JOINTS
from control.motion import REFERENCE_FPS, G1Motion
from gesture.mocap.ik_model import FEET, HANDS, ik_robot


@dataclass
class RetargetMetrics:
    """Quality of one retargeted clip (measured at the source frame rate, jitter at 50 fps)."""

    foot_slide_mm: float  # horizontal foot travel per frame while the foot is on the ground
    penetration_mm: float  # deepest sole point below the floor
    self_collision_frames_pct: float  # frames with any robot-robot MuJoCo contact
    limit_violations: int  # joint values (frame x joint) outside the model's ranges
    keybody_err_mm: float  # hands vs the scaled human targets, mean over frames and hands
    jitter: float  # mean |joint acceleration| (rad/s^2) at 50 fps, comparable across sources
    float_frames_pct: float = 0.0  # standing frames (source) with both soles > 20 mm up
    frames: int = 0

    def as_dict(self) -> dict[str, float]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass
class Kinematics:
    """Per-frame measurements of a motion on the full-body model (heights in metres)."""

    sole_z: np.ndarray  # (T,2) lowest sole point per foot
    foot_xy: np.ndarray  # (T,2,2)
    hands: np.ndarray  # (T,2,3)
    collision: np.ndarray  # (T,) bool


def measure_kinematics(motion: G1Motion) -> Kinematics:
    """Forward kinematics and self-collision of a motion on the full-body check model."""
    robot = ik_robot(False)  # same geoms and filters as the sim's self-collision
    model = robot.model
    data = mujoco.MjData(model)
    qpos = motion.qpos()
    adr = np.array([model.jnt_qposadr[model.joint(f"{n}_joint").id] for n in G1_JOINTS])
    feet = [model.body(b).id for b in FEET]
    hands = [model.body(b).id for b in HANDS]
    soles = robot.sole_geoms
    t = motion.num_frames
    out = Kinematics(np.empty((t, 2)), np.empty((t, 2, 2)), np.empty((t, 2, 3)),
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


FLOAT_HEIGHT = 0.02  # both soles higher than this while the performer stands: floating


def float_frames_pct(sole_z: np.ndarray, standing: np.ndarray | None) -> float:
    """Percentage of the standing frames (all frames if None) with both soles above 20 mm."""
    stand = np.ones(len(sole_z), dtype=bool) if standing is None else standing
    if not stand.any():
        return 0.0
    floating = (sole_z > FLOAT_HEIGHT).all(axis=1) & stand
    return 100.0 * float(floating.sum()) / float(stand.sum())


def clip_metrics(
    motion: G1Motion,
    kin: Kinematics,
    hand_targets: np.ndarray,
    limits: np.ndarray,
    standing: np.ndarray | None = None,
) -> RetargetMetrics:
    """Metrics of a motion from its measured kinematics, hand targets (T,2,3), joint ranges and
    the frames (T,) where the performer stands on at least one foot."""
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
        float_frames_pct=round(float_frames_pct(kin.sole_z, standing), 3),
        frames=motion.num_frames,
    )
