"""The built-in G1 gesture library: 40+ semantic gestures authored for the G1 in SeG naming.

Authored for g1talk (no dataset involved), so the library ships with the package. Each gesture
is a list of keyframes (joint angles, or hand targets in the torso frame solved by IK on the G1
model), played with minimum-jerk timing from the home pose back to the home pose. Phase marks
come from the keyframes they are written on.

The G1 has fixed rubber hands and no fingers: finger gestures (pointing, beckoning, counting)
are carried by the wrist and forearm instead.

Regenerate the shipped files with `python -m gesture.library.builtin` (writes
gesture/data/library/ and prints the validation of every clip).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.optimize import least_squares

from control.joints import (
    G1_JOINTS,
    HOME_PELVIS_HEIGHT,
    JOINT_INDEX,
    MIRROR_INDEX,
    MIRROR_SIGN,
    flips_in_mirror,
    home_pose,
)
from control.motion.keyframes import Keyframe, animate
from gesture.library.model import (
    BUILTIN_LIBRARY,
    PHASE_NAMES,
    GestureEntry,
    GestureLibrary,
    PhaseMarks,
    SelfCollisionChecker,
    ValidationOptions,
    label_stem,
)

SOURCE = "g1talk built-in (authored for the G1)"
DURATION_RANGE = (1.2, 4.0)  # s
IK_LIMIT_MARGIN = 0.07  # keep IK solutions a little inside the 5 % validation margin
Pose = dict[str, float]

# ----------------------------------------------------------------------------- pose helpers

_ARM_PARTS = ("shoulder_pitch", "shoulder_roll", "shoulder_yaw", "elbow",
              "wrist_roll", "wrist_pitch", "wrist_yaw")  # fmt: skip
_HOME = home_pose()


def arm(side: str, pitch: float | None = None, roll: float | None = None,
        yaw: float | None = None, elbow: float | None = None, wroll: float | None = None,
        wpitch: float | None = None, wyaw: float | None = None) -> Pose:  # fmt: skip
    """One arm's joint angles, given in the left arm's sign convention for either side.

    pitch < 0 raises the arm forward, roll > 0 opens it sideways, yaw > 0 turns the forearm
    outward, elbow 0 is a right angle (larger straightens, home 1.28, 1.57 straight), wroll > 0
    turns the palm down (pronation) from the handshake orientation (palm facing in, thumb up),
    wpitch > 0 bends the hand away from the thumb, wyaw > 0 bends it back (extension).
    """
    if side not in ("left", "right"):
        raise ValueError(f"side must be left or right, got {side!r}")
    values = (pitch, roll, yaw, elbow, wroll, wpitch, wyaw)
    out = {}
    for part, value in zip(_ARM_PARTS, values):
        if value is None:
            continue
        sign = -1.0 if (side == "right" and flips_in_mirror(part)) else 1.0
        out[f"{side}_{part}"] = sign * value
    return out


def arms(**angles: float) -> Pose:
    """Both arms in the same (mirrored) pose."""
    return {**arm("left", **angles), **arm("right", **angles)}


def waist(yaw: float = 0.0, roll: float = 0.0, pitch: float = 0.0) -> Pose:
    """Waist angles: yaw > 0 turns the chest to the robot's left, roll > 0 leans it to the right,
    pitch > 0 bows forward."""
    return {"waist_yaw": yaw, "waist_roll": roll, "waist_pitch": pitch}


def mirror(pose: Pose) -> Pose:
    """The same pose with left and right swapped, rolls and yaws reversed (control.joints)."""
    return {G1_JOINTS[MIRROR_INDEX[JOINT_INDEX[name]]]: MIRROR_SIGN[JOINT_INDEX[name]] * value
            for name, value in pose.items()}  # fmt: skip


def blend(a: Pose, b: Pose, s: float) -> Pose:
    """A pose a fraction s of the way from a to b (joints missing in one keep the home value)."""
    names = set(a) | set(b)
    home = {n: float(_HOME[JOINT_INDEX[n]]) for n in names}
    return {n: (1 - s) * a.get(n, home[n]) + s * b.get(n, home[n]) for n in names}


def side_arm(side: str, pose: Pose) -> Pose:
    """Only the named arm's joints of a pose."""
    return {k: v for k, v in pose.items() if k.startswith(side + "_")}


# ----------------------------------------------------------------------------- hand-target IK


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
        ids = [JOINT_INDEX[f"{side}_{p}"] for p in _ARM_PARTS]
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
        return {f"{side}_{p}": float(v) for p, v in zip(_ARM_PARTS, fit.x)}


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


# ----------------------------------------------------------------------------- authoring


@dataclass(frozen=True)
class Step:
    """Reach `pose` `dt` seconds after the previous keyframe; `marks` name phases at that time."""

    dt: float
    pose: Pose
    marks: tuple[str, ...] = ()


def step(dt: float, pose: Pose, *marks: str) -> Step:
    return Step(dt, pose, marks)


@dataclass(frozen=True)
class GestureSpec:
    """One authored gesture: SeG-style metadata and keyframes from home back to home.

    The clip holds the home pose for `lead` s (prep start is the end of that hold), plays the
    steps (the last one returns to home: retract end), then holds home for `tail` s. The steps
    carry the stroke_start, stroke_peak and stroke_end marks.
    """

    label: str
    meaning: str
    description: str
    example: str
    tags: tuple[str, ...]
    steps: tuple[Step, ...]
    variant: int = 1
    lead: float = 0.15
    tail: float = 0.15

    @property
    def name(self) -> str:
        return f"{label_stem(self.label)}-{self.variant}"

    def keyframes(self) -> tuple[list[Keyframe], PhaseMarks]:
        if self.steps[-1].pose:
            raise ValueError(f"{self.name}: the last step must return to the home pose ({{}})")
        frames = [Keyframe(0.0), Keyframe(self.lead)]
        marks = {"prep_start": self.lead}
        t = self.lead
        for s in self.steps:
            if s.dt <= 0:
                raise ValueError(f"{self.name}: step durations must be positive")
            t += s.dt
            frames.append(Keyframe(round(t, 6), dict(s.pose)))
            for mark in s.marks:
                if mark in marks or mark not in PHASE_NAMES[1:4]:
                    raise ValueError(f"{self.name}: mark {mark!r} repeated or unknown")
                marks[mark] = t
        marks["retract_end"] = t
        frames.append(Keyframe(round(t + self.tail, 6)))
        missing = [n for n in PHASE_NAMES if n not in marks]
        if missing:
            raise ValueError(f"{self.name}: steps lack the phase marks {missing}")
        return frames, PhaseMarks(**{n: round(marks[n], 4) for n in PHASE_NAMES})

    def entry(self, index: str = "") -> GestureEntry:
        frames, phases = self.keyframes()
        motion = animate(frames, name=self.name)
        return GestureEntry(
            name=self.name, label=self.label, motion=motion, phases=phases,
            meaning=self.meaning, description=self.description, example=self.example,
            index=index, source=SOURCE, tags=self.tags,
            phases_from="authored",
        )  # fmt: skip


