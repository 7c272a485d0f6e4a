"""How SeG's BVH file names relate to its labels, and the safe entry names made from them.

SeG names its clips roughly `<LABEL, spaces as _>-<k>.bvh`, but a user's copy spells many labels
differently: hyphens written as underscores (label `PALMS UP-HIGH`, file `PALMS_UP_HIGH-1.bvh`),
quotes and commas kept or dropped (`FINGERS 'FIVE'`), a missing `-<k>`. Files and labels are
therefore matched by `match_key` (letters and digits only, case-folded), never by spelling, and
entry names come from `safe_stem` whatever characters the label holds.

`match_clips` maps every file to its label and clip number; files no label claims and labels
no file has are returned for the import's report, never raised.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

_NOT_KEY = re.compile(r"[^0-9a-z]+")
_NOT_NAME = re.compile(r"[^0-9A-Za-z]+")
_NUMBERED = (re.compile(r"^(?P<label>.+?)\s*-\s*(?P<k>\d+)$"),
             re.compile(r"^(?P<label>.+?)_(?P<k>\d+)$"))  # fmt: skip


def match_key(text: str) -> str:
    """`"Palms_Up-High"` -> `"palmsuphigh"`: what a file name and a label must share."""
    return _NOT_KEY.sub("", str(text).casefold())


def safe_stem(label: str) -> str:
    """A file-name-safe stem for a label: `FINGERS 'FIVE'` -> `FINGERS_FIVE`."""
    return _NOT_NAME.sub("_", label).strip("_").upper() or "GESTURE"


@dataclass
class ClipMatch:
    """Which files belong to which label (by clip number), and what matched nothing."""

    clips: dict[str, list[tuple[int, Path]]] = field(default_factory=dict)  # label -> (k, file)
    unmatched_files: list[Path] = field(default_factory=list)
    labels_without_files: list[str] = field(default_factory=list)
    key_clashes: list[str] = field(default_factory=list)  # labels sharing a key with another


def _label_of(stem: str, by_key: dict[str, str]) -> tuple[str, int | None] | None:
    """(label, clip number or None) for a file stem, or None when no label claims it."""
    for pattern in _NUMBERED:
        m = pattern.match(stem)
        if m and match_key(m["label"]) in by_key:
            return by_key[match_key(m["label"])], int(m["k"])
    if match_key(stem) in by_key:  # no `-<k>`
        return by_key[match_key(stem)], None
    return None


def match_clips(labels: list[str], files: list[Path]) -> ClipMatch:
    """Every file's label and a clip number unique within that label (files in name order)."""
    result = ClipMatch()
    by_key: dict[str, str] = {}
    for label in labels:
        key = match_key(label)
        if key in by_key:
            result.key_clashes.append(f"{label} (shares its letters with {by_key[key]})")
            continue
        by_key[key] = label
    found: dict[str, list[tuple[int | None, Path]]] = {}
    for path in sorted(files, key=lambda p: p.name):
        hit = _label_of(path.stem, by_key)
        if hit is None:
            result.unmatched_files.append(path)
            continue
        found.setdefault(hit[0], []).append((hit[1], path))
    claimable = set(by_key.values())  # a label that clashed with another claims no file
    for label in labels:
        if label not in found:
            if label in claimable:
                result.labels_without_files.append(label)
            continue
        used: set[int] = set()
        numbered = []
        # Numbered files keep their number; a repeated or missing one takes the next free.
        for k, path in sorted(found[label], key=lambda kp: (kp[0] is None, kp[0] or 0, kp[1].name)):
            if k is None or k in used:
                k = next(i for i in range(1, len(used) + 2) if i not in used)
            used.add(k)
            numbered.append((k, path))
        result.clips[label] = sorted(numbered)
    return result
