"""The gesture library: entries in order, looked up by label or name, and its directory format.

A library is a directory:

    gestures.jsonl     one JSON object per line and entry (the SeG columns, tags, phase marks)
    clips/NAME.npz     the entry's G1Motion (control/motion/g1motion.py format)

`GestureLibrary.load` reads one (every problem is a LibraryError naming the file and line),
`GestureLibrary.save` writes one, and `load_library` returns a given directory or the built-in
G1 library shipped in data/builtin/. Phase marks written in gestures.jsonl override the
detection; a line without them has its marks detected on load (gesture.library.phases).
"""

from __future__ import annotations

import difflib
import json
import os
import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

from control.clearance import SelfCollisionChecker
from control.motion import G1Motion, MotionError
from gesture.library.entry import (
    CLIP_DIR,
    PHASE_SOURCES,
    GestureEntry,
    PhaseMarks,
    label_stem,
    normalize_label,
)
from gesture.library.errors import LibraryError
from gesture.library.phases import HandKinematics, detect_phases
from gesture.library.validation import (
    EntryReport,
    LibraryReport,
    ValidationOptions,
    validate_entry,
)

METADATA_FILE = "gestures.jsonl"
BUILTIN_LIBRARY = Path(__file__).parent / "data" / "builtin"
_NAME_OK = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+\-]*$")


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

    def retrievable(self) -> GestureLibrary:
        """The entries retrieval may pick: all but those the MotionTracker was seen to fall on."""
        return GestureLibrary([e for e in self.entries if e.executable is not False], self.root)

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
        executable=_flag(row, "executable", where),
    )  # fmt: skip
    return entry, needs_phases


def _flag(row: dict, key: str, where: str) -> bool | None:
    value = row.get(key)
    if value is not None and not isinstance(value, bool):
        raise LibraryError(f"{where}: {key!r} must be true or false")
    return value


def load_library(path: str | Path | None = None) -> GestureLibrary:
    """The library at `path`, or the built-in G1 library shipped with g1talk."""
    if path is None:
        if not (BUILTIN_LIBRARY / METADATA_FILE).is_file():
            raise LibraryError(f"the built-in gesture library is missing from {BUILTIN_LIBRARY}; "
                               "regenerate it with `python -m gesture.library.authoring`")  # fmt: skip
        return GestureLibrary.load(BUILTIN_LIBRARY)
    return GestureLibrary.load(path)