HOME: Pose = {}
_AUTHORS: list = []


def gesture(fn):
    """Register an authoring function fn(ik) -> GestureSpec (library order = definition order)."""
    _AUTHORS.append(fn)
    return fn


# ----------------------------------------------------------------------------- the gestures
# Angles in radians (arm() uses the left arm's convention for both sides); targets in metres in
# the torso frame. Strokes are brisk (0.2-0.4 s), preparations and retractions calmer.


@gesture
def hand_wave(ik: HandIK) -> GestureSpec:
    up = arm("right", pitch=-0.35, roll=1.25, yaw=1.2, elbow=-0.2, wroll=0.0, wyaw=0.2)
    out = {**up, **arm("right", yaw=0.75, wpitch=0.25)}
    inn = {**up, **arm("right", yaw=1.45, wpitch=-0.25)}
    return GestureSpec(
        "HAND WAVE", "greeting, farewell",
        "The right hand rises beside the head, palm to the listener, and sways from side to "
        "side three times before it drops back.",
        "Hi there, nice to see you!", ("greeting", "farewell", "social", "one-handed"),
        (step(0.55, up, "stroke_start"), step(0.28, out), step(0.28, inn, "stroke_peak"),
         step(0.28, out), step(0.28, inn), step(0.26, out, "stroke_end"), step(0.6, HOME)),
    )  # fmt: skip


@gesture
def arms_welcome(ik: HandIK) -> GestureSpec:
    gather = {**arms(pitch=-0.7, roll=0.2, yaw=0.2, elbow=0.1, wroll=-0.6), **waist(pitch=0.02)}
    open_ = {**arms(pitch=-0.75, roll=0.75, yaw=0.45, elbow=0.75, wroll=-1.35, wyaw=0.35),
             **waist(pitch=0.1)}  # fmt: skip
    return GestureSpec(
        "ARMS WELCOME", "welcome",
        "Both arms open wide from the front to the sides with the palms turned up, and the "
        "upper body leans in slightly, inviting the listener in.",
        "Welcome, come on in and make yourself at home.", ("welcome", "social", "two-handed",
                                                           "open"),
        (step(0.45, gather), step(0.55, open_, "stroke_start", "stroke_peak"),
         step(0.6, blend(open_, gather, 0.1), "stroke_end"), step(0.75, HOME)),
    )  # fmt: skip


@gesture
def arm_gratitude(ik: HandIK) -> GestureSpec:
    hand = ik.solve("right", HandTarget((0.125, 0.045, 0.19), palm=(-1, 0, 0),
                                        fingers=(0, 1, 0.15)), waist(),
                    seed=arm("right", pitch=-0.3, roll=-0.2, yaw=0.8, elbow=-0.6))  # fmt: skip
    bow = {**hand, **waist(pitch=0.3)}
    return GestureSpec(
        "ARM GRATITUDE", "thanks, gratitude",
        "The right hand comes to rest flat on the chest over the heart and the upper body "
        "makes a small bow.",
        "Thank you so much for your help.", ("thanks", "gratitude", "social", "one-handed",
                                             "self-touch"),
        (step(0.6, hand, "stroke_start"), step(0.45, bow, "stroke_peak"),
         step(0.5, bow, "stroke_end"), step(0.45, hand), step(0.6, HOME)),
    )  # fmt: skip


@gesture
def bow(ik: HandIK) -> GestureSpec:
    down = {**waist(pitch=0.45), **arms(pitch=-0.55, roll=0.1, elbow=1.35)}
    return GestureSpec(
        "BOW", "respect",
        "A formal bow from the waist with the arms hanging close in front of the body, held "
        "for a moment, then upright again.",
        "It is an honour to meet you.", ("respect", "social", "greeting", "whole-body"),
        (step(0.8, down, "stroke_start"), step(0.6, down, "stroke_peak", "stroke_end"),
         step(0.9, HOME)),
    )  # fmt: skip


@gesture
def chest_point(ik: HandIK) -> GestureSpec:
    seed = arm("right", pitch=-0.4, roll=-0.1, yaw=0.9, elbow=-0.5)
    near = ik.solve(
        "right",
        HandTarget((0.14, 0.01, 0.17), palm=(-0.4, 1, 0), fingers=(-1, 0.3, 0), tips=True),
        waist(),
        seed,
    )
    away = ik.solve(
        "right",
        HandTarget((0.22, -0.02, 0.17), palm=(-0.4, 1, 0), fingers=(-1, 0.3, 0), tips=True),
        waist(),
        seed,
    )
    return GestureSpec(
        "CHEST POINT", "me, myself",
        "The right hand turns back toward the body and taps its own chest twice with the "
        "fingertips.",
        "I can do that myself.", ("self", "deictic", "one-handed", "self-touch"),
        (step(0.55, away), step(0.22, near, "stroke_start", "stroke_peak"), step(0.2, away),
         step(0.22, near, "stroke_end"), step(0.6, HOME)),
    )  # fmt: skip


@gesture
def point_listener(ik: HandIK) -> GestureSpec:
    aim = {
        **arm("right", pitch=-1.3, roll=0.1, yaw=0.1, elbow=1.15, wroll=0.7),
        **waist(pitch=0.06),
    }
    push = {**aim, **arm("right", pitch=-1.4, elbow=1.35), **waist(pitch=0.1)}
    return GestureSpec(
        "POINT LISTENER", "you",
        "The right arm reaches straight out toward the listener in front, the hand pointing at "
        "them, with a small push forward on the stressed word.",
        "You are the one who should decide.", ("you", "deictic", "one-handed"),
        (step(0.5, aim, "stroke_start"), step(0.2, push, "stroke_peak"),
         step(0.45, push, "stroke_end"), step(0.65, HOME)),
    )  # fmt: skip


@gesture
def forefinger_point(ik: HandIK) -> GestureSpec:
    aim = {**arm("right", pitch=-1.2, roll=0.85, yaw=0.1, elbow=1.45, wroll=0.4, wyaw=0.15),
           **waist(yaw=-0.25)}  # fmt: skip
    far = {**aim, **arm("right", pitch=-1.3, roll=0.95), **waist(yaw=-0.3)}
    return GestureSpec(
        "FOREFINGER POINT", "direction, over there",
        "The chest turns to the right and the straight right arm points off to the side and "
        "ahead, at something over there.",
        "The station is just over there, past the bridge.", ("direction", "deictic",
                                                             "one-handed", "space"),
        (step(0.55, aim, "stroke_start"), step(0.25, far, "stroke_peak"),
         step(0.6, far, "stroke_end"), step(0.7, HOME)),
    )  # fmt: skip


