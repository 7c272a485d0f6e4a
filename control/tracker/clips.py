"""Reference clips for training and evaluating the MotionTracker.

Sources, each optional except the procedural gestures:
- random gestures: seeded minimum-jerk arm and waist motions (`random_gesture`),
- a gesture library's clips, passed in by the caller,
- G1 Moves (CC BY 4.0, bundled: control.motion.g1_moves): upper bodies on a standing robot (legs
  at home, pelvis fixed) cut into windows,
- any directory of G1Motion .npz files a user adds (e.g. retargeted BVH).
The held-out split never enters training: whole G1 Moves files (every fifth, by name), random
gestures from a separate seed range, and user clips by a stable hash of the file name. A third
split, `validation_clips`, is for choosing between trained policies.

A clip is *executable* when the G1's motors can produce it at all: with the pelvis held still
(no balance to keep), the waist and arm torques that inverse dynamics asks for stay within the
effort limits and the joint speeds within the velocity limits (`motor_demand`). Several G1
Moves dance and karate windows ask for up to 14x the arm motors' torque and 50 rad/s; no
controller can track those, and they hold most of both controllers' falls. The trainer drops
clips that are not executable and the benchmark scores the executable ones (and reports the
others apart).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from control.errors import UserError
from control.joints import HOME_PELVIS_HEIGHT, LEG_JOINTS, flips_in_mirror, home_pose
from control.motion import REFERENCE_FPS, G1Motion
from control.motion.g1_moves import G1MovesSet
from control.motion.keyframes import Keyframe, animate

# Ranges (rad) random gestures draw from: a conversational gesture space, left arm given;
# the right arm mirrors roll and yaw.
_ARM_RANGES = {
    "shoulder_pitch": (-1.9, 0.5),
    "shoulder_roll": (-0.05, 1.1),
    "shoulder_yaw": (-0.7, 0.9),
    "elbow": (-0.4, 1.7),
    "wrist_roll": (-1.0, 1.0),
    "wrist_pitch": (-0.8, 0.8),
    "wrist_yaw": (-0.8, 0.8),
}
_WAIST_RANGES = {"waist_yaw": (-0.4, 0.4), "waist_roll": (-0.12, 0.12), "waist_pitch": (-0.1, 0.3)}


@dataclass(frozen=True)
class Clip:
    name: str
    motion: G1Motion  # 50 fps
    source: str  # "random", "library", "g1-moves", "user"


@dataclass(frozen=True)
class MotorDemand:
    """Peak share of the motors' limits a reference asks of the waist and arms."""

    torque: float  # max |tau| / effort limit, pelvis held still (inverse dynamics, no contacts)
    speed: float  # max |qdot| / velocity limit

    @property
    def executable(self) -> bool:
        return self.torque <= 1.0 and self.speed <= 1.0


def _free_model():
    """The G1 without contacts or constraints: inverse dynamics of the motion alone."""
    import mujoco

    from control.robot import load_model

    model = load_model()
    model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    return model


def motor_demand(motion: G1Motion, model=None) -> MotorDemand:
    """What `motion` asks of the upper-body motors (see the module docstring)."""
    import mujoco

    from control.joints import ARM_JOINTS, WAIST_JOINTS, GainSet, gains
    from control.robot import RobotIndex

    model = model if model is not None else _free_model()
    idx = RobotIndex.of(model)
    d = mujoco.MjData(model)
    limits = gains(GainSet.ANY2TRACK)  # the motors' limits; both gain sets share them
    upper = list(WAIST_JOINTS) + list(ARM_JOINTS)
    q = motion.joint_pos
    dt = 1.0 / motion.fps
    qd = np.gradient(q, dt, axis=0) if len(q) > 1 else np.zeros_like(q)
    qdd = np.gradient(qd, dt, axis=0) if len(q) > 1 else np.zeros_like(q)
    torque = 0.0
    for k in range(len(q)):
        d.qpos[:3], d.qpos[3:7] = motion.root_pos[k], motion.root_quat[k]
        d.qpos[idx.qpos_adr] = q[k]
        d.qvel[:] = 0.0
        d.qvel[idx.dof_adr] = qd[k]
        d.qacc[:] = 0.0
        d.qacc[idx.dof_adr] = qdd[k]
        mujoco.mj_inverse(model, d)
        tau = d.qfrc_inverse[idx.dof_adr][upper]
        torque = max(torque, float(np.max(np.abs(tau) / limits.effort_limit[upper])))
    speed = float(np.max(np.abs(qd[:, upper]) / limits.velocity_limit[upper]))
    return MotorDemand(round(torque, 3), round(speed, 3))


