"""The semantic gesture library: SeG-schema entries with G1 clips and gesture phase marks.

A library is a directory:

    gestures.jsonl     one JSON object per line and entry (the SeG columns, tags, phase marks)
    clips/NAME.npz     the entry's G1Motion (control/motion/g1motion.py format)

Entries follow the SeG list's schema (Semantics-Aware Index, Copyright Source, Label,
Description, Contextual Meaning, Example). One label can have several clips (SeG has 544 BVH
files for 208 rows); each clip is one entry named `<LABEL_WITH_UNDERSCORES>-<k>`.

Phase marks (prep start, stroke start, stroke peak, stroke end, retract end, in seconds) come
from the authoring keyframes for the built-in library and from `detect_phases` (hand speed and
displacement from rest, via forward kinematics of the G1) for imported clips. Marks written in
gestures.jsonl override the detection; remove them from a line to have them detected on load.

`import_seg` turns a user's own copy of the SeG dataset into such a directory. SeG may not be
redistributed (FACTS.md), so a library is never written inside the g1talk source tree.
"""

from __future__ import annotations

import itertools
import json
import os
import re
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path

import mujoco
import numpy as np

from control.clearance import SelfCollisionChecker  # noqa: F401 (part of this module's API)
from control.errors import UserError
from control.joints import home_pose
from control.motion import REFERENCE_FPS, G1Motion, MotionError

METADATA_FILE = "gestures.jsonl"
CLIP_DIR = "clips"
BUILTIN_LIBRARY = Path(__file__).parent / "data" / "builtin"
PHASE_NAMES = ("prep_start", "stroke_start", "stroke_peak", "stroke_end", "retract_end")
PHASE_SOURCES = ("authored", "auto", "manual")
LIMIT_MARGIN = 0.05  # fraction of each joint range a library clip keeps clear at both ends

SEG_SHEET = "sg_list"
SEG_LIST_FILE = "SeG_list.xlsx"
SEG_COLUMNS = ("Semantics-Aware Index", "Copyright Source", "Label", "Description",
               "Contextual Meaning", "Example")  # fmt: skip
_SOURCE_MARK = re.compile(r"\s*\[\s*\d+\s*\]\s*$")
_SEG_CLIP_NAME = re.compile(r"^(?P<label>.+)-(?P<k>\d+)$")
_NAME_OK = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+\-]*$")


class LibraryError(UserError):
    """A library directory, metadata line, clip or SeG file that cannot be used."""


# ----------------------------------------------------------------------------- labels


def normalize_label(text: str) -> str:
    """`' hand  wave [1] '` -> `'HAND WAVE'`: SeG source mark stripped, spaces collapsed, upper."""
    return " ".join(_SOURCE_MARK.sub("", str(text)).split()).upper()


def label_stem(label: str) -> str:
    """The SeG file-name form of a label: spaces become underscores (`ARMS_WELCOME`)."""
    return normalize_label(label).replace(" ", "_")


# ----------------------------------------------------------------------------- entries


@dataclass(frozen=True)
class PhaseMarks:
    """Gesture phases in seconds from the clip start (McNeill/Kita phases)."""

    prep_start: float
    stroke_start: float
    stroke_peak: float
    stroke_end: float
    retract_end: float

    def as_tuple(self) -> tuple[float, ...]:
        return tuple(getattr(self, n) for n in PHASE_NAMES)

    def to_dict(self) -> dict[str, float]:
        return {n: round(float(getattr(self, n)), 4) for n in PHASE_NAMES}

    @classmethod
    def from_dict(cls, values: dict, where: str) -> PhaseMarks:
        if not isinstance(values, dict):
            raise LibraryError(f"{where}: 'phases' must be an object with {', '.join(PHASE_NAMES)}")
        missing = [n for n in PHASE_NAMES if n not in values]
        if missing:
            raise LibraryError(f"{where}: phases lack {', '.join(missing)}")
        try:
            return cls(**{n: float(values[n]) for n in PHASE_NAMES})
        except (TypeError, ValueError):
            raise LibraryError(f"{where}: phase marks must be numbers (seconds)") from None

    def problems(self, duration: float) -> list[str]:
        """What is wrong with these marks for a clip of `duration` seconds (empty: fine)."""
        values = self.as_tuple()
        out = []
        if not all(np.isfinite(values)):
            out.append("phase marks must be finite")
        elif any(b < a - 1e-6 for a, b in itertools.pairwise(values)):
            out.append("phase marks must not decrease: " + ", ".join(
                f"{n}={v:.2f}" for n, v in zip(PHASE_NAMES, values)))  # fmt: skip
        elif values[0] < -1e-6 or values[-1] > duration + 1e-6:
            out.append(f"phase marks must lie within the clip [0, {duration:.2f}] s")
        return out