@gesture
def shoulders_shrug(ik: HandIK) -> GestureSpec:
    up = {**arms(pitch=0.05, roll=0.45, yaw=0.5, elbow=0.55, wroll=-0.8),
          **waist(roll=0.12, pitch=-0.06)}  # fmt: skip
    return GestureSpec(
        "SHOULDERS SHRUG", "whatever, indifference",
        "A quick shrug: the arms lift away from the sides with the forearms turning out and "
        "the palms half up, the chest tips sideways, and everything drops back at once.",
        "Whatever, it does not matter to me.", ("indifference", "dismissive", "two-handed"),
        (step(0.35, up, "stroke_start", "stroke_peak"), step(0.35, up, "stroke_end"),
         step(0.4, HOME)),
    )  # fmt: skip


@gesture
def hands_shrug(ik: HandIK) -> GestureSpec:
    up = {**arms(pitch=-0.35, roll=0.4, yaw=1.0, elbow=-0.05, wroll=-1.45, wyaw=0.35),
          **waist(pitch=-0.07)}  # fmt: skip
    return GestureSpec(
        "HANDS SHRUG", "I don't know",
        "Both forearms swing out to the sides with the elbows near the waist and the palms "
        "turned up and open, the chest leaning back: an empty-handed 'no idea'.",
        "Honestly, I have no idea where it went.", ("uncertainty", "two-handed", "open"),
        (step(0.45, up, "stroke_start", "stroke_peak"), step(0.55, up, "stroke_end"),
         step(0.6, HOME)),
    )  # fmt: skip


@gesture
def arms_fold(ik: HandIK) -> GestureSpec:
    low = ik.solve(
        "right",
        HandTarget((0.16, 0.15, 0.06), palm=(0, 0, -1), fingers=(0, 1, 0)),
        waist(),
        arm("right", pitch=-0.5, roll=-0.1, yaw=-0.6, elbow=-0.6),
    )
    high = ik.solve("left", HandTarget((0.22, -0.16, 0.17), palm=(0, 0, -1),
                                       fingers=(0, -1, 0)), {**waist(), **low},
                    arm("left", pitch=-0.7, roll=-0.1, yaw=-0.6, elbow=-0.7))  # fmt: skip
    folded = {**low, **high, **waist(pitch=-0.05)}
    return GestureSpec(
        "ARMS FOLD", "skeptical, closed",
        "Both forearms cross in front of the chest, one above the other, and stay folded while "
        "the upper body leans back a little.",
        "Hmm, I am not convinced that will work.", ("skeptical", "closed", "two-handed"),
        (step(0.8, folded, "stroke_start", "stroke_peak"), step(0.9, folded, "stroke_end"),
         step(0.8, HOME)),
    )  # fmt: skip


@gesture
def arms_akimbo(ik: HandIK) -> GestureSpec:
    seed = arm("left", pitch=0.1, roll=0.75, yaw=-0.9, elbow=-0.2)
    hip = ik.solve("left", HandTarget((0.01, 0.165, -0.03), palm=(0, -1, 0.3), fingers=(-0.3, 0, -1),
                                      clearance=0.02), waist(), seed)  # fmt: skip
    both = {**hip, **mirror(hip), **waist(pitch=-0.04)}
    # The elbows swing out first so the hands come to the hips from the side, not through them.
    out = arms(pitch=0.0, roll=0.85, yaw=-0.4, elbow=0.2)
    return GestureSpec(
        "ARMS AKIMBO", "confident, annoyed",
        "Both hands go to the hips with the elbows pointing out to the sides, and the chest "
        "lifts slightly: a confident, impatient stance.",
        "So, are we going to do this or not?", ("confident", "annoyed", "two-handed", "stance"),
        (step(0.4, out), step(0.4, both, "stroke_start", "stroke_peak"),
         step(0.9, both, "stroke_end"), step(0.4, out), step(0.45, HOME)),
    )  # fmt: skip


@gesture
def palm_halt(ik: HandIK) -> GestureSpec:
    seed = arm("right", pitch=-1.1, roll=0.1, yaw=0.0, elbow=0.6, wroll=1.4, wyaw=1.0)
    near = ik.solve(
        "right", HandTarget((0.3, -0.12, 0.2), palm=(1, 0, 0), fingers=(0, 0, 1)), waist(), seed
    )
    far = ik.solve(
        "right", HandTarget((0.42, -0.11, 0.22), palm=(1, 0, 0), fingers=(0, 0, 1)), waist(), near
    )
    return GestureSpec(
        "PALM HALT", "stop, not allowed",
        "The right hand shoots forward with the palm facing the listener and the fingers up, "
        "a firm stop sign held at chest height.",
        "Stop right there, you cannot go in.", ("stop", "refusal", "one-handed", "palm"),
        (step(0.4, near), step(0.18, far, "stroke_start", "stroke_peak"),
         step(0.55, far, "stroke_end"), step(0.6, HOME)),
    )  # fmt: skip


@gesture
def palm_lower(ik: HandIK) -> GestureSpec:
    def hands(z: float) -> Pose:
        left = ik.solve(
            "left",
            HandTarget((0.3, 0.17, z), palm=(0, 0, -1), fingers=(1, 0.2, 0)),
            waist(),
            arm("left", pitch=-0.9, roll=0.2, elbow=0.3, wroll=1.4),
        )
        return {**left, **mirror(left), **waist(pitch=0.05)}

    high, low = hands(0.12), hands(-0.02)
    return GestureSpec(
        "PALM LOWER", "calm down",
        "Both hands, palms down, press the air down in front of the body twice, slowly, as if "
        "settling something.",
        "Okay, let us all calm down for a second.", ("calm", "soothing", "two-handed", "palm"),
        (step(0.5, high, "stroke_start"), step(0.4, low, "stroke_peak"),
         step(0.3, blend(low, high, 0.6)), step(0.4, low, "stroke_end"), step(0.6, HOME)),
    )  # fmt: skip


@gesture
def palm_offer(ik: HandIK) -> GestureSpec:
    offer = {**arm("right", pitch=-0.95, roll=0.2, yaw=0.3, elbow=0.75, wroll=-1.5, wyaw=0.3),
             **waist(pitch=0.08, yaw=0.05)}  # fmt: skip
    further = {**offer, **arm("right", pitch=-1.05, elbow=0.95), **waist(pitch=0.12, yaw=0.05)}
    return GestureSpec(
        "PALM OFFER", "here you go, offering",
        "The right hand moves forward and a little out, palm up and open, holding something "
        "out to the listener.",
        "Here you go, this one is for you.", ("offer", "giving", "one-handed", "palm"),
        (step(0.5, offer, "stroke_start"), step(0.3, further, "stroke_peak"),
         step(0.5, further, "stroke_end"), step(0.6, HOME)),
    )  # fmt: skip