def motor_demands(clips: list[Clip]) -> list[MotorDemand]:
    """`motor_demand` of each clip (one model for all)."""
    model = _free_model()
    return [motor_demand(c.motion, model) for c in clips]


def split_executable(clips: list[Clip]) -> tuple[list[Clip], list[tuple[Clip, MotorDemand]]]:
    """(executable clips, [(clip, demand)] of the others), order kept."""
    demands = motor_demands(clips)
    ok = [c for c, d in zip(clips, demands) if d.executable]
    rejected = [(c, d) for c, d in zip(clips, demands) if not d.executable]
    return ok, rejected


def random_gesture(seed: int, seconds: float = 10.0, tempo: float = 1.0) -> G1Motion:
    """A seeded random gesture sequence on a standing robot: min-jerk arm and waist keyframes."""
    rng = np.random.default_rng(seed)
    frames = [Keyframe(0.0)]
    t = 0.0
    while t < seconds - 0.6:
        t = min(seconds - 0.4, t + rng.uniform(0.5, 1.6) / tempo)
        joints: dict[str, float] = {}
        active = rng.choice(["left", "right", "both", "both"])
        for side, sign in (("left", 1.0), ("right", -1.0)):
            if active not in (side, "both"):
                continue
            for j, (lo, hi) in _ARM_RANGES.items():
                v = rng.uniform(lo, hi)
                joints[f"{side}_{j}"] = sign * v if flips_in_mirror(j) else v
        for j, (lo, hi) in _WAIST_RANGES.items():
            joints[j] = rng.uniform(lo, hi) * rng.uniform(0.0, 1.0)
        frames.append(Keyframe(t, joints))
    frames.append(Keyframe(seconds))
    return animate(frames, name=f"random_{seed}")


def upper_body(motion: G1Motion) -> G1Motion:
    """The motion's waist and arms on a standing robot: legs at home, pelvis fixed upright."""
    q = motion.joint_pos.copy()
    legs = list(LEG_JOINTS)
    q[:, legs] = home_pose()[legs]
    n = motion.num_frames
    root = np.tile([0.0, 0.0, HOME_PELVIS_HEIGHT], (n, 1))
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    return G1Motion(motion.fps, root, quat, q, source=motion.source)


def blend_from_home(motion: G1Motion, seconds: float = 0.6) -> G1Motion:
    """Prefix a minimum-jerk move from the home pose to the motion's first frame."""
    from control.motion.keyframes import minimum_jerk

    n = max(2, int(round(seconds * motion.fps)))
    s = minimum_jerk(np.linspace(0.0, 1.0, n))[:, None]
    q = home_pose()[None] * (1 - s) + motion.joint_pos[0][None] * s
    return G1Motion(
        motion.fps,
        np.concatenate([np.repeat(motion.root_pos[:1], n, 0), motion.root_pos]),
        np.concatenate([np.repeat(motion.root_quat[:1], n, 0), motion.root_quat]),
        np.concatenate([q, motion.joint_pos]),
        source=motion.source,
    )


def windows(motion: G1Motion, seconds: float, name: str, source: str,
            offset: float = 0.0) -> list[Clip]:  # fmt: skip
    """Cut a motion into consecutive windows of `seconds` from `offset` s on (the tail kept if
    >= half a window)."""
    n = int(round(seconds * motion.fps))
    out = []
    for i, start in enumerate(range(int(round(offset * motion.fps)), motion.num_frames, n)):
        part = motion.slice(start, start + n + 1)
        if part.num_frames >= n // 2:
            out.append(Clip(f"{name}#{i}", blend_from_home(part), source))
    return out


def _held_out_by_name(name: str, every: int = 5) -> bool:
    return int(hashlib.sha1(name.encode()).hexdigest(), 16) % every == 0


