"""The built-in G1 gesture library, built from its keyframe data (data/builtin_gestures.json).

Authored for g1talk (no dataset involved), so the library ships with the package. Each gesture
is its SeG-style metadata and a list of steps, each a keyframe pose reached `dt` seconds after
the previous one, played with minimum-jerk timing from the home pose back to the home pose.
Phase marks come from the steps they are written on. The G1 has fixed rubber hands and no
fingers: finger gestures (pointing, beckoning, counting) are carried by the wrist and forearm.

In the data file a gesture names its poses in order (`poses`, each may use the ones above it)
and lists its `steps` as `[dt, pose, mark, ...]`. A pose is written as

    "name"                          a pose named above; "home" is the home pose
    [pose, pose, ...]               the poses merged, later joints winning
    {"left_arm": {angles}}          one arm (gesture.library.poses.arm; the left arm's sign
    {"right_arm": {angles}}           convention for both sides): pitch roll yaw elbow wroll
                                      wpitch wyaw
    {"arms": {angles}}              both arms mirrored
    {"waist": {angles}}             yaw roll pitch (all three, 0 where not given)
    {"mirror": pose}                left and right swapped
    {"blend": [pose, pose, s]}      a fraction s of the way from the first to the second
    {"ik": {"side", "point", "palm", "fingers", "tips", "clearance", "base", "seed"}}
                                    the arm of `side` reaching a hand target (HandIK), with the
                                    rest of the body at `base`, starting from `seed`

Numbers are the exact floats the clips were built with. `python -m gesture.library.authoring`
rebuilds the library, validates every clip and writes data/builtin/.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path

from control.motion import Keyframe, animate
from gesture.library.entry import PHASE_NAMES, GestureEntry, PhaseMarks, label_stem
from gesture.library.hand_ik import HandIK, HandTarget
from gesture.library.model import BUILTIN_LIBRARY, GestureLibrary
from gesture.library.poses import HOME, Pose, arm, arms, blend, mirror, waist
from gesture.library.validation import BUILTIN_VALIDATION

BUILTIN_GESTURES = Path(__file__).parent / "data" / "builtin_gestures.json"

# The labels the built-in library must have (SeG naming); build_library checks they are there.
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


class GestureDataError(ValueError):
    """A gesture in the keyframe data that cannot be built (the message says where)."""


# ----------------------------------------------------------------------------- gesture specs


@dataclass(frozen=True)
class Step:
    """Reach `pose` `dt` seconds after the previous keyframe; `marks` name phases at that time."""

    dt: float
    pose: Pose
    marks: tuple[str, ...] = ()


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
    source: str = ""
    variant: int = 1
    lead: float = 0.15
    tail: float = 0.15

    @property
    def name(self) -> str:
        return f"{label_stem(self.label)}-{self.variant}"

    def keyframes(self) -> tuple[list[Keyframe], PhaseMarks]:
        if self.steps[-1].pose:
            raise GestureDataError(f"{self.name}: the last step must return to the home pose")
        frames = [Keyframe(0.0), Keyframe(self.lead)]
        marks = {"prep_start": self.lead}
        t = self.lead
        for s in self.steps:
            if s.dt <= 0:
                raise GestureDataError(f"{self.name}: step durations must be positive")
            t += s.dt
            frames.append(Keyframe(round(t, 6), dict(s.pose)))
            for mark in s.marks:
                if mark in marks or mark not in PHASE_NAMES[1:4]:
                    raise GestureDataError(f"{self.name}: mark {mark!r} repeated or unknown")
                marks[mark] = t
        marks["retract_end"] = t
        frames.append(Keyframe(round(t + self.tail, 6)))
        missing = [n for n in PHASE_NAMES if n not in marks]
        if missing:
            raise GestureDataError(f"{self.name}: steps lack the phase marks {missing}")
        return frames, PhaseMarks(**{n: round(marks[n], 4) for n in PHASE_NAMES})

    def entry(self, index: str = "") -> GestureEntry:
        frames, phases = self.keyframes()
        motion = animate(frames, name=self.name)
        return GestureEntry(
            name=self.name, label=self.label, motion=motion, phases=phases,
            meaning=self.meaning, description=self.description, example=self.example,
            index=index, source=self.source, tags=self.tags,
            phases_from="authored",
        )  # fmt: skip


# ----------------------------------------------------------------------------- pose expressions

_ANGLE_POSES = {
    "left_arm": lambda angles: arm("left", **angles),
    "right_arm": lambda angles: arm("right", **angles),
    "arms": lambda angles: arms(**angles),
    "waist": lambda angles: waist(**angles),
}


class PoseBuilder:
    """Evaluates the pose expressions of the data file; solves hand targets with one HandIK.

    The HandIK (which compiles the robot model) is made on the first hand target, so gestures
    written in joint angles alone build without it.
    """

    def __init__(self, ik: HandIK | None = None):
        self._ik = ik

    @property
    def ik(self) -> HandIK:
        if self._ik is None:
            self._ik = HandIK()
        return self._ik

    def pose(self, expr, named: dict[str, Pose], where: str) -> Pose:
        """The pose an expression stands for; `named` holds the poses defined above it."""
        if isinstance(expr, str):
            if expr == "home":
                return HOME
            if expr not in named:
                raise GestureDataError(f"{where}: no pose named {expr!r} above this one")
            return named[expr]
        if isinstance(expr, list):
            merged: Pose = {}
            for part in expr:
                merged.update(self.pose(part, named, where))
            return merged
        if not isinstance(expr, dict) or len(expr) != 1:
            raise GestureDataError(f"{where}: a pose is a name, a list or a one-key object")
        kind, value = next(iter(expr.items()))
        if kind in _ANGLE_POSES:
            try:
                return _ANGLE_POSES[kind](value)
            except TypeError as exc:
                raise GestureDataError(f"{where}: {kind}: {exc}") from None
        if kind == "mirror":
            return mirror(self.pose(value, named, where))
        if kind == "blend":
            a, b, s = value
            return blend(self.pose(a, named, where), self.pose(b, named, where), s)
        if kind == "ik":
            return self._solve(value, named, where)
        raise GestureDataError(f"{where}: unknown pose kind {kind!r}")

    def _solve(self, spec: dict, named: dict[str, Pose], where: str) -> Pose:
        target = HandTarget(
            point=tuple(spec["point"]),
            palm=tuple(spec["palm"]) if "palm" in spec else None,
            fingers=tuple(spec["fingers"]) if "fingers" in spec else None,
            tips=spec.get("tips", False),
            clearance=spec.get("clearance", HandTarget.clearance),
        )
        base = self.pose(spec["base"], named, where)
        seed = self.pose(spec["seed"], named, where) if "seed" in spec else None
        return self.ik.solve(spec["side"], target, base, seed)


# ----------------------------------------------------------------------------- the library


def load_gesture_data(path: Path = BUILTIN_GESTURES) -> dict:
    """The keyframe data file: {"source": ..., "gestures": [...]}."""
    with Path(path).open(encoding="utf-8") as f:
        return json.load(f)


def gesture_spec(item: dict, source: str, builder: PoseBuilder) -> GestureSpec:
    """One gesture of the data file, its poses evaluated in order (hand targets solved)."""
    label = item["label"]
    named: dict[str, Pose] = {}
    for name, expr in item["poses"].items():
        named[name] = builder.pose(expr, named, f"{label}, pose {name!r}")
    steps = []
    for number, (dt, expr, *marks) in enumerate(item["steps"], start=1):
        steps.append(Step(dt, builder.pose(expr, named, f"{label}, step {number}"), tuple(marks)))
    return GestureSpec(label, item["meaning"], item["description"], item["example"],
                       tuple(item["tags"]), tuple(steps), source=source)  # fmt: skip


def specs(ik: HandIK | None = None, data: dict | None = None) -> list[GestureSpec]:
    """Every authored gesture, in library order (IK solved on the way)."""
    data = data if data is not None else load_gesture_data()
    builder = PoseBuilder(ik)
    return [gesture_spec(item, data["source"], builder) for item in data["gestures"]]


def spec(label: str, ik: HandIK | None = None) -> GestureSpec:
    """The authored gesture of one label (only its own hand targets are solved)."""
    data = load_gesture_data()
    for item in data["gestures"]:
        if item["label"] == label:
            return gesture_spec(item, data["source"], PoseBuilder(ik))
    raise GestureDataError(f"{BUILTIN_GESTURES.name} has no gesture labelled {label!r}")


def build_library() -> GestureLibrary:
    """The built-in library, generated from the keyframe data (no clip read from disk)."""
    library = GestureLibrary()
    for number, gesture in enumerate(specs(), start=1):
        library.add(gesture.entry(index=f"G1-{number:03d}"))
    missing = [label for label in REQUIRED_LABELS if label not in library.labels]
    if missing:
        raise GestureDataError(f"the built-in library lacks the labels {missing}")
    return library


def main(argv: list[str] | None = None) -> int:
    """Regenerate data/builtin/ and print the validation of every clip."""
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