@gesture
def palms_up_high(ik: HandIK) -> GestureSpec:
    def hands(z: float, x: float) -> Pose:
        left = ik.solve("left", HandTarget((x, 0.2, z), palm=(0, -0.2, 1), fingers=(1, 0.3, 0.3)),
                        waist(), arm("left", pitch=-1.1, roll=0.3, yaw=0.3, elbow=-0.2,
                                     wroll=-1.4))  # fmt: skip
        return {**left, **mirror(left)}

    lift, high = hands(0.3, 0.3), hands(0.38, 0.33)
    return GestureSpec(
        "PALMS UP-HIGH", "please, pleading",
        "Both hands rise in front of the face, palms up and open, and pump up twice: a "
        "pleading, begging 'please'.",
        "Please, please, just give me one more chance.", ("pleading", "request", "two-handed",
                                                          "palm"),
        (step(0.55, lift, "stroke_start"), step(0.25, high, "stroke_peak"), step(0.25, lift),
         step(0.25, high, "stroke_end"), step(0.7, HOME)),
    )  # fmt: skip


@gesture
def palms_expand(ik: HandIK) -> GestureSpec:
    close = ik.solve(
        "left",
        HandTarget((0.3, 0.07, 0.15), palm=(0, -1, 0), fingers=(1, 0, 0.3)),
        waist(),
        arm("left", pitch=-1.0, roll=-0.1, yaw=-0.2, elbow=0.2),
    )
    wide = arm("left", pitch=-1.05, roll=1.15, yaw=0.4, elbow=1.3, wroll=0.6, wyaw=0.5)
    start, end = {**close, **mirror(close)}, {**wide, **mirror(wide), **waist(pitch=-0.05)}
    return GestureSpec(
        "PALMS EXPAND", "vast, growth",
        "The hands start close together in front of the chest and spread out and up in a "
        "wide arc until the arms are open, palms facing out: something huge, growing.",
        "The universe is just unimaginably vast.", ("size", "growth", "two-handed", "open"),
        (step(0.55, start, "stroke_start"), step(0.6, end, "stroke_peak"),
         step(0.45, end, "stroke_end"), step(0.7, HOME)),
    )  # fmt: skip


@gesture
def arms_encompass(ik: HandIK) -> GestureSpec:
    wide = arm("left", pitch=-0.8, roll=1.35, yaw=0.5, elbow=0.9, wroll=0.2)
    round_ = arm("left", pitch=-1.2, roll=0.55, yaw=-0.35, elbow=0.45, wroll=0.3, wyaw=-0.2)
    start = {**wide, **mirror(wide), **waist(pitch=-0.04)}
    embrace = {**round_, **mirror(round_), **waist(pitch=0.08)}
    return GestureSpec(
        "ARMS ENCOMPASS", "everything, all of it",
        "Both arms open wide and then sweep forward around a huge imaginary ball in front of "
        "the body, gathering in everything.",
        "We need all of it, every single part.", ("totality", "inclusion", "two-handed",
                                                  "space"),
        (step(0.6, start, "stroke_start"), step(0.55, embrace, "stroke_peak"),
         step(0.45, embrace, "stroke_end"), step(0.7, HOME)),
    )  # fmt: skip


@gesture
def hands_divide(ik: HandIK) -> GestureSpec:
    def hands(y: float) -> Pose:
        left = ik.solve(
            "left",
            HandTarget((0.33, y, 0.12), palm=(0, -1, 0), fingers=(1, 0, 0.1)),
            waist(),
            arm("left", pitch=-1.1, roll=0.1, yaw=0.0, elbow=0.4),
        )
        return {**left, **mirror(left)}

    together, apart = hands(0.07), hands(0.33)
    return GestureSpec(
        "HANDS DIVIDE", "separate, split",
        "The hands, palms facing each other like two blades, start side by side in front of "
        "the chest and cut apart sharply to the left and right.",
        "We have to keep these two issues separate.", ("separation", "contrast", "two-handed"),
        (step(0.55, together, "stroke_start"), step(0.3, apart, "stroke_peak"),
         step(0.45, apart, "stroke_end"), step(0.6, HOME)),
    )  # fmt: skip


@gesture
def hands_unite(ik: HandIK) -> GestureSpec:
    wide = arm("left", pitch=-0.95, roll=0.95, yaw=0.3, elbow=1.0, wroll=-0.2)
    meet = ik.solve("left", HandTarget((0.33, 0.055, 0.14), palm=(0, -1, 0), fingers=(1, 0, 0.2),
                                       clearance=0.015), waist(),
                    arm("left", pitch=-1.1, roll=0.0, yaw=-0.2, elbow=0.4))  # fmt: skip
    start, end = {**wide, **mirror(wide)}, {**meet, **mirror(meet), **waist(pitch=0.06)}
    return GestureSpec(
        "HANDS UNITE", "together, union",
        "The hands start wide apart and come together in front of the chest until the palms "
        "almost touch: bringing things together.",
        "If we work together we can do this.", ("union", "together", "two-handed"),
        (step(0.6, start, "stroke_start"), step(0.45, end, "stroke_peak"),
         step(0.5, end, "stroke_end"), step(0.6, HOME)),
    )  # fmt: skip


@gesture
def palms_balance(ik: HandIK) -> GestureSpec:
    def hands(dz: float) -> Pose:
        seed = arm("left", pitch=-0.8, roll=0.3, yaw=0.3, elbow=0.1, wroll=-1.4)
        left = ik.solve(
            "left",
            HandTarget((0.3, 0.22, 0.08 + dz), palm=(0, 0, 1), fingers=(1, 0.2, 0)),
            waist(),
            seed,
        )
        right = mirror(
            ik.solve(
                "left",
                HandTarget((0.3, 0.22, 0.08 - dz), palm=(0, 0, 1), fingers=(1, 0.2, 0)),
                waist(),
                seed,
            )
        )
        return {**left, **right, **waist(roll=-0.5 * dz)}

    level, tip_l, tip_r = hands(0.0), hands(0.1), hands(-0.1)
    return GestureSpec(
        "PALMS BALANCE", "fair, weighing",
        "Both hands held out palms up like the pans of a scale, rocking up and down against "
        "each other: weighing one thing against another.",
        "On the one hand it is cheaper, on the other it is slower.", ("comparison", "weighing",
                                                                      "two-handed", "palm"),
        (step(0.5, level, "stroke_start"), step(0.35, tip_l), step(0.4, tip_r, "stroke_peak"),
         step(0.4, tip_l), step(0.35, level, "stroke_end"), step(0.6, HOME)),
    )  # fmt: skip