@dataclass
class GestureEntry:
    """One gesture clip with its SeG metadata and phase marks."""

    name: str  # unique in a library; also the clip file stem, e.g. HAND_WAVE-1
    label: str  # normalized SeG label, e.g. HAND WAVE
    motion: G1Motion
    phases: PhaseMarks
    meaning: str = ""  # SeG "Contextual Meaning"
    description: str = ""
    example: str = ""  # an example sentence the gesture goes with
    index: str = ""  # SeG "Semantics-Aware Index"
    source: str = ""  # SeG "Copyright Source", or who authored the clip
    tags: tuple[str, ...] = ()
    phases_from: str = "auto"  # authored (keyframes) | auto (detect_phases) | manual (edited)

    @property
    def duration(self) -> float:
        return self.motion.duration

    @property
    def clip_path(self) -> str:
        return f"{CLIP_DIR}/{self.name}.npz"

    def metadata(self) -> dict:
        """The entry's line in gestures.jsonl (without the clip itself)."""
        return {
            "name": self.name,
            "label": self.label,
            "index": self.index,
            "description": self.description,
            "meaning": self.meaning,
            "example": self.example,
            "source": self.source,
            "tags": list(self.tags),
            "clip": self.clip_path,
            "duration_s": round(self.duration, 4),
            "phases": self.phases.to_dict(),
            "phases_from": self.phases_from,
        }


# ----------------------------------------------------------------------------- forward kinematics


class HandKinematics:
    """Hand points of the G1 for each frame of a motion, in the pelvis frame (FK of the model)."""

    # A point in the middle of the rubber hand, in the wrist-yaw link frame (the hand's body).
    HAND_POINT = np.array([0.08, 0.0, 0.0])

    def __init__(self, model: mujoco.MjModel | None = None):
        from control.robot import RobotIndex, load_model

        self.model = model if model is not None else load_model()
        self.data = mujoco.MjData(self.model)
        self.index = RobotIndex.of(self.model)

    def hand_points(self, joint_pos: np.ndarray) -> np.ndarray:
        """(T, 2, 3) left and right hand points for joint angles (T, 29), pelvis at the origin."""
        m, d = self.model, self.data
        out = np.empty((len(joint_pos), 2, 3))
        d.qpos[:] = 0.0
        d.qpos[3] = 1.0  # the pelvis frame: hand motion from walking or swaying does not count
        for k, q in enumerate(joint_pos):
            d.qpos[self.index.qpos_adr] = q
            mujoco.mj_kinematics(m, d)
            for h, body in enumerate(self.index.hands):
                out[k, h] = d.xpos[body] + d.xmat[body].reshape(3, 3) @ self.HAND_POINT
        return out