def g1_moves_clips(moves: G1MovesSet | Path | None, held_out: bool, seconds: float = 10.0,
                   offset: float = 0.0) -> list[Clip]:  # fmt: skip
    """G1 Moves upper bodies in windows from `offset` s on; every fifth file (sorted by name)
    is held out. `moves`: the set, or a directory for `G1MovesSet.locate`."""
    if not isinstance(moves, G1MovesSet):
        moves = G1MovesSet.locate(moves)
    tag = f"@{offset:g}s" if offset else ""  # windows cut elsewhere get names of their own
    clips = []
    for i, name in enumerate(moves.names):
        if (i % 5 == 2) != held_out:
            continue
        m = upper_body(moves.load(i).resample(REFERENCE_FPS))
        clips += windows(m, seconds, f"g1moves/{name.split('/')[1]}{tag}", "g1-moves", offset)
    return clips


def library_clips(motions: dict[str, G1Motion]) -> list[Clip]:
    """Clips of a gesture library's motions, given by the caller as {entry name: motion}."""
    return [Clip(f"library/{name}", m.resample(REFERENCE_FPS), "library")
            for name, m in motions.items()]  # fmt: skip


def user_clips(directory: Path, held_out: bool) -> list[Clip]:
    clips = []
    for f in sorted(Path(directory).glob("**/*.npz")):
        if _held_out_by_name(f.name) == held_out:
            m = G1Motion.load(f).resample(REFERENCE_FPS)
            clips.append(Clip(f"user/{f.stem}", m, "user"))
    return clips


# Seed ranges of the random gestures: training from 0, held-out and validation from these.
HELD_OUT_SEED0 = 100_000
VALIDATION_SEED0 = 300_000


def _random_clips(first: int, n: int, end: int | None, slowest: float) -> list[Clip]:
    """n random gestures from seed `first` on (staying below `end`), at tempi from `slowest`
    to `slowest` + 0.6 by seed."""
    if end is not None and first + n > end:
        raise UserError(f"{n} random gestures from seed {first} would reach seed {end}, "
                        "another split's")  # fmt: skip
    return [Clip(f"random/{s}", random_gesture(s, tempo=slowest + 0.6 * (s % 5) / 4), "random")
            for s in range(first, first + n)]  # fmt: skip


def training_clips(n_random: int = 200, g1_moves: G1MovesSet | Path | None = None,
                   extra_dirs: tuple[Path, ...] = (),
                   library: dict[str, G1Motion] | None = None) -> list[Clip]:  # fmt: skip
    """Everything the tracker trains on: the executable clips of every source.

    `library`: the gesture library's motions by entry name (the caller loads the library)."""
    clips = _random_clips(0, n_random, HELD_OUT_SEED0, slowest=0.7)
    clips += library_clips(library or {})
    clips += g1_moves_clips(g1_moves, held_out=False)
    for d in extra_dirs:
        clips += user_clips(d, held_out=False)
    return split_executable(clips)[0]


def held_out_clips(n_random: int = 30, g1_moves: G1MovesSet | Path | None = None,
                   extra_dirs: tuple[Path, ...] = ()) -> list[Clip]:  # fmt: skip
    """Clips the tracker never trains on, for the benchmark."""
    clips = _random_clips(HELD_OUT_SEED0, n_random, VALIDATION_SEED0, slowest=0.7)
    clips += g1_moves_clips(g1_moves, held_out=True)
    for d in extra_dirs:
        clips += user_clips(d, held_out=True)
    return clips


def validation_clips(n_random: int = 30, g1_moves: G1MovesSet | Path | None = None
                     ) -> list[Clip]:  # fmt: skip
    """Clips for choosing between trained policies (snapshots, settings) without looking at
    the held-out split, which is kept for the final score.

    Brisk random gestures from a seed range of their own (tempo 1.0-1.6, the held-out 0.7-1.3)
    and the G1 Moves *training* files cut into windows 5 s later than the trainer cuts them:
    the same motions, so this part measures the policy on new cuts of what it trained on, not
    on new motion, and a pick made here need not carry over to the held-out falls."""
    clips = _random_clips(VALIDATION_SEED0, n_random, None, slowest=1.0)
    clips += g1_moves_clips(g1_moves, held_out=False, offset=5.0)
    return clips