@gesture
def hand_chop(ik: HandIK) -> GestureSpec:
    seed = arm("right", pitch=-1.4, roll=0.2, yaw=0.0, elbow=-0.4)
    high = ik.solve(
        "right", HandTarget((0.22, -0.17, 0.42), palm=(0, 1, 0), fingers=(0.6, 0, 1)), waist(), seed
    )
    low = ik.solve(
        "right",
        HandTarget((0.38, -0.12, 0.05), palm=(0, 1, 0), fingers=(1, 0, -0.1)),
        waist(),
        arm("right", pitch=-1.1, roll=0.1, elbow=0.6),
    )
    return GestureSpec(
        "HAND CHOP", "final, enough",
        "The right hand rises beside the head like a blade, palm facing in, and chops down "
        "hard in front of the body, where it stops dead.",
        "That is final, and I do not want to hear another word.", ("finality", "emphasis",
                                                                   "one-handed"),
        (step(0.5, high, "stroke_start"), step(0.22, {**low, **waist(pitch=0.08)}, "stroke_peak"),
         step(0.45, {**low, **waist(pitch=0.08)}, "stroke_end"), step(0.6, HOME)),
    )  # fmt: skip


@gesture
def fist_punch(ik: HandIK) -> GestureSpec:
    cocked = {**ik.solve("right", HandTarget((0.12, -0.2, 0.18), palm=(0, 0, -1),
                                             fingers=(1, 0.3, 0)), waist(),
                         arm("right", pitch=-0.4, roll=0.25, yaw=0.2, elbow=-0.7,
                             wroll=1.4)), **waist(yaw=0.15)}  # fmt: skip
    hit = {**ik.solve("right", HandTarget((0.45, -0.1, 0.12), palm=(0, 0, -1),
                                          fingers=(1, 0, -0.2)), waist(yaw=-0.1),
                      arm("right", pitch=-1.3, roll=0.1, elbow=1.0, wroll=1.4)),
           **waist(yaw=-0.1, pitch=0.06)}  # fmt: skip
    return GestureSpec(
        "FIST PUNCH", "strong emphasis, determination",
        "The right hand draws back beside the chest and punches forward and slightly down "
        "with a twist of the waist, stopping hard at the end.",
        "We are absolutely going to win this.", ("emphasis", "determination", "one-handed",
                                                 "beat"),
        (step(0.5, cocked, "stroke_start"), step(0.2, hit, "stroke_peak"),
         step(0.4, hit, "stroke_end"), step(0.65, HOME)),
    )  # fmt: skip


@gesture
def arms_raise_v_shape(ik: HandIK) -> GestureSpec:
    v = arms(pitch=-2.05, roll=0.95, yaw=0.0, elbow=1.35, wroll=0.3, wyaw=0.2)
    high = {**v, **arms(pitch=-2.2, roll=0.9, elbow=1.5), **waist(pitch=-0.08)}
    return GestureSpec(
        "ARMS RAISE V-SHAPE", "victory, triumph",
        "Both arms shoot up and out above the head in a wide V, nearly straight, with the "
        "chest thrown back: a victory pose.",
        "Yes! We did it, we actually won!", ("victory", "joy", "two-handed", "celebration"),
        (step(0.7, v, "stroke_start"), step(0.25, high, "stroke_peak"),
         step(0.7, high, "stroke_end"), step(0.8, HOME)),
    )  # fmt: skip


@gesture
def arm_raise_high_level(ik: HandIK) -> GestureSpec:
    up = {**arm("right", pitch=-2.55, roll=0.35, yaw=0.1, elbow=1.4, wroll=0.2),
          **waist(roll=0.08)}  # fmt: skip
    sway_out = {**up, **arm("right", roll=0.55), **waist(roll=0.1)}
    sway_in = {**up, **arm("right", roll=0.2)}
    return GestureSpec(
        "ARM RAISE HIGH-LEVEL", "hey, over here",
        "The right arm goes straight up high above the head, like a hand raised in a crowd, "
        "and sways a little to catch attention.",
        "Hey, over here, we are over here!", ("attention", "calling", "one-handed"),
        (step(0.7, up, "stroke_start"), step(0.3, sway_out, "stroke_peak"),
         step(0.3, sway_in), step(0.3, sway_out, "stroke_end"), step(0.8, HOME)),
    )  # fmt: skip


@gesture
def hands_applause(ik: HandIK) -> GestureSpec:
    def hands(y: float) -> Pose:
        left = ik.solve("left", HandTarget((0.3, y, 0.16), palm=(0, -1, 0.1), fingers=(1, 0, 0.4),
                                           clearance=0.012), waist(),
                        arm("left", pitch=-1.0, roll=-0.05, yaw=-0.2, elbow=0.1))  # fmt: skip
        return {**left, **mirror(left)}

    open_, shut = hands(0.15), hands(0.058)
    marks = (("stroke_start",), ("stroke_peak",), (), ("stroke_end",))  # on the 1st, 2nd, 4th clap
    claps = [s for m in marks for s in (step(0.16, open_), step(0.13, shut, *m))]
    return GestureSpec(
        "HANDS APPLAUSE", "well done, applause",
        "The hands come up in front of the chest and clap four times, quickly, palms meeting "
        "in the middle.",
        "Well done, that was a fantastic performance!", ("praise", "celebration", "two-handed"),
        (step(0.4, open_), *claps, step(0.6, HOME)),
    )  # fmt: skip


@gesture
def arms_self_embrace(ik: HandIK) -> GestureSpec:
    # The lower forearm crosses first; the upper one is solved around it.
    lower = ik.solve("right", HandTarget((0.13, 0.2, 0.07), palm=(-0.6, -0.8, 0),
                                         fingers=(-0.3, 0.6, 0.3), clearance=0.02), waist(),
                     arm("right", pitch=-0.7, roll=-0.1, yaw=-0.9, elbow=-0.7))  # fmt: skip
    upper = ik.solve("left", HandTarget((0.1, -0.19, 0.2), palm=(-0.6, 0.8, 0),
                                        fingers=(-0.3, -0.6, 0.3), clearance=0.02),
                     {**waist(), **lower},
                     arm("left", pitch=-0.9, roll=-0.1, yaw=-0.9, elbow=-0.8))  # fmt: skip
    hug = {**upper, **lower, **waist(pitch=0.1)}
    rock_l = {**hug, **waist(pitch=0.12, roll=0.07)}
    rock_r = {**hug, **waist(pitch=0.12, roll=-0.07)}
    # The right arm tucks in first while the left waits above it, then the left wraps over.
    over = arm("left", pitch=-1.3, roll=0.1, yaw=-0.3, elbow=-0.1)
    tuck = {**lower, **over}
    reach = arms(pitch=-0.8, roll=0.2, yaw=0.1, elbow=0.2)  # clear of the hips on the way
    return GestureSpec(
        "ARMS SELF-EMBRACE", "cold, comfort",
        "The arms cross over the chest and wrap around the upper body, each hand holding the "
        "opposite shoulder, and the chest rocks gently from side to side, hugging itself.",
        "Brr, it is so cold out here tonight.", ("cold", "comfort", "self-touch", "two-handed"),
        (step(0.35, reach), step(0.35, tuck), step(0.35, hug, "stroke_start"),
         step(0.4, rock_l, "stroke_peak"), step(0.4, rock_r), step(0.35, hug, "stroke_end"),
         step(0.35, tuck), step(0.35, reach), step(0.45, HOME)),
    )  # fmt: skip