def _smooth(x: np.ndarray, width: int) -> np.ndarray:
    if width <= 1 or len(x) < width:
        return x
    kernel = np.ones(width) / width
    padded = np.pad(x, (width // 2, width - 1 - width // 2), mode="edge")
    return np.convolve(padded, kernel, mode="valid")


def _settled(speed: np.ndarray, order: Iterable[int], start: int) -> int | None:
    """First frame from `start` on (in scan order) where the hand has nearly stopped (15 % of
    the peak speed so far) or slows through a local minimum below half of that peak."""
    peak, started, n = 0.0, False, len(speed)
    for k in order:
        peak = max(peak, float(speed[k]))
        started = started or k == start
        if not started or k <= 0 or k >= n - 1:
            continue
        if speed[k] <= 0.15 * peak:
            return k
        if speed[k] <= 0.5 * peak and speed[k] < speed[k - 1] and speed[k] < speed[k + 1]:
            return k
    return None


def detect_phases(motion: G1Motion, kinematics: HandKinematics | None = None) -> PhaseMarks:
    """Phase marks from hand displacement from the rest pose (first frame) and hand speed.

    prep start / retract end: where the hands leave and come back to rest (the movement onset
    before 10 % of the peak displacement, and the stop after it); stroke start / end: where the
    approach to the gesture space has slowed down after passing half of the peak displacement
    (and the mirror of that before the retraction); stroke peak: where the fastest movement of
    the stroke lands (the hit of a chop, the end of a push), or the start of a held stroke.
    The same meaning as the authored marks of the built-in library.
    """
    kin = kinematics or HandKinematics()
    fps = motion.fps
    pts = kin.hand_points(motion.joint_pos)
    disp = np.linalg.norm(pts - pts[:1], axis=2).max(axis=1)
    speed = np.linalg.norm(np.gradient(pts, 1.0 / fps, axis=0), axis=2).max(axis=1)
    width = max(1, round(0.1 * fps))
    disp, speed = _smooth(disp, width), _smooth(speed, width)
    n = len(disp)
    dmax, vmax = float(disp.max()), float(speed.max())
    if n < 5 or dmax < 0.03:  # the hands barely move: spread the phases evenly
        t = motion.duration
        return PhaseMarks(0.0, 0.25 * t, 0.5 * t, 0.75 * t, t)

    def above(fraction: float) -> np.ndarray:
        return np.flatnonzero(disp >= fraction * dmax)

    i10, i50 = above(0.1), above(0.5)
    still = speed < 0.05 * vmax
    prep = int(i10[0])
    while prep > 0 and not still[prep]:
        prep -= 1
    retract = int(i10[-1])
    while retract < n - 1 and not still[retract]:
        retract += 1
    s_start = _settled(speed, range(prep, retract + 1), int(i50[0]))
    s_end = _settled(speed, range(retract, prep - 1, -1), int(i50[-1]))
    if s_start is None or s_end is None or s_end < s_start:
        i80 = above(0.8)
        s_start, s_end = int(i80[0]), int(i80[-1])
    fastest = s_start + int(np.argmax(speed[s_start : s_end + 1]))
    if speed[fastest] >= 0.25 * vmax:  # a moving stroke: its peak is where that movement lands
        peak = _settled(speed, range(fastest, s_end + 1), fastest) or s_end
    else:  # a held stroke: the moment the hand arrives
        peak = s_start
    idx = np.maximum.accumulate(np.array([prep, s_start, peak, s_end, retract]))
    return PhaseMarks(*(float(i) / fps for i in idx))


# ----------------------------------------------------------------------------- validation


@dataclass
class EntryReport:
    """Validation of one entry."""

    name: str
    label: str
    duration: float
    limit_violations: list[str] = field(default_factory=list)
    self_collision_frames: int = 0
    collision_pairs: set[tuple[str, str]] = field(default_factory=set)
    fell: bool | None = None  # None: not simulated
    fall_time: float | None = None
    problems: list[str] = field(default_factory=list)  # phases, home pose, duration

    @property
    def ok(self) -> bool:
        return (not self.limit_violations and not self.self_collision_frames
                and not self.fell and not self.problems)  # fmt: skip

    def summary(self) -> str:
        if self.ok:
            return "ok"
        parts = list(self.problems) + self.limit_violations[:2]
        if self.self_collision_frames:
            pairs = ", ".join(f"{a}/{b}" for a, b in sorted(self.collision_pairs)[:3])
            parts.append(f"self-collision in {self.self_collision_frames} frames ({pairs})")
        if self.fell:
            parts.append(f"the robot fell at {self.fall_time:.2f} s")
        return "; ".join(parts)


@dataclass
class LibraryReport:
    entries: list[EntryReport]

    @property
    def ok(self) -> bool:
        return all(e.ok for e in self.entries)

    def metrics(self) -> dict:
        """The `bench library` metrics (limit_violations counts entry-joint pairs)."""
        durations = [e.duration for e in self.entries]
        return {
            "entries": len(self.entries),
            "labels": len({e.label for e in self.entries}),
            "limit_violations": sum(len(e.limit_violations) for e in self.entries),
            "self_collision_frames": sum(e.self_collision_frames for e in self.entries),
            "falls": sum(bool(e.fell) for e in self.entries),
            "mean_duration_s": round(float(np.mean(durations)), 3) if durations else 0.0,
        }


@dataclass(frozen=True)
class ValidationOptions:
    margin: float = LIMIT_MARGIN
    simulate: bool = True  # run every clip through the sim with `controller` and count falls
    controller: str = "baseline"
    require_home: bool = False  # clips must start and end at the home pose (built-in library)
    home_tolerance: float = 0.02  # rad
    duration_range: tuple[float, float] | None = None  # s, e.g. (1.2, 4.0) for the built-in


def validate_entry(entry: GestureEntry, options: ValidationOptions = ValidationOptions(),
                   checker: SelfCollisionChecker | None = None) -> EntryReport:  # fmt: skip
    """Joint limits (with margin), self-collision per frame, phases, and optionally a rollout."""
    from control.robot import joint_limits

    m = entry.motion
    report = EntryReport(entry.name, entry.label, m.duration)
    report.limit_violations = m.validate(joint_limits(), options.margin)
    checker = checker or SelfCollisionChecker()
    report.self_collision_frames, report.collision_pairs = checker.colliding_frames(m)
    report.problems += entry.phases.problems(m.duration)
    if options.require_home:
        home = home_pose()
        for where, q in (("start", m.joint_pos[0]), ("end", m.joint_pos[-1])):
            err = float(np.abs(q - home).max())
            if err > options.home_tolerance:
                report.problems.append(f"does not {where} at the home pose ({err:.3f} rad off)")
    if options.duration_range is not None:
        lo, hi = options.duration_range
        if not lo - 1e-6 <= m.duration <= hi + 1e-6:
            report.problems.append(f"lasts {m.duration:.2f} s, outside {lo}-{hi} s")
    if options.simulate:
        from control.rollout import make_controller, rollout
        from control.sim import G1Sim

        sim = G1Sim()
        result = rollout(m, sim, make_controller(options.controller, sim))
        report.fell = bool(result.fell or result.unstable)
        report.fall_time = result.fall_time if result.fell else (
            float(result.times[-1]) if result.unstable and len(result.times) else None)  # fmt: skip
    return report


# ----------------------------------------------------------------------------- the library


@dataclass
class GestureLibrary:
    """Gesture entries in order, looked up by name or label."""

    entries: list[GestureEntry] = field(default_factory=list)
    root: Path | None = None  # the directory it was loaded from, if any

    def __post_init__(self) -> None:
        names = [e.name for e in self.entries]
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise LibraryError(f"duplicate entry names in the library: {', '.join(dupes)}")

    # -- access
    def __iter__(self) -> Iterator[GestureEntry]:
        return iter(self.entries)

    def __len__(self) -> int:
        return len(self.entries)

    def __contains__(self, label_or_name: str) -> bool:
        return bool(self.lookup(label_or_name))

    @property
    def labels(self) -> list[str]:
        """Distinct labels in library order."""
        return list(dict.fromkeys(e.label for e in self.entries))

    def lookup(self, label_or_name: str) -> list[GestureEntry]:
        """Every clip of a label (`HAND WAVE`, `hand wave [1]`), or the entry of that name."""
        by_name = [e for e in self.entries if e.name == label_or_name]
        if by_name:
            return by_name
        label = normalize_label(label_or_name)
        return [e for e in self.entries if e.label == label]

    def get(self, label_or_name: str) -> GestureEntry:
        """The first clip of a label or the named entry; LibraryError with suggestions if none."""
        found = self.lookup(label_or_name)
        if found:
            return found[0]
        import difflib

        close = difflib.get_close_matches(normalize_label(label_or_name), self.labels, n=3,
                                          cutoff=0.5)  # fmt: skip
        hint = f"; did you mean {', '.join(close)}?" if close else " (`g1talk library list`)"
        where = f" in {self.root}" if self.root else ""
        raise LibraryError(f"no gesture labelled {label_or_name!r}{where}{hint}")

    def add(self, entry: GestureEntry) -> GestureEntry:
        if any(e.name == entry.name for e in self.entries):
            raise LibraryError(f"the library already has an entry named {entry.name}")
        if not _NAME_OK.match(entry.name):
            raise LibraryError(f"entry name {entry.name!r} is not a safe file name")
        self.entries.append(entry)
        return entry

    def next_name(self, label: str) -> str:
        """`LABEL_STEM-k` with the smallest k not used yet (SeG's clip naming)."""
        stem = label_stem(label)
        used = {e.name for e in self.entries}
        k = 1
        while f"{stem}-{k}" in used:
            k += 1
        return f"{stem}-{k}"

    # -- checks
    def validate(self, options: ValidationOptions = ValidationOptions(),
                 progress: Callable[[EntryReport], None] | None = None) -> LibraryReport:  # fmt: skip
        checker = SelfCollisionChecker()
        reports = []
        for entry in self.entries:
            reports.append(validate_entry(entry, options, checker))
            if progress is not None:
                progress(reports[-1])
        return LibraryReport(reports)

    # -- files
    @classmethod
    def load(cls, path: str | Path) -> GestureLibrary:
        """Read a library directory; any problem raises LibraryError naming the file and line."""
        root = Path(path)
        meta = root / METADATA_FILE
        if not root.is_dir():
            raise LibraryError(f"gesture library directory not found: {root}")
        if not meta.is_file():
            raise LibraryError(f"{root} is not a gesture library: it has no {METADATA_FILE}")
        kin: HandKinematics | None = None
        entries = []
        names: dict[str, int] = {}
        with meta.open(encoding="utf-8") as f:
            lines = f.readlines()
        for number, line in enumerate(lines, start=1):
            if not line.strip():
                continue
            where = f"{meta}:{number}"
            try:
                row = json.loads(line)
            except json.JSONDecodeError as exc:
                raise LibraryError(f"{where}: not valid JSON ({exc.msg})") from None
            if not isinstance(row, dict):
                raise LibraryError(f"{where}: each line must be a JSON object")
            entry, needs_phases = _entry_from_row(row, root, where)
            if entry.name in names:
                raise LibraryError(f"{where}: entry name {entry.name} already used on line "
                                   f"{names[entry.name]}")  # fmt: skip
            names[entry.name] = number
            if needs_phases:
                kin = kin or HandKinematics()
                entry.phases = detect_phases(entry.motion, kin)
            else:
                bad = entry.phases.problems(entry.duration)
                if bad:
                    raise LibraryError(f"{where}: {bad[0]}")
            entries.append(entry)
        if not entries:
            raise LibraryError(f"{meta} has no entries")
        return cls(entries, root)

    def save(self, path: str | Path) -> Path:
        """Write the directory (clips, then the metadata); clips of removed entries are deleted."""
        root = Path(path)
        clips = root / CLIP_DIR
        clips.mkdir(parents=True, exist_ok=True)
        keep = set()
        for entry in self.entries:
            target = root / entry.clip_path
            entry.motion.save(target)
            keep.add(target.name)
        for old in clips.glob("*.npz"):
            if old.name not in keep:
                old.unlink()
        tmp = root / (METADATA_FILE + ".tmp")
        with tmp.open("w", encoding="utf-8") as f:
            for entry in self.entries:
                f.write(json.dumps(entry.metadata(), ensure_ascii=False) + "\n")
        os.replace(tmp, root / METADATA_FILE)
        self.root = root
        return root


def _text(row: dict, key: str, where: str, required: bool = False) -> str:
    value = row.get(key, "")
    if value is None:
        value = ""
    if not isinstance(value, str | int | float):
        raise LibraryError(f"{where}: {key!r} must be text")
    value = str(value).strip()
    if required and not value:
        raise LibraryError(f"{where}: {key!r} is missing or empty")
    return value


def _entry_from_row(row: dict, root: Path, where: str) -> tuple[GestureEntry, bool]:
    name = _text(row, "name", where, required=True)
    if not _NAME_OK.match(name):
        raise LibraryError(f"{where}: entry name {name!r} is not a safe file name")
    label = normalize_label(_text(row, "label", where, required=True))
    clip_rel = _text(row, "clip", where) or f"{CLIP_DIR}/{name}.npz"
    clip = (root / clip_rel).resolve()
    if root.resolve() not in clip.parents:
        raise LibraryError(f"{where}: clip {clip_rel!r} points outside the library directory")
    try:
        motion = G1Motion.load(clip)
    except MotionError as exc:
        raise LibraryError(f"{where}: {exc}") from None
    tags = row.get("tags", [])
    if isinstance(tags, str):
        tags = [t.strip() for t in tags.split(",")]
    if not isinstance(tags, list) or not all(isinstance(t, str) for t in tags):
        raise LibraryError(f"{where}: 'tags' must be a list of strings")
    phases_from = _text(row, "phases_from", where) or "manual"
    if phases_from not in PHASE_SOURCES:
        raise LibraryError(f"{where}: 'phases_from' must be one of {', '.join(PHASE_SOURCES)}")
    raw = row.get("phases")
    needs_phases = raw is None
    phases = (PhaseMarks.from_dict(raw, where) if raw is not None
              else PhaseMarks(0.0, 0.0, 0.0, 0.0, motion.duration))  # fmt: skip
    entry = GestureEntry(
        name=name, label=label, motion=motion, phases=phases,
        meaning=_text(row, "meaning", where), description=_text(row, "description", where),
        example=_text(row, "example", where), index=_text(row, "index", where),
        source=_text(row, "source", where), tags=tuple(t for t in tags if t),
        phases_from="auto" if needs_phases else phases_from,
    )  # fmt: skip
    return entry, needs_phases


def load_library(path: str | Path | None = None) -> GestureLibrary:
    """The library at `path`, or the built-in G1 library shipped with g1talk."""
    if path is None:
        if not (BUILTIN_LIBRARY / METADATA_FILE).is_file():
            raise LibraryError(f"the built-in gesture library is missing from {BUILTIN_LIBRARY}; "
                               "regenerate it with `python -m gesture.library.builtin`")  # fmt: skip
        return GestureLibrary.load(BUILTIN_LIBRARY)
    return GestureLibrary.load(path)


# ----------------------------------------------------------------------------- output guard


def source_tree() -> Path | None:
    """The g1talk checkout this module runs from (None for an installed package)."""
    root = Path(__file__).resolve().parents[2]
    return root if (root / "pyproject.toml").is_file() and (root / "gesture").is_dir() else None


def refuse_inside_source_tree(out: Path, what: str = "a gesture library") -> None:
    """Libraries built from user data (SeG, own BVH) must never land in the repository."""
    tree = source_tree()
    target = Path(out).resolve()
    if tree is not None and (target == tree or tree in target.parents):
        raise LibraryError(f"refusing to write {what} to {out}: it is inside the g1talk source "
                           f"tree {tree}, and user or SeG data must never be committed there; "
                           "choose a directory outside it")  # fmt: skip


# ----------------------------------------------------------------------------- clips from files


def _motion_from_bvh(path: Path) -> tuple[G1Motion, dict]:
    """Retarget a BVH in upper-body mode (gesture.mocap.retarget) and resample to the reference rate."""
    from gesture.mocap.retarget import RetargetConfig, retarget_bvh

    result = retarget_bvh(path, RetargetConfig(upper_body=True, preset=None))
    motion = result.motion.resample(REFERENCE_FPS)
    motion.source = str(path)
    return motion, result.metrics.as_dict()


def motion_from_file(path: str | Path) -> G1Motion:
    """A G1 clip from a .npz (G1Motion) or a .bvh (retargeted, upper body)."""
    path = Path(path)
    if not path.is_file():
        raise LibraryError(f"clip not found: {path}")
    suffix = path.suffix.lower()
    if suffix == ".npz":
        try:
            return G1Motion.load(path).resample(REFERENCE_FPS)
        except MotionError as exc:
            raise LibraryError(str(exc)) from None
    if suffix == ".bvh":
        try:
            return _motion_from_bvh(path)[0]
        except UserError as exc:
            raise LibraryError(f"{path}: {exc}") from None
    raise LibraryError(f"{path}: a clip must be a .bvh or a G1Motion .npz, not {suffix or 'that'}")


def add_clip(library_dir: str | Path, clip: str | Path, label: str, meaning: str,
             description: str = "", example: str = "", tags: Iterable[str] = (),
             source: str = "", index: str = "") -> GestureEntry:  # fmt: skip
    """Add one clip to the library at `library_dir` (created when absent), phases detected."""
    out = Path(library_dir)
    refuse_inside_source_tree(out)
    if not normalize_label(label):
        raise LibraryError("--label must not be empty")
    library = GestureLibrary.load(out) if (out / METADATA_FILE).is_file() else GestureLibrary()
    motion = motion_from_file(clip)
    entry = GestureEntry(
        name=library.next_name(label), label=normalize_label(label), motion=motion,
        phases=detect_phases(motion), meaning=meaning.strip(), description=description.strip(),
        example=example.strip(), index=index.strip(), source=source.strip() or Path(clip).name,
        tags=tuple(t.strip() for t in tags if t.strip()), phases_from="auto",
    )  # fmt: skip
    library.add(entry)
    library.save(out)
    return entry


# ----------------------------------------------------------------------------- SeG import


@dataclass(frozen=True)
class SegRow:
    """One data row of SeG_list.xlsx (row = the spreadsheet's row number)."""

    row: int
    index: str
    source: str
    label: str  # normalized
    description: str
    meaning: str
    example: str


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    return " ".join(str(value).split())


def read_seg_list(xlsx: str | Path) -> list[SegRow]:
    """The rows of sheet `sg_list`: notes above a header row, then one gesture per row."""
    import openpyxl

    xlsx = Path(xlsx)
    if not xlsx.is_file():
        raise LibraryError(f"SeG list not found: {xlsx}")
    try:
        book = openpyxl.load_workbook(xlsx, read_only=True, data_only=True)
    except Exception as exc:  # noqa: BLE001 - openpyxl raises zipfile/KeyError/... variants
        raise LibraryError(f"{xlsx} is not a readable .xlsx workbook ({exc})") from None
    try:
        if SEG_SHEET not in book.sheetnames:
            raise LibraryError(f"{xlsx} has no sheet {SEG_SHEET!r} (sheets: "
                               f"{', '.join(book.sheetnames)})")  # fmt: skip
        rows = list(book[SEG_SHEET].iter_rows(values_only=True))
    finally:
        book.close()
    wanted = [c.lower() for c in SEG_COLUMNS]
    header_at, columns = None, {}
    for r, values in enumerate(rows[:20]):
        cells = [_cell(v).lower() for v in values]
        if all(c in cells for c in wanted):
            header_at, columns = r, {c: cells.index(c) for c in wanted}
            break
    if header_at is None:
        raise LibraryError(f"{xlsx}, sheet {SEG_SHEET}: no header row with the columns "
                           f"{' | '.join(SEG_COLUMNS)} in its first 20 rows")  # fmt: skip
    out = []
    for r in range(header_at + 1, len(rows)):
        values = rows[r]
        cells = {c: _cell(values[i]) if i < len(values) else "" for c, i in columns.items()}
        if not any(cells.values()):
            continue
        number = r + 1  # spreadsheet rows count from 1
        label = normalize_label(cells["label"])
        if not label:
            raise LibraryError(f"{xlsx}, sheet {SEG_SHEET}, row {number}: the Label cell is "
                               "empty")  # fmt: skip
        if not cells["contextual meaning"]:
            raise LibraryError(f"{xlsx}, sheet {SEG_SHEET}, row {number} ({label}): the "
                               "Contextual Meaning cell is empty")  # fmt: skip
        out.append(SegRow(number, cells["semantics-aware index"], cells["copyright source"],
                          label, cells["description"], cells["contextual meaning"],
                          cells["example"]))  # fmt: skip
    if not out:
        raise LibraryError(f"{xlsx}, sheet {SEG_SHEET}: no gesture rows below the header")
    return out


def _merge_rows(rows: list[SegRow]) -> dict[str, SegRow]:
    """One row per label; rows that differ only in the ` [n]` source mark share their clips."""
    merged: dict[str, SegRow] = {}
    for row in rows:
        first = merged.get(row.label)
        if first is None:
            merged[row.label] = row
            continue

        def join(a: str, b: str) -> str:
            return a if not b or b == a or b in a.split(" / ") else (f"{a} / {b}" if a else b)

        merged[row.label] = replace(first, source=join(first.source, row.source),
                                    meaning=join(first.meaning, row.meaning),
                                    description=first.description or row.description,
                                    example=first.example or row.example)  # fmt: skip
    return merged


@dataclass
class SegPlan:
    """Which BVH files belong to which SeG row, and what does not fit."""

    rows: dict[str, SegRow]  # label -> row
    clips: dict[str, list[Path]]  # label -> BVH files, by clip number
    warnings: list[str]

    @property
    def num_clips(self) -> int:
        return sum(len(v) for v in self.clips.values())


def _seg_root(seg_dir: Path) -> Path:
    for candidate in (seg_dir, seg_dir / "SeG_dataset"):
        if (candidate / SEG_LIST_FILE).is_file():
            return candidate
    raise LibraryError(f"{seg_dir} is not a SeG dataset directory: it has no {SEG_LIST_FILE} "
                       "(expected SeG_dataset/SeG_list.xlsx and SeG_dataset/bvh/)")  # fmt: skip


def plan_seg_import(seg_dir: str | Path) -> SegPlan:
    """Read SeG_list.xlsx and map every label to its `LABEL-k.bvh` files in bvh/."""
    root = _seg_root(Path(seg_dir))
    rows = _merge_rows(read_seg_list(root / SEG_LIST_FILE))
    bvh_dir = root / "bvh"
    if not bvh_dir.is_dir():
        raise LibraryError(f"{root} has no bvh/ directory next to {SEG_LIST_FILE}")
    by_stem = {label_stem(label): label for label in rows}
    clips: dict[str, list[tuple[int, Path]]] = {label: [] for label in rows}
    warnings = []
    for path in sorted(bvh_dir.iterdir()):
        if path.suffix.lower() != ".bvh" or not path.is_file():
            continue
        match = _SEG_CLIP_NAME.match(path.stem)
        if not match:
            warnings.append(f"{path}: not named <LABEL>-<k>.bvh, skipped")
            continue
        label = by_stem.get(normalize_label(match["label"].replace("_", " ")).replace(" ", "_"))
        if label is None:
            warnings.append(f"{path}: no row of {SEG_LIST_FILE} has the label "
                            f"{match['label'].replace('_', ' ')}, skipped")  # fmt: skip
            continue
        clips[label].append((int(match["k"]), path))
    for label, found in clips.items():
        if not found:
            warnings.append(f"{SEG_LIST_FILE} row {rows[label].row} ({label}): no "
                            f"bvh/{label_stem(label)}-<k>.bvh file")  # fmt: skip
    ordered = {label: [p for _, p in sorted(found)] for label, found in clips.items() if found}
    if not ordered:
        raise LibraryError(f"no BVH file in {bvh_dir} matches a label of {SEG_LIST_FILE}")
    return SegPlan(rows, ordered, warnings)


def _retarget_job(path: str) -> tuple[str, G1Motion | None, str]:
    """Worker: (path, motion, error message) for one BVH; errors come back as text."""
    try:
        motion, _ = _motion_from_bvh(Path(path))
        return path, motion, ""
    except UserError as exc:
        return path, None, str(exc)
    except Exception as exc:  # noqa: BLE001 - a bug on one file must not lose the other 543
        return path, None, f"{type(exc).__name__}: {exc}"


@dataclass
class SegImport:
    library: GestureLibrary
    warnings: list[str]
    failed: list[tuple[Path, str]]


def check_import_target(out: str | Path) -> None:
    """An import writes a new directory, outside the source tree (SeG must never be committed)."""
    out = Path(out)
    refuse_inside_source_tree(out, "an imported SeG library")
    if (out / METADATA_FILE).exists():
        raise LibraryError(f"{out} already holds a gesture library; choose a new directory")


def import_seg(seg_dir: str | Path, out: str | Path, workers: int | None = None,
               skip_bad: bool = False,
               progress: Callable[[int, int, str], None] | None = None,
               plan: SegPlan | None = None) -> SegImport:  # fmt: skip
    """Retarget a user's SeG dataset into a library directory at `out` (never in the repo).

    Every row's clips become entries with the row's metadata and detected phases. A BVH that
    fails to retarget is an error naming the file, unless skip_bad (then it is listed).
    """
    out = Path(out)
    check_import_target(out)
    plan = plan or plan_seg_import(seg_dir)
    jobs = [(label, path) for label, paths in plan.clips.items() for path in paths]
    label_of = {str(path): label for label, path in jobs}
    workers = workers or min(2, os.cpu_count() or 1)
    results: dict[str, G1Motion] = {}
    failed: list[tuple[Path, str]] = []
    done = 0

    def collect(path: str, motion: G1Motion | None, error: str) -> None:
        nonlocal done
        done += 1
        if motion is None:
            failed.append((Path(path), error))
        else:
            results[path] = motion
        if progress is not None:
            progress(done, len(jobs), Path(path).name)

    if workers <= 1:
        for _, path in jobs:
            collect(*_retarget_job(str(path)))
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            for item in pool.map(_retarget_job, [str(p) for _, p in jobs], chunksize=4):
                collect(*item)
    if failed and not skip_bad:
        first, why = failed[0]
        more = f" (and {len(failed) - 1} more)" if len(failed) > 1 else ""
        raise LibraryError(f"{first}: cannot be retargeted: {why}{more}; fix or remove the "
                           "file, or pass --skip-bad")  # fmt: skip
    kin = HandKinematics()
    library = GestureLibrary()
    for label, path in jobs:
        motion = results.get(str(path))
        if motion is None:
            continue
        row = plan.rows[label_of[str(path)]]
        library.add(GestureEntry(
            name=path.stem, label=row.label, motion=motion, phases=detect_phases(motion, kin),
            meaning=row.meaning, description=row.description, example=row.example,
            index=row.index, source=row.source, tags=("seg",), phases_from="auto",
        ))  # fmt: skip
    if not library.entries:
        raise LibraryError(f"no clip of {seg_dir} could be retargeted")
    library.save(out)
    return SegImport(library, plan.warnings, failed)