@gesture
def heart_clasp(ik: HandIK) -> GestureSpec:
    inner = ik.solve("left", HandTarget((0.125, 0.05, 0.17), palm=(-1, 0, 0), fingers=(0, -1, 0.4),
                                        clearance=0.02), waist(),
                     arm("left", pitch=-0.3, roll=-0.2, yaw=-0.8, elbow=-0.6))  # fmt: skip
    outer = ik.solve("right", HandTarget((0.17, 0.04, 0.16), palm=(-1, 0, 0), fingers=(0, 1, 0.4),
                                         clearance=0.012), {**waist(), **inner},
                     arm("right", pitch=-0.6, roll=-0.2, yaw=-0.8, elbow=-0.6))  # fmt: skip
    clasp = {**inner, **outer}
    lean = {**clasp, **waist(pitch=0.12, roll=-0.06)}
    # The right hand arrives and leaves from the front so it never brushes the left one.
    aside = {**inner, **arm("right", pitch=-0.6, roll=0.1, elbow=0.2)}
    return GestureSpec(
        "HEART CLASP", "sincerely, love",
        "Both hands come to the left side of the chest, one laid over the other over the "
        "heart, and the upper body bends in a little with a soft tilt.",
        "I mean it, from the bottom of my heart.", ("sincerity", "love", "self-touch",
                                                    "two-handed"),
        (step(0.55, aside), step(0.4, clasp, "stroke_start"), step(0.45, lean, "stroke_peak"),
         step(0.55, lean, "stroke_end"), step(0.35, clasp), step(0.35, aside),
         step(0.5, HOME)),
    )  # fmt: skip


@gesture
def temple_touch(ik: HandIK) -> GestureSpec:
    touch = ik.solve("right", HandTarget((0.04, -0.085, 0.4), fingers=(-0.2, 1, 0.3), palm=(1, 0, 0),
                                         tips=True, clearance=0.015), waist(),
                     arm("right", pitch=-1.2, roll=0.6, yaw=0.6, elbow=-0.7))  # fmt: skip
    flick = ik.solve(
        "right", HandTarget((0.2, -0.3, 0.45), palm=(1, 0, 0), fingers=(0, -0.3, 1)), waist(), touch
    )
    return GestureSpec(
        "TEMPLE TOUCH", "idea!, realization",
        "The right fingertips come up to the temple, rest there a beat, and then the hand "
        "springs out and up, open: a sudden idea.",
        "Wait, I have got it, I know exactly what to do!", ("idea", "thinking", "one-handed",
                                                            "self-touch"),
        (step(0.55, touch, "stroke_start"), step(0.3, touch),
         step(0.22, {**flick, **waist(pitch=-0.05)}, "stroke_peak"),
         step(0.45, {**flick, **waist(pitch=-0.05)}, "stroke_end"), step(0.7, HOME)),
    )  # fmt: skip


@gesture
def head_scratch(ik: HandIK) -> GestureSpec:
    def on_head(dy: float) -> Pose:
        return ik.solve("right", HandTarget((-0.01, -0.07 + dy, 0.51), fingers=(0, 0.6, -0.8),
                                            tips=True, clearance=0.015), waist(roll=0.1),
                        arm("right", pitch=-2.0, roll=1.0, yaw=0.7, elbow=-0.6))  # fmt: skip

    a, b = {**on_head(0.0), **waist(roll=0.1)}, {**on_head(0.03), **waist(roll=0.1)}
    return GestureSpec(
        "HEAD SCRATCH", "confused, puzzled",
        "The right hand goes up to the side of the head, elbow high, and scratches it with a "
        "few small rubs while the head tilts: a puzzled look.",
        "Hmm, I really do not understand how that happened.", ("confusion", "thinking",
                                                               "one-handed", "self-touch"),
        (step(0.7, a, "stroke_start"), step(0.2, b), step(0.2, a, "stroke_peak"), step(0.2, b),
         step(0.2, a, "stroke_end"), step(0.75, HOME)),
    )  # fmt: skip


@gesture
def chin_support(ik: HandIK) -> GestureSpec:
    chin = ik.solve("right", HandTarget((0.13, -0.01, 0.28), palm=(-0.6, 0, 0.8), fingers=(0.2, 0.4, 0.9),
                                        clearance=0.015), waist(pitch=0.08),
                    arm("right", pitch=-1.0, roll=-0.2, yaw=0.6, elbow=-0.9))  # fmt: skip
    rest = ik.solve("left", HandTarget((0.19, -0.06, 0.0), palm=(0, 0, 1), fingers=(0.1, -1, 0),
                                       clearance=0.02), {**waist(pitch=0.08), **chin},
                    arm("left", pitch=-0.6, roll=-0.1, yaw=-0.7, elbow=-0.5))  # fmt: skip
    think = {**chin, **rest, **waist(pitch=0.08)}
    nod = {**think, **waist(pitch=0.13, roll=0.04)}
    lift = arms(pitch=-0.7, roll=0.25, yaw=0.0, elbow=0.3)  # hands up in front, clear of the hips
    return GestureSpec(
        "CHIN SUPPORT", "thinking, pondering",
        "The right hand comes up under the chin, its elbow resting on the left forearm folded "
        "across the stomach, and the upper body tips forward slowly: deep in thought.",
        "Let me think about that for a moment.", ("thinking", "pondering", "two-handed",
                                                  "self-touch"),
        (step(0.4, lift), step(0.5, think, "stroke_start"), step(0.6, nod, "stroke_peak"),
         step(0.6, think, "stroke_end"), step(0.45, lift), step(0.45, HOME)),
    )  # fmt: skip


@gesture
def wrist_check_time(ik: HandIK) -> GestureSpec:
    watch = ik.solve(
        "left",
        HandTarget((0.3, -0.02, 0.12), palm=(0, 0, -1), fingers=(0.3, -1, 0), clearance=0.025),
        waist(),
        arm("left", pitch=-0.9, roll=-0.1, yaw=-0.6, elbow=-0.3, wroll=1.4),
    )
    seed = arm("right", pitch=-0.9, roll=0.1, yaw=-0.2, elbow=-0.3)
    above = ik.solve(
        "right",
        HandTarget((0.24, 0.07, 0.26), fingers=(0.1, 0.3, -1), tips=True, clearance=0.02),
        {**waist(), **watch},
        seed,
    )
    tap = ik.solve(
        "right",
        HandTarget((0.24, 0.07, 0.205), fingers=(0.1, 0.3, -1), tips=True, clearance=0.012),
        {**waist(), **watch},
        above,
    )
    look = waist(pitch=0.14)
    return GestureSpec(
        "WRIST CHECK-TIME", "hurry, late",
        "The left forearm comes up in front of the chest as if wearing a watch, the upper body "
        "bends to look, and the right index finger taps the wrist twice.",
        "Come on, we are already late, look at the time.", ("time", "hurry", "two-handed"),
        (step(0.6, {**watch, **above, **look}, "stroke_start"),
         step(0.18, {**watch, **tap, **look}, "stroke_peak"), step(0.18, {**watch, **above, **look}),
         step(0.18, {**watch, **tap, **look}), step(0.2, {**watch, **above, **look}, "stroke_end"),
         step(0.75, HOME)),
    )  # fmt: skip


@gesture
def hand_measure_up(ik: HandIK) -> GestureSpec:
    seed = arm("right", pitch=-2.0, roll=0.4, yaw=0.3, elbow=0.5, wroll=1.4)
    high = ik.solve(
        "right",
        HandTarget((0.28, -0.25, 0.52), palm=(0, 0, -1), fingers=(1, -0.2, 0)),
        waist(),
        seed,
    )
    higher = ik.solve(
        "right",
        HandTarget((0.3, -0.26, 0.62), palm=(0, 0, -1), fingers=(1, -0.2, 0)),
        waist(),
        high,
    )
    return GestureSpec(
        "HAND MEASURE-UP", "tall, high",
        "The right hand, held flat with the palm down, rises above the head and marks a "
        "height up there: this tall.",
        "He is really tall, at least this high.", ("size", "height", "one-handed"),
        (step(0.65, high, "stroke_start"), step(0.3, higher, "stroke_peak"),
         step(0.6, higher, "stroke_end"), step(0.8, HOME)),
    )  # fmt: skip


@gesture
def hand_measure_down(ik: HandIK) -> GestureSpec:
    bend = waist(pitch=0.3, yaw=-0.1)
    low = ik.solve(
        "right",
        HandTarget((0.42, -0.18, -0.05), palm=(-0.4, 0, -1), fingers=(1, 0, -0.3)),
        bend,
        arm("right", pitch=-0.8, roll=0.3, elbow=0.9, wroll=1.4),
    )
    lower = ik.solve(
        "right",
        HandTarget((0.41, -0.18, -0.13), palm=(-0.4, 0, -1), fingers=(1, 0, -0.3)),
        bend,
        low,
    )
    return GestureSpec(
        "HAND MEASURE-DOWN", "small, low",
        "The upper body bends forward and the right hand, flat with the palm down, pats the "
        "air low in front at the height of something small.",
        "The puppy was tiny, only about this big.", ("size", "small", "one-handed"),
        (step(0.7, {**low, **bend}, "stroke_start"), step(0.25, {**lower, **bend}, "stroke_peak"),
         step(0.22, {**low, **bend}), step(0.25, {**lower, **bend}, "stroke_end"),
         step(0.8, HOME)),
    )  # fmt: skip


@gesture
def hands_measure_wide(ik: HandIK) -> GestureSpec:
    def hands(y: float) -> Pose:
        left = ik.solve(
            "left",
            HandTarget((0.3, y, 0.12), palm=(0, -1, 0), fingers=(1, 0, 0.2)),
            waist(),
            arm("left", pitch=-1.2, roll=0.6, yaw=0.3, elbow=0.9),
        )
        return {**left, **mirror(left)}

    wide, wider = hands(0.36), hands(0.42)
    return GestureSpec(
        "HANDS MEASURE-WIDE", "this big",
        "Both hands, palms facing each other, spread to a wide span in front of the body and "
        "show the size with a small outward push: about this big.",
        "The fish I caught was about this big!", ("size", "width", "two-handed"),
        (step(0.6, wide, "stroke_start"), step(0.25, wider, "stroke_peak"),
         step(0.55, wider, "stroke_end"), step(0.7, HOME)),
    )  # fmt: skip


@gesture
def arms_explode(ik: HandIK) -> GestureSpec:
    fist = ik.solve("left", HandTarget((0.22, 0.085, 0.15), palm=(0, -0.3, -1), fingers=(0.6, -0.6, 0),
                                       clearance=0.02), waist(),
                    arm("left", pitch=-0.8, roll=-0.1, yaw=-0.5, elbow=-0.6))  # fmt: skip
    burst = arm("left", pitch=-1.5, roll=1.25, yaw=0.3, elbow=1.35, wroll=0.9, wyaw=0.7)
    start = {**fist, **mirror(fist), **waist(pitch=0.05)}
    boom = {**burst, **mirror(burst), **waist(pitch=-0.06)}
    return GestureSpec(
        "ARMS EXPLODE", "boom, surprise",
        "The hands gather tight in front of the chest and then burst outward and upward into "
        "wide open arms with spread palms, the chest thrown back: boom.",
        "And then, boom, the whole thing just blew up!", ("surprise", "explosion",
                                                          "two-handed", "energy"),
        # 0.35 s: a 0.25 s burst makes the baseline controller hop and fall backwards.
        (step(0.55, start), step(0.35, boom, "stroke_start", "stroke_peak"),
         step(0.5, boom, "stroke_end"), step(0.8, HOME)),
    )  # fmt: skip


@gesture
def arms_descend(ik: HandIK) -> GestureSpec:
    high = arms(pitch=-1.9, roll=0.35, yaw=0.0, elbow=1.2, wroll=1.3, wyaw=0.3)
    low = {**arms(pitch=-0.45, roll=0.3, yaw=0.0, elbow=1.2, wroll=1.3, wyaw=0.4),
           **waist(pitch=0.12)}  # fmt: skip
    return GestureSpec(
        "ARMS DESCEND", "decline, falling",
        "Both arms are raised high in front, palms down, and sink slowly all the way down in "
        "front of the body as the chest bows: going down, falling.",
        "Sales have been falling steadily all year.", ("decrease", "falling", "two-handed"),
        (step(0.8, high, "stroke_start"), step(0.55, blend(high, low, 0.5), "stroke_peak"),
         step(0.55, low, "stroke_end"), step(0.7, HOME)),
    )  # fmt: skip


@gesture
def hands_rise(ik: HandIK) -> GestureSpec:
    def hands(z: float, lean: float) -> Pose:
        left = ik.solve("left", HandTarget((0.3, 0.2, z), palm=(0, 0, 1), fingers=(1, 0.1, 0.2)),
                        waist(pitch=lean), arm("left", pitch=-0.8, roll=0.3, yaw=0.3, elbow=0.3,
                                               wroll=-1.4))  # fmt: skip
        return {**left, **mirror(left), **waist(pitch=lean)}

    low, high = hands(-0.02, 0.05), hands(0.32, -0.06)
    return GestureSpec(
        "HANDS RISE", "increase, rising",
        "Both hands, palms up, lift from low in front of the body steadily up to the height "
        "of the face, as if raising something: going up.",
        "Our numbers keep rising every single month.", ("increase", "rising", "two-handed",
                                                        "palm"),
        (step(0.5, low, "stroke_start"), step(0.45, blend(low, high, 0.55), "stroke_peak"),
         step(0.45, high, "stroke_end"), step(0.75, HOME)),
    )  # fmt: skip


@gesture
def hands_explain(ik: HandIK) -> GestureSpec:
    def hands(dy: float, dz: float, turn: float) -> Pose:
        seed = arm("left", pitch=-0.9, roll=0.2, yaw=0.1, elbow=0.2, wroll=-0.8)
        left = ik.solve("left", HandTarget((0.3, 0.13 + dy, 0.1 + dz), palm=(0, -1, 1 + turn),
                                           fingers=(1, 0.1, 0)), waist(), seed)  # fmt: skip
        return {**left, **mirror(left)}

    ready, beat, back = hands(0.0, 0.0, 0.0), hands(0.06, -0.05, 1.0), hands(0.0, 0.02, -0.3)
    return GestureSpec(
        "HANDS EXPLAIN", "let me explain",
        "Both hands in front of the chest, palms half up and facing each other, open outward "
        "and down in three small beats, laying out the points of an explanation.",
        "Let me explain how this works, step by step.", ("explanation", "beat", "two-handed"),
        (step(0.5, ready, "stroke_start"), step(0.22, beat), step(0.22, back),
         step(0.22, beat, "stroke_peak"), step(0.22, back), step(0.22, beat, "stroke_end"),
         step(0.7, HOME)),
    )  # fmt: skip


@gesture
def hands_reveal(ik: HandIK) -> GestureSpec:
    close = ik.solve("left", HandTarget((0.26, 0.08, 0.2), palm=(0, -1, 0), fingers=(0.6, 0, 1),
                                        clearance=0.02), waist(),
                     arm("left", pitch=-1.0, roll=-0.1, yaw=-0.3, elbow=-0.5))  # fmt: skip
    out = arm("left", pitch=-0.75, roll=0.95, yaw=0.6, elbow=1.35, wroll=-1.3, wyaw=0.4)
    start = {**close, **mirror(close), **waist(pitch=0.03)}
    tada = {**out, **mirror(out), **waist(pitch=-0.08)}
    return GestureSpec(
        "HANDS REVEAL", "present, ta-da",
        "The hands start together in front of the chest and sweep apart and down into an "
        "open, palms-up presentation to either side: ta-da.",
        "And here it is, ta-da, the brand new design!", ("presentation", "reveal",
                                                         "two-handed", "open"),
        (step(0.5, start), step(0.3, tada, "stroke_start", "stroke_peak"),
         step(0.6, tada, "stroke_end"), step(0.75, HOME)),
    )  # fmt: skip


@gesture
def fingers_beckon(ik: HandIK) -> GestureSpec:
    out = {**arm("right", pitch=-0.95, roll=0.15, yaw=0.25, elbow=0.45, wroll=-1.5, wyaw=0.25),
           **waist(pitch=0.04)}  # fmt: skip
    curl = {**out, **arm("right", elbow=0.15, wyaw=-1.2)}
    # No fingers on the G1: the whole hand curls up toward the body at the wrist instead.
    return GestureSpec(
        "FINGERS BECKON", "come here",
        "The right hand reaches forward palm up and curls back toward the body at the wrist "
        "three times, with a little pull of the forearm: come here.",
        "Come here, come closer, I want to show you something.", ("invitation", "calling",
                                                                  "one-handed"),
        (step(0.5, out, "stroke_start"), step(0.22, curl), step(0.2, out),
         step(0.22, curl, "stroke_peak"), step(0.2, out), step(0.22, curl, "stroke_end"),
         step(0.65, HOME)),
    )  # fmt: skip


# ----------------------------------------------------------------------------- the library


# The labels the issue requires (SeG naming); build_library checks they are all there.
REQUIRED_LABELS = (
    "HAND WAVE", "ARMS WELCOME", "ARM GRATITUDE", "BOW", "CHEST POINT", "POINT LISTENER",
    "FOREFINGER POINT", "SHOULDERS SHRUG", "HANDS SHRUG", "ARMS FOLD", "ARMS AKIMBO",
    "PALM HALT", "PALM LOWER", "PALM OFFER", "PALMS UP-HIGH", "PALMS EXPAND", "ARMS ENCOMPASS",
    "HANDS DIVIDE", "HANDS UNITE", "PALMS BALANCE", "HAND CHOP", "FIST PUNCH",
    "ARMS RAISE V-SHAPE", "ARM RAISE HIGH-LEVEL", "HANDS APPLAUSE", "ARMS SELF-EMBRACE",
    "HEART CLASP", "TEMPLE TOUCH", "HEAD SCRATCH", "CHIN SUPPORT", "WRIST CHECK-TIME",
    "HAND MEASURE-UP", "HAND MEASURE-DOWN", "HANDS MEASURE-WIDE", "ARMS EXPLODE",
    "ARMS DESCEND", "HANDS RISE", "HANDS EXPLAIN", "HANDS REVEAL", "FINGERS BECKON",
)  # fmt: skip

BUILTIN_VALIDATION = ValidationOptions(require_home=True, duration_range=DURATION_RANGE)


def specs(ik: HandIK | None = None) -> list[GestureSpec]:
    """Every authored gesture, in library order (IK solved on the way)."""
    ik = ik or HandIK()
    return [author(ik) for author in _AUTHORS]


def build_library() -> GestureLibrary:
    """The built-in library, generated from the authoring code (nothing read from disk)."""
    library = GestureLibrary()
    for number, spec in enumerate(specs(), start=1):
        library.add(spec.entry(index=f"G1-{number:03d}"))
    missing = [label for label in REQUIRED_LABELS if label not in library.labels]
    if missing:
        raise RuntimeError(f"the built-in library lacks the labels {missing}")
    return library


def main(argv: list[str] | None = None) -> int:
    """Regenerate gesture/data/library/ and print the validation of every clip."""
    args = sys.argv[1:] if argv is None else argv
    force = "--force" in args
    library = build_library()
    report = library.validate(BUILTIN_VALIDATION, progress=lambda r: print(
        f"{r.name:28s} {r.duration:4.2f} s  {r.summary()}", flush=True))  # fmt: skip
    print(report.metrics())
    if not report.ok and not force:
        print("not written: fix the gestures above (or pass --force)", file=sys.stderr)
        return 1
    print(library.save(BUILTIN_LIBRARY))
    return 0


if __name__ == "__main__":
    sys.exit(main())
